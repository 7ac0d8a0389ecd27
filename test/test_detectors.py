"""The error detectors (core/detectors.py): each band and time exactly, on synthetic
readings; the faults of the fault table through the offline closed loop; no trip on
healthy drawn plants (bench/detectors.py counts the full study)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.detectors import DETECTORS, DetectorParams, ErrorDetectors, Sensed
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.faults import FAULT_TABLE, Fault
from ehfls_ros.core.mismatch import design_model, scaled
from ehfls_ros.core.robustness import cases, load_uncertainty
from ehfls_ros.core.simulator import simulate

RIG = load_rig("ideal")
DT = RIG.integration.sample_time
KF = RIG.sensor_stiffness
OFF = {"following_time": 0.0, "consistency_time": 0.0, "noise_band": 0.0, "flow_time": 0.0,
       "accel_band": 0.0}


def _only(**kw) -> ErrorDetectors:
    return ErrorDetectors(DetectorParams(**{**OFF, **kw}), RIG)


def _quiet(k: int, force: float = 0.0, ref: float = 0.0, d: float = 0.0, x_ex: float = 0.0,
           acc: float = 0.0) -> Sensed:
    return Sensed(ref, force, d - x_ex, force / RIG.load_cylinder.piston_area, math.nan,
                  math.nan, x_ex, acc)


def test_the_following_error_trips_after_its_time_beyond_its_band_once():
    det = _only(following_band=1000.0, following_time=0.01)  # 10 samples
    trips = [det.step(_quiet(k, force=0.0, ref=1000.5), 0.0) for k in range(30)]
    at = [k for k, t in enumerate(trips) if t]
    assert at == [9] and trips[9][0].source == "following_error"
    assert trips[9][0].value == 1000.5 and trips[9][0].limit == 1000.0
    # back in the band, then out again: a new episode
    assert det.step(_quiet(30, ref=999.0), 0.0) == ()
    later = [det.step(_quiet(31 + k, ref=-1001.0), 0.0) for k in range(10)]
    assert [k for k, t in enumerate(later) if t] == [9] and later[9][0].value == -1001.0


def test_the_load_cell_against_the_lvdts_learns_the_specimen_and_trips_on_an_offset():
    """A specimen 30 % stiffer than the design's is learnt (no trip); an offset of the load
    cell beyond the band trips after consistency_time; the estimate is not updated by it."""
    det = _only(consistency_band=500.0, consistency_time=0.005, consistency_memory=2.0)
    k_true = 1.3 * KF

    def at(k: int, offset: float = 0.0) -> Sensed:
        d = 2e-4 * math.sin(2 * math.pi * 5.0 * k * DT)
        return _quiet(k, force=k_true * d + offset, d=d, x_ex=1e-4 * math.sin(k * DT))

    assert not any(det.step(at(k), 0.0) for k in range(2000))
    trips = [det.step(at(2000 + k, offset=600.0), 0.0) for k in range(200)]
    assert [k for k, t in enumerate(trips) if t] == [4]
    assert trips[4][0].source == "force_consistency" and trips[4][0].value == pytest.approx(600.0, rel=1e-6)


def test_the_residual_noise_trips_beyond_its_band():
    det = _only(noise_band=100.0, noise_window=0.01)
    assert not any(det.step(_quiet(k, force=0.0), 0.0) for k in range(500))
    jumpy = [det.step(_quiet(500 + k, force=300.0 * (-1) ** k), 0.0) for k in range(50)]
    hits = [t[0] for t in jumpy if t]
    assert len(hits) == 1 and hits[0].source == "force_noise" and hits[0].value > 100.0


def _flow_run(det: ErrorDetectors, n: int, delivered: float, x0: float = 0.0
              ) -> tuple[list, float]:
    """The valve held at 1 V (its spool settles within 30 ms) into a cylinder whose
    continuity holds for ``delivered`` times the design valve's steady flow (1: healthy),
    the pressure a constant 1 MPa (all the flow into the piston's motion); the trips and
    the stroke reached."""
    from ehfls_ros.core.valve import flow_gain

    cyl = RIG.load_cylinder
    p = 1e6
    q = delivered * flow_gain(RIG.valve) * 1.0 * math.sqrt(cyl.supply_pressure - p)
    x, out = x0, []
    for _ in range(n):
        x += (q - cyl.leakage_coefficient * p) * DT / cyl.piston_area
        out.append(det.step(Sensed(0.0, 0.0, x, p, math.nan, math.nan, 0.0, 0.0), 1.0))
    return out, x


def test_the_pressure_equation_holds_for_the_design_valve_and_trips_when_half_the_flow_is_lost():
    det = _only(flow_band=0.3, flow_time=0.005, flow_window=0.01, flow_memory=1.0)
    healthy, x = _flow_run(det, 1000, 1.0)
    assert not any(healthy)
    assert det.peaks["pressure_flow"] < 0.05
    lost, _ = _flow_run(det, 100, 0.5, x)
    hits = [(k, t[0]) for k, t in enumerate(lost) if t]
    assert hits and hits[0][1].source == "pressure_flow" and hits[0][1].value > 0.3
    assert hits[0][0] < 20  # the window fills, then flow_time


def test_the_disturbance_lvdt_against_its_accelerometer():
    det = _only(accel_band=5e-5, accel_window=0.02)
    w = 2 * math.pi * 3.0

    def motion(k: int) -> tuple[float, float]:
        t = k * DT
        return 2e-3 * math.sin(w * t), -2e-3 * w * w * math.sin(w * t)

    assert not any(det.step(_quiet(k, d=motion(k)[0], x_ex=motion(k)[0], acc=motion(k)[1]), 0.0)
                   for k in range(1000))
    assert 0.0 < det.peaks["disturbance_consistency"] < 5e-6  # the kernel's discretization
    held = motion(999)[0]
    stuck = [det.step(_quiet(k, d=held, x_ex=held, acc=motion(k)[1]), 0.0)
             for k in range(1000, 1100)]
    hits = [t[0] for t in stuck if t]
    assert hits and hits[0].source == "disturbance_consistency"


def test_a_bad_detector_setting_is_refused_with_its_name():
    with pytest.raises(ConfigError, match="following_band"):
        DetectorParams(following_band=-1.0)
    with pytest.raises(ConfigError, match="flow_action"):
        DetectorParams(flow_action="ignore")


def test_the_fault_table_offline_with_the_default_detectors():
    """Each fault kind of the fault table, 1 s into a 3 s run of pid_vf on the rig: detected
    (by an interlock, a plausibility check or an error detector) within the fault's second,
    at least 16 of the 21; the leak stays within what healthy rigs show (see docs/safety.md)."""
    model = design_model("rig")
    exp = dataclasses.replace(load_experiment(), duration=3.0)
    found = {}
    for target, kind, value in FAULT_TABLE:
        res = simulate("pid_vf", "random", model, load_controllers(), exp, 0, model=model,
                       faults=(Fault(target, kind, value, 1.0, 1.0),))
        found[(target, kind)] = sorted(s for s, k in res.first_trips if 1000 <= k < 2000)
    missed = sorted(k for k, v in found.items() if not v)
    assert len(FAULT_TABLE) - len(missed) >= 16, missed
    assert ("cylinder", "leak") in missed
    # the new detectors are what sees these
    assert "force_consistency" in found[("force", "offset")]
    assert "force_noise" in found[("force", "noise")]
    assert "pressure_flow" in found[("valve", "command_ignored")]
    assert "disturbance_consistency" in found[("disturbance", "stuck")]


def test_no_detector_trips_on_healthy_drawn_plants():
    """A few of the robustness study's drawn plants, every law, both scenarios: no error
    detector trips on a run whose loop follows (bench/detectors.py: the whole study)."""
    from ehfls_ros.core import laws

    model = design_model("rig")
    exp = load_experiment()
    unc = load_uncertainty()
    trips = []
    for algorithm, scenario, draw, factors, seed in cases(laws.names(), ("random", "step"),
                                                          unc, 3, 0):
        truth = scaled(model, factors)
        res = simulate(algorithm, scenario, truth, load_controllers(), exp, seed, model=model)
        if res.metrics.rmse < 2000.0:  # followed: the reference's RMS is 3.5 kN
            trips += [(algorithm, scenario, draw, s) for s in res.trips if s in DETECTORS]
    assert not trips, trips
