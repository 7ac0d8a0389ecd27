"""The whole graph on this machine: a 60 s realtime run with the recorder, and lockstep speed.

Reports per node: mean rate, period deviation p50/p99/max, overruns (period > 1.5 ms),
sensor-to-command latency p50/p99, tick lateness, CPU per process, samples lost at the
controller and in the bag; and the lockstep speed (x real time), at the launcher's default
priority and at normal priority. The machine's floor in the same hour is measured too: an
empty process ticking with the nodes' own loop at the rig's priority, 10 s just before and
just after the realtime run (this VM's timing varies from hour to hour by a factor of two,
so a figure against the target means little without it). A stall witness, a process at
SCHED_FIFO 99 that only sleeps, tells which of the nodes' stalls (periods of 5 ms or more)
were the whole VM's. Writes bench/results/graph.json.

    python bench/graph.py [--duration 60] [--lockstep-duration 10] [--processes grouped] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench.timer_floor import run_floor
from ehfls_ros.bag import read_signals
from ehfls_ros.core import native_active
from ehfls_ros.interface import DEFAULT_LAYOUT, LAYOUTS, SIGNAL_TOPICS
from ehfls_ros.launch import LaunchOptions, LaunchResult, launch
from ehfls_ros.launch.topology import DEFAULT_RT_PRIORITY

OUT = Path(__file__).parent / "results" / "graph.json"
TARGETS = {"mean_rate_hz": "1000 +- 0.5", "period_deviation_p99_s": "<= 200e-6",
           "latency_p99_s": "<= 1e-3", "stalls_over_10_ms": "0", "graph_cpu_cores": "<= 0.6",
           "samples_lost": "0",
           "lockstep_speed": ">= 2x real time"}


FLOOR_DURATION = 10.0  # s, each side of the realtime run


class StealMonitor:
    """CPU time the hypervisor took from this VM (the ``steal`` column of /proc/stat, all
    CPUs), sampled every 0.1 s while the run lasts: a stall in which every node stands still
    at once is the VM not running, and shows here."""

    PERIOD = 0.1

    def __init__(self) -> None:
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def steal_seconds() -> float:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.monotonic(), self.steal_seconds()))
            self._stop.wait(self.PERIOD)

    def __enter__(self) -> StealMonitor:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def summary(self, sample0: float) -> dict[str, object]:
        """Total steal, the worst 0.1 s window and when it ended (s after sample 0, given
        on CLOCK_MONOTONIC)."""
        if len(self.samples) < 2:
            return {}
        t = np.array([a for a, _ in self.samples])
        s = np.array([b for _, b in self.samples])
        step = np.diff(s)
        worst = int(np.argmax(step))
        return {"total_s": float(s[-1] - s[0]), "max_in_0_1_s_window_s": float(step[worst]),
                "windows_with_steal": int(np.count_nonzero(step > 0)),
                "worst_window_ends_at_s": float(t[worst + 1] - sample0)}


WITNESS = r"""
import json, signal, time
stop = []
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
gaps, last = [], time.monotonic()
while not stop:
    time.sleep(0.0005)
    now = time.monotonic()
    if now - last > GAP:
        gaps.append((now, now - last))
    last = now
print(json.dumps(gaps))
"""


class StallWitness:
    """A process at SCHED_FIFO 99 that only sleeps 0.5 ms at a time and notes every wake-up
    more than ``GAP`` late: nothing in the guest can hold it off that long, so a gap it sees
    is the whole VM not running. A node's stall that one overlaps is the machine's; one that
    none does happened inside the guest (the node's process, its priority, the kernel).
    On CLOCK_MONOTONIC, like the nodes' clock: a step of the wall clock is no gap."""

    GAP = 0.003  # s

    def __init__(self) -> None:
        code = WITNESS.replace("GAP", repr(self.GAP))
        self._proc = subprocess.Popen(["chrt", "-f", "99", sys.executable, "-c", code],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.gaps: list[tuple[float, float]] = []
        self.error = ""

    def __enter__(self) -> StallWitness:
        return self

    def __exit__(self, *exc: object) -> None:
        self._proc.send_signal(signal.SIGINT)
        out, err = self._proc.communicate(timeout=10)
        if self._proc.returncode == 0 and out.strip():
            self.gaps = [(float(t), float(g)) for t, g in json.loads(out)]
        else:
            self.error = (err.strip().splitlines() or ["no output"])[-1]

    def overlaps(self, ended_at: float, length: float) -> bool:
        return any(t - g < ended_at and ended_at - length < t for t, g in self.gaps)

    def compare(self, stalls: dict[str, list[dict[str, float]]], offset_s: float,
                sample0: float) -> dict[str, object]:
        """Per node: its stalls (periods of 5 ms or more, ending at ``ended_at`` on the
        graph's clock, CLOCK_MONOTONIC + ``offset_s``), how many of them the witness saw
        too, and its longest with when it ended (s after ``sample0``, on CLOCK_MONOTONIC)."""
        if self.error:
            return {"error": f"the witness did not run: {self.error}"}
        out: dict[str, object] = {
            "witness_gaps": len(self.gaps),
            "witness_longest_s": max((g for _, g in self.gaps), default=0.0)}
        for name, list_ in stalls.items():
            periods = [(x["ended_at"] - offset_s, x["length_s"]) for x in list_]
            longest = max(periods, key=lambda x: x[1], default=None)
            out[name] = {
                "stalls": len(periods),
                "also_seen_by_the_witness": sum(self.overlaps(*x) for x in periods),
                "longest_s": longest[1] if longest else 0.0,
                "longest_ended_at_s": longest[0] - sample0 if longest else None,
                "longest_seen_by_the_witness": self.overlaps(*longest) if longest else None}
        return out


def _priorities(res: LaunchResult) -> dict[str, int]:
    """The SCHED_FIFO priority each node ran at, as it reported it (0: normal)."""
    return {name: st.get("rt_priority", 0) for name, st in sorted(res.stats.items())}


def realtime(duration: float, processes: str, rt_priority: int | None,
             tmp: Path) -> dict[str, object]:
    bag = tmp / "rt_bag"
    wall0, raw0 = time.time_ns(), time.clock_gettime_ns(time.CLOCK_MONOTONIC_RAW)
    with StealMonitor() as steal, StallWitness() as witness:
        res = launch(LaunchOptions(clock="realtime", duration=duration, algorithm="nafbc",
                                   scenario="random", bag=str(bag), processes=processes,
                                   out_dir=str(tmp / "rt"), rt_priority=rt_priority))
    wall1, raw1 = time.time_ns(), time.clock_gettime_ns(time.CLOCK_MONOTONIC_RAW)
    plant = res.stats["plant_sim"]
    ctrl = res.stats["controller"]
    # the run's clock is CLOCK_MONOTONIC + this offset (nodes/timing.grid_now_ns)
    offset_s = res.clock_offset_ns / 1e9
    sample0 = res.start_time - offset_s  # on CLOCK_MONOTONIC
    nodes = {}
    for name in ("plant_sim", "disturbance_actuator", "reference_generator"):
        t = res.stats[name]["timer"]
        dev = t["period_deviation_s"]
        nodes[name] = {"mean_tick_rate_hz": t["mean_rate_hz"], "period_deviation_p50_s": dev.get("p50"),
                       "period_deviation_p99_s": dev.get("p99"), "period_deviation_max_s": dev.get("max"),
                       "overruns": t["overruns"],
                       "tick_lateness_p50_s": t["lateness_s"].get("p50"),
                       "tick_lateness_p99_s": t["lateness_s"].get("p99")}
    sig = read_signals(bag)
    n = round(duration * 1000)
    in_bag = {t: int(np.unique(sig.stamps[t]).size) for t in SIGNAL_TOPICS}
    sample_rate = (plant["samples"] - 1) / duration if plant["samples"] > 1 else 0.0
    return {
        "duration_s": duration, "processes": processes, "rt_priority": _priorities(res),
        "nodes": nodes,
        "plant_samples": plant["samples"], "plant_sample_rate_hz": sample_rate,
        "plant_catch_up_samples": plant["catch_up_samples"],
        # samples the plant took with an older disturbance sample than its own: what the
        # disturbance actuator's timing costs the signals (its samples go out two ahead)
        "plant_stale_disturbance_samples": plant["stale_disturbance_samples"],
        "late_commands": plant["late_commands"],
        "sensor_to_command_latency_s": plant["command_latency_s"],
        "controller_samples": ctrl["samples"], "samples_lost_at_controller": n - ctrl["samples"],
        "controller_stale_input_events": ctrl["stale_inputs"],
        "controller_inexact_inputs": ctrl.get("inexact_inputs"),
        "controller_compute_and_publish_s": ctrl["compute_time_s"],
        # the whole run, start-up (imports, discovery) included, and the steady state at
        # 1 kHz (2 s after sample 0 to 1 s before the end), which the target is about
        "cpu_cores_per_process": res.cpu, "graph_cpu_cores_whole_run": sum(res.cpu.values()),
        "steady_cpu_cores_per_process": res.cpu_steady,
        "memory_peak_mb_per_process": res.memory_peak_mb,
        "graph_cpu_cores": sum(res.cpu_steady.values()) if res.cpu_steady else None,
        "bag_unique_samples": in_bag, "bag_samples_lost": {t: n - c for t, c in in_bag.items()},
        "monitor_lost_samples": res.summary["lost_samples"],
        # the plant's own overload report (protocol/overload.py): stalls of its ticks
        "overload": res.overload,
        "rmse_N": res.summary.get("metrics", {}).get("rmse"),
        # an interlock trip (a watchdog trip after a stall, say) explains a large RMSE
        "safety_events": [f"{e['source']} at sample {e['sample']}: {e['action']} (value "
                          f"{e['value']:.6g}, limit {e['limit']:.6g})"
                          for e in plant.get("safety_events", [])],
        "vm_steal": steal.summary(sample0),
        # a stepped wall clock (docs/decisions/001-graph-clock.md): the graph's clock does not follow it
        "wall_clock_fast_by_ppm": ((wall1 - wall0) - (raw1 - raw0)) / (raw1 - raw0) * 1e6,
        "stalls": witness.compare({name: res.stats[name]["timer"].get("stalls", [])
                                   for name in nodes}, offset_s, sample0),
    }


def lockstep(duration: float, processes: str, rt_priority: int | None,
             tmp: Path) -> dict[str, object]:
    res = launch(LaunchOptions(clock="lockstep", duration=duration, algorithm="nafbc",
                               scenario="random", bag=str(tmp / f"ls_bag{rt_priority}"),
                               processes=processes,
                               out_dir=str(tmp / f"ls{rt_priority}"), rt_priority=rt_priority))
    wall = res.stats["plant_sim"]["lockstep_wall_s"]
    return {"duration_s": duration, "processes": processes, "rt_priority": _priorities(res),
            "wall_s": wall,
            "speed_x_real_time": duration / wall, "cpu_cores_per_process": res.cpu,
            "command_wait_s": res.stats["plant_sim"]["lockstep_wait_command_s"],
            "monitor_lost_samples": res.summary["lost_samples"],
            "lockstep_timeouts": res.stats["plant_sim"]["lockstep_timeouts"],
            "hosts_given_up": res.stats["plant_sim"]["hosts_given_up"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--lockstep-duration", type=float, default=10.0)
    ap.add_argument("--processes", choices=LAYOUTS, default=DEFAULT_LAYOUT)
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the rig's processes (default: the launcher's)")
    ap.add_argument("--out", type=Path, default=OUT, help="results file (default: %(default)s)")
    args = ap.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "97")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    floor_priority = (DEFAULT_RT_PRIORITY["realtime"] if args.rt_priority is None
                      else args.rt_priority)
    # the nodes import this checkout's core from this interpreter: compiled when a build of
    # these very sources exists (scripts/build_native.py), else the plain Python, 2.7-4.3x
    # dearer a sample, which no figure below would otherwise tell
    core = "compiled (mypyc)" if native_active() else "plain Python"
    if not native_active():
        print("graph: the core is not compiled for these sources (python "
              "scripts/build_native.py); measuring the plain Python", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="ehfls-bench-") as d:
        tmp = Path(d)
        floor_before = run_floor("grid", floor_priority, FLOOR_DURATION)
        rt = realtime(args.duration, args.processes, args.rt_priority, tmp)
        floor_after = run_floor("grid", floor_priority, FLOOR_DURATION)
        out = {"targets": TARGETS, "core": core,
               "machine_floor": {"duration_s": FLOOR_DURATION, "before": floor_before,
                                 "after": floor_after},
               "realtime": rt,
               "lockstep": lockstep(args.lockstep_duration, args.processes, args.rt_priority,
                                    tmp),
               # the rig at normal priority (docs/decisions/006-priorities.md)
               "lockstep_normal_priority": lockstep(args.lockstep_duration, args.processes, 0,
                                                    tmp)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
