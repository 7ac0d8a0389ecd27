"""The timing floor of this machine: how regular a 1 kHz tick can be with nothing else to do.

The graph's realtime targets (p99 |period - 1 ms| <= 200 us) are set against nodes that do
work; this measures what an empty process gets, with the same measurement the nodes use
(``TickTimer`` against the wall-clock grid):

- ``grid``: the nodes' own loop (``spin_once_on_grid`` on an EventsExecutor: a timed wait of
  the executor, then, at realtime priority, a busy wait of the last 60 us);
- ``timer``: an rcl timer on an EventsExecutor, created on a grid instant (what the nodes
  used before the grid loop);
- ``sleep``: a plain loop that sleeps until each grid instant (``time.sleep``, no ROS).

Each at normal priority and at SCHED_FIFO 50 (as the launcher runs the rig), one child
process per run, alternating, ``--rounds`` times; CPU is the child's own (user + system).

    python bench/timer_floor.py [--duration 20] [--rounds 2] [--out bench/results/timer_floor.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PERIOD = 1e-3
KINDS = ("grid", "timer", "sleep")
PRIORITIES = (0, 50)


def _timer_on_grid_instant(node: Any, origin_ns: int, callback: Any) -> Any:
    """An rcl timer first ticks one period after it is created: create it on an instant."""
    from ehfls_ros.ros.clock import grid_now_ns

    period_ns = round(PERIOD * 1e9)
    now = grid_now_ns()
    target = origin_ns - ((origin_ns - now - 300_000) // period_ns) * period_ns
    time.sleep(max(0.0, (target - now - 200_000) / 1e9))
    while grid_now_ns() < target:
        pass
    return node.create_timer(PERIOD, callback)


def _child(kind: str, duration: float) -> dict[str, Any]:
    from ehfls_ros.protocol.timing import TickTimer
    from ehfls_ros.ros.clock import grid_now_ns
    from ehfls_ros.ros.sched import realtime_priority

    ticks = TickTimer(PERIOD)
    origin = grid_now_ns() + 200_000_000
    ticks.on_grid(origin)
    n = round(duration / PERIOD)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    if kind == "sleep":
        period_ns = round(PERIOD * 1e9)
        while grid_now_ns() < origin:
            time.sleep(0.01)
        k = (grid_now_ns() - origin) // period_ns + 1
        while ticks.ticks < n:
            delay = origin + k * period_ns - grid_now_ns()
            if delay > 0:
                time.sleep(delay / 1e9)
            ticks.tick(grid_now_ns())
            k = (grid_now_ns() - origin) // period_ns + 1
    else:
        import rclpy
        from rclpy.experimental import EventsExecutor

        from ehfls_ros.ros.clock import shared_grid_tick, spin_once_on_grid

        rclpy.init()
        try:
            node = rclpy.create_node("timer_floor")
            executor = EventsExecutor()
            executor.add_node(node)
            while grid_now_ns() < origin - 20_000_000:
                executor.spin_once(timeout_sec=0.01)
            cpu0 = resource.getrusage(resource.RUSAGE_SELF)
            if kind == "grid":
                shared_grid_tick(PERIOD, origin, 0.0, lambda: ticks.tick(grid_now_ns()))
                while ticks.ticks < n:
                    spin_once_on_grid(executor, 0.1)
            else:
                _timer_on_grid_instant(node, origin, lambda: ticks.tick(grid_now_ns()))
                while ticks.ticks < n:
                    executor.spin_once(timeout_sec=0.1)
            node.destroy_node()
        finally:
            rclpy.try_shutdown()
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime) / duration
    s = ticks.summary()
    return {"kind": kind, "rt_priority": realtime_priority(), "ticks": s["ticks"],
            "mean_rate_hz": s["mean_rate_hz"], "overruns": s["overruns"],
            "period_deviation_p50_s": s["period_deviation_s"]["p50"],
            "period_deviation_p99_s": s["period_deviation_s"]["p99"],
            "period_deviation_max_s": s["period_deviation_s"]["max"],
            "lateness_p50_s": s["lateness_s"]["p50"], "lateness_p99_s": s["lateness_s"]["p99"],
            "cpu_cores": cpu}


def run_floor(kind: str, priority: int, duration: float) -> dict[str, Any]:
    """One child process ticking ``kind`` at ``priority`` for ``duration`` s: its figures."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="97")
    cmd = [sys.executable, __file__, "--child", kind, "--duration", str(duration)]
    if priority:
        cmd = ["chrt", "-f", str(priority), *cmd]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=duration + 60)
    if out.returncode != 0:
        raise SystemExit(f"timer_floor: {kind} at priority {priority} failed: "
                         f"{out.stderr.strip().splitlines()[-1:]}")
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "timer_floor.json"))
    ap.add_argument("--child", choices=KINDS, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(_child(a.child, a.duration)))
        return 0
    runs = []
    for r in range(a.rounds):
        for kind in KINDS:
            for prio in PRIORITIES:
                res = run_floor(kind, prio, a.duration)
                res["round"] = r
                runs.append(res)
                print(f"round {r} {kind:8s} prio {res['rt_priority']:2d}: period deviation "
                      f"p50/p99/max {res['period_deviation_p50_s'] * 1e6:5.0f} / "
                      f"{res['period_deviation_p99_s'] * 1e6:5.0f} / "
                      f"{res['period_deviation_max_s'] * 1e6:6.0f} us, lateness p50/p99 "
                      f"{res['lateness_p50_s'] * 1e6:4.0f} / {res['lateness_p99_s'] * 1e6:4.0f} us, "
                      f"overruns {res['overruns']}, cpu {res['cpu_cores']:.3f}", flush=True)
    Path(a.out).write_text(json.dumps({"duration_s": a.duration, "period_s": PERIOD,
                                       "runs": runs}, indent=1) + "\n")
    print(f"written: {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
