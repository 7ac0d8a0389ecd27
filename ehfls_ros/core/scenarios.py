"""Scenarios: the paper's two (``random``, ``step``, and ``none``), the holdout variants of
``config/holdout.yaml``, for evaluation only: the tuning never runs them (core/tuning.py
evaluates the paper's two), so a ranking on them is out of sample; and the named experiments
of ``config/scenarios.yaml`` for other purposes (``identify``: docs/identify.md).

A named scenario, holdout or not, is the paper's experiment with its reference and one
disturbance profile replaced; it runs as that profile's scenario kind.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import ExperimentParams
from .disturbance import DisturbanceProfileParams
from .errors import ConfigError
from .params import config_dir
from .reference import ReferenceParams
from .schema import from_mapping, read_yaml

PAPER = ("random", "step")
BASE = ("random", "step", "none")


@dataclass(frozen=True)
class Holdout:
    """A named variant of the paper's experiment (a holdout, or another named experiment)."""

    name: str
    reason: str
    kind: str  # the disturbance scenario it runs as: random or step
    reference: dict[str, Any]  # fields of ReferenceParams replaced
    disturbance: dict[str, Any]  # fields of the kind's DisturbanceProfileParams replaced

    def experiment(self, base: ExperimentParams) -> ExperimentParams:
        ref = from_mapping(ReferenceParams, {**dataclasses.asdict(base.reference), **self.reference},
                           f"holdout {self.name}: reference")
        profile = from_mapping(DisturbanceProfileParams,
                               {**dataclasses.asdict(base.disturbance(self.kind)), **self.disturbance,
                                "scenario": self.kind}, f"holdout {self.name}: disturbance")
        if self.kind == "step":
            return dataclasses.replace(base, reference=ref, step=profile)
        return dataclasses.replace(base, reference=ref, random=profile)


def load_holdouts(path: Path | None = None) -> dict[str, Holdout]:
    """The holdout scenarios of ``config/holdout.yaml`` (or ``path``), by name."""
    return dict(_read_holdouts(path or config_dir() / "holdout.yaml"))


def load_named(path: Path | None = None) -> dict[str, Holdout]:
    """The named experiments of ``config/scenarios.yaml`` (or ``path``) that are not
    holdouts (``identify``), by name."""
    return dict(_read_holdouts(path or config_dir() / "scenarios.yaml"))


def named(name: str) -> Holdout | None:
    """The named scenario ``name`` (config/scenarios.yaml, then config/holdout.yaml); None for
    the base scenarios; a ConfigError for an unknown name."""
    if name in BASE:
        return None
    valid = names()
    if name not in valid:
        raise ConfigError(f"scenario must be one of {', '.join(valid)}, got {name!r}")
    return {**load_holdouts(), **load_named()}[name]


def names() -> tuple[str, ...]:
    """Every scenario a run accepts: the base ones, the named experiments, the holdouts."""
    extra, holdouts = load_named(), load_holdouts()
    clash = sorted(set(extra) & (set(holdouts) | set(BASE)))
    if clash:
        raise ConfigError(f"config/scenarios.yaml: {', '.join(clash)} already named in "
                          "config/holdout.yaml or a base scenario")
    return BASE + tuple(extra) + tuple(holdouts)


@functools.lru_cache(maxsize=4)
def _read_holdouts(path: Path) -> tuple[tuple[str, Holdout], ...]:
    """Read and checked once per file and process (a study resolves one per run)."""
    data = read_yaml(path)
    out = {}
    for name, spec in data.items():
        if not isinstance(spec, dict) or spec.get("kind") not in PAPER:
            raise ConfigError(f"{path}: {name}: expected kind random or step, reference, disturbance")
        h = Holdout(str(name), str(spec.get("reason", "")), str(spec["kind"]),
                    dict(spec.get("reference") or {}), dict(spec.get("disturbance") or {}))
        if not h.reason:
            raise ConfigError(f"{path}: {name}: give the reason for the variant")
        h.experiment(ExperimentParams())  # every field checked now
        out[h.name] = h
    return tuple(out.items())


def resolve(name: str, experiment: ExperimentParams) -> tuple[ExperimentParams, str]:
    """The experiment a scenario runs and the disturbance kind it runs as."""
    h = named(name)
    if h is None:
        return experiment, name
    return h.experiment(experiment), h.kind
