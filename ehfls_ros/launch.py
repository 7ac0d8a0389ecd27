"""``ehfls launch``: the whole graph as separate processes, one experiment, clean stop.

Each process is ``python -m ehfls_ros run NODE[+NODE...] --ros-args --params-file P -r
__ns:=NS``; ``P`` is a YAML file with one ``ros__parameters`` section per node that this
module writes from the options (and merges with the user's ``--params-file``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .core.errors import EhflsError
from .nodes.registry import HOST_NODES
from .nodes.sched import RIG_PRIORITY, RT_PRIORITY_ENV
from .nodes.timing import CLOCK_OFFSET_ENV

PER_NODE = [["plant_sim"], ["disturbance_actuator"], ["reference_generator"], ["controller"],
            ["metrics"]]
# Grouped as the real rig's boxes: the hardware (load side and disturbance cylinder), the
# real-time target's software (controller and its reference generator), the host PC (monitor,
# recorder). The plant and the controller are in separate processes (the rig's I/O boundary:
# a crashed controller must not take the hardware down). Measurements: docs/timing.md.
GROUPED = [["plant_sim", "disturbance_actuator"], ["controller", "reference_generator"],
           ["metrics"]]
# Who publishes and who subscribes each per-sample topic (the interface of docs/timing.md).
PUBLISHER = {"force": "plant_sim", "displacement": "plant_sim", "pressure": "plant_sim",
             "disturbance/displacement": "disturbance_actuator",
             "reference": "reference_generator", "valve_command": "controller"}
SUBSCRIBERS = {"force": ("controller", "metrics", "bag_recorder"),
               "displacement": ("controller", "bag_recorder"),
               "pressure": ("controller", "bag_recorder"),
               "disturbance/displacement": ("plant_sim", "controller", "bag_recorder"),
               "reference": ("controller", "metrics", "bag_recorder"),
               "valve_command": ("plant_sim", "metrics", "bag_recorder")}
# SCHED_FIFO of the rig's processes by clock mode (docs/timing.md, measured): 50, as
# ros2_control's default, in both. Lockstep runs flat out, and at real-time priority it once
# starved the host's processes for seconds; the plant is now paced by the host's progress,
# so it waits for them instead (two rigs side by side: no host stall, nothing lost)
DEFAULT_RT_PRIORITY = {"realtime": RIG_PRIORITY, "lockstep": RIG_PRIORITY}
STARTUP_MARGIN = 4.0  # s between launching and sample 0 in realtime (imports + discovery)


class LaunchError(EhflsError):
    """The graph could not be started, run or stopped as asked."""


@dataclass
class LaunchOptions:
    scenario: str = "random"
    algorithm: str = "nafbc"
    duration: float = 5.0
    clock: str = "lockstep"
    preset: str = "rig"
    seed: int = 0
    namespace: str = "/ehfls"
    processes: str = "grouped"
    params_file: str | None = None
    bag: str | None = None
    storage: str = "mcap"
    out_dir: str | None = None
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    quiet: bool = False
    rt_priority: int | None = None  # SCHED_FIFO of the rig's processes; None: the default


@dataclass
class LaunchResult:
    summary: dict[str, Any]
    out_dir: Path
    returncodes: dict[str, int]
    wall_time: float
    stats: dict[str, Any]
    cpu: dict[str, float] = field(default_factory=dict)  # cores used per process, whole run
    failed: dict[str, int] = field(default_factory=dict)  # processes that died on their own
    failure_log: str = ""
    forced: list[str] = field(default_factory=list)  # processes that ignored SIGINT for 10 s
    start_time: float = 0.0  # realtime: wall time of sample 0 (s since epoch); lockstep 0
    clock_offset_ns: int = 0  # the graph's clock is CLOCK_MONOTONIC + this (EHFLS_CLOCK_OFFSET_NS)

    def on_graph_clock(self, monotonic_ns: int) -> int:
        """A ``time.monotonic_ns()`` reading on the graph's clock, that of the stamps."""
        return monotonic_ns + self.clock_offset_ns


def expected_readers(topic: str, groups: list[list[str]]) -> tuple[int, int]:
    """(middleware readers, subscribers in the publisher's own process) of ``topic`` when
    the nodes run in these process groups: one reader per other process with subscribers
    (they share it, ProcessBus), none for the publisher's own process (delivered there
    without the middleware)."""
    home = next((g for g in groups if PUBLISHER[topic] in g), [])
    subscribers = SUBSCRIBERS[topic]
    remote = sum(1 for g in groups if g is not home and any(n in g for n in subscribers))
    return remote, sum(1 for n in subscribers if n in home)


def _node_params(o: LaunchOptions, out: Path, start_time: float, groups: list[list[str]]
                 ) -> dict[str, dict[str, Any]]:
    common = {"clock_mode": o.clock}
    rt = {"start_time": start_time} if o.clock == "realtime" else {}
    sim_time = {"use_sim_time": o.clock == "lockstep"}
    # the plant starts sample 0 once every subscriber is matched: its own topics' publisher
    # counts readers and in-process subscribers, the sources' topics it sees in the graph
    sensors = [sum(expected_readers(t, groups)) for t in ("force", "displacement", "pressure")]
    sources = [expected_readers(t, groups)[0] for t in ("reference", "disturbance/displacement")]
    # the other publishers hold their first samples until their own readers are matched
    readers = {t: sum(expected_readers(t, groups)) for t in PUBLISHER}
    hosts = sum(1 for g in groups for n in g if n in HOST_NODES)
    params: dict[str, dict[str, Any]] = {
        "plant_sim": {**common, **rt, "preset": o.preset, "seed": o.seed, "duration": o.duration,
                      "expected_subscribers": sensors,
                      "expected_source_subscribers": sources,
                      # lockstep: paced by the host's readers so that their queues never
                      # overflow (docs/timing.md)
                      "expected_hosts": hosts,
                      "stats_file": str(out / "plant_sim.stats.json")},
        "disturbance_actuator": {**common, **rt, **sim_time, "preset": o.preset, "seed": o.seed,
                                 "scenario": o.scenario, "duration": o.duration,
                                 "expected_subscribers": readers["disturbance/displacement"],
                                 "expected_hosts": hosts,
                                 "stats_file": str(out / "disturbance_actuator.stats.json")},
        "reference_generator": {**common, **rt, **sim_time, "seed": o.seed, "duration": o.duration,
                                "expected_subscribers": readers["reference"],
                                "expected_hosts": hosts,
                                "stats_file": str(out / "reference_generator.stats.json")},
        "controller": {**common, **sim_time, "algorithm": o.algorithm,
                       "expected_subscribers": readers["valve_command"],
                       "stats_file": str(out / "controller.stats.json")},
        "metrics": {**common, **sim_time, "summary_file": str(out / "metrics.summary.json"),
                    "record_file": str(out / "metrics.record.npz")},
    }
    if o.params_file:
        try:
            user = yaml.safe_load(Path(o.params_file).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise LaunchError(f"{o.params_file}: cannot read the params file ({exc})") from None
        if not isinstance(user, dict):
            raise LaunchError(f"{o.params_file}: expected node sections with ros__parameters")
        for key, section in user.items():
            name = str(key).rsplit("/", 1)[-1]
            if not isinstance(section, dict) or "ros__parameters" not in section:
                raise LaunchError(f"{o.params_file}: section {key!r} has no ros__parameters")
            if name == "**":
                for p in params.values():
                    p.update(section["ros__parameters"])
            elif name in params:
                params[name].update(section["ros__parameters"])
            else:
                raise LaunchError(f"{o.params_file}: unknown node {key!r} "
                                  f"(known: {', '.join(params)})")
    for name, extra in o.extra.items():
        params.setdefault(name, {}).update(extra)
    return params


def _command(nodes: list[str], params_path: Path, namespace: str, clock_remap: bool) -> list[str]:
    cmd = [sys.executable, "-m", "ehfls_ros", "run", "+".join(nodes), "--ros-args",
           "--params-file", str(params_path), "-r", f"__ns:={namespace}"]
    if clock_remap:
        cmd += ["-r", f"/clock:={namespace.rstrip('/')}/clock"]
    return cmd


def _priority(o: LaunchOptions, group: list[str]) -> int:
    """SCHED_FIFO priority of a process: the rig's processes (plant, disturbance actuator,
    controller, reference generator) like the xPC target; the host's (monitor, recorder)
    none."""
    if any(n in HOST_NODES for n in group):
        return 0
    return DEFAULT_RT_PRIORITY[o.clock] if o.rt_priority is None else o.rt_priority


def launch(o: LaunchOptions) -> LaunchResult:
    if o.clock not in ("lockstep", "realtime"):
        raise LaunchError(f"--clock must be lockstep or realtime, got {o.clock!r}")
    if o.rt_priority is not None and not 0 <= o.rt_priority <= 99:
        raise LaunchError(f"--rt-priority must be 0 (off) to 99, got {o.rt_priority}")
    # the nodes declare duration a double: an int from Python callers is one too
    o.duration = float(o.duration)
    if not o.namespace.startswith("/"):
        o.namespace = "/" + o.namespace
    out = Path(o.out_dir) if o.out_dir else Path(tempfile.mkdtemp(prefix="ehfls-run-"))
    out.mkdir(parents=True, exist_ok=True)
    # the graph's clock (nodes/timing.grid_now_ns): this wall-clock reading carried on by
    # CLOCK_MONOTONIC in every process, so a step of the wall clock moves no sample
    now_ns = time.time_ns()
    clock_offset_ns = now_ns - time.monotonic_ns()
    start_time = now_ns / 1e9 + STARTUP_MARGIN if o.clock == "realtime" else 0.0
    groups = [list(g) for g in (PER_NODE if o.processes == "per-node" else GROUPED)]
    if o.bag:
        groups[-1].append("bag_recorder") if o.processes != "per-node" else groups.append(
            ["bag_recorder"])
    params = _node_params(o, out, start_time, groups)
    if o.bag:
        params["bag_recorder"] = {**params.get("bag_recorder", {}), "output": o.bag,
                                  "storage": o.storage, "clock_mode": o.clock,
                                  "run_config": json.dumps(_run_config(o)),
                                  "stats_file": str(out / "bag_recorder.stats.json")}
    ns = o.namespace.rstrip("/")
    doc = {f"{ns}/{name}": {"ros__parameters": values} for name, values in params.items()}
    params_path = out / "params.yaml"
    params_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["EHFLS_PARENT_PID"] = str(os.getpid())  # the nodes end when the launcher does
    env[CLOCK_OFFSET_ENV] = str(clock_offset_ns)
    clock_remap = o.clock == "lockstep" and o.namespace != "/ehfls"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Any] = {}
    t0 = time.monotonic()
    try:
        for g in groups:
            name = "+".join(g)
            logs[name] = open(out / f"{name}.log", "wb")  # noqa: SIM115 - closed in finally
            procs[name] = subprocess.Popen(_command(g, params_path, o.namespace, clock_remap),
                                           stdout=logs[name], stderr=subprocess.STDOUT,
                                           env={**env, RT_PRIORITY_ENV: str(_priority(o, g))})
        plant = next(n for n in procs if n.split("+")[0] == "plant_sim")
        if o.clock == "lockstep":
            limit = 60.0 + 20.0 * o.duration  # generous: the graph runs faster than real time
        else:
            limit = STARTUP_MARGIN + o.duration + 30.0
        cpu = _wait_plant(procs, plant, limit, o)
        time.sleep(0.3)  # let the last messages reach the monitor and the recorder
    finally:
        codes, forced = _stop_all(procs)
        for f in logs.values():
            f.close()
    wall = time.monotonic() - t0
    failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT, 130)}
    tails = "; ".join(f"{n}: exit {c}: {_tail(out / (n + '.log'))}" for n, c in failed.items())
    summary_path = out / "metrics.summary.json"
    if not summary_path.exists():
        raise LaunchError(f"the metrics node wrote no summary ({tails or 'no process failed'}); "
                          f"logs in {out}")
    stats = {}
    for p in out.glob("*.stats.json"):
        stats[p.name.split(".")[0]] = json.loads(p.read_text())
    return LaunchResult(json.loads(summary_path.read_text()), out, codes, wall, stats, cpu, failed,
                        tails, forced, start_time, clock_offset_ns)


def _run_config(o: LaunchOptions) -> dict[str, Any]:
    return {"algorithm": o.algorithm, "scenario": o.scenario, "preset": o.preset, "seed": o.seed,
            "duration": o.duration, "clock": o.clock, "namespace": o.namespace}


def _wait_plant(procs: dict[str, subprocess.Popen[bytes]], plant: str, limit: float,
                o: LaunchOptions) -> dict[str, float]:
    """Wait for the plant to finish; return each process's CPU use (cores) while it ran."""
    end = time.monotonic() + limit
    t0 = time.monotonic()
    dead: set[str] = set()
    start = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
    last = dict(start)
    t_last = t0
    while time.monotonic() < end:
        if procs[plant].poll() is not None:
            span = max(t_last - t0, 1e-9)
            return {n: (last[n] - start[n]) / span for n in procs}
        now = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        for n, v in now.items():
            if v > 0:
                last[n] = v
        t_last = time.monotonic()
        for name, p in procs.items():
            # a process that dies (a killed controller) is reported at the end; the rig goes
            # on, as a real one does (its watchdog takes care of the valve)
            if p.poll() is not None and p.returncode != 0 and name != plant and name not in dead:
                dead.add(name)
                if not o.quiet:
                    print(f"ehfls launch: process {name} exited with {p.returncode}; the rig goes on",
                          file=sys.stderr)
        time.sleep(0.05)
    raise LaunchError(f"the experiment did not finish within {limit:.0f} s")


def _stop_all(procs: dict[str, subprocess.Popen[bytes]]) -> tuple[dict[str, int], list[str]]:
    """SIGINT, then SIGTERM after 10 s, then SIGKILL after 5 more; the exit codes, and the
    processes that had to be forced (seen after a peer was SIGKILLed: a writer's teardown
    waiting on the dead reader)."""
    running = {n: p for n, p in procs.items() if p.poll() is None}
    for p in running.values():
        p.send_signal(signal.SIGINT)
    codes = {n: p.returncode for n, p in procs.items() if n not in running}
    forced = []
    for name, p in running.items():
        try:
            codes[name] = p.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            forced.append(name)
            p.terminate()
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            codes[name] = 0
    return codes, forced


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _tail(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    return lines[-1][-300:] if lines else "empty log"
