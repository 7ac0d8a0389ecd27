"""Every node's operating parameters as schema dataclasses (no ROS imports).

One declaration gives the node its ROS parameters with descriptors (``ros/params.py``
declares a whole dataclass with one call and returns it, validated), the launcher its
params file (it builds these dataclasses, not dictionaries of names), and the docs their
tables (``python -m ehfls_ros.parameters`` writes docs/parameters.md; a test keeps it
current). A field with ``settable=True`` may change while the node runs; the others are
read-only once it runs. The laws' gains and the signals' parameters are schema
dataclasses of the core (``core/controllers.py``, ``core/reference.py``,
``core/disturbance.py``), declared under their own prefixes.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass, field
from typing import Any

from .core.disturbance import PROFILES
from .core.errors import ConfigError
from .core.faults import DISTURBANCE_TARGETS, PLANT_TARGETS, Fault, faults_from
from .core.mismatch import check_factors
from .core.params import PLANT_MODELS, PRESETS
from .core.schema import ParamSpec, validate_fields
from .interface import (
    CLOCK_MODES,
    CONTROLLER,
    DISTURBANCE,
    MONITOR,
    OVERLOAD_ACTIONS,
    PLANT,
    RECORDED,
    RECORDER,
    REFERENCE,
    STORAGES,
    VIEWER,
)


def op(default: Any, unit: str, description: str, low: float | None = None,
       high: float | None = None, choices: tuple[str, ...] | None = None,
       settable: bool = False) -> Any:
    """An operating parameter: a schema field (``core.schema.param``) that is read-only
    once the node runs unless ``settable``."""
    spec = ParamSpec(unit, description, low, high, choices)
    return field(default=default, metadata={"spec": spec, "settable": settable})


def settable(cls: type, name: str) -> bool:
    return bool(next(f for f in dataclasses.fields(cls) if f.name == name).metadata.get("settable"))


FAULTS = ("injected faults: a JSON list of {target, kind, value, start [s], duration [s]} "
          "(docs/safety.md, fault injection); start < 0: at once; `ehfls fault` sets it")
PEER_TIMEOUT = "how long to wait for peers at start-up before going on without them"
STATS_FILE = "JSON file for statistics at shutdown (empty: none)"
END_WITH_PLANT = ("end the node once the plant says its experiment is over and it has taken "
                  "a sample (a host PC apart from the rig: `ehfls launch --part host`)")
SUBSCRIBERS = ("subscribers of the output to wait for before the first sample is sent "
               "(middleware readers, one per subscribing process, plus subscribers in "
               "this process)")


@dataclass(frozen=True)
class PlantParams:
    clock_mode: str = op("realtime", "", "realtime: wall-clock 1 kHz; lockstep: this node is "
                         "the clock master", choices=CLOCK_MODES)
    preset: str = op("rig", "", "ideal: the paper's model; rig: with the real rig's effects",
                     choices=PRESETS)
    plant_model: str = op("", "", "the load side's truth: paper or hifi (core/hifi.py); "
                          "empty: the one rig_config says (config/rig.yaml: paper)",
                          choices=("", *PLANT_MODELS))
    seed: int = op(0, "", "seed of the sensor noise and parameter drift", 0, 2**31 - 1)
    duration: float = op(0.0, "s", "emulated time to run; 0 runs until stopped", 0.0, 1e7)
    rig_config: str = op("", "", "rig YAML file (empty: config/rig.yaml)")
    safety_config: str = op("", "", "interlock YAML file (empty: config/safety.yaml)")
    design_config: str = op("", "", "rig YAML file of the rig's design model, the error "
                            "detectors' (empty: config/rig.yaml; never the truth's mismatch)")
    start_time: float = op(0.0, "s since epoch", "realtime: wall time of sample 0, 0 = when "
                           "peers are up", 0.0, 1e11)
    expected_subscribers: tuple[int, ...] = op(
        (1, 1, 1), "", "subscribers of force, displacement, pressure to wait for before "
        "sample 0 (middleware readers, one per subscribing process, plus subscribers in this "
        "process)")
    expected_source_subscribers: tuple[int, ...] = op(
        (1, 1), "", "middleware readers of reference and disturbance/displacement (one per "
        "subscribing process other than the publisher's) to wait for before sample 0")
    peer_timeout: float = op(20.0, "s", PEER_TIMEOUT, 0.1, 3600.0)
    command_timeout: float = op(2.0, "s", "lockstep: wall time before a missing command is "
                                "reported and the controller taken as lost; both modes: the "
                                "longest wait for the hosts", 0.01, 3600.0, settable=True)
    stats_file: str = op("", "", STATS_FILE)
    expected_hosts: int = op(0, "", "host nodes (monitor, recorder) whose host_progress paces "
                             "the plant (lockstep) and must have the last sample before the "
                             "plant's process ends (both modes; hosts heard from on "
                             "host_progress must have it too, such as one started by hand); "
                             "0: none", 0, 100)
    command_source: str = op("", "", "the node (/namespace/name) whose valve_command has "
                             "control of the valve; empty: the first writer seen")
    host_window: float = op(0.15, "s", "lockstep: how far the plant may run ahead of the "
                            "slowest host; below the writers' 200-sample history, so that "
                            "nothing is lost even when a host's middleware threads are "
                            "starved too", 0.03, 1.9)
    overload_stall: float = op(0.010, "s", "realtime: a period between two of the plant's "
                               "ticks longer than this is an overload of the rig's time base; "
                               "the run is marked overloaded", 0.002, 10.0)
    overload_action: str = op("continue", "", "realtime, at the first overload: continue "
                              "(the run is marked) or halt (valve to null, the run ends with "
                              "the reason, as xPC Target does)", choices=OVERLOAD_ACTIONS)
    faults: str = op("[]", "", FAULTS + " (targets force, displacement, pressure, valve, "
                     "cylinder)", settable=True)
    mismatch: str = op("{}", "", "the plant's truth apart from the controller's model: a JSON "
                       "object of factors on rig_config's parameters (bulk_modulus, "
                       "sensor_stiffness, flow_gain, leakage, mass, damping, volume; "
                       "config/mismatch.yaml names cases)")

    def __post_init__(self) -> None:
        validate_fields(self)
        parse_faults(self.faults, PLANT_TARGETS)
        parse_mismatch(self.mismatch)


def parse_mismatch(text: str) -> dict[str, float]:
    """The ``mismatch`` parameter's JSON as factors by parameter; a ConfigError naming what
    is wrong."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"mismatch: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"mismatch: expected a JSON object of factors, got {text!r}")
    return check_factors(data, "mismatch")


def parse_faults(text: str, targets: tuple[str, ...] | None = None) -> tuple[Fault, ...]:
    """The ``faults`` parameter's JSON as faults of ``targets``; a ConfigError naming what is
    wrong."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"faults: not JSON ({exc})") from None
    return faults_from(data, targets=targets)


@dataclass(frozen=True)
class SourceParams:
    """What both open-loop sources (disturbance actuator, reference generator) take."""

    clock_mode: str = op("realtime", "", "realtime: own 1 kHz timer; lockstep: follow /clock",
                         choices=CLOCK_MODES)
    start_time: float = op(0.0, "s since epoch", "realtime: wall time of sample 0; 0 (started "
                           "by hand): the plant's sample 0, which its status says", 0.0, 1e11)
    duration: float = op(0.0, "s", "emulated time to run; 0 runs until stopped", 0.0, 1e7)
    stats_file: str = op("", "", STATS_FILE)
    expected_subscribers: int = op(1, "", SUBSCRIBERS, 0, 1000)
    expected_hosts: int = op(0, "", "lockstep: host nodes (monitor, recorder) whose readers "
                             "must have matched before the first sample is sent "
                             "(host_progress)", 0, 100)
    peer_timeout: float = op(20.0, "s", PEER_TIMEOUT, 0.1, 3600.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class DisturbanceParams(SourceParams):
    preset: str = op("rig", "", "ideal or rig (sensor effects of the disturbance side)",
                     choices=PRESETS)
    seed: int = op(0, "", "seed of the profile and the sensor noise", 0, 2**31 - 1)
    rig_config: str = op("", "", "rig YAML file (empty: config/rig.yaml)")
    experiment_config: str = op("", "", "experiment YAML (empty: config/experiment.yaml)")
    scenario: str = op("random", "", "disturbance position profile: a scenario's, or the "
                       "frequency response's sine or stepped_sine (set by profile.*)",
                       choices=PROFILES)
    faults: str = op("[]", "", FAULTS + " (target disturbance: its position sensor)",
                     settable=True)

    def __post_init__(self) -> None:
        validate_fields(self)
        parse_faults(self.faults, DISTURBANCE_TARGETS)


@dataclass(frozen=True)
class ReferenceParams(SourceParams):
    seed: int = op(0, "", "seed of the random reference", 0, 2**31 - 1)
    experiment_config: str = op("", "", "experiment YAML (empty: config/experiment.yaml)")


@dataclass(frozen=True)
class ControllerParams:
    algorithm: str = op("nafbc", "", "force control law: one of the installed laws (`ehfls "
                        "controllers`)", settable=True)
    clock_mode: str = op("realtime", "", "realtime or lockstep input pairing",
                         choices=CLOCK_MODES)
    controllers_config: str = op("", "", "gains YAML (empty: config/controllers.yaml)")
    rig_config: str = op("", "", "rig YAML for the nominal model (empty: config/rig.yaml)")
    preset: str = op("rig", "", "the design model's preset (ideal or rig), as the plant's: "
                     "the model is the nominal rig with it (core/mismatch.design_model)",
                     choices=PRESETS)
    chamber_pressures: bool = op(False, "", "the plant publishes the chamber pressures "
                                 "(pressure_a, pressure_b: plant_model hifi): wait for them "
                                 "and give them to the law")
    stats_file: str = op("", "", STATS_FILE)
    expected_subscribers: int = op(1, "", "subscribers of valve_command to wait for before "
                                   "the first command is sent (middleware readers, one per "
                                   "subscribing process, plus subscribers in this process)",
                                   0, 1000)
    stale_timeout: float = op(0.02, "s", "no complete sensor sample for this long "
                              "(realtime): publish the safe command", 1e-3, 10.0,
                              settable=True)
    peer_timeout: float = op(20.0, "s", PEER_TIMEOUT, 0.1, 3600.0)
    exclusive_check: float = op(1.0, "s", "at start-up, look this long for another writer of "
                                "valve_command in the namespace, and do not start if there is "
                                "one (a second controller on one valve); 0: do not look (the "
                                "launcher, which starts the only one)", 0.0, 60.0)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class MetricsParams:
    clock_mode: str = op("realtime", "", "latency is measured in realtime only",
                         choices=CLOCK_MODES)
    experiment_config: str = op("", "", "experiment YAML (empty: config/experiment.yaml)")
    publish_rate: float = op(5.0, "Hz", "rate of the metrics topic", 0.1, 100.0)
    summary_file: str = op("", "", "JSON file for the end-of-run metrics")
    record_file: str = op("", "", ".npz file for the paired signals at shutdown")
    settle_time: float = op(-1.0, "s", "start of the evaluation window; < 0 takes "
                            "experiment.yaml's", -1.0, 1e6)
    end_with_plant: bool = op(False, "", END_WITH_PLANT)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class RecorderParams:
    output: str = op("", "", "the bag directory to create (required)")
    storage: str = op("mcap", "", "rosbag2 storage", choices=STORAGES)
    topics: tuple[str, ...] = op(RECORDED, "", "topics to record, relative to the namespace")
    run_config: str = op("{}", "", "the run's configuration, JSON, kept as custom metadata")
    flush_period: float = op(1.0, "s", "how often the written data is made durable", 0.05, 60.0)
    clock_mode: str = op("realtime", "", "lockstep stamps are sim time", choices=CLOCK_MODES)
    stats_file: str = op("", "", STATS_FILE)
    end_with_plant: bool = op(False, "", END_WITH_PLANT)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class ViewParams:
    host: str = op("127.0.0.1", "", "address the Foxglove WebSocket server listens on "
                   "(0.0.0.0: every interface)")
    port: int = op(8765, "", "its TCP port", 1, 65535)
    decimation: int = op(1, "", "per-sample topics: every n-th message (status and metrics: "
                         "all)", 1, 1000)
    topics: tuple[str, ...] = op(RECORDED, "", "topics to serve, relative to the namespace")

    def __post_init__(self) -> None:
        validate_fields(self)


NODE_PARAMS: dict[str, type] = {
    PLANT: PlantParams, DISTURBANCE: DisturbanceParams, REFERENCE: ReferenceParams,
    CONTROLLER: ControllerParams, MONITOR: MetricsParams, RECORDER: RecorderParams,
    VIEWER: ViewParams,
}


def ros_values(value: Any) -> dict[str, Any]:
    """The fields of a parameters dataclass as ROS parameter values (tuples as lists)."""
    return {f.name: (list(v) if isinstance(v := getattr(value, f.name), tuple) else v)
            for f in dataclasses.fields(value)}


def describe(node: str) -> str:
    """A node's parameters as plain text, for its ``--help``."""
    lines = [f"{node}: an ehfls_ros node. Parameters (--ros-args -p NAME:=VALUE, or "
             "--params-file FILE):"]
    for f in dataclasses.fields(NODE_PARAMS[node]):
        spec: ParamSpec = f.metadata["spec"]
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        unit = f" [{spec.unit}]" if spec.unit else ""
        rng = (f" one of {', '.join(spec.choices)};" if spec.choices else
               f" {spec.low:g} to {spec.high:g};" if spec.low is not None
               and spec.high is not None else "")
        settable_ = ", settable" if f.metadata.get("settable") else ""
        lines.append(f"  {f.name} (default {default!r}{unit}{settable_}):{rng} "
                     f"{spec.description}")
    if node == "controller":
        lines.append("  <law>.<gain>: each installed law's gains (`ehfls controllers`, "
                     "docs/controllers.md)")
    lines.append("docs/parameters.md has them all; the topics are docs/architecture.md's.")
    return "\n".join(lines)


def markdown() -> str:
    """docs/parameters.md: one table per node."""
    out = ["# Node parameters", "",
           "Generated from `ehfls_ros/parameters.py` by `python -m ehfls_ros.parameters > "
           "docs/parameters.md`; a test keeps it current. Read-only parameters are fixed "
           "once the node runs; settable ones may be changed with `ehfls param set`. The "
           "controller's gains are `<algorithm>.<gain>` (docs/controllers.md), the "
           "reference's `reference.*`, the disturbance profile's `profile.*`.", ""]
    for node, cls in NODE_PARAMS.items():
        out += [f"## {node}", "", "| parameter | default | unit | range or choices | "
                "settable | meaning |", "|---|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            spec: ParamSpec = f.metadata["spec"]
            default = f.default
            shown = list(default) if isinstance(default, tuple) else default
            rng = (", ".join(spec.choices) if spec.choices else
                   f"{spec.low:g} to {spec.high:g}" if spec.low is not None
                   and spec.high is not None else "")
            out.append(f"| `{f.name}` | `{shown!r}` | {spec.unit} | {rng} | "
                       f"{'yes' if f.metadata.get('settable') else 'no'} | "
                       f"{spec.description} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write(markdown())
