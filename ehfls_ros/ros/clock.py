"""The graph clock, stamps, and the process's tick on the sample grid.

Every node stamps its samples on one grid of whole periods of :func:`grid_now_ns`; the ticks
of a process are not rcl timers but a timed wait of its loop (:func:`spin_once_on_grid`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.node import Node

from ..interface import CLOCK_OFFSET_ENV
from ..protocol.timing import TickTimer
from .sched import realtime_priority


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

    Not the wall clock itself: a wall clock can be stepped (this machine's is, by 0.5 ms
    every 0.1 s), and every step would move the sample grid (docs/decisions/001-graph-clock.md).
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
    realtime priority, gives about 1 us, for less CPU (docs/decisions/002-grid-tick.md). A tick is never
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


def timer_summary(ticks: TickTimer) -> dict[str, Any]:
    """A tick timer's summary with the graph clock's offset (its stamps' frame)."""
    return {**ticks.summary(), "grid_clock_offset_ns": _GRID_OFFSET_NS}


def ns_to_stamp(ns: int, out: Time | None = None) -> Time:
    msg = out if out is not None else Time()
    msg.sec, msg.nanosec = divmod(ns, 1_000_000_000)
    return msg


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def steady_timer(node: Node, period: float, callback: Callable[[], None]) -> Any:
    """A timer on the steady clock. A use_sim_time node's own timers run on /clock, which in
    lockstep stands still while the plant waits: the timers that let it go on must not."""
    return node.create_timer(period, callback, clock=RosClock(clock_type=ClockType.STEADY_TIME))
