"""The higher-fidelity load side (``plant_model: hifi``): a plant that is not the
controllers' design model.

Beside the paper's eqs. (1)-(7) it has (docs/model.md gives each element's source):

- two chambers, P_A and P_B, with V_A = V_t/2 + V_line + A x and V_B = V_t/2 + V_line - A x,
  continuity per chamber with cross-piston leakage C_in (P_A - P_B) and external leakage
  C_ex P_A, C_ex P_B (Merritt, Hydraulic Control Systems, sec. 5.2; C_t = C_in + C_ex/2);
- the servo-valve per metering edge: Q_A = K_e [a_PA sqrt(P_s - P_A) - a_AT sqrt(P_A - P_r)],
  Q_B likewise, each edge's opening a = max(0, u_0 +- s) with an equivalent underlap u_0 that
  gives the null leakage and the finite pressure gain at null (Merritt sec. 3.6; Jelali &
  Kroll, Hydraulic Servo-systems, sec. 3.2), the second-order spool with travel and rate
  limits, and a play (threshold and hysteresis) between the command and the spool;
- the supply from a fixed-displacement pump with a relief valve and a gas accumulator: P_s
  sags when the valve draws more than the pump gives (Jelali & Kroll sec. 3.5);
- friction: Coulomb + Stribeck + viscous on the piston and its seals.

The sampling, converters, sensors, clearance and drifts are the paper model's
(:class:`~ehfls_ros.core.rig.LoadRig`). Every element has a switch or a value that removes it;
in that limit the model is the paper's (test/test_hifi.py).
"""

from __future__ import annotations

import math

from .errors import ConfigError
from .params import RigParams
from .rig import DisturbanceMotion, LoadMeasurement, LoadRig, NoiseSource, dead_band
from .valve import flow_gain, quantize

State7 = tuple[float, float, float, float, float, float, float]
SQRT_HALF = math.sqrt(0.5)
SUPPLY_LINE_VOLUME = 1.0e-4  # m^3: oil between pump, accumulator and valve (an assumption)


class HifiLoadRig(LoadRig):
    """The higher-fidelity load side; the same interface as :class:`LoadRig` (the state
    ``p`` is P_L = P_A - P_B, as the paper's model has it)."""

    def __init__(self, params: RigParams, seed: int = 0):
        super().__init__(params, seed)
        hf, cyl = params.hifi, params.load_cylinder
        if hf.supply_dynamics and hf.accumulator_precharge >= cyl.supply_pressure:
            raise ConfigError(f"hifi.accumulator_precharge ({hf.accumulator_precharge:g} Pa) "
                              f"must be below the supply pressure ({cyl.supply_pressure:g} Pa)")
        # per metering edge: Q_r through two edges at the rated total drop, half each
        self._ke = flow_gain(params.valve) * math.sqrt(2.0)
        self._u0 = hf.null_underlap * params.valve.max_voltage
        self._smax = hf.spool_travel * params.valve.max_voltage
        self._rate = hf.spool_rate
        self._play = 0.5 * hf.hysteresis * params.valve.max_voltage
        self._beta = cyl.bulk_modulus
        self._v0 = 0.5 * cyl.total_volume + hf.line_volume
        self._stroke_volumes = hf.stroke_dependent_volumes
        self._f_ex = hf.external_leakage_fraction
        self._pr = hf.return_pressure
        self._n = hf.substeps
        self._h = self._dt / hf.substeps
        self._supply = hf.supply_dynamics
        self._q_pump = hf.pump_flow
        self._k_relief = hf.pump_flow / hf.relief_override
        self._precharge = hf.accumulator_precharge
        self._v_acc = hf.accumulator_volume
        self._n_gas = hf.polytropic_index
        fx = params.effects
        self._f_break = hf.breakaway_friction if fx.friction else 0.0
        self._v_stribeck = hf.stribeck_velocity
        self._b_seal = hf.seal_viscous_friction if fx.friction else 0.0
        self.pa = self.pb = 0.0
        self.ps = cyl.supply_pressure
        self.u_play = 0.0  # the command as the spool sees it, after the play
        self.has_chambers = True
        self._noise_b = NoiseSource([seed, 103])  # chamber B's transducer

    def reset(self, dist: DisturbanceMotion, force: float = 0.0, t: float = 0.0) -> None:
        super().reset(dist, force, t)
        mean = 0.5 * (self._ps + self._pr)  # a symmetric valve at null holds both here
        self.pa, self.pb = mean + 0.5 * self.p, mean - 0.5 * self.p
        self.ps = self._ps
        self.u_play = 0.0

    def chamber_volumes(self, x: float) -> tuple[float, float]:
        """V_A and V_B (m^3) at piston position ``x``."""
        if not self._stroke_volumes:
            return self._v0, self._v0
        return self._v0 + self._area * x, self._v0 - self._area * x

    def accumulator_capacitance(self, ps: float) -> float:
        """dV/dP of the accumulator's gas at ``ps`` (m^3/Pa): V_0 p_0^(1/n) / (n p^(1+1/n));
        below the precharge the accumulator holds no oil and only the supply line's oil
        (SUPPLY_LINE_VOLUME) is compliant."""
        if ps <= self._precharge:
            return SUPPLY_LINE_VOLUME / self._beta
        n = self._n_gas
        pow_ = math.pow
        return self._v_acc * pow_(self._precharge, 1.0 / n) / (n * pow_(ps, 1.0 + 1.0 / n))

    def valve_flows(self, s: float, pa: float, pb: float, ps: float
                    ) -> tuple[float, float, float]:
        """(Q_A into chamber A, Q_B out of chamber B, Q_S drawn from the supply), m^3/s, at
        spool position ``s`` (V)."""
        ke, u0, pr = self._ke, self._u0, self._pr
        sqrt = math.sqrt
        a_pa = u0 + s if u0 + s > 0.0 else 0.0  # P -> A and B -> T open with s > 0
        a_pb = u0 - s if u0 - s > 0.0 else 0.0  # P -> B and A -> T open with s < 0
        d = ps - pa
        q_pa = ke * a_pa * (sqrt(d) if d >= 0.0 else -sqrt(-d))
        d = pa - pr
        q_at = ke * a_pb * (sqrt(d) if d >= 0.0 else -sqrt(-d))
        d = ps - pb
        q_pb = ke * a_pb * (sqrt(d) if d >= 0.0 else -sqrt(-d))
        d = pb - pr
        q_bt = ke * a_pa * (sqrt(d) if d >= 0.0 else -sqrt(-d))
        return q_pa - q_at, q_bt - q_pb, q_pa + q_pb

    def state(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.v, self.p, self.s, self.sd)

    def full_state(self) -> State7:
        """(x, v, P_A, P_B, s, s_dot, P_s)."""
        return (self.x, self.v, self.pa, self.pb, self.s, self.sd, self.ps)

    def measure(self) -> LoadMeasurement:
        """The transducers at the current instant: force, LVDT, and the two chamber pressure
        transducers; P_L is their difference, as the rig's controller computes it."""
        sens, fx = self.params.sensors, self.params.effects
        force = self.true_force()
        pos, pa, pb = self.x, self.pa, self.pb
        if fx.sensor_noise:
            # the pressure channel's noise is P_L's (rig.yaml): each transducer 1/sqrt(2)
            force += sens.force.noise_std * self._noise[0]()
            pos += sens.position.noise_std * self._noise[1]()
            pa += sens.pressure.noise_std * SQRT_HALF * self._noise[2]()
            pb += sens.pressure.noise_std * SQRT_HALF * self._noise_b()
        if fx.adc_quantization:
            force = quantize(force, sens.force.full_scale, sens.force.bits)
            pos = quantize(pos, sens.position.full_scale, sens.position.bits)
            pa = quantize(pa, sens.pressure.full_scale, sens.pressure.bits)
            pb = quantize(pb, sens.pressure.full_scale, sens.pressure.bits)
        vel = self._vel_filter(pos) if (fx.adc_quantization or fx.sensor_noise) else self.v
        return LoadMeasurement(force, pos, vel, pa - pb, pa, pb)

    def advance(self, u: float, dist: DisturbanceMotion) -> None:
        """Integrate one sample with valve voltage ``u`` held (after the D/A)."""
        # the play between the command and the spool: a change within it moves nothing
        play = self._play
        if u > self.u_play + play:
            self.u_play = u - play
        elif u < self.u_play - play:
            self.u_play = u + play
        ue = self.u_play
        b = self.true_damping(self.t) + self._b_extra + self._b_seal
        ct = self.true_leakage(self.t) * self.leak_factor
        c_ex = 2.0 * self._f_ex * ct
        c_in = ct - 0.5 * c_ex
        xe0, ve0, ae0 = dist.position, dist.velocity, dist.acceleration
        kf, area, mass = self._kf, self._area, self._mass
        # the chambers' oil drifts; the supply line's (accumulator_capacitance) is the
        # pump's side, at the nominal beta_e
        beta = self._beta if self._beta_var == 0.0 else self._beta * self.bulk_modulus_factor(self.t)
        gap, fc, vs = self._half_gap, self._fc, self._vs
        f_break, v_st = self._f_break, self._v_stribeck
        spool, wn2, zw = self._spool, self._wn2, self._2zwn
        smax, rate = self._smax, self._rate
        supply, q_pump, k_relief, ps_set = self._supply, self._q_pump, self._k_relief, self._ps
        h = self._h
        tanh, exp = math.tanh, math.exp

        def deriv(tau: float, x: float, v: float, pa: float, pb: float, s: float, sd: float,
                  ps: float) -> State7:
            force = kf * dead_band(x + xe0 + ve0 * tau + 0.5 * ae0 * tau * tau, gap)
            if fc or f_break:
                r = v / v_st
                fr = (fc + f_break * exp(-r * r)) * tanh(v / vs)
            else:
                fr = 0.0
            acc = (area * (pa - pb) - b * v - force - fr) / mass
            drive = s if spool else ue
            qa, qb, qs = self.valve_flows(drive, pa, pb, ps)
            va, vb = self.chamber_volumes(x)
            leak = c_in * (pa - pb)
            dpa = beta / va * (qa - area * v - leak - c_ex * pa)
            dpb = beta / vb * (area * v - qb + leak - c_ex * pb)
            if spool:
                ds = rate if sd > rate else (-rate if sd < -rate else sd)
                if (s >= smax and ds > 0.0) or (s <= -smax and ds < 0.0):
                    ds = 0.0
                dsd = wn2 * (ue - s) - zw * sd
            else:
                ds = dsd = 0.0
            if supply:
                relief = q_pump + k_relief * (ps - ps_set)
                dps = (q_pump - qs - (relief if relief > 0.0 else 0.0)) / \
                    self.accumulator_capacitance(ps)
            else:
                dps = 0.0
            return (v, acc, dpa, dpb, ds, dsd, dps)

        x, v, pa, pb, s, sd, ps = self.full_state()
        hh, h6 = 0.5 * h, h / 6.0
        tau = 0.0
        for _ in range(self._n):
            k1 = deriv(tau, x, v, pa, pb, s, sd, ps)
            k2 = deriv(tau + hh, x + hh * k1[0], v + hh * k1[1], pa + hh * k1[2],
                       pb + hh * k1[3], s + hh * k1[4], sd + hh * k1[5], ps + hh * k1[6])
            k3 = deriv(tau + hh, x + hh * k2[0], v + hh * k2[1], pa + hh * k2[2],
                       pb + hh * k2[3], s + hh * k2[4], sd + hh * k2[5], ps + hh * k2[6])
            k4 = deriv(tau + h, x + h * k3[0], v + h * k3[1], pa + h * k3[2],
                       pb + h * k3[3], s + h * k3[4], sd + h * k3[5], ps + h * k3[6])
            x += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            v += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            pa += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            pb += h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            s += h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            sd += h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
            ps += h6 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
            tau += h
        y = (x, v, pa, pb, s, sd, ps)
        self.x, self.v, self.pa, self.pb, s, sd, self.ps = y
        if spool:  # the stops hold the spool within its travel
            s = smax if s > smax else (-smax if s < -smax else s)
        self.s, self.sd = s, sd
        self.p = self.pa - self.pb
        self.t += self._dt


def load_side(params: RigParams, seed: int = 0) -> LoadRig:
    """The load side of ``params.plant_model``: the paper's model or the hifi one."""
    if params.plant_model == "hifi":
        return HifiLoadRig(params, seed)
    return LoadRig(params, seed)
