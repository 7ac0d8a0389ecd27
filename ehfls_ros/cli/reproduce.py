"""``ehfls reproduce``: the paper's experiment end to end through the graph."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.paper import PAPER_ALGORITHMS
from ..interface import CLOCK_MODES
from .common import add_truth_args, default_first, law_names, positive

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("reproduce", help="the paper's experiment end to end through the graph")
    p.add_argument("--out", default="out/reproduce")
    p.add_argument("--clock", choices=default_first(CLOCK_MODES, "lockstep"), default="lockstep")
    p.add_argument("--duration", type=positive, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algorithms", nargs="+", default=list(PAPER_ALGORITHMS), metavar="NAME",
                   help="laws to run ('all': every installed one)")
    p.add_argument("--no-frequency-response", action="store_true",
                   help="leave out the offline frequency response of the five built-in laws "
                        "and the run's others (Bode and surplus-force figures, 11-19 s)")
    add_truth_args(p)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ..experiments import FrequencyPlan, frequency_report, report_tables, reproduce

    result = reproduce(Path(args.out), args.clock, args.duration, args.seed,
                       progress=lambda m: print(m, flush=True),
                       algorithms=law_names(args.algorithms), mismatch=args.mismatch,
                       plant_config=args.plant_config, model_config=args.model_config,
                       plant_model=args.plant_model,
                       frequency=None if args.no_frequency_response else FrequencyPlan())
    print()
    print(report_tables(result["runs"]))
    print(frequency_report(result["frequency_response"]))
    return 0
