"""Identifying the design model's parameters from an experiment's recorded signals
(``ehfls identify``, docs/identify.md). Arrays in, estimates out; no ROS.

Three linear least-squares regressions on the design model's own equations (docs/model.md),
each on signals only the rig's transducers and its controller give (force, the LVDT, the
load pressure, the disturbance cylinder's LVDT, the commands sent):

- the specimen: x + x_ex = F / k_f + (c/2) sgn(F) + d_0 (c the joints' clearance), from the
  samples with |F| above ``min_force`` (inside the clearance the force says nothing);
- the load side's force balance: A_p P_L - F = m xdd + B xd + F_c tanh(xd / v_c) + f_0;
- the pressure equation: P_L' = c K_q s sqrt(P_s - sgn(s) P_L) - c A_p xd - c C_t P_L + c q_0,
  c = 4 beta_e / V_t, s the spool: the command through the D/A and the catalogue's spool
  model (the design file's natural frequency and damping, a ZOH discretisation), P_s the
  catalogue's supply pressure.

A_p, V_t, P_s, the valve's rating, the spool model and the D/A are the design file's
(catalogue values): beta_e is reported with V_t fixed. Every signal of the two dynamic
regressions, regressand and regressors alike, passes the same zero-phase filter (a
Butterworth low-pass run forwards and backwards, then a Savitzky-Golay smoother whose
derivatives give the velocities, accelerations and P_L'), so the filter's gain and phase
cancel out of each equation. The intervals come from a block bootstrap over segments.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import EhflsError
from .params import RigParams
from .rig import DisturbanceMotion, LoadRig
from .schema import param, validate_fields


class IdentifyError(EhflsError):
    """The recorded signals cannot give the estimates asked for."""


# the estimated parameters, named as core/mismatch.PARAMETERS names them
IDENTIFIED = ("sensor_stiffness", "mass", "damping", "bulk_modulus", "leakage", "flow_gain")


@dataclass(frozen=True)
class IdentifySettings:
    cutoff: float = param(40.0, "Hz", "zero-phase Butterworth low-pass (4th order, forwards and "
                          "backwards) every signal of the dynamic regressions passes", 1.0, 200.0)
    savgol_window: int = param(9, "samples", "Savitzky-Golay window of the smoother and its "
                               "derivatives (after the low-pass)", 5, 101)
    savgol_order: int = param(4, "1", "Savitzky-Golay polynomial order", 2, 8)
    friction_cutoff: float = param(150.0, "Hz", "zero-phase low-pass of the velocity inside "
                                   "the Coulomb regressor tanh(xd / v_c)", 1.0, 400.0)
    trim: float = param(0.1, "s", "left out at each end of a record (the filters' start and "
                        "end)", 0.0, 10.0)
    min_force: float = param(50.0, "N", "the stiffness regression uses the samples with "
                             "|F| above this (inside the clearance F is ~0 whatever x)", 0.0, 1e5)
    min_duration: float = param(1.0, "s", "shortest record (after trimming) identified from",
                                0.1, 1e6)
    block: float = param(0.25, "s", "bootstrap block: the records' samples are resampled in "
                         "blocks of this length", 0.01, 100.0)
    resamples: int = param(1000, "1", "bootstrap resamples", 10, 100000)
    confidence: float = param(0.95, "1", "the intervals' coverage", 0.5, 0.999)
    seed: int = param(0, "", "seed of the bootstrap's draws", 0, 2**31 - 1)

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.savgol_window % 2 == 0 or self.savgol_order >= self.savgol_window:
            raise IdentifyError("savgol_window must be odd and above savgol_order")


@dataclass(frozen=True)
class Record:
    """One experiment's signals, sample k at t = k ``sample_time`` (SI units): the load cell's
    force (N), the load piston's LVDT (m), the load pressure P_L (Pa), the disturbance
    cylinder's LVDT (m, the sensed position, never its true motion) and the command the
    controller sent answering sample k (V). ``pressure_a``/``pressure_b``: the chamber
    transducers where the rig has them (read, not regressed on: the design model has no
    chamber equations)."""

    sample_time: float
    force: np.ndarray
    position: np.ndarray
    pressure: np.ndarray
    dist_position: np.ndarray
    command: np.ndarray
    pressure_a: np.ndarray | None = None
    pressure_b: np.ndarray | None = None
    name: str = ""

    def __post_init__(self) -> None:
        n = len(self.force)
        arrays = {"force": self.force, "position": self.position, "pressure": self.pressure,
                  "dist_position": self.dist_position, "command": self.command}
        for what, a in arrays.items():
            if np.ndim(a) != 1 or len(a) != n:
                raise IdentifyError(f"{self.name or 'record'}: {what} must be one array of "
                                    f"{n} samples like force")
            if not np.all(np.isfinite(a)):
                raise IdentifyError(f"{self.name or 'record'}: {what} has non-finite samples")

    @property
    def samples(self) -> int:
        return len(self.force)

    @property
    def duration(self) -> float:
        return self.samples * self.sample_time


@dataclass(frozen=True)
class Estimate:
    name: str  # core/mismatch.PARAMETERS's name, or a nuisance parameter's
    symbol: str
    unit: str
    value: float
    low: float  # the interval (settings.confidence, block bootstrap)
    high: float
    nominal: float = math.nan  # the design file's value

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Identification:
    estimates: dict[str, Estimate]  # IDENTIFIED, in that order
    nuisance: dict[str, Estimate]  # estimated beside them, not written to the model
    fit: dict[str, float]  # each regression's residual RMS over its regressand's RMS
    samples: int  # samples regressed on (after trimming), all records
    blocks: int
    settings: IdentifySettings
    records: tuple[str, ...] = ()
    spool: str = ""  # how the spool was modelled

    def values(self) -> dict[str, float]:
        return {k: e.value for k, e in self.estimates.items()}

    def as_dict(self) -> dict[str, Any]:
        return {"estimates": {k: e.as_dict() for k, e in self.estimates.items()},
                "nuisance": {k: e.as_dict() for k, e in self.nuisance.items()},
                "fit": self.fit, "samples": self.samples, "blocks": self.blocks,
                "records": list(self.records), "spool": self.spool,
                "settings": dataclasses.asdict(self.settings),
                "interval": interval_text(self.settings)}


def interval_text(s: IdentifySettings) -> str:
    return (f"{100 * s.confidence:g} % percentile interval of a block bootstrap: the regression "
            f"rows resampled in non-overlapping blocks of {s.block:g} s with replacement, "
            f"{s.resamples} resamples, seed {s.seed}; it covers the noise and the residuals "
            f"correlated within a block, not a bias (unmodelled dynamics, a parameter that "
            f"drifts slower than the record)")


# -- signal processing ---------------------------------------------------------------------
class _Filters:
    def __init__(self, settings: IdentifySettings, dt: float):
        from scipy import signal

        self._signal = signal
        self.dt = dt
        nyq = 0.5 / dt
        if settings.cutoff >= nyq or settings.friction_cutoff >= nyq:
            raise IdentifyError(f"the filters' cutoffs must be below the Nyquist frequency "
                                f"{nyq:g} Hz")
        self.sos = signal.butter(4, settings.cutoff, fs=1.0 / dt, output="sos")
        self.sos_wide = signal.butter(4, settings.friction_cutoff, fs=1.0 / dt, output="sos")
        self.window, self.order = settings.savgol_window, settings.savgol_order

    def d(self, y: np.ndarray, k: int = 0, wide: bool = False) -> np.ndarray:
        """The zero-phase filtered signal (k = 0) or its k-th derivative."""
        yf = self._signal.sosfiltfilt(self.sos_wide if wide else self.sos, y)
        return np.asarray(self._signal.savgol_filter(yf, self.window, self.order, deriv=k,
                                                     delta=self.dt))


def applied_voltage(command: np.ndarray, design: RigParams) -> np.ndarray:
    """What the D/A puts on the valve for each command: saturated at u_max, quantized when the
    design has D/A quantization (core/rig.Dac, vectorised)."""
    umax = design.valve.max_voltage
    u = np.clip(np.where(np.isfinite(command), command, 0.0), -umax, umax)
    if design.effects.dac_quantization:
        bits = design.sensors.dac_bits
        lsb = 2.0 * umax / (1 << bits)
        code = np.clip(np.floor(u / lsb + 0.5), -(1 << (bits - 1)), (1 << (bits - 1)) - 1)
        u = code * lsb
    return u


def spool_position(command: np.ndarray, design: RigParams) -> np.ndarray:
    """The spool (V) at each sample instant for the commands held over each sample: the D/A's
    output through the design file's second-order spool model, discretised exactly for the
    held input (ZOH), at rest at the start; without spool dynamics the held command centred
    on the sample instant (the mean of the commands before and after it)."""
    from scipy import signal

    u = applied_voltage(command, design)
    if not design.effects.spool_dynamics:
        return 0.5 * (u + np.concatenate(([0.0], u[:-1])))
    wn = 2.0 * math.pi * design.valve.spool_natural_frequency
    zeta = design.valve.spool_damping_ratio
    b, a, _ = signal.cont2discrete(([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]),
                                   design.integration.sample_time, method="zoh")
    return np.asarray(signal.lfilter(np.ravel(b), np.ravel(a), u))


def signed_sqrt(x: np.ndarray) -> np.ndarray:
    return np.asarray(np.sign(x) * np.sqrt(np.abs(x)))


def valve_regressor(spool: np.ndarray, pressure: np.ndarray, supply: float) -> np.ndarray:
    """s sqrt(P_s - sgn(s) P_L) (V sqrt(Pa)): the load flow over K_q (eqs. (2), (4))."""
    return np.asarray(spool * signed_sqrt(supply - np.sign(spool) * pressure))


def check_record(record: Record, settings: IdentifySettings) -> None:
    """An IdentifyError when ``record`` is too short to identify from."""
    s, dt, n = settings, record.sample_time, record.samples
    kept = n - 2 * round(s.trim / dt)
    if kept * dt < s.min_duration - 1e-9:
        raise IdentifyError(f"{record.name or 'record'}: {n * dt:.3f} s of samples, "
                            f"{max(kept, 0) * dt:.3f} s after leaving out {s.trim:g} s at each "
                            f"end; identifying needs at least {s.min_duration:g} s")


# -- the regressions -------------------------------------------------------------------------
@dataclass
class _Rows:
    """One regression's rows of every record, and the block each row belongs to."""

    x: list[np.ndarray] = field(default_factory=list)
    y: list[np.ndarray] = field(default_factory=list)
    block: list[np.ndarray] = field(default_factory=list)

    def add(self, x: np.ndarray, y: np.ndarray, block: np.ndarray) -> None:
        self.x.append(x)
        self.y.append(y)
        self.block.append(block)

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.vstack(self.x), np.concatenate(self.y), np.concatenate(self.block)


REGRESSIONS = ("stiffness", "force_balance", "pressure")


def _rows(record: Record, design: RigParams, s: IdentifySettings, first_block: int
          ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], int]:
    check_record(record, s)
    dt = record.sample_time
    n = record.samples
    trim = round(s.trim / dt)
    keep = slice(trim, n - trim)
    kept = n - 2 * trim
    per_block = max(1, round(s.block / dt))
    blocks = np.arange(kept) // per_block
    if kept % per_block and blocks[-1] > 0:  # a short last block joins the one before
        blocks[blocks == blocks[-1]] = blocks[-1] - 1
    n_blocks = int(blocks[-1]) + 1
    blocks = blocks + first_block
    f = _Filters(s, dt)
    cyl = design.load_cylinder
    area = cyl.piston_area
    force, x, p = record.force, record.position, record.pressure
    out = {}
    # the specimen: x + x_ex against F (static; the raw samples, F the accurate signal)
    d = (x + record.dist_position)[keep]
    fk = force[keep]
    loaded = np.abs(fk) > s.min_force
    xs = np.column_stack([fk, np.sign(fk), np.ones_like(fk)])
    out["stiffness"] = (xs[loaded], d[loaded], blocks[loaded])
    # the force balance
    vel, acc = f.d(x, 1), f.d(x, 2)
    vc = design.effects.coulomb_velocity_scale
    coulomb = f.d(np.tanh(f.d(x, 1, wide=True) / vc))
    xf = np.column_stack([acc, vel, coulomb, np.ones(n)])[keep]
    yf = (area * f.d(p) - f.d(force))[keep]
    out["force_balance"] = (xf, yf, blocks)
    # the pressure equation
    spool = spool_position(record.command, design)
    q = valve_regressor(spool, p, cyl.supply_pressure)
    xp = np.column_stack([f.d(q), -area * vel, -f.d(p), np.ones(n)])[keep]
    yp = f.d(p, 1)[keep]
    out["pressure"] = (xp, yp, blocks)
    return out, n_blocks


def _solve(xtx: np.ndarray, xty: np.ndarray) -> np.ndarray:
    """Normal equations, stacked over the leading axes, solved with the columns scaled to
    unit diagonal."""
    scale = np.sqrt(np.einsum("...ii->...i", xtx))
    scale = np.where(scale > 0.0, scale, 1.0)
    a = xtx / (scale[..., :, None] * scale[..., None, :])
    return np.linalg.solve(a, (xty / scale)[..., None])[..., 0] / scale


def _derived(th: dict[str, np.ndarray], design: RigParams) -> dict[str, np.ndarray]:
    """The physical parameters of the three regressions' coefficients (each coefficient
    array's last axis; any leading axes, the bootstrap's resamples)."""
    cyl, valve = design.load_cylinder, design.valve
    ks, kb, kp = th["stiffness"], th["force_balance"], th["pressure"]
    c = kp[..., 1]
    kq = kp[..., 0] / c
    return {
        "sensor_stiffness": 1.0 / ks[..., 0],
        "mass": kb[..., 0],
        "damping": kb[..., 1],
        "bulk_modulus": c * cyl.total_volume / 4.0,
        "leakage": kp[..., 2] / c,
        "flow_gain": kq * valve.max_voltage * math.sqrt(valve.rated_pressure_drop),
        # beside them
        "clearance": 2.0 * ks[..., 1],
        "stiffness_offset": ks[..., 2],
        "coulomb_friction": kb[..., 2],
        "force_offset": kb[..., 3],
        "null_flow": kp[..., 3] / c,
        "null_bias": kp[..., 3] / c / (kq * math.sqrt(cyl.supply_pressure)),
    }


NAMES = {  # name: (symbol, unit)
    "sensor_stiffness": ("k_f", "N/m"), "mass": ("m", "kg"), "damping": ("B", "N s/m"),
    "bulk_modulus": ("beta_e (V_t fixed)", "Pa"), "leakage": ("C_t", "m^3/(s Pa)"),
    "flow_gain": ("Q_r (K_q u_max sqrt(dP_r))", "m^3/s"),
    "clearance": ("joint clearance (total)", "m"), "stiffness_offset": ("d_0", "m"),
    "coulomb_friction": ("F_c", "N"), "force_offset": ("f_0", "N"),
    "null_flow": ("q_0", "m^3/s"), "null_bias": ("q_0 as a spool offset at P_L = 0", "V"),
}


def nominal_values(design: RigParams) -> dict[str, float]:
    cyl = design.load_cylinder
    fx = design.effects
    return {"sensor_stiffness": design.sensor_stiffness, "mass": cyl.moving_mass,
            "damping": cyl.viscous_damping, "bulk_modulus": cyl.bulk_modulus,
            "leakage": cyl.leakage_coefficient, "flow_gain": design.valve.rated_flow,
            "clearance": fx.clearance if fx.joint_clearance else 0.0,
            "coulomb_friction": fx.coulomb_friction if fx.friction else 0.0}


def identify(records: Sequence[Record], design: RigParams,
             settings: IdentifySettings | None = None) -> Identification:
    """The design model's parameters (IDENTIFIED) from ``records``, with intervals;
    ``design``: the nominal design model, whose catalogue values (A_p, V_t, P_s, the valve's
    rating and spool, the D/A, the friction's v_c) the regressions take."""
    s = settings or IdentifySettings()
    if not records:
        raise IdentifyError("no record to identify from")
    dt = design.integration.sample_time
    for r in records:
        if abs(r.sample_time - dt) > 1e-12 * dt:
            raise IdentifyError(f"{r.name or 'record'}: sample time {r.sample_time:g} s, the "
                                f"design's is {dt:g} s")
    rows = {k: _Rows() for k in REGRESSIONS}
    n_blocks = 0
    for r in records:
        got, nb = _rows(r, design, s, n_blocks)
        n_blocks += nb
        for k, (x, y, b) in got.items():
            rows[k].add(x, y, b)
    # per block: X'X and X'y of each regression, so that a resample is a sum of blocks
    sums: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    theta: dict[str, np.ndarray] = {}
    fit: dict[str, float] = {}
    samples = 0
    for k in REGRESSIONS:
        x, y, b = rows[k].stacked()
        if k == "force_balance":
            samples = len(y)
        scale = np.sqrt(np.mean(x * x, axis=0)) if len(y) else np.zeros(x.shape[1])
        if len(y) < 10 * x.shape[1] or np.any(scale == 0.0) or \
                np.linalg.matrix_rank(x / np.where(scale == 0, 1, scale)) < x.shape[1]:
            raise IdentifyError(f"the records do not excite the {k.replace('_', ' ')} "
                                f"regression (its regressors are dependent): record an "
                                f"experiment that moves the load (`--scenario identify`)")
        th, *_ = np.linalg.lstsq(x / scale, y, rcond=None)
        theta[k] = th / scale
        res = y - x @ theta[k]
        fit[k] = float(np.sqrt(np.mean(res ** 2)) / np.sqrt(np.mean((y - y.mean()) ** 2)))
        m = x.shape[1]
        xtx = np.zeros((n_blocks, m, m))
        xty = np.zeros((n_blocks, m))
        np.add.at(xtx, b, x[:, :, None] * x[:, None, :])
        np.add.at(xty, b, x * y[:, None])
        sums[k] = (xtx, xty)
    point = _derived(theta, design)
    # the bootstrap: each resample draws n_blocks blocks with replacement (a count per block)
    rng = np.random.default_rng([s.seed, 23])
    picks = np.stack([np.bincount(rng.integers(0, n_blocks, n_blocks), minlength=n_blocks)
                      for _ in range(s.resamples)]).astype(float)
    th_b: dict[str, np.ndarray] = {}
    ok = np.ones(s.resamples, dtype=bool)
    for k in REGRESSIONS:
        xtx, xty = sums[k]
        a = np.tensordot(picks, xtx, axes=1)
        b = picks @ xty
        try:
            th_b[k] = _solve(a, b)
        except np.linalg.LinAlgError:  # a resample without one regression's excitation
            th_b[k] = np.full_like(b, np.nan)
            for i in range(s.resamples):
                try:
                    th_b[k][i] = _solve(a[i], b[i])
                except np.linalg.LinAlgError:
                    ok[i] = False
    boot = _derived(th_b, design)
    draws = {name: v[ok & np.isfinite(v)] for name, v in boot.items()}
    lo_q, hi_q = 0.5 * (1.0 - s.confidence), 0.5 * (1.0 + s.confidence)
    nominal = nominal_values(design)

    def estimate(name: str) -> Estimate:
        d = draws[name]
        lo, hi = np.quantile(d, [lo_q, hi_q]) if d.size else (math.nan, math.nan)
        sym, unit = NAMES[name]
        return Estimate(name, sym, unit, float(point[name]), float(lo), float(hi),
                        float(nominal.get(name, math.nan)))

    spool = ("the command through the D/A and the design file's spool model "
             f"({design.valve.spool_natural_frequency:g} Hz, zeta "
             f"{design.valve.spool_damping_ratio:g}, ZOH)" if design.effects.spool_dynamics
             else "the D/A's output, centred on the sample instant (no spool dynamics)")
    return Identification({k: estimate(k) for k in IDENTIFIED},
                          {k: estimate(k) for k in point if k not in IDENTIFIED}, fit, samples,
                          n_blocks, s, tuple(r.name for r in records), spool)


def check_estimates(ident: Identification) -> None:
    """An IdentifyError when an estimate is not a physical value (negative, non-finite)."""
    for e in ident.estimates.values():
        if not (math.isfinite(e.value) and e.value > 0.0):
            raise IdentifyError(f"the estimate of {e.symbol} is {e.value:.4g} {e.unit}: not a "
                                f"physical value (too little excitation, or a rig the design "
                                f"model does not describe)")


# -- validation ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Validation:
    nrms_force: float  # ||F_rec - F_sim|| / ||F_rec - mean||, after trimming
    nrms_pressure: float
    samples: int
    force: np.ndarray  # the simulated signals (every sample)
    pressure: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {"nrms_force": self.nrms_force, "nrms_pressure": self.nrms_pressure,
                "samples": self.samples}


def simulation_model(rig: RigParams) -> RigParams:
    """``rig`` as an output-error simulator: its parameters constant and its outputs the
    true ones (no sensor noise, no A/D, no drift); the spool, the D/A, the friction and the
    clearance as the design has them; the paper's load side."""
    fx = dataclasses.replace(rig.effects, sensor_noise=False, adc_quantization=False,
                             time_varying_parameters=False)
    return dataclasses.replace(rig, effects=fx, plant_model="paper")


def nrms(recorded: np.ndarray, simulated: np.ndarray) -> float:
    dev = recorded - recorded.mean()
    return float(np.sqrt(np.sum((recorded - simulated) ** 2) / np.sum(dev * dev)))


def validate(record: Record, rig: RigParams, settings: IdentifySettings | None = None
             ) -> Validation:
    """The model ``rig`` driven by ``record``'s commands and its sensed disturbance motion,
    simulated offline from rest (the record's first force), against the recorded force and
    load pressure."""
    s = settings or IdentifySettings()
    model = simulation_model(rig)
    dt = record.sample_time
    f = _Filters(s, dt)
    xe = f.d(record.dist_position, wide=True)
    ve = f.d(record.dist_position, 1, wide=True)
    ae = f.d(record.dist_position, 2, wide=True)
    plant = LoadRig(model, 0)
    n = record.samples
    force = np.empty(n)
    pressure = np.empty(n)
    u = applied_voltage(record.command, model)
    xe_l, ve_l, ae_l, u_l = xe.tolist(), ve.tolist(), ae.tolist(), u.tolist()
    plant.reset(DisturbanceMotion(xe_l[0], ve_l[0], ae_l[0]), float(record.force[0]))
    for k in range(n):
        plant.set_disturbance_position(xe_l[k])
        force[k] = plant.true_force()
        pressure[k] = plant.p
        plant.advance(u_l[k], DisturbanceMotion(xe_l[k], ve_l[k], ae_l[k]))
    trim = round(s.trim / dt)
    keep = slice(trim, n - trim)
    return Validation(nrms(record.force[keep], force[keep]),
                      nrms(record.pressure[keep], pressure[keep]), n - 2 * trim, force,
                      pressure)


# -- the model file ------------------------------------------------------------------------
# where each estimate goes in a rig YAML (core/mismatch.PARAMETERS's paths)
FIELDS = {"sensor_stiffness": "sensor_stiffness", "mass": "load_cylinder.moving_mass",
          "damping": "load_cylinder.viscous_damping",
          "bulk_modulus": "load_cylinder.bulk_modulus",
          "leakage": "load_cylinder.leakage_coefficient", "flow_gain": "valve.rated_flow"}


def model_yaml(design: dict[str, Any], ident: Identification, source: str,
               bags: Sequence[str]) -> str:
    """A rig YAML (config/rig.yaml's format, a ``--model-config``): ``design`` (the nominal
    design file's mapping, from ``source``) with the identified values in place, each
    annotated with its interval; everything else the design file's."""
    import copy

    import yaml

    data = copy.deepcopy(design)
    for name, e in ident.estimates.items():
        *parents, leaf = FIELDS[name].split(".")
        node = data
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = float(e.value)
    s = ident.settings
    head = [
        "# The design model identified by `ehfls identify` (docs/identify.md) from:",
        *[f"#   {b}" for b in bags],
        f"# The six values marked `identified` are estimates, each with its "
        f"{100 * s.confidence:g} % interval",
        f"# (block bootstrap, {s.block:g} s blocks, {s.resamples} resamples: noise, not bias);",
        f"# everything else is the design file's, {source}.",
        "# beta_e is estimated with V_t fixed at the design's (only 4 beta_e / V_t is seen);",
        "# the flow gain is Q_r = K_q u_max sqrt(dP_r) with u_max and dP_r the design's.",
    ]
    notes = {FIELDS[n]: f"identified: [{e.low:.5g}, {e.high:.5g}], nominal {e.nominal:.5g}"
             for n, e in ident.estimates.items()}
    lines: list[str] = []
    section = ""
    for line in yaml.safe_dump(data, sort_keys=False, default_flow_style=False).splitlines():
        key = line.split(":", 1)[0]
        if not line.startswith(" "):
            section = key
            path = key
        elif line.startswith("  ") and not line.startswith("   "):
            path = f"{section}.{key.strip()}"
        else:
            path = ""
        lines.append(f"{line}  # {notes[path]}" if path in notes else line)
    return "\n".join(head + lines) + "\n"
