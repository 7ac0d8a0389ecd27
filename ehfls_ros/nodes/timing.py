"""Timer health: period deviation, overruns, and latencies, summarised for diagnostics."""

from __future__ import annotations

import json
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


class TickTimer:
    """Measures the period of a periodic callback against its nominal period."""

    def __init__(self, period: float):
        self.period = period
        self.deviation = Stats()  # |period - nominal|, s
        self.overruns = 0  # periods longer than 1.5 nominal
        self._last: float | None = None
        self.first: float | None = None
        self.ticks = 0

    def tick(self, now: float) -> None:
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
                "period_deviation_s": self.deviation.summary()}


def write_json(path: str, data: dict[str, Any]) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=1) + "\n")
