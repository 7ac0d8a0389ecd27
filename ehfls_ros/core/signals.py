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
