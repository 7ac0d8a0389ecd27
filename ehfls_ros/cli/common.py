"""What several commands share: the argument types and option groups, the configuration and
the plant's truth they load, the output-path check, the help formatter."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

from ..core import laws
from ..core.params import PLANT_MODELS, PRESETS
from . import CliError

if TYPE_CHECKING:
    from ..core.config import ControllerConfig, ExperimentParams
    from ..core.mismatch import Rigs
    from ..core.params import RigParams

    Subparsers: TypeAlias = argparse._SubParsersAction[argparse.ArgumentParser]


def positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def default_first(choices: Sequence[str], default: str) -> tuple[str, ...]:
    """An option's choices as its help lists them, the default first, from their home (which
    may order them otherwise: interface.CLOCK_MODES is realtime, lockstep)."""
    return (default, *(c for c in choices if c != default))


def load_config(preset: str, rig_file: str | None, controllers_file: str | None,
                experiment_file: str | None) -> tuple[RigParams, ControllerConfig, ExperimentParams]:
    """The design model (core/mismatch.design_model), the gains and the experiment."""
    from ..core.config import load_controllers, load_experiment
    from ..core.mismatch import design_model

    rig = design_model(preset, rig_file)
    gains = load_controllers(Path(controllers_file) if controllers_file else None)
    experiment = load_experiment(Path(experiment_file) if experiment_file else None)
    return rig, gains, experiment


def law_names(names: Sequence[str]) -> list[str]:
    """The named installed laws ("all": every one), or a one-line error naming a bad one."""

    if list(names) == ["all"]:
        return list(laws.names())
    for name in names:
        laws.law(name)
    return list(names)


def add_config_args(p: argparse.ArgumentParser, experiment: bool = True) -> None:
    p.add_argument("--preset", choices=default_first(PRESETS, "rig"), default="rig",
                   help="rig: the effects the controllers do not know; ideal: the paper's model "
                        "exactly (docs/model.md; default: %(default)s)")
    p.add_argument("--rig-config", metavar="FILE", help="rig YAML of both the plant and the "
                   "controllers' model (default config/rig.yaml)")
    p.add_argument("--controllers", metavar="FILE",
                   help="controller gains YAML (default config/controllers.yaml)")
    if experiment:
        p.add_argument("--experiment", metavar="FILE",
                       help="experiment YAML (default config/experiment.yaml)")


def add_truth_args(p: argparse.ArgumentParser) -> None:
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


def rigs_of(args: argparse.Namespace, preset: str) -> Rigs:
    """The plant's truth and the controller's model of a command's options (--rig-config,
    where a command has it, is the default of both)."""
    from ..core.mismatch import load_rigs

    both = getattr(args, "rig_config", None)
    return load_rigs(preset, args.plant_config or both, args.model_config or both, args.mismatch,
                     args.plant_model)


def say_truth(rigs: Rigs) -> None:
    if rigs.mismatch.name != "nominal" or rigs.plant_config != rigs.model_config:
        print(f"plant truth: {rigs.mismatch.describe()}"
              + (f", from {rigs.plant_config}" if rigs.plant_config else "")
              + f"; controller model: {rigs.model_config or 'config/rig.yaml'}")


def check_writable(path: str, option: str, directory: bool = False) -> None:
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


class DefaultsFormatter(argparse.HelpFormatter):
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


class Parser(argparse.ArgumentParser):
    """A command's parser: its help formatted by :class:`DefaultsFormatter`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)
