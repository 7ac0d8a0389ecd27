"""Timer health: period deviation, overruns, and latencies, summarised for diagnostics."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .sched import realtime_priority

CLOCK_OFFSET_ENV = "EHFLS_CLOCK_OFFSET_NS"


def _clock_offset_ns() -> int:
    text = os.environ.get(CLOCK_OFFSET_ENV, "").strip()
    try:
        return int(text)
    except ValueError:
        return time.time_ns() - time.monotonic_ns()


_GRID_OFFSET_NS = _clock_offset_ns()


def grid_now_ns() -> int:
    """The realtime graph's clock, ns: the wall clock as the launcher read it, run on by
    CLOCK_MONOTONIC (its offset in EHFLS_CLOCK_OFFSET_NS, set by ``ehfls launch`` for every
    process; without it, this process's own at start-up).

    Not the wall clock itself: this machine's is stepped, 0.5 ms forward every 0.1 s when
    measured (0.5 % fast against CLOCK_MONOTONIC and CLOCK_MONOTONIC_RAW), and once 16 s
    forward in a run; every step moved the sample grid, so 1 % of the periods came 0.5 ms
    short, and the 16 s step made the plant emulate 16 s in one burst (docs/timing.md).
    CLOCK_MONOTONIC is one clock for every process of the machine, so the nodes agree on
    the sample instants however far apart they started. Stamps are sample instants in this
    frame; latencies are measured in it too."""
    return time.monotonic_ns() + _GRID_OFFSET_NS


START_DELAY_NS = 500_000_000  # realtime without a start_time: sample 0 this long from now


def realtime_origin_ns(start_time: float, period: float, delay_ns: int = START_DELAY_NS) -> int:
    """The graph-clock instant of sample 0: ``start_time`` (s, the launcher's, in the
    graph's clock), or, when it is 0 (a node run by hand), the first whole multiple of the
    period ``delay_ns`` from now (half a second; the plant takes a second). So nodes started
    by hand, each when its user starts it, still stamp their samples on one grid, and the
    controller and the monitor find the reference and the disturbance with the sensors'
    stamps (with origins left to the start time, no two nodes shared a stamp: the monitor
    paired nothing)."""
    if start_time > 0:
        return round(start_time * 1e9)
    period_ns = round(period * 1e9)
    return -(-(grid_now_ns() + delay_ns) // period_ns) * period_ns


def sample_due(now_ns: int, origin_ns: int, period: float) -> int:
    """The index of the newest sample whose instant has come at ``now_ns`` (the graph's
    clock): every node takes it from the clock, not from its tick count (ticks skip the
    periods missed in a stall, and the nodes must agree on which sample is due: catch up,
    never drift)."""
    return (now_ns - origin_ns) // round(period * 1e9)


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


# realtime priority only: the last stretch before a tick is waited out on the clock, since a
# timed wait here wakes 50-60 us late (bench/timer_floor.py). At normal priority the busy
# wait costs more than it gains (the scheduler takes the core away from a spinning process)
BUSY_WAIT_NS = 60_000


class _GridTick:
    """The ticks of one grid origin + m period of the graph's clock in this process: each
    calls the callbacks of every node on that grid, in their order (the plant's process has
    two nodes that tick, and one wake-up per tick is cheaper than two)."""

    def __init__(self, period_ns: int, origin_ns: int):
        self.period_ns, self.origin_ns = period_ns, origin_ns
        self.callbacks: list[tuple[float, int, Callable[[], None]]] = []
        self._serial = 0
        self.due_ns = self._instant_at_or_after(grid_now_ns())
        self.busy_wait_ns = BUSY_WAIT_NS if realtime_priority() > 0 else 0

    def _instant_at_or_after(self, t_ns: int) -> int:
        return self.origin_ns - ((self.origin_ns - t_ns) // self.period_ns) * self.period_ns

    def add(self, order: float, callback: Callable[[], None]) -> Callable[[], None]:
        self._serial += 1
        entry = (order, self._serial, callback)
        self.callbacks.append(entry)
        self.callbacks.sort(key=lambda e: (e[0], e[1]))

        def cancel() -> None:
            if entry in self.callbacks:
                self.callbacks.remove(entry)

        return cancel

    def fire(self) -> None:
        for _, _, callback in list(self.callbacks):
            callback()
        # periods missed while the process stood still are skipped: the nodes take the sample
        # due from the clock (sample_due) and catch up themselves
        self.due_ns = max(self.due_ns + self.period_ns,
                          self._instant_at_or_after(grid_now_ns()))


_GRIDS: dict[tuple[int, int], _GridTick] = {}


def shared_grid_tick(period: float, origin_ns: int, order: float,
                     callback: Callable[[], None]) -> Callable[[], None]:
    """Call ``callback`` on every instant origin + m period of :func:`grid_now_ns`, from the
    process's loop (:func:`spin_once_on_grid`), on the one tick this process has for that
    grid; ``order`` orders the callbacks within a tick. Returns a cancel function."""
    key = (round(period * 1e9), origin_ns)
    grid = _GRIDS.get(key)
    if grid is None or not grid.callbacks:
        grid = _GRIDS[key] = _GridTick(*key)
    return grid.add(order, callback)


def reset_shared_ticks() -> None:
    """Forget the ticks of nodes run before (run_nodes does this for the nodes it creates)."""
    _GRIDS.clear()


def spin_once_on_grid(executor: Any, timeout: float) -> None:
    """One turn of a process's loop: the grid tick when it is due, otherwise the executor's
    next event, waited for at most until the tick (and ``timeout``).

    The ticks are not rcl timers: an rcl timer on the EventsExecutor wakes its timer thread,
    which wakes the executor, and the tick came 130-150 us after its instant (median); a
    timed wait of the executor itself, then a busy wait of the last ``BUSY_WAIT_NS`` at
    realtime priority, gives about 1 us, for less CPU (docs/timing.md). A tick is never
    early, and it comes before events pending at its instant, as the A/D interrupt would.
    """
    grid = None
    for g in _GRIDS.values():  # one or two: no generator and key function per turn
        if g.callbacks and (grid is None or g.due_ns < grid.due_ns):
            grid = g
    if grid is None:
        executor.spin_once(timeout_sec=timeout)
        return
    wait_ns = grid.due_ns - grid_now_ns()
    if wait_ns > grid.busy_wait_ns:
        executor.spin_once(timeout_sec=min(timeout, (wait_ns - grid.busy_wait_ns) / 1e9))
        return
    while grid_now_ns() < grid.due_ns:
        pass
    grid.fire()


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
                "stalls": [{"ended_at": t, "length_s": p} for t, p in self.stalls],  # graph clock
                "grid_clock_offset_ns": _GRID_OFFSET_NS}


def write_json(path: str, data: dict[str, Any]) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=1) + "\n")
