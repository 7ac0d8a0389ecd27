"""The plant's true parameters apart from the controller's model (core/mismatch.py): the
mismatch reaches the plant and not the controller, offline and through the lockstep graph,
and the bag records both."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.mismatch import (
    UNCERTAIN,
    check_factors,
    load_mismatches,
    load_rigs,
    scaled,
    values,
)
from ehfls_ros.core.simulator import simulate

from .rosutil import Background, opts, ros_domain


def test_a_factor_scales_exactly_its_parameter():
    rig = load_rig("rig")
    out = scaled(rig, {"bulk_modulus": 0.5, "flow_gain": 0.8})
    assert out.load_cylinder.bulk_modulus == rig.load_cylinder.bulk_modulus * 0.5
    assert out.valve.rated_flow == rig.valve.rated_flow * 0.8
    changed = {k for k, v in values(out).items() if v != values(rig)[k]}
    assert changed == {"bulk_modulus", "flow_gain"}
    assert dataclasses.replace(out.load_cylinder, bulk_modulus=rig.load_cylinder.bulk_modulus) \
        == rig.load_cylinder
    assert out.disturbance_cylinder == rig.disturbance_cylinder  # the load side only


def test_a_setting_is_set_to_its_value_not_scaled():
    """A property the model has none of (nominal 0) is given as a value: the command delay
    in whole samples, beta_e's change during a run as its relative amplitude."""
    rig = load_rig("rig")
    out = scaled(rig, {"command_delay": 2.0, "bulk_modulus_drift": 0.3, "late_start": 12.0})
    assert out.effects.command_delay == 2 and isinstance(out.effects.command_delay, int)
    assert out.effects.command_start == 12 and out.effects.bulk_modulus_variation == 0.3
    assert {k for k, v in values(out).items() if v != values(rig)[k]} == {
        "command_delay", "bulk_modulus_drift", "late_start"}
    assert dataclasses.replace(out.effects, command_delay=0, command_start=0,
                               bulk_modulus_variation=0.0) == rig.effects
    case = load_mismatches()["late_command"]
    assert case.apply(rig).effects.command_delay == 1
    assert case.describe().startswith("late_command (command_delay = 1: ")


def test_the_ideal_preset_has_no_delay_and_a_mismatch_on_it_does():
    rig = load_rig("rig")
    delayed = dataclasses.replace(rig, effects=dataclasses.replace(
        rig.effects, command_delay=2, command_start=7))
    ideal = delayed.with_preset("ideal").effects
    assert (ideal.command_delay, ideal.command_start) == (0, 0)
    assert load_rigs("ideal", mismatch_name="late_command").truth.effects.command_delay == 1


def test_beta_e_changes_during_a_run_within_its_amplitude_and_not_without_one():
    from ehfls_ros.core.rig import LoadRig

    rig = load_rig("rig")
    assert {LoadRig(rig, 3).bulk_modulus_factor(t) for t in (0.0, 7.3, 30.0)} == {1.0}
    drift = scaled(rig, {"bulk_modulus_drift": 0.3})
    f = np.array([LoadRig(drift, 3).bulk_modulus_factor(t) for t in np.arange(0.0, 60.0, 0.05)])
    assert f.min() == pytest.approx(0.7, abs=1e-3) and f.max() == pytest.approx(1.3, abs=1e-3)
    # the seed sets its phase; the effects switch (preset ideal) removes it
    assert LoadRig(drift, 4).bulk_modulus_factor(1.0) != LoadRig(drift, 3).bulk_modulus_factor(1.0)
    assert LoadRig(drift.with_preset("ideal"), 3).bulk_modulus_factor(1.0) == 1.0


@pytest.mark.parametrize("factors, match", [
    ({"beta": 0.5}, "unknown parameter 'beta'"),
    ({"mass": float("nan")}, "mass must be a finite number"),
    ({"mass": 0.0}, "mass factor 0.0 outside 0.05-20.0"),
    ({"leakage": True}, "leakage must be a finite number"),
    ({"command_delay": 1.5}, "command_delay must be a whole number of samples, got 1.5"),
    ({"command_delay": 11}, "command_delay 11 outside 0-10"),
    ({"bulk_modulus_drift": 0.95}, "bulk_modulus_drift 0.95 outside 0-0.9"),
])
def test_bad_factors_are_named(factors, match):
    with pytest.raises(ConfigError, match=match):
        check_factors(factors, "test")


def test_every_named_case_has_a_reason_and_makes_a_valid_rig():
    cases = load_mismatches()
    assert {"nominal", "entrained_air", "stiff_specimen", "soft_specimen", "worn_valve",
            "leaking_seals", "heavy_fixture"} <= set(cases)
    for case in cases.values():
        assert case.reason
        assert set(dict(case.factors)) <= set(UNCERTAIN)
        case.apply(load_rig("rig"))


def test_offline_the_mismatch_is_the_plants_and_the_controller_keeps_the_model():
    exp, gains = load_experiment().with_duration(1.0), load_controllers()
    rigs = load_rigs("rig", mismatch_name="entrained_air")
    assert values(rigs.model) == values(load_rig("rig"))
    assert values(rigs.truth)["bulk_modulus"] == 0.5 * values(rigs.model)["bulk_modulus"]
    apart = simulate("backstepping", "step", rigs.truth, gains, exp, 3, model=rigs.model)
    knowing = simulate("backstepping", "step", rigs.truth, gains, exp, 3)
    nominal = simulate("backstepping", "step", rigs.model, gains, exp, 3)
    assert apart.metrics.rmse != knowing.metrics.rmse != nominal.metrics.rmse
    assert apart.metrics.rmse > 2 * nominal.metrics.rmse  # half the stiffness the law expects


def test_through_the_lockstep_graph_the_plant_has_the_truth_and_the_controller_the_model(tmp_path):
    from ehfls_ros.experiments import evaluate_bag, resim_bag

    exp, gains = load_experiment().with_duration(1.0), load_controllers()
    rigs = load_rigs("rig", mismatch_name="entrained_air")
    with ros_domain(163):
        res = Background(opts(tmp_path, algorithm="backstepping", scenario="step", seed=3,
                              duration=1.0, mismatch="entrained_air",
                              bag=str(tmp_path / "bag"))).join()
    record = np.load(res.out_dir / "metrics.record.npz")
    apart = simulate("backstepping", "step", rigs.truth, gains, exp, 3, model=rigs.model)
    knowing = simulate("backstepping", "step", rigs.truth, gains, exp, 3)
    np.testing.assert_array_equal(record["force"], apart.trace["force"])
    np.testing.assert_array_equal(record["command"], apart.trace["command"])
    assert not np.array_equal(record["command"], knowing.trace["command"])
    # the bag says both, and a re-simulation of it takes the recorded truth
    again, sig = resim_bag(tmp_path / "bag", "backstepping")
    assert sig.config["mismatch"] == "entrained_air"
    assert sig.config["mismatch_factors"] == {"bulk_modulus": 0.5}
    assert sig.config["controller_model"]["bulk_modulus"] == values(rigs.model)["bulk_modulus"]
    assert again.metrics.rmse == pytest.approx(evaluate_bag(tmp_path / "bag").metrics.rmse, rel=1e-9)
