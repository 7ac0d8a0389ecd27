"""The robustness study's speed: 4 laws x 2 scenarios x 100 drawn plants x 5 s (4000
simulated seconds) on every core, against the 60 s target. Writes
bench/results/robustness.json (the wall time and the study's summary).

``python bench/robustness.py [--draws 100] [--jobs N] [--runs 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

from ehfls_ros.core import native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.paper import PAPER_ALGORITHMS
from ehfls_ros.core.robustness import load_uncertainty, run_study

OUT = Path(__file__).parent / "results" / "robustness.json"
TARGET_S = 60.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--runs", type=int, default=1, help="repeat, keep every wall time")
    a = ap.parse_args()
    rig, gains, exp = load_rig("rig"), load_controllers(), load_experiment().with_duration(5.0)
    walls, study = [], None
    for _ in range(a.runs):
        study = run_study(list(PAPER_ALGORITHMS), ["random", "step"], a.draws, load_uncertainty(),
                          rig, gains, exp, seed=0, jobs=a.jobs)
        walls.append(study.wall_time_s)
        simulated = len(study.outcomes) * exp.duration
        print(f"{len(study.outcomes)} runs, {simulated:.0f} simulated s in {study.wall_time_s:.1f} s "
              f"wall on {a.jobs} job(s) (target {TARGET_S:.0f} s; core compiled: {native_active()})")
    assert study is not None
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({
        "machine": platform.processor() or platform.machine(), "cores": os.cpu_count(),
        "jobs": a.jobs, "compiled_core": native_active(), "runs": len(study.outcomes),
        "simulated_s": len(study.outcomes) * exp.duration, "wall_s": walls, "target_s": TARGET_S,
        "summary": study.summary}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
