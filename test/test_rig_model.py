"""The load-side model against scipy's solve_ivp on eq. (7), and its physical behaviour."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ehfls_ros.core.rig import DisturbanceMotion, LoadRig, dead_band, paper_rhs
from ehfls_ros.core.simulator import simulate


def test_integrator_matches_solve_ivp_on_the_papers_experiment(ideal_rig, experiment, gains):
    # 1 s of the paper's experiment (random disturbance) closed with PID+VF on the ideal
    # preset; replay its command and disturbance motion open loop through eq. (7).
    exp = experiment.with_duration(1.0)
    res = simulate("backstepping", "random", ideal_rig, gains, exp, seed=3)
    tr = res.trace
    dt = ideal_rig.integration.sample_time
    t, u = tr["t"], tr["valve_voltage"]
    xe, ve, ae = tr["dist_position_true"], tr["dist_velocity"], tr["dist_acceleration"]

    def rhs(time, x):
        k = min(int(time / dt + 1e-9), len(t) - 1)
        tau = time - t[k]
        return paper_rhs(time, x, [u[k], ve[k] + ae[k] * tau], ideal_rig)

    # state [F, v, P_L] at t = 0 from the simulator's initial condition (rest, F = 0)
    sol = solve_ivp(rhs, (0.0, t[-1]), [tr["force_true"][0], 0.0, 0.0], method="DOP853",
                    t_eval=t, rtol=1e-10, atol=[1e-6, 1e-12, 1e-3], max_step=dt / 4)
    assert sol.success
    err = np.abs(sol.y[0] - tr["force_true"])
    # the plant's force uses the disturbance's true position at each sample, solve_ivp the
    # integrated Taylor polynomial: both agree to well within 0.1 % of 5000 N
    assert err.max() < 5.0, err.max()
    assert np.abs(xe).max() > 1e-4  # the disturbance really moved


def test_rest_is_an_equilibrium(ideal_rig):
    rig = LoadRig(ideal_rig)
    still = DisturbanceMotion(0.0, 0.0, 0.0)
    rig.reset(still)
    for _ in range(100):
        rig.advance(0.0, still)
    np.testing.assert_allclose(rig.state(), 0.0, atol=1e-12)


def test_positive_voltage_raises_the_force(ideal_rig):
    rig = LoadRig(ideal_rig)
    still = DisturbanceMotion(0.0, 0.0, 0.0)
    rig.reset(still)
    for _ in range(20):
        rig.advance(1.0, still)
    assert rig.true_force() > 100.0


def test_clearance_dead_band():
    assert dead_band(5e-6, 10e-6) == 0.0
    np.testing.assert_allclose(dead_band(15e-6, 10e-6), 5e-6, rtol=1e-12)
    np.testing.assert_allclose(dead_band(-15e-6, 10e-6), -5e-6, rtol=1e-12)


def test_rig_preset_parameters_vary_slowly(real_rig):
    rig = LoadRig(real_rig, seed=1)
    b = np.array([rig.true_damping(t) for t in np.linspace(0, 60, 601)])
    nominal = real_rig.load_cylinder.viscous_damping
    amp = real_rig.effects.damping_variation
    assert b.min() >= nominal * (1 - amp) - 1e-9 and b.max() <= nominal * (1 + amp) + 1e-9
    assert b.max() - b.min() > nominal * amp  # it does vary
    assert np.max(np.abs(np.diff(b))) < nominal * amp * 2 * np.pi * 0.1 / 30 * 1.01
