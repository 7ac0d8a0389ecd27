"""Signal building blocks with analytic derivatives (vectorised over time)."""

from __future__ import annotations

import math

import numpy as np

Derivs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Multisine:
    """Periodic band-limited random signal: equal amplitudes at k / period for k = 1..n,
    random phases from the seed, scaled so that its peak over one period is ``amplitude``.

    All its frequencies are harmonics of 1 / period, so on a grid of N points per period it
    is an inverse DFT of length N: one FFT gives a whole period of the signal and its
    derivatives (used for the peak and for sampled evaluation), instead of n sines per point.
    """

    PEAK_POINTS_MIN = 2000
    PEAK_SPACING = 1e-3  # s: the peak is taken on this grid (or finer, PEAK_POINTS_MIN per period)

    def __init__(self, amplitude: float, max_frequency: float, period: float, seed: list[int]):
        n = int(np.floor(max_frequency * period + 1e-9))
        if n < 1:
            raise ValueError("max_frequency * period must be >= 1")
        rng = np.random.default_rng(seed)
        self.period = period
        self.omega = 2.0 * np.pi * np.arange(1, n + 1) / period
        self.phase = rng.uniform(0.0, 2.0 * np.pi, n)
        self.scale = 1.0
        points = max(self.PEAK_POINTS_MIN, math.ceil(period / self.PEAK_SPACING - 1e-9))
        peak = float(np.max(np.abs(self._period_table(max(points, 2 * n + 2), 0)[0])))
        self.scale = amplitude / peak if peak > 0 else 0.0
        self._sample_tables: dict[float, Derivs | None] = {}

    def _period_table(self, points: int, orders: int) -> list[np.ndarray]:
        """The signal and its first ``orders`` derivatives at t = m period / points, m < points."""
        spectrum = np.zeros(points, dtype=complex)
        k = np.arange(1, len(self.omega) + 1)
        tables = []
        for order in range(orders + 1):
            spectrum[k] = (1j * self.omega) ** order * np.exp(1j * self.phase)
            tables.append(self.scale * points * np.fft.ifft(spectrum).imag)
        return tables

    def evaluate(self, t: np.ndarray) -> Derivs:
        t = np.asarray(t, dtype=float)
        arg = np.outer(t, self.omega) + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        w, s = self.omega, self.scale
        return (s * (sin @ np.ones_like(w)), s * (cos @ w), -s * (sin @ w**2), -s * (cos @ w**3))

    def evaluate_samples(self, start: int, count: int, sample_time: float) -> Derivs:
        """The signal at t = (start + i) sample_time, i < count: from a one-period table when
        the period is a whole number of samples (agrees with :meth:`evaluate` to rounding),
        otherwise by :meth:`evaluate`."""
        if sample_time not in self._sample_tables:
            per_period = self.period / sample_time
            points = round(per_period)
            table = None
            if abs(per_period - points) < 1e-9 * per_period and points > 2 * len(self.omega):
                x, v, a, j = self._period_table(points, 3)
                table = (x, v, a, j)
            self._sample_tables[sample_time] = table
        table = self._sample_tables[sample_time]
        if table is None:
            return self.evaluate((start + np.arange(count)) * sample_time)
        index = (start + np.arange(count)) % len(table[0])
        return (table[0][index], table[1][index], table[2][index], table[3][index])


_SHARED: dict[tuple[float, float, float, tuple[int, ...]], Multisine] = {}
_SHARED_MAX = 64


def multisine(amplitude: float, max_frequency: float, period: float, seed: list[int]
              ) -> Multisine:
    """A :class:`Multisine`, shared by every run of this process that asks for the same one
    (it never changes once built, and building it and its sampled table is a few inverse
    FFTs a run: a fifth of a 5 s run's time before, as every law of a study draws the same
    reference). At most _SHARED_MAX are kept, the oldest dropped first."""
    key = (float(amplitude), float(max_frequency), float(period), tuple(int(s) for s in seed))
    found = _SHARED.get(key)
    if found is None:
        found = Multisine(amplitude, max_frequency, period, list(seed))
        if len(_SHARED) >= _SHARED_MAX:
            _SHARED.pop(next(iter(_SHARED)), None)  # another thread may have dropped it
        _SHARED[key] = found
    return found


def stepped_sine_problem(frequencies: tuple[float, ...], periods: tuple[int, ...],
                         highest: float = 500.0) -> str | None:
    """Why ``frequencies`` (Hz) and ``periods`` are not a stepped sine's schedule, or None."""
    if not frequencies:
        return "needs at least one frequency"
    if len(periods) != len(frequencies):
        return (f"needs one whole number of periods per frequency: {len(frequencies)} "
                f"frequencies, {len(periods)} periods")
    for f in frequencies:
        if not (math.isfinite(f) and 0.0 < f <= highest):
            return f"frequencies must be > 0 and <= {highest:g} Hz, got {f!r}"
    for n in periods:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            return f"periods must be whole numbers >= 1, got {n!r}"
    return None


class SteppedSine:
    """A sine that dwells at each frequency f_i in turn for n_i whole periods:
    sin(2 pi f_i (t - t_i)) on [t_i, t_(i+1)), t_0 = 0, t_(i+1) = t_i + n_i / f_i; 0 before
    t = 0 and from the end on. Each dwell starts and ends at a zero of the sine, so the
    signal is continuous (its slope steps from 2 pi f_i to 2 pi f_(i+1)); with one frequency
    it is ``sin(2 pi f t)`` over the dwell."""

    def __init__(self, frequencies: tuple[float, ...], periods: tuple[int, ...]):
        problem = stepped_sine_problem(frequencies, periods)
        if problem is not None:
            raise ValueError(f"stepped sine: {problem}")
        self.frequencies = tuple(float(f) for f in frequencies)
        self.periods = tuple(periods)
        self.omega = 2.0 * math.pi * np.asarray(self.frequencies, dtype=float)
        starts = [0.0]
        for f, n in zip(self.frequencies, self.periods):
            starts.append(starts[-1] + n / f)
        self.starts = np.asarray(starts)  # t_0 .. t_N: the last is the end

    @property
    def end(self) -> float:
        return float(self.starts[-1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """sin and cos of the phase 2 pi f_i (t - t_i) and the rate w_i = 2 pi f_i, at ``t``
        (all three 0 outside the dwells)."""
        t = np.asarray(t, dtype=float)
        i = np.searchsorted(self.starts, t, side="right") - 1
        inside = (i >= 0) & (i < len(self.omega))
        j = np.clip(i, 0, len(self.omega) - 1)
        w = np.where(inside, self.omega[j], 0.0)
        arg = w * (t - self.starts[j])
        return (np.where(inside, np.sin(arg), 0.0), np.where(inside, np.cos(arg), 0.0), w)
