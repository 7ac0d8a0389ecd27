"""Offline simulator speed: real-time factor of one 5 s run per controller and scenario
(rig preset), best of three, one process. Writes bench/results/sim_speed.json, which says
whether the core ran compiled (docs/performance.md)."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

from ehfls_ros.core import native_active
from ehfls_ros.core.config import load_controllers, load_experiment, load_rig
from ehfls_ros.core.simulator import simulate

OUT = Path(__file__).parent / "results" / "sim_speed.json"


def main() -> None:
    rig, gains = load_rig("rig"), load_controllers()
    exp = load_experiment().with_duration(5.0)
    rows = []
    print("core:", "compiled (mypyc)" if native_active() else "plain Python")
    for algorithm in ("pid_vf", "backstepping", "abc", "nafbc"):
        for scenario in ("random", "step"):
            best = min(_time(algorithm, scenario, rig, gains, exp) for _ in range(3))
            rows.append({"algorithm": algorithm, "scenario": scenario, "seconds": best,
                         "real_time_factor": exp.duration / best})
            print(f"{algorithm:<13}{scenario:<8}{exp.duration / best:7.1f}x real time")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                               "python": platform.python_version(), "target": 50.0,
                               "compiled_core": native_active(),
                               "runs": rows}, indent=1) + "\n")


def _time(algorithm, scenario, rig, gains, exp):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    simulate(algorithm, scenario, rig, gains, exp, seed=0)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
