"""The five built-in force controllers behind one interface: configure, activate, update.

``pid_vf``       PID with disturbance-velocity feedforward (and reference-rate feedforward).
``backstepping`` the weighted backstepping law of docs/controllers.md, nominal parameters,
                 smooth robust terms F_j tanh(z_j / eps_j) at every step.
``abc``          the same plus the adaptive laws for theta_2, theta_4, theta_5 with projection.
``nafbc``        ``abc`` with adaptive fuzzy systems xi_j^T psi(z_j) in place of the robust terms.
``abc_beta``     ``abc`` that also estimates theta_6 = 4 beta_e / V_t, the hydraulic stiffness
                 (theta_4 = A_p theta_6), by the Lyapunov term and by identification from the
                 sampled pressure equation (composite adaptation).

Every adaptation gain is a relative rate (1/s): :func:`adaptation_gains` turns it into the
gain of the Lyapunov design (docs/controllers.md). The model-based laws compute a load flow
Q and turn it into a voltage by eq. (48).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, NamedTuple, Protocol

from librt.vecs import vec
from mypy_extensions import i64, mypyc_attr

from .errors import ControllerError
from .params import RigParams
from .records import SampleRecord
from .rig import Rk4System, State5
from .schema import param, validate_fields
from .valve import flow_gain, flow_voltage, load_flow, saturate


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class ControlSample(SampleRecord):
    """One sensor sample as the controller sees it, with the reference and its derivatives;
    SI units, every field a float.

    Signs: x is positive in the direction in which the load piston pushes the specimen; the
    force F = k_f (x_L + x_ex) is positive in compression of the load cell, so a positive
    velocity of either cylinder raises it. A positive valve command gives a positive load
    flow, a positive P_L and a positive piston velocity: it drives F up (docs/interface.md).
    On the graph each field comes from a topic of docs/interface.md (named below)."""

    _fields = ('t', 'force', 'position', 'velocity', 'pressure', 'dist_position', 'dist_velocity',
              'dist_acceleration', 'ref', 'ref_d1', 'ref_d2', 'ref_d3', 'pressure_a', 'pressure_b')

    def __init__(self, t: float, force: float, position: float, velocity: float, pressure: float,
                 dist_position: float, dist_velocity: float, dist_acceleration: float, ref: float,
                 ref_d1: float, ref_d2: float, ref_d3: float, pressure_a: float = math.nan,
                 pressure_b: float = math.nan) -> None:
        # s: the sample's instant k * sample_time from the run's start (0 at sample 0); the
        # graph's header.stamp less the run's origin
        self.t = t
        # N: the load cell's force F, + in compression (force: wrench.force.x)
        self.force = force
        # m: the load piston's position x_L from its LVDT, + towards the specimen, 0 at mid
        # stroke (displacement: position[0])
        self.position = position
        # m/s: the load piston's velocity, + towards the specimen, from a filtered
        # differentiator of the LVDT (sensors.velocity_filter_cutoff; displacement: velocity[0])
        self.velocity = velocity
        # Pa: the load pressure P_L = P_A - P_B, + pushes the piston towards the specimen
        # (pressure: fluid_pressure)
        self.pressure = pressure
        # m: the disturbance cylinder's position x_ex from its LVDT, + towards the specimen, so
        # + raises F (disturbance/displacement, joint disturbance_cylinder: position)
        self.dist_position = dist_position
        # m/s: its velocity, + raises F (the same joint's velocity)
        self.dist_velocity = dist_velocity
        # m/s^2: its acceleration from its accelerometer, + as the velocity (the joint's effort)
        self.dist_acceleration = dist_acceleration
        # N: the reference force r, the sign of F (reference: wrench.force.x)
        self.ref = ref
        # N/s: dr/dt (reference: wrench.torque.x)
        self.ref_d1 = ref_d1
        # N/s^2: d^2 r/dt^2 (wrench.torque.y)
        self.ref_d2 = ref_d2
        # N/s^3: d^3 r/dt^3 (wrench.torque.z)
        self.ref_d3 = ref_d3
        # Pa: the chamber pressures P_A (the chamber whose pressure pushes the piston towards the
        # specimen) and P_B, where the plant has the two transducers (plant_model hifi; topics
        # pressure_a, pressure_b); NaN where it has P_L alone (the paper's model)
        self.pressure_a = pressure_a
        self.pressure_b = pressure_b


@dataclass(frozen=True)
class PidVfGains:
    kp: float = param(7e-4, "V/N", "proportional gain on the force error", 0.0, 1.0)
    ki: float = param(2e-3, "V/(N s)", "integral gain", 0.0, 100.0)
    kd: float = param(0.0, "V s/N", "derivative gain (filtered)", 0.0, 1e-2)
    derivative_cutoff: float = param(100.0, "Hz", "first-order filter on the derivative", 1.0, 499.0)
    kvf: float = param(26.0, "V s/m", "feedforward of -(disturbance velocity)", 0.0, 1e4)
    krf: float = param(1.4e-6, "V s/N", "feedforward of the reference rate", 0.0, 1e-3)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class BacksteppingGains:
    k1: float = param(150.0, "1/s", "step-1 gain", 1e-3, 1e5)
    k2: float = param(150.0, "1/s", "step-2 gain", 1e-3, 1e5)
    k3: float = param(150.0, "1/s", "step-3 gain", 1e-3, 1e5)
    c2: float = param(1e3, "1/s^2", "Lyapunov weight and coupling z1-z2", 1e-6, 1e9)
    c3: float = param(1e3, "1/s^2", "Lyapunov weight and coupling z2-z3", 1e-6, 1e9)
    f1: float = param(500.0, "N/s", "robust gain, step 1 (Table 2: F1)", 0.0, 1e9)
    f2: float = param(5e5, "N/s^2", "robust gain, step 2", 0.0, 1e12)
    f3: float = param(5e7, "N/s^3", "robust gain, step 3", 0.0, 1e15)
    eps1: float = param(50.0, "N", "boundary layer of the step-1 robust term", 1e-6, 1e6)
    eps2: float = param(5e3, "N/s", "boundary layer of the step-2 robust term", 1e-6, 1e9)
    eps3: float = param(5e5, "N/s^2", "boundary layer of the step-3 robust term", 1e-6, 1e12)
    rate_theta2: float = param(0.1, "1/s", "adaptation of theta_2 = B/m: its relative rate at "
                               "the reference signals (docs/controllers.md)", 0.0, 1e6)
    rate_theta4: float = param(0.1, "1/s", "adaptation of theta_4 = 4 beta A/V: relative rate "
                               "at the reference signals", 0.0, 1e6)
    rate_theta5: float = param(0.1, "1/s", "adaptation of theta_5 = 4 beta C_t/V: relative rate "
                               "at the reference signals", 0.0, 1e6)
    rate_theta6: float = param(0.1, "1/s", "adaptation of theta_6 = 4 beta/V (abc_beta only): "
                               "relative rate at the reference signals", 0.0, 1e6)
    theta_low: float = param(0.25, "1", "projection: lower bound as a fraction of nominal", 0.0, 1.0)
    theta_high: float = param(4.0, "1", "projection: upper bound as a multiple of nominal", 1.0, 100.0)
    identification_rate: float = param(
        10.0, "1/s", "abc_beta only: rate of theta_6's identification from the sampled pressure "
        "equation (normalised gradient; at most 1/sample_time; 0: the Lyapunov term alone)",
        0.0, 1e6)
    rate_xi1: float = param(1e-3, "1/s", "fuzzy adaptation, step 1: relative rate of the weights "
                            "at an error of one boundary layer (Table 2: phi1)", 0.0, 1e6)
    rate_xi2: float = param(1e-3, "1/s", "fuzzy adaptation, step 2 (Table 2: phi2)", 0.0, 1e6)
    rate_xi3: float = param(1e-3, "1/s", "fuzzy adaptation, step 3 (Table 2: phi3)", 0.0, 1e6)
    fuzzy_sets: int = param(7, "1", "Gaussian fuzzy sets per error (odd)", 3, 31)
    fuzzy_weight_bound: float = param(3.0, "1", "|xi| <= bound * F_j (projection)", 1.0, 100.0)
    fuzzy_leakage: float = param(1.0, "1/s", "sigma-modification pulling xi back to its start", 0.0, 1e3)
    blend_time: float = param(0.1, "s", "bumpless switch: time the command offset decays over", 0.0, 1.0)

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.fuzzy_sets % 2 == 0:
            from .errors import ConfigError

            raise ConfigError("BacksteppingGains.fuzzy_sets must be odd")


class AdaptationGains(NamedTuple):
    """The Lyapunov design's gains for one set of relative rates (docs/controllers.md):
    gamma_i for theta_2, theta_4, theta_5, theta_6 and phi_j for the fuzzy weights."""

    gamma: tuple[float, float, float, float]
    phi: tuple[float, float, float]


def reference_signals(rig: RigParams) -> tuple[float, float, float]:
    """The rig's rating the relative rates refer to: velocity at rated flow Q_r / A_p (m/s),
    the supply pressure P_s (Pa) and the rated flow Q_r (m^3/s)."""
    q = rig.valve.rated_flow
    return q / rig.load_cylinder.piston_area, rig.load_cylinder.supply_pressure, q


def adaptation_gains(rig: RigParams, gains: BacksteppingGains) -> AdaptationGains:
    """gamma_i and phi_j such that an estimate moves by its ``rate_*`` (a fraction of its
    nominal value, or of F_j for fuzzy weights, per second) when its regressor signal is at
    the rig's rating (:func:`reference_signals`) and the error of its step equals that step's
    boundary layer eps_j."""
    n = _Nominal.from_rig(rig)
    g = gains
    v_ref, p_ref, q_ref = reference_signals(rig)
    w2, w3 = g.c2, g.c2 * g.c3
    step3 = n.kf * n.theta1 * g.eps3 / w3  # d theta / dt per unit regressor signal at z3 = eps3
    gamma = (
        g.rate_theta2 * n.theta2 * w2 / (n.kf * v_ref * g.eps2),
        g.rate_theta4 * n.theta4 / (step3 * v_ref),
        g.rate_theta5 * n.theta5 / (step3 * p_ref),
        g.rate_theta6 * n.theta6 / (step3 * q_ref),
    )
    phi = (g.rate_xi1 * g.f1 / g.eps1, g.rate_xi2 * g.f2 * w2 / g.eps2,
           g.rate_xi3 * g.f3 * w3 / g.eps3)
    return AdaptationGains(gamma, phi)


class Controller(Protocol):
    algorithm: str

    def activate(self, sample: ControlSample | None, previous_command: float) -> None: ...

    def update(self, sample: ControlSample) -> float: ...


class CompiledLaw:
    """The base of this package's laws: compiled with the core, the offline loop calls their
    update() directly (a C call through the class's method table), where a plugin's goes
    through Python's call protocol (simulator.run_loop). The same life cycle as any law."""

    algorithm = ""

    def activate(self, sample: ControlSample | None, previous_command: float) -> None:
        raise NotImplementedError

    def update(self, sample: ControlSample) -> float:
        raise NotImplementedError


@dataclass
class _Nominal:
    """Nominal (controller-side) model constants from the rig config."""

    kf: float
    theta1: float
    theta2: float
    theta3: float
    theta4: float
    theta5: float
    theta6: float
    supply_pressure: float

    @classmethod
    def from_rig(cls, rig: RigParams) -> _Nominal:
        c = rig.load_cylinder
        g = 4.0 * c.bulk_modulus / c.total_volume
        return cls(
            kf=rig.sensor_stiffness,
            theta1=c.piston_area / c.moving_mass,
            theta2=c.viscous_damping / c.moving_mass,
            theta3=1.0 / c.moving_mass,
            theta4=g * c.piston_area,
            theta5=g * c.leakage_coefficient,
            theta6=g,
            supply_pressure=c.supply_pressure,
        )


class PidVf(CompiledLaw):
    """PID on the force error with feedforward of the velocity the load piston must have.

    u = kp e + ki int(e) + kd de_f/dt - kvf xdot_ex + krf rdot, e = r - F; in saturation the integrator
    is clamped to the value that puts the output exactly at the limit (anti-windup), and
    :meth:`activate` loads it so that the first output equals the previous command (bumpless).
    """

    algorithm = "pid_vf"

    def __init__(self, rig: RigParams, gains: PidVfGains):
        self.rig = rig
        self.gains = gains
        self.dt = rig.integration.sample_time
        self.umax = rig.valve.max_voltage
        self.integral = 0.0
        self._de = 0.0
        self._e_prev = 0.0  # the error at the last sample (N), once ``_have_prev``
        self._have_prev = False
        self._filter_pole = math.exp(-2.0 * math.pi * gains.derivative_cutoff * self.dt)
        # the gains as plain attributes (compiled: C fields, not dataclass lookups)
        self._kp, self._ki, self._kd = gains.kp, gains.ki, gains.kd
        self._kvf, self._krf = gains.kvf, gains.krf

    def _terms(self, s: ControlSample) -> tuple[float, float, float]:
        e = s.ref - s.force
        if not self._have_prev:
            de = 0.0
        else:
            a = self._filter_pole
            de = a * self._de + (1.0 - a) * (e - self._e_prev) / self.dt
        ff = -self._kvf * s.dist_velocity + self._krf * s.ref_d1
        return e, de, self._kp * e + self._kd * de + ff

    def activate(self, sample: ControlSample | None, previous_command: float) -> None:
        self._de = 0.0
        self._e_prev, self._have_prev = 0.0, False
        self.integral = 0.0
        if sample is not None and self.gains.ki > 0.0:
            _, _, rest = self._terms(sample)
            self.integral = (previous_command - rest) / self.gains.ki

    def update(self, s: ControlSample) -> float:
        ki = self._ki
        e, de, rest = self._terms(s)
        self._de, self._e_prev, self._have_prev = de, e, True
        self.integral += e * self.dt
        u = rest + ki * self.integral
        if ki > 0.0 and abs(u) > self.umax:
            # anti-windup by clamping: the integrator holds exactly what keeps u at the limit
            limit = self.umax if u > 0 else -self.umax
            self.integral = (limit - rest) / ki
            u = limit
        return saturate(u, self.umax)


class _TanhTerm:
    """Robust term R(z) = F tanh(z / eps) and its z-derivatives."""

    def __init__(self, gain: float, eps: float):
        self.gain, self.eps = gain, eps

    def eval(self, z: float) -> tuple[float, float, float]:
        th = math.tanh(z / self.eps)
        d1 = self.gain / self.eps * (1.0 - th * th)
        return self.gain * th, d1, -2.0 / self.eps * th * d1


Vec = vec[float]  # librt's packed array of doubles: compiled, its items are C loads and stores
_NONE: Final[Vec] = vec[float]()  # an order basis() did not compute (never written)
_INV_E: Final = math.exp(-1.0)


class _FuzzyTerm:
    """Adaptive fuzzy system R(z) = xi^T psi(z) (eqs. (36)-(40)).

    ``n`` Gaussian sets with centres at (l - (n-1)/2) eps and width eps; normalised basis psi
    (product inference, singleton fuzzifier, centre-average defuzzifier). The weights start
    at F tanh(centre / eps), the robust term they replace, and adapt by
    xi_dot = phi (z / w) psi(z) - sigma (xi - xi_0), projected onto |xi_l| <= bound F.
    Plain floats: numpy's per-call overhead dominates on vectors this short.
    """

    def __init__(self, gain: float, eps: float, n: int, rate: float, weight: float,
                 bound: float, leakage: float, dt: float):
        half = (n - 1) / 2.0
        self.centres = vec[float]([(i - half) * eps for i in range(n)])
        self.sigma = eps
        self._inv_sigma = 1.0 / eps
        self.xi0 = vec[float]([gain * math.tanh(c / eps) for c in self.centres])
        self.xi = vec[float](self.xi0)
        self.limit = max(bound * gain, 1e-300)
        self.rate, self.weight, self.leakage, self.dt = rate, weight, leakage, dt
        # the weights one sample on at the rate xi_rate() last computed (advance() installs
        # them): made in the pass that makes the rate, a pass and two loads an item fewer
        self._next = vec[float](self.xi0)
        # basis()'s buffers
        zeros = [0.0] * n
        self._g, self._psi = vec[float](zeros), vec[float](zeros)
        self._dpsi, self._ddpsi = vec[float](zeros), vec[float](zeros)
        # what the last basis() and xi_rate() computed at the weights then installed (the
        # law reads them in the same evaluation): R, R', R'' and xi_dot^T psi
        self.value = self.slope = self.curvature = 0.0
        self.rate_along = 0.0

    def reset(self) -> None:
        self.xi = vec[float](self.xi0)
        self._next = vec[float](self.xi0)

    def basis(self, z: float, order: int) -> tuple[Vec, Vec, Vec]:
        """psi(z) and its derivatives in z up to ``order`` (the others empty): the term's
        own buffers, overwritten by its next call. ``value``, ``slope`` and ``curvature``
        are then R(z) = xi^T psi and its z-derivatives at the weights ``xi`` (0 beyond
        ``order``).

        With g_l = exp(-d_l^2 / 2) (:meth:`_gaussians`), d_l = (z - c_l) / sigma and
        S = sum g_l: psi = g / S and the quotient rule for psi' and psi'', with
        a = S' / S and b = S'' / S: psi' = (g' - g a) / S and
        psi'' = (g'' - 2 g' a - g b + 2 g a^2) / S. Loops over vecs allocated once: this
        runs three times per sample, and compiled (mypyc) they stay unboxed floats. Items
        are read through zip(), which mypyc compiles to loads without a bounds check (an
        index checks each: NAFBC's instructions a sample, bench/sim_instructions.py), and
        stored by index. Each value is computed where it is used (d_l, g' and g'' again in
        the pass that makes psi rather than stored and loaded, the weights' sums in that
        pass), and the same operations on the same operands give the same bits. 1 / sigma
        and 1 / S multiply where the quotients divided (140 divisions a sample in the three
        terms; a division takes several times a multiplication's cycles). One pair of loops
        per order, not one pair testing the order per item: on the direct exponentials the
        tests cost NAFBC 528 of its 17 651 instructions a sample (callgrind).
        """
        inv = self._inv_sigma
        centres = self.centres
        xi = self.xi
        g, psi = self._g, self._psi
        self._gaussians(z)
        s = r = 0.0
        i: i64 = 0  # the item a pass stores (its loads come from zip: unchecked, compiled)
        if order == 0:
            for y in g:
                s += y
            inv_s = 1.0 / s
            for y, w in zip(g, xi):
                p = y * inv_s
                psi[i] = p
                r += w * p
                i += 1
            self.value, self.slope, self.curvature = r, 0.0, 0.0
            return psi, _NONE, _NONE
        dpsi = self._dpsi
        sp = rp = 0.0
        if order == 1:
            for y, c in zip(g, centres):
                s += y
                sp += -((z - c) * inv) * inv * y
            inv_s = 1.0 / s
            a = sp * inv_s
            for y, w, c in zip(g, xi, centres):
                yp = -((z - c) * inv) * inv * y
                p = y * inv_s
                dp = (yp - y * a) * inv_s
                psi[i], dpsi[i] = p, dp
                r += w * p
                rp += w * dp
                i += 1
            self.value, self.slope, self.curvature = r, rp, 0.0
            return psi, dpsi, _NONE
        ddpsi = self._ddpsi
        spp = rpp = 0.0
        inv2 = inv * inv
        for y, c in zip(g, centres):
            x = (z - c) * inv
            s += y
            sp += -x * inv * y
            spp += (x * x - 1.0) * inv2 * y
        inv_s = 1.0 / s
        a = sp * inv_s
        b = spp * inv_s
        a2 = 2.0 * a * a
        for y, w, c in zip(g, xi, centres):
            x = (z - c) * inv
            yp = -x * inv * y
            ypp = (x * x - 1.0) * inv2 * y
            p = y * inv_s
            dp = (yp - y * a) * inv_s
            ddp = (ypp - 2.0 * yp * a - y * b + y * a2) * inv_s
            psi[i], dpsi[i], ddpsi[i] = p, dp, ddp
            r += w * p
            rp += w * dp
            rpp += w * ddp
            i += 1
        self.value, self.slope, self.curvature = r, rp, rpp
        return psi, dpsi, ddpsi

    def _gaussians(self, z: float) -> None:
        """g_l = exp(-(d_l^2 - d_j^2) / 2) into the g buffer, d_l = (z - c_l) / sigma and j
        the nearest centre (the common factor exp(-d_j^2 / 2) cancels in psi).

        Two exponentials for the n: g_j is 1, and the ratios go outward from it. The
        centres are one width apart, d_(l+1) = d_l - 1, so g_(l+1) / g_l = exp(d_l - 1/2)
        and each ratio is e^-1 times the one before it (downward exp(-d_l - 1/2) likewise);
        j is d_0 rounded (into 0..n-1), so no ratio exceeds 1 but by a rounding and nothing
        overflows. A z with no nearest centre (d_0 not finite) gives NaN everywhere, as the
        direct form does; where d_l^2 overflows, which gave NaN too, the nearest set is 1.
        psi is the direct form's to a few units in the last place (tested); an exponential
        per set cost NAFBC about 1100 of its 17 650 instructions a sample (callgrind).
        """
        inv = self._inv_sigma
        centres = self.centres
        g = self._g
        n = len(centres)
        d0 = (z - centres[0]) * inv
        if not -math.inf < d0 < math.inf:
            for i in range(n):
                g[i] = math.nan
            return
        t = d0 + 0.5
        j: i64 = 0 if t < 1.0 else (n - 1 if t >= float(n - 1) else i64(t))
        g[j] = 1.0
        x = (z - centres[j]) * inv
        if j + 1 < n:
            y = 1.0
            q = math.exp(x - 0.5)
            for i in range(j + 1, n):
                y *= q
                g[i] = y
                q *= _INV_E
        if j > 0:
            y = 1.0
            q = math.exp(-x - 0.5)
            i = j - 1
            while i >= 0:
                y *= q
                g[i] = y
                q *= _INV_E
                i -= 1

    def rate_buffer(self) -> Vec:
        """A vec for :meth:`xi_rate` to write into (as long as the weights)."""
        return vec[float]([0.0] * len(self.xi0))

    def xi_rate(self, z: float, psi: Vec, out: Vec) -> Vec:
        """The weights' rate at ``z`` (projected), written into ``out`` and returned;
        ``rate_along`` is then its product with ``psi`` (xi_dot^T psi, R's rate through
        its weights, summed in the same pass), and the weights one sample on at that rate
        (clipped to the bound) are ready for :meth:`advance`."""
        k = self.rate * z / self.weight
        lim, leak, dt = self.limit, self.leakage, self.dt
        xi, xi0, nxt = self.xi, self.xi0, self._next
        along = 0.0
        i: i64 = 0
        for w, p, w0 in zip(xi, psi, xi0):
            r = k * p - leak * (w - w0)
            if (w >= lim and r > 0.0) or (w <= -lim and r < 0.0):
                r = 0.0
            out[i] = r
            along += r * p
            x = w + dt * r
            nxt[i] = lim if x > lim else (-lim if x < -lim else x)
            i += 1  # noqa: SIM113 (an i64 counter, a native int compiled; enumerate's is tagged)
        self.rate_along = along
        return out

    def advance(self) -> None:
        """The weights one sample on at the rate the last :meth:`xi_rate` computed (of the
        weights then installed): once after each evaluation, as update() calls it; a second
        call would swap the weights before back in."""
        self.xi, self._next = self._next, self.xi


class _SpoolModel(Rk4System):
    """The servo-valve's second-order spool as a state [s, s_dot, u, 0, 0] (V, V/s, V held)."""

    def __init__(self, wn: float, damping: float):
        self.wn2, self.zw = wn * wn, 2.0 * damping * wn

    def deriv(self, tau: float, x: float, v: float, p: float, s: float, sd: float) -> State5:
        return (v, self.wn2 * (p - x) - self.zw * v, 0.0, 0.0, 0.0)


class _PressureEquation:
    """theta_6 and theta_5 identified from the sampled pressure equation, for abc_beta.

    Over one sample, P_L(k) - P_L(k-1) = theta_6 phi_Q - theta_5 phi_P with
    phi_Q = int Q dt - A_p (x(k) - x(k-1)) and phi_P = int P_L dt: the piston's position (LVDT)
    rather than its differentiated velocity, the load flow of the command actually sent through
    the controller's valve model, its spool lag included (nominal natural frequency and
    damping; none on the ideal preset). In relative parameters (estimate / nominal) the
    regressor is psi = (theta_6,0 phi_Q, -theta_5,0 phi_P) in Pa; the prediction error eps
    drives a normalised gradient step, d(theta/theta_0)/dt = -lambda psi eps / (|psi|^2 + delta),
    delta = (theta_6,0 1e-3 Q_r dt)^2.
    """

    SUBSTEPS = 4

    def __init__(self, rig: RigParams, nominal: _Nominal, rate: float):
        self.rate = rate
        self.dt = rig.integration.sample_time
        self.area = rig.load_cylinder.piston_area
        self.supply = rig.load_cylinder.supply_pressure
        self.kq = flow_gain(rig.valve)
        self.spool = rig.effects.spool_dynamics
        # the spool model is linear: one RK4 substep (core/rig.Rk4System, the plant's
        # integrator) is an affine map of (s, s_dot, u), taken from the unit states
        spool = _SpoolModel(2.0 * math.pi * rig.valve.spool_natural_frequency,
                            rig.valve.spool_damping_ratio)
        h = self.dt / self.SUBSTEPS
        cols = [spool.rk4(unit, h, 1) for unit in
                ((1.0, 0.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0, 0.0))]
        self.step_s = (cols[0][0], cols[1][0], cols[2][0])
        self.step_sd = (cols[0][1], cols[1][1], cols[2][1])
        self.theta5, self.theta6 = nominal.theta5, nominal.theta6
        self.delta = (nominal.theta6 * 1e-3 * rig.valve.rated_flow * self.dt) ** 2
        self.path = [0.0] * (self.SUBSTEPS + 1 if self.spool else 2)
        self.primed = False
        self.reset(0.0)

    def reset(self, command: float) -> None:
        self.s, self.sd = command, 0.0  # spool model at rest at the command
        self.primed = False  # no sample yet: nothing to identify from
        self.pressure = self.position = 0.0

    def advance(self, u: float, sample: ControlSample) -> None:
        """After command ``u`` is sent at ``sample``: the spool's path (V) while it is held,
        written into ``path`` in place."""
        self.pressure, self.position = sample.pressure, sample.position
        self.primed = True
        path = self.path
        if not self.spool:
            path[0] = path[1] = u
            return
        a, b = self.step_s, self.step_sd
        s, sd = self.s, self.sd
        path[0] = s
        for i in range(1, self.SUBSTEPS + 1):
            s, sd = a[0] * s + a[1] * sd + a[2] * u, b[0] * s + b[1] * sd + b[2] * u
            path[i] = s
        self.s, self.sd = s, sd

    def rates_at(self, sample: ControlSample, th5: float, th6: float) -> tuple[float, float]:
        """(theta_5, theta_6) identification rates at ``sample`` (0 before a first sample)."""
        path = self.path
        if not self.primed or self.rate == 0.0:
            return 0.0, 0.0
        p_mean = 0.5 * (sample.pressure + self.pressure)
        m = len(path) - 1
        total = 0.5 * (load_flow(path[0], p_mean, self.supply, self.kq)
                       + load_flow(path[m], p_mean, self.supply, self.kq))
        for i in range(1, m):
            total += load_flow(path[i], p_mean, self.supply, self.kq)
        dt = self.dt
        phi_q = total * dt / m - self.area * (sample.position - self.position)
        phi_p = p_mean * dt
        eps = th6 * phi_q - th5 * phi_p - (sample.pressure - self.pressure)
        psi6, psi5 = self.theta6 * phi_q, -self.theta5 * phi_p
        k = -self.rate * eps / (psi6 * psi6 + psi5 * psi5 + self.delta)
        return self.theta5 * k * psi5, self.theta6 * k * psi6


class LawOutput:
    """Everything one evaluation of the backstepping law computes (for update and for tests).

    A plain class, not a NamedTuple: compiled, it is built with a C call, where a
    NamedTuple's constructor runs as interpreted Python (docs/performance.md)."""

    def __init__(self, flow: float, z1: float, z2: float, z3: float, r1: float, r2: float,
                 r3: float, theta2_rate: float, theta4_rate: float, theta5_rate: float,
                 theta6_rate: float, theta5_identification: float, theta6_identification: float,
                 xi_rates: list[Vec]):
        self.xi_rates = xi_rates
        self.fill(flow, z1, z2, z3, r1, r2, r3, theta2_rate, theta4_rate, theta5_rate,
                  theta6_rate, theta5_identification, theta6_identification)

    def fill(self, flow: float, z1: float, z2: float, z3: float, r1: float, r2: float,
             r3: float, theta2_rate: float, theta4_rate: float, theta5_rate: float,
             theta6_rate: float, theta5_identification: float,
             theta6_identification: float) -> None:
        """Every field but ``xi_rates``, in place (update()'s own output, reused)."""
        self.flow, self.z1, self.z2, self.z3 = flow, z1, z2, z3
        self.r1, self.r2, self.r3 = r1, r2, r3
        self.theta2_rate, self.theta4_rate = theta2_rate, theta4_rate
        self.theta5_rate, self.theta6_rate = theta5_rate, theta6_rate
        # the parts of theta5_rate and theta6_rate from the pressure equation (abc_beta)
        self.theta5_identification = theta5_identification
        self.theta6_identification = theta6_identification


class Backstepping(CompiledLaw):
    """Backstepping force control in the weighted coordinates of docs/controllers.md.

    z1 = F - r, z2 = z1_dot_nom + k1 z1 + R1(z1), z3 = k_f theta1 P_L - N; the closed loop is
    z1' = -k1 z1 - R1 + z2, z2' = -c2 z1 - k2 z2 - R2 + z3, z3' = -c3 z2 - k3 z3 - R3 (nominal),
    so V = z1^2/2 + z2^2/(2 c2) + z3^2/(2 c2 c3) + sum theta~^2/(2 gamma) decreases.
    """

    def __init__(self, rig: RigParams, gains: BacksteppingGains, adaptive: bool, fuzzy: bool,
                 algorithm: str, stiffness: bool = False):
        self.rig = rig
        self.gains = gains
        self.adaptive = adaptive
        self.fuzzy = fuzzy
        self.stiffness = adaptive and stiffness  # theta_6 estimated too
        self.algorithm = algorithm
        self.nom = _Nominal.from_rig(rig)
        self.dt = rig.integration.sample_time
        g = gains
        w = (1.0, g.c2, g.c2 * g.c3)
        self.weights = w
        design = adaptation_gains(rig, gains)
        self.gamma = design.gamma if adaptive else (0.0, 0.0, 0.0, 0.0)
        if self.stiffness:  # theta_4 follows theta_6
            self.gamma = (self.gamma[0], 0.0, self.gamma[2], self.gamma[3])
        else:
            self.gamma = (*self.gamma[:3], 0.0)
        self._tanh = [_TanhTerm(g.f1, g.eps1), _TanhTerm(g.f2, g.eps2), _TanhTerm(g.f3, g.eps3)]
        self._fuzzy = [
            _FuzzyTerm(f, e, g.fuzzy_sets, phi, wj, g.fuzzy_weight_bound, g.fuzzy_leakage,
                       self.dt)
            for f, e, phi, wj in zip(
                (g.f1, g.f2, g.f3), (g.eps1, g.eps2, g.eps3), design.phi, w
            )
        ]
        n = self.nom
        self.bounds = [
            (g.theta_low * t, g.theta_high * t) for t in (n.theta2, n.theta4, n.theta5, n.theta6)
        ]
        # the estimates theta_2, theta_4, theta_5, theta_6, unboxed (``theta``: as a list)
        self._theta = vec[float]([n.theta2, n.theta4, n.theta5, n.theta6])
        self._offset = 0.0
        self._blend_left = 0
        self._blend_total = 1
        self._area = rig.load_cylinder.piston_area
        if self.stiffness and gains.identification_rate * self.dt > 1.0:
            raise ControllerError(f"identification_rate {gains.identification_rate:g} 1/s is "
                                  f"above 1/sample_time = {1.0 / self.dt:g} 1/s")
        self._pressure_eq = _PressureEquation(rig, self.nom, gains.identification_rate)
        # what law() and update() read each sample, as plain attributes (compiled: C fields,
        # where the gains' and the rig's dataclasses are Python lookups)
        self._k1, self._k2, self._k3, self._c2, self._c3 = g.k1, g.k2, g.k3, g.c2, g.c3
        self._umax = rig.valve.max_voltage
        self._gam2, self._gam4, self._gam5, self._gam6 = self.gamma
        self._rated_flow, self._rated_drop = rig.valve.rated_flow, rig.valve.rated_pressure_drop
        self._lo = vec[float]([lo for lo, _ in self.bounds])  # the estimates' projection boxes
        self._hi = vec[float]([hi for _, hi in self.bounds])
        # update()'s law evaluation, filled in place each sample (law() makes a new one)
        self._out = LawOutput(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              self._rate_buffers())

    def _rate_buffers(self) -> list[Vec]:
        """One vec per fuzzy term for its weights' rate (none without fuzzy terms)."""
        return [f.rate_buffer() for f in self._fuzzy] if self.fuzzy else []

    @property
    def theta(self) -> list[float]:
        """The estimates theta_2, theta_4, theta_5, theta_6 (a copy)."""
        return list(self._theta)

    @theta.setter
    def theta(self, values: Sequence[float]) -> None:
        self._theta = vec[float](values)

    # -- life cycle -----------------------------------------------------------------------
    def activate(self, sample: ControlSample | None, previous_command: float) -> None:
        """Reset estimates and fuzzy weights; decay the jump to ``previous_command`` smoothly."""
        n = self.nom
        self._theta = vec[float]([n.theta2, n.theta4, n.theta5, n.theta6])
        for f in self._fuzzy:
            f.reset()
        self._offset, self._blend_left = 0.0, 0
        self._pressure_eq.reset(previous_command)
        if sample is not None and self.gains.blend_time > 0.0:
            u = self._voltage(self.law(sample).flow, sample)
            self._offset = previous_command - u
            self._blend_left = max(1, round(self.gains.blend_time / self.dt))
            self._blend_total = self._blend_left

    # -- the law --------------------------------------------------------------------------
    def _robust(self, j: int, z: float) -> tuple[float, float, float, Vec, Vec]:
        """R_j(z) and, as far as step j needs them (2 - j orders), its z-derivatives."""
        if not self.fuzzy:
            r, rp, rpp = self._tanh[j].eval(z)
            return r, rp, rpp, _NONE, _NONE
        f = self._fuzzy[j]
        psi, dpsi, _ddpsi = f.basis(z, 2 - j)
        return f.value, f.slope, f.curvature, psi, dpsi

    def law(self, s: ControlSample, theta: list[float] | None = None,
            xis: Sequence[Sequence[float]] | None = None) -> LawOutput:
        """Evaluate the law at one sample without changing any state but scratch buffers
        (the terms' basis and next weights, which update() writes anew; ``theta``, ``xis``:
        estimates and fuzzy weights to evaluate it at instead of its own; a term's weights
        as many as its sets)."""
        if xis is None:
            return self._law(s, theta, None)
        given = [vec[float](x) for x in xis]
        for j, (f, w) in enumerate(zip(self._fuzzy, given)):
            if len(w) != len(f.xi0):
                raise ControllerError(f"xis[{j}] has {len(w)} weights; fuzzy term {j + 1} "
                                      f"has {len(f.xi0)} sets")
        saved = [f.xi for f in self._fuzzy]
        try:
            for f, w in zip(self._fuzzy, given):
                f.xi = w
            return self._law(s, theta, None)
        finally:
            for f, own in zip(self._fuzzy, saved):
                f.xi = own

    def _law(self, s: ControlSample, theta: list[float] | None, into: LawOutput | None
             ) -> LawOutput:
        """law() at the terms' own weights, into ``into`` (its xi_rates' buffers included)
        when given."""
        n = self.nom
        if theta is None:
            own = self._theta
            th2, th4, th5, th6 = own[0], own[1], own[2], own[3]
        else:
            th2, th4, th5, th6 = theta
        if self.stiffness:
            th4 = self._area * th6  # theta_4 = A_p theta_6: the piston area is geometry
        kf, t1, t3 = n.kf, n.theta1, n.theta3
        k1, k2, k3, c2, c3 = self._k1, self._k2, self._k3, self._c2, self._c3
        F, v, P = s.force, s.velocity, s.pressure
        ve, ae = s.dist_velocity, s.dist_acceleration
        z1 = F - s.ref
        s1 = kf * (v + ve) - s.ref_d1  # z1_dot (nominal)
        R1, R1p, R1pp, psi1, dpsi1 = self._robust(0, z1)
        z2 = s1 + k1 * z1 + R1
        rho1 = k1 + R1p
        # time derivatives of the fuzzy terms through their adapting weights
        T1 = dT1 = rho1_w = 0.0
        xi_rates = into.xi_rates if into is not None else self._rate_buffers()
        if self.fuzzy:
            f1 = self._fuzzy[0]
            xr1 = f1.xi_rate(z1, psi1, xi_rates[0])
            T1 = f1.rate_along
            # rho1_w = xi_dot^T psi', and d/dt of the weight rate (projection frozen over the
            # instant), in one pass
            kz = f1.rate / f1.weight * s1
            rho1_w = dT1 = 0.0
            for r, p, dp in zip(xr1, psi1, dpsi1):
                rho1_w += r * dp
                if r != 0.0:
                    dT1 += (kz * (p + z1 * dp) - f1.leakage * r) * p
            dT1 += rho1_w * s1
        # (each unused value a name of its own: one `_` for a float and a vec is an object,
        # a float boxed per sample)
        R2, R2p, _r2pp, psi2, _dpsi2 = self._robust(1, z2)
        rho2 = k2 + R2p
        T2 = 0.0
        if self.fuzzy:
            f2 = self._fuzzy[1]
            f2.xi_rate(z2, psi2, xi_rates[1])
            T2 = f2.rate_along
        N = kf * th2 * v + kf * t3 * F - kf * ae + s.ref_d2 - rho1 * s1 - T1 - c2 * z1 - k2 * z2 - R2
        z3 = kf * t1 * P - N
        R3, _r3p, _r3pp, psi3, _dpsi3 = self._robust(2, z3)
        if self.fuzzy:
            self._fuzzy[2].xi_rate(z3, psi3, xi_rates[2])
        w2, w3 = c2, c2 * c3
        # adaptation (eqs. (31)-(33) re-derived, and theta_6): rates before projection
        ident5 = ident6 = 0.0
        if self.stiffness:  # abc_beta: the pressure equation's identification
            ident5, ident6 = self._pressure_eq.rates_at(s, th5, th6)
        if self.adaptive:
            gam2, gam4, gam5 = self._gam2, self._gam4, self._gam5
            th2_rate = self._project(0, th2, -gam2 * kf * v * (z2 / w2 - (th2 - rho1 - rho2)
                                                               * z3 / w3))
            th4_rate = self._project(1, th4, -gam4 * kf * t1 * v * z3 / w3)
            th5_rate = self._project(2, th5, -gam5 * kf * t1 * P * z3 / w3 + ident5)
        else:
            th2_rate = th4_rate = th5_rate = 0.0
        # N_dot with the unknown accelerations replaced by their nominal estimates
        x2dot = t1 * P - th2 * v - t3 * F
        s1dot = kf * (x2dot + ae) - s.ref_d2
        z2dot = s1dot + rho1 * s1 + T1
        rho1dot = R1pp * s1 + rho1_w
        Fdot = kf * (v + ve)
        Ndot = (
            kf * th2_rate * v + kf * th2 * x2dot + kf * t3 * Fdot + s.ref_d3
            - rho1dot * s1 - rho1 * s1dot - dT1 - c2 * s1 - rho2 * z2dot - T2
        )
        flow = (Ndot + kf * t1 * (th4 * v + th5 * P) - c3 * z2 - k3 * z3 - R3) / (kf * t1 * th6)
        th6_rate = self._theta6_rate(flow - self._area * v, z3, th6, ident6)
        if into is None:
            return LawOutput(flow, z1, z2, z3, R1, R2, R3, th2_rate, th4_rate, th5_rate,
                             th6_rate, ident5, ident6, xi_rates)
        into.fill(flow, z1, z2, z3, R1, R2, R3, th2_rate, th4_rate, th5_rate, th6_rate,
                  ident5, ident6)
        return into

    def _project(self, i: int, est: float, rate: float) -> float:
        lo, hi = self._lo[i], self._hi[i]
        if (est >= hi and rate > 0.0) or (est <= lo and rate < 0.0):
            return 0.0
        return rate

    def _clip(self, i: int, x: float) -> float:
        """min(max(x, lo), hi) for estimate ``i``, as the builtins do it (NaN stays NaN)."""
        lo, hi = self._lo[i], self._hi[i]
        y = lo if lo > x else x
        return hi if hi < y else y

    def _theta6_rate(self, flow: float, z3: float, th6: float, ident: float) -> float:
        """theta_6's update (composite): the Lyapunov term gamma_6 k_f theta_1 (Q - A_p v)
        z3 / w3 plus the identification ``ident``, projected; ``flow`` is Q - A_p v, Q the
        load flow delivered (the law's, or the flow of the saturated command)."""
        if not self.stiffness:
            return 0.0
        n = self.nom
        rate = self._gam6 * n.kf * n.theta1 * flow * z3 / (self._c2 * self._c3) + ident
        return self._project(3, th6, rate)

    def lyapunov(self, out: LawOutput, true_theta: tuple[float, float, float, float],
                 theta: list[float] | None = None) -> float:
        """V of docs/controllers.md (without the fuzzy-weight terms) at one law evaluation;
        ``true_theta``: theta_2, theta_4, theta_5, theta_6 of the plant."""
        g = self.gains
        w2, w3 = g.c2, g.c2 * g.c3
        v = 0.5 * out.z1**2 + 0.5 * out.z2**2 / w2 + 0.5 * out.z3**2 / w3
        if self.adaptive:
            est_all = self.theta if theta is None else theta
            for est, true, gam in zip(est_all, true_theta, self.gamma):
                if gam > 0:
                    v += 0.5 * (est - true) ** 2 / gam
        return v

    def _voltage(self, flow: float, s: ControlSample) -> float:
        return flow_voltage(flow, s.pressure, self._rated_flow, self._rated_drop, self._umax,
                            self.nom.supply_pressure)

    def update(self, s: ControlSample) -> float:
        out = self._law(s, None, self._out)
        u = self._voltage(out.flow, s)
        blending = self._blend_left > 0
        if blending:
            u += self._offset * self._blend_left / self._blend_total
            self._blend_left -= 1
            u = saturate(u, self._umax)
        dt = self.dt
        if self.adaptive:
            th6_rate = out.theta6_rate
            if self.stiffness and (blending or abs(u) >= self._umax):
                # the valve delivers the flow of the command sent, not the law's
                delivered = load_flow(u, s.pressure, self.nom.supply_pressure,
                                      self._pressure_eq.kq)
                th6_rate = self._theta6_rate(delivered - self._area * s.velocity, out.z3,
                                             self._theta[3], out.theta6_identification)
            theta = self._theta
            theta[0] = self._clip(0, theta[0] + dt * out.theta2_rate)
            theta[1] = self._clip(1, theta[1] + dt * out.theta4_rate)
            theta[2] = self._clip(2, theta[2] + dt * out.theta5_rate)
            theta[3] = self._clip(3, theta[3] + dt * th6_rate)
            if self.stiffness:
                theta[1] = self._area * theta[3]
                self._pressure_eq.advance(u, s)
        if self.fuzzy:
            for f in self._fuzzy:
                f.advance()
        return u

    @property
    def fuzzy_weights(self) -> list[list[float]]:
        return [list(f.xi) for f in self._fuzzy]
