"""Offline simulator speed: real-time factor of one 5 s run per controller, scenario and
plant model (paper, hifi; rig preset), best of three, one process. Writes
bench/results/sim_speed.json, which says whether the core ran compiled
(docs/performance.md).

    python bench/sim_speed.py [--plant-models paper hifi]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from bench.machine import python_loop_s
from ehfls_ros.core import laws, native_active, native_build
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.params import PLANT_MODELS
from ehfls_ros.core.simulator import simulate

OUT = Path(__file__).parent / "results" / "sim_speed.json"
TARGETS = {"paper": 500.0, "hifi": 200.0}  # simulated s per wall s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plant-models", nargs="+", choices=PLANT_MODELS, default=list(PLANT_MODELS))
    args = ap.parse_args()
    model, gains = load_rig("rig"), load_controllers()
    exp = load_experiment().with_duration(5.0)
    rows = []
    floors = [python_loop_s()]
    print("core:", f"compiled (mypyc, {native_build()})" if native_active() else "plain Python",
          f"; machine floor (2e7 additions) {floors[0]:.2f} s")
    for plant_model in args.plant_models:
        rig = model.with_plant_model(plant_model)
        for algorithm in laws.BUILTIN:
            for scenario in ("random", "step"):
                best = min(_time(algorithm, scenario, rig, model, gains, exp) for _ in range(3))
                rows.append({"plant_model": plant_model, "algorithm": algorithm,
                             "scenario": scenario, "seconds": best,
                             "real_time_factor": exp.duration / best})
                print(f"{plant_model:<7}{algorithm:<13}{scenario:<8}"
                      f"{exp.duration / best:7.1f}x real time")
    floors.append(python_loop_s())
    print(f"machine floor after: {floors[1]:.2f} s")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                               "python": platform.python_version(), "target": TARGETS,
                               "compiled_core": native_active(), "build": native_build(),
                               "floor_python_loop_s": floors, "runs": rows}, indent=1) + "\n")


def _time(algorithm, scenario, rig, model, gains, exp):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    simulate(algorithm, scenario, rig, gains, exp, seed=0, model=model)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
