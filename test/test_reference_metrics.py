"""Reference derivatives, disturbance profiles and metrics against hand-computed values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ehfls_ros.core.disturbance import DisturbanceProfileParams, PositionProfile
from ehfls_ros.core.errors import SignalError
from ehfls_ros.core.metrics import RunningMetrics, compute_metrics
from ehfls_ros.core.reference import Reference, ReferenceParams


def _check_derivatives(ref, t, rtol=1e-5):
    h = 1e-6
    a, up, dn = ref.evaluate(t), ref.evaluate(t + h), ref.evaluate(t - h)
    for i in range(3):
        numeric = (up[i] - dn[i]) / (2 * h)
        scale = np.max(np.abs(a[i + 1])) + 1e-12
        assert np.max(np.abs(numeric - a[i + 1])) / scale < rtol, i


@pytest.mark.parametrize("kind", ["sine", "chirp", "random"])
def test_reference_derivatives_are_consistent(kind):
    ref = Reference(ReferenceParams(kind=kind), seed=3)
    _check_derivatives(ref, np.linspace(0.013, 4.7, 301))


def test_paper_sine_values():
    r, r1, _, _ = Reference(ReferenceParams()).evaluate(np.array([0.0, 1 / 60]))
    np.testing.assert_allclose(r, [0.0, 5000.0], atol=1e-9)
    np.testing.assert_allclose(r1[0], 5000 * 2 * np.pi * 15, rtol=1e-12)


def test_csv_reference(tmp_path):
    t = np.linspace(0, 1, 201)
    path = tmp_path / "ref.csv"
    np.savetxt(path, np.c_[t, 1000 * np.sin(2 * np.pi * 2 * t)], delimiter=",",
               header="time,force")
    ref = Reference(ReferenceParams(kind="csv", csv_file=str(path)))
    r, r1, _, _ = ref.evaluate(np.array([0.125, 0.25]))
    np.testing.assert_allclose(r, [1000.0, 0.0], atol=0.5)
    np.testing.assert_allclose(r1[1], -1000 * 4 * np.pi, rtol=1e-3)
    _check_derivatives(ref, np.linspace(0.1, 0.9, 41) + 1.3e-3, rtol=1e-4)  # off the knots


def test_bad_csv_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("0,1\n0.1,oops\n")
    with pytest.raises(SignalError, match=r"bad\.csv"):
        Reference(ReferenceParams(kind="csv", csv_file=str(bad)))
    with pytest.raises(SignalError, match="cannot read"):
        Reference(ReferenceParams(kind="csv", csv_file=str(tmp_path / "missing.csv")))


def test_disturbance_profiles_match_the_paper():
    rnd = PositionProfile(DisturbanceProfileParams(), seed=1)
    x, _, _ = rnd.evaluate(np.arange(0, 10, 1e-3))
    np.testing.assert_allclose(np.max(np.abs(x)), 1e-3, rtol=1e-3)  # 1 mm peak per period
    spec = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(x.size, 1e-3)
    assert spec[f > 10.05].max() < 1e-6 * spec.max()  # nothing above 10 Hz
    h = 1e-6
    np.testing.assert_allclose((rnd.evaluate(np.array([1 + h]))[0] - rnd.evaluate(np.array([1 - h]))[0]) / (2 * h),
                               rnd.evaluate(np.array([1.0]))[1], rtol=1e-5)
    again = PositionProfile(DisturbanceProfileParams(), seed=1).evaluate(np.array([2.5]))[0]
    np.testing.assert_array_equal(again, rnd.evaluate(np.array([2.5]))[0])
    other = PositionProfile(DisturbanceProfileParams(), seed=2).evaluate(np.array([2.5]))[0]
    assert other[0] != again[0]
    step = PositionProfile(DisturbanceProfileParams(scenario="step", amplitude=5e-4))
    xs = step.evaluate(np.array([0.1, 0.3, 0.6, 0.8]))[0]
    np.testing.assert_allclose(xs, [5e-4, -5e-4, 5e-4, -5e-4])


def test_the_sine_profile_has_its_analytic_derivatives():
    p = PositionProfile(DisturbanceProfileParams(scenario="sine", amplitude=5e-4,
                                                 sine_frequency=12.0))
    t = np.linspace(0.0, 0.3, 301)
    x, v, a = p.evaluate(t)
    np.testing.assert_allclose(x, 5e-4 * np.sin(2 * np.pi * 12.0 * t), rtol=0, atol=1e-15)
    h = 1e-6
    up, dn = p.evaluate(t + h), p.evaluate(t - h)
    np.testing.assert_allclose((up[0] - dn[0]) / (2 * h), v, rtol=0, atol=1e-6 * np.max(np.abs(v)))
    np.testing.assert_allclose((up[1] - dn[1]) / (2 * h), a, rtol=0, atol=1e-6 * np.max(np.abs(a)))
    np.testing.assert_array_equal(p.evaluate_samples(10, 5, 1e-3)[0], p.evaluate(np.arange(10, 15) * 1e-3)[0])


def test_sampled_multisine_from_one_fft_agrees_with_the_sum_of_sines():
    """The sampled path (one inverse FFT per period) against the direct sum, over more than
    a period, for the disturbance profile and the random reference, and the fallback when
    the period is not a whole number of samples."""
    rnd = PositionProfile(DisturbanceProfileParams(), seed=3)
    t = np.arange(9000, 12500) * 1e-3
    for fast, direct in zip(rnd.evaluate_samples(9000, 3500, 1e-3), rnd.evaluate(t)):
        np.testing.assert_allclose(fast, direct, rtol=0, atol=1e-12 * np.max(np.abs(direct)))
    ref = Reference(ReferenceParams(kind="random", offset=100.0, random_period=2.0), seed=3)
    t = np.arange(1500, 4500) * 1e-3
    for fast, direct in zip(ref.evaluate_samples(1500, 3000, 1e-3), ref.evaluate(t)):
        np.testing.assert_allclose(fast, direct, rtol=0, atol=1e-12 * np.max(np.abs(direct)))
    odd = PositionProfile(DisturbanceProfileParams(random_period=2.0005), seed=3)
    for fast, direct in zip(odd.evaluate_samples(10, 20, 1e-3), odd.evaluate(np.arange(10, 30) * 1e-3)):
        np.testing.assert_array_equal(fast, direct)


def test_metrics_against_hand_computed_values():
    t = np.arange(10) * 1e-3
    ref = np.zeros(10)
    force = np.array([9, 9, 1, -2, 2, -1, 0, 3, -4, 0], float)
    u = np.array([0, 0, 1, 1, 10, 10, -10, 2, 2, 2], float)
    m = compute_metrics(t, ref, force, u, max_voltage=10.0, settle_time=2e-3)
    e = -force[2:]
    np.testing.assert_allclose(m.rmse, np.sqrt(np.mean(e**2)), rtol=1e-12)
    assert m.rmse == pytest.approx(np.sqrt(35 / 8))
    assert m.peak_error == 4.0
    np.testing.assert_allclose(m.iae, 13 * 1e-3, rtol=1e-12)
    assert m.peak_command == 10.0
    assert m.saturation_fraction == pytest.approx(3 / 8)
    assert m.chattering == pytest.approx((0 + 9 + 0 + 20 + 12 + 0 + 0) / 7 / 1e-3)
    assert m.samples == 8 and m.window_start == pytest.approx(2e-3)
    run = RunningMetrics(settle_time=2e-3)
    for ti, fi in zip(t, force):
        run.add(ti, 0.0, fi)
    assert run.count == 8 and run.peak == 4.0
    np.testing.assert_allclose(run.rmse, m.rmse, rtol=1e-12)


def test_metrics_reject_an_empty_window():
    with pytest.raises(ValueError, match="settle"):
        compute_metrics(np.arange(3.0), np.zeros(3), np.zeros(3), np.zeros(3), 10.0, 5.0)


def test_step_reference():
    p = dataclasses.replace(ReferenceParams(), kind="step", amplitude=2000.0, step_time=0.2)
    r = Reference(p).evaluate(np.array([0.1, 0.2, 0.3]))[0]
    np.testing.assert_array_equal(r, [0.0, 2000.0, 2000.0])


STEPPED = {"stepped_frequencies": (4.0, 25.0, 7.3), "stepped_periods": (2, 5, 3)}
STARTS = (0.0, 0.5, 0.7, 0.7 + 3 / 7.3)  # s: each dwell's start, and the end


def test_a_stepped_sine_reference_dwells_whole_periods_in_turn_continuously():
    ref = Reference(ReferenceParams(kind="stepped_sine", amplitude=1000.0, offset=5.0, **STEPPED))
    freqs = STEPPED["stepped_frequencies"]
    for i, f in enumerate(freqs):  # each dwell is its own sine, from a zero of it
        t = np.linspace(STARTS[i], STARTS[i + 1], 97, endpoint=False)[1:]
        r = ref.evaluate(t)
        np.testing.assert_allclose(r[0], 5.0 + 1000.0 * np.sin(2 * np.pi * f * (t - STARTS[i])),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(r[1], 1000.0 * 2 * np.pi * f * np.cos(2 * np.pi * f * (
            t - STARTS[i])), rtol=1e-12, atol=1e-9)
        _check_derivatives(ref, t[1:-1])
    # continuous at the switches (the slope steps), the offset from the end on
    edges = np.array(STARTS)
    for side in (-1e-9, 1e-9):
        np.testing.assert_allclose(ref.evaluate(edges + side)[0], 5.0, rtol=0, atol=1e-3)
    after = ref.evaluate(np.array([STARTS[-1], STARTS[-1] + 1.0]))
    np.testing.assert_array_equal(after[0], [5.0, 5.0])
    assert not np.any(np.concatenate(after[1:]))


def test_a_stepped_sine_of_one_frequency_is_the_sine_to_the_bit():
    t = np.arange(2000) * 1e-3  # 20 periods of 10 Hz
    one = Reference(ReferenceParams(kind="stepped_sine", amplitude=1000.0,
                                    stepped_frequencies=(10.0,), stepped_periods=(20,)))
    sine = Reference(ReferenceParams(kind="sine", amplitude=1000.0, frequency=10.0))
    for a, b in zip(one.evaluate(t), sine.evaluate(t)):
        np.testing.assert_array_equal(a, b)
    p = PositionProfile(DisturbanceProfileParams(scenario="stepped_sine", amplitude=5e-4,
                                                 stepped_frequencies=(10.0,),
                                                 stepped_periods=(20,)))
    q = PositionProfile(DisturbanceProfileParams(scenario="sine", amplitude=5e-4,
                                                 sine_frequency=10.0))
    for a, b in zip(p.evaluate(t), q.evaluate(t)):
        np.testing.assert_array_equal(a, b)


def test_the_stepped_sine_profile_has_its_analytic_derivatives_and_rests_after():
    p = PositionProfile(DisturbanceProfileParams(scenario="stepped_sine", amplitude=5e-4,
                                                 **STEPPED))
    for i, f in enumerate(STEPPED["stepped_frequencies"]):
        t = np.linspace(STARTS[i], STARTS[i + 1], 50, endpoint=False)[2:-2]
        x, v, a = p.evaluate(t)
        np.testing.assert_allclose(x, 5e-4 * np.sin(2 * np.pi * f * (t - STARTS[i])), rtol=0,
                                   atol=1e-15)
        h = 1e-7
        up, dn = p.evaluate(t + h), p.evaluate(t - h)
        np.testing.assert_allclose((up[0] - dn[0]) / (2 * h), v, rtol=0,
                                   atol=1e-6 * np.max(np.abs(v)))
        np.testing.assert_allclose((up[1] - dn[1]) / (2 * h), a, rtol=0,
                                   atol=1e-6 * np.max(np.abs(a)))
    rest = p.evaluate(np.array([STARTS[-1], 5.0]))
    assert not np.any(np.concatenate(rest))


@pytest.mark.parametrize("schedule, says", [
    ({"stepped_frequencies": (10.0, 20.0), "stepped_periods": (3,)}, "one whole number of periods"),
    ({"stepped_frequencies": (), "stepped_periods": ()}, "at least one frequency"),
    ({"stepped_frequencies": (0.0,), "stepped_periods": (3,)}, "must be > 0"),
    ({"stepped_frequencies": (600.0,), "stepped_periods": (3,)}, "<= 500 Hz"),
    ({"stepped_frequencies": (10.0,), "stepped_periods": (0,)}, "whole numbers >= 1"),
])
def test_a_bad_stepped_schedule_is_one_clear_error(schedule, says):
    from ehfls_ros.core.errors import ConfigError

    for build in (lambda: ReferenceParams(kind="stepped_sine", **schedule),
                  lambda: DisturbanceProfileParams(scenario="stepped_sine", **schedule)):
        with pytest.raises(ConfigError, match=says) as info:
            build()
        assert "stepped_frequencies/stepped_periods" in str(info.value)
        assert "\n" not in str(info.value)
