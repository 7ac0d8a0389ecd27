"""Timing statistics: exact totals over the run, bounded memory for percentiles."""

from __future__ import annotations

import itertools
import time

import numpy as np

from ehfls_ros.protocol.timing import Stats, TickTimer


def test_stats_keep_exact_totals_and_a_bounded_window():
    s = Stats(size=100)
    values = np.arange(1000, dtype=float)
    for v in values:
        s.add(float(v))
    out = s.summary()
    assert out["count"] == 1000 and out["mean"] == values.mean() and out["max"] == 999.0
    assert out["percentiles_over_last"] == 100
    np.testing.assert_allclose(out["p50"], np.percentile(values[-100:], 50), rtol=1e-12)
    assert s._buf.size == 100  # no growth


def test_tick_timer_counts_overruns_and_rate():
    t = TickTimer(1e-3)
    t.on_grid(0)
    for now_ns in (200_000, 1_200_000, 2_200_000, 4_400_000, 5_400_000):
        t.tick(now_ns)
    assert t.overruns == 1 and t.ticks == 5
    np.testing.assert_allclose(t.mean_rate(), 4 / 0.0052, rtol=1e-9)
    np.testing.assert_allclose(t.summary()["lateness_s"]["max"], 0.4e-3, rtol=1e-9)
    assert t.summary()["stalls"] == []  # 2.2 ms is an overrun, not a stall
    np.testing.assert_allclose(t.tick(10_400_000), 0.004, rtol=1e-9)  # stood still 4 ms
    (stall,) = t.summary()["stalls"]
    np.testing.assert_allclose(stall["length_s"], 0.005, rtol=1e-9)
    np.testing.assert_allclose(stall["ended_at"], 0.0104, rtol=1e-12)  # when, on that clock


class _SleepingExecutor:
    """Stands in for the executor: no events, so every wait is a sleep for its timeout."""

    def __init__(self) -> None:
        self.waits: list[float] = []

    def spin_once(self, timeout_sec: float) -> None:
        self.waits.append(timeout_sec)
        time.sleep(timeout_sec)


def test_nodes_of_a_process_share_one_grid_tick_called_in_order_never_early():
    from ehfls_ros.ros.clock import (
        grid_now_ns,
        reset_shared_ticks,
        shared_grid_tick,
        spin_once_on_grid,
    )

    reset_shared_ticks()
    calls: list[tuple[str, int]] = []
    period_ns = 1_000_000
    origin = grid_now_ns() + 3_456_789
    created = grid_now_ns()
    cancel_source = shared_grid_tick(1e-3, origin, 1.0,
                                     lambda: calls.append(("source", grid_now_ns())))
    cancel_plant = shared_grid_tick(1e-3, origin, 0.0,
                                    lambda: calls.append(("plant", grid_now_ns())))
    executor = _SleepingExecutor()
    end = origin + 20 * period_ns
    while grid_now_ns() < end:
        spin_once_on_grid(executor, 0.1)
    names = [name for name, _ in calls]
    assert names[:4] == ["plant", "source", "plant", "source"]
    assert names.count("plant") == names.count("source")
    # the grid is origin + m period for every m, so it ticks before the origin too; a late
    # tick (a loaded machine) skips instants: only a loose lower bound on the count
    assert 10 <= names.count("plant") <= 24
    instants = [(t - origin) // period_ns for name, t in calls if name == "plant"]
    assert instants[0] >= (created - origin) // period_ns
    # a tick before its instant would fall in the instant before it, ticked already
    assert all(b > a for a, b in itertools.pairwise(instants)), "early or repeated ticks"
    assert max(executor.waits) <= 1e-3 + 1e-9  # never waits past the next tick
    cancel_source()
    cancel_plant()
    calls.clear()
    spin_once_on_grid(executor, 0.002)  # nothing on the grid: just the executor's wait
    assert not calls and executor.waits[-1] == 0.002


def test_the_graph_clock_is_the_monotonic_clock_at_the_launchers_offset():
    import os
    import subprocess
    import sys

    probe = ("import time; from ehfls_ros.ros.clock import grid_now_ns; "
             "a = time.monotonic_ns(); g = grid_now_ns(); b = time.monotonic_ns(); "
             "print(g - a, g - b)")
    env = {**os.environ, "EHFLS_CLOCK_OFFSET_NS": "123456789"}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=env, timeout=60)
    from_before, from_after = (int(v) for v in done.stdout.split())
    assert from_after <= 123456789 <= from_before, done.stderr  # monotonic + the offset


def test_the_monitor_counts_missing_stamps_between_samples_and_before_sample_0():
    from ehfls_ros.protocol.monitor import StampGaps as _StampGaps

    ms = 1_000_000
    lockstep = _StampGaps(ms, first_ns=0)
    for k in range(13, 20):  # the first 13 never came (seen once in a two-rig lockstep test)
        lockstep.seen(k * ms)
    assert lockstep.missing == 13
    realtime = _StampGaps(ms, first_ns=None)  # sample 0's stamp unknown: from the first
    for k in (5, 6, 7, 10, 11, 11, 12):  # a gap of two, a repeat
        realtime.seen(5_000_000_000 + k * ms)
    assert realtime.missing == 2
