"""`ehfls tune`'s wall time, and whether it still finds what the committed report found:
the nominal procedure (and with ``--robust K`` the robust one over K drawn plants), run as
a user runs it (``python -m ehfls_ros tune``, 2 jobs) into a temporary directory; every
law's 600 objective values compared with the committed report's (docs/tuning_results.json,
docs/tuning_results.robust.json). Writes bench/results/tune_speed.json with the machine's
floor (bench/machine.py) before and after.

    python bench/tune_speed.py [--robust 8] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.machine import python_loop_s

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).parent / "results" / "tune_speed.json"
TARGETS_S = {"nominal": 30.0, "robust": 180.0}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robust", type=int, default=0, metavar="K")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    kind = "robust" if a.robust else "nominal"
    committed = json.loads((ROOT / "docs" / ("tuning_results.robust.json" if a.robust
                                             else "tuning_results.json")).read_text())
    floors = [python_loop_s()]
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "ehfls_ros", "tune", "--jobs", str(a.jobs),
               "--out", str(Path(tmp) / "gains.yaml"), "--report", str(report)]
        if a.robust:
            cmd += ["--robust", str(a.robust)]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
        wall = time.perf_counter() - t0
        got = json.loads(report.read_text())
    floors.append(python_loop_s())
    laws = []
    for mine, theirs in zip(got["results"], committed["results"]):
        same = mine["history"] == theirs["history"] and mine["best_gains"] == theirs["best_gains"]
        laws.append({"algorithm": mine["algorithm"], "seconds": mine["seconds"],
                     "best_objective": mine["best_objective"],
                     "same_as_committed_report": same})
        print(f"{mine['algorithm']:<13} {mine['seconds']:6.1f} s  best {mine['best_objective']:.1f} N"
              f"  {'the committed report' if same else 'DIFFERS from the committed report'}")
    print(f"ehfls tune ({kind}): {wall:.1f} s wall on {a.jobs} jobs (target "
          f"{TARGETS_S[kind]:.0f} s); floor {floors[0]:.2f} s before, {floors[1]:.2f} s after")
    results = json.loads(OUT.read_text()) if OUT.exists() else {}
    # the largest process of the run, `ehfls tune` or one of its pool's workers (Linux's
    # ru_maxrss of the waited-for descendants)
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak resident memory of its largest process: {peak_mb:.0f} MB")
    results[kind] = {"robust_plants": a.robust, "jobs": a.jobs, "wall_s": wall,
                     "target_s": TARGETS_S[kind], "floor_python_loop_s": floors,
                     "largest_process_peak_mb": peak_mb, "laws": laws}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=1) + "\n")
    return 0 if all(row["same_as_committed_report"] for row in laws) else 1


if __name__ == "__main__":
    sys.exit(main())
