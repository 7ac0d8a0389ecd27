"""``ehfls run``, ``ehfls launch`` and ``ehfls view``: nodes in a process, one experiment
on the whole ROS graph, the graph's topics served to Foxglove."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.params import PRESETS
from ..interface import CLOCK_MODES, DEFAULT_NAMESPACE, LAYOUTS, STORAGES
from ..launch.options import CONTROLLER_KINDS, PARTS, LaunchOptions
from ..nodes.registry import NODES, node_factory
from . import CliError
from .common import add_truth_args, default_first, positive

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser(
        "run", help="run node(s) in one process: ehfls run NODE[+NODE] [--ros-args ...]",
        description="Run one node, or several in one process joined by '+' (for example "
                    "controller+reference_generator), in the namespace /ehfls unless "
                    "remapped (-r __ns:=/rig2) and the domain of ROS_DOMAIN_ID. "
                    "`ehfls run NODE --help` prints the node's parameters and starts nothing. "
                    "The process runs at normal priority unless --rt-priority (or "
                    "EHFLS_RT_PRIORITY) asks for SCHED_FIFO, as the launcher does for the "
                    "rig's processes (50).",
        epilog="nodes: " + ", ".join(NODES))
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="run the process under SCHED_FIFO at N (1-99; 0: normal scheduling; "
                        "unset: EHFLS_RT_PRIORITY, else normal)")
    p.add_argument("node", help="NODE or NODE+NODE...")
    p.add_argument("ros_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_run)

    d = LaunchOptions()  # each option sets the field its dest names, and has its default
    p = sub.add_parser("launch", help="run one experiment on the whole ROS graph")
    p.add_argument("--scenario", default=d.scenario,
                   help="random, step, none, or a named scenario of config/scenarios.yaml "
                        "(identify: docs/identify.md) or config/holdout.yaml")
    p.add_argument("--algorithm", default=d.algorithm,
                   help="an installed law (`ehfls controllers`)")
    p.add_argument("--controller", choices=CONTROLLER_KINDS, default=d.controller,
                   help="external: run no controller node; wait for one that follows "
                        "docs/interface.md")
    p.add_argument("--duration", type=positive, default=d.duration)
    p.add_argument("--clock", choices=default_first(CLOCK_MODES, d.clock), default=d.clock)
    p.add_argument("--preset", choices=default_first(PRESETS, d.preset), default=d.preset)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--params-file", metavar="FILE")
    p.add_argument("--bag", metavar="DIR")
    p.add_argument("--storage", choices=STORAGES, default=d.storage)
    p.add_argument("--namespace", default=d.namespace)
    p.add_argument("--processes", choices=LAYOUTS, default=d.processes,
                   help="the rig's nodes in one real-time process and the host's in another "
                        "(composed), every node of the machine in the real-time process (single: "
                        "no per-sample message on the middleware), as the real rig's boxes with "
                        "plant and controller apart (grouped), or one process per node "
                        "(default: %(default)s)")
    p.add_argument("--out", dest="out_dir", metavar="DIR",
                   help="where logs, stats and the summary go")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="SCHED_FIFO priority of the rig's processes (plant, disturbance, "
                        "controller, reference), 0 = off; default 50")
    p.add_argument("--view", action="store_true",
                   help="serve the topics live to Foxglove (ehfls view) during the run")
    p.add_argument("--view-port", type=int, default=d.view_port, metavar="PORT")
    p.add_argument("--faults", dest="faults_file", metavar="FILE",
                   help="faults to inject: a YAML list of {target, kind, value, start, "
                        "duration} (docs/safety.md)")
    p.add_argument("--part", choices=PARTS, default=d.part,
                   help="the rig's processes only, or the host PC's (monitor, recorder, view) "
                        "only, for two machines; give both the same options "
                        "(docs/architecture.md, two hosts)")
    add_truth_args(p)
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("view", help="serve the live graph's topics, or a bag's, to Foxglove "
                       "over its WebSocket protocol")
    p.add_argument("bag", nargs="?", help="a recorded bag to serve (default: the live graph)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--decimation", type=int, default=1,
                   help="per-sample topics: every n-th message")
    p.add_argument("--rate", type=positive, default=1.0, help="a bag: times its recorded pace")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="a bag: hold the start up to S s until a client subscribes")
    p.add_argument("--loop", action="store_true", help="a bag: play it again and again")
    p.set_defaults(func=cmd_view)


def cmd_run(args: argparse.Namespace) -> int:
    from ..ros.runner import run_nodes
    from ..ros.sched import RT_PRIORITY_ENV

    names = args.node.split("+")
    for n in names:
        if n not in NODES:
            raise CliError(f"unknown node {n!r} (known: {', '.join(NODES)})")
    own = args.ros_args[:args.ros_args.index("--ros-args")] if "--ros-args" in args.ros_args \
        else args.ros_args
    if "-h" in own or "--help" in own:  # the node's parameters; nothing starts
        from ..parameters import NODE_PARAMS, describe

        print("\n\n".join(describe(n) if n in NODE_PARAMS else f"{n}: no parameters"
                          for n in names))
        return 0
    priority = _run_priority(args.rt_priority, own)
    if priority is not None:  # before rclpy.init, read by run_nodes
        os.environ[RT_PRIORITY_ENV] = str(priority)
    return run_nodes([node_factory(n) for n in names], ["ehfls", *args.ros_args[len(own):]])


def _run_priority(given: int | None, own: list[str]) -> int | None:
    """``ehfls run``'s --rt-priority, before the node or after it (``own``: the arguments
    after the node and before --ros-args, of which it is the only one; given twice, the
    last counts, as argparse's)."""
    rest: list[str] = []
    args = iter(own)
    for a in args:
        if a == "--rt-priority" or a.startswith("--rt-priority="):
            value = a.partition("=")[2] if "=" in a else next(args, "")
            try:
                given = int(value)
            except ValueError:
                raise CliError(f"--rt-priority must be an integer, got {value!r}") from None
        else:
            rest.append(a)
    if rest:
        raise CliError(f"unknown argument {rest[0]!r} (the nodes' parameters go after "
                       "--ros-args: -p NAME:=VALUE)")
    if given is not None and not 0 <= given <= 99:
        raise CliError(f"--rt-priority must be 0 (off) to 99, got {given}")
    return given


def launch_options(args: argparse.Namespace) -> LaunchOptions:
    """The launch options of ``ehfls launch``'s arguments: each field the argument of its
    name (each option's dest is its field), the fields no option sets (extra, quiet, the
    reference and profile of a stepped sine) at their defaults."""
    given = vars(args)
    return LaunchOptions(**{f.name: given[f.name] for f in dataclasses.fields(LaunchOptions)
                            if f.name in given})


def cmd_launch(args: argparse.Namespace) -> int:
    from ..core.safety import Event
    from ..launch import launch
    from ..protocol.overload import OverloadReport
    from ..protocol.status import run_events_text

    res = launch(launch_options(args))
    if res.failed:
        print(f"ehfls launch: processes failed: {res.failure_log}", file=sys.stderr)
    if res.forced:
        print(f"ehfls launch: had to force {', '.join(res.forced)} to stop", file=sys.stderr)
    over = OverloadReport.from_dict(res.overload) if res.overload else None
    if args.part == "rig":  # the evaluation is the host's part's
        plant = res.stats.get("plant_sim") or {}
        print(f"{args.algorithm} / {args.scenario} / {args.clock}, the rig's part: the plant ran "
              f"{plant.get('samples', '?')} samples, wall {res.wall_time:.1f} s (logs: "
              f"{res.out_dir}); the host's part evaluates")
        if over and over.overloaded:
            print(f"{over.describe()}; the run is not a realtime result")
        return 1 if res.failed or (over and over.halted) else 0
    s = res.summary
    m = s.get("metrics")
    if m is None:
        raise CliError(f"the run produced no evaluation window (logs in {res.out_dir})")
    who = args.algorithm if args.controller == "builtin" else f"external ({s.get('algorithm')})"
    print(f"{who} / {args.scenario} / {args.clock} / preset {args.preset} / seed "
          f"{args.seed}: RMSE {m['rmse']:.1f} N, peak error {m['peak_error']:.1f} N, "
          f"{m['samples']} samples in the window, {s['lost_samples']} lost, "
          f"wall {res.wall_time:.1f} s (logs: {res.out_dir})")
    if said := run_events_text([Event(**e) for e in
                                (res.stats.get("plant_sim") or {}).get("safety_events", [])]):
        print(said)
    if over and over.overloaded:
        print(f"{over.describe()}; the figures above are not a realtime result")
    if res.recording_error:
        print(f"ehfls launch: the recording stopped: {res.recording_error}; the rig went on",
              file=sys.stderr)
    return 1 if res.failed or res.recording_error or (over and over.halted) else 0


def cmd_view(args: argparse.Namespace) -> int:
    if not 1 <= args.port <= 65535:
        raise CliError(f"--port must be 1 to 65535, got {args.port}")
    if not 1 <= args.decimation <= 1000:
        raise CliError(f"--decimation must be 1 to 1000, got {args.decimation}")
    if args.bag:
        from ..nodes.view import serve_bag

        return serve_bag(Path(args.bag), args.host, args.port, args.rate, args.decimation,
                         args.wait, args.loop)
    from ..nodes.view import main as view_main

    ns = args.namespace if args.namespace.startswith("/") else "/" + args.namespace
    return view_main(["ehfls-view", "--ros-args", "-r", f"__ns:={ns}", "-p",
                      f"host:={args.host}", "-p", f"port:={args.port}", "-p",
                      f"decimation:={args.decimation}"])
