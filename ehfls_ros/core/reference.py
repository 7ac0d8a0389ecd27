"""Force reference signals with analytic derivatives up to the third (what backstepping needs)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from librt.vecs import vec

from .errors import ConfigError, SignalError
from .records import doubles
from .schema import param, validate_fields
from .signals import Derivs, Multisine, SteppedSine, multisine, stepped_sine_problem

KINDS = ("sine", "step", "chirp", "random", "csv", "stepped_sine")


@dataclass(frozen=True)
class ReferenceParams:
    kind: str = param("sine", "", "reference signal", choices=KINDS)
    amplitude: float = param(5000.0, "N", "amplitude (sine, chirp, random) or step height", 0.0, 1e6)
    frequency: float = param(15.0, "Hz", "sine frequency", 0.0, 500.0)
    offset: float = param(0.0, "N", "constant added to the signal", -1e6, 1e6)
    step_time: float = param(0.1, "s", "time of the step", 0.0, 1e6)
    chirp_start_frequency: float = param(1.0, "Hz", "chirp frequency at t = 0", 0.0, 500.0)
    chirp_end_frequency: float = param(30.0, "Hz", "chirp frequency at t = chirp_duration", 0.0, 500.0)
    chirp_duration: float = param(10.0, "s", "duration of the sweep (it then repeats)", 1e-3, 1e6)
    random_max_frequency: float = param(15.0, "Hz", "band limit of the random reference", 0.1, 500.0)
    random_period: float = param(10.0, "s", "period of the random multisine", 0.5, 1e4)
    csv_file: str = param("", "", "CSV with columns time (s), force (N) for kind csv")
    stepped_frequencies: tuple[float, ...] = param(
        (10.0,), "Hz", "stepped_sine: amplitude sin(2 pi f (t - t_i)) at each frequency in "
        "turn, each from a zero of the sine (core/signals.SteppedSine); 0 after the last")
    stepped_periods: tuple[int, ...] = param(
        (10,), "1", "stepped_sine: whole periods at each of stepped_frequencies")

    def __post_init__(self) -> None:
        validate_fields(self)
        problem = stepped_sine_problem(self.stepped_frequencies, self.stepped_periods)
        if problem is not None:
            raise ConfigError(f"{type(self).__name__}.stepped_frequencies/stepped_periods: "
                              f"{problem}")

REFERENCE_BLOCK: Final = 1000  # samples of the reference evaluated at once (at_sample)


class Reference:
    """r(t) and its first three time derivatives, evaluated on arrays of times."""

    def __init__(self, params: ReferenceParams, seed: int = 0):
        self.params = params
        self._multisine: Multisine | None = None
        self._spline = None
        self._stepped: SteppedSine | None = None
        if params.kind == "stepped_sine":
            self._stepped = SteppedSine(params.stepped_frequencies, params.stepped_periods)
        elif params.kind == "random":
            self._multisine = multisine(
                params.amplitude, params.random_max_frequency, params.random_period, [seed, 29]
            )
        elif params.kind == "csv":
            self._spline = _load_csv(params.csv_file)
        # the block of samples at_sample() reads from, and its first sample (-1: none yet)
        # (unboxed arrays: compiled, an item is a C load)
        self._block: tuple[vec[float], vec[float], vec[float], vec[float]] = (
            vec[float](), vec[float](), vec[float](), vec[float]())
        self._block_start = -1


    def at_sample(self, k: int, sample_time: float) -> tuple[float, float, float, float]:
        """r and its derivatives at t = k sample_time, evaluated in blocks of REFERENCE_BLOCK samples
        (the offline simulator and the reference node both use this, so they agree exactly)."""
        start = (k // REFERENCE_BLOCK) * REFERENCE_BLOCK
        if start != self._block_start:
            r, r1, r2, r3 = self.evaluate_samples(start, REFERENCE_BLOCK, sample_time)
            self._block = (doubles(r), doubles(r1), doubles(r2), doubles(r3))
            self._block_start = start
        i = k - start
        b = self._block
        return b[0][i], b[1][i], b[2][i], b[3][i]

    def evaluate_samples(self, start: int, count: int, sample_time: float) -> Derivs:
        """:meth:`evaluate` at t = (start + i) sample_time, i < count (faster for ``random``)."""
        if self._multisine is not None:
            r, r1, r2, r3 = self._multisine.evaluate_samples(start, count, sample_time)
            return (self.params.offset + r, r1, r2, r3)
        return self.evaluate((start + np.arange(count)) * sample_time)

    def evaluate(self, t: np.ndarray) -> Derivs:
        t = np.asarray(t, dtype=float)
        p = self.params
        zero = np.zeros_like(t)
        if p.kind == "sine":
            w = 2.0 * math.pi * p.frequency
            s, c = np.sin(w * t), np.cos(w * t)
            a = p.amplitude
            return (p.offset + a * s, a * w * c, -a * w**2 * s, -a * w**3 * c)
        if p.kind == "step":
            return (p.offset + np.where(t >= p.step_time, p.amplitude, 0.0), zero, zero, zero)
        if p.kind == "chirp":
            tt = np.mod(t, p.chirp_duration)
            k = (p.chirp_end_frequency - p.chirp_start_frequency) / p.chirp_duration
            ph = 2.0 * math.pi * (p.chirp_start_frequency * tt + 0.5 * k * tt**2)
            d1 = 2.0 * math.pi * (p.chirp_start_frequency + k * tt)
            d2 = 2.0 * math.pi * k
            s, c = np.sin(ph), np.cos(ph)
            a = p.amplitude
            return (
                p.offset + a * s,
                a * c * d1,
                a * (-s * d1**2 + c * d2),
                a * (-c * d1**3 - 3.0 * s * d1 * d2),
            )
        if self._stepped is not None:
            s, c, ws = self._stepped.evaluate(t)
            a = p.amplitude
            return (p.offset + a * s, a * ws * c, -a * ws**2 * s, -a * ws**3 * c)
        if self._multisine is not None:
            r, r1, r2, r3 = self._multisine.evaluate(t)
            return (p.offset + r, r1, r2, r3)
        assert self._spline is not None
        sp = self._spline
        tc = np.clip(t, sp.x[0], sp.x[-1])
        inside = (t >= sp.x[0]) & (t <= sp.x[-1])
        return (
            p.offset + sp(tc),
            np.where(inside, sp(tc, 1), 0.0),
            np.where(inside, sp(tc, 2), 0.0),
            np.where(inside, sp(tc, 3), 0.0),
        )


def _load_csv(path_text: str):  # type: ignore[no-untyped-def]
    from scipy.interpolate import CubicSpline

    if not path_text:
        raise SignalError("reference: kind csv needs csv_file")
    path = Path(path_text)
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except OSError as exc:
        raise SignalError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise SignalError(f"{path}: not a numeric CSV of time,force ({exc})") from None
    if data.shape[1] < 2 or data.shape[0] < 4:
        raise SignalError(f"{path}: needs two columns (time s, force N) and >= 4 rows")
    t, f = data[:, 0], data[:, 1]
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
        raise SignalError(f"{path}: contains non-finite values")
    if np.any(np.diff(t) <= 0):
        raise SignalError(f"{path}: time column must be strictly increasing")
    return CubicSpline(t, f, bc_type="natural")
