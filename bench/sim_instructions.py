"""The offline loop's cost a sample in instructions, counted by valgrind's callgrind: the same
figure at every hour of this VM, where its wall time varies by a factor of two from hour to
hour and by 30 % between alternating runs (bench/sim_ab.py). Per law and plant model, the
random scenario on the rig preset: the instructions inside run_loop of a 5 s run less those
of a 1 s run, over the 4000 samples between (a 1 s warm-up run first in each process, so
the first call's imports and tables are not counted); ``--baseline`` counts another checkout
the same way. Both cores must be compiled (scripts/build_native.py); the count is of the
compiled code. Writes bench/results/sim_instructions.json.

    python bench/sim_instructions.py [--baseline /path/to/checkout] [--laws ...]
        [--plant-models paper hifi] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).parent / "results" / "sim_instructions.json"
SHORT_S, LONG_S = 1.0, 5.0

CHILD = """
import sys
from ehfls_ros.core import native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate
law, plant_model, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
if not native_active():
    sys.exit("the core is not compiled in this checkout (scripts/build_native.py)")
model, gains = load_rig("rig"), load_controllers()
rig = model.with_plant_model(plant_model)
for d in (1.0, duration):  # the first warms the process up
    simulate(law, "random", rig, gains, load_experiment().with_duration(d), seed=0, model=model)
"""


def instructions(checkout: Path, law: str, plant_model: str, duration: float) -> int:
    """Instructions callgrind counts inside run_loop in one process (both runs of CHILD)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["valgrind", "--tool=callgrind", "--trace-children=yes",
               f"--callgrind-out-file={tmp}/cg.%p", "--collect-atstart=no",
               "--toggle-collect=CPyDef_simulator___run_loop",
               sys.executable, "-c", CHILD, law, plant_model, str(duration)]
        out = subprocess.run(cmd, env=dict(os.environ, PYTHONPATH=str(checkout)), cwd=checkout,
                             capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"sim_instructions: {checkout}: {out.stderr.strip().splitlines()[-1]}")
    found = re.findall(r"Collected : (\d+)", out.stderr)
    if not found:
        raise SystemExit("sim_instructions: callgrind reported no count")
    return sum(int(n) for n in found)


def per_sample(checkout: Path, law: str, plant_model: str) -> float:
    samples = round((LONG_S - SHORT_S) * 1000)
    return (instructions(checkout, law, plant_model, LONG_S)
            - instructions(checkout, law, plant_model, SHORT_S)) / samples


def main() -> int:
    from ehfls_ros.core import laws

    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", type=Path, help="another checkout, counted the same way")
    ap.add_argument("--laws", nargs="+", default=list(laws.BUILTIN))
    ap.add_argument("--plant-models", nargs="+", default=["paper", "hifi"])
    ap.add_argument("--out", type=Path, default=OUT, help="results file (default: %(default)s)")
    a = ap.parse_args()
    if shutil.which("valgrind") is None:
        print("sim_instructions: valgrind is not installed (apt install valgrind)", file=sys.stderr)
        return 2
    if a.baseline is not None and not (a.baseline / "ehfls_ros").is_dir():
        print(f"sim_instructions: {a.baseline} is not a checkout of ehfls_ros", file=sys.stderr)
        return 2
    rows = []
    for plant_model in a.plant_models:
        for law in a.laws:
            row: dict[str, object] = {"plant_model": plant_model, "algorithm": law,
                                      "this": per_sample(ROOT, law, plant_model)}
            line = f"{plant_model:<6}{law:<13}{row['this']:9.0f} instructions a sample"
            if a.baseline is not None:
                base = per_sample(a.baseline.resolve(), law, plant_model)
                row["baseline"] = base
                row["ratio"] = float(row["this"]) / base  # type: ignore[arg-type]
                line += f"  (baseline {base:.0f}, ratio {row['ratio']:.3f})"
            rows.append(row)
            print(line, flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({
        "baseline": str(a.baseline) if a.baseline else None, "scenario": "random",
        "samples_counted": round((LONG_S - SHORT_S) * 1000), "counted_in": "run_loop",
        "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
