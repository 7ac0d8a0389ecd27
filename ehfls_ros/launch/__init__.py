"""``ehfls launch``: the whole graph as separate processes, one experiment, clean stop.

``topology`` says which nodes run in which process and how many readers each writer waits
for; ``compose`` writes the params file from the nodes' parameter dataclasses (merged with
the user's ``--params-file``); ``supervise`` starts, watches and stops the processes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from ..core import laws
from ..core.errors import EhflsError
from ..interface import CLOCK_OFFSET_ENV, DEFAULT_NAMESPACE, HOST_NODES, LAYOUTS, PLANT, VIEWER
from ..ros.sched import RT_PRIORITY_ENV
from .compose import node_params, params_document
from .options import LaunchError, LaunchOptions, LaunchResult, check, normalized
from .supervise import command, stop_all, tail, wait_for
from .topology import groups, priority, started

__all__ = ["STARTUP_MARGIN", "LaunchError", "LaunchOptions", "LaunchResult", "launch", "priority"]

STARTUP_MARGIN = 6.0  # s between launching and sample 0 in realtime (imports + discovery)
PART_WAIT = 120.0  # s the host's part waits beyond a run's own time for the rig's to start


def launch(options: LaunchOptions) -> LaunchResult:
    o = normalized(options)
    check(o, LAYOUTS)
    external = o.controller == "external"
    if not external:
        try:  # an unknown or broken law: one line, before anything starts
            laws.law(o.algorithm)
        except EhflsError as exc:
            raise LaunchError(f"--algorithm: {exc}") from None
    out = Path(o.out_dir) if o.out_dir else Path(tempfile.mkdtemp(prefix="ehfls-run-"))
    out.mkdir(parents=True, exist_ok=True)
    # the graph's clock (ros/clock.grid_now_ns): this wall-clock reading carried on by
    # CLOCK_MONOTONIC in every process, so a step of the wall clock moves no sample
    now_ns = time.time_ns()
    clock_offset_ns = now_ns - time.monotonic_ns()
    start_time = now_ns / 1e9 + STARTUP_MARGIN if o.clock == "realtime" else 0.0
    layout = groups(o.processes, recorder=bool(o.bag), external_controller=external,
                    part=o.part)
    params = node_params(o, out, start_time, layout)
    params_path = out / "params.yaml"
    params_path.write_text(params_document(params, o.namespace))
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["EHFLS_PARENT_PID"] = str(os.getpid())  # the nodes end when the launcher does
    env[CLOCK_OFFSET_ENV] = str(clock_offset_ns)
    clock_remap = o.clock == "lockstep" and o.namespace != DEFAULT_NAMESPACE
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Any] = {}
    t0 = time.monotonic()
    try:
        for g in started(layout, external, o.part):
            name = "+".join(g)
            logs[name] = open(out / f"{name}.log", "wb")  # noqa: SIM115 - closed in finally
            procs[name] = subprocess.Popen(
                command(g, params_path, o.namespace, clock_remap),
                stdout=logs[name], stderr=subprocess.STDOUT,
                env={**env, RT_PRIORITY_ENV: str(priority(o.clock, g, o.rt_priority))})
        if o.view:  # beside the graph, at normal priority; it paces nothing
            logs[VIEWER] = open(out / f"{VIEWER}.log", "wb")  # noqa: SIM115 - closed in finally
            procs[VIEWER] = subprocess.Popen(
                command([VIEWER], params_path, o.namespace, clock_remap),
                stdout=logs[VIEWER], stderr=subprocess.STDOUT, env={**env, RT_PRIORITY_ENV: "0"})
        if o.clock == "lockstep":
            limit = 60.0 + 20.0 * o.duration  # generous: the graph runs faster than real time
        else:
            limit = STARTUP_MARGIN + o.duration + 30.0
        if o.part == "host":  # its nodes end when the plant (on the other host) says so
            ends = {n for n in procs if any(m in HOST_NODES for m in n.split("+"))}
            limit += PART_WAIT
        else:
            ends = {next(n for n in procs if n.split("+")[0] == PLANT)}
        # realtime: the steady state from 2 s after sample 0 to the run's last second
        sample0 = start_time - clock_offset_ns / 1e9  # on CLOCK_MONOTONIC
        steady = ((sample0 + 2.0, sample0 + o.duration - 1.0)
                  if o.clock == "realtime" and o.duration > 4.0 else None)
        cpu, cpu_steady, memory = wait_for(procs, ends, limit, o, steady)
        time.sleep(0.3)  # let the last messages reach the monitor and the recorder
    finally:
        codes, forced = stop_all(procs)
        for f in logs.values():
            f.close()
    wall = time.monotonic() - t0
    failed = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT, 130)}
    tails = "; ".join(f"{n}: exit {c}: {tail(out / (n + '.log'))}" for n, c in failed.items())
    summary: dict[str, Any] = {}  # the rig's part: the monitor is on the host's
    if o.part != "rig":
        summary_path = out / "metrics.summary.json"
        if not summary_path.exists():
            why = tails or (f"{', '.join(forced)} ignored SIGINT for 10 s and had to be killed"
                            if forced else "no process failed")
            raise LaunchError(f"the metrics node wrote no summary ({why}); logs in {out}")
        summary = json.loads(summary_path.read_text())
    stats = {}
    for p in out.glob("*.stats.json"):
        stats[p.name.split(".")[0]] = json.loads(p.read_text())
    return LaunchResult(summary, out, codes, wall, stats, cpu, failed,
                        tails, forced, start_time, clock_offset_ns, cpu_steady, memory)
