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


class _SharedTick:
    """One grid timer for every node of a process that ticks on the same grid: each tick
    calls their callbacks in the order of their phase (a bare 1 kHz timer costs ~7 % of a
    core here; the plant's process has two nodes that tick)."""

    def __init__(self, node: Any, period: float, origin_ns: int):
        self.callbacks: list[tuple[float, int, Callable[[], None]]] = []
        self._serial = 0
        self.timer = create_grid_timer(node, period, origin_ns, 0.0, self._tick)

    def add(self, phase: float, callback: Callable[[], None]) -> Callable[[], None]:
        self._serial += 1
        entry = (phase, self._serial, callback)
        self.callbacks.append(entry)
        self.callbacks.sort(key=lambda e: (e[0], e[1]))

        def cancel() -> None:
            if entry in self.callbacks:
                self.callbacks.remove(entry)
            if not self.callbacks:
                self.timer.cancel()

        return cancel

    def _tick(self) -> None:
        for _, _, callback in list(self.callbacks):
            callback()


_SHARED_TICKS: dict[tuple[int, int], _SharedTick] = {}


def shared_grid_tick(node: Any, period: float, origin_ns: int, phase: float,
                     callback: Callable[[], None]) -> Callable[[], None]:
    """Call ``callback`` every period on the wall-clock grid origin + m period, on the one
    timer this process has for that grid (created on the sample instants by the first node
    that asks; ``phase`` orders the callbacks within a tick). Returns a cancel function."""
    key = (round(period * 1e9), origin_ns)
    tick = _SHARED_TICKS.get(key)
    if tick is None or not tick.callbacks:
        tick = _SHARED_TICKS[key] = _SharedTick(node, period, origin_ns)
    return tick.add(phase, callback)


def reset_shared_ticks() -> None:
    """Forget the ticks of nodes run before (run_nodes does this for the nodes it creates)."""
    _SHARED_TICKS.clear()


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

    def tick(self, now: float) -> float:
        """Record a tick at ``now`` (monotonic s); return how much longer than the nominal
        period it came after the last one (0 for the first): time the process stood still."""
        late = 0.0
        if self._grid is not None:
            offset, period_ns = self._grid
            self.lateness.add(((time.time_ns() - offset) % period_ns) / 1e9)
        if self._last is not None:
            p = now - self._last
            self.deviation.add(abs(p - self.period))
            if p > 1.5 * self.period:
                self.overruns += 1
            late = max(0.0, p - self.period)
        else:
            self.first = now
        self._last = now
        self.ticks += 1
        return late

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
