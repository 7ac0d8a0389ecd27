"""``ehfls``: the package's command line (offline simulation, tuning, and the ROS graph tools)."""

# One module per command group declares its commands' options (add_parsers) beside their
# handlers (cmd_*): sim, frequency, identify, tuning, graph (run, launch, view), live (fault,
# param, topic, rig), bags (bag, evaluate, resim, play), reproduce, plugins (controllers,
# check-controller); common.py holds what several of them share.

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..core.errors import EhflsError


class CliError(EhflsError):
    """A command was given arguments it cannot act on."""


def _version() -> str:
    """The package's version and how its per-sample core runs here."""
    from .. import __version__
    from ..core import native_active

    core = "compiled (mypyc)" if native_active() else "plain Python"
    return f"ehfls_ros {__version__}, per-sample core: {core}"


def build_parser() -> argparse.ArgumentParser:
    from . import bags, frequency, graph, identify, live, plugins, reproduce, sim, tuning
    from .common import Parser

    parser = argparse.ArgumentParser(prog="ehfls", description=__doc__)
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    # in the order `ehfls --help` lists the commands
    for group in (sim, frequency, identify, tuning, graph, live, bags, reproduce, plugins):
        group.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except EhflsError as exc:
        print(f"ehfls {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `ehfls ... | head`
        sys.stderr.close()
        return 0

