"""``ehfls frequency-response``: the closed loop's frequency response, offline or through
the lockstep graph (docs/frequency.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..core import frequency as fr
from ..core import laws
from . import CliError
from .common import (
    add_config_args,
    add_truth_args,
    check_writable,
    law_names,
    load_config,
    rigs_of,
    say_truth,
)

if TYPE_CHECKING:
    from .common import Subparsers

# the options that set the ResponseSettings field of their name, defaulting to its default
# (--frequencies, the explicit dwell frequencies instead of the grid, has none)
SETTINGS = tuple(f.name for f in dataclasses.fields(fr.ResponseSettings) if f.name != "frequencies")


def add_parsers(sub: Subparsers) -> None:
    d = fr.ResponseSettings()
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
    p.add_argument("--f-min", type=float, default=d.f_min, metavar="HZ",
                   help="lowest dwell frequency (default: %(default)s)")
    p.add_argument("--f-max", type=float, default=d.f_max, metavar="HZ",
                   help="highest dwell frequency, below the Nyquist frequency (default: "
                        "%(default)s)")
    p.add_argument("--points", type=int, default=d.points,
                   help="dwell frequencies, log-spaced (default: %(default)s)")
    p.add_argument("--frequencies", type=float, nargs="+", metavar="HZ",
                   help="these dwell frequencies instead of --f-min/--f-max/--points")
    p.add_argument("--amplitude", type=float, default=d.amplitude, metavar="N",
                   help="the force reference's amplitude (default: %(default)s)")
    p.add_argument("--disturbance-amplitude", type=float, default=d.disturbance_amplitude,
                   metavar="M", help="with --disturbance: the disturbance cylinder's commanded "
                   "amplitude in metres (default: %(default)s)")
    p.add_argument("--settle", type=float, default=d.settle, metavar="S",
                   help="discarded at the start of each run, whole periods (default: "
                        "%(default)s)")
    p.add_argument("--measure", type=float, default=d.measure, metavar="S",
                   help="fitted per frequency, at least, whole periods (default: %(default)s)")
    p.add_argument("--min-periods", type=int, default=d.min_periods, metavar="N",
                   help="periods fitted per frequency, at least (default: %(default)s)")
    p.add_argument("--blocks", type=int, default=d.blocks, metavar="N",
                   help="blocks of periods the standard errors come from, at most (default: "
                        "%(default)s)")
    p.add_argument("--sweep", type=float, default=d.sweep, metavar="S",
                   help="with --chirp: one sweep's duration (default: %(default)s)")
    p.add_argument("--sweeps", type=int, default=d.sweeps, metavar="N",
                   help="with --chirp: sweeps averaged (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="(default: %(default)s)")
    p.add_argument("--json", metavar="FILE", help="the responses and figures as data")
    p.add_argument("--plot", metavar="FILE.png", help="Bode plot of every law")
    add_config_args(p, experiment=False)
    add_truth_args(p)
    p.set_defaults(func=cmd_frequency_response)


def cmd_frequency_response(args: argparse.Namespace) -> int:
    import re

    from ..core.errors import ConfigError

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
            **{k: getattr(args, k) for k in SETTINGS})
    except ConfigError as exc:  # named as the option that set it
        raise CliError(re.sub(r"ResponseSettings\.(\w+)",
                              lambda m: "--" + m.group(1).replace("_", "-"), str(exc))) from None
    algorithms = law_names(args.algorithm)
    for option, path in (("--json", args.json), ("--plot", args.plot)):
        if path:
            check_writable(path, option)
    if args.plot:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise CliError("--plot needs matplotlib (pip install matplotlib)")
    _, gains, _ = load_config(args.preset, None, args.controllers, None)
    rigs = rigs_of(args, args.preset)
    settings.check(rigs.truth, chirp=args.chirp)
    out = Path(args.out if args.out is not None else "out/frequency-response")
    if args.graph:
        check_writable(str(out), "--out", directory=True)
    say_truth(rigs)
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
            from ..experiments import graph_response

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
        from ..plots import bode_figure

        bode_figure(responses, chirps, Path(args.plot), laws.label,
                    f"{mode}{', lockstep graph' if args.graph else ''}, preset "
                    f"{rigs.truth.preset}, {rigs.truth.plant_model} plant, {excitation}")
    bad = [r for r in responses if r.nonfinite_commands]
    for r in bad:
        print(f"ehfls frequency-response: {r.algorithm} returned a non-finite command at "
              f"{r.nonfinite_commands} samples; 0 V was applied instead", file=sys.stderr)
    return 1 if bad else 0
