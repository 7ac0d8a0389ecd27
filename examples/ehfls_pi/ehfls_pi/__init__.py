"""A PI force law with feedforward from the nominal rig, as an ehfls_ros plugin.

u = kp e + ki int(e) - kvf v_ex + krf dr/dt, e = r - F. The feedforward gains come from the
rig the law is built with (Table 1): the valve's volts per load flow at null, times the flow
that follows the disturbance cylinder (A_p v_ex) and the flow that gives the reference's rate
through the oil and the load cell (A_p / k_f + V_t / (4 beta_e A_p)). Default gains: see
docs/interface.md ("Gains"); measured by bench/gain_margin.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ehfls_ros.core.laws import ControlSample, LawSpec
from ehfls_ros.core.params import RigParams
from ehfls_ros.core.schema import param, validate_fields
from ehfls_ros.core.valve import saturate


@dataclass(frozen=True)
class PiGains:
    kp: float = param(3e-5, "V/N", "proportional gain on the force error r - F", 0.0, 1e-3)
    ki: float = param(3e-4, "V/(N s)", "integral gain on the force error", 0.0, 1.0)
    feedforward: float = param(1.0, "1", "share of the model's feedforward of the "
                               "disturbance velocity and the reference rate", 0.0, 2.0)

    def __post_init__(self) -> None:
        validate_fields(self)


class Pi:
    algorithm = "pi"

    def __init__(self, rig: RigParams, gains: PiGains):
        c, v = rig.load_cylinder, rig.valve
        volts_per_flow = v.max_voltage / (v.rated_flow * math.sqrt(c.supply_pressure
                                                                   / v.rated_pressure_drop))
        self.kvf = gains.feedforward * volts_per_flow * c.piston_area  # V s/m
        self.krf = gains.feedforward * volts_per_flow * (  # V s/N
            c.piston_area / rig.sensor_stiffness + c.total_volume / (4.0 * c.bulk_modulus
                                                                     * c.piston_area))
        self.g, self.dt, self.umax = gains, rig.integration.sample_time, v.max_voltage
        self.integral = 0.0  # N s

    def _p_and_feedforward(self, s: ControlSample) -> float:
        return self.g.kp * (s.ref - s.force) - self.kvf * s.dist_velocity + self.krf * s.ref_d1

    def activate(self, sample: ControlSample | None, previous_command: float) -> None:
        """Bumpless: the integral starts where the first output is the previous command."""
        self.integral = 0.0
        if sample is not None and self.g.ki > 0.0:
            self.integral = (previous_command - self._p_and_feedforward(sample)) / self.g.ki

    def update(self, sample: ControlSample) -> float:
        e = sample.ref - sample.force
        u = self._p_and_feedforward(sample) + self.g.ki * (self.integral + e * self.dt)
        if abs(u) < self.umax:  # anti-windup: the integral holds while the valve saturates
            self.integral += e * self.dt
        return saturate(u, self.umax)


LAW = LawSpec("pi", PiGains, Pi, "PI on the force error with model feedforward (example "
              "plugin)", {"kp": (1e-6, 1e-4), "ki": (1e-6, 1e-2), "feedforward": (0.5, 1.5)},
              label="PI + FF")
