"""The higher-fidelity plant (core/hifi.py) against what it must reproduce: the paper's model
in its limit, Merritt's hydraulic natural frequency, the valve's rated flow; and the graph
runs it as offline does."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ehfls_ros.bag import read_signals
from ehfls_ros.core.config import load_controllers, load_experiment
from ehfls_ros.core.errors import ConfigError
from ehfls_ros.core.hifi import HifiLoadRig, load_side
from ehfls_ros.core.mismatch import load_rigs
from ehfls_ros.core.paper import PAPER_ALGORITHMS
from ehfls_ros.core.params import RigParams, load_rig
from ehfls_ros.core.rig import DisturbanceMotion, LoadRig
from ehfls_ros.core.simulator import simulate
from ehfls_ros.core.valve import flow_gain
from ehfls_ros.interface import CHAMBER_TOPICS

from .rosutil import Background, opts, ros_domain


def _hifi(preset: str = "rig", **hifi: object) -> RigParams:
    rig = load_rig(preset).with_plant_model("hifi")
    return dataclasses.replace(rig, hifi=dataclasses.replace(rig.hifi, **hifi))


def _limit(preset: str) -> RigParams:
    """The hifi plant with every element it adds removed: centred chamber volumes, no lines,
    a critically lapped valve without play, return at 0 Pa, an ideal supply, no external
    leakage, the paper's friction only, the paper's integration."""
    rig = load_rig(preset)
    return _hifi(preset, stroke_dependent_volumes=False, line_volume=0.0,
                 external_leakage_fraction=0.0, null_underlap=0.0, spool_travel=2.0,
                 spool_rate=1e6, hysteresis=0.0, return_pressure=0.0, supply_dynamics=False,
                 breakaway_friction=0.0, seal_viscous_friction=0.0,
                 substeps=rig.integration.substeps)


def test_the_plant_model_is_chosen_and_the_design_model_stays_the_papers():
    rigs = load_rigs("rig", plant_model="hifi")
    assert rigs.truth.plant_model == "hifi" and rigs.model.plant_model == "paper"
    assert type(load_side(rigs.truth)) is HifiLoadRig
    assert type(load_side(rigs.model)) is LoadRig
    with pytest.raises(ConfigError, match="plant model must be one of paper, hifi"):
        load_rig("rig").with_plant_model("truth")


def _nrms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


@pytest.mark.parametrize("scenario", ["random", "step"])
@pytest.mark.parametrize("algorithm", PAPER_ALGORITHMS)
def test_in_its_limit_the_hifi_plant_is_the_papers_model(algorithm, scenario):
    """(a) Each of the paper's runs (5 s, the rig preset: its sensors, spool and friction)
    on the paper's model and on the hifi plant in its limit: the force within 0.5 % NRMS
    (the two chamber transducers quantize and add noise where the paper's model has one
    load-pressure transducer); on the ideal preset to rounding."""
    gains, exp = load_controllers(), load_experiment()
    for preset, tol in (("ideal", 1e-9), ("rig", 5e-3)):
        paper = load_rig(preset)
        ref = simulate(algorithm, scenario, paper, gains, exp, 0, model=paper)
        lim = simulate(algorithm, scenario, _limit(preset), gains, exp, 0, model=paper)
        err = _nrms(lim.trace["force"], ref.trace["force"])
        assert err < tol, (preset, err)
    # and not by accident: the hifi plant as configured is not the paper's model
    hifi = simulate(algorithm, scenario, _hifi(), gains, exp, 0, model=paper)
    assert _nrms(hifi.trace["force"], ref.trace["force"]) > 2e-2


def _continuous_eigenvalues(rig: RigParams, x0: float) -> np.ndarray:
    """The linearised hifi load side about rest at piston position ``x0`` (valve at null,
    the specimen unloaded: the disturbance cylinder at -x0, the pressures settled where the
    null leakage balances the seals'), from the one-sample map by central differences:
    lambda = log(z) / dt."""
    plant = HifiLoadRig(rig)
    dist = DisturbanceMotion(-x0, 0.0, 0.0)
    plant.reset(dist)
    plant.x = x0
    for _ in range(5000):
        plant.advance(0.0, dist)
    y0 = np.array(plant.full_state())
    scale = np.array([1e-7, 1e-5, 1e2, 1e2, 1e-4, 1e-2, 1e2])

    def step(y: np.ndarray) -> np.ndarray:
        plant.x, plant.v, plant.pa, plant.pb, plant.s, plant.sd, plant.ps = (float(v) for v in y)
        plant.u_play, plant.t = 0.0, 0.0
        plant.advance(0.0, dist)
        return np.array(plant.full_state())

    base = step(y0)
    jac = np.zeros((7, 7))
    for i in range(7):
        dy = np.zeros(7)
        dy[i] = scale[i]
        jac[:, i] = (step(y0 + dy) - step(y0 - dy)) / (2 * scale[i])
    assert np.allclose(base, y0, rtol=0, atol=1e-6 * np.abs(y0).max())  # at rest
    z = np.linalg.eigvals(jac)
    z = z[np.abs(z) > 1e-12]
    return np.log(z.astype(complex)) / rig.integration.sample_time


@pytest.mark.parametrize("x0", [0.0, 0.04, -0.04])
def test_the_hydraulic_natural_frequency_is_merritts(x0):
    """(b) The complex pair of the linearised load side (centred and at +-40 mm stroke) has
    the natural frequency of Merritt's formula for a double-rod cylinder on a spring load,
    omega_0^2 = (beta_e A^2 (1/V_A + 1/V_B) + k_f) / m, within 2 %."""
    rig = _hifi("ideal")
    plant = HifiLoadRig(rig)
    va, vb = plant.chamber_volumes(x0)
    cyl = rig.load_cylinder
    merritt = math.sqrt((cyl.bulk_modulus * cyl.piston_area ** 2 * (1 / va + 1 / vb)
                         + rig.sensor_stiffness) / cyl.moving_mass)
    lam = _continuous_eigenvalues(rig, x0)
    pair = lam[np.abs(lam.imag) > 10.0]
    assert pair.size == 2, lam
    wn = float(np.abs(pair[0]))
    assert abs(wn / merritt - 1) < 0.02, (wn, merritt)
    if x0:  # the stroke moves it: a centred-volume model would not see it
        centred = _continuous_eigenvalues(rig, 0.0)
        assert abs(float(np.abs(centred[np.abs(centred.imag) > 10.0][0])) / wn - 1) > 0.02


def test_the_valve_passes_its_rated_flow_at_its_rated_drop_and_leaks_at_null():
    """(c) Fully open (u_max) at the rated total drop across the two metering edges
    (Delta P_r = 70 bar, half each), each control port passes Q_r within 1 %; at null with
    both ports at the mean pressure, the valve's null leakage at 210 bar is the 0.6 L/min
    the equivalent underlap stands for (docs/model.md)."""
    rig = _hifi("ideal", return_pressure=0.0)
    plant = HifiLoadRig(rig)
    v, ps = rig.valve, rig.load_cylinder.supply_pressure
    pa, pb = ps - v.rated_pressure_drop / 2, v.rated_pressure_drop / 2  # 35 bar an edge
    qa, qb, qs = plant.valve_flows(v.max_voltage, pa, pb, ps)
    for q in (qa, qb, qs):
        assert abs(q / v.rated_flow - 1) < 0.01, q / v.rated_flow
    assert flow_gain(v) * v.max_voltage * math.sqrt(v.rated_pressure_drop) == pytest.approx(
        v.rated_flow)
    p210 = 210e5
    _, _, leak = plant.valve_flows(0.0, p210 / 2, p210 / 2, p210)
    assert leak * 6e4 == pytest.approx(0.6, rel=0.01)  # L/min


def test_the_supply_sags_under_a_long_high_flow_and_recovers():
    """The pump gives 30 L/min: a valve held open into a moving piston draws more, and P_s
    falls below its setting; closed again, it comes back."""
    rig = _hifi("ideal")
    plant = HifiLoadRig(rig)
    dist = DisturbanceMotion(0.0, 0.0, 0.0)
    plant.reset(dist)
    ps0 = plant.ps
    low = ps0
    for k in range(400):  # the specimen is stiff: open the valve both ways in turn
        plant.advance(10.0 if (k // 50) % 2 == 0 else -10.0, dist)
        low = min(low, plant.ps)
    assert low < ps0 - 0.2e6, low
    for _ in range(3000):
        plant.advance(0.0, dist)
    assert abs(plant.ps - ps0) < 0.05e6, plant.ps


def test_a_precharge_at_or_above_the_supply_is_refused():
    with pytest.raises(ConfigError, match="accumulator_precharge"):
        HifiLoadRig(_hifi(accumulator_precharge=9.5e6))


def test_the_hifi_plant_through_the_lockstep_graph_is_bit_identical_to_offline(tmp_path):
    """(d) As the paper's plant: the graph's plant node builds the same load side."""
    with ros_domain(158):
        res = Background(opts(tmp_path, algorithm="nafbc", scenario="step", seed=1,
                              duration=0.6, plant_model="hifi",
                              bag=str(tmp_path / "bag"))).join()
    rigs = load_rigs("rig", plant_model="hifi")
    off = simulate("nafbc", "step", rigs.truth, load_controllers(),
                   load_experiment().with_duration(0.6), 1, model=rigs.model)
    assert res.stats["plant_sim"]["lockstep_timeouts"] == 0
    rec = np.load(res.out_dir / "metrics.record.npz")
    for key in ("reference", "force", "command"):
        np.testing.assert_array_equal(rec[key], off.trace[key], err_msg=key)
    # the chamber transducers on their topics, as the offline run measured them
    sig = read_signals(tmp_path / "bag")
    for topic in CHAMBER_TOPICS:
        np.testing.assert_array_equal(sig.values[topic]["value"], off.trace[topic], err_msg=topic)
    assert np.all(np.isnan(simulate("nafbc", "step", load_rig("rig"), load_controllers(),
                                    load_experiment().with_duration(0.1), 1).trace["pressure_a"]))
