"""``ehfls sim``: the closed loop offline (no ROS), one run or the paper-style tables."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core import laws, scenarios
from ..core.paper import PAPER_ALGORITHMS, PAPER_TABLES
from . import CliError
from .common import (
    add_config_args,
    add_truth_args,
    check_writable,
    law_names,
    load_config,
    positive,
    rigs_of,
    say_truth,
)

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("sim", help="run the closed loop offline (no ROS) and print its metrics")
    p.add_argument("--algorithm", help="an installed law (`ehfls controllers`)")
    p.add_argument("--scenario", default="random",
                   help="random, step, none, or a named scenario of config/scenarios.yaml "
                        "(identify: docs/identify.md) or config/holdout.yaml")
    p.add_argument("--all", action="store_true", help="the paper-style table: --algorithms "
                   "(default the paper's four) on both scenarios")
    p.add_argument("--holdout", action="store_true",
                   help="with --all: also the holdout scenarios, never used in tuning")
    p.add_argument("--algorithms", nargs="+", default=list(PAPER_ALGORITHMS), metavar="NAME",
                   help="with --all: these laws ('all': every installed one)")
    p.add_argument("--duration", type=positive, help="seconds (default: experiment config)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", metavar="FILE.png")
    p.add_argument("--json", metavar="FILE")
    add_config_args(p)
    add_truth_args(p)
    p.set_defaults(func=cmd_sim)


def format_holdout(rows: list[dict[str, Any]], holdouts: list[str]) -> str:
    """The laws on the holdout scenarios (never tuned on): RMSE / peak error, and the rank."""
    laws_ = list(dict.fromkeys(r["algorithm"] for r in rows))
    by = {(r["algorithm"], r["scenario"]): r for r in rows}
    head = "| law | " + " | ".join(f"{h}: RMSE / peak (N)" for h in holdouts) + " | mean rank |"
    lines = ["Holdout scenarios (config/holdout.yaml; never used in tuning):", "", head,
             "|---|" + "---|" * (len(holdouts) + 1)]
    ranks: dict[str, list[int]] = {a: [] for a in laws_}
    for h in holdouts:
        order = sorted(laws_, key=lambda a: by[(a, h)]["rmse"])
        for i, a in enumerate(order):
            ranks[a].append(i + 1)
    for a in laws_:
        cells = " | ".join(f"{by[(a, h)]['rmse']:.1f} / {by[(a, h)]['peak_error']:.1f}"
                           + (" (STOPPED)" if by[(a, h)].get("interlock") else "")
                           for h in holdouts)
        lines.append(f"| {laws.label(a)} | {cells} | {sum(ranks[a]) / len(ranks[a]):.2f} |")
    return "\n".join(lines) + "\n"


def format_table(rows: list[dict[str, Any]]) -> str:
    """Paper-style table: per scenario, peak error and RMSE beside the paper's."""
    lines = []
    for scenario in scenarios.PAPER:
        sel = [r for r in rows if r["scenario"] == scenario]
        if not sel:
            continue
        table = "Table 3" if scenario == "random" else "Table 4"
        lines.append(f"{scenario} disturbance (paper's {table}); errors in N")
        lines.append(f"  {'algorithm':<14}{'peak':>10}{'RMSE':>10}{'paper peak':>12}"
                     f"{'paper RMSE':>12}{'sat %':>8}{'chatter V/s':>13}  interlock")
        for r in sel:
            paper = PAPER_TABLES[scenario].get(r["algorithm"], (float("nan"),) * 2)
            stopped = (f"  STOPPED: {r['interlock']} at sample {r['interlock_sample']}"
                       if r.get("interlock") else "")
            lines.append(
                f"  {laws.label(r['algorithm']):<14}{r['peak_error']:>10.1f}"
                f"{r['rmse']:>10.1f}{paper[0]:>12.1f}{paper[1]:>12.1f}"
                f"{100 * r['saturation_fraction']:>8.2f}{r['chattering']:>13.1f}{stopped}")
        if sel:
            lines.append(f"  window {sel[0]['window_start']:.3f}-{sel[0]['window_end']:.3f} s")
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    from ..core.simulator import simulate

    _, gains, experiment = load_config(args.preset, None, args.controllers, args.experiment)
    rigs = rigs_of(args, args.preset)
    rig = rigs.truth
    say_truth(rigs)
    if args.duration is not None:
        experiment = experiment.with_duration(args.duration)
    holdouts = list(scenarios.load_holdouts()) if args.holdout else []
    if args.holdout and not args.all:
        raise CliError("--holdout goes with --all")
    if args.all:
        runs = [(a, s) for s in (*scenarios.PAPER, *holdouts) for a in law_names(args.algorithms)]
    else:
        if not args.algorithm:
            raise CliError("give --algorithm NAME or --all")
        runs = [(law_names([args.algorithm])[0], args.scenario)]
    for option, path in (("--json", args.json), ("--plot", args.plot)):
        if path:
            check_writable(path, option)
    results = []
    for algorithm, scenario in runs:
        exp, kind = scenarios.resolve(scenario, experiment)
        res = simulate(algorithm, kind, rig, gains, exp, args.seed, model=rigs.model)
        results.append(dataclasses.replace(res, scenario=scenario))
    rows = [r.row() for r in results]
    bad = [r for r in results if r.nonfinite_commands]
    if args.all:
        print(format_table([r for r in rows if r["scenario"] in scenarios.PAPER]))
        if holdouts:
            print(format_holdout(rows, holdouts))
        for r in results:
            if said := r.what_happened():
                print(f"{r.algorithm} / {r.scenario}: {said}")
    else:
        m = results[0].metrics
        print(f"{runs[0][0]} / {runs[0][1]} / preset {rig.preset} / seed {args.seed}: "
              f"RMSE {m.rmse:.1f} N, peak error {m.peak_error:.1f} N, IAE {m.iae:.2f} N s, "
              f"peak command {m.peak_command:.2f} V, saturated {100 * m.saturation_fraction:.2f} %, "
              f"chattering {m.chattering:.1f} V/s, command HF RMS {m.command_hf_rms:.3f} V "
              f"(window {m.window_start:.3f}-{m.window_end:.3f} s)")
        if said := results[0].what_happened():
            print(said)
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": rows, "rigs": rigs.describe()}, indent=2) + "\n")
    if args.plot:
        from ..plots import plot_tracking

        plot_tracking(results, Path(args.plot))
    for r in bad:
        print(f"ehfls sim: {r.algorithm} returned a non-finite command at "
              f"{r.nonfinite_commands} samples ({r.scenario}); 0 V was applied instead",
              file=sys.stderr)
    return 1 if bad else 0
