"""``ehfls controllers`` and ``ehfls check-controller``: the installed laws, and a running
controller checked against docs/interface.md."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from ..interface import CLOCK_MODES, DEFAULT_NAMESPACE
from . import CliError
from .common import default_first, positive

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("controllers", help="the installed force control laws and their packages")
    p.set_defaults(func=cmd_controllers)

    p = sub.add_parser("check-controller", help="run the rig against the controller running in "
                       "the namespace and report its violations of docs/interface.md")
    p.add_argument("--duration", type=positive, default=2.0)
    p.add_argument("--clock", choices=default_first(CLOCK_MODES, "lockstep"), default="lockstep")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--out", metavar="DIR", help="where the run's logs and bag go")
    p.set_defaults(func=cmd_check_controller)


def cmd_controllers(args: argparse.Namespace) -> int:
    from ..core import laws

    found = laws.discover()
    if not found:
        raise CliError("no law installed in the entry-point group "
                       f"{laws.ENTRY_POINT_GROUP} (is ehfls_ros installed? pip install -e .)")
    width = max(len(n) for n in found)
    for name, entry in found.items():
        if entry.spec is None:
            print(f"{name:<{width}}  {entry.package:<20}  BROKEN: {entry.error}")
        else:
            gains = len(dataclasses.fields(entry.spec.gains))
            print(f"{name:<{width}}  {entry.package:<20}  {entry.spec.description} "
                  f"({gains} gains)")
    return 0


def cmd_check_controller(args: argparse.Namespace) -> int:
    from ..conformance import check_controller

    print(f"check-controller: running the rig ({args.clock}, {args.duration:g} s) against the "
          f"controller in {args.namespace} ...", flush=True)
    r = check_controller(args.duration, args.clock, args.namespace,
                         Path(args.out) if args.out else None)
    who = ", ".join(f"{name} ({n} commands)" for name, n in r.controllers.items()) or "none"
    print(f"{r.samples} samples, {r.commands} commands from: {who}; bag {r.bag}")
    for v in r.violations:
        print(f"  VIOLATION {v.line(r.umax)}")
    print("conforms to docs/interface.md" if r.ok else
          f"{len(r.violations)} kind(s) of violation")
    return 0 if r.ok else 1
