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
from typing import Final

from .errors import ConfigError
from .params import RigParams
from .rig import DisturbanceMotion, LoadMeasurement, LoadRig, NoiseSource, dead_band
from .valve import flow_gain

State7 = tuple[float, float, float, float, float, float, float]
SQRT_HALF: Final = math.sqrt(0.5)
SUPPLY_LINE_VOLUME: Final = 1.0e-4  # m^3: oil between pump, accumulator and valve (an assumption)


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
        # accumulator_capacitance()'s constants: V_0 p_0^(1/n) and 1 + 1/n
        self._gas_scale = self._v_acc * math.pow(self._precharge, 1.0 / self._n_gas)
        self._gas_exponent = 1.0 + 1.0 / self._n_gas
        fx = params.effects
        self._f_break = hf.breakaway_friction if fx.friction else 0.0
        self._v_stribeck = hf.stribeck_velocity
        self._b_seal = hf.seal_viscous_friction if fx.friction else 0.0
        self.pa = self.pb = 0.0
        self.ps = cyl.supply_pressure
        self.u_play = 0.0  # the command as the spool sees it, after the play
        self.has_chambers = True
        self._noise_b = NoiseSource([seed, 103])  # chamber B's transducer
        self._c_ex_now = self._c_in_now = 0.0  # over the sample being integrated
        self._beta_now = self._beta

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
        return self._gas_scale / (self._n_gas * math.pow(ps, self._gas_exponent))

    def valve_flows(self, s: float, pa: float, pb: float, ps: float
                    ) -> tuple[float, float, float]:
        """(Q_A into chamber A, Q_B out of chamber B, Q_S drawn from the supply), m^3/s, at
        spool position ``s`` (V)."""
        ke, u0, pr = self._ke, self._u0, self._pr
        a_pa = u0 + s if u0 + s > 0.0 else 0.0  # P -> A and B -> T open with s > 0
        a_pb = u0 - s if u0 - s > 0.0 else 0.0  # P -> B and A -> T open with s < 0
        d = ps - pa
        q_pa = ke * a_pa * (math.sqrt(d) if d >= 0.0 else -math.sqrt(-d))
        d = pa - pr
        q_at = ke * a_pb * (math.sqrt(d) if d >= 0.0 else -math.sqrt(-d))
        d = ps - pb
        q_pb = ke * a_pb * (math.sqrt(d) if d >= 0.0 else -math.sqrt(-d))
        d = pb - pr
        q_bt = ke * a_pa * (math.sqrt(d) if d >= 0.0 else -math.sqrt(-d))
        return q_pa - q_at, q_bt - q_pb, q_pa + q_pb

    def full_state(self) -> State7:
        """(x, v, P_A, P_B, s, s_dot, P_s)."""
        return (self.x, self.v, self.pa, self.pb, self.s, self.sd, self.ps)

    def measure(self) -> LoadMeasurement:
        """The transducers at the current instant: force, LVDT, and the two chamber pressure
        transducers; P_L is their difference, as the rig's controller computes it."""
        force = self.true_force()
        pos, pa, pb = self.x, self.pa, self.pb
        if self._noisy:
            # the pressure channel's noise is P_L's (rig.yaml): each transducer 1/sqrt(2)
            force += self._sd_force * self._noise_force.draw()
            pos += self._sd_pos * self._noise_pos.draw()
            pa += self._sd_pres * SQRT_HALF * self._noise_pres.draw()
            pb += self._sd_pres * SQRT_HALF * self._noise_b.draw()
        if self._adc:
            force = self._adc_force.read(force)
            pos = self._adc_pos.read(pos)
            pa = self._adc_pres.read(pa)
            pb = self._adc_pres.read(pb)
        vel = self._vel_filter.filter(pos) if (self._adc or self._noisy) else self.v
        return LoadMeasurement(force, pos, vel, pa - pb, pa, pb)

    def advance(self, u: float, dist: DisturbanceMotion) -> None:
        """Integrate one sample with valve voltage ``u`` held (after the D/A)."""
        # the play between the command and the spool: a change within it moves nothing
        play = self._play
        if u > self.u_play + play:
            self.u_play = u - play
        elif u < self.u_play - play:
            self.u_play = u + play
        self._b_now = self.true_damping(self.t) + self._b_extra + self._b_seal
        ct = self.true_leakage(self.t) * self.leak_factor
        self._c_ex_now = 2.0 * self._f_ex * ct
        self._c_in_now = ct - 0.5 * self._c_ex_now
        self._xe0, self._ve0, self._ae0 = dist.position, dist.velocity, dist.acceleration
        # the chambers' oil drifts; the supply line's (accumulator_capacitance) is the
        # pump's side, at the nominal beta_e
        self._beta_now = self._beta if self._beta_var == 0.0 else \
            self._beta * self.bulk_modulus_factor(self.t)
        spool, smax = self._spool, self._smax
        h = self._h
        x, v, pa, pb, s, sd, ps = self.full_state()
        hh, h6 = 0.5 * h, h / 6.0
        tau = 0.0
        for _step in range(self._n):
            k10, k11, k12, k13, k14, k15, k16 = self.deriv7(tau, x, v, pa, pb, s, sd, ps)
            k20, k21, k22, k23, k24, k25, k26 = self.deriv7(
                tau + hh, x + hh * k10, v + hh * k11, pa + hh * k12, pb + hh * k13,
                s + hh * k14, sd + hh * k15, ps + hh * k16)
            k30, k31, k32, k33, k34, k35, k36 = self.deriv7(
                tau + hh, x + hh * k20, v + hh * k21, pa + hh * k22, pb + hh * k23,
                s + hh * k24, sd + hh * k25, ps + hh * k26)
            k40, k41, k42, k43, k44, k45, k46 = self.deriv7(
                tau + h, x + h * k30, v + h * k31, pa + h * k32, pb + h * k33,
                s + h * k34, sd + h * k35, ps + h * k36)
            x += h6 * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
            v += h6 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
            pa += h6 * (k12 + 2.0 * k22 + 2.0 * k32 + k42)
            pb += h6 * (k13 + 2.0 * k23 + 2.0 * k33 + k43)
            s += h6 * (k14 + 2.0 * k24 + 2.0 * k34 + k44)
            sd += h6 * (k15 + 2.0 * k25 + 2.0 * k35 + k45)
            ps += h6 * (k16 + 2.0 * k26 + 2.0 * k36 + k46)
            tau += h
        self.x, self.v, self.pa, self.pb, self.ps = x, v, pa, pb, ps
        if spool:  # the stops hold the spool within its travel
            s = smax if s > smax else (-smax if s < -smax else s)
        self.s, self.sd = s, sd
        self.p = self.pa - self.pb
        self.t += self._dt

    def deriv7(self, tau: float, x: float, v: float, pa: float, pb: float, s: float, sd: float,
               ps: float) -> State7:
        """The hifi load side's state derivative over the sample (what holds over it: the
        attributes advance() sets)."""
        force = self._kf * dead_band(x + self._xe0 + self._ve0 * tau + 0.5 * self._ae0 * tau * tau,
                                     self._half_gap)
        fc, f_break = self._fc, self._f_break
        if fc or f_break:
            r = v / self._v_stribeck
            fr = (fc + f_break * math.exp(-r * r)) * math.tanh(v / self._vs)
        else:
            fr = 0.0
        area = self._area
        acc = (area * (pa - pb) - self._b_now * v - force - fr) / self._mass
        spool, ue = self._spool, self.u_play
        drive = s if spool else ue
        qa, qb, qs = self.valve_flows(drive, pa, pb, ps)
        va, vb = self.chamber_volumes(x)
        c_ex, beta = self._c_ex_now, self._beta_now
        leak = self._c_in_now * (pa - pb)
        dpa = beta / va * (qa - area * v - leak - c_ex * pa)
        dpb = beta / vb * (area * v - qb + leak - c_ex * pb)
        if spool:
            rate, smax = self._rate, self._smax
            ds = rate if sd > rate else (-rate if sd < -rate else sd)
            if (s >= smax and ds > 0.0) or (s <= -smax and ds < 0.0):
                ds = 0.0
            dsd = self._wn2 * (ue - s) - self._2zwn * sd
        else:
            ds = dsd = 0.0
        if self._supply:
            q_pump = self._q_pump
            relief = q_pump + self._k_relief * (ps - self._ps)
            dps = (q_pump - qs - (relief if relief > 0.0 else 0.0)) / \
                self.accumulator_capacitance(ps)
        else:
            dps = 0.0
        return (v, acc, dpa, dpb, ds, dsd, dps)


def load_side(params: RigParams, seed: int = 0) -> LoadRig:
    """The load side of ``params.plant_model``: the paper's model or the hifi one."""
    if params.plant_model == "hifi":
        return HifiLoadRig(params, seed)
    return LoadRig(params, seed)
