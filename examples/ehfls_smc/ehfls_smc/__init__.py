"""A sliding-mode force controller with a boundary layer, as an ehfls_ros plugin.

The force error e = F - r has relative degree three from the valve flow through the model
the paper uses (its parameters nominal, from the rig config the controller is given):

    F_dot   = k_f (v + v_ex)
    F_ddot  = k_f (theta1 P_L - theta2 v - theta3 F + a_ex)
    P_L_dot = theta6 (Q_L - A v - C_t P_L)

The sliding variable s = e_ddot + 2 lam e_dot + lam^2 e puts a double pole at -lam on the
sliding surface. The equivalent control with a reaching law s_dot = -k s - eta sat(s / phi)
gives the load flow Q_L (the disturbance cylinder's jerk, unknown, is the matched
uncertainty the switching term covers); eq. (48)'s inverse of the valve turns it into a
voltage. Inside the boundary layer |s| < phi the switching term is linear, so the command
does not chatter.
"""

from __future__ import annotations

from dataclasses import dataclass

from ehfls_ros.core.laws import ControlSample, LawSpec
from ehfls_ros.core.params import RigParams
from ehfls_ros.core.schema import param, validate_fields
from ehfls_ros.core.valve import saturate, voltage_for_flow


@dataclass(frozen=True)
class SlidingModeGains:
    lam: float = param(150.0, "1/s", "double pole of the sliding surface", 1e-3, 1e5)
    k: float = param(150.0, "1/s", "linear reaching rate", 0.0, 1e5)
    eta: float = param(5e7, "N/s^3", "switching gain", 0.0, 1e15)
    phi: float = param(5e5, "N/s^2", "boundary layer of the switching term", 1e-6, 1e12)
    blend_time: float = param(0.1, "s", "bumpless switch: time the command offset decays over",
                              0.0, 1.0)

    def __post_init__(self) -> None:
        validate_fields(self)


class SlidingMode:
    algorithm = "sliding_mode"

    def __init__(self, rig: RigParams, gains: SlidingModeGains):
        c = rig.load_cylinder
        self.rig, self.gains = rig, gains
        self.kf = rig.sensor_stiffness
        self.t1, self.t2, self.t3 = (c.piston_area / c.moving_mass,
                                     c.viscous_damping / c.moving_mass, 1.0 / c.moving_mass)
        self.t6 = 4.0 * c.bulk_modulus / c.total_volume
        self.area, self.leakage, self.supply = (c.piston_area, c.leakage_coefficient,
                                                c.supply_pressure)
        self.blend_samples = max(1, round(gains.blend_time / rig.integration.sample_time))
        self._offset = 0.0
        self._left = 0

    def sliding_variable(self, s: ControlSample) -> tuple[float, float, float, float]:
        """(s, e, e_dot, e_ddot) at one sample."""
        g, kf = self.gains, self.kf
        e = s.force - s.ref
        e1 = kf * (s.velocity + s.dist_velocity) - s.ref_d1
        e2 = kf * (self.t1 * s.pressure - self.t2 * s.velocity - self.t3 * s.force
                   + s.dist_acceleration) - s.ref_d2
        return e2 + 2.0 * g.lam * e1 + g.lam**2 * e, e, e1, e2

    def flow(self, s: ControlSample) -> float:
        g, kf = self.gains, self.kf
        sv, _, e1, e2 = self.sliding_variable(s)
        sat = max(-1.0, min(1.0, sv / g.phi))
        jerk = s.ref_d3 - 2.0 * g.lam * e2 - g.lam**2 * e1 - g.k * sv - g.eta * sat  # F's third derivative
        acc = self.t1 * s.pressure - self.t2 * s.velocity - self.t3 * s.force
        fdot = kf * (s.velocity + s.dist_velocity)
        pdot = (jerk / kf + self.t2 * acc + self.t3 * fdot) / self.t1
        return pdot / self.t6 + self.area * s.velocity + self.leakage * s.pressure

    def _voltage(self, s: ControlSample) -> float:
        return voltage_for_flow(self.flow(s), s.pressure, self.rig.valve, self.supply)

    def activate(self, sample: ControlSample | None, previous_command: float) -> None:
        """Bumpless: the offset between the previous command and this law's decays over
        ``blend_time``."""
        self._offset, self._left = 0.0, 0
        if sample is not None:
            self._offset = previous_command - self._voltage(sample)
            self._left = self.blend_samples

    def update(self, sample: ControlSample) -> float:
        u = self._voltage(sample)
        if self._left > 0:
            u = saturate(u + self._offset * self._left / self.blend_samples,
                         self.rig.valve.max_voltage)
            self._left -= 1
        return u


def _build(rig: RigParams, gains: SlidingModeGains) -> SlidingMode:
    return SlidingMode(rig, gains)


LAW = LawSpec(
    "sliding_mode", SlidingModeGains, _build,
    "sliding-mode force control with a boundary layer (example plugin)",
    {"lam": (10.0, 3000.0), "k": (1.0, 3000.0), "eta": (1e3, 1e12), "phi": (1e2, 1e9)},
    label="SMC")
