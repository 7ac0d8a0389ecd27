"""Adaptation gains as relative rates, and abc_beta's estimate of theta_6 = 4 beta_e / V_t.

The rates' meaning (docs/controllers.md): an estimate moves by ``rate`` of its nominal value
per second when its regressor signal is at the rig's rating and its step's error equals the
boundary layer; in the law that is a rate proportional to (signal / rating)(z / eps).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from ehfls_ros.core import laws
from ehfls_ros.core.controllers import Backstepping, reference_signals
from ehfls_ros.core.errors import ControllerError
from ehfls_ros.core.mismatch import scaled
from ehfls_ros.core.paper import table2_relative_rates
from ehfls_ros.core.simulator import ClosedLoop, simulate

from .samples import control_sample

RATES = ("rate_theta2", "rate_theta4", "rate_theta5", "rate_theta6", "rate_xi1", "rate_xi2",
         "rate_xi3")


def _law(name, rig, gains):
    ctrl = laws.build(name, rig, gains)
    assert isinstance(ctrl, Backstepping)
    ctrl.activate(None, 0.0)
    return ctrl


@pytest.mark.parametrize("rate", [0.01, 0.3, 7.0])
def test_a_rate_is_the_relative_speed_of_its_estimate(ideal_rig, gains, rate):
    g = dataclasses.replace(gains.gains("abc"), **{name: rate for name in RATES},
                            identification_rate=0.0)
    v_ref, p_ref, q_ref = reference_signals(ideal_rig)
    s = control_sample()
    ctrl = _law("abc_beta", ideal_rig, g)
    out = ctrl.law(s)
    n, z3 = ctrl.nom, out.z3 / g.eps3
    assert out.theta5_rate / n.theta5 == pytest.approx(-rate * s.pressure / p_ref * z3, rel=1e-12)
    q = out.flow - ideal_rig.load_cylinder.piston_area * s.velocity
    assert out.theta6_rate / n.theta6 == pytest.approx(rate * q / q_ref * z3, rel=1e-12)
    abc = _law("abc", ideal_rig, g).law(s)
    assert abc.theta4_rate / n.theta4 == pytest.approx(-rate * s.velocity / v_ref * z3, rel=1e-12)
    # a fuzzy weight at its start: xi_dot / F_j = rate (z_j / eps_j) psi_l
    nafbc = _law("nafbc", ideal_rig, g)
    o = nafbc.law(s)
    psi, _, _ = nafbc._fuzzy[0].basis(o.z1, 0)
    for rate_l, psi_l in zip(o.xi_rates[0], psi):
        assert rate_l / g.f1 == pytest.approx(rate * o.z1 / g.eps1 * psi_l, rel=1e-12)


def test_abc_beta_without_its_theta6_terms_is_abc_with_theta4_fixed(real_rig, gains, experiment):
    exp = experiment.with_duration(1.0)
    g = dataclasses.replace(gains.gains("abc"), rate_theta4=0.0, rate_theta6=0.0,
                            identification_rate=0.0)
    cfg = gains.with_law_gains("abc", g).with_law_gains("abc_beta", g)
    a = simulate("abc", "step", real_rig, cfg, exp, seed=0)
    b = simulate("abc_beta", "step", real_rig, cfg, exp, seed=0)
    assert a.trace["command"].tobytes() == b.trace["command"].tobytes()


def test_an_identification_faster_than_the_sampling_is_refused(ideal_rig, gains):
    g = dataclasses.replace(gains.gains("abc"), identification_rate=2000.0)
    with pytest.raises(ControllerError, match="identification_rate 2000 1/s is above 1/sample_time"):
        laws.build("abc_beta", ideal_rig, g)


def _estimates_after(model, truth, gains, experiment, scenario, seconds, **rates):
    g = dataclasses.replace(gains.gains("abc"), **rates)
    ctrl = _law("abc_beta", model, g)
    loop = ClosedLoop(truth, experiment, scenario, 0, ctrl)
    for _ in range(round(seconds / model.integration.sample_time)):
        s, d = loop.sense()
        loop.actuate(ctrl.update(s), d)
    c = truth.load_cylinder
    stiffness = 4.0 * c.bulk_modulus / c.total_volume
    return ctrl.theta[3] / stiffness, ctrl.theta[2] / (stiffness * c.leakage_coefficient)


@pytest.mark.parametrize("scenario", ["random", "step"])
@pytest.mark.parametrize("factors", [{"bulk_modulus": 0.5}, {"bulk_modulus": 0.5, "leakage": 3.0}])
def test_the_estimates_converge_to_the_plants_on_the_ideal_preset(ideal_rig, gains, experiment,
                                                                 factors, scenario):
    # the controller's model is nominal; the plant has half the bulk modulus (entrained air)
    # and, in the second case, three times the leakage: theta_6's estimate starts 100 % too
    # high, theta_5's 0 % or 33 % too low
    truth = scaled(ideal_rig, factors)
    start5 = 1.0 / factors.get("leakage", 1.0) / 0.5
    theta6, theta5 = _estimates_after(ideal_rig, truth, gains, experiment, scenario, 4.0,
                                      rate_theta6=1e-3, identification_rate=10.0)
    assert math.isclose(theta6, 1.0, rel_tol=0.02), theta6
    # theta_5 (the leakage flow is a few per cent of the flow) converges more slowly
    assert abs(theta5 - 1.0) < 0.5 * abs(start5 - 1.0), theta5


def test_table2_as_relative_rates(real_rig):
    # docs/controllers.md's mapping, by hand: the paper's theta_4 law -gamma_4 e3 x2 at
    # e3 = eps3 / (k_f A/m) and x2 = Q_r / A_p, divided by theta_4 = 4 beta A_p / V_t
    rates = table2_relative_rates(real_rig, (50.0, 5e3, 5e5))
    e3 = 5e5 / (1.9e7 * 1.88e-3 / 530.0)
    assert rates["rate_theta4"] == pytest.approx(2e-11 * e3 * (6.3333e-4 / 1.88e-3)
                                                 / (4 * 1e9 * 1.88e-3 / 3.8e-4), rel=1e-12)
    assert rates["rate_theta5"] == pytest.approx(6e-12 * e3 * 9e6 / (4 * 1e9 * 6.9e-13 / 3.8e-4),
                                                 rel=1e-12)
    assert rates["rate_xi3"] == pytest.approx(150.0 * e3 / 200.0, rel=1e-12)
    assert [round(rates[k], 3) for k in ("rate_theta2", "rate_theta5", "rate_xi1")] == \
        [0.235, 0.055, 0.001]
