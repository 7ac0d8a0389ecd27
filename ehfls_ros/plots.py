"""Figures like the paper's Figs. 6-13 (force tracking and error, with a zoomed panel), the
robustness study's and the frequency response's Bode plot."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .core.paper import LABELS


def tracking_figure(t: np.ndarray, reference: np.ndarray, force: np.ndarray, title: str,
                    path: Path, zoom: tuple[float, float] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, reference, force = np.asarray(t), np.asarray(reference), np.asarray(force)
    if zoom is None:
        mid = 0.5 * (t[0] + t[-1])
        zoom = (mid, min(mid + 0.2, t[-1]))
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), constrained_layout=True)
    ax = axes[0]
    ax.plot(t, reference, "k--", lw=0.8, label="reference")
    ax.plot(t, force, "C0", lw=0.8, label="force")
    ax.set_ylabel("force (N)")
    ax.set_title(f"{title}: (a) force loading tracking")
    ax.legend(loc="upper right")
    ax = axes[1]
    sel = (t >= zoom[0]) & (t <= zoom[1])
    ax.plot(t[sel], reference[sel], "k--", lw=1.0, label="reference")
    ax.plot(t[sel], force[sel], "C0", lw=1.0, label="force")
    ax.set_ylabel("force (N)")
    ax.set_title(f"partially enlarged view, {zoom[0]:.2f}-{zoom[1]:.2f} s")
    ax = axes[2]
    ax.plot(t, reference - force, "C3", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (N)")
    ax.set_title("(b) force loading tracking error")
    for a in axes:
        a.grid(True, alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking(results: Sequence[Any], path: Path) -> list[Path]:
    """One figure per simulated run; with several runs, ``path``'s stem gets a suffix."""
    out = []
    for r in results:
        p = path if len(results) == 1 else path.with_name(
            f"{path.stem}_{r.algorithm}_{r.scenario}{path.suffix}")
        title = f"{LABELS.get(r.algorithm, r.algorithm)}, {r.scenario} disturbance"
        out.append(tracking_figure(r.trace["t"], r.trace["reference"], r.trace["force"], title, p))
    return out


def robustness_figures(study: dict[str, Any], out: Path, label: Any = str) -> list[Path]:
    """A robustness study's figures (core/robustness.Study.as_dict()): the RMSE distribution
    of each law per scenario, and each law's RMSE against each uncertain parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rows = study["outcomes"]
    laws, scenarios, params = study["algorithms"], study["scenarios"], study["summary"]["parameters"]
    paths = []
    fig, axes = plt.subplots(1, len(scenarios), figsize=(5 * len(scenarios), 4), squeeze=False)
    for ax, s in zip(axes[0], scenarios):
        data = [[r["rmse"] for r in rows if r["scenario"] == s and r["algorithm"] == a] for a in laws]
        ax.boxplot(data, whis=(0, 100))
        ax.set_xticks(range(1, len(laws) + 1), [label(a) for a in laws], rotation=20)
        ax.set_title(f"{s}: RMSE over {study['draws']} drawn plants")
        ax.set_ylabel("RMSE (N)")
    fig.tight_layout()
    paths.append(out / "rmse_distribution.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    for s in scenarios:
        fig, axes = plt.subplots(1, len(params), figsize=(3.2 * len(params), 3.2), squeeze=False,
                                 sharey=True)
        for ax, p in zip(axes[0], params):
            for a in laws:
                sel = [r for r in rows if r["scenario"] == s and r["algorithm"] == a]
                ax.plot([r["factors"][p] for r in sel], [r["rmse"] for r in sel], ".", ms=4,
                        label=label(a))
            ax.set_xlabel(f"{p} (factor)")
        axes[0][0].set_ylabel("RMSE (N)")
        axes[0][-1].legend(fontsize=7)
        fig.suptitle(f"{s}: RMSE against each uncertain parameter")
        fig.tight_layout()
        paths.append(out / f"rmse_vs_parameters_{s}.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def bode_figure(responses: Sequence[Any], chirps: Sequence[Any], path: Path, label: Any = str,
                title: str = "") -> Path:
    """Bode plot of sine-dwell responses (core/frequency.DwellResponse), every law in one
    figure: gain in dB (re 1 N/N, or re 1 N/mm for the disturbance response) and phase, the
    standard errors as bars; a law's chirp H1 (core/frequency.ChirpResponse) as a thin line
    where its coherence exceeds 0.9."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
    chirp_of = {c.algorithm: c for c in chirps}
    disturbance = any(r.mode == "disturbance" for r in responses)
    offset = 60.0 if disturbance else 0.0  # dB re 1 N/m -> re 1 N/mm
    for i, r in enumerate(responses):
        color = f"C{i % 10}"
        f = [p.frequency for p in r.points]
        top.errorbar(f, [p.gain_db - offset if p.gain > 0 else np.nan for p in r.points],
                     yerr=[p.gain_db_se for p in r.points], fmt="o-", ms=3, lw=1.0,
                     color=color, label=label(r.algorithm))
        bottom.errorbar(f, [p.phase_deg for p in r.points],
                        yerr=[p.phase_se_deg for p in r.points], fmt="o-", ms=3, lw=1.0,
                        color=color)
        c = chirp_of.get(r.algorithm)
        if c is not None:
            keep = np.asarray(c.coherence) > 0.9
            cf = np.where(keep, c.frequency, np.nan)
            top.plot(cf, c.gain_db, "-", lw=0.6, alpha=0.6, color=color)
            bottom.plot(cf, c.phase_deg, "-", lw=0.6, alpha=0.6, color=color)
    if not disturbance:
        top.axhline(-3.0103, color="0.5", lw=0.6, ls="--")
        bottom.axhline(-90.0, color="0.5", lw=0.6, ls="--")
    top.set_xscale("log")
    top.set_ylabel("gain (dB re 1 N/mm)" if disturbance else "gain (dB)")
    bottom.set_ylabel("phase (deg)")
    bottom.set_xlabel("frequency (Hz)")
    top.set_title(title or "frequency response")
    top.legend(fontsize=8)
    for a in (top, bottom):
        a.grid(True, which="both", alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def surplus_figure(series: Sequence[tuple[Any, float]], path: Path, label: Any = str,
                   title: str = "") -> Path:
    """The surplus force in N/mm of the disturbance cylinder's true position over frequency,
    every law in one figure: ``series`` of (core/frequency.DwellResponse of mode
    disturbance, the commanded amplitude in m), a law's responses at several amplitudes one
    marker each. Points an interlock stopped are crosses (the stopped rig's, not the law's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    colors: dict[str, str] = {}
    amplitudes = sorted({a for _, a in series}, reverse=True)
    for r, amplitude in series:
        new = r.algorithm not in colors
        color = colors.setdefault(r.algorithm, f"C{len(colors) % 10}")
        marker = "os^dv"[amplitudes.index(amplitude) % 5]
        ran = [p for p in r.points if not p.interlock and p.gain > 0]
        stopped = [p for p in r.points if p.interlock and p.gain > 0]
        ax.plot([p.frequency for p in ran], [p.gain / 1e3 for p in ran], marker=marker, ms=4,
                lw=1.0, color=color, label=label(r.algorithm) if new else None)
        ax.plot([p.frequency for p in stopped], [p.gain / 1e3 for p in stopped], "x", ms=6,
                color=color)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("surplus force (N/mm)")
    shapes = ", ".join(f"{'os^dv'[i % 5]} {1e3 * a:g} mm" for i, a in enumerate(amplitudes))
    ax.set_title(title or "surplus force per mm of the disturbance cylinder's true position")
    ax.text(0.01, 0.99, f"markers: {shapes}; x: an interlock stopped the run",
            transform=ax.transAxes, va="top", fontsize=8)
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(True, which="both", alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
