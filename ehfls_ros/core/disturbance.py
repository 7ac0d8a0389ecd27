"""The disturbance cylinder: a second hydraulic actuator in its own position servo loop.

It tracks a position profile (the paper's ``random`` and ``step`` scenarios) and its true
motion enters the load side through eq. (6); its sensed motion feeds the controllers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from librt.vecs import vec
from mypy_extensions import mypyc_attr, trait

from .errors import ConfigError
from .params import RigParams
from .records import SampleRecord, doubles
from .rig import DisturbanceMotion, NoiseSource, Rk4System, SecondOrderDifferentiator, State5
from .schema import param, validate_fields
from .signals import Multisine, SteppedSine, multisine, stepped_sine_problem
from .valve import Converter, flow_gain, load_flow, saturate

SCENARIOS = ("random", "step", "none")  # the experiment's scenarios (config/experiment.yaml)
# the profiles the cylinder tracks: the scenarios' and a sine and a stepped sine, which the
# frequency response (core/frequency.py) excites the loop with
PROFILES = (*SCENARIOS, "sine", "stepped_sine")


@dataclass(frozen=True)
class DisturbanceProfileParams:
    scenario: str = param("random", "", "disturbance position profile", choices=PROFILES)
    amplitude: float = param(1e-3, "m", "peak position of the profile", 0.0, 0.04)
    max_frequency: float = param(10.0, "Hz", "highest frequency in the random profile", 0.1, 200.0)
    random_period: float = param(10.0, "s", "period of the random multisine", 0.5, 1000.0)
    step_frequency: float = param(2.0, "Hz", "square-wave frequency of the step profile", 0.01, 100.0)
    sine_frequency: float = param(10.0, "Hz", "frequency of the sine profile, amplitude sin(2 pi "
                                  "f t)", 0.01, 500.0)
    stepped_frequencies: tuple[float, ...] = param(
        (10.0,), "Hz", "stepped_sine: amplitude sin(2 pi f (t - t_i)) at each frequency in "
        "turn, each from a zero of the sine (core/signals.SteppedSine); at rest after the last")
    stepped_periods: tuple[int, ...] = param(
        (10,), "1", "stepped_sine: whole periods at each of stepped_frequencies")

    def __post_init__(self) -> None:
        validate_fields(self)
        problem = stepped_sine_problem(self.stepped_frequencies, self.stepped_periods)
        if problem is not None:
            raise ConfigError(f"{type(self).__name__}.stepped_frequencies/stepped_periods: "
                              f"{problem}")

PROFILE_BLOCK: Final = 1000  # samples of the position profile evaluated at once


class PositionProfile:
    """Seeded position profile x(t) with analytic velocity and acceleration.

    ``random``: a periodic multisine with equal amplitudes at k / random_period for every k up
    to max_frequency, random phases from the seed, scaled so that its peak is the amplitude.
    ``step``: a square wave between +amplitude and -amplitude at step_frequency.
    ``sine``: amplitude sin(2 pi sine_frequency t).
    ``stepped_sine``: amplitude sin(2 pi f_i (t - t_i)), each of stepped_frequencies for its
    stepped_periods in turn (core/signals.SteppedSine).
    """

    def __init__(self, params: DisturbanceProfileParams, seed: int = 0):
        self.params = params
        self.seed = seed
        self._multisine: Multisine | None = None
        self._stepped: SteppedSine | None = None
        if params.scenario == "stepped_sine":
            self._stepped = SteppedSine(params.stepped_frequencies, params.stepped_periods)
        if params.scenario == "random":
            try:
                self._multisine = multisine(
                    params.amplitude, params.max_frequency, params.random_period, [seed, 17]
                )
            except ValueError as exc:
                raise ConfigError(f"disturbance: {exc}") from None

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        p = self.params
        if self._multisine is not None:
            x, v, a, _ = self._multisine.evaluate(t)
            return x, v, a
        if p.scenario == "step":
            phase = np.mod(t * p.step_frequency, 1.0)
            x = np.where(phase < 0.5, p.amplitude, -p.amplitude)
            return x, np.zeros_like(t), np.zeros_like(t)
        if p.scenario == "sine":
            w = 2.0 * math.pi * p.sine_frequency
            s, c = np.sin(w * t), np.cos(w * t)
            return p.amplitude * s, p.amplitude * w * c, -p.amplitude * w * w * s
        if self._stepped is not None:
            s, c, ws = self._stepped.evaluate(t)
            return p.amplitude * s, p.amplitude * ws * c, -p.amplitude * ws * ws * s
        z = np.zeros_like(t)
        return z, z.copy(), z.copy()

    def evaluate_samples(self, start: int, count: int,
                         sample_time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` at t = (start + i) sample_time, i < count (faster for ``random``)."""
        if self._multisine is not None:
            x, v, a, _ = self._multisine.evaluate_samples(start, count, sample_time)
            return x, v, a
        return self.evaluate((start + np.arange(count)) * sample_time)


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class DisturbanceSample(SampleRecord):
    """The disturbance cylinder at a sample instant: true motion and what its sensors give."""

    _fields = ('true', 'position', 'velocity', 'acceleration')

    def __init__(self, true: DisturbanceMotion, position: float, velocity: float,
                 acceleration: float) -> None:
        self.true = true
        self.position = position
        self.velocity = velocity
        self.acceleration = acceleration


@trait
class DisturbanceSource:
    """What the closed loop samples the disturbance cylinder through, once per sample: its
    state now, then one sample on (the actuator, or a recording replayed). A trait, so the
    compiled loop calls it directly."""

    def sample(self) -> DisturbanceSample:
        raise NotImplementedError

    def advance(self) -> None:
        raise NotImplementedError


class DisturbanceActuator(Rk4System, DisturbanceSource):
    """Valve + cylinder + position loop with pressure feedback and feedforward, at 1 kHz.

    The loop computes u = K_p (x_ref - x_meas) + K_P (P_ref - P_L) + v_ref / K_v at each
    sample and holds it
    (its own D/A); the specimen's reaction force is not fed back to this cylinder (the paper's
    model treats x_ex as an exogenous input; docs/model.md).
    """

    def __init__(self, rig: RigParams, profile: PositionProfile, seed: int = 0):
        self.rig = rig
        self.profile = profile
        cyl, valve = rig.disturbance_cylinder, rig.disturbance_valve
        self._dt = rig.integration.sample_time
        self._n = rig.integration.substeps
        self._kq = flow_gain(valve)
        self._area, self._mass, self._ps = cyl.piston_area, cyl.moving_mass, cyl.supply_pressure
        self._b, self._ct = cyl.viscous_damping, cyl.leakage_coefficient
        self._c_hyd = 4.0 * cyl.bulk_modulus / cyl.total_volume
        self._umax = valve.max_voltage
        self._kv = self._kq * math.sqrt(self._ps) / self._area  # no-load velocity gain, m/(s V)
        self._spool = rig.effects.spool_dynamics
        wn = 2.0 * math.pi * valve.spool_natural_frequency
        self._wn2, self._2zwn = wn * wn, 2.0 * valve.spool_damping_ratio * wn
        self._noise_pos = NoiseSource([seed, 200])
        self._noise_acc = NoiseSource([seed, 201])
        self._diff = SecondOrderDifferentiator(rig.sensors.velocity_filter_cutoff, self._dt)
        # what sample() reads each sample, as plain attributes (compiled: C fields)
        fx, sens, servo = rig.effects, rig.sensors, rig.disturbance_servo
        self._noisy, self._adc, self._dac = (fx.sensor_noise, fx.adc_quantization,
                                             fx.dac_quantization)
        self._sd_pos = sens.disturbance_position.noise_std
        self._sd_acc = sens.disturbance_acceleration.noise_std
        self._adc_pos = Converter(sens.disturbance_position.full_scale,
                                  sens.disturbance_position.bits)
        self._adc_acc = Converter(sens.disturbance_acceleration.full_scale,
                                  sens.disturbance_acceleration.bits)
        self._dac_converter = Converter(self._umax, sens.dac_bits)
        self._kp, self._kpf = servo.position_gain, servo.pressure_feedback
        self._vff = servo.velocity_feedforward
        self._k = 0
        self._block_start = -1
        self._block: tuple[vec[float], vec[float], vec[float]] = (  # unboxed: C loads
            vec[float](), vec[float](), vec[float]())
        self.x = self.v = self.p = self.s = self.sd = 0.0
        self.u = 0.0
        self.reset()


    def _reference(self, k: int) -> tuple[float, float, float]:
        start = (k // PROFILE_BLOCK) * PROFILE_BLOCK
        if start != self._block_start:
            x, v, a = self.profile.evaluate_samples(start, PROFILE_BLOCK, self._dt)
            self._block = (doubles(x), doubles(v), doubles(a))
            self._block_start = start
        i = k - start
        return self._block[0][i], self._block[1][i], self._block[2][i]

    def reset(self) -> None:
        self._k = 0
        x0, v0, _ = self._reference(0)
        self.x, self.v, self.p, self.s, self.sd = x0, v0, 0.0, 0.0, 0.0
        self._diff.reset(x0, v0)

    def _accel(self, x: float, v: float, p: float) -> float:
        return (p * self._area - self._b * v) / self._mass

    def sample(self) -> DisturbanceSample:
        """Measure the current instant and compute (and hold) the servo's valve command."""
        acc = self._accel(self.x, self.v, self.p)
        true = DisturbanceMotion(self.x, self.v, acc)
        pos, meas_acc = self.x, acc
        if self._noisy:
            pos += self._sd_pos * self._noise_pos.draw()
            meas_acc += self._sd_acc * self._noise_acc.draw()
        if self._adc:
            pos = self._adc_pos.read(pos)
            meas_acc = self._adc_acc.read(meas_acc)
        vel = self._diff.filter(pos) if (self._noisy or self._adc) else self.v
        x_ref, v_ref, a_ref = self._reference(self._k)
        # the pressure feedback uses the load pressure the reference motion needs as its set
        # point, so it damps the hydraulic mode without a static tracking error
        p_ref = (self._mass * a_ref + self._b * v_ref) / self._area
        u = self._kp * (x_ref - pos) + self._kpf * (p_ref - self.p)
        if self._vff:
            u += v_ref / self._kv
        u = saturate(u, self._umax)
        if self._dac:
            u = self._dac_converter.read(u)
        self.u = u
        return DisturbanceSample(true, pos, vel, meas_acc)

    def advance(self) -> None:
        """Integrate one sample with the held command (RK4, the rig's substeps)."""
        self.x, self.v, self.p, self.s, self.sd = self.rk4(
            (self.x, self.v, self.p, self.s, self.sd), self._dt / self._n, self._n)
        self._k += 1

    def deriv(self, tau: float, x: float, v: float, p: float, s: float, sd: float) -> State5:
        """The cylinder, its valve (and spool) with the held command ``u``."""
        area = self._area
        acc = (p * area - self._b * v) / self._mass
        spool, u = self._spool, self.u
        q = load_flow(s if spool else u, p, self._ps, self._kq)
        pd = self._c_hyd * (q - area * v - self._ct * p)
        if spool:
            return (v, acc, pd, sd, self._wn2 * (u - s) - self._2zwn * sd)
        return (v, acc, pd, 0.0, 0.0)
