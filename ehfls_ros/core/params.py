"""Physical and experiment parameters as self-validating frozen dataclasses (SI units).

The values live in ``config/*.yaml``; this module only declares the schema. Presets:
``ideal`` is exactly the paper's model (every rig effect off), ``rig`` switches on what the
real rig has and the controllers do not know (see docs/model.md for each effect's source).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .schema import from_mapping, param, read_yaml, validate_fields

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
PRESETS = ("ideal", "rig")
# the load side's truth: the paper's eqs. (1)-(7), or the higher-fidelity rig (core/hifi.py)
PLANT_MODELS = ("paper", "hifi")


def config_dir() -> Path:
    """The package's config directory (source tree, or the ament share directory)."""
    if CONFIG_DIR.is_dir():
        return CONFIG_DIR
    import sys

    installed = Path(sys.prefix) / "share" / "ehfls_ros" / "config"  # pip install into a venv
    if installed.is_dir():
        return installed
    try:  # installed in a ROS workspace
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("ehfls_ros")) / "config"
    except Exception as exc:
        raise ConfigError(f"cannot find the ehfls_ros config directory ({exc})") from None


@dataclass(frozen=True)
class CylinderParams:
    bulk_modulus: float = param(1e9, "Pa", "effective oil bulk modulus beta_e", 1e7, 1e10)
    total_volume: float = param(3.8e-4, "m^3", "total chamber volume V_t", 1e-6, 1e-1)
    piston_area: float = param(1.88e-3, "m^2", "effective piston area A_p", 1e-5, 1.0)
    moving_mass: float = param(530.0, "kg", "moving mass m (platform and specimen)", 1e-2, 1e5)
    viscous_damping: float = param(7000.0, "N s/m", "viscous damping B", 0.0, 1e7)
    leakage_coefficient: float = param(
        6.9e-13, "m^3/(s Pa)", "total leakage coefficient C_t", 0.0, 1e-9
    )
    supply_pressure: float = param(9e6, "Pa", "supply pressure P_s", 1e5, 1e8)
    half_stroke: float = param(0.05, "m", "half of the piston stroke (end stops)", 1e-3, 2.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class ValveParams:
    max_voltage: float = param(10.0, "V", "saturated valve input u_max", 0.1, 100.0)
    rated_flow: float = param(6.3333e-4, "m^3/s", "rated flow Q_r (38 L/min)", 1e-7, 1.0)
    rated_pressure_drop: float = param(
        7e6, "Pa", "total valve pressure drop Delta P_r at rated flow (G761: 70 bar)", 1e5, 1e8
    )
    spool_natural_frequency: float = param(
        100.0, "Hz", "natural frequency of the second-order spool model", 1.0, 2000.0
    )
    spool_damping_ratio: float = param(0.7, "1", "damping ratio of the spool model", 0.05, 5.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class ChannelParams:
    """One A/D channel: a symmetric range, a converter resolution and white sensor noise."""

    full_scale: float = param(1.0, "SI", "range is [-full_scale, +full_scale]", 1e-12, 1e12)
    bits: int = param(16, "bit", "A/D resolution over the full range", 1, 32)
    noise_std: float = param(0.0, "SI", "standard deviation of the sensor noise", 0.0, 1e12)

    def __post_init__(self) -> None:
        validate_fields(self)

    @property
    def lsb(self) -> float:
        return 2.0 * self.full_scale / float(1 << self.bits)


@dataclass(frozen=True)
class SensorParams:
    force: ChannelParams = ChannelParams()
    position: ChannelParams = ChannelParams()
    pressure: ChannelParams = ChannelParams()
    disturbance_position: ChannelParams = ChannelParams()
    disturbance_acceleration: ChannelParams = ChannelParams()
    velocity_filter_cutoff: float = param(
        150.0, "Hz", "cutoff of the filtered differentiator that gives velocity from an LVDT",
        1.0, 499.0,
    )
    dac_bits: int = param(12, "bit", "D/A resolution over [-u_max, u_max]", 1, 32)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class EffectParams:
    """What the rig has and the controllers do not know; each effect can be switched off."""

    spool_dynamics: bool = True
    adc_quantization: bool = True
    sensor_noise: bool = True
    dac_quantization: bool = True
    friction: bool = True
    coulomb_friction: float = param(150.0, "N", "Coulomb (seal) friction force", 0.0, 1e5)
    coulomb_velocity_scale: float = param(
        1e-3, "m/s", "velocity over which the Coulomb force changes sign (tanh)", 1e-6, 1.0
    )
    extra_viscous_damping: float = param(
        0.0, "N s/m", "viscous seal friction on top of B", 0.0, 1e7
    )
    time_varying_parameters: bool = True
    damping_variation: float = param(0.3, "1", "relative amplitude of the B variation", 0.0, 0.9)
    damping_period: float = param(30.0, "s", "period of the B variation", 0.1, 1e6)
    leakage_variation: float = param(0.5, "1", "relative amplitude of the C_t variation", 0.0, 0.9)
    leakage_period: float = param(45.0, "s", "period of the C_t variation", 0.1, 1e6)
    bulk_modulus_variation: float = param(
        0.0, "1", "relative amplitude of a slow change of beta_e during a run (air coming out "
        "of solution, oil temperature)", 0.0, 0.9)
    bulk_modulus_period: float = param(60.0, "s", "period of the beta_e change", 0.1, 1e6)
    command_delay: int = param(
        0, "samples", "computation and transport delay of the command: the D/A applies the "
        "command answering sample k at sample k + command_delay", 0, 10)
    command_start: int = param(
        0, "samples", "the answers to the samples before this one never arrive (the late start "
        "of a realtime run): the first command that does answers this sample, and reaches "
        "the D/A command_delay samples later", 0, 1000)
    joint_clearance: bool = True
    clearance: float = param(
        20e-6, "m", "total clearance (dead band) of the spherical joints", 0.0, 1e-3
    )

    def __post_init__(self) -> None:
        validate_fields(self)

    def all_off(self) -> EffectParams:
        """Every effect off (the ``ideal`` preset): the flags, and the command's delay and
        late start (beta_e's drift is off with time_varying_parameters)."""
        flags = {f.name: False for f in dataclasses.fields(self) if f.type in (bool, "bool")}
        return dataclasses.replace(self, **flags, command_delay=0, command_start=0)


@dataclass(frozen=True)
class IntegrationParams:
    sample_time: float = param(1e-3, "s", "controller and A/D sample time", 1e-5, 0.1)
    substeps: int = param(2, "1", "RK4 steps per sample", 1, 1000)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class DisturbanceServoParams:
    position_gain: float = param(
        2000.0, "V/m", "proportional gain of the disturbance cylinder's position loop", 0.0, 1e7
    )
    pressure_feedback: float = param(
        3.5e-7, "V/Pa", "load-pressure feedback that damps the hydraulic mode", 0.0, 1e-3
    )
    velocity_feedforward: bool = True

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class HifiParams:
    """What the higher-fidelity plant (core/hifi.py, ``plant_model: hifi``) adds to the
    paper's model; sources and reasons in docs/model.md. Each element has a switch or a
    value that removes it, so that its limit is the paper's model (test_hifi.py)."""

    stroke_dependent_volumes: bool = True  # V_A = V_t/2 + V_line + A x, V_B = V_t/2 + V_line - A x
    line_volume: float = param(4.0e-5, "m^3", "oil volume of one line between valve and "
                               "cylinder port (each side)", 0.0, 1e-2)
    external_leakage_fraction: float = param(
        0.1, "1", "share of C_t that leaks out of the chambers past the rod seals (C_ex = "
        "2 f C_t; the rest crosses the piston, C_in = (1 - f) C_t)", 0.0, 1.0)
    null_underlap: float = param(
        0.0046, "1", "equivalent underlap of each metering edge, a fraction of u_max, that "
        "gives the valve's null leakage", 0.0, 0.05)
    spool_travel: float = param(1.1, "1", "spool travel limit, a multiple of u_max", 1.0, 2.0)
    spool_rate: float = param(2500.0, "V/s", "spool rate limit (full travel in u_max / rate)",
                              1.0, 1e6)
    hysteresis: float = param(0.005, "1", "play of the spool's response to the command "
                              "(threshold and hysteresis), a fraction of u_max", 0.0, 0.1)
    return_pressure: float = param(3.0e5, "Pa", "tank line back pressure P_r", 0.0, 5e6)
    supply_dynamics: bool = True  # a pump and an accumulator: P_s sags under high flow
    pump_flow: float = param(5.0e-4, "m^3/s", "fixed-displacement pump flow (30 L/min)",
                             1e-6, 1.0)
    relief_override: float = param(5.0e5, "Pa", "how far P_s falls below its setting when "
                                   "the valve draws the whole pump flow (relief valve slope)",
                                   1e3, 1e7)
    accumulator_volume: float = param(1.0e-3, "m^3", "accumulator size (gas at precharge)",
                                      1e-6, 1.0)
    accumulator_precharge: float = param(6.0e6, "Pa", "accumulator gas precharge", 1e5, 1e8)
    polytropic_index: float = param(1.4, "1", "of the accumulator gas (1.4: fast, adiabatic)",
                                    1.0, 1.67)
    breakaway_friction: float = param(300.0, "N", "static (breakaway) friction of piston and "
                                      "seals, above the Coulomb level (Stribeck)", 0.0, 1e5)
    stribeck_velocity: float = param(5e-3, "m/s", "velocity over which breakaway friction "
                                     "falls to the Coulomb level", 1e-6, 1.0)
    seal_viscous_friction: float = param(1000.0, "N s/m", "viscous friction of the seals, on "
                                         "top of B", 0.0, 1e7)
    substeps: int = param(2, "1", "RK4 steps per sample of the hifi load side", 1, 1000)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class RigParams:
    """The whole emulated rig, load side and disturbance side."""

    preset: str = param("rig", "", "ideal (the paper's model) or rig", choices=PRESETS)
    plant_model: str = param("paper", "", "the load side's truth: paper (eqs. (1)-(7)) or hifi "
                             "(two chambers, valve edges, supply, friction: core/hifi.py)",
                             choices=PLANT_MODELS)
    hifi: HifiParams = HifiParams()
    load_cylinder: CylinderParams = CylinderParams()
    sensor_stiffness: float = param(1.9e7, "N/m", "force sensor stiffness k_f", 1e3, 1e11)
    valve: ValveParams = ValveParams()
    sensors: SensorParams = SensorParams()
    effects: EffectParams = EffectParams()
    integration: IntegrationParams = IntegrationParams()
    disturbance_cylinder: CylinderParams = CylinderParams()
    disturbance_valve: ValveParams = ValveParams()
    disturbance_servo: DisturbanceServoParams = DisturbanceServoParams()

    def __post_init__(self) -> None:
        validate_fields(self)

    def with_plant_model(self, plant_model: str) -> RigParams:
        if plant_model not in PLANT_MODELS:
            raise ConfigError(f"plant model must be one of {', '.join(PLANT_MODELS)}, got "
                              f"{plant_model!r}")
        return dataclasses.replace(self, plant_model=plant_model)

    def with_preset(self, preset: str) -> RigParams:
        if preset not in PRESETS:
            raise ConfigError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
        effects = self.effects.all_off() if preset == "ideal" else self.effects
        return dataclasses.replace(self, preset=preset, effects=effects)


def load_rig(preset: str = "rig", path: Path | None = None) -> RigParams:
    """Load ``config/rig.yaml`` (or ``path``) and apply the preset."""
    path = path or config_dir() / "rig.yaml"
    data: dict[str, Any] = read_yaml(path)
    data.setdefault("preset", "rig")
    rig = from_mapping(RigParams, data, f"{path}:")
    return rig.with_preset(preset)
