"""The robustness study's speed: the 5 built-in laws x 2 scenarios x 100 drawn plants x 5 s
(5000 simulated seconds) on every core, against the 10 s target, with the machine's floor
(bench/machine.py) measured before and after. Writes bench/results/robustness.json (the
wall times, the floor and the study's summary); ``--plant-model hifi`` for the hifi plant
(results/robustness_hifi.json).

``--ablation``: instead, what adaptation and the fuzzy terms pay on those plants: ABC, NAFBC
and abc_beta against themselves with that part switched off (the same gains otherwise, the
same drawn plants), paired differences with bootstrap intervals; with ``--controllers FILE``
for another set of gains. Writes bench/results/robustness_ablation.json.

``python bench/robustness.py [--draws 100] [--jobs N] [--runs 1] [--plant-model paper|hifi]
[--ablation] [--controllers F]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bench.machine import python_loop_s
from ehfls_ros.core import laws, native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.params import PLANT_MODELS, config_dir
from ehfls_ros.core.robustness import bootstrap_ci, load_uncertainty, run_study
from ehfls_ros.core.tuning import NESTED

OUT = Path(__file__).parent / "results" / "robustness.json"
# the structural gains: everything backstepping is tuned over (the larger laws add rates)
STRUCTURE = tuple(laws.law("backstepping").tuning_space)
TARGET_S = 10.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--runs", type=int, default=1, help="repeat, keep every wall time")
    ap.add_argument("--plant-model", choices=PLANT_MODELS, default="paper")
    ap.add_argument("--ablation", action="store_true")
    ap.add_argument("--controllers", metavar="FILE")
    ap.add_argument("--out", metavar="FILE")
    a = ap.parse_args()
    rig, exp = load_rig("rig"), load_experiment().with_duration(5.0)
    gains = load_controllers(Path(a.controllers) if a.controllers else None)
    if a.ablation:
        return ablation(a, rig, gains, exp)
    # the hifi plant's study draws its own distributions (the command delay, beta_e's drift)
    drawn = load_uncertainty(config_dir() / "uncertainty.hifi.yaml"
                             if a.plant_model == "hifi" else None)
    floors, walls, study = [python_loop_s()], [], None
    for _ in range(a.runs):
        study = run_study(list(laws.BUILTIN), ["random", "step"], a.draws, drawn,
                          rig, gains, exp, seed=0, jobs=a.jobs, plant_model=a.plant_model)
        walls.append(study.wall_time_s)
        simulated = len(study.outcomes) * exp.duration
        print(f"{len(study.outcomes)} runs, {simulated:.0f} simulated s in {study.wall_time_s:.1f} s "
              f"wall on {a.jobs} job(s) (target {TARGET_S:.0f} s; core compiled: {native_active()})")
    # read once, before anything else forks: platform.processor() runs `uname -p` in a
    # forked child whose peak is this process's size, which the children's peak then says
    memory = _memory()
    floors.append(python_loop_s())
    print(f"machine floor (2e7 additions): {floors[0]:.2f} s before, {floors[1]:.2f} s after")
    print("peak resident memory: " + ", ".join(f"{k} {v:.0f} MB" for k, v in memory.items()))
    assert study is not None
    out = Path(a.out) if a.out else (OUT if a.plant_model == "paper"
                                     else OUT.with_name(f"robustness_{a.plant_model}.json"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "machine": platform.processor() or platform.machine(), "cores": os.cpu_count(),
        "jobs": a.jobs, "compiled_core": native_active(), "plant_model": a.plant_model,
        "laws": list(laws.BUILTIN), "runs": len(study.outcomes),
        "simulated_s": len(study.outcomes) * exp.duration, "wall_s": walls, "target_s": TARGET_S,
        "floor_python_loop_s": floors, "memory_peak_mb": memory, "summary": study.summary},
        indent=1) + "\n")
    return 0


def ablation(a: argparse.Namespace, rig: Any, gains: Any, exp: Any) -> int:
    """Adaptation, fuzzy adaptation and abc_beta's theta_6 terms switched off on the study's
    plants, paired."""
    nafbc_off = gains.with_gains("nafbc", **dict.fromkeys(NESTED["nafbc"][1], 0.0))
    structure = {k: getattr(gains.gains("abc_beta"), k) for k in STRUCTURE}
    variants = {  # (law, what is switched off): the law run instead, and its gains
        ("abc", "adaptation off"): ("abc", gains.with_gains(
            "abc", **dict.fromkeys(NESTED["abc"][1], 0.0))),
        ("nafbc", "fuzzy adaptation off"): ("nafbc", nafbc_off),
        ("nafbc", "all adaptation off"): ("nafbc", nafbc_off.with_gains(
            "nafbc", **dict.fromkeys(NESTED["abc"][1], 0.0))),
        # identification_rate 0 stops the identification of theta_6 and theta_5 (one
        # gradient on both); their Lyapunov rates stay
        ("abc_beta", "identification of theta_6 and theta_5 off"): ("abc_beta", gains.with_gains(
            "abc_beta", identification_rate=0.0)),
        # rate_theta6 and identification_rate 0: theta_6 fixed, and theta_5's
        # identification stopped with it (theta_2, theta_5's Lyapunov rates stay)
        ("abc_beta", "theta_6 fixed, theta_5's identification off"): ("abc_beta", gains.with_gains(
            "abc_beta", **dict.fromkeys(NESTED["abc_beta"][1], 0.0))),
        ("abc_beta", "all adaptation off: backstepping with its structural gains"): (
            "backstepping", gains.with_gains("backstepping", **structure)),
    }
    u, sc = load_uncertainty(), ["random", "step"]
    laws = sorted({law for law, _ in variants})
    on = run_study(laws, sc, a.draws, u, rig, gains, exp, 0, a.jobs)
    rmse_on = {(o["algorithm"], o["scenario"], o["draw"]): o["rmse"] for o in on.outcomes}
    rows = []
    for (alg, variant), (instead, g) in variants.items():
        st = run_study([instead], sc, a.draws, u, rig, g, exp, 0, a.jobs)
        rmse_off = {(alg, o["scenario"], o["draw"]): o["rmse"] for o in st.outcomes}
        for scen in sc:
            keys = sorted(k for k in rmse_off if k[1] == scen)
            d = np.array([rmse_on[k] - rmse_off[k] for k in keys])
            lo, hi = bootstrap_ci(d, seed=len(rows))
            a_on = np.array([rmse_on[k] for k in keys])
            a_off = np.array([rmse_off[k] for k in keys])
            rows.append({"law": alg, "switched off": variant, "scenario": scen, "draws": len(keys),
                         "mean_difference": float(d.mean()), "ci": [lo, hi],
                         "worst_on": float(a_on.max()), "worst_off": float(a_off.max()),
                         "p90_on": float(np.quantile(a_on, 0.9)),
                         "p90_off": float(np.quantile(a_off, 0.9))})
            print(f"{alg} - ({variant}), {scen}: mean {d.mean():+.1f} N [{lo:+.1f}, {hi:+.1f}], "
                  f"p90 {rows[-1]['p90_on']:.0f} vs {rows[-1]['p90_off']:.0f}, worst "
                  f"{rows[-1]['worst_on']:.0f} vs {rows[-1]['worst_off']:.0f} N")
    out = Path(a.out) if a.out else OUT.with_name("robustness_ablation.json")
    out.write_text(json.dumps({"draws": a.draws, "controllers": a.controllers or "config/controllers.yaml",
                               "rows": rows}, indent=1) + "\n")
    return 0


def _memory() -> dict[str, float]:
    """Peak resident memory (MB): this process (the study's parent, with the results), and
    the largest of its waited-for worker processes (Linux's ru_maxrss of the children)."""
    import resource

    return {"parent": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "largest_worker": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}


if __name__ == "__main__":
    sys.exit(main())
