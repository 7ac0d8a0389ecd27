"""The paper's comparison over evaluation seeds: the four laws on the rig preset (5 s, both
scenarios, config/controllers.yaml), seeds 0-9 (sensor noise, parameter-drift phases and the
random scenario's multisine change with the seed). Per scenario: how often the paper's order
NAFBC < ABC < backstepping holds, each law's mean and standard deviation, its RMSE reduction
against PID+VF (mean, min, max), and paired differences with 95 % bootstrap intervals.
Writes bench/results/paper_seeds.json.

    python bench/paper_seeds.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.paper import PAPER_ALGORITHMS
from ehfls_ros.core.robustness import bootstrap_ci
from ehfls_ros.core.simulator import simulate

OUT = Path(__file__).parent / "results" / "paper_seeds.json"
PAIRS = (("abc", "backstepping"), ("nafbc", "abc"), ("nafbc", "backstepping"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    gains, exp, rig = load_controllers(), load_experiment(), load_rig("rig")
    seeds = range(args.seeds)
    out: dict[str, object] = {"seeds": list(seeds), "duration_s": exp.duration}
    for scenario in ("random", "step"):
        r = {a: np.array([simulate(a, scenario, rig, gains, exp, s, model=rig).metrics.rmse
                          for s in seeds]) for a in PAPER_ALGORITHMS}
        order = int(np.sum((r["nafbc"] < r["abc"]) & (r["abc"] < r["backstepping"])))
        reduction = {a: 100.0 * (1.0 - r[a] / r["pid_vf"]) for a in PAPER_ALGORITHMS[1:]}
        out[scenario] = {
            "paper_order_holds_on_seeds": order,
            "rmse_N_mean_std": {a: [float(v.mean()), float(v.std(ddof=1))] for a, v in r.items()},
            "reduction_vs_pid_vf_percent_mean_min_max": {
                a: [float(v.mean()), float(v.min()), float(v.max())] for a, v in reduction.items()},
            "paired_difference_N_mean_ci95": {
                f"{x} - {y}": [float((r[x] - r[y]).mean()), *bootstrap_ci(r[x] - r[y], seed=i)]
                for i, (x, y) in enumerate(PAIRS)},
        }
        print(scenario, json.dumps(out[scenario]), flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
