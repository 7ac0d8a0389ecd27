"""Timer health: period deviation, overruns, and latencies, summarised for diagnostics."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


class Stats:
    """A ring of recent values (for live percentiles) plus totals over the whole run."""

    def __init__(self, size: int = 4000):
        self._buf = np.zeros(size)
        self._n = 0
        self.total = 0
        self.maximum = 0.0
        self.all: list[float] = []  # kept for the end-of-run summary

    def add(self, value: float) -> None:
        self._buf[self._n % self._buf.size] = value
        self._n += 1
        self.total += 1
        self.maximum = max(self.maximum, value)
        self.all.append(value)

    def percentile(self, q: float) -> float:
        n = min(self._n, self._buf.size)
        return float(np.percentile(self._buf[:n], q)) if n else 0.0

    def summary(self) -> dict[str, float]:
        if not self.all:
            return {"count": 0}
        a = np.asarray(self.all)
        return {"count": int(a.size), "mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
                "p99": float(np.percentile(a, 99)), "max": float(a.max())}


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
