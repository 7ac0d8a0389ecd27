"""Loading the YAML files of ``config/`` into the frozen, self-validating dataclasses."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .controllers import ALGORITHMS, BacksteppingGains, Controller, PidVfGains, make_controller
from .disturbance import DisturbanceProfileParams
from .errors import ConfigError
from .params import RigParams, config_dir, load_rig
from .reference import ReferenceParams
from .schema import from_mapping, param, read_yaml, validate_fields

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
        if scenario == "none":
            return dataclasses.replace(self.random, scenario="none")
        raise ConfigError(f"unknown scenario {scenario!r} (known: random, step, none)")

    def with_duration(self, duration: float) -> ExperimentParams:
        settle = min(self.settle_time, 0.5 * duration)
        return dataclasses.replace(self, duration=duration, settle_time=settle)


@dataclass(frozen=True)
class ControllerConfig:
    pid_vf: PidVfGains = PidVfGains()
    backstepping: BacksteppingGains = BacksteppingGains()
    abc: BacksteppingGains = BacksteppingGains()
    nafbc: BacksteppingGains = BacksteppingGains()

    def gains(self, algorithm: str) -> PidVfGains | BacksteppingGains:
        if algorithm not in ALGORITHMS:
            raise ConfigError(f"unknown algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})")
        value: PidVfGains | BacksteppingGains = getattr(self, algorithm)
        return value

    def build(self, algorithm: str, rig: RigParams) -> Controller:
        """A fresh controller of ``algorithm`` with this configuration's gains."""
        g = self.gains(algorithm)
        if isinstance(g, PidVfGains):
            return make_controller(algorithm, rig, g, self.backstepping)
        return make_controller(algorithm, rig, self.pid_vf, g)

    def with_gains(self, algorithm: str, **values: Any) -> ControllerConfig:
        """A copy with some of ``algorithm``'s gains replaced (validated by the schema)."""
        current: Any = self.gains(algorithm)
        changes: dict[str, Any] = {algorithm: dataclasses.replace(current, **values)}
        return dataclasses.replace(self, **changes)


def load_experiment(path: Path | None = None) -> ExperimentParams:
    path = path or config_dir() / "experiment.yaml"
    return from_mapping(ExperimentParams, read_yaml(path), f"{path}:")


def load_controllers(path: Path | None = None) -> ControllerConfig:
    path = path or config_dir() / "controllers.yaml"
    return from_mapping(ControllerConfig, read_yaml(path), f"{path}:")
