"""``ehfls tune`` and ``ehfls robustness``: the common tuning procedure (docs/tuning.md) and
the Monte-Carlo study of every law on the same drawn plants."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core import laws, scenarios
from ..core.params import PLANT_MODELS, PRESETS
from . import CliError
from .common import (
    add_truth_args,
    default_first,
    law_names,
    load_config,
    positive,
    rigs_of,
    say_truth,
)

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("tune", help="tune controllers by the common procedure (docs/tuning.md)")
    p.add_argument("algorithms", nargs="*", default=list(laws.BUILTIN),
                   help="installed laws to tune (default the built-in five; 'all')")
    p.add_argument("--budget", type=int, default=600, help="objective evaluations per controller")
    p.add_argument("--duration", type=positive, default=2.0, help="seconds per tuning run")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report", default="docs/tuning_results.json")
    p.add_argument("--rig-config", metavar="FILE", help="rig YAML of both the plant and the "
                   "controllers' model (default config/rig.yaml)")
    p.add_argument("--start", metavar="FILE", default=None,
                   help="start gains (default config/controllers.start.yaml)")
    p.add_argument("--out", metavar="FILE", help="tuned gains (default config/controllers.yaml)")
    p.add_argument("--experiment", metavar="FILE")
    p.add_argument("--robust", type=int, default=0, metavar="K",
                   help="tune for K plants drawn from --uncertainty (with the tuning seed) "
                        "instead of the nominal plant alone; every law the same K")
    # core/tuning.ROBUST_STATISTICS: that module imports scipy, a second at every start of
    # ehfls if the parser took them from it (test_architecture keeps the two equal)
    p.add_argument("--robust-statistic", choices=("mean", "p90"), default="mean",
                   help="with --robust: the objective is this statistic over the K plants")
    p.add_argument("--uncertainty", metavar="FILE",
                   help="with --robust: the distributions (default config/uncertainty.yaml)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the searches on this Dask cluster (dask.distributed)")
    add_truth_args(p)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("robustness", help="Monte-Carlo study: every law on the same drawn "
                       "plants (docs/results.md, robustness)")
    p.add_argument("--algorithms", nargs="+", default=list(laws.BUILTIN), metavar="NAME",
                   help="installed laws, or 'all': every one; unless given the built-in "
                        "five, the paper's four and abc_beta")
    p.add_argument("--scenarios", nargs="+", default=list(scenarios.PAPER), metavar="NAME",
                   help="the paper's random and step, or named scenarios "
                        "(config/holdout.yaml, config/scenarios.yaml)")
    p.add_argument("--draws", type=int, default=100, help="plants drawn from the uncertainty")
    p.add_argument("--uncertainty", metavar="FILE",
                   help="distributions of the plant's factors (default config/uncertainty.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=positive, default=5.0, help="seconds per run")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (unless given, one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask cluster (dask.distributed) instead of local processes")
    p.add_argument("--out", default="out/robustness", metavar="DIR")
    p.add_argument("--plant-model", choices=PLANT_MODELS, default="paper",
                   help="the drawn plants' load side: paper or hifi (docs/model.md); the "
                        "controllers' model is the paper's either way")
    p.add_argument("--preset", choices=default_first(PRESETS, "rig"), default="rig")
    p.add_argument("--controllers", metavar="FILE")
    p.add_argument("--experiment", metavar="FILE")
    p.add_argument("--model-config", metavar="FILE",
                   help="rig YAML of the controllers' nominal model, around which the plants "
                        "are drawn (default config/rig.yaml)")
    p.set_defaults(func=cmd_robustness)


def cmd_tune(args: argparse.Namespace) -> int:
    from ..core.params import config_dir
    from ..core.tuning import run_tuning

    algorithms = law_names(args.algorithms)
    start = args.start or str(config_dir() / "controllers.start.yaml")
    _, gains, experiment = load_config("rig", None, start, args.experiment)
    rigs = rigs_of(args, "rig")
    say_truth(rigs)
    out = Path(args.out) if args.out else config_dir() / "controllers.yaml"
    robust = None
    if args.robust:
        from ..core.robustness import load_uncertainty
        from ..core.tuning import robust_plants

        robust = robust_plants(load_uncertainty(Path(args.uncertainty) if args.uncertainty else None),
                               args.robust, args.robust_statistic)
    run_tuning(rigs.truth, gains, experiment, algorithms, args.budget, args.duration, out,
               Path(args.report), jobs=args.jobs, model=rigs.model, robust=robust,
               scheduler=args.scheduler)
    return 0


def _progress_bar(what: str) -> Any:
    """A progress line on stderr: redrawn in place on a terminal, every 10 % otherwise."""
    t0 = time.monotonic()
    shown = {"tenth": -1}

    def show(done: int, total: int) -> None:
        elapsed = time.monotonic() - t0
        left = elapsed / done * (total - done) if done else 0.0
        text = (f"{what}: {done}/{total} runs [{'#' * (30 * done // total):<30}] "
                f"{elapsed:.0f} s, ~{left:.0f} s left")
        if sys.stderr.isatty():
            print("\r" + text, end="\n" if done == total else "", file=sys.stderr, flush=True)
        elif 10 * done // total != shown["tenth"]:
            shown["tenth"] = 10 * done // total
            print(text, file=sys.stderr, flush=True)

    return show


def cmd_robustness(args: argparse.Namespace) -> int:
    from ..core.robustness import load_uncertainty, report_markdown, run_study
    from ..plots import robustness_figures

    if args.jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {args.jobs}")
    model, gains, experiment = load_config(args.preset, args.model_config, args.controllers,
                                     args.experiment)
    experiment = experiment.with_duration(args.duration)
    uncertainty = load_uncertainty(Path(args.uncertainty) if args.uncertainty else None)
    algorithms = law_names(args.algorithms)
    study = run_study(algorithms, args.scenarios, args.draws, uncertainty, model, gains,
                      experiment, args.seed, args.jobs, args.scheduler,
                      progress=_progress_bar("robustness"), plant_model=args.plant_model)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = study.as_dict()
    figures = robustness_figures(data, out / "figures", laws.label)
    (out / "study.json").write_text(json.dumps(data, indent=1) + "\n")
    report = report_markdown(study, laws.label, [str(f.relative_to(out)) for f in figures])
    (out / "report.md").write_text(report)
    print(report)
    print(f"ehfls robustness: {len(study.outcomes)} runs in {study.wall_time_s:.1f} s "
          f"({study.executor}); {out / 'report.md'}, {out / 'study.json'}")
    return 0
