"""Timing statistics: exact totals over the run, bounded memory for percentiles."""

from __future__ import annotations

import time

import numpy as np

from ehfls_ros.nodes.timing import Stats, TickTimer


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
    for now in (0.0, 0.001, 0.002, 0.0042, 0.0052):
        t.tick(now)
    assert t.overruns == 1 and t.ticks == 5
    np.testing.assert_allclose(t.mean_rate(), 4 / 0.0052, rtol=1e-12)


class _FakeTimer:
    def __init__(self) -> None:
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


class _FakeNode:
    """Records the timers made; a real rcl timer is not needed to check the sharing."""

    def __init__(self) -> None:
        self.timers: list[tuple[float, object, _FakeTimer]] = []

    def create_timer(self, period, callback):
        timer = _FakeTimer()
        self.timers.append((period, callback, timer))
        return timer


def test_nodes_of_a_process_share_one_grid_timer_called_in_phase_order():
    from ehfls_ros.nodes.timing import reset_shared_ticks, shared_grid_tick

    reset_shared_ticks()
    node = _FakeNode()
    calls: list[str] = []
    origin = time.time_ns()
    cancel_source = shared_grid_tick(node, 1e-3, origin, 1.0, lambda: calls.append("source"))
    cancel_plant = shared_grid_tick(node, 1e-3, origin, 0.0, lambda: calls.append("plant"))
    assert len(node.timers) == 1  # one timer for both
    period, tick, timer = node.timers[0]
    assert period == 1e-3
    tick()
    assert calls == ["plant", "source"]
    cancel_source()
    tick()
    assert calls == ["plant", "source", "plant"] and not timer.cancelled
    cancel_plant()
    assert timer.cancelled
    shared_grid_tick(node, 1e-3, origin + 1, 0.0, lambda: None)  # another grid: its own timer
    assert len(node.timers) == 2


def test_a_grid_timer_is_created_on_a_grid_instant():
    from ehfls_ros.nodes.timing import create_grid_timer

    node = _FakeNode()
    created: list[int] = []
    node.create_timer = lambda period, cb: created.append(time.time_ns())  # type: ignore[method-assign]
    origin = time.time_ns() + 123_456
    for _ in range(3):  # loose bound (shared machine); a phase left to chance fails 7 in 8
        create_grid_timer(node, 1e-3, origin, 0.25, lambda: None)
    offsets = [(c - origin - 250_000) % 1_000_000 for c in created]
    assert max(offsets) < 500_000, f"created {offsets} ns after its grid instants"
