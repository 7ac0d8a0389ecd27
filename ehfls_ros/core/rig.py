"""The load side of the rig: load cylinder, servo-valve, force sensor, A/D and D/A.

Continuous model: eqs. (1)-(7) of the paper (docs/model.md). The integrated state is
``[x_fp, v, P_L, s, s_dot]`` with ``s`` the spool position expressed in volts; the force is the
algebraic output F = k_f dz(x_fp + x_ex) (eq. (6), dz the joint-clearance dead band, the
identity on the ideal preset). Within one sample the disturbance cylinder's motion is the
Taylor polynomial x_ex(tau) = x + v tau + a tau^2 / 2 of its state at the sample start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from .params import RigParams
from .valve import flow_gain, load_flow, quantize


class DisturbanceMotion(NamedTuple):
    """True motion of the disturbance cylinder at a sample instant (m, m/s, m/s^2)."""

    position: float
    velocity: float
    acceleration: float


class LoadMeasurement(NamedTuple):
    """What the load side's A/D delivers at a sample instant (SI units): force (N, + pushes
    the specimen), position and velocity of the load piston (m, m/s), load pressure P_L =
    P_A - P_B and the chamber pressures P_A, P_B (Pa), NaN where the load side has the
    load-pressure transducer alone (the paper's model)."""

    force: float
    position: float
    velocity: float
    pressure: float
    pressure_a: float = math.nan
    pressure_b: float = math.nan


def paper_rhs(t: float, x: Sequence[float], u: Sequence[float], params: RigParams) -> list[float]:
    """Eq. (7) with the valve (2), (4), (45): x = [F, v, P_L], u = [valve voltage, xdot_ex].

    The paper's model exactly (no spool dynamics, friction or clearance), used to verify the
    integrator in :class:`LoadRig`.
    """
    cyl = params.load_cylinder
    force, vel, pl = x[0], x[1], x[2]
    kq = flow_gain(params.valve)
    q = load_flow(u[0], pl, cyl.supply_pressure, kq)
    c = 4.0 * cyl.bulk_modulus / cyl.total_volume
    return [
        params.sensor_stiffness * (vel + u[1]),
        (pl * cyl.piston_area - cyl.viscous_damping * vel - force) / cyl.moving_mass,
        c * (q - cyl.piston_area * vel - cyl.leakage_coefficient * pl),
    ]


State5 = tuple[float, float, float, float, float]
Deriv5 = Callable[[float, float, float, float, float, float], tuple[float, ...]]


def rk4_steps(deriv: Deriv5, y: State5, h: float, n: int) -> State5:
    """``n`` classical RK4 steps of size ``h`` for a 5-state system ``deriv(tau, *y)``."""
    x, v, p, s, sd = y
    tau = 0.0
    hh, h6 = 0.5 * h, h / 6.0
    for _ in range(n):
        k1 = deriv(tau, x, v, p, s, sd)
        k2 = deriv(tau + hh, x + hh * k1[0], v + hh * k1[1], p + hh * k1[2], s + hh * k1[3],
                   sd + hh * k1[4])
        k3 = deriv(tau + hh, x + hh * k2[0], v + hh * k2[1], p + hh * k2[2], s + hh * k2[3],
                   sd + hh * k2[4])
        k4 = deriv(tau + h, x + h * k3[0], v + h * k3[1], p + h * k3[2], s + h * k3[3],
                   sd + h * k3[4])
        x += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        v += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        p += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        s += h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        sd += h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        tau += h
    return (x, v, p, s, sd)


def dead_band(x: float, half_width: float) -> float:
    if x > half_width:
        return x - half_width
    if x < -half_width:
        return x + half_width
    return 0.0


class SecondOrderDifferentiator:
    """Filtered differentiator s w^2 / (s^2 + 2 zeta w s + w^2), Tustin with prewarping.

    How the A/D front end turns an LVDT position into a velocity; a real rig does the same.
    """

    def __init__(self, cutoff_hz: float, sample_time: float, damping: float = math.sqrt(0.5)):
        w = 2.0 * math.pi * cutoff_hz
        k = w / math.tan(w * sample_time / 2.0)  # prewarped bilinear constant
        a0 = k * k + 2.0 * damping * w * k + w * w
        self._b0 = w * w * k / a0
        self._b2 = -self._b0
        self._a1 = (2.0 * w * w - 2.0 * k * k) / a0
        self._a2 = (k * k - 2.0 * damping * w * k + w * w) / a0
        self._x1 = self._x2 = self._y1 = self._y2 = 0.0

    def reset(self, position: float, velocity: float = 0.0) -> None:
        self._x1 = self._x2 = position
        self._y1 = self._y2 = velocity

    def __call__(self, x: float) -> float:
        y = self._b0 * x + self._b2 * self._x2 - self._a1 * self._y1 - self._a2 * self._y2
        self._x2, self._x1 = self._x1, x
        self._y2, self._y1 = self._y1, y
        return y


class NoiseSource:
    """Seeded standard-normal numbers drawn in blocks (one generator per channel)."""

    BLOCK = 4096

    def __init__(self, seed: Sequence[int]):
        self._rng = np.random.default_rng(list(seed))
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self.BLOCK).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


class LoadRig:
    """Load cylinder + servo-valve + force sensor + converters, stepped one sample at a time."""

    def __init__(self, params: RigParams, seed: int = 0):
        self.params = params
        self.seed = seed
        cyl = params.load_cylinder
        fx = params.effects
        self._dt = params.integration.sample_time
        self._h = self._dt / params.integration.substeps
        self._n = params.integration.substeps
        self._kq = flow_gain(params.valve)
        self._kf = params.sensor_stiffness
        self._area = cyl.piston_area
        self._mass = cyl.moving_mass
        self._ps = cyl.supply_pressure
        self._c_hyd = 4.0 * cyl.bulk_modulus / cyl.total_volume
        self._spool = fx.spool_dynamics
        wn = 2.0 * math.pi * params.valve.spool_natural_frequency
        self._wn2 = wn * wn
        self._2zwn = 2.0 * params.valve.spool_damping_ratio * wn
        self._half_gap = 0.5 * fx.clearance if fx.joint_clearance else 0.0
        self._fc = fx.coulomb_friction if fx.friction else 0.0
        self._vs = fx.coulomb_velocity_scale
        self._b_extra = fx.extra_viscous_damping if fx.friction else 0.0
        phase_rng = np.random.default_rng([seed, 71])
        self._phase_b, self._phase_c = [float(p) for p in phase_rng.uniform(0, 2 * np.pi, 2)]
        self._phase_beta = float(np.random.default_rng([seed, 72]).uniform(0, 2 * np.pi))
        # beta_e's drift amplitude, 0 where it is off (none, or no time-varying parameters)
        self._beta_var = fx.bulk_modulus_variation if fx.time_varying_parameters else 0.0
        self._beta_period = fx.bulk_modulus_period
        self._noise = [NoiseSource([seed, 100 + i]) for i in range(3)]
        sens = params.sensors
        self._vel_filter = SecondOrderDifferentiator(sens.velocity_filter_cutoff, self._dt)
        self.t = 0.0
        self.x = self.v = self.p = self.s = self.sd = 0.0
        self._x_ex = 0.0
        self.leak_factor = 1.0  # an injected leak (core/faults.py) multiplies C_t
        self.has_chambers = False  # chamber pressure transducers (the hifi load side has them)

    # -- parameters the controllers do not know -------------------------------------------
    def true_damping(self, t: float) -> float:
        fx = self.params.effects
        return self._drift(self.params.load_cylinder.viscous_damping, fx.damping_variation,
                           fx.damping_period, self._phase_b, t)

    def true_leakage(self, t: float) -> float:
        fx = self.params.effects
        return self._drift(self.params.load_cylinder.leakage_coefficient, fx.leakage_variation,
                           fx.leakage_period, self._phase_c, t)

    def bulk_modulus_factor(self, t: float) -> float:
        """beta_e at ``t`` over its nominal value (1.0 exactly without a variation)."""
        if self._beta_var == 0.0:
            return 1.0
        return 1.0 + self._beta_var * math.sin(2.0 * math.pi * t / self._beta_period
                                               + self._phase_beta)

    def _drift(self, nominal: float, amplitude: float, period: float, phase: float,
               t: float) -> float:
        if not self.params.effects.time_varying_parameters:
            return nominal
        return nominal * (1.0 + amplitude * math.sin(2.0 * math.pi * t / period + phase))

    # -- state ---------------------------------------------------------------------------
    def reset(self, dist: DisturbanceMotion, force: float = 0.0, t: float = 0.0) -> None:
        """Start at rest with the sensor carrying ``force`` (the clearance taken up if any)."""
        self.t = t
        gap = math.copysign(self._half_gap, force) if force != 0.0 else 0.0
        self.x = force / self._kf + gap - dist.position
        self.v = 0.0
        self.p = force / self._area
        self.s = self.sd = 0.0
        self._x_ex = dist.position
        self._vel_filter.reset(self.x)

    def true_force(self, x_ex: float | None = None) -> float:
        x_ex = self._x_ex if x_ex is None else x_ex
        return self._kf * dead_band(self.x + x_ex, self._half_gap)

    def state(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.v, self.p, self.s, self.sd)

    def measure(self) -> LoadMeasurement:
        """Sample the transducers at the current instant (after :meth:`advance`)."""
        sens, fx = self.params.sensors, self.params.effects
        force = self.true_force()
        pos, pres = self.x, self.p
        if fx.sensor_noise:
            force += sens.force.noise_std * self._noise[0]()
            pos += sens.position.noise_std * self._noise[1]()
            pres += sens.pressure.noise_std * self._noise[2]()
        if fx.adc_quantization:
            force = quantize(force, sens.force.full_scale, sens.force.bits)
            pos = quantize(pos, sens.position.full_scale, sens.position.bits)
            pres = quantize(pres, sens.pressure.full_scale, sens.pressure.bits)
        if fx.adc_quantization or fx.sensor_noise:
            vel = self._vel_filter(pos)
        else:
            vel = self.v
        return LoadMeasurement(force, pos, vel, pres)

    def advance(self, u: float, dist: DisturbanceMotion) -> None:
        """Integrate one sample with valve voltage ``u`` held (after the D/A)."""
        b = self.true_damping(self.t) + self._b_extra
        ct = self.true_leakage(self.t) * self.leak_factor
        xe0, ve0, ae0 = dist.position, dist.velocity, dist.acceleration
        kf, area, mass, ps, kq = self._kf, self._area, self._mass, self._ps, self._kq
        chyd = self._c_hyd if self._beta_var == 0.0 else \
            self._c_hyd * self.bulk_modulus_factor(self.t)
        gap, fc, vs = self._half_gap, self._fc, self._vs
        spool, wn2, zw = self._spool, self._wn2, self._2zwn
        h = self._h
        sqrt, tanh = math.sqrt, math.tanh

        def deriv(tau: float, x: float, v: float, p: float, s: float, sd: float) -> tuple[float, ...]:
            d = x + xe0 + ve0 * tau + 0.5 * ae0 * tau * tau
            if d > gap:
                force = kf * (d - gap)
            elif d < -gap:
                force = kf * (d + gap)
            else:
                force = 0.0
            fr = fc * tanh(v / vs) if fc else 0.0
            acc = (p * area - b * v - force - fr) / mass
            drive = s if spool else u
            # load_flow() inlined: this is the innermost loop of every simulation
            if drive > 0.0:
                drop = ps - p
            elif drive < 0.0:
                drop = ps + p
            else:
                drop = 0.0
            q = kq * drive * (sqrt(drop) if drop >= 0.0 else -sqrt(-drop))
            pd = chyd * (q - area * v - ct * p)
            if spool:
                return (v, acc, pd, sd, wn2 * (u - s) - zw * sd)
            return (v, acc, pd, 0.0, 0.0)

        self.x, self.v, self.p, self.s, self.sd = rk4_steps(
            deriv, (self.x, self.v, self.p, self.s, self.sd), h, self._n
        )
        self.t += self._dt

    def set_disturbance_position(self, x_ex: float) -> None:
        """The disturbance cylinder's true position at the new sample instant."""
        self._x_ex = x_ex



def dac_output(u: float, params: RigParams) -> float:
    """What the D/A puts on the valve for a commanded ``u``: saturated, quantized on the rig."""
    limit = params.valve.max_voltage
    if not math.isfinite(u):
        return 0.0
    u = limit if u > limit else (-limit if u < -limit else u)
    if params.effects.dac_quantization:
        u = quantize(u, limit, params.sensors.dac_bits)
    return u
