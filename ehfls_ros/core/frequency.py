"""The closed loop's frequency response, offline: sine dwell, a periodic-chirp H1 estimate and
the figures a force loading rig is judged by (docs/frequency.md).

Two responses:

- ``tracking``: the force against a sinusoidal force reference, the disturbance cylinder at
  rest (scenario ``none``);
- ``disturbance``: the surplus force, the force with a zero force reference against the
  disturbance cylinder's sinusoidal motion (its true position, which is what enters
  eq. (6); its own servo does not reach the commanded amplitude at high frequency).

The output is the **true** force at the sample instants (``force_true``: the physics, what the
specimen carries; the load cell's noise and A/D quantization are not in it), the input the
reference as sampled (tracking) or the disturbance cylinder's true position (disturbance).
Each dwell frequency is a run of its own from rest with the same seed (``sine_dwell``), or
every one in turn in one run of a stepped sine (``stepped_dwell``: the experiment
``ehfls frequency-response --graph`` runs through the ROS graph, fitted there from the bag,
whose force is the load cell's: ``output="load cell"`` fits the same signals offline). The
first whole periods of a dwell (at least ``settle`` s) are discarded, and amplitude and phase
are least-squares fits of ``a sin + b cos + c`` at the excitation frequency over whole
periods. Their uncertainty is the standard error of the same ratio fitted per block of
whole periods.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import ControllerConfig, ExperimentParams
from .disturbance import DisturbanceProfileParams
from .errors import ConfigError
from .params import RigParams
from .reference import ReferenceParams
from .schema import param, validate_fields
from .signals import SteppedSine
from .simulator import simulate

MODES = ("tracking", "disturbance")
HALF_POWER = 1.0 / math.sqrt(2.0)  # -3.01 dB
DOUBLE_TEN = (0.10, 10.0)  # amplitude error (fraction) and phase error (deg)
COHERENT = 0.9  # a chirp bin's coherence above which its H1 is trusted


@dataclass(frozen=True)
class ResponseSettings:
    """How a frequency response is measured (SI units; frequencies in Hz)."""

    f_min: float = param(1.0, "Hz", "lowest dwell frequency", 0.01, 500.0)
    f_max: float = param(200.0, "Hz", "highest dwell frequency (below the Nyquist frequency)",
                         0.01, 500.0)
    points: int = param(20, "1", "dwell frequencies, log-spaced from f_min to f_max", 1, 1000)
    frequencies: tuple[float, ...] = ()  # explicit dwell frequencies (Hz), instead of the grid
    amplitude: float = param(1000.0, "N", "amplitude of the sinusoidal force reference",
                             0.0, 1e6)
    disturbance_amplitude: float = param(5e-4, "m", "amplitude of the disturbance cylinder's "
                                         "sinusoidal position (disturbance response)", 0.0, 0.04)
    settle: float = param(2.0, "s", "discarded at the start of each run, rounded up to whole "
                          "periods (chirp: whole sweeps)", 0.0, 1e4)
    measure: float = param(1.0, "s", "fitted per dwell frequency, at least; whole periods",
                           1e-3, 1e4)
    min_periods: int = param(4, "1", "periods fitted per dwell frequency, at least", 1, 100000)
    blocks: int = param(8, "1", "blocks of whole periods the uncertainty is taken over, at "
                        "most", 2, 1000)
    sweep: float = param(4.0, "s", "chirp: duration of one sweep f_min -> f_max (the chirp "
                         "repeats; H1's frequency resolution is 1/sweep)", 0.1, 1e4)
    sweeps: int = param(4, "1", "chirp: sweeps averaged after the settling", 1, 1000)
    seed: int = param(0, "1", "seed of every run (sensor noise, drift phases)", 0, 2**31 - 1)

    def __post_init__(self) -> None:
        name = type(self).__name__
        for key, unit in (("amplitude", "N"), ("disturbance_amplitude", "m")):
            value = getattr(self, key)
            if not value > 0.0:
                raise ConfigError(f"{name}.{key} must be > 0 {unit}, got {value:g}")
        for f in self.frequencies:
            if not (math.isfinite(f) and f > 0.0):
                raise ConfigError(f"{name}.frequencies must be > 0 Hz, got {f:g}")
        validate_fields(self)
        if not self.frequencies and self.points > 1 and not self.f_min < self.f_max:
            raise ConfigError(f"{name}.f_min ({self.f_min:g} Hz) must be below f_max "
                              f"({self.f_max:g} Hz)")

    def dwell_frequencies(self) -> tuple[float, ...]:
        if self.frequencies:
            return tuple(sorted(self.frequencies))
        if self.points == 1:
            return (self.f_min,)
        return tuple(float(f) for f in np.geomspace(self.f_min, self.f_max, self.points))

    def check(self, rig: RigParams, chirp: bool = False) -> None:
        """Raise ConfigError, one line, when ``rig`` cannot be excited as asked."""
        dt = rig.integration.sample_time
        nyquist = 0.5 / dt
        highest = max(self.dwell_frequencies() + ((self.f_max,) if chirp else ()))
        if highest >= nyquist:
            raise ConfigError(f"{highest:g} Hz is at or above the Nyquist frequency "
                              f"{nyquist:g} Hz of the {dt * 1e3:g} ms sample time")
        ReferenceParams(kind="sine", amplitude=self.amplitude, frequency=highest)
        DisturbanceProfileParams(scenario="sine", amplitude=self.disturbance_amplitude,
                                 sine_frequency=min(self.dwell_frequencies()))
        if chirp and not self.f_min < self.f_max:
            raise ConfigError(f"{type(self).__name__}.f_min ({self.f_min:g} Hz) must be below "
                              f"f_max ({self.f_max:g} Hz) for the chirp")
        if chirp:
            _, f_end = chirp_sweep(self, dt)
            if f_end >= nyquist:
                raise ConfigError(f"the chirp, made whole cycles a sweep, ends at {f_end:g} Hz, "
                                  f"at or above the Nyquist frequency {nyquist:g} Hz")


# -- fitting --------------------------------------------------------------------------------
def fit_phasor(t: np.ndarray, y: np.ndarray, frequency: float) -> tuple[complex, float]:
    """Least-squares fit of ``y = a sin(w t) + b cos(w t) + c``, w = 2 pi ``frequency``: the
    phasor a + j b (y = |a + j b| sin(w t + arg(a + j b)) + c) and the residual's RMS."""
    w = 2.0 * math.pi * frequency
    t = np.asarray(t, float)
    basis = np.column_stack((np.sin(w * t), np.cos(w * t), np.ones_like(t)))
    coef, *_ = np.linalg.lstsq(basis, np.asarray(y, float), rcond=None)
    residual = np.asarray(y, float) - basis @ coef
    return complex(coef[0], coef[1]), float(np.sqrt(np.mean(residual**2)))


@dataclass(frozen=True)
class DwellPoint:
    """The response at one dwell frequency: output / input (``unit``), fitted over
    ``periods`` whole periods; the standard errors from ``blocks`` blocks of them."""

    frequency: float  # Hz
    gain: float  # |Y / X|
    gain_db: float  # 20 log10 gain
    phase_deg: float  # arg(Y / X), unwrapped over the dwell frequencies of a response
    gain_se: float  # standard error of gain
    gain_db_se: float
    phase_se_deg: float
    input_amplitude: float  # fitted, N (tracking) or m (disturbance)
    output_amplitude: float  # N
    distortion: float  # RMS of the output's fit residual / RMS of its fitted sinusoid
    saturation: float  # share of the fitted samples with the valve command at u_max
    periods: int
    blocks: int
    # an interlock that latched during the run (core/safety.py: the valve at null or held
    # from then on, so the point is the stopped rig's, not the law's), and when (s)
    interlock: str = ""
    interlock_time: float = math.nan


def dwell_point(t: np.ndarray, x: np.ndarray, y: np.ndarray, frequency: float, periods: int,
                blocks: int, saturation: float = 0.0, interlock: str = "",
                interlock_time: float = math.nan) -> DwellPoint:
    """Fit ``y`` against ``x`` at ``frequency`` over samples ``t`` (which cover ``periods``
    whole periods), and per block of ``periods // blocks`` periods for the uncertainty."""
    px, _ = fit_phasor(t, x, frequency)
    py, rms = fit_phasor(t, y, frequency)
    if px == 0:
        raise ConfigError(f"{frequency:g} Hz: the input has no component at the excitation "
                          f"frequency")
    if py == 0:  # no output at all (e.g. the force inside the joints' dead band throughout)
        return DwellPoint(frequency, 0.0, -math.inf, math.nan, math.nan, math.nan, math.nan,
                          abs(px), 0.0, math.nan, saturation, periods, blocks, interlock,
                          interlock_time)
    h = py / px
    per_block = periods // blocks
    period = 1.0 / frequency
    t0 = t[0]
    ratios = []
    for b in range(blocks):
        sel = (t >= t0 + (b * per_block - 1e-6) * period) & (
            t < t0 + ((b + 1) * per_block - 1e-6) * period)
        bx, _ = fit_phasor(t[sel], x[sel], frequency)
        by, _ = fit_phasor(t[sel], y[sel], frequency)
        ratios.append(by / bx if bx != 0 else complex(math.nan, math.nan))
    r = np.asarray(ratios)
    gain = abs(h)
    gain_se = float(np.std(np.abs(r), ddof=1) / math.sqrt(blocks))
    phase_se = float(np.degrees(np.std(np.angle(r / h), ddof=1)) / math.sqrt(blocks))
    db_se = 20.0 / math.log(10.0) * gain_se / gain
    distortion = rms / (abs(py) / math.sqrt(2.0))
    return DwellPoint(frequency, gain, 20.0 * math.log10(gain), math.degrees(np.angle(h)),
                      gain_se, db_se, phase_se, abs(px), abs(py), distortion, saturation,
                      periods, blocks, interlock, interlock_time)


def follow_phase(phase_deg: Sequence[float], trusted: Sequence[bool] | None = None) -> list[float]:
    """Phases (deg) unwrapped in order, each put within 180 deg of the last trusted one (NaN
    kept and skipped): np.unwrap's rule, but an untrusted point (low coherence) never moves
    the branch."""
    out: list[float] = []
    last: float | None = None
    for i, ph in enumerate(phase_deg):
        if not math.isfinite(ph):
            out.append(math.nan)
            continue
        value = ph if last is None else last + (ph - last + 180.0) % 360.0 - 180.0
        out.append(value)
        if trusted is None or trusted[i]:
            last = value
    return out


def _unwrapped(points: Sequence[DwellPoint]) -> tuple[DwellPoint, ...]:
    phases = follow_phase([p.phase_deg for p in points])
    return tuple(dataclasses.replace(p, phase_deg=ph) for p, ph in zip(points, phases))


# -- the figures ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Figure:
    """A frequency (Hz), or None with ``note`` saying why (not reached in the measured range)."""

    value: float | None
    note: str = ""

    def text(self) -> str:
        return f"{self.value:.1f} Hz" if self.value is not None else self.note


@dataclass(frozen=True)
class Figures:
    bandwidth: Figure  # gain first below -3 dB (1/sqrt(2))
    phase_90: Figure  # phase first at -90 deg
    double_ten: Figure  # highest f below which |gain - 1| <= 10 % and |phase| <= 10 deg


def _crossing(f: Sequence[float], y: Sequence[float], level: float, i: int) -> float:
    """Where ``y`` reaches ``level`` between points i-1 and i, linear in log f."""
    lf0, lf1 = math.log10(f[i - 1]), math.log10(f[i])
    y0, y1 = y[i - 1], y[i]
    share = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(10.0 ** (lf0 + min(max(share, 0.0), 1.0) * (lf1 - lf0)))


def _first_below(f: Sequence[float], y: Sequence[float], level: float, what: str) -> Figure:
    below = [i for i, v in enumerate(y) if v <= level]
    if not below:
        return Figure(None, f"not reached up to {f[-1]:g} Hz")
    i = below[0]
    if i == 0:
        return Figure(None, f"below the measured range: already {what} at {f[0]:g} Hz")
    return Figure(_crossing(f, y, level, i))


def figures(frequency: Sequence[float], gain: Sequence[float],
            phase_deg: Sequence[float]) -> Figures:
    """The -3 dB bandwidth, the -90 deg frequency and the double-ten frequency of a tracking
    response given at increasing ``frequency`` (Hz), interpolated between its points (dB and
    phase linear in log f); None, with the reason, when not reached in the range."""
    f = [float(v) for v in frequency]
    db = [20.0 * math.log10(g) if g > 0 else -math.inf for g in gain]
    ph = [float(v) for v in phase_deg]
    bandwidth = _first_below(f, db, 20.0 * math.log10(HALF_POWER), "below -3 dB")
    phase_90 = _first_below(f, ph, -90.0, "past -90 deg")
    amp, lag = DOUBLE_TEN
    bad = [i for i in range(len(f)) if abs(gain[i] - 1.0) > amp or abs(ph[i]) > lag]
    if not bad:
        ten = Figure(None, f"met over the whole range, up to {f[-1]:g} Hz")
    elif bad[0] == 0:
        ten = Figure(None, f"not met at the lowest frequency, {f[0]:g} Hz")
    else:
        i = bad[0]
        ends = []
        if abs(gain[i] - 1.0) > amp:
            ends.append(_crossing(f, gain, 1.0 + math.copysign(amp, gain[i] - 1.0), i))
        if abs(ph[i]) > lag:
            ends.append(_crossing(f, ph, math.copysign(lag, ph[i]), i))
        ten = Figure(min(ends))
    return Figures(bandwidth, phase_90, ten)


# -- measuring ------------------------------------------------------------------------------
@dataclass(frozen=True)
class DwellResponse:
    algorithm: str
    mode: str  # tracking or disturbance
    unit: str  # of gain: "N/N" or "N/m"
    points: tuple[DwellPoint, ...]
    nonfinite_commands: int = 0  # over every run: samples the law returned NaN or inf at
    # the output fitted: "true" (the specimen's force, offline) or "load cell" (its reading,
    # with the sensor's noise and quantization, as a bag records it: the graph's)
    output: str = "true"

    def figures(self) -> Figures | None:
        """The three figures (tracking) over the points below the first one an interlock
        stopped; None for the disturbance response."""
        if self.mode != "tracking":
            return None
        valid = list(self.points)
        stopped = next((i for i, p in enumerate(valid) if p.interlock), None)
        if stopped is not None:
            valid = valid[:stopped]
        if not valid:
            none = Figure(None, f"an interlock stopped every run (from "
                                f"{self.points[0].frequency:g} Hz)")
            return Figures(none, none, none)
        figs = figures([p.frequency for p in valid], [p.gain for p in valid],
                       [p.phase_deg for p in valid])
        if stopped is None:
            return figs
        at = self.points[stopped]
        why = f" (at {at.frequency:.3g} Hz the {at.interlock} interlock stopped the run)"

        def note(fig: Figure) -> Figure:
            return fig if fig.value is not None else Figure(None, fig.note + why)

        return Figures(note(figs.bandwidth), note(figs.phase_90), note(figs.double_ten))


Progress = Callable[[str], None]


def _runs(frequency: float, settings: ResponseSettings, dt: float) -> tuple[int, int, int, float]:
    """Settling periods, fitted periods (a multiple of the blocks), blocks, duration (s)."""
    settle = max(1, math.ceil(settings.settle * frequency - 1e-9))
    wanted = max(settings.min_periods, math.ceil(settings.measure * frequency - 1e-9), 2)
    blocks = min(settings.blocks, wanted)
    periods = blocks * math.ceil(wanted / blocks)
    return settle, periods, blocks, (settle + periods) / frequency + 2.0 * dt


def sine_dwell(algorithm: str, rig: RigParams, gains: ControllerConfig, model: RigParams,
               settings: ResponseSettings, mode: str = "tracking",
               progress: Progress | None = None) -> DwellResponse:
    """The sine-dwell response of ``algorithm`` (built from ``model``, the design model) on
    the plant ``rig``: one run per dwell frequency (core/simulator.simulate)."""
    if mode not in MODES:
        raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    settings.check(rig)
    dt = rig.integration.sample_time
    points = []
    nonfinite = 0
    for f in settings.dwell_frequencies():
        settle, periods, blocks, duration = _runs(f, settings, dt)
        t0 = settle / f
        if mode == "tracking":
            reference = ReferenceParams(kind="sine", amplitude=settings.amplitude, frequency=f)
            profile = None
        else:
            reference = ReferenceParams(kind="sine", amplitude=0.0, frequency=f)
            profile = DisturbanceProfileParams(scenario="sine",
                                               amplitude=settings.disturbance_amplitude,
                                               sine_frequency=f)
        experiment = ExperimentParams(duration=duration, settle_time=t0, reference=reference)
        res = simulate(algorithm, "none", rig, gains, experiment, settings.seed, model=model,
                       profile=profile)
        nonfinite += res.nonfinite_commands
        tr = res.trace
        t = tr["t"]
        i0 = math.ceil(t0 / dt - 1e-6)
        n = round(periods / f / dt)
        sel = slice(i0, i0 + n)
        x = tr["reference"] if mode == "tracking" else tr["dist_position_true"]
        umax = rig.valve.max_voltage
        sat = float(np.mean(np.abs(tr["valve_voltage"][sel]) >= umax * (1 - 1e-9)))
        points.append(dwell_point(t[sel], x[sel], tr["force_true"][sel], f, periods, blocks,
                                  sat, res.latched,
                                  res.latched_sample * dt if res.latched else math.nan))
        if progress is not None:
            p = points[-1]
            progress(f"{algorithm} {mode} {f:.3g} Hz: {p.gain_db:+.2f} dB, "
                     f"{p.phase_deg:+.1f} deg")
    return DwellResponse(algorithm, mode, "N/N" if mode == "tracking" else "N/m",
                         _unwrapped(points), nonfinite)


# -- the stepped sine: every dwell frequency in one run (the graph's measurement) ------------
OUTPUTS = ("true", "load cell")


@dataclass(frozen=True)
class SteppedPlan:
    """One run that dwells at each frequency in turn (core/signals.SteppedSine, reference
    kind and disturbance profile ``stepped_sine``), each for the settling and fitted whole
    periods sine_dwell's run at that frequency has; the next dwell starts where one ends."""

    frequencies: tuple[float, ...]  # Hz
    settle: tuple[int, ...]  # periods discarded at the start of each dwell
    periods: tuple[int, ...]  # periods fitted after them
    blocks: tuple[int, ...]
    starts: tuple[float, ...]  # s: each dwell's start, and the end of the last
    duration: float  # s: the run (the last dwell's end and two samples)

    @property
    def cycles(self) -> tuple[int, ...]:
        return tuple(a + b for a, b in zip(self.settle, self.periods))


def stepped_plan(settings: ResponseSettings, dt: float) -> SteppedPlan:
    """The stepped run of ``settings``' dwell frequencies, samples ``dt`` s apart."""
    freqs = settings.dwell_frequencies()
    runs = [_runs(f, settings, dt) for f in freqs]
    sine = SteppedSine(freqs, tuple(r[0] + r[1] for r in runs))
    return SteppedPlan(freqs, tuple(r[0] for r in runs), tuple(r[1] for r in runs),
                       tuple(r[2] for r in runs), tuple(float(v) for v in sine.starts),
                       sine.end + 2.0 * dt)


def stepped_excitation(settings: ResponseSettings, plan: SteppedPlan, mode: str
                       ) -> tuple[ReferenceParams, DisturbanceProfileParams | None]:
    """The force reference and the disturbance profile of a stepped run: a stepped-sine
    reference with the cylinder at rest (tracking), or a zero reference with the cylinder
    on a stepped-sine position (disturbance)."""
    if mode not in MODES:
        raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "tracking":
        return ReferenceParams(kind="stepped_sine", amplitude=settings.amplitude,
                               stepped_frequencies=plan.frequencies,
                               stepped_periods=plan.cycles), None
    return (ReferenceParams(kind="sine", amplitude=0.0, frequency=plan.frequencies[0]),
            DisturbanceProfileParams(scenario="stepped_sine",
                                     amplitude=settings.disturbance_amplitude,
                                     stepped_frequencies=plan.frequencies,
                                     stepped_periods=plan.cycles))


def fit_stepped(algorithm: str, mode: str, plan: SteppedPlan, dt: float, t: np.ndarray,
                x: np.ndarray, y: np.ndarray, u: np.ndarray, umax: float, latched: str = "",
                latched_sample: int = -1, nonfinite: int = 0, output: str = "true",
                progress: Progress | None = None) -> DwellResponse:
    """The dwell points of a stepped run from its per-sample signals (sample k at t = k dt):
    ``x`` the input (the reference, or the disturbance cylinder's true position), ``y`` the
    force, ``u`` the valve command; each dwell fitted over its periods after its settling,
    as sine_dwell fits a run of its own. A point whose fitted samples end after the
    ``latched`` interlock's sample is the stopped rig's."""
    if output not in OUTPUTS:
        raise ConfigError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    points = []
    for i, f in enumerate(plan.frequencies):
        i0 = math.ceil((plan.starts[i] + plan.settle[i] / f) / dt - 1e-6)
        n = round(plan.periods[i] / f / dt)
        if i0 + n > len(t):
            raise ConfigError(f"the run has {len(t)} samples; the dwell at {f:g} Hz needs "
                              f"{i0 + n}")
        sel = slice(i0, i0 + n)
        sat = float(np.mean(np.abs(u[sel]) >= umax * (1 - 1e-9)))
        stopped = bool(latched) and latched_sample < i0 + n
        points.append(dwell_point(t[sel], x[sel], y[sel], f, plan.periods[i], plan.blocks[i],
                                  sat, latched if stopped else "",
                                  latched_sample * dt if stopped else math.nan))
        if progress is not None:
            p = points[-1]
            progress(f"{algorithm} {mode} {f:.3g} Hz: {p.gain_db:+.2f} dB, "
                     f"{p.phase_deg:+.1f} deg")
    return DwellResponse(algorithm, mode, "N/N" if mode == "tracking" else "N/m",
                         _unwrapped(points), nonfinite, output)


def stepped_dwell(algorithm: str, rig: RigParams, gains: ControllerConfig, model: RigParams,
                  settings: ResponseSettings, mode: str = "tracking", output: str = "true",
                  progress: Progress | None = None) -> DwellResponse:
    """The sine-dwell response from one run of the stepped plan (core/simulator.simulate),
    the experiment ``ehfls frequency-response --graph`` runs through the graph. ``output``
    "true": the true force and the applied valve voltage; "load cell": the load cell's
    reading and the law's command, the signals a bag records (then the response is, to the
    bit, the graph's in lockstep)."""
    settings.check(rig)
    if output not in OUTPUTS:
        raise ConfigError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    dt = rig.integration.sample_time
    plan = stepped_plan(settings, dt)
    reference, profile = stepped_excitation(settings, plan, mode)
    first = plan.settle[0] / plan.frequencies[0]
    experiment = ExperimentParams(duration=plan.duration, settle_time=first,
                                  reference=reference)
    res = simulate(algorithm, "none", rig, gains, experiment, settings.seed, model=model,
                   profile=profile)
    tr = res.trace
    x = tr["reference"] if mode == "tracking" else tr["dist_position_true"]
    measured = output == "load cell"
    return fit_stepped(algorithm, mode, plan, dt, tr["t"], x,
                       tr["force"] if measured else tr["force_true"],
                       tr["command"] if measured else tr["valve_voltage"],
                       rig.valve.max_voltage, res.latched, res.latched_sample,
                       res.nonfinite_commands, output, progress)


@dataclass(frozen=True)
class ChirpResponse:
    """H1 = S_xy / S_xx of the force against a periodic chirp reference, on the grid k / sweep
    within [f_min, f_max], with the coherence; one run."""

    algorithm: str
    frequency: tuple[float, ...]
    gain: tuple[float, ...]
    phase_deg: tuple[float, ...]  # unwrapped along the bins of coherence > COHERENT
    coherence: tuple[float, ...]
    f_min: float
    f_max: float  # as swept: the requested one moved so that a sweep is whole cycles
    sweep: float  # s
    sweeps: int
    saturation: float = 0.0  # share of the analysed samples with the valve command at u_max
    interlock: str = ""  # an interlock that latched during the run (then H1 is the stopped rig's)

    @property
    def gain_db(self) -> tuple[float, ...]:
        return tuple(20.0 * math.log10(g) if g > 0 else -math.inf for g in self.gain)


def chirp_sweep(settings: ResponseSettings, dt: float) -> tuple[int, float]:
    """Samples per sweep and the end frequency that makes one sweep whole cycles, so that the
    repeating chirp is periodic and continuous: sweep (f_min + f_end) / 2 is an integer."""
    n = max(2, round(settings.sweep / dt))
    length = n * dt
    cycles = max(1, round(length * 0.5 * (settings.f_min + settings.f_max)))
    return n, 2.0 * cycles / length - settings.f_min


def chirp_response(algorithm: str, rig: RigParams, gains: ControllerConfig, model: RigParams,
                   settings: ResponseSettings) -> ChirpResponse:
    """H1 estimate from one run with a repeating linear chirp f_min -> f_max: the first whole
    sweeps covering ``settle`` are discarded, the next ``sweeps`` are Welch segments of one
    sweep each (rectangular window, no overlap: the excitation is periodic in them)."""
    from scipy import signal

    settings.check(rig, chirp=True)
    dt = rig.integration.sample_time
    n, f_end = chirp_sweep(settings, dt)
    length = n * dt
    settle = max(1, math.ceil(settings.settle / length - 1e-9))
    reference = ReferenceParams(kind="chirp", amplitude=settings.amplitude,
                                chirp_start_frequency=settings.f_min,
                                chirp_end_frequency=f_end, chirp_duration=length)
    total = (settle + settings.sweeps) * n
    experiment = ExperimentParams(duration=(total + 1) * dt, settle_time=settle * length,
                                  reference=reference)
    res = simulate(algorithm, "none", rig, gains, experiment, settings.seed, model=model)
    x = res.trace["reference"][settle * n:total]
    y = res.trace["force_true"][settle * n:total]
    u = res.trace["valve_voltage"][settle * n:total]
    saturation = float(np.mean(np.abs(u) >= rig.valve.max_voltage * (1 - 1e-9)))
    kw: dict[str, Any] = {"fs": 1.0 / dt, "window": "boxcar", "nperseg": n, "noverlap": 0,
                          "detrend": "constant"}
    f, pxx = signal.welch(x, **kw)
    _, pxy = signal.csd(x, y, **kw)
    _, coh = signal.coherence(x, y, **kw)
    band = (f >= settings.f_min - 1e-9) & (f <= f_end + 1e-9) & (pxx > 0)
    h = pxy[band] / pxx[band]
    coherence = [float(v) for v in coh[band]]
    phase = follow_phase(np.degrees(np.angle(h)).tolist(), [c > COHERENT for c in coherence])
    return ChirpResponse(algorithm, tuple(float(v) for v in f[band]),
                         tuple(float(v) for v in np.abs(h)), tuple(phase), tuple(coherence),
                         settings.f_min, f_end, length, settings.sweeps, saturation, res.latched)


# -- reporting ------------------------------------------------------------------------------
def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: None instead, in nested data."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def as_dict(response: DwellResponse, chirp: ChirpResponse | None = None) -> dict[str, Any]:
    """A law's response as JSON data (SI; None where a figure is not reached or a value is
    not defined: the dB and phase of a zero output)."""
    out: dict[str, Any] = {"algorithm": response.algorithm, "mode": response.mode,
                           "unit": response.unit, "output": response.output,
                           "nonfinite_commands": response.nonfinite_commands,
                           "dwell": [dataclasses.asdict(p) for p in response.points]}
    figs = response.figures()
    if figs is not None:
        out["figures"] = {k: dataclasses.asdict(v) for k, v in
                          (("bandwidth_hz", figs.bandwidth), ("phase_90_hz", figs.phase_90),
                           ("double_ten_hz", figs.double_ten))}
    if chirp is not None:
        out["chirp"] = dataclasses.asdict(chirp)
    return dict(_finite(out))


def _stopped(p: DwellPoint) -> str:
    return (f"  STOPPED: {p.interlock} interlock at {p.interlock_time:.3f} s"
            if p.interlock else "")


def format_response(response: DwellResponse, label: str) -> str:
    """A law's dwell table and, for tracking, its three figures."""
    lines = []
    if response.mode == "tracking":
        lines.append(f"{label}: {response.output} force / reference")
        lines.append(f"  {'f (Hz)':>8}{'gain':>9}{'dB':>9}{'+-dB':>7}{'phase':>9}{'+-deg':>7}"
                     f"{'dist %':>8}{'sat %':>7}")
        for p in response.points:
            lines.append(f"  {p.frequency:>8.3g}{p.gain:>9.4f}{p.gain_db:>9.2f}"
                         f"{p.gain_db_se:>7.2f}{p.phase_deg:>9.1f}{p.phase_se_deg:>7.1f}"
                         f"{100 * p.distortion:>8.1f}{100 * p.saturation:>7.1f}{_stopped(p)}")
        figs = response.figures()
        assert figs is not None
        lines.append(f"  -3 dB bandwidth: {figs.bandwidth.text()}; -90 deg: "
                     f"{figs.phase_90.text()}; double ten (10 %, 10 deg): "
                     f"{figs.double_ten.text()}")
    else:
        lines.append(f"{label}: {response.output} force / disturbance position: the surplus "
                     f"force (reference 0 N)")
        lines.append(f"  {'f (Hz)':>8}{'x_ex mm':>9}{'F N':>9}{'N/mm':>9}{'dB':>8}{'+-dB':>7}"
                     f"{'phase':>9}{'+-deg':>7}{'dist %':>8}{'sat %':>7}")
        for p in response.points:
            lines.append(f"  {p.frequency:>8.3g}{1e3 * p.input_amplitude:>9.3f}"
                         f"{p.output_amplitude:>9.1f}{p.gain / 1e3:>9.2f}"
                         f"{p.gain_db - 60.0:>8.2f}{p.gain_db_se:>7.2f}{p.phase_deg:>9.1f}"
                         f"{p.phase_se_deg:>7.1f}{100 * p.distortion:>8.1f}"
                         f"{100 * p.saturation:>7.1f}{_stopped(p)}")
        lines.append("  dB re 1 N/mm; x_ex: the disturbance cylinder's true amplitude reached")
    if any(p.interlock for p in response.points):
        lines.append("  STOPPED: an interlock (config/safety.yaml) latched and put the valve to "
                     "null: that point is the stopped rig's response, not the law's")
    if response.nonfinite_commands:
        lines.append(f"  the law returned a non-finite command at {response.nonfinite_commands} "
                     f"samples (0 V applied)")
    return "\n".join(lines)
