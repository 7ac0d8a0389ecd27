"""Timing statistics without ROS: a ring of values (Stats) and a periodic tick's health
(TickTimer): period deviation, lateness on its grid, overruns and stalls."""

from __future__ import annotations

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

    def recent_percentiles(self, qs: tuple[float, ...], last: int) -> tuple[float, ...]:
        """Percentiles ``qs`` of the newest ``last`` values (all zero before the first): a
        live figure at a fixed cost, where the whole window (up to 2**17 values, 1-3 ms a
        percentile here) would stall a 1 kHz loop sharing the thread."""
        if not self.total:
            return tuple(0.0 for _ in qs)
        n = min(last, self.total, self._buf.size)
        newest = self.total % self._buf.size
        recent = np.take(self._buf, np.arange(newest - n, newest), mode="wrap")
        return tuple(float(v) for v in np.percentile(recent, qs))

    def summary(self) -> dict[str, float]:
        if not self.total:
            return {"count": 0}
        w = self._window()
        return {"count": self.total, "mean": self._sum / self.total,
                "p50": float(np.percentile(w, 50)), "p99": float(np.percentile(w, 99)),
                "max": self.maximum, "percentiles_over_last": int(w.size)}


class TickTimer:
    """Measures a periodic callback: its period against the nominal one and, once
    :meth:`on_grid` is given its grid, how late each tick is after its grid instant."""

    STALL_PERIODS = 5
    MAX_STALLS = 1000

    def __init__(self, period: float):
        self.period = period
        self.deviation = Stats()  # |period - nominal|, s
        self.lateness = Stats()  # tick time - the grid instant it belongs to, s
        self.overruns = 0  # periods longer than 1.5 nominal
        # the periods of STALL_PERIODS nominal periods or more, (graph-clock s it ended, length s):
        # for telling a stall of the process from one of the whole machine (bench/graph.py)
        self.stalls: list[tuple[float, float]] = []
        self._period_ns = round(period * 1e9)
        self._last: int | None = None  # ns, the graph's clock
        self.first: int | None = None
        self.ticks = 0
        self._grid: tuple[int, int] | None = None

    def on_grid(self, origin_ns: int) -> None:
        self._grid = (origin_ns, self._period_ns)

    def tick(self, now_ns: int) -> float:
        """Record a tick at ``now_ns`` (the graph's clock, :func:`grid_now_ns`); return how
        much longer than the nominal period it came after the last one (0 for the first):
        time the process stood still."""
        late = 0.0
        if self._grid is not None:
            origin_ns, period_ns = self._grid
            self.lateness.add(((now_ns - origin_ns) % period_ns) / 1e9)
        if self._last is not None:
            p_ns = now_ns - self._last  # in integer ns: a stall of exactly 5 periods is one
            p = p_ns / 1e9
            self.deviation.add(abs(p - self.period))
            if 2 * p_ns > 3 * self._period_ns:
                self.overruns += 1
                if p_ns >= self.STALL_PERIODS * self._period_ns and len(self.stalls) < self.MAX_STALLS:
                    self.stalls.append((now_ns / 1e9, p))
            late = max(0.0, p - self.period)
        else:
            self.first = now_ns
        self._last = now_ns
        self.ticks += 1
        return late

    def mean_rate(self) -> float:
        if self.first is None or self._last is None or self.ticks < 2:
            return 0.0
        return (self.ticks - 1) * 1e9 / (self._last - self.first)

    def summary(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "mean_rate_hz": self.mean_rate(), "overruns": self.overruns,
                "period_deviation_s": self.deviation.summary(),
                "lateness_s": self.lateness.summary(),
                "stalls": [{"ended_at": t, "length_s": p} for t, p in self.stalls],}  # graph clock


class LockstepTiming:
    """Where a lockstep run's wall time goes: the wait from /clock to the disturbance
    sample, and from the sample going out (its measurement and publication included) to its
    command (perf_counter s)."""

    def __init__(self) -> None:
        self.wait_disturbance = Stats()  # /clock sent -> disturbance sample k in
        self.wait_command = Stats()  # sample k sent -> its command in
        self._t0 = 0.0
        # None until the first: a command applied before any sample was sent (or a sample
        # before any /clock) has no wait (it was counted from 0, the machine's uptime)
        self._clock_sent: float | None = None
        self._sample_sent: float | None = None
        self.wall = 0.0  # s, the run's wall time

    def start(self, now: float) -> None:
        self._t0 = now

    def clock_sent(self, now: float) -> None:
        self._clock_sent = now

    def sample_sent(self, now: float) -> None:
        if self._clock_sent is not None:
            self.wait_disturbance.add(now - self._clock_sent)
        self._sample_sent = now

    def command_in(self, now: float) -> None:
        if self._sample_sent is not None:
            self.wait_command.add(now - self._sample_sent)

    def done(self, now: float, samples: int, dt: float) -> str:
        """The run's last sample is done: its wall time and speed, said."""
        self.wall = now - self._t0
        return (f"lockstep: {samples} samples done in {self.wall:.2f} s "
                f"({samples * dt / self.wall:.2f}x real time)")
