"""``ehfls``: the package's command line (offline simulation, tuning, and the ROS graph tools)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .core import laws
from .core.errors import EhflsError
from .core.paper import PAPER_ALGORITHMS, PAPER_TABLES
from .interface import DEFAULT_LAYOUT, DEFAULT_NAMESPACE, LAYOUTS, PLANT_MODELS

if TYPE_CHECKING:
    from .core.config import ControllerConfig, ExperimentParams
    from .core.mismatch import Rigs
    from .core.params import RigParams


class CliError(EhflsError):
    """A command was given arguments it cannot act on."""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _load(preset: str, rig_file: str | None, controllers_file: str | None,
          experiment_file: str | None) -> tuple[RigParams, ControllerConfig, ExperimentParams]:
    """The design model (core/mismatch.design_model), the gains and the experiment."""
    from .core.config import load_controllers, load_experiment
    from .core.mismatch import design_model

    rig = design_model(preset, rig_file)
    gains = load_controllers(Path(controllers_file) if controllers_file else None)
    experiment = load_experiment(Path(experiment_file) if experiment_file else None)
    return rig, gains, experiment


def _laws(names: Sequence[str]) -> list[str]:
    """The named installed laws ("all": every one), or a one-line error naming a bad one."""

    if list(names) == ["all"]:
        return list(laws.names())
    for name in names:
        laws.law(name)
    return list(names)


def _add_config_args(p: argparse.ArgumentParser, experiment: bool = True) -> None:
    p.add_argument("--preset", choices=("rig", "ideal"), default="rig",
                   help="rig: the effects the controllers do not know; ideal: the paper's model "
                        "exactly (docs/model.md; default: %(default)s)")
    p.add_argument("--rig-config", metavar="FILE", help="rig YAML of both the plant and the "
                   "controllers' model (default config/rig.yaml)")
    p.add_argument("--controllers", metavar="FILE",
                   help="controller gains YAML (default config/controllers.yaml)")
    if experiment:
        p.add_argument("--experiment", metavar="FILE",
                       help="experiment YAML (default config/experiment.yaml)")


def _add_truth_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("the plant's truth and the controller's model (docs/model.md, mismatch)")
    g.add_argument("--plant-config", metavar="FILE",
                   help="rig YAML of the plant's true parameters (default: config/rig.yaml)")
    g.add_argument("--model-config", metavar="FILE",
                   help="rig YAML the controllers' nominal model is built from (default: "
                        "config/rig.yaml)")
    g.add_argument("--plant-model", choices=PLANT_MODELS, default=None,
                   help="the load side's truth: paper (the paper's eqs. (1)-(7)) or hifi (two "
                        "chambers, valve edges, pump and accumulator, Stribeck friction: "
                        "docs/model.md); the controllers' model is the paper's either way "
                        "(default: the plant config's, config/rig.yaml: paper)")
    g.add_argument("--mismatch", default="nominal", metavar="NAME",
                   help="a named case of config/mismatch.yaml applied to the plant's truth "
                        "(entrained_air, worn_valve, worn_rig, ...); nominal scales nothing")


def _rigs(args: argparse.Namespace, preset: str) -> Rigs:
    """The plant's truth and the controller's model of a command's options (--rig-config,
    where a command has it, is the default of both)."""
    from .core.mismatch import load_rigs

    both = getattr(args, "rig_config", None)
    return load_rigs(preset, args.plant_config or both, args.model_config or both, args.mismatch,
                     args.plant_model)


def _say_truth(rigs: Rigs) -> None:
    if rigs.mismatch.name != "nominal" or rigs.plant_config != rigs.model_config:
        print(f"plant truth: {rigs.mismatch.describe()}"
              + (f", from {rigs.plant_config}" if rigs.plant_config else "")
              + f"; controller model: {rigs.model_config or 'config/rig.yaml'}")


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
    for scenario in ("random", "step"):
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
    from .core.simulator import simulate

    _, gains, experiment = _load(args.preset, None, args.controllers, args.experiment)
    rigs = _rigs(args, args.preset)
    rig = rigs.truth
    _say_truth(rigs)
    if args.duration is not None:
        experiment = experiment.with_duration(args.duration)
    from .core.scenarios import load_holdouts, resolve

    holdouts = list(load_holdouts()) if args.holdout else []
    if args.holdout and not args.all:
        raise CliError("--holdout goes with --all")
    if args.all:
        runs = [(a, s) for s in ("random", "step", *holdouts) for a in _laws(args.algorithms)]
    else:
        if not args.algorithm:
            raise CliError("give --algorithm NAME or --all")
        runs = [(_laws([args.algorithm])[0], args.scenario)]
    for option, path in (("--json", args.json), ("--plot", args.plot)):
        if path:
            _check_writable(path, option)
    results = []
    for algorithm, scenario in runs:
        exp, kind = resolve(scenario, experiment)
        res = simulate(algorithm, kind, rig, gains, exp, args.seed, model=rigs.model)
        results.append(dataclasses.replace(res, scenario=scenario))
    rows = [r.row() for r in results]
    bad = [r for r in results if r.nonfinite_commands]
    if args.all:
        print(format_table([r for r in rows if r["scenario"] in ("random", "step")]))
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
        from .plots import plot_tracking

        plot_tracking(results, Path(args.plot))
    for r in bad:
        print(f"ehfls sim: {r.algorithm} returned a non-finite command at "
              f"{r.nonfinite_commands} samples ({r.scenario}); 0 V was applied instead",
              file=sys.stderr)
    return 1 if bad else 0


def _check_writable(path: str, option: str, directory: bool = False) -> None:
    """A one-line error now, before anything runs, when ``path`` (a file, or with
    ``directory`` a directory of outputs) cannot be written: the file opened, or a file made
    in the nearest existing directory (as root, os.access says yes to what the filesystem
    refuses: /proc, a read-only mount)."""
    import tempfile

    target = Path(path)
    if target.is_dir() != directory and target.exists():
        raise CliError(f"{option} {path}: " + ("not a directory" if directory
                                                else "is a directory"))
    existing = target if directory or not target.exists() else None
    try:
        if existing is None:
            with target.open("a"):
                pass
            return
        while not existing.exists():  # created on writing
            existing = existing.parent
        if not existing.is_dir():
            raise CliError(f"{option} {path}: cannot create it in {existing} (not a directory)")
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise CliError(f"{option} {path}: cannot be written ({exc.strerror})") from None


# `ehfls frequency-response`'s defaults: core/frequency.ResponseSettings's (test_frequency.py
# keeps them equal; the parser does not import the simulator)
RESPONSE_DEFAULTS = {"f_min": 1.0, "f_max": 200.0, "points": 20, "amplitude": 1000.0,
                     "disturbance_amplitude": 5e-4, "settle": 2.0, "measure": 1.0,
                     "min_periods": 4, "blocks": 8, "sweep": 4.0, "sweeps": 4, "seed": 0}


def cmd_frequency_response(args: argparse.Namespace) -> int:
    import re

    from .core import frequency as fr
    from .core.errors import ConfigError

    if args.chirp and args.disturbance:
        raise CliError("--chirp estimates the tracking response; leave out --disturbance")
    if args.graph and args.stepped:
        raise CliError("--graph runs the stepped sine through the graph, --stepped offline: "
                       "give one of them")
    if args.chirp and (args.graph or args.stepped):
        raise CliError("--chirp is an offline run of its own; leave out --graph and --stepped")
    if args.out is not None and not args.graph:
        raise CliError("--out is where --graph puts its bags and logs; give --graph")
    try:
        settings = fr.ResponseSettings(
            frequencies=tuple(args.frequencies or ()),
            **{k: getattr(args, k) for k in RESPONSE_DEFAULTS})
    except ConfigError as exc:  # named as the option that set it
        raise CliError(re.sub(r"ResponseSettings\.(\w+)",
                              lambda m: "--" + m.group(1).replace("_", "-"), str(exc))) from None
    algorithms = _laws(args.algorithm)
    for option, path in (("--json", args.json), ("--plot", args.plot)):
        if path:
            _check_writable(path, option)
    if args.plot:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise CliError("--plot needs matplotlib (pip install matplotlib)")
    _, gains, _ = _load(args.preset, None, args.controllers, None)
    rigs = _rigs(args, args.preset)
    settings.check(rigs.truth, chirp=args.chirp)
    out = Path(args.out if args.out is not None else "out/frequency-response")
    if args.graph:
        _check_writable(str(out), "--out", directory=True)
    _say_truth(rigs)
    mode = "disturbance" if args.disturbance else "tracking"
    freqs = settings.dwell_frequencies()
    stepped = args.graph or args.stepped
    excitation = (f"{1e3 * settings.disturbance_amplitude:g} mm disturbance "
                  f"{'stepped sine' if stepped else 'sine'}, reference 0 N" if args.disturbance
                  else f"{settings.amplitude:g} N reference {'stepped sine' if stepped else 'sine'}")
    dwells = (f"each dwell settling >= {settings.settle:g} s and fitted over >= "
              f"{settings.measure:g} s and >= {settings.min_periods} periods (whole periods)")
    if stepped:
        plan = fr.stepped_plan(settings, rigs.truth.integration.sample_time)
        where = ("through the ROS graph in lockstep, one launch per law" if args.graph else
                 "offline, the graph's experiment")
        runs = (f"{where}: the {len(freqs)} dwell frequencies {freqs[0]:.3g}-{freqs[-1]:.3g} Hz "
                f"in turn in one run of {plan.duration:.3f} s, {dwells}, seed {settings.seed}; "
                f"output: the load cell's force as the bag records it (the bag has no true "
                f"force)")
    else:
        runs = (f"{len(freqs)} dwell frequencies {freqs[0]:.3g}-{freqs[-1]:.3g} Hz, a run "
                f"each, {dwells}, seed {settings.seed}; output: the true force (the load "
                f"cell's noise and quantization left out)")
    print(f"frequency response ({mode}): preset {rigs.truth.preset}, {rigs.truth.plant_model} "
          f"plant, {excitation}, {runs}")
    responses, chirps, bags = [], [], []
    for algorithm in algorithms:
        if args.graph:
            from .experiments import graph_response

            response, bag = graph_response(
                algorithm, settings, mode, out, args.preset, args.controllers, args.mismatch,
                args.plant_config or args.rig_config, args.model_config or args.rig_config,
                args.plant_model)
            bags.append(str(bag))
            print(f"{laws.label(algorithm)}: bag {bag}")
        elif args.stepped:
            response = fr.stepped_dwell(algorithm, rigs.truth, gains, rigs.model, settings, mode,
                                        output="load cell")
        else:
            response = fr.sine_dwell(algorithm, rigs.truth, gains, rigs.model, settings, mode)
        responses.append(response)
        print(fr.format_response(response, laws.label(algorithm)))
        if args.chirp:
            chirp = fr.chirp_response(algorithm, rigs.truth, gains, rigs.model, settings)
            chirps.append(chirp)
            coherent = sum(c > 0.9 for c in chirp.coherence)
            print(f"  chirp {chirp.f_min:g}-{chirp.f_max:.4g} Hz over {chirp.sweep:g} s, "
                  f"{chirp.sweeps} sweeps: H1 at {len(chirp.frequency)} frequencies, "
                  f"coherence > {fr.COHERENT:g} at {coherent} (--json, --plot); valve "
                  f"saturated {100 * chirp.saturation:.1f} % of the samples"
                  + (f"; STOPPED by the {chirp.interlock} interlock" if chirp.interlock else ""))
    if args.json:
        data = {"mode": mode, "run": "graph" if args.graph else "stepped" if args.stepped
                else "dwell", "settings": dataclasses.asdict(settings),
                "rigs": rigs.describe(), **({"bags": bags} if bags else {}),
                "laws": [fr.as_dict(r, chirps[i] if chirps else None)
                         for i, r in enumerate(responses)]}
        Path(args.json).write_text(json.dumps(data, indent=1) + "\n")
    if args.plot:
        from .plots import bode_figure

        bode_figure(responses, chirps, Path(args.plot), laws.label,
                    f"{mode}{', lockstep graph' if args.graph else ''}, preset "
                    f"{rigs.truth.preset}, {rigs.truth.plant_model} plant, {excitation}")
    bad = [r for r in responses if r.nonfinite_commands]
    for r in bad:
        print(f"ehfls frequency-response: {r.algorithm} returned a non-finite command at "
              f"{r.nonfinite_commands} samples; 0 V was applied instead", file=sys.stderr)
    return 1 if bad else 0


def cmd_identify(args: argparse.Namespace) -> int:
    import re

    from .core import identify as ident_
    from .core.errors import ConfigError
    from .core.mismatch import design_model
    from .core.params import config_dir, load_rig
    from .core.schema import read_yaml
    from .experiments import identify_record

    _check_writable(args.out, "--out")
    side = args.json or str(Path(args.out).with_name(Path(args.out).stem + ".identify.json"))
    if Path(side).resolve() == Path(args.out).resolve():
        raise CliError(f"--json {side}: the same file as --out")
    _check_writable(side, "--json")
    try:
        settings = ident_.IdentifySettings(cutoff=args.cutoff, block=args.block,
                                           resamples=args.resamples, seed=args.seed)
    except ConfigError as exc:  # named as the option that set it
        raise CliError(re.sub(r"IdentifySettings\.(\w+)",
                              lambda m: "--" + m.group(1).replace("_", "-"), str(exc))) from None
    source = args.rig_config or str(config_dir() / "rig.yaml")
    if not Path(source).is_file():
        raise CliError(f"--rig-config {source}: no such file")
    dt = load_rig("ideal", Path(source)).integration.sample_time
    bags = [identify_record(Path(b), dt) for b in args.bags]
    held = identify_record(Path(args.validate), dt) if args.validate else None
    presets = {b.preset for b in bags + ([held] if held else [])}
    if len(presets) > 1:
        raise CliError(f"the bags were recorded with different presets ({', '.join(sorted(presets))})")
    preset = presets.pop()
    for b in bags + ([held] if held else []):
        ident_.check_record(b.record, settings)
    design = design_model(preset, source)
    print(f"identify: {len(bags)} bag(s), {sum(b.record.samples for b in bags)} samples, "
          f"preset {preset}, design file {source}; the spool: "
          f"{'the catalogue model' if design.effects.spool_dynamics else 'none'}")
    for b in bags:
        if b.left_out:
            print(f"  {b.record.name}: {b.left_out} samples outside its longest run of "
                  "consecutive samples left out")
    result = ident_.identify([b.record for b in bags], design, settings)
    ident_.check_estimates(result)
    text = ident_.model_yaml(read_yaml(Path(source)), result, source, list(args.bags))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    model = load_rig(preset, Path(args.out))  # what --model-config will load
    print(f"{'parameter':<38}{'estimate':>12}  {f'{100 * settings.confidence:g} % interval':<26}"
          f"{'nominal':>11}{'/nominal':>10}")
    for e in list(result.estimates.values()) + list(result.nuisance.values()):
        known = e.nominal == e.nominal and e.nominal != 0.0
        interval = f"[{e.low:.5g}, {e.high:.5g}]"
        print((f"{e.symbol + ' (' + e.unit + ')':<38}{e.value:>12.5g}  {interval:<26}"
               + (f"{e.nominal:>11.5g}{e.value / e.nominal:>10.4f}" if known else "")).rstrip())
    print("fit (residual RMS / regressand RMS): " + ", ".join(
        f"{k.replace('_', ' ')} {v:.3f}" for k, v in result.fit.items()))
    report: dict[str, Any] = {"model": args.out, "design_file": source, "preset": preset,
                              "bags": list(args.bags), **result.as_dict()}
    if held is not None:
        got = ident_.validate(held.record, model, settings)
        nominal_fit = ident_.validate(held.record, design, settings)
        report["validation"] = {"bag": args.validate, "identified": got.as_dict(),
                                "nominal": nominal_fit.as_dict()}
        print(f"validation on {args.validate} ({got.samples} samples, the model driven by its "
              f"commands and sensed disturbance motion): NRMS force {got.nrms_force:.4f}, "
              f"load pressure {got.nrms_pressure:.4f} (the nominal design model: "
              f"{nominal_fit.nrms_force:.4f}, {nominal_fit.nrms_pressure:.4f})")
    Path(side).write_text(json.dumps(report, indent=1) + "\n")
    print(f"ehfls identify: {args.out} (a --model-config), {side}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .core.params import config_dir
    from .core.tuning import run_tuning

    algorithms = _laws(args.algorithms)
    start = args.start or str(config_dir() / "controllers.start.yaml")
    _, gains, experiment = _load("rig", None, start, args.experiment)
    rigs = _rigs(args, "rig")
    _say_truth(rigs)
    out = Path(args.out) if args.out else config_dir() / "controllers.yaml"
    robust = None
    if args.robust:
        from .core.robustness import load_uncertainty
        from .core.tuning import robust_plants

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
    from .core.robustness import load_uncertainty, report_markdown, run_study
    from .plots import robustness_figures

    if args.jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {args.jobs}")
    model, gains, experiment = _load(args.preset, args.model_config, args.controllers,
                                     args.experiment)
    experiment = experiment.with_duration(args.duration)
    uncertainty = load_uncertainty(Path(args.uncertainty) if args.uncertainty else None)
    algorithms = _laws(args.algorithms)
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


def cmd_run(args: argparse.Namespace) -> int:
    from .nodes.registry import NODES, node_factory
    from .ros.runner import run_nodes
    from .ros.sched import RT_PRIORITY_ENV

    names = args.node.split("+")
    for n in names:
        if n not in NODES:
            raise CliError(f"unknown node {n!r} (known: {', '.join(NODES)})")
    own = args.ros_args[:args.ros_args.index("--ros-args")] if "--ros-args" in args.ros_args \
        else args.ros_args
    if "-h" in own or "--help" in own:  # the node's parameters; nothing starts
        from .parameters import NODE_PARAMS, describe

        print("\n\n".join(describe(n) if n in NODE_PARAMS else f"{n}: no parameters"
                          for n in names))
        return 0
    priority = _run_priority(args.rt_priority, own)
    if priority is not None:  # before rclpy.init, read by run_nodes
        os.environ[RT_PRIORITY_ENV] = str(priority)
    return run_nodes([node_factory(n) for n in names], ["ehfls", *args.ros_args[len(own):]])


def _run_priority(given: int | None, own: list[str]) -> int | None:
    """``ehfls run``'s --rt-priority, before the node or after it (``own``: the arguments
    after the node and before --ros-args, of which it is the only one)."""
    rest = list(own)
    for i, a in enumerate(rest):
        if a == "--rt-priority" or a.startswith("--rt-priority="):
            value = a.partition("=")[2] if "=" in a else (rest[i + 1] if i + 1 < len(rest) else "")
            del rest[i:i + (1 if "=" in a else 2)]
            try:
                given = int(value)
            except ValueError:
                raise CliError(f"--rt-priority must be an integer, got {value!r}") from None
            break
    if rest:
        raise CliError(f"unknown option {rest[0]!r} (the nodes' parameters go after "
                       "--ros-args: -p NAME:=VALUE)")
    if given is not None and not 0 <= given <= 99:
        raise CliError(f"--rt-priority must be 0 (off) to 99, got {given}")
    return given


def _node_names() -> list[str]:
    from .nodes.registry import NODES

    return list(NODES)


def _version() -> str:
    """The package's version and how its per-sample core runs here."""
    from . import __version__
    from .core import native_active

    core = "compiled (mypyc)" if native_active() else "plain Python"
    return f"ehfls_ros {__version__}, per-sample core: {core}"


def cmd_launch(args: argparse.Namespace) -> int:
    from .core.safety import Event
    from .launch import LaunchOptions, launch
    from .protocol.overload import OverloadReport
    from .protocol.status import run_events_text

    o = LaunchOptions(scenario=args.scenario, algorithm=args.algorithm, duration=args.duration,
                      clock=args.clock, preset=args.preset, seed=args.seed,
                      namespace=args.namespace, processes=args.processes,
                      params_file=args.params_file, bag=args.bag, storage=args.storage,
                      out_dir=args.out, rt_priority=args.rt_priority,
                      controller=args.controller, faults_file=args.faults,
                      view=args.view, view_port=args.view_port, part=args.part,
                      plant_config=args.plant_config, model_config=args.model_config,
                      mismatch=args.mismatch, plant_model=args.plant_model)
    res = launch(o)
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
        from .nodes.view import serve_bag

        return serve_bag(Path(args.bag), args.host, args.port, args.rate, args.decimation,
                         args.wait, args.loop)
    from .nodes.view import main as view_main

    ns = args.namespace if args.namespace.startswith("/") else "/" + args.namespace
    return view_main(["ehfls-view", "--ros-args", "-r", f"__ns:={ns}", "-p",
                      f"host:={args.host}", "-p", f"port:={args.port}", "-p",
                      f"decimation:={args.decimation}"])


def cmd_fault(args: argparse.Namespace) -> int:
    from .core import faults as fl
    from .parameters import parse_faults
    from .tools import GraphClient, qualify

    if args.action == "kinds":
        for target, kinds in fl.KINDS.items():
            for k in kinds:
                print(f"{target:<13}{k:<17}value: {fl.VALUE_MEANING[k]}")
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
    from .tools import GraphClient, parse_value, qualify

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

    from .tools import GraphClient, qualify, to_plain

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


def cmd_bag(args: argparse.Namespace) -> int:
    from .bag import recover
    from .experiments import bag_info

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
    from .experiments import evaluate_bag

    if args.json:
        _check_writable(args.json, "--json")
    if args.plot:  # a directory of figures, one a bag
        _check_writable(args.plot, "--plot", directory=True)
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
            from .plots import tracking_figure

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
    from .experiments import evaluate_bag, resim_bag

    res, sig = resim_bag(Path(args.bag), _laws([args.algorithm])[0], mismatch=args.mismatch)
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


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments import FrequencyPlan, frequency_report, report_tables, reproduce

    result = reproduce(Path(args.out), args.clock, args.duration, args.seed,
                       progress=lambda m: print(m, flush=True),
                       algorithms=_laws(args.algorithms), mismatch=args.mismatch,
                       plant_config=args.plant_config, model_config=args.model_config,
                       plant_model=args.plant_model,
                       frequency=None if args.no_frequency_response else FrequencyPlan())
    print()
    print(report_tables(result["runs"]))
    print(frequency_report(result["frequency_response"]))
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from .core import laws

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
    from .conformance import check_controller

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


def cmd_play(args: argparse.Namespace) -> int:
    from .play import play

    return play(Path(args.bag), rate=args.rate, topics=args.topics, clock=args.clock,
                loop=args.loop)


def cmd_rig(args: argparse.Namespace) -> int:
    from std_srvs.srv import Trigger

    from .tools import GraphClient, qualify

    with GraphClient() as g:
        res = g.call(Trigger, f"{qualify('plant_sim', args.namespace)}/reset_faults",
                     Trigger.Request())
    print(res.message)
    return 0 if res.success else 1


class _DefaultsFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, where it has one (not None or off)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "%(default)" in text or not _shows_default(action):
            return text
        return f"{text} (default: %(default)s)"

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and _shows_default(action):
            action.help = "default: %(default)s"
        return super()._format_action(action)


def _shows_default(action: argparse.Action) -> bool:
    d = action.default
    return bool(action.option_strings) and not (d is None or d is False or d == []
                                                or d == argparse.SUPPRESS)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ehfls", description=__doc__)
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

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
    p.add_argument("--duration", type=_positive, help="seconds (default: experiment config)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", metavar="FILE.png")
    p.add_argument("--json", metavar="FILE")
    _add_config_args(p)
    _add_truth_args(p)
    p.set_defaults(func=cmd_sim)

    d = RESPONSE_DEFAULTS
    p = sub.add_parser("frequency-response", help="the closed loop's frequency response "
                       "offline or through the lockstep graph (--graph): sine dwell (and a "
                       "chirp H1), -3 dB, -90 deg and double-ten frequencies (docs/frequency.md)")
    p.add_argument("--algorithm", required=True, nargs="+", metavar="LAW",
                   help="installed laws (`ehfls controllers`), or 'all'")
    p.add_argument("--disturbance", action="store_true",
                   help="the surplus force instead: force reference 0 N, the disturbance "
                        "cylinder moving sinusoidally; N/mm of its true position")
    p.add_argument("--chirp", action="store_true",
                   help="also an H1 estimate with its coherence from one run with a repeating "
                        "linear chirp --f-min -> --f-max (tracking)")
    p.add_argument("--graph", action="store_true",
                   help="through the ROS graph in lockstep: one launch per law with every dwell "
                        "frequency in turn (a stepped sine), recorded to a bag and fitted from "
                        "it: the load cell's force")
    p.add_argument("--stepped", action="store_true",
                   help="offline, the experiment and the signals of --graph (equal to it to "
                        "the bit)")
    p.add_argument("--out", metavar="DIR", help="with --graph: where the bags (DIR/bags) and "
                   "the logs go (default out/frequency-response)")
    p.add_argument("--f-min", type=float, default=d["f_min"], metavar="HZ",
                   help="lowest dwell frequency (default: %(default)s)")
    p.add_argument("--f-max", type=float, default=d["f_max"], metavar="HZ",
                   help="highest dwell frequency, below the Nyquist frequency (default: "
                        "%(default)s)")
    p.add_argument("--points", type=int, default=d["points"],
                   help="dwell frequencies, log-spaced (default: %(default)s)")
    p.add_argument("--frequencies", type=float, nargs="+", metavar="HZ",
                   help="these dwell frequencies instead of --f-min/--f-max/--points")
    p.add_argument("--amplitude", type=float, default=d["amplitude"], metavar="N",
                   help="the force reference's amplitude (default: %(default)s)")
    p.add_argument("--disturbance-amplitude", type=float, default=d["disturbance_amplitude"],
                   metavar="M", help="with --disturbance: the disturbance cylinder's commanded "
                   "amplitude in metres (default: %(default)s)")
    p.add_argument("--settle", type=float, default=d["settle"], metavar="S",
                   help="discarded at the start of each run, whole periods (default: "
                        "%(default)s)")
    p.add_argument("--measure", type=float, default=d["measure"], metavar="S",
                   help="fitted per frequency, at least, whole periods (default: %(default)s)")
    p.add_argument("--min-periods", type=int, default=d["min_periods"], metavar="N",
                   help="periods fitted per frequency, at least (default: %(default)s)")
    p.add_argument("--blocks", type=int, default=d["blocks"], metavar="N",
                   help="blocks of periods the standard errors come from, at most (default: "
                        "%(default)s)")
    p.add_argument("--sweep", type=float, default=d["sweep"], metavar="S",
                   help="with --chirp: one sweep's duration (default: %(default)s)")
    p.add_argument("--sweeps", type=int, default=d["sweeps"], metavar="N",
                   help="with --chirp: sweeps averaged (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d["seed"], help="(default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="the responses and figures as data")
    p.add_argument("--plot", metavar="FILE.png", help="Bode plot of every law")
    _add_config_args(p, experiment=False)
    _add_truth_args(p)
    p.set_defaults(func=cmd_frequency_response)

    p = sub.add_parser("identify", help="estimate the design model's parameters from "
                       "experiment bags and write a --model-config (docs/identify.md)")
    p.add_argument("bags", nargs="+", metavar="BAG",
                   help="bags of the identification experiment (`ehfls launch --scenario "
                        "identify --algorithm pid_vf --bag DIR`)")
    p.add_argument("--out", required=True, metavar="FILE.yaml",
                   help="the identified model: the design file with the estimates in place")
    p.add_argument("--validate", metavar="BAG", help="a held-out bag: the identified model "
                   "driven by its commands and sensed disturbance motion, NRMS of force and "
                   "load pressure")
    p.add_argument("--rig-config", metavar="FILE", help="the nominal design file (catalogue "
                   "values; default config/rig.yaml)")
    p.add_argument("--json", metavar="FILE", help="the estimates, intervals and validation "
                   "(default: beside --out, NAME.identify.json)")
    p.add_argument("--cutoff", type=float, default=40.0, metavar="HZ",
                   help="the zero-phase low-pass of the dynamic regressions (default: "
                        "%(default)s)")
    p.add_argument("--block", type=float, default=0.25, metavar="S",
                   help="the bootstrap's block length (default: %(default)s)")
    p.add_argument("--resamples", type=int, default=1000,
                   help="bootstrap resamples (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the bootstrap's seed (default: "
                   "%(default)s)")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("tune", help="tune controllers by the common procedure (docs/tuning.md)")
    p.add_argument("algorithms", nargs="*", default=list(laws.BUILTIN),
                   help="installed laws to tune (default the built-in five; 'all')")
    p.add_argument("--budget", type=int, default=600, help="objective evaluations per controller")
    p.add_argument("--duration", type=_positive, default=2.0, help="seconds per tuning run")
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
    p.add_argument("--robust-statistic", choices=("mean", "p90"), default="mean",
                   help="with --robust: the objective is this statistic over the K plants")
    p.add_argument("--uncertainty", metavar="FILE",
                   help="with --robust: the distributions (default config/uncertainty.yaml)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the searches on this Dask cluster (dask.distributed)")
    _add_truth_args(p)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("robustness", help="Monte-Carlo study: every law on the same drawn "
                       "plants (docs/results.md, robustness)")
    p.add_argument("--algorithms", nargs="+", default=list(laws.BUILTIN), metavar="NAME",
                   help="installed laws (default the built-in five: the paper's four and "
                        "abc_beta; 'all')")
    p.add_argument("--scenarios", nargs="+", default=["random", "step"], metavar="NAME",
                   help="the paper's random and step (default) or named scenarios "
                        "(config/holdout.yaml, config/scenarios.yaml)")
    p.add_argument("--draws", type=int, default=100, help="plants drawn from the uncertainty")
    p.add_argument("--uncertainty", metavar="FILE",
                   help="distributions of the plant's factors (default config/uncertainty.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=_positive, default=5.0, help="seconds per run")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (default: every core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask cluster (dask.distributed) instead of local processes")
    p.add_argument("--out", default="out/robustness", metavar="DIR")
    p.add_argument("--plant-model", choices=PLANT_MODELS, default="paper",
                   help="the drawn plants' load side: paper or hifi (docs/model.md); the "
                        "controllers' model is the paper's either way")
    p.add_argument("--preset", choices=("rig", "ideal"), default="rig")
    p.add_argument("--controllers", metavar="FILE")
    p.add_argument("--experiment", metavar="FILE")
    p.add_argument("--model-config", metavar="FILE",
                   help="rig YAML of the controllers' nominal model, around which the plants "
                        "are drawn (default config/rig.yaml)")
    p.set_defaults(func=cmd_robustness)

    p = sub.add_parser(
        "run", help="run node(s) in one process: ehfls run NODE[+NODE] [--ros-args ...]",
        description="Run one node, or several in one process joined by '+' (for example "
                    "controller+reference_generator), in the namespace /ehfls unless "
                    "remapped (-r __ns:=/rig2) and the domain of ROS_DOMAIN_ID. "
                    "`ehfls run NODE --help` prints the node's parameters and starts nothing. "
                    "The process runs at normal priority unless --rt-priority (or "
                    "EHFLS_RT_PRIORITY) asks for SCHED_FIFO, as the launcher does for the "
                    "rig's processes (50).",
        epilog="nodes: " + ", ".join(_node_names()))
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="run the process under SCHED_FIFO at N (1-99; 0: normal scheduling; "
                        "unset: EHFLS_RT_PRIORITY, else normal)")
    p.add_argument("node", help="NODE or NODE+NODE...")
    p.add_argument("ros_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("launch", help="run one experiment on the whole ROS graph")
    p.add_argument("--scenario", default="random",
                   help="random, step, none, or a named scenario of config/scenarios.yaml "
                        "(identify: docs/identify.md) or config/holdout.yaml")
    p.add_argument("--algorithm", default="nafbc", help="an installed law (`ehfls controllers`)")
    p.add_argument("--controller", choices=("builtin", "external"), default="builtin",
                   help="external: run no controller node; wait for one that follows "
                        "docs/interface.md")
    p.add_argument("--duration", type=_positive, default=5.0)
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--preset", choices=("rig", "ideal"), default="rig")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--params-file", metavar="FILE")
    p.add_argument("--bag", metavar="DIR")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--processes", choices=LAYOUTS, default=DEFAULT_LAYOUT,
                   help="the rig's nodes in one real-time process and the host's in another "
                        "(composed), as the real rig's boxes with plant and controller apart "
                        "(grouped), or one process per node (default: %(default)s)")
    p.add_argument("--out", metavar="DIR", help="where logs, stats and the summary go")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="SCHED_FIFO priority of the rig's processes (plant, disturbance, "
                        "controller, reference), 0 = off; default 50")
    p.add_argument("--view", action="store_true",
                   help="serve the topics live to Foxglove (ehfls view) during the run")
    p.add_argument("--view-port", type=int, default=8765, metavar="PORT")
    p.add_argument("--faults", metavar="FILE",
                   help="faults to inject: a YAML list of {target, kind, value, start, "
                        "duration} (docs/safety.md)")
    p.add_argument("--part", choices=("all", "rig", "host"), default="all",
                   help="the rig's processes only, or the host PC's (monitor, recorder, view) "
                        "only, for two machines; give both the same options "
                        "(docs/architecture.md, two hosts)")
    _add_truth_args(p)
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("view", help="serve the live graph's topics, or a bag's, to Foxglove "
                       "over its WebSocket protocol")
    p.add_argument("bag", nargs="?", help="a recorded bag to serve (default: the live graph)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--decimation", type=int, default=1,
                   help="per-sample topics: every n-th message")
    p.add_argument("--rate", type=_positive, default=1.0, help="a bag: times its recorded pace")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="a bag: hold the start up to S s until a client subscribes")
    p.add_argument("--loop", action="store_true", help="a bag: play it again and again")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("fault", help="list, inject or clear faults on the running plant")
    p.add_argument("action", choices=("list", "inject", "clear", "kinds"))
    p.add_argument("target", nargs="?", help="force, displacement, pressure, valve, cylinder")
    p.add_argument("kind", nargs="?", help="`ehfls fault kinds` lists them")
    p.add_argument("--value", type=float, default=0.0, help="the kind's value (SI unit)")
    p.add_argument("--start", type=float, default=-1.0,
                   help="s of the experiment; < 0 (default): at once")
    p.add_argument("--duration", type=float, default=float("inf"), help="s; default: until cleared")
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
    p.add_argument("--window", type=_positive, default=3.0, help="seconds to listen")
    p.add_argument("--count", type=int, default=1, help="echo: messages to print")
    p.set_defaults(func=cmd_topic)

    p = sub.add_parser("rig", help="the rig's interlocks: reset a latched fault")
    p.add_argument("action", choices=("reset",))
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.set_defaults(func=cmd_rig)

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
    p.add_argument("--rate", type=_positive, default=1.0)
    p.add_argument("--topics", nargs="*")
    p.add_argument("--clock", action="store_true", help="also publish /clock")
    p.add_argument("--loop", action="store_true")
    p.set_defaults(func=cmd_play)

    p = sub.add_parser("reproduce", help="the paper's experiment end to end through the graph")
    p.add_argument("--out", default="out/reproduce")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--duration", type=_positive, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algorithms", nargs="+", default=list(PAPER_ALGORITHMS), metavar="NAME",
                   help="laws to run (default the paper's four; 'all': every installed one)")
    p.add_argument("--no-frequency-response", action="store_true",
                   help="leave out the offline frequency response of the five built-in laws "
                        "and the run's others (Bode and surplus-force figures, 11-19 s)")
    _add_truth_args(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("controllers", help="the installed force control laws and their packages")
    p.set_defaults(func=cmd_controllers)

    p = sub.add_parser("check-controller", help="run the rig against the controller running in "
                       "the namespace and report its violations of docs/interface.md")
    p.add_argument("--duration", type=_positive, default=2.0)
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    p.add_argument("--out", metavar="DIR", help="where the run's logs and bag go")
    p.set_defaults(func=cmd_check_controller)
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


if __name__ == "__main__":
    sys.exit(main())
