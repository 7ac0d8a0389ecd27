"""``ehfls fault``, ``param``, ``topic`` and ``rig``: the running graph's faults, parameters,
topics and interlocks."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from ..core.errors import EhflsError
from ..core.faults import KINDS
from ..interface import DEFAULT_NAMESPACE
from . import CliError
from .common import positive

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("fault", help="list, inject or clear faults on the running plant")
    p.add_argument("action", choices=("list", "inject", "clear", "kinds"))
    p.add_argument("target", nargs="?", help=", ".join(KINDS))
    p.add_argument("kind", nargs="?", help="`ehfls fault kinds` lists them")
    p.add_argument("--value", type=float, default=0.0, help="the kind's value (SI unit)")
    p.add_argument("--start", type=float, default=-1.0,
                   help="s of the experiment; < 0: at once")
    p.add_argument("--duration", type=float, default=float("inf"), help="s; inf: until cleared")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.set_defaults(func=cmd_fault)

    p = sub.add_parser("param", help="list, get or set a running node's parameters")
    p.add_argument("action", choices=("list", "get", "set"))
    p.add_argument("node", help="node name (in --namespace) or a fully qualified /ns/name")
    p.add_argument("name", nargs="?")
    p.add_argument("value", nargs="?")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.set_defaults(func=cmd_param)

    p = sub.add_parser("topic", help="list topics, measure a rate, print messages")
    p.add_argument("action", choices=("list", "hz", "echo"))
    p.add_argument("topic", nargs="?")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--window", type=positive, default=3.0, help="seconds to listen")
    p.add_argument("--count", type=int, default=1, help="echo: messages to print")
    p.set_defaults(func=cmd_topic)

    p = sub.add_parser("rig", help="the rig's interlocks: reset a latched fault")
    p.add_argument("action", choices=("reset",))
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.set_defaults(func=cmd_rig)


def cmd_fault(args: argparse.Namespace) -> int:
    from ..core import faults as fl
    from ..parameters import parse_faults
    from ..tools import GraphClient, qualify

    if args.action == "kinds":
        for target, kinds in fl.KINDS.items():
            for k in kinds:
                print(f"{target:<13}{k:<17}value: {fl.value_meaning(target, k)}")
        return 0
    new = None
    if args.action == "inject":  # the fault checked here, before the graph is asked
        if not args.target or not args.kind:
            raise CliError("inject: give TARGET KIND (`ehfls fault kinds`)")
        try:
            new = fl.Fault(args.target, args.kind, args.value, args.start, args.duration)
        except EhflsError as exc:
            raise CliError(f"inject: {exc} (`ehfls fault kinds`)") from None
    # each node applies the faults of its own sensors
    nodes = {qualify("plant_sim", args.namespace): fl.PLANT_TARGETS,
             qualify("disturbance_actuator", args.namespace): fl.DISTURBANCE_TARGETS}
    with GraphClient() as g:
        current = {n: parse_faults(str(g.param_get(n, "faults")), t) for n, t in nodes.items()}
        if args.action == "list":
            _print_faults(current)
            return 0
        if new is not None:
            node = next(n for n, t in nodes.items() if new.target in t)
            wanted = {node: (*current[node], new)}
        else:
            wanted = {n: tuple(f for f in fs if args.target not in (None, f.target) or
                               args.kind not in (None, f.kind)) for n, fs in current.items()}
        for node, faults in wanted.items():
            if faults == current[node]:
                continue
            ok, reason = g.param_set(node, "faults", json.dumps([f.as_dict() for f in faults]))
            if not ok:
                print(f"ehfls fault {args.action}: rejected: {reason}", file=sys.stderr)
                return 1
            current[node] = faults
        _print_faults(current)
    return 0


def _print_faults(by_node: dict[str, Any]) -> None:
    found = [f for faults in by_node.values() for f in faults]
    for f in found:
        text = str(f.describe())
        print(text if f.start >= 0 else
              text.replace(f"from {f.start:g} s", "from when it was injected"))
    if not found:
        print("no faults")


def cmd_param(args: argparse.Namespace) -> int:
    from ..tools import GraphClient, parse_value, qualify

    node = qualify(args.node, args.namespace)
    with GraphClient() as g:
        if args.action == "list":
            for name in g.param_list(node):
                print(name)
        elif args.action == "get":
            if not args.name:
                raise CliError("get: give NODE NAME")
            print(g.param_get(node, args.name))
        else:
            if not args.name or args.value is None:
                raise CliError("set: give NODE NAME VALUE")
            ok, reason = g.param_set(node, args.name, parse_value(args.value))
            if not ok:
                print(f"ehfls param set: rejected: {reason}", file=sys.stderr)
                return 1
            print(f"{node} {args.name} = {args.value}")
    return 0


def cmd_topic(args: argparse.Namespace) -> int:
    import yaml

    from ..tools import GraphClient, qualify, to_plain

    with GraphClient() as g:
        if args.action == "list":
            for name, types in g.topics():
                print(f"{name} [{', '.join(types)}]")
            return 0
        if not args.topic:
            raise CliError(f"topic {args.action}: give TOPIC")
        topic = qualify(args.topic, args.namespace)
        if args.action == "hz":
            n, rate = g.hz(topic, args.window)
            print(f"{topic}: {rate:.1f} Hz ({n} messages in {args.window:g} s)")
            return 0 if n else 1
        msgs = g.echo(topic, args.count, args.window)
        for m in msgs:
            print(yaml.safe_dump(to_plain(m), sort_keys=False).rstrip())
            print("---")
        return 0 if msgs else 1


def cmd_rig(args: argparse.Namespace) -> int:
    from std_srvs.srv import Trigger

    from ..tools import GraphClient, qualify

    with GraphClient() as g:
        res = g.call(Trigger, f"{qualify('plant_sim', args.namespace)}/reset_faults",
                     Trigger.Request())
    print(res.message)
    return 0 if res.success else 1
