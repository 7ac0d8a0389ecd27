"""Controller behaviour: activation without a bump, projection bounds, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ehfls_ros.core import laws
from ehfls_ros.core.controllers import Backstepping, PidVf
from ehfls_ros.core.errors import ControllerError
from ehfls_ros.core.simulator import ClosedLoop, make_from_config, simulate

from .samples import control_sample


@pytest.mark.parametrize("algorithm", laws.names())
def test_activation_continues_from_the_previous_command(ideal_rig, gains, algorithm):
    ctrl = make_from_config(algorithm, ideal_rig, gains)
    s = control_sample()
    ctrl.activate(s, previous_command=1.234)
    u = ctrl.update(s)
    assert u == pytest.approx(1.234, abs=0.01)  # PID: + ki e dt; backstepping: exact


def test_backstepping_blend_decays_to_the_new_law(ideal_rig, gains):
    ctrl = make_from_config("backstepping", ideal_rig, gains)
    s = control_sample()
    ctrl.activate(s, previous_command=3.0)
    first = ctrl.update(s)
    n = round(gains.gains('backstepping').blend_time / ideal_rig.integration.sample_time)
    outs = [ctrl.update(s) for _ in range(n + 5)]
    fresh = make_from_config("backstepping", ideal_rig, gains)
    fresh.activate(None, 0.0)
    assert first == pytest.approx(3.0, abs=1e-12)
    assert outs[-1] == pytest.approx(fresh.update(s), abs=1e-9)
    assert max(abs(a - b) for a, b in zip([first, *outs], outs)) <= abs(3.0 - outs[-1]) / n * 1.01 + 1e-9


def test_pid_anti_windup_stops_integrating_in_saturation(ideal_rig, gains):
    pid = PidVf(ideal_rig, dataclasses.replace(gains.gains('pid_vf'), ki=1.0))
    pid.activate(None, 0.0)
    for _ in range(2000):
        u = pid.update(control_sample(force=0.0, ref=1e5, ref_d1=0.0, dist_velocity=0.0))
    assert u == ideal_rig.valve.max_voltage
    assert pid.integral * pid.gains.ki < 2 * ideal_rig.valve.max_voltage


@pytest.mark.parametrize("algorithm", ["abc", "nafbc", "abc_beta"])
def test_estimates_and_weights_stay_in_their_bounds_with_a_saturated_valve(real_rig, gains,
                                                                          experiment, algorithm):
    # a reference far beyond what the valve can deliver: saturated for seconds, with every
    # adaptation at 100 %/s at the reference signals
    fast = gains.with_gains(algorithm, **{name: 1.0 for name in (
        "rate_theta2", "rate_theta4", "rate_theta5", "rate_theta6", "rate_xi1", "rate_xi2",
        "rate_xi3")}, identification_rate=1000.0)
    exp = dataclasses.replace(experiment.with_duration(3.0),
                              reference=dataclasses.replace(experiment.reference, amplitude=60000.0))
    ctrl = make_from_config(algorithm, real_rig, fast)
    res = simulate(algorithm, "random", real_rig, fast, exp, seed=2, controller=ctrl)
    assert res.metrics.saturation_fraction > 0.3
    assert isinstance(ctrl, Backstepping)
    for est, (lo, hi) in zip(ctrl.theta, ctrl.bounds):
        assert lo <= est <= hi
    for f in ctrl._fuzzy:
        assert max(abs(x) for x in f.xi) <= f.limit
    assert np.all(np.isfinite(res.trace["command"]))


def test_unknown_algorithm_is_a_clear_error(ideal_rig, gains):
    with pytest.raises(ControllerError, match="unknown algorithm 'lqr'"):
        laws.build("lqr", ideal_rig, gains.gains("pid_vf"))


def test_closed_loop_never_applies_nan(ideal_rig, gains, experiment):
    class Broken:
        algorithm = "broken"

        def activate(self, sample, previous_command):
            pass

        def update(self, sample):
            return math.nan

    loop = ClosedLoop(ideal_rig, experiment, "random", 0, Broken())
    _, d = loop.sense()
    assert loop.actuate(math.nan, d) == 0.0


def test_the_fuzzy_basis_gives_psi_its_derivatives_and_the_weights_sums(real_rig, gains):
    """basis(z, order): psi sums to 1, psi' and psi'' are psi's z-derivatives (central
    differences), and value, slope, curvature are xi^T psi, xi^T psi', xi^T psi'' summed in
    index order, to the bit (0 beyond ``order``)."""
    law = make_from_config("nafbc", real_rig, gains)
    assert isinstance(law, Backstepping)
    rng = np.random.default_rng(5)
    for term in law._fuzzy:
        term.xi = type(term.xi)(rng.uniform(-1.0, 1.0, len(term.xi)) * term.limit)
        eps = term.sigma
        for z in (-3.7 * eps, -0.2 * eps, 0.0, 0.45 * eps, 2.9 * eps, 40.0 * eps):
            full = [list(v) for v in term.basis(z, 2)]
            # each order's psi, and order 1's psi', are order 2's to the bit
            assert list(term.basis(z, 0)[0]) == full[0]
            assert [list(v) for v in term.basis(z, 1)[:2]] == full[:2]
            # the weights' rate, and its sum along psi
            out = term.xi_rate(0.3 * eps, term.basis(z, 0)[0], term.rate_buffer())
            total = 0.0
            for r, p in zip(out, full[0]):
                total += r * p
            assert term.rate_along == total
            for order in (0, 1, 2):
                psi, dpsi, ddpsi = (list(v) for v in term.basis(z, order))
                got = (term.value, term.slope, term.curvature)
                assert sum(psi) == pytest.approx(1.0, rel=1e-12)
                want = []
                for vals in (psi, dpsi, ddpsi):
                    total = 0.0
                    for w, p in zip(term.xi, vals):
                        total += w * p
                    want.append(total)
                assert got == tuple(want[:order + 1]) + (0.0,) * (2 - order)
                assert len(dpsi) == (len(psi) if order >= 1 else 0)
                assert len(ddpsi) == (len(psi) if order >= 2 else 0)
                if order == 2 and abs(z) < 10 * eps:
                    h = 1e-4 * eps
                    up, down = (list(term.basis(z + dz, 0)[0]) for dz in (h, -h))
                    assert dpsi == pytest.approx([(a - b) / (2 * h) for a, b in zip(up, down)],
                                                 rel=1e-5, abs=1e-9 / eps)
                    centre = list(term.basis(z, 0)[0])
                    assert ddpsi == pytest.approx(
                        [(a - 2 * c + b) / (h * h) for a, c, b in zip(up, centre, down)],
                        rel=1e-3, abs=1e-5 / eps ** 2)


@pytest.mark.parametrize("sets", [3, 7, 31])  # the schema's ends and the default
def test_the_basis_gaussians_from_their_ratios_are_the_direct_form_to_a_few_ulp(
        real_rig, gains, sets):
    """psi from the nearest centre's 1 and the ratios outward: against psi worked out in
    50-digit decimals from the same centres, within 8 units in the last place of 1 (the
    direct exp per set, in doubles, is within 4 here); z far out on either side gives the
    nearest set 1; a z that is not finite gives NaN everywhere."""
    from decimal import Decimal, localcontext

    law = make_from_config("nafbc", real_rig, gains.with_gains("nafbc", fuzzy_sets=sets))
    assert isinstance(law, Backstepping)
    rng = np.random.default_rng(11)
    for term in law._fuzzy:
        eps, centres = term.sigma, list(term.centres)
        n = len(centres)
        zs = np.concatenate([rng.uniform(-1.2 * n, 1.2 * n, 400) * eps / 2,
                             (np.arange(n) - (n - 1) / 2 + 0.5) * eps,  # midway: ties
                             [0.0, -0.0, 1e-300, 1e6 * eps, -1e6 * eps]])
        worst = 0.0
        for z in zs:
            psi = list(term.basis(float(z), 0)[0])
            with localcontext() as ctx:
                ctx.prec = 50
                d = [(Decimal(float(z)) - Decimal(c)) / Decimal(eps) for c in centres]
                m = min(x * x for x in d)
                g = [(-(x * x - m) / 2).exp() for x in d]
                exact = [float(v / sum(g)) for v in g]
            worst = max(worst, max(abs(a - b) for a, b in zip(psi, exact)))
        assert worst <= 8 * 2.0 ** -52, f"psi off the exact by {worst:.3g}"
        assert term.basis(1e6 * eps, 0)[0][n - 1] == 1.0
        assert term.basis(-1e6 * eps, 0)[0][0] == 1.0
        for z in (math.nan, math.inf, -math.inf):
            assert all(math.isnan(p) for p in term.basis(z, 2)[0])


def test_the_fuzzy_weights_advance_by_the_rate_their_last_evaluation_made(real_rig, gains):
    """update() steps each term's weights to xi + dt xi_dot, clipped to the bound, with
    the xi_dot of its own evaluation (the law's output): law() alone moves nothing (rates
    of 1e-3 1/s: the tuned gains adapt none)."""
    adapting = gains.with_gains("nafbc", rate_xi1=1e-3, rate_xi2=1e-3, rate_xi3=1e-3)
    law = make_from_config("nafbc", real_rig, adapting)
    assert isinstance(law, Backstepping)
    s = control_sample(force=2e4, ref=2.5e4, velocity=0.01, pressure=5e6)
    before = law.fuzzy_weights
    law.law(s)
    assert law.fuzzy_weights == before
    out = law.law(s)
    rates = [list(r) for r in out.xi_rates]
    law.update(s)
    for f, xi0, rate in zip(law._fuzzy, before, rates):
        want = [min(max(w + law.dt * r, -f.limit), f.limit) for w, r in zip(xi0, rate)]
        assert list(f.xi) == want
    assert law.fuzzy_weights != before


def test_the_law_at_given_weights_changes_nothing_and_rejects_a_wrong_count(real_rig, gains):
    """law(s, xis=...) evaluates at the given fuzzy weights and restores the law's own; at
    its own weights it is law(s) to the bit; a term given more or fewer weights than it has
    sets is a clear error that leaves the weights as they were."""
    law = make_from_config("nafbc", real_rig, gains)
    assert isinstance(law, Backstepping)
    s = control_sample()
    own = law.fuzzy_weights
    plain = law.law(s)
    assert law.law(s, xis=own).flow == plain.flow
    other = [[w + 0.1 * law._fuzzy[j].limit for w in ws] for j, ws in enumerate(own)]
    assert law.law(s, xis=other).flow != plain.flow
    assert law.fuzzy_weights == own
    short = [own[0], own[1][:-1], own[2]]
    with pytest.raises(ControllerError, match=r"xis\[1\] has 6 weights; fuzzy term 2 has 7 sets"):
        law.law(s, xis=short)
    assert law.fuzzy_weights == own and law.law(s).flow == plain.flow
