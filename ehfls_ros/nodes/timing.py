"""Timer health: period deviation, overruns, and latencies, summarised for diagnostics."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


class Stats:
    """Count, mean and maximum over the whole run; percentiles over the last ``size`` values.

    The ring is preallocated: adding a value allocates nothing, however long the node runs
    (2**17 values are 131 s at 1 kHz, more than a 60 s benchmark).
    """

    def __init__(self, size: int = 1 << 17):
        self._buf = np.zeros(size)
        self.total = 0
        self._sum = 0.0
        self.maximum = 0.0

    def add(self, value: float) -> None:
        self._buf[self.total % self._buf.size] = value
        self.total += 1
        self._sum += value
        if value > self.maximum:
            self.maximum = value

    def _window(self) -> np.ndarray:
        return self._buf[:min(self.total, self._buf.size)]

    def percentile(self, q: float) -> float:
        return float(np.percentile(self._window(), q)) if self.total else 0.0

    def summary(self) -> dict[str, float]:
        if not self.total:
            return {"count": 0}
        w = self._window()
        return {"count": self.total, "mean": self._sum / self.total,
                "p50": float(np.percentile(w, 50)), "p99": float(np.percentile(w, 99)),
                "max": self.maximum, "percentiles_over_last": int(w.size)}


GRID_LEAD_NS = 300_000  # create_grid_timer: sleep until this close, then watch the clock


def create_grid_timer(node: Any, period: float, origin_ns: int, phase: float,
                      callback: Callable[[], None]) -> Any:
    """A periodic timer whose ticks fall on the wall-clock grid origin + (m + phase) period.

    An rcl timer first ticks one period after it is created, so its phase is wherever its
    creation happened to fall: left to chance, that adds up to one period of delay to
    everything waiting for the tick (measured before this: the plant sent its samples
    0.4-0.6 ms after their stamps). So the timer is created on a grid instant: a sleep to
    within GRID_LEAD_NS of it, then a spin on the clock (blocks at most period + 0.3 ms, once).
    """
    period_ns = round(period * 1e9)
    offset = origin_ns + round(phase * period_ns)
    now = time.time_ns()
    target = offset - ((offset - now - GRID_LEAD_NS) // period_ns) * period_ns
    time.sleep(max(0.0, (target - now - 2 * GRID_LEAD_NS // 3) / 1e9))
    while time.time_ns() < target:
        pass
    return node.create_timer(period, callback)


class TickTimer:
    """Measures a periodic callback: its period against the nominal one and, once
    :meth:`on_grid` is given its grid, how late each tick is after its grid instant."""

    def __init__(self, period: float):
        self.period = period
        self.deviation = Stats()  # |period - nominal|, s
        self.lateness = Stats()  # tick time - the grid instant it belongs to, s
        self.overruns = 0  # periods longer than 1.5 nominal
        self._last: float | None = None
        self.first: float | None = None
        self.ticks = 0
        self._grid: tuple[int, int] | None = None

    def on_grid(self, origin_ns: int, phase: float) -> None:
        period_ns = round(self.period * 1e9)
        self._grid = (origin_ns + round(phase * period_ns), period_ns)

    def tick(self, now: float) -> None:
        if self._grid is not None:
            offset, period_ns = self._grid
            self.lateness.add(((time.time_ns() - offset) % period_ns) / 1e9)
        if self._last is not None:
            p = now - self._last
            self.deviation.add(abs(p - self.period))
            if p > 1.5 * self.period:
                self.overruns += 1
        else:
            self.first = now
        self._last = now
        self.ticks += 1

    def mean_rate(self) -> float:
        if self.first is None or self._last is None or self.ticks < 2:
            return 0.0
        return (self.ticks - 1) / (self._last - self.first)

    def summary(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "mean_rate_hz": self.mean_rate(), "overruns": self.overruns,
                "period_deviation_s": self.deviation.summary(),
                "lateness_s": self.lateness.summary()}


def write_json(path: str, data: dict[str, Any]) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=1) + "\n")
