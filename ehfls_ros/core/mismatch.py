"""The rig's true parameters apart from the controller's model.

A run has two rigs: the plant's truth (what the emulated hardware integrates) and the
controller's model (the nominal parameters a model-based law is built from). A mismatch
scales named physical parameters of the truth by factors; ``config/mismatch.yaml`` names the
cases a rig meets, each with its physical reason. The Monte-Carlo study (core/robustness.py)
draws the same factors from distributions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .params import RigParams, config_dir
from .schema import read_yaml

# the uncertain parameters: name -> (field path in RigParams, what it is)
PARAMETERS: dict[str, tuple[str, str]] = {
    "bulk_modulus": ("load_cylinder.bulk_modulus", "effective oil bulk modulus beta_e"),
    "sensor_stiffness": ("sensor_stiffness", "force sensor and specimen stiffness k_f"),
    "flow_gain": ("valve.rated_flow", "servo-valve flow gain (rated flow Q_r)"),
    "leakage": ("load_cylinder.leakage_coefficient", "total leakage coefficient C_t"),
    "mass": ("load_cylinder.moving_mass", "moving mass m"),
    "damping": ("load_cylinder.viscous_damping", "viscous damping B"),
    "volume": ("load_cylinder.total_volume", "total chamber volume V_t"),
    "supply_pressure": ("load_cylinder.supply_pressure", "supply pressure P_s"),
    "spool_frequency": ("valve.spool_natural_frequency", "servo-valve spool natural frequency"),
    "spool_damping": ("valve.spool_damping_ratio", "servo-valve spool damping ratio"),
    "coulomb_friction": ("effects.coulomb_friction", "Coulomb friction of piston and seals"),
    "force_noise": ("sensors.force.noise_std", "load cell noise"),
    "pressure_noise": ("sensors.pressure.noise_std", "pressure transducers' noise"),
    # the hifi load side's own (core/hifi.py; no effect on the paper's model)
    "line_volume": ("hifi.line_volume", "oil volume of each line between valve and cylinder"),
    "null_leakage": ("hifi.null_underlap", "the valve's null leakage (equivalent underlap)"),
    "breakaway_friction": ("hifi.breakaway_friction", "breakaway (Stribeck) friction"),
    "pump_flow": ("hifi.pump_flow", "the supply pump's flow"),
}
FACTOR_RANGE = (0.05, 20.0)  # a factor outside it is a typo, not a rig


@dataclass(frozen=True)
class Setting:
    """An uncertain property of the truth given as a value, not a factor: its nominal is
    zero (the controllers' model has none of it), so no factor could scale it."""

    path: str  # field path in RigParams
    description: str
    low: float
    high: float
    integer: bool  # a whole number of samples
    tabulated: bool = False  # a study's report has a table by its value (a few values)


SETTINGS: dict[str, Setting] = {
    "bulk_modulus_drift": Setting(
        "effects.bulk_modulus_variation", "relative amplitude of beta_e's slow change during a "
        "run (air coming out of solution, oil temperature)", 0.0, 0.9, False),
    "command_delay": Setting(
        "effects.command_delay", "the command's computation and transport delay [samples]",
        0, 10, True, tabulated=True),
    "late_start": Setting(
        "effects.command_start", "samples before the controller's first command is in time "
        "(the late start of a realtime run)", 0, 1000, True),
}
UNCERTAIN = (*PARAMETERS, *SETTINGS)  # every name a mismatch or a draw may give


def factor_text(name: str, value: float) -> str:
    """A factor or a setting as a report says it: ``bulk_modulus x0.5``, ``command_delay = 1``."""
    return f"{name} = {value:g}" if name in SETTINGS else f"{name} x{value:g}"


def check_factors(factors: Mapping[str, float], where: str) -> dict[str, float]:
    """Factors by parameter name (values for SETTINGS' names), checked: known names,
    finite, within FACTOR_RANGE (a setting: within its range, whole where it counts
    samples)."""
    out: dict[str, float] = {}
    for name, value in factors.items():
        if name not in UNCERTAIN:
            raise ConfigError(f"{where}: unknown parameter {name!r} (known: {', '.join(UNCERTAIN)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: {name} must be a finite number, got {value!r}")
        setting = SETTINGS.get(name)
        if setting is None and not FACTOR_RANGE[0] <= value <= FACTOR_RANGE[1]:
            raise ConfigError(f"{where}: {name} factor {value} outside {FACTOR_RANGE[0]}-{FACTOR_RANGE[1]}")
        if setting is not None and not setting.low <= value <= setting.high:
            raise ConfigError(f"{where}: {name} {value} outside {setting.low:g}-{setting.high:g}")
        if setting is not None and setting.integer and value != int(value):
            raise ConfigError(f"{where}: {name} must be a whole number of samples, got {value!r}")
        out[name] = float(value)
    return out


def scaled(rig: RigParams, factors: Mapping[str, float]) -> RigParams:
    """``rig`` with each named parameter multiplied by its factor, and each setting set to
    its value (the rig validates the result: a factor that takes a parameter out of its
    range is a ConfigError)."""
    out = rig
    for name, factor in factors.items():
        setting = SETTINGS.get(name)
        if setting is None:
            out = _replace(out, PARAMETERS[name][0].split("."), factor, None)
        else:
            out = _replace(out, setting.path.split("."), None,
                           int(factor) if setting.integer else float(factor))
    return out


def _replace(obj: Any, path: list[str], factor: float | None, value: float | None) -> Any:
    """``obj`` with the field at ``path`` multiplied by ``factor``, or set to ``value``."""
    if len(path) == 1:
        new = getattr(obj, path[0]) * factor if factor is not None else value
        return dataclasses.replace(obj, **{path[0]: new})
    return dataclasses.replace(obj, **{path[0]: _replace(getattr(obj, path[0]), path[1:],
                                                         factor, value)})


def values(rig: RigParams) -> dict[str, float]:
    """The uncertain parameters' values of a rig (SI, settings as given), for reports and
    bags."""
    out = {}
    paths = [(n, p) for n, (p, _) in PARAMETERS.items()] + [(n, s.path) for n, s in SETTINGS.items()]
    for name, path in paths:
        obj: Any = rig
        for part in path.split("."):
            obj = getattr(obj, part)
        out[name] = float(obj)
    return out


@dataclass(frozen=True)
class Mismatch:
    """A named case: the plant's truth scaled by ``factors``, for ``reason``."""

    name: str
    reason: str
    factors: tuple[tuple[str, float], ...]

    def __post_init__(self) -> None:
        check_factors(dict(self.factors), f"mismatch {self.name}")
        if not self.reason.strip():
            raise ConfigError(f"mismatch {self.name}: give its physical reason")

    def apply(self, rig: RigParams) -> RigParams:
        return scaled(rig, dict(self.factors))

    def describe(self) -> str:
        parts = ", ".join(factor_text(n, f) for n, f in self.factors)
        return f"{self.name} ({parts}: {self.reason})"


NOMINAL = Mismatch("nominal", "the plant is the controller's model", ())


def load_mismatches(path: Path | None = None) -> dict[str, Mismatch]:
    """The named cases of ``config/mismatch.yaml`` (or ``path``), ``nominal`` first."""
    path = path or config_dir() / "mismatch.yaml"
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of named cases")
    out = {NOMINAL.name: NOMINAL}
    for name, case in data.items():
        if not isinstance(case, dict) or not isinstance(case.get("factors"), dict):
            raise ConfigError(f"{path}: {name}: expected reason and factors")
        out[str(name)] = Mismatch(str(name), str(case.get("reason", "")),
                                  tuple(check_factors(case["factors"], f"{path}: {name}").items()))
    return out


def mismatch(name: str, path: Path | None = None) -> Mismatch:
    cases = load_mismatches(path)
    if name not in cases:
        raise ConfigError(f"mismatch must be one of {', '.join(cases)}, got {name!r}")
    return cases[name]


@dataclass(frozen=True)
class Rigs:
    """A run's two rigs: the plant's ``truth`` and the controller's ``model``."""

    truth: RigParams
    model: RigParams
    mismatch: Mismatch = NOMINAL
    plant_config: str = ""  # the YAML files they come from ("": config/rig.yaml)
    model_config: str = ""

    def describe(self) -> dict[str, Any]:
        """What a report or a bag records of them."""
        return {"plant_model": self.truth.plant_model,
                "mismatch": self.mismatch.name, "mismatch_factors": dict(self.mismatch.factors),
                "mismatch_reason": self.mismatch.reason, "plant_config": self.plant_config,
                "model_config": self.model_config, "plant_truth": values(self.truth),
                "controller_model": values(self.model)}


def design_model(preset: str, model_config: str | None = None) -> RigParams:
    """The controllers' design model: ``model_config``'s rig (default config/rig.yaml) with
    ``preset``, at its nominal values: never the plant's config nor a mismatch. The one
    builder of it for ``sim``, ``robustness``, ``tune``, ``reproduce``, ``resim`` and the
    controller node, so that a law is the same law offline and through the graph."""
    from .params import load_rig

    return load_rig(preset, Path(model_config) if model_config else None)


def load_rigs(preset: str, plant_config: str | None = None, model_config: str | None = None,
              mismatch_name: str = "nominal", plant_model: str | None = None) -> Rigs:
    """The plant's truth (``plant_config``'s rig scaled by the named mismatch, of
    ``plant_model`` if given, else of the one its YAML says) and the controller's model
    (:func:`design_model`), both with ``preset``."""
    from .params import load_rig

    case = mismatch(mismatch_name)
    base = load_rig(preset, Path(plant_config) if plant_config else None)
    if plant_model is not None:
        base = base.with_plant_model(plant_model)
    return Rigs(case.apply(base), design_model(preset, model_config), case, plant_config or "",
                model_config or "")
