"""Tracking metrics over an evaluation window, returned as data."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Metrics:
    """Metrics of one run over [window_start, window_end] (force in N, command in V)."""

    rmse: float  # eq. (49), N
    peak_error: float  # max |r - F|, N
    iae: float  # integral of |r - F| dt, N s
    peak_command: float  # max |u|, V
    saturation_fraction: float  # share of samples with |u| >= u_max
    chattering: float  # mean |u_k - u_{k-1}| / dt, V/s: total variation rate of the command
    command_hf_rms: float  # RMS of the command's content above hf_cutoff, V
    samples: int
    window_start: float
    window_end: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def compute_metrics(
    t: np.ndarray,
    reference: np.ndarray,
    force: np.ndarray,
    command: np.ndarray,
    max_voltage: float,
    settle_time: float,
    hf_cutoff: float = 50.0,
) -> Metrics:
    """Metrics of the samples with t >= settle_time (uniform sampling assumed for IAE, HF)."""
    t = np.asarray(t, float)
    mask = t >= settle_time - 1e-12
    if not np.any(mask):
        raise ValueError(f"no samples after the settle time {settle_time} s")
    tw = t[mask]
    e = np.asarray(reference, float)[mask] - np.asarray(force, float)[mask]
    u = np.asarray(command, float)[mask]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    n = int(e.size)
    du = np.abs(np.diff(u))
    hf = 0.0
    if n > 4 and dt > 0:
        spectrum = np.fft.rfft(u - u.mean())
        freqs = np.fft.rfftfreq(n, dt)
        spectrum[freqs < hf_cutoff] = 0.0
        hf = float(np.sqrt(np.mean(np.fft.irfft(spectrum, n) ** 2)))
    return Metrics(
        rmse=float(np.sqrt(np.mean(e**2))),
        peak_error=float(np.max(np.abs(e))),
        iae=float(np.sum(np.abs(e)) * dt),
        peak_command=float(np.max(np.abs(u))),
        saturation_fraction=float(np.mean(np.abs(u) >= max_voltage * (1 - 1e-9))),
        chattering=float(du.mean() / dt) if du.size and dt > 0 else 0.0,
        command_hf_rms=hf,
        samples=n,
        window_start=float(tw[0]),
        window_end=float(tw[-1]),
    )


class RunningMetrics:
    """Online RMSE / peak error / count, for the metrics node (same window rule)."""

    def __init__(self, settle_time: float):
        self.settle_time = settle_time
        self.reset()

    def reset(self) -> None:
        self.sum_sq = 0.0
        self.peak = 0.0
        self.count = 0

    def add(self, t: float, reference: float, force: float) -> None:
        if t < self.settle_time - 1e-12:
            return
        e = reference - force
        self.sum_sq += e * e
        self.count += 1
        if abs(e) > self.peak:
            self.peak = abs(e)

    @property
    def rmse(self) -> float:
        return (self.sum_sq / self.count) ** 0.5 if self.count else 0.0
