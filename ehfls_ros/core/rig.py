"""The load side of the rig: load cylinder, servo-valve, force sensor, A/D and D/A.

Continuous model: eqs. (1)-(7) of the paper (docs/model.md). The integrated state is
``[x_fp, v, P_L, s, s_dot]`` with ``s`` the spool position expressed in volts; the force is the
algebraic output F = k_f dz(x_fp + x_ex) (eq. (6), dz the joint-clearance dead band, the
identity on the ideal preset). Within one sample the disturbance cylinder's motion is the
Taylor polynomial x_ex(tau) = x + v tau + a tau^2 / 2 of its state at the sample start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from librt.vecs import vec
from mypy_extensions import mypyc_attr

from .params import RigParams
from .records import SampleRecord, doubles
from .valve import Converter, finite, flow_gain, load_flow

NOISE_BLOCK: Final = 4096  # numbers a NoiseSource draws at once
# blocks kept per process, by (seed, block index): at most 8 MB, and only a seed's first
# NOISE_KEPT_BLOCKS (16.4 s of a channel): a tuning runs every evaluation on one seed and a
# study every law of a drawn plant on that plant's, the same blocks run after run, whose
# drawing (a generator from its seed, 4096 normals, their conversion) is 0.9 ms of a 2 s
# run's 9-11 ms for the five channels; a long run's later blocks are not met again
NOISE_CACHE_BLOCKS: Final = 256
NOISE_KEPT_BLOCKS: Final = 4
_noise_blocks: dict[tuple[tuple[int, ...], int], vec[float]] = {}


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class DisturbanceMotion(SampleRecord):
    """True motion of the disturbance cylinder at a sample instant (m, m/s, m/s^2)."""

    _fields = ('position', 'velocity', 'acceleration')

    def __init__(self, position: float, velocity: float, acceleration: float) -> None:
        self.position = position
        self.velocity = velocity
        self.acceleration = acceleration


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class LoadMeasurement(SampleRecord):
    """What the load side's A/D delivers at a sample instant (SI units): force (N, + pushes
    the specimen), position and velocity of the load piston (m, m/s), load pressure P_L =
    P_A - P_B and the chamber pressures P_A, P_B (Pa), NaN where the load side has the
    load-pressure transducer alone (the paper's model)."""

    _fields = ('force', 'position', 'velocity', 'pressure', 'pressure_a', 'pressure_b')

    def __init__(self, force: float, position: float, velocity: float, pressure: float,
                 pressure_a: float = math.nan, pressure_b: float = math.nan) -> None:
        self.force = force
        self.position = position
        self.velocity = velocity
        self.pressure = pressure
        self.pressure_a = pressure_a
        self.pressure_b = pressure_b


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


class Rk4System:
    """A 5-state system ``[x, v, p, s, s_dot]`` integrated by classical RK4; a subclass gives
    :meth:`deriv` (what holds over the sample, e.g. the valve command, in its attributes).
    A method, not a callable passed in: compiled, its calls and its fixed-size tuples are
    C calls and C structs, with no Python object per step (docs/performance.md)."""

    def deriv(self, tau: float, x: float, v: float, p: float, s: float, sd: float) -> State5:
        raise NotImplementedError

    def rk4(self, y: State5, h: float, n: int) -> State5:
        """``n`` classical RK4 steps of size ``h`` from ``y``."""
        x, v, p, s, sd = y
        tau = 0.0
        hh, h6 = 0.5 * h, h / 6.0
        for _step in range(n):
            k10, k11, k12, k13, k14 = self.deriv(tau, x, v, p, s, sd)
            k20, k21, k22, k23, k24 = self.deriv(tau + hh, x + hh * k10, v + hh * k11,
                                                 p + hh * k12, s + hh * k13, sd + hh * k14)
            k30, k31, k32, k33, k34 = self.deriv(tau + hh, x + hh * k20, v + hh * k21,
                                                 p + hh * k22, s + hh * k23, sd + hh * k24)
            k40, k41, k42, k43, k44 = self.deriv(tau + h, x + h * k30, v + h * k31,
                                                 p + h * k32, s + h * k33, sd + h * k34)
            x += h6 * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
            v += h6 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
            p += h6 * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
            s += h6 * (k13 + 2.0 * k23 + 2.0 * k33 + k43)
            sd += h6 * (k14 + 2.0 * k24 + 2.0 * k34 + k44)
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

    def filter(self, x: float) -> float:
        """The velocity for the next position ``x``."""
        y = self._b0 * x + self._b2 * self._x2 - self._a1 * self._y1 - self._a2 * self._y2
        self._x2, self._x1 = self._x1, x
        self._y2, self._y1 = self._y1, y
        return y


class NoiseSource:
    """Seeded standard-normal numbers drawn in blocks (one generator per channel); a seed's
    first blocks are shared by every source of that seed in the process (the newest
    NOISE_CACHE_BLOCKS): the same numbers as drawing them anew, which the generator does on
    a block not kept."""

    def __init__(self, seed: Sequence[int]):
        self._seed = tuple(seed)
        self._rng: Any = None  # made at the first block not kept
        self._made = 0  # blocks its generator has drawn
        self._next = 0  # the index of the next block
        self._buf = vec[float]()
        self._i = 0

    def draw(self) -> float:
        """The next number."""
        if self._i >= len(self._buf):
            self._buf = self._block(self._next)
            self._next += 1
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v

    def _block(self, k: int) -> vec[float]:
        key = (self._seed, k)
        got = _noise_blocks.get(key)
        if got is not None:
            return got
        if self._rng is None:  # blocks come in order: this one's generator is behind k
            self._rng = np.random.default_rng(list(self._seed))
        block = vec[float]()
        while self._made <= k:
            block = doubles(self._rng.standard_normal(NOISE_BLOCK))
            if self._made < NOISE_KEPT_BLOCKS:
                _noise_blocks[(self._seed, self._made)] = block
            self._made += 1
        while len(_noise_blocks) > NOISE_CACHE_BLOCKS:  # pop: safe beside another thread
            _noise_blocks.pop(next(iter(_noise_blocks)), None)
        return block


class LoadRig(Rk4System):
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
        self._noise_force = NoiseSource([seed, 100])
        self._noise_pos = NoiseSource([seed, 101])
        self._noise_pres = NoiseSource([seed, 102])
        sens = params.sensors
        # what measure() and advance() read each sample, as plain attributes (compiled: C
        # fields, where the parameter dataclasses' attributes are Python lookups)
        self._noisy = fx.sensor_noise
        self._adc = fx.adc_quantization
        self._varying = fx.time_varying_parameters
        self._b_nominal, self._ct_nominal = cyl.viscous_damping, cyl.leakage_coefficient
        self._b_amp, self._b_period = fx.damping_variation, fx.damping_period
        self._ct_amp, self._ct_period = fx.leakage_variation, fx.leakage_period
        self._sd_force, self._sd_pos = sens.force.noise_std, sens.position.noise_std
        self._sd_pres = sens.pressure.noise_std
        self._adc_force = Converter(sens.force.full_scale, sens.force.bits)
        self._adc_pos = Converter(sens.position.full_scale, sens.position.bits)
        self._adc_pres = Converter(sens.pressure.full_scale, sens.pressure.bits)
        # what holds over the sample being integrated (advance() sets them for deriv())
        self._u = self._b_now = self._ct_now = self._chyd_now = 0.0
        self._xe0 = self._ve0 = self._ae0 = 0.0
        self._vel_filter = SecondOrderDifferentiator(sens.velocity_filter_cutoff, self._dt)
        self.t = 0.0
        self.x = self.v = self.p = self.s = self.sd = 0.0
        self._x_ex = 0.0
        self.leak_factor = 1.0  # an injected leak (core/faults.py) multiplies C_t
        self.has_chambers = False  # chamber pressure transducers (the hifi load side has them)

    # -- parameters the controllers do not know -------------------------------------------
    def true_damping(self, t: float) -> float:
        return self._drift(self._b_nominal, self._b_amp, self._b_period, self._phase_b, t)

    def true_leakage(self, t: float) -> float:
        return self._drift(self._ct_nominal, self._ct_amp, self._ct_period, self._phase_c, t)

    def bulk_modulus_factor(self, t: float) -> float:
        """beta_e at ``t`` over its nominal value (1.0 exactly without a variation)."""
        if self._beta_var == 0.0:
            return 1.0
        return 1.0 + self._beta_var * math.sin(2.0 * math.pi * t / self._beta_period
                                               + self._phase_beta)

    def _drift(self, nominal: float, amplitude: float, period: float, phase: float,
               t: float) -> float:
        if not self._varying:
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

    def true_force(self) -> float:
        """The specimen's force now (N)."""
        return self._kf * dead_band(self.x + self._x_ex, self._half_gap)

    def state(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.v, self.p, self.s, self.sd)

    def measure(self) -> LoadMeasurement:
        """Sample the transducers at the current instant (after :meth:`advance`)."""
        force = self.true_force()
        pos, pres = self.x, self.p
        if self._noisy:
            force += self._sd_force * self._noise_force.draw()
            pos += self._sd_pos * self._noise_pos.draw()
            pres += self._sd_pres * self._noise_pres.draw()
        if self._adc:
            force = self._adc_force.read(force)
            pos = self._adc_pos.read(pos)
            pres = self._adc_pres.read(pres)
        if self._adc or self._noisy:
            vel = self._vel_filter.filter(pos)
        else:
            vel = self.v
        return LoadMeasurement(force, pos, vel, pres)

    def advance(self, u: float, dist: DisturbanceMotion) -> None:
        """Integrate one sample with valve voltage ``u`` held (after the D/A)."""
        self._u = u
        self._b_now = self.true_damping(self.t) + self._b_extra
        self._ct_now = self.true_leakage(self.t) * self.leak_factor
        self._xe0, self._ve0, self._ae0 = dist.position, dist.velocity, dist.acceleration
        self._chyd_now = self._c_hyd if self._beta_var == 0.0 else \
            self._c_hyd * self.bulk_modulus_factor(self.t)
        self.x, self.v, self.p, self.s, self.sd = self.rk4(
            (self.x, self.v, self.p, self.s, self.sd), self._h, self._n)
        self.t += self._dt

    def deriv(self, tau: float, x: float, v: float, p: float, s: float, sd: float) -> State5:
        """Eqs. (1)-(7) over the sample, the disturbance cylinder's motion as its Taylor
        polynomial from the sample start."""
        d = x + self._xe0 + self._ve0 * tau + 0.5 * self._ae0 * tau * tau
        gap = self._half_gap
        if d > gap:
            force = self._kf * (d - gap)
        elif d < -gap:
            force = self._kf * (d + gap)
        else:
            force = 0.0
        fc = self._fc
        fr = fc * math.tanh(v / self._vs) if fc else 0.0
        area = self._area
        acc = (p * area - self._b_now * v - force - fr) / self._mass
        spool = self._spool
        u = self._u
        drive = s if spool else u
        # load_flow() inlined: this is the innermost loop of every simulation
        ps = self._ps
        if drive > 0.0:
            drop = ps - p
        elif drive < 0.0:
            drop = ps + p
        else:
            drop = 0.0
        q = self._kq * drive * (math.sqrt(drop) if drop >= 0.0 else -math.sqrt(-drop))
        pd = self._chyd_now * (q - area * v - self._ct_now * p)
        if spool:
            return (v, acc, pd, sd, self._wn2 * (u - s) - self._2zwn * sd)
        return (v, acc, pd, 0.0, 0.0)

    def set_disturbance_position(self, x_ex: float) -> None:
        """The disturbance cylinder's true position at the new sample instant."""
        self._x_ex = x_ex



class Dac:
    """The D/A in front of the valve: a command saturated at the valve's rated voltage,
    quantized on the rig (effects.dac_quantization), 0 V for a non-finite one."""

    def __init__(self, params: RigParams):
        self.limit = params.valve.max_voltage
        self.quantized = params.effects.dac_quantization
        self.bits = params.sensors.dac_bits
        self._converter = Converter(self.limit, self.bits)

    def output(self, u: float) -> float:
        """What the D/A puts on the valve for a commanded ``u`` (V)."""
        limit = self.limit
        if not finite(u):
            return 0.0
        u = limit if u > limit else (-limit if u < -limit else u)
        if self.quantized:
            u = self._converter.read(u)
        return u
