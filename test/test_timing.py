"""Timing statistics: exact totals over the run, bounded memory for percentiles."""

from __future__ import annotations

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
