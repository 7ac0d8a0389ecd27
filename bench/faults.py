"""Fault injection against a live graph; writes bench/results/faults.json and faults.md.

Each fault: what was injected, whether and how fast it was detected, the action taken,
whether the graph kept running, and the samples lost in the bag.

    python bench/faults.py
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ehfls_ros.bag import BagError, read_signals, recover
from ehfls_ros.core.faults import FAULT_TABLE, Fault
from ehfls_ros.core.params import config_dir
from ehfls_ros.launch import LaunchOptions, launch
from ehfls_ros.ros.sched import RIG_PRIORITY
from test.rosutil import Background as Run  # the tests' helpers: one pgrep loop, one launch thread
from test.rosutil import pid_of, wait_for_recording, wait_for_sample_0

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).parent / "results"


def _safety(tmp: Path, **changes: Any) -> str:
    data = yaml.safe_load((config_dir() / "safety.yaml").read_text())
    for key, value in changes.items():
        if "." in key:
            a, b = key.split(".")
            data[a][b] = value
        else:
            data[key] = value
    path = tmp / f"safety_{abs(hash(json.dumps(changes, sort_keys=True)))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _lost(bag: Path, topic: str = "force") -> int:
    try:
        sig = read_signals(bag)
    except BagError:
        recover(bag)
        sig = read_signals(bag)
    st = sig.stamps[topic]
    return int(np.sum(np.diff(st) // 1_000_000 - 1))


def kill_controller(tmp: Path) -> dict[str, Any]:
    lenient = {f"{c}.action": "indicate" for c in ("force", "stroke", "pressure", "disturbance_stroke")}
    bag = tmp / "kc_bag"
    run = Run(LaunchOptions(clock="realtime", duration=12.0, algorithm="pid_vf", bag=str(bag),
                            out_dir=str(tmp / "kc"),
                            extra={"plant_sim": {"safety_config": _safety(tmp, **lenient)}}, quiet=True))
    pid = pid_of(f"run controller.reference_generator --ros-args --params-file {tmp / 'kc'}", 30.0)
    # killed once the experiment is under way (not at a fixed time: on a loaded machine the
    # start-up can take longer than the launcher's margin)
    wait_for_recording(bag, 40.0)
    time.sleep(1.0)
    os.kill(pid, signal.SIGKILL)
    time.sleep(2.0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    again = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "controller+reference_generator",
                              "--rt-priority", str(RIG_PRIORITY), "--ros-args", "--params-file",
                              str(tmp / "kc" / "params.yaml"), "-r", "__ns:=/ehfls"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(2.5)
    reset = subprocess.run([sys.executable, "-m", "ehfls_ros", "rig", "reset"], env=env,
                           capture_output=True, text=True)
    reset_mono_ns = time.monotonic_ns()
    res = run.join()
    again.send_signal(signal.SIGINT)
    again.wait(10)
    sig = read_signals(bag)
    cmd = sig.stamps["valve_command"]
    gaps = np.diff(cmd)
    last = cmd[int(np.argmax(gaps))]
    origin = sig.stamps["force"][0]
    trips = [e for e in res.stats["plant_sim"]["safety_events"] if e["source"] == "watchdog"]
    after = [e for e in trips if origin + e["sample"] * 1_000_000 > last]
    detected = (origin + after[0]["sample"] * 1_000_000 - last) / 1e6 if after else None
    resumed = int(np.sum(cmd > res.on_graph_clock(reset_mono_ns)))  # on the stamps' clock
    action = "watchdog: valve to null, fault latched and published on status (in the bag)"
    before = [e for e in trips if origin + e["sample"] * 1_000_000 <= last]
    if before and not after:  # latched already, so the kill could not trip it again
        action = (f"none seen: the watchdog had tripped at sample {before[0]['sample']}, "
                  f"{(last - origin) / 1e6 - before[0]['sample']:.0f} ms before the kill "
                  "(a false trip, latched)")
    return [
        {"fault": "controller process killed (kill -9), realtime",
         "detected": bool(after), "after_ms": detected,
         "action": action,
         "graph_running": res.stats["plant_sim"]["samples"] == 12000, "bag_samples_lost": _lost(bag)},
        {"fault": "controller restarted, then `ehfls rig reset`",
         "detected": reset.returncode == 0, "after_ms": None,
         "action": f"reset: {reset.stdout.strip()}; {resumed} commands from the new controller applied",
         "graph_running": True, "bag_samples_lost": 0},
    ]


def kill_plant(tmp: Path) -> dict[str, Any]:
    run = Run(LaunchOptions(clock="realtime", duration=10.0, algorithm="backstepping",
                            out_dir=str(tmp / "kp"), quiet=True))
    pid = pid_of(f"run plant_sim.disturbance_actuator --ros-args --params-file {tmp / 'kp'}", 30.0)
    wait_for_sample_0(tmp / "kp" / "plant_sim+disturbance_actuator.log", 40.0)
    time.sleep(2.0)
    os.kill(pid, signal.SIGKILL)
    killed = time.time()
    with contextlib.suppress(Exception):
        run.join()
    time.sleep(0.5)
    log = (tmp / "kp" / "controller+reference_generator.log").read_text(errors="replace")
    stats = json.loads((tmp / "kp" / "controller.stats.json").read_text())
    line = next((ln for ln in log.splitlines() if "no sensor sample" in ln), "")
    after = None
    if line:
        stamp = float(line.split("[")[2].split("]")[0])
        after = (stamp - killed) * 1e3
    return {"fault": "plant process killed (kill -9), realtime", "detected": bool(line),
            "after_ms": after, "action": f"controller: stale inputs reported, safe 0 V held "
            f"({stats['safe_outputs']} safe commands)", "graph_running": True,
            "bag_samples_lost": None}


def limit_trip(tmp: Path) -> list[dict[str, Any]]:
    rows = []
    for action in ("indicate", "hold", "stop"):
        res = launch(LaunchOptions(clock="lockstep", duration=1.5, algorithm="backstepping",
                                   scenario="step", bag=str(tmp / f"lt_{action}_bag"),
                                   out_dir=str(tmp / f"lt_{action}"), quiet=True,
                                   extra={"plant_sim": {"safety_config": _safety(
                                       tmp, **{"force.upper": 5200.0, "force.action": action})}}))
        ev = [e for e in res.stats["plant_sim"]["safety_events"] if e["source"] == "force"]
        rows.append({"fault": f"force above a 5.2 kN limit (action {action}), lockstep",
                     "detected": bool(ev), "after_ms": 0.0 if ev else None,
                     "action": f"{action} at sample {ev[0]['sample']} (F = {ev[0]['value']:.0f} N); "
                               f"{len(ev)} trip(s)" if ev else "none",
                     "graph_running": res.stats["plant_sim"]["samples"] == 1500,
                     "bag_samples_lost": _lost(tmp / f"lt_{action}_bag")})
    return rows


def bad_parameter(tmp: Path) -> dict[str, Any]:
    from ehfls_ros.tools import GraphClient

    run = Run(LaunchOptions(clock="lockstep", duration=6.0, algorithm="abc",
                            out_dir=str(tmp / "bp"), quiet=True))
    reasons = []
    with GraphClient() as g:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                g.param_get("/ehfls/controller", "algorithm")
                break
            except Exception:
                time.sleep(0.3)
        for name, value in (("algorithm", "lqr"), ("abc.k2", -1.0), ("abc.c2", float("nan"))):
            ok, reason = g.param_set("/ehfls/controller", name, value)
            reasons.append(f"{name}={value}: {'accepted' if ok else reason}")
        algo = g.param_get("/ehfls/controller", "algorithm")
    res = run.join()
    return {"fault": "bad parameters set on the running controller", "detected": True,
            "after_ms": 0.0, "action": "rejected with reasons: " + "; ".join(reasons)
            + f"; law still {algo}", "graph_running": res.stats["plant_sim"]["samples"] == 6000,
            "bag_samples_lost": None}


def kill_recorder(tmp: Path) -> dict[str, Any]:
    bag = tmp / "kr_bag"
    run = Run(LaunchOptions(clock="realtime", duration=10.0, algorithm="backstepping",
                            bag=str(bag), out_dir=str(tmp / "kr"), quiet=True,
                            processes="per-node"))  # the recorder alone in its process
    pid = pid_of(f"run bag_recorder --ros-args --params-file {tmp / 'kr'}", 30.0)
    wait_for_recording(bag, 40.0)  # returns just after a flush (every flush_period, 1 s)
    time.sleep(3.5)  # half a flush period after one: what is lost ranges over 0-1 s with it
    os.kill(pid, signal.SIGKILL)
    killed_mono_ns = time.monotonic_ns()
    res = run.join()
    readable_as_is = True
    try:
        read_signals(bag)
    except BagError:
        readable_as_is = False
        recover(bag)
    sig = read_signals(bag)
    lost_s = (res.on_graph_clock(killed_mono_ns) - sig.stamps["force"][-1]) / 1e9
    return {"fault": "recorder process killed (kill -9), realtime",
            "detected": True, "after_ms": None,
            "action": f"bag {'readable as is' if readable_as_is else 'recovered by ehfls bag recover'}; "
                      f"last {lost_s:.2f} s before the kill missing",
            "graph_running": res.stats["plant_sim"]["samples"] == 10000,
            "bag_samples_lost": round(lost_s * 1000)}


def false_trips(tmp: Path) -> list[dict[str, Any]]:
    rows = []
    for window in (5, 10, 20):
        lenient = {f"{c}.action": "indicate" for c in ("force", "stroke", "pressure", "disturbance_stroke")}
        res = launch(LaunchOptions(clock="realtime", duration=20.0, algorithm="backstepping",
                                   out_dir=str(tmp / f"ft{window}"), quiet=True,
                                   extra={"plant_sim": {"safety_config": _safety(
                                       tmp, watchdog_samples=window, **lenient)}}))
        trips = [e for e in res.stats["plant_sim"]["safety_events"] if e["source"] == "watchdog"]
        rows.append({"fault": f"none (healthy controller), watchdog {window} ms, 20 s realtime",
                     "detected": bool(trips), "after_ms": None,
                     "action": f"{len(trips)} false watchdog trip(s)", "graph_running": True,
                     "bag_samples_lost": None})
    return rows


def _second_controller_run(tmp: Path, name: str, *args: str, priority: str = ""
                           ) -> tuple[Any, subprocess.CompletedProcess[str], Path]:
    """A 20 s realtime NAFBC run; 9 s into it a second controller (pid_vf) is started by hand
    in its namespace and ended 8 s later (or when it ends by itself)."""
    bag = tmp / f"{name}_bag"
    run = Run(LaunchOptions(clock="realtime", duration=20.0, algorithm="nafbc", bag=str(bag),
                            out_dir=str(tmp / name), quiet=True))
    wait_for_sample_0(tmp / name / "plant_sim+disturbance_actuator.log", 60.0)
    time.sleep(9.0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if priority:
        env["EHFLS_RT_PRIORITY"] = priority
    second = subprocess.Popen([sys.executable, "-m", "ehfls_ros", "run", "controller",
                               "--ros-args", "-r", "__ns:=/ehfls", "-p", "algorithm:=pid_vf",
                               *args], env=env, text=True, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE)
    try:
        second.wait(8.0)
    except subprocess.TimeoutExpired:
        second.send_signal(signal.SIGINT)
    out, err = second.communicate(timeout=20)
    res = run.join()
    return res, subprocess.CompletedProcess(second.args, second.returncode, out, err), bag


def _first_command_of(bag: Path, frame_id: str) -> int | None:
    from ehfls_ros.bag import open_reader

    reader = open_reader(bag)
    try:
        conns = [c for c in reader.connections if c.topic.endswith("/valve_command")]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if msg.header.frame_id == frame_id:
                return int(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    finally:
        reader.close()
    return None


def second_controller(tmp: Path) -> list[dict[str, Any]]:
    """A second controller started by hand for 8 s of a 20 s realtime run: as it starts by
    default (it looks for another writer first), and made to start anyway at normal
    priority (the plant's command source conflict)."""
    res, second, bag = _second_controller_run(tmp, "sc1", priority=str(RIG_PRIORITY))
    refused = second.returncode == 2 and "already has a writer" in second.stderr
    rows = [{"fault": "a second controller (pid_vf) started by hand for 8 s of a 20 s realtime "
                      "NAFBC run",
             "detected": refused, "after_ms": None,
             "action": ("it does not start: " + second.stderr.strip().split(";")[0]) if refused
             else f"started (exit {second.returncode})",
             "graph_running": res.stats["plant_sim"]["samples"] == 20000,
             "bag_samples_lost": _lost(bag)}]
    res, second, bag = _second_controller_run(tmp, "sc2", "-p", "exclusive_check:=0.0",
                                              priority="0")
    plant = res.stats["plant_sim"]
    sig = read_signals(bag)
    origin = sig.stamps["force"][0]
    events = [e for e in plant["safety_events"] if e["source"] == "command_conflict"]
    first = _first_command_of(bag, "pid_vf")
    detected = ((origin + events[0]["sample"] * 1_000_000 - first) / 1e6
                if events and first is not None else None)
    at = events[0]["sample"] if events else 0
    peak = float(np.max(np.abs(sig.values["force"]["value"][at:])))
    rows.append({"fault": "the same, made to start anyway (exclusive_check 0, normal priority)",
                 "detected": bool(events), "after_ms": detected,
                 "action": f"command source conflict: {', '.join(e['action'] for e in events) or 'none'} "
                           f"(valve to null, latched); peak force after it {peak / 1e3:.1f} kN; "
                           f"monitor lost {res.summary['lost_samples']}",
                 "graph_running": plant["samples"] == 20000, "bag_samples_lost": _lost(bag)})
    return rows


def stray_sensor_writer(tmp: Path) -> list[dict[str, Any]]:
    """A NaN echo on force with the current samples' stamps (test/test_writers.py's stray)
    for 4 s of a 16 s realtime run, at the rig's priority, for two laws."""
    from test.test_writers import STRAY

    rows = []
    for algorithm in ("pid_vf", "backstepping"):
        bag = tmp / f"sw_{algorithm}"
        lenient = {f"{c}.action": "indicate" for c in ("force", "stroke", "pressure", "disturbance_stroke")}
        run = Run(LaunchOptions(clock="realtime", duration=16.0, algorithm=algorithm,
                                bag=str(bag), out_dir=str(tmp / f"sw_{algorithm}_run"), quiet=True,
                                extra={"plant_sim": {"safety_config": _safety(tmp, **lenient)}}))
        wait_for_recording(bag, 60.0)
        env = {**os.environ}
        env.pop("PYTHONPATH", None)
        out = subprocess.run(["chrt", "-f", "50", sys.executable, "-c", STRAY, "4.0"], env=env,
                             capture_output=True, text=True, timeout=120)
        sent = int(out.stdout.split()[-1]) if out.returncode == 0 else 0
        res = run.join()
        sig = read_signals(bag)
        reported = {who: (json.loads((res.out_dir / f).read_text()).get("writers") or {}).get("force", {})
                    for who, f in (("controller", "controller.stats.json"),
                                   ("monitor", "metrics.summary.json"),
                                   ("recorder", "bag_recorder.stats.json"))}
        caught = {who: r.get("rejected", 0) + r.get("nonfinite", 0) for who, r in reported.items()}
        st = sig.stamps["force"]
        m = res.summary.get("metrics") or {}
        rows.append({
            "fault": f"a second writer on force (NaN, the current stamps, 4 s of 16 s "
                     f"realtime), {algorithm}",
            "detected": any(caught.values()), "after_ms": None,
            "action": f"{sent} stray messages; rejected by stamp, reported on status: "
                      f"controller {caught['controller']}, "
                      f"monitor {caught['monitor']}, recorder {caught['recorder']}; RMSE "
                      f"{m.get('rmse', float('nan')):.0f} N (finite); bag force messages "
                      f"{sig.counts['force']} for {np.unique(st).size} stamps"
                      + ("; run OVERLOADED" if res.overloaded else ""),
            "graph_running": res.stats["plant_sim"]["samples"] == 16000,
            "bag_samples_lost": _lost(bag)})
    return rows


def plant_stall(tmp: Path) -> list[dict[str, Any]]:
    """The plant's process stopped for 0.2 s (SIGSTOP): an overload, continue and halt."""
    rows = []
    for action in ("continue", "halt"):
        bag = tmp / f"ps_{action}"
        run = Run(LaunchOptions(clock="realtime", duration=6.0, algorithm="pid_vf",
                                bag=str(bag), out_dir=str(tmp / f"ps_{action}_run"), quiet=True,
                                processes="per-node",
                                extra={"plant_sim": {"overload_action": action}}))
        pid = pid_of(f"run plant_sim --ros-args --params-file {tmp / f'ps_{action}_run'}", 30.0)
        wait_for_sample_0(tmp / f"ps_{action}_run" / "plant_sim.log", 60.0)
        time.sleep(1.0)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(pid, signal.SIGCONT)
        res = run.join()
        over = res.overload or {}
        plant = res.stats["plant_sim"]
        rows.append({
            "fault": f"the plant's process stopped 0.2 s (SIGSTOP), realtime, overload_action {action}",
            "detected": bool(over.get("overloaded")), "after_ms": None,
            "action": (f"marked overloaded: {over.get('stalls_over')} stall(s) over 10 ms, the "
                       f"longest {over.get('longest_stall_s', 0) * 1e3:.0f} ms"
                       + (f"; halted at sample {plant['samples']}, valve "
                          f"{plant['valve_voltage_at_end']:.1f} V" if over.get("halted") else
                          "; the run went on to its end")),
            "graph_running": action == "continue" and plant["samples"] == 6000,
            "bag_samples_lost": _lost(bag)})
    return rows


# (target, kind, value): each injected 1 s into a 3 s lockstep run, for 1 s
INJECTED = tuple(f for f in FAULT_TABLE if f[0] != "disturbance")
INJECTED_LAWS = ("pid_vf", "nafbc")
# the disturbance cylinder's LVDT (the disturbance actuator applies these)
INJECTED_DISTURBANCE = tuple(f for f in FAULT_TABLE if f[0] == "disturbance")


def injected_faults(tmp: Path, entries: tuple[tuple[str, str, float], ...] = INJECTED
                    ) -> list[dict[str, Any]]:
    """Every fault kind of core/faults.py through the lockstep graph, for two laws: what
    detects it (an interlock or plausibility event on the plant, the controller's input
    checks, the lockstep protocol), after how long, and what the specimen took."""
    rows = []
    for target, kind, value in entries:
        for algorithm in INJECTED_LAWS:
            name = f"{target}_{kind}_{algorithm}"
            spec = tmp / f"{name}.yaml"
            spec.write_text(yaml.safe_dump([{"target": target, "kind": kind, "value": value,
                                             "start": 1.0, "duration": 1.0}]))
            bag = tmp / f"{name}_bag"
            res = launch(LaunchOptions(clock="lockstep", duration=3.0, algorithm=algorithm,
                                       bag=str(bag), out_dir=str(tmp / name), quiet=True,
                                       faults_file=str(spec)))
            plant, ctl = res.stats["plant_sim"], res.stats["controller"]
            events = [e for e in plant["safety_events"] if e["sample"] >= 1000]
            by = []
            after = None
            if events:
                first = events[0]
                by.append(f"plant: {first['source']} ({first['action']})")
                after = float(first["sample"] - 1000)
            if ctl["bad_samples"]:
                by.append(f"controller: {ctl['bad_samples']} readings out of range, safe 0 V")
            if plant["lockstep_timeouts"]:
                by.append(f"lockstep: {plant['lockstep_timeouts']} command timeout(s)")
            fault = {"target": target, "kind": kind, "value": value}
            label = Fault(target, kind, value, 1.0, 1.0).describe()
            rows.append({
                "fault": f"{label}, {algorithm}, lockstep", "spec": fault, "law": algorithm,
                "detected": bool(by), "after_ms": after,
                "action": "; ".join(by) if by else "nothing detects it",
                # the plant's own faults: what the specimen took; the disturbance sensor's
                # (the plant's transducers healthy): the load cell's readings in the bag
                "peak_true_force_kN": (plant["peak_true_force_N"] if plant["peak_true_force_N"]
                                       is not None else float(np.max(np.abs(read_signals(
                                           bag).values["force"]["value"])))) / 1e3,
                "graph_running": plant["samples"] == 3000,
                "bag_samples_lost": _lost(bag, "reference")})
            print(f"  {rows[-1]['fault']}: {rows[-1]['action']}; peak "
                  f"{rows[-1]['peak_true_force_kN']:.1f} kN", flush=True)
    return rows


def injected_disturbance_faults(tmp: Path) -> list[dict[str, Any]]:
    return injected_faults(tmp, INJECTED_DISTURBANCE)


def _write(rows: list[dict[str, Any]]) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "faults.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["| fault injected | detected | after (ms) | action taken | peak force (kN) | "
             "graph still running | samples lost in the bag |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        after = "-" if r["after_ms"] is None else f"{r['after_ms']:.1f}"
        lost = "-" if r["bag_samples_lost"] is None else str(r["bag_samples_lost"])
        peak = r.get("peak_true_force_kN")
        missed = "**no**" if "spec" in r else "no"  # an injected fault nothing detected
        lines.append(f"| {r['fault']} | {'yes' if r['detected'] else missed} | {after} | "
                     f"{r['action']} | {'-' if peak is None else f'{peak:.1f}'} | "
                     f"{'yes' if r['graph_running'] else 'no'} | {lost} |")
    (OUT / "faults.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines), flush=True)


STEPS = (kill_controller, kill_plant, limit_trip, bad_parameter, kill_recorder, false_trips,
         second_controller, stray_sensor_writer, plant_stall, injected_faults,
         injected_disturbance_faults)


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", nargs="*", choices=[s.__name__ for s in STEPS],
                    help="run only these (their rows replace those in results/faults.json)")
    args = ap.parse_args()
    base_domain = int(os.environ.get("ROS_DOMAIN_ID", "96"))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rows: list[dict[str, Any]] = []
    kept: list[dict[str, Any]] = []
    if args.steps and (OUT / "faults.json").exists():
        kept = json.loads((OUT / "faults.json").read_text())
    with tempfile.TemporaryDirectory(prefix="ehfls-faults-") as d:
        tmp = Path(d)
        for i, step in enumerate(STEPS):
            if args.steps and step.__name__ not in args.steps:
                continue
            # a domain of its own per step: its middleware ports are others than those of
            # the processes the step before killed
            os.environ["ROS_DOMAIN_ID"] = str(base_domain + i)
            print(f"== {step.__name__}", flush=True)
            got = step(tmp)
            rows.extend(got if isinstance(got, list) else [got])
            subprocess.run(["pkill", "-f", f"ehfls_ros run .*{tmp}"], check=False)
            new = {r["fault"] for r in rows}
            _write([r for r in kept if r["fault"] not in new] + rows)


if __name__ == "__main__":
    main()
