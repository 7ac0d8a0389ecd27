"""Signal building blocks with analytic derivatives (vectorised over time)."""

from __future__ import annotations

import numpy as np

Derivs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Multisine:
    """Periodic band-limited random signal: equal amplitudes at k / period for k = 1..n,
    random phases from the seed, scaled so that its peak over one period is ``amplitude``."""

    def __init__(self, amplitude: float, max_frequency: float, period: float, seed: list[int]):
        n = int(np.floor(max_frequency * period + 1e-9))
        if n < 1:
            raise ValueError("max_frequency * period must be >= 1")
        rng = np.random.default_rng(seed)
        self.omega = 2.0 * np.pi * np.arange(1, n + 1) / period
        self.phase = rng.uniform(0.0, 2.0 * np.pi, n)
        grid = np.arange(0.0, period, min(1e-3, period / 2000.0))
        peak = float(np.max(np.abs(self._sum(grid, 0))))
        self.scale = amplitude / peak if peak > 0 else 0.0

    def _sum(self, t: np.ndarray, order: int) -> np.ndarray:
        arg = np.outer(t, self.omega) + self.phase + order * (np.pi / 2.0)
        return np.asarray(np.sin(arg) @ (self.omega**order))

    def evaluate(self, t: np.ndarray) -> Derivs:
        t = np.asarray(t, dtype=float)
        arg = np.outer(t, self.omega) + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        w, s = self.omega, self.scale
        return (s * (sin @ np.ones_like(w)), s * (cos @ w), -s * (sin @ w**2), -s * (cos @ w**3))
