"""Process layouts against each other in one hour: bench/graph.py's realtime run (NAFBC,
random, recorder) for each layout in turn, alternating, ``--rounds`` times, each with the
machine's floor just before it. Writes bench/results/graph_ab_layout.json and prints the
table docs/decisions/013-composed-rig.md quotes.

    python bench/graph_ab.py [--layouts composed grouped] [--rounds 2] [--duration 60] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
from pathlib import Path

from bench.graph import FLOOR_DURATION, realtime
from bench.machine import python_loop_s
from bench.timer_floor import run_floor
from ehfls_ros.interface import LAYOUTS
from ehfls_ros.launch.topology import DEFAULT_RT_PRIORITY

OUT = Path(__file__).parent / "results" / "graph_ab_layout.json"


def _row(layout: str, rt: dict, floor: dict, loop_s: float) -> dict:
    lat = rt["sensor_to_command_latency_s"]
    over = rt["overload"] or {}
    return {"layout": layout, "graph_cpu_cores": rt["graph_cpu_cores"],
            "graph_cpu_cores_whole_run": rt["graph_cpu_cores_whole_run"],
            "stalls_over_10_ms": over.get("stalls_over"),
            "longest_stall_s": over.get("longest_stall_s"),
            "late_commands": rt["late_commands"],
            "latency_p50_s": lat.get("p50"), "latency_p99_s": lat.get("p99"),
            "bag_samples_lost_max": max(rt["bag_samples_lost"].values()),
            "monitor_lost_samples": rt["monitor_lost_samples"],
            "controller_samples_lost": rt["samples_lost_at_controller"],
            "rmse_N": rt["rmse_N"], "safety_events": len(rt["safety_events"]),
            "vm_steal_s": rt["vm_steal"].get("total_s"),
            "floor_period_deviation_p99_s": floor["period_deviation_p99_s"],
            "floor_cpu_cores": floor["cpu_cores"],
            "memory_peak_mb_per_process": rt["memory_peak_mb_per_process"],
            "python_loop_s": loop_s}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--layouts", nargs="+", choices=LAYOUTS, default=["composed", "grouped"])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "98")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=Path(__file__).parent).stdout.strip()
    rows, raw = [], []
    with tempfile.TemporaryDirectory(prefix="ehfls-ab-") as d:
        for r in range(args.rounds):
            for layout in args.layouts:
                loop_s = python_loop_s()  # the machine's speed (bench/machine.py)
                floor = run_floor("grid", DEFAULT_RT_PRIORITY["realtime"], FLOOR_DURATION)
                rt = realtime(args.duration, layout, None, Path(d) / f"{layout}{r}")
                rows.append(_row(layout, rt, floor, loop_s))
                raw.append({"layout": layout, "round": r, "floor": floor, "realtime": rt})
                print(json.dumps(rows[-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "about": f"bench/graph_ab.py at {commit}: {args.rounds} alternating rounds of "
                 f"{', '.join(args.layouts)}, {args.duration:g} s realtime NAFBC each",
        "rows": rows, "runs": raw}, indent=1) + "\n")
    cols = ("layout", "graph_cpu_cores", "stalls_over_10_ms", "late_commands", "latency_p99_s",
            "bag_samples_lost_max", "monitor_lost_samples", "rmse_N", "vm_steal_s",
            "floor_period_deviation_p99_s", "python_loop_s")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for row in rows:
        print("| " + " | ".join(f"{row[c]:.4g}" if isinstance(row[c], float) else str(row[c])
                                for c in cols) + " |")


if __name__ == "__main__":
    main()
