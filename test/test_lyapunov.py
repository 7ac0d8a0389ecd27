"""V-dot along the ideal closed loop equals what docs/controllers.md derives (and is <= bound).

At sampled states of an ideal-preset run, the command is computed from the exact state and
held; V(x, t, theta_hat, xi) is differentiated numerically along the true continuous
dynamics (plant, disturbance cylinder, reference, adaptive laws) and compared with

  V_dot = -k1 z1^2 - k2 z2^2 / c2 - k3 z3^2 / (c2 c3)
          - z1 R1 - z2 R2 / c2 - z3 R3 / (c2 c3) + z3 k_f jerk_ex / (c2 c3),

the only term the law cannot cancel being the disturbance jerk (unmeasured). For the tanh
robust terms z R >= 0, so V_dot <= -W(z) + |z3 k_f jerk| / (c2 c3). abc_beta's
identification of theta_5 and theta_6 adds sum theta~ iota / gamma (iota its identification
rates), which dissipates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehfls_ros.core.controllers import Backstepping, BacksteppingGains, ControlSample
from ehfls_ros.core.simulator import ClosedLoop, make_from_config
from ehfls_ros.core.valve import load_flow

# Residuals measured with the correct law are ~3e-7 of the scale (numerical differentiation);
# the tolerance 1e-5 leaves a 30x margin and still catches any dropped term of the law.
# Adaptation fast enough that estimates and fuzzy weights move by several per cent during
# the check, so every adaptive term of the law is exercised (the tuned rates are far slower).
FAST = dict(rate_theta2=0.025, rate_theta4=0.2, rate_theta5=0.125, rate_theta6=0.2, rate_xi1=0.45,
            rate_xi2=0.1, rate_xi3=0.1, f1=2e5, eps1=300.0)


def _vdot_check(rig, experiment, gains, algorithm):
    # the schema's start gains, not the tuned ones: the check must not depend on tuning
    gains = gains.with_law_gains(algorithm, BacksteppingGains(**FAST))
    ctrl = make_from_config(algorithm, rig, gains)
    assert isinstance(ctrl, Backstepping)
    loop = ClosedLoop(rig, experiment, "random", 5, ctrl)
    cyl, dcyl = rig.load_cylinder, rig.disturbance_cylinder
    kf, area, mass = rig.sensor_stiffness, cyl.piston_area, cyl.moving_mass
    chyd = 4 * cyl.bulk_modulus / cyl.total_volume
    from ehfls_ros.core.valve import flow_gain

    kq = flow_gain(rig.valve)
    nom = ctrl.nom
    true_theta = (nom.theta2, nom.theta4, nom.theta5, nom.theta6)  # ideal preset: true == nominal
    g = ctrl.gains
    w2, w3 = g.c2, g.c2 * g.c3
    checked = 0
    idents = []
    for k in range(400):
        s, d = loop.sense()
        if k % 20 == 10:
            plant, dist = loop.plant, loop.dist
            out = ctrl.law(s)
            u = ctrl._voltage(out.flow, s)
            if abs(u) >= rig.valve.max_voltage * 0.999:
                pytest.fail("saturated at a check point; the check needs an unsaturated state")
            x, v, p = plant.x, plant.v, plant.p
            xe, ve, ae = d.true.position, d.true.velocity, d.true.acceleration
            qe = load_flow(dist.u, dist.p, dcyl.supply_pressure, flow_gain(rig.disturbance_valve))
            pe_dot = 4 * dcyl.bulk_modulus / dcyl.total_volume * (
                qe - dcyl.piston_area * dist.v - dcyl.leakage_coefficient * dist.p)
            jerk = (pe_dot * dcyl.piston_area - dcyl.viscous_damping * ae) / dcyl.moving_mass
            force = kf * (x + xe)
            xdot = (v, (p * area - cyl.viscous_damping * v - force) / mass,
                    chyd * (load_flow(u, p, cyl.supply_pressure, kq) - area * v
                            - cyl.leakage_coefficient * p))
            rates = np.array([out.theta2_rate, out.theta4_rate, out.theta5_rate, out.theta6_rate])
            xi_rates = out.xi_rates

            def V(h):
                t = s.t + h
                r = [float(a[0]) for a in loop.reference.evaluate(np.array([t]))]
                xx, vv, pp = (x + h * xdot[0], v + h * xdot[1], p + h * xdot[2])
                xe_h = xe + h * ve + 0.5 * h * h * ae
                ve_h, ae_h = ve + h * ae + 0.5 * h * h * jerk, ae + h * jerk
                smp = ControlSample(t, kf * (xx + xe_h), xx, vv, pp, xe_h, ve_h, ae_h, *r)
                th = list(np.array(ctrl.theta) + h * rates)
                xis = ([list(np.asarray(f.xi) + h * np.asarray(xr)) for f, xr in zip(ctrl._fuzzy, xi_rates)]
                       if ctrl.fuzzy else None)
                o = ctrl.law(smp, theta=th, xis=xis)
                return ctrl.lyapunov(o, true_theta, theta=th)

            h = 2e-7
            vdot = (V(h) - V(-h)) / (2 * h)
            W = g.k1 * out.z1**2 + g.k2 * out.z2**2 / w2 + g.k3 * out.z3**2 / w3
            robust = out.z1 * out.r1 + out.z2 * out.r2 / w2 + out.z3 * out.r3 / w3
            jerk_term = out.z3 * kf * jerk / w3
            # abc_beta's identification adds theta~ lambda_term / gamma for theta_5 and theta_6
            ident = ((ctrl.theta[3] - true_theta[3]) * out.theta6_identification / ctrl.gamma[3]
                     + (ctrl.theta[2] - true_theta[2]) * out.theta5_identification / ctrl.gamma[2]
                     if ctrl.stiffness else 0.0)
            claimed = -W - robust + jerk_term + ident
            scale = W + abs(robust) + abs(jerk_term) + abs(ident)
            idents.append((ident, ctrl.theta[3] / true_theta[3] - 1))
            assert math.isclose(vdot, claimed, rel_tol=0, abs_tol=1e-5 * scale), (k, vdot, claimed)
            if not ctrl.fuzzy:
                assert robust >= 0
                assert vdot <= -W + abs(jerk_term) + 1e-5 * scale
            checked += 1
        loop.actuate(ctrl.update(s), d)
    assert checked == 20
    if ctrl.stiffness:  # the identification term dissipates V over the run (per sample it
        # equals -(lambda/gamma_6) theta6~^2 phi^2/(phi^2 + delta) up to the sampling's error)
        assert sum(i for i, _ in idents) < 0, idents
    if ctrl.adaptive:
        moved = np.abs(np.array(ctrl.theta) / np.array(true_theta) - 1)
        assert moved.max() > 0.02, moved
        # theta_6 moves exactly when the law estimates it
        assert (moved[3] > 0.001) == ctrl.stiffness, moved
    if ctrl.fuzzy:
        drift = max(float(np.max(np.abs(np.subtract(f.xi, f.xi0)))) / f.limit for f in ctrl._fuzzy)
        assert drift > 0.02, drift


@pytest.mark.parametrize("algorithm", ["backstepping", "abc", "nafbc", "abc_beta"])
def test_vdot_matches_the_derivation(ideal_rig, experiment, gains, algorithm):
    _vdot_check(ideal_rig, experiment, gains, algorithm)

