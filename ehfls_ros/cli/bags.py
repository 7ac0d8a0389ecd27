"""``ehfls bag``, ``evaluate``, ``resim`` and ``play``: what a recorded bag holds, its
metrics, its conditions re-simulated with another law, its topics republished."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .common import check_writable, law_names, positive

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    p = sub.add_parser("bag", help="inspect or recover a bag")
    p.add_argument("action", choices=("info", "recover"))
    p.add_argument("path")
    p.set_defaults(func=cmd_bag)

    p = sub.add_parser("evaluate", help="metrics from bags alone")
    p.add_argument("bags", nargs="+")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--plot", metavar="DIR")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("resim", help="re-simulate a bag's conditions with another controller")
    p.add_argument("bag")
    p.add_argument("--algorithm", required=True, help="an installed law (`ehfls controllers`)")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--mismatch", default=None, metavar="NAME",
                   help="the plant's truth: a case of config/mismatch.yaml (default: the bag's)")
    p.set_defaults(func=cmd_resim)

    p = sub.add_parser("play", help="republish a bag's topics with their recorded timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=positive, default=1.0)
    p.add_argument("--topics", nargs="*")
    p.add_argument("--clock", action="store_true", help="also publish /clock")
    p.add_argument("--loop", action="store_true")
    p.set_defaults(func=cmd_play)


def cmd_bag(args: argparse.Namespace) -> int:
    from ..bag import recover
    from ..experiments import bag_info

    if args.action == "info":
        info = bag_info(Path(args.path))
        print(f"bag {info['path']}: {info['duration_s']:.3f} s")
        for line in config_lines(info["config"], info.get("result") or {}):
            print(f"  {line}")
        ns = info["config"].get("namespace", "")
        print(f"  topics{f' (under {ns}; give them as shown or in full)' if ns else ''}:")
        for topic, t in info["topics"].items():
            print(f"    {topic:<28} {t['type']:<38} {t['count']:>8} messages")
        return 0
    rec = recover(Path(args.path))
    print(f"recovered {rec.path} ({rec.storage}): {rec.messages} messages up to "
          f"t = {rec.last_stamp_ns / 1e9:.3f} s; the damaged files are in {rec.path / 'broken'}")
    return 0


def config_lines(config: dict[str, Any], result: dict[str, Any]) -> list[str]:
    """A bag's run configuration as lines a user reads: the experiment, the plant's truth
    against the controller's model, the faults, what the run's end recorded."""
    c = config
    if not c:
        return ["configuration: none recorded (not an ehfls bag?)"]
    lines = [f"experiment: {c.get('algorithm', '?')} on {c.get('scenario', '?')}, "
             f"{c.get('clock', '?')}, preset {c.get('preset', '?')}, seed {c.get('seed', '?')}, "
             f"{c.get('duration', '?')} s ({c.get('controller', 'builtin')} controller)"]
    truth, model = c.get("plant_truth") or {}, c.get("controller_model") or {}
    differ = [f"{k} {truth[k]:g} (model {model[k]:g})" for k in truth
              if k in model and isinstance(truth[k], (int, float)) and truth[k] != model[k]]
    lines.append(f"plant: {c.get('plant_model', 'paper')} model, mismatch "
                 f"{c.get('mismatch', 'nominal')} ({c.get('mismatch_reason', '')})"
                 + (f"; truth differs from the controller's model in {', '.join(differ)}"
                    if differ else "; truth = the controller's model"))
    faults = c.get("faults") or []
    lines.append("faults: " + ("; ".join(
        f"{f.get('target')} {f.get('kind')} {f.get('value')} from {f.get('start')} s"
        for f in faults) + f" ({c.get('faults_file')})" if faults else "none"))
    for key, value in result.items():
        lines.append(f"result: {key}: {value}")
    return lines


def cmd_evaluate(args: argparse.Namespace) -> int:
    from ..experiments import evaluate_bag

    if args.json:
        check_writable(args.json, "--json")
    if args.plot:  # a directory of figures, one a bag
        check_writable(args.plot, "--plot", directory=True)
    rows = []
    for path in args.bags:
        ev = evaluate_bag(Path(path))
        algorithm = str(ev.config.get("algorithm", "?"))
        if ev.config.get("controller") == "external":  # what it called itself
            algorithm = "external:" + "+".join(ev.controllers)
        row = {"bag": str(path), "algorithm": algorithm, "controllers": ev.controllers,
               "scenario": ev.config.get("scenario", "?"), **ev.metrics.as_dict(),
               "overload": ev.overload, "nonfinite_samples": ev.nonfinite}
        if ev.nonfinite:
            print(f"ehfls evaluate: {path}: {ev.nonfinite} samples with a non-finite value "
                  "left out (a second writer's? see its status in the bag)", file=sys.stderr)
        rows.append(row)
        if args.plot:
            from ..plots import tracking_figure

            tracking_figure(ev.t, ev.reference, ev.force, f"{row['algorithm']}, {row['scenario']}",
                            Path(args.plot) / f"{Path(path).name}.png")
    print(f"{'bag':<40}{'algorithm':<14}{'scenario':<10}{'RMSE N':>10}{'peak N':>10}{'samples':>9}"
          "  realtime")
    for r in rows:
        over = r["overload"]
        flag = ("-" if over is None else
                f"OVERLOADED (longest stall {over['longest_stall_s'] * 1e3:.1f} ms)"
                if over.get("overloaded") else "ok")
        print(f"{r['bag']:<40}{r['algorithm']:<14}{r['scenario']:<10}{r['rmse']:>10.1f}"
              f"{r['peak_error']:>10.1f}{r['samples']:>9}  {flag}")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": rows}, indent=2) + "\n")
    if args.plot:
        print(f"figures: {args.plot}/<bag>.png")
    return 0


def cmd_resim(args: argparse.Namespace) -> int:
    from ..experiments import evaluate_bag, resim_bag

    res, sig = resim_bag(Path(args.bag), law_names([args.algorithm])[0], mismatch=args.mismatch)
    recorded = evaluate_bag(Path(args.bag)).metrics
    m = res.metrics
    print(f"recorded {sig.config.get('algorithm', '?')}: RMSE {recorded.rmse:.1f} N, peak "
          f"{recorded.peak_error:.1f} N")
    print(f"resim    {args.algorithm}: RMSE {m.rmse:.1f} N, peak {m.peak_error:.1f} N "
          f"(same reference and disturbance motion, {m.samples} samples)")
    if args.json:
        Path(args.json).write_text(json.dumps({"recorded": recorded.as_dict(),
                                               "resim": m.as_dict()}, indent=2) + "\n")
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from ..play import play

    return play(Path(args.bag), rate=args.rate, topics=args.topics, clock=args.clock,
                loop=args.loop)
