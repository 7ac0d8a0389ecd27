"""What a node's log line costs the loop: rclpy's logger against NodeLog (ros/log.py), the
first call and the median of the next ``--calls``, in a child process with the nodes'
modules imported (rclpy's logger walks ``sys.modules`` for its caller) and rclpy
initialised (no node, no middleware traffic); stderr to /dev/null. ``--rounds`` children,
alternating which logger logs first. Writes bench/results/log_cost.json with the machine's
floor (bench/machine.py).

    python bench/log_cost.py [--calls 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from bench.machine import python_loop_s

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).parent / "results" / "log_cost.json"

CHILD = r'''
import json, statistics, sys, time
import rclpy
from rclpy.logging import get_logger
import ehfls_ros.nodes.registry  # every node's module, as the rig's process has them
from ehfls_ros.nodes import bag_recorder, controller, metrics, plant_sim, reference_generator
from ehfls_ros.nodes import disturbance_actuator
from ehfls_ros.ros.log import NodeLog

rclpy.init()
calls, order = int(sys.argv[1]), sys.argv[2].split(",")
loggers = {"rclpy": get_logger("ehfls.bench_a"), "NodeLog": NodeLog(get_logger("ehfls.bench_b"))}
out = {"modules_loaded": len(sys.modules)}
for name in order:
    log = loggers[name]
    t0 = time.perf_counter()
    log.info("first")
    first = time.perf_counter() - t0
    each = []
    for _ in range(calls):
        t0 = time.perf_counter()
        log.info("again")
        each.append(time.perf_counter() - t0)
    out[name] = {"first_s": first, "median_s": statistics.median(each), "max_s": max(each)}
print(json.dumps(out))
'''


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    floors = [python_loop_s()]
    rounds = []
    for i in range(a.rounds):
        order = ["rclpy", "NodeLog"] if i % 2 == 0 else ["NodeLog", "rclpy"]
        r = subprocess.run([sys.executable, "-c", CHILD, str(a.calls), ",".join(order)],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                           env=env, cwd=ROOT, check=True, timeout=120)
        got = json.loads(r.stdout)
        rounds.append({"order": order, **got})
        print(f"round {i + 1} ({' then '.join(order)}): " + "; ".join(
            f"{n} first {got[n]['first_s'] * 1e3:.2f} ms, then {got[n]['median_s'] * 1e3:.3f} ms"
            for n in ("rclpy", "NodeLog")))
    floors.append(python_loop_s())
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"calls": a.calls, "floor_python_loop_s": floors,
                               "rounds": rounds}, indent=1) + "\n")
    print(f"machine floor (2e7 additions): {floors[0]:.2f} s before, {floors[1]:.2f} s after")


if __name__ == "__main__":
    main()
