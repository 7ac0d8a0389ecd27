"""Loading the YAML files of ``config/`` into the frozen, self-validating dataclasses."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import laws
from .controllers import Controller
from .disturbance import DisturbanceProfileParams
from .errors import ConfigError
from .params import RigParams, config_dir, load_rig
from .reference import ReferenceParams
from .schema import from_mapping, param, read_yaml, to_mapping, validate_fields

__all__ = [
    "ControllerConfig",
    "ExperimentParams",
    "RigParams",
    "load_controllers",
    "load_experiment",
    "load_rig",
]


@dataclass(frozen=True)
class ExperimentParams:
    duration: float = param(5.0, "s", "experiment duration", 1e-3, 1e6)
    settle_time: float = param(0.5, "s", "start of the evaluation window", 0.0, 1e6)
    reference: ReferenceParams = ReferenceParams()
    random: DisturbanceProfileParams = DisturbanceProfileParams()
    step: DisturbanceProfileParams = DisturbanceProfileParams(scenario="step", amplitude=5e-4)

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.settle_time >= self.duration:
            raise ConfigError(
                f"settle_time ({self.settle_time} s) must be shorter than duration ({self.duration} s)"
            )

    def disturbance(self, scenario: str) -> DisturbanceProfileParams:
        if scenario == "random":
            return self.random
        if scenario == "step":
            return self.step
        if scenario in ("none", "sine", "stepped_sine"):  # the last two set by profile.*
            return dataclasses.replace(self.random, scenario=scenario)
        raise ConfigError(f"unknown scenario {scenario!r} (known: random, step, none, sine, "
                          f"stepped_sine)")

    def with_duration(self, duration: float) -> ExperimentParams:
        settle = min(self.settle_time, 0.5 * duration)
        return dataclasses.replace(self, duration=duration, settle_time=settle)


@dataclass(frozen=True)
class ControllerConfig:
    """The gains of every installed law (core/laws.py), by law name; a law without its own
    gains here runs with its schema's defaults."""

    by_law: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, gains in self.by_law.items():
            spec = laws.law(name)
            if not isinstance(gains, spec.gains):
                raise ConfigError(f"gains of {name} must be {spec.gains.__name__}, got "
                                  f"{type(gains).__name__}")

    def gains(self, algorithm: str) -> Any:
        spec = laws.law(algorithm)
        found = self.by_law.get(algorithm)
        return found if found is not None else spec.default_gains()

    def build(self, algorithm: str, rig: RigParams) -> Controller:
        """A fresh, configured law ``algorithm`` with this configuration's gains."""
        return laws.build(algorithm, rig, self.gains(algorithm))

    def with_gains(self, algorithm: str, **values: Any) -> ControllerConfig:
        """A copy with some of ``algorithm``'s gains replaced (validated by the schema)."""
        current: Any = self.gains(algorithm)
        return ControllerConfig({**self.by_law, algorithm: dataclasses.replace(current, **values)})

    def with_law_gains(self, algorithm: str, gains: Any) -> ControllerConfig:
        return ControllerConfig({**self.by_law, algorithm: gains})

    def to_mapping(self) -> dict[str, Any]:
        """The gains this configuration holds (not the defaults of the other installed
        laws) as the YAML file holds them."""
        return {name: to_mapping(gains) for name, gains in self.by_law.items()}

    @classmethod
    def from_mapping(cls, data: Mapping[str, Mapping[str, Any]]) -> ControllerConfig:
        """The inverse of :meth:`to_mapping` (plain data a worker process gets)."""
        return cls({name: from_mapping(laws.law(name).gains, section, name)
                    for name, section in data.items()})


def load_experiment(path: Path | None = None) -> ExperimentParams:
    path = path or config_dir() / "experiment.yaml"
    return from_mapping(ExperimentParams, read_yaml(path), f"{path}:")


def load_controllers(path: Path | None = None) -> ControllerConfig:
    """The gains YAML: a section per law (every gain given); an installed law without a
    section takes its defaults, a section for a law that is not installed is an error."""
    path = path or config_dir() / "controllers.yaml"
    data = read_yaml(path)
    installed = laws.installed()
    gains: dict[str, Any] = {}
    for name, section in data.items():
        if name not in installed:
            raise ConfigError(f"{path}:{name}: no such law installed (installed: "
                              f"{', '.join(installed) or 'none'}; `ehfls controllers`)")
        if not isinstance(section, Mapping):
            raise ConfigError(f"{path}:{name}: expected a mapping of gains")
        gains[name] = from_mapping(installed[name].gains, section, f"{path}:{name}")
    return ControllerConfig(gains)
