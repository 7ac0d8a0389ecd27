"""The offline simulator's speed, this checkout against another, alternating: each
measurement in a fresh process (``PYTHONPATH`` the checkout), the two checkouts taking
turns, so that an hour of the VM's varying speed falls on both alike. Per law and plant
model: a 5 s run on the ``rig`` preset, random scenario, best of three in the process; the
figure is simulated seconds per wall second. Both checkouts must have their core compiled
(``scripts/build_native.py`` in each, with this venv); the script says which ran compiled.
Writes bench/results/sim_ab.json.

    python bench/sim_ab.py --baseline /path/to/other/checkout [--rounds 3]
        [--laws pid_vf nafbc ...] [--plant-models paper hifi] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).parent / "results" / "sim_ab.json"

CHILD = """
import json, sys, time
from ehfls_ros.core import native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate
law, plant_model = sys.argv[1], sys.argv[2]
model, gains = load_rig("rig"), load_controllers()
rig, exp = model.with_plant_model(plant_model), load_experiment().with_duration(5.0)
best = float("inf")
for _ in range(4):  # the first warms the process up; the best of the other three
    t0 = time.perf_counter()
    simulate(law, "random", rig, gains, exp, seed=0, model=model)
    best = min(best, time.perf_counter() - t0) if _ else best
print(json.dumps({"factor": exp.duration / best, "compiled": native_active()}))
"""


def measure(checkout: Path, law: str, plant_model: str) -> dict[str, float | bool]:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    out = subprocess.run([sys.executable, "-c", CHILD, law, plant_model], env=env, cwd=checkout,
                         capture_output=True, text=True, check=True)
    result: dict[str, float | bool] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> int:
    from ehfls_ros.core import laws

    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", required=True, type=Path, help="the other checkout")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--laws", nargs="+", default=list(laws.BUILTIN))
    ap.add_argument("--plant-models", nargs="+", default=["paper", "hifi"])
    ap.add_argument("--out", type=Path, default=OUT, help="results file (default: %(default)s)")
    a = ap.parse_args()
    if not (a.baseline / "ehfls_ros").is_dir():
        print(f"sim_ab: {a.baseline} is not a checkout of ehfls_ros", file=sys.stderr)
        return 2
    sides = {"this": ROOT, "baseline": a.baseline.resolve()}
    rows = []
    for plant_model in a.plant_models:
        for law in a.laws:
            got: dict[str, list[float]] = {"this": [], "baseline": []}
            compiled = {}
            for r in range(a.rounds):
                order = ("this", "baseline") if r % 2 == 0 else ("baseline", "this")
                for side in order:
                    m = measure(sides[side], law, plant_model)
                    got[side].append(float(m["factor"]))
                    compiled[side] = bool(m["compiled"])
            row = {"plant_model": plant_model, "algorithm": law, "compiled": compiled,
                   "this": got["this"], "baseline": got["baseline"],
                   "ratio_of_medians": statistics.median(got["this"])
                   / statistics.median(got["baseline"])}
            rows.append(row)
            print(f"{plant_model:<6}{law:<13} this {min(got['this']):6.1f}-{max(got['this']):6.1f}x"
                  f"  baseline {min(got['baseline']):6.1f}-{max(got['baseline']):6.1f}x"
                  f"  ratio {row['ratio_of_medians']:.2f}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"baseline": str(a.baseline), "rounds": a.rounds,
                                 "scenario": "random", "duration_s": 5.0, "rows": rows},
                                indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
