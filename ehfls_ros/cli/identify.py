"""``ehfls identify``: the design model's parameters estimated from experiment bags, written
as a --model-config (docs/identify.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core import identify as ident_
from . import CliError
from .common import check_writable

if TYPE_CHECKING:
    from .common import Subparsers


def add_parsers(sub: Subparsers) -> None:
    d = ident_.IdentifySettings()  # the defaults of the options that set its fields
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
    p.add_argument("--cutoff", type=float, default=d.cutoff, metavar="HZ",
                   help="the zero-phase low-pass of the dynamic regressions (default: "
                        "%(default)s)")
    p.add_argument("--block", type=float, default=d.block, metavar="S",
                   help="the bootstrap's block length (default: %(default)s)")
    p.add_argument("--resamples", type=int, default=d.resamples,
                   help="bootstrap resamples (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="the bootstrap's seed (default: "
                   "%(default)s)")
    p.set_defaults(func=cmd_identify)


def cmd_identify(args: argparse.Namespace) -> int:
    import re

    from ..core.errors import ConfigError
    from ..core.mismatch import design_model
    from ..core.params import config_dir, load_rig
    from ..core.schema import read_yaml
    from ..experiments import identify_record

    check_writable(args.out, "--out")
    side = args.json or str(Path(args.out).with_name(Path(args.out).stem + ".identify.json"))
    if Path(side).resolve() == Path(args.out).resolve():
        raise CliError(f"--json {side}: the same file as --out")
    check_writable(side, "--json")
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
