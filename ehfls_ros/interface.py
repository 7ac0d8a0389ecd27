"""The rig's interface contract: topics, message types, fields and units, QoS, names.

Every node, the launcher, the bag reader, the tools and the tests take the interface from
here; ``docs/architecture.md``'s topic table is generated from :data:`TOPICS` and tested
against it. No ROS imports: QoS is described as data (:class:`QosSpec`) and turned into
rclpy profiles by ``ros/qos.py``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

# the experiment's other names are the core's: the scenarios (core/scenarios.py), the
# presets and plant models (core/params.py), the paper's four laws (core/paper.py); the
# force control laws are plugins: core.laws.names() lists the installed ones

DEFAULT_NAMESPACE = "/ehfls"
CLOCK_MODES = ("realtime", "lockstep")
STORAGES = ("mcap", "sqlite3")  # rosbag2 storage plugins the recorder writes
# how a launch places the nodes in processes (launch/topology.py)
LAYOUTS = ("composed", "single", "grouped", "per-node")
DEFAULT_LAYOUT = "single"
OVERLOAD_ACTIONS = ("continue", "halt")  # realtime: what a stall over the threshold does
# lockstep: /clock goes out every this many samples, not every sample (each /clock costs
# every use_sim_time node a reception); the sources run this much further ahead
CLOCK_EVERY = 10

# the environment a launcher gives every process: the graph clock's offset from
# CLOCK_MONOTONIC (ns), so that every process stamps on one clock (ros/clock.py)
CLOCK_OFFSET_ENV = "EHFLS_CLOCK_OFFSET_NS"

# joint and frame names
LOAD_JOINT = "load_cylinder"
DISTURBANCE_JOINT = "disturbance_cylinder"  # what the disturbance side's sensors give
DISTURBANCE_TRUE_JOINT = "disturbance_cylinder_true"  # the emulator's ground truth (plant only)
FORCE_FRAME = "load_cell"
CHAMBER_A_FRAME, CHAMBER_B_FRAME = "chamber_a", "chamber_b"  # the chamber transducers' frames

# the nodes, and which of them are the host PC's (normal scheduling, host_progress)
PLANT, DISTURBANCE, REFERENCE, CONTROLLER, MONITOR, RECORDER = (
    "plant_sim", "disturbance_actuator", "reference_generator", "controller", "metrics",
    "bag_recorder")
VIEWER = "view"  # host-side too, at normal priority, but no host_progress: it paces nothing
NODES = (PLANT, DISTURBANCE, REFERENCE, CONTROLLER, MONITOR, RECORDER, VIEWER)
HOST_NODES = (MONITOR, RECORDER)


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data. ``depth`` in messages (KEEP_LAST)."""

    reliability: str  # "reliable" | "best_effort"
    durability: str  # "volatile" | "transient_local"
    depth: int
    history: str = "keep_last"

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"QosSpec.reliability: {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"QosSpec.durability: {self.durability!r}")
        if self.history not in ("keep_last", "keep_all") or self.depth < 1:
            raise ValueError(f"QosSpec: history {self.history!r}, depth {self.depth}")


# Per-sample signals: RELIABLE so that a recorder and the lockstep handshake lose nothing;
# KEEP_LAST 200 absorbs a 200 ms stall of a subscriber at 1 kHz. The writers' history is
# also what they keep for a reader that died: it stays small (decision record 004).
SIGNAL_QOS = QosSpec("reliable", "volatile", 200)
# The host's readers (recorder, monitor): the same contract with a 2 s queue, on the
# reader's side (filled by the middleware's threads while Python is busy), so a starved
# host loses nothing; the writers' depth is unchanged.
RECORDER_QOS = QosSpec("reliable", "volatile", 2000)
# The lockstep clock: a late joiner needs no history.
CLOCK_QOS = QosSpec("reliable", "volatile", 50)
# Low-rate status (metrics, faults): the last values are kept for late joiners.
STATUS_QOS = QosSpec("reliable", "transient_local", 10)
# Host progress (lockstep pacing, end of a run). The type has no key, so a reader holds every
# host's messages in one history: the depth must exceed the number of hosts, or one host's
# value overwrites another's before it is taken (protocol/hosts.py; test_protocol.py).
PROGRESS_QOS = QosSpec("reliable", "transient_local", 10)


@dataclass(frozen=True)
class Field:
    """One field of a topic's message: where it is, what it means, its SI unit."""

    path: str
    meaning: str
    unit: str = ""


@dataclass(frozen=True)
class Topic:
    """A topic of the rig, relative to its namespace (``/clock`` is absolute)."""

    name: str
    msgtype: str  # rosbag2 form: pkg/msg/Type
    publisher: str  # the node that publishes it (for the low-rate topics: those that do)
    subscribers: tuple[str, ...]
    qos: QosSpec
    fields: tuple[Field, ...]
    per_sample: bool = True  # one message per sample, stamped with the sample's instant
    lockstep_only: bool = False
    always: bool = True  # False: only where the plant has the transducer (CHAMBER_TOPICS)


DIAGNOSTICS_TOPIC = "/diagnostics"  # ROS's diagnostics, beside status and metrics
STAMP = Field("header.stamp", "the instant of the sample (graph clock)", "s, ns")

TOPICS: tuple[Topic, ...] = (
    Topic("force", "geometry_msgs/msg/WrenchStamped", PLANT, (CONTROLLER, MONITOR, RECORDER),
          SIGNAL_QOS, (STAMP, Field("header.frame_id", f"'{FORCE_FRAME}'"),
                       Field("wrench.force.x", "load cell force F", "N"))),
    Topic("displacement", "sensor_msgs/msg/JointState", PLANT, (CONTROLLER, RECORDER),
          SIGNAL_QOS, (STAMP, Field("name[0]", f"'{LOAD_JOINT}'"),
                       Field("position[0]", "load piston position x_L (LVDT)", "m"),
                       Field("velocity[0]", "load piston velocity", "m/s"))),
    Topic("pressure", "sensor_msgs/msg/FluidPressure", PLANT, (CONTROLLER, RECORDER),
          SIGNAL_QOS, (STAMP, Field("fluid_pressure", "load pressure P_L = P_1 - P_2", "Pa"))),
    Topic("pressure_a", "sensor_msgs/msg/FluidPressure", PLANT, (CONTROLLER, RECORDER),
          SIGNAL_QOS, (STAMP, Field("header.frame_id", f"'{CHAMBER_A_FRAME}'"),
                       Field("fluid_pressure", "chamber A's pressure P_A (only a plant with "
                             "the two chamber transducers, plant_model hifi, publishes it)",
                             "Pa")), always=False),
    Topic("pressure_b", "sensor_msgs/msg/FluidPressure", PLANT, (CONTROLLER, RECORDER),
          SIGNAL_QOS, (STAMP, Field("header.frame_id", f"'{CHAMBER_B_FRAME}'"),
                       Field("fluid_pressure", "chamber B's pressure P_B (likewise)", "Pa")),
          always=False),
    Topic("disturbance/displacement", "sensor_msgs/msg/JointState", DISTURBANCE,
          (PLANT, CONTROLLER, RECORDER), SIGNAL_QOS,
          (STAMP,
           Field(f"[{DISTURBANCE_JOINT}] position, velocity",
                 "disturbance cylinder, as its sensors give it", "m, m/s"),
           Field(f"[{DISTURBANCE_JOINT}] effort", "its acceleration (accelerometer)", "m/s^2"),
           Field(f"[{DISTURBANCE_TRUE_JOINT}] position, velocity, effort",
                 "ground truth for the plant's coupling; controllers must not use it",
                 "m, m/s, m/s^2"))),
    Topic("reference", "geometry_msgs/msg/WrenchStamped", REFERENCE,
          (CONTROLLER, PLANT, MONITOR, RECORDER), SIGNAL_QOS,
          (STAMP, Field("wrench.force.x", "reference force r", "N"),
           Field("wrench.torque.x, .y, .z", "r's 1st, 2nd, 3rd time derivatives",
                 "N/s, N/s^2, N/s^3"))),
    Topic("valve_command", "geometry_msgs/msg/Vector3Stamped", CONTROLLER,
          (PLANT, MONITOR, RECORDER), SIGNAL_QOS,
          (Field("header.stamp", "the stamp of the sensor sample it answers", "s, ns"),
           Field("header.frame_id", "the law (or controller) that computed it"),
           Field("vector.x", "servo-valve command u", "V"),
           Field("vector.y", "1: a safe output (0 V), not the law's; else 0"))),
    Topic("metrics", "diagnostic_msgs/msg/DiagnosticArray", MONITOR, (RECORDER,), STATUS_QOS,
          (Field("status[0].values", "running RMSE and peak error, samples, lost samples, "
                 "latency", "N, s"),), per_sample=False),
    Topic("status", "diagnostic_msgs/msg/DiagnosticArray", f"{PLANT}, {CONTROLLER}", (CONTROLLER, REFERENCE,
          DISTURBANCE, RECORDER), STATUS_QOS,
          (Field("status[].values", "interlocks (plant) and controller state; the plant's "
                 "experiment_finished and sample_0_stamp_ns"),), per_sample=False),
    Topic("host_progress", "sensor_msgs/msg/TimeReference", f"{MONITOR}, {RECORDER}", (PLANT, DISTURBANCE,
          REFERENCE), PROGRESS_QOS,
          (Field("source", "the host node"),
           Field("time_ref", "stamp of the newest sample it has taken (-1: none yet)", "s, ns"),
           Field("header.stamp", "stamp of the newest command it has taken", "s, ns")),
          per_sample=False),
    Topic(DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", f"{PLANT}, {CONTROLLER}, {MONITOR}",
          (), STATUS_QOS,
          (Field("status[]", "each node's status and metrics as on status and metrics, its "
                 "hardware_id the node's name (diagnostic_aggregator, rqt_robot_monitor)"),),
          per_sample=False),
    Topic("/clock", "rosgraph_msgs/msg/Clock", PLANT, (DISTURBANCE, REFERENCE, CONTROLLER,
          MONITOR), CLOCK_QOS,
          (Field("clock", "lockstep: emulated time t_k, every CLOCK_EVERY samples", "s, ns"),),
          per_sample=False, lockstep_only=True),
)
_BY_NAME = {t.name: t for t in TOPICS}
# the per-sample topics every run has, and those only a plant with chamber transducers has
SIGNAL_TOPICS = tuple(t.name for t in TOPICS if t.per_sample and t.always)
CHAMBER_TOPICS = tuple(t.name for t in TOPICS if t.per_sample and not t.always)
PER_SAMPLE_TOPICS = frozenset(SIGNAL_TOPICS + CHAMBER_TOPICS)  # one message a sample
# the topics of an experiment bag and their types (host_progress and /clock are not recorded;
# the chamber pressures where the plant has them: a reader of a topic nobody writes would
# keep the recorder from saying its readers are matched)
RECORDED = ("force", "displacement", "pressure", "disturbance/displacement", "reference",
            "valve_command", "metrics", "status")
TOPIC_TYPES: dict[str, str] = {name: _BY_NAME[name].msgtype for name in RECORDED + CHAMBER_TOPICS}
PUBLISHER = {t.name: t.publisher for t in TOPICS if t.per_sample}
SUBSCRIBERS = {t.name: t.subscribers for t in TOPICS if t.per_sample}
# the plant's own outputs, in the order of its expected_subscribers parameter
PLANT_OUTPUTS = ("force", "displacement", "pressure")
# the sources' outputs whose readers the plant counts, in the order of its
# expected_source_subscribers parameter
SOURCE_OUTPUTS = ("reference", "disturbance/displacement")


def qualify(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """A topic or node name under ``namespace`` (an absolute name stays as it is)."""
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"


def sample_ns(k: int, sample_time: float, origin_ns: int = 0) -> int:
    """The stamp of sample k: exact integer nanoseconds, identical in every node."""
    return origin_ns + k * round(sample_time * 1e9)


def sample_index(stamp_ns: int, sample_time: float, origin_ns: int = 0) -> int:
    """The sample a stamp on the grid belongs to (sample_ns's inverse); its time is
    ``k * sample_time``, as the offline simulator has it (not ns / 1e9, which differs in the
    last bit for some k)."""
    return (stamp_ns - origin_ns) // round(sample_time * 1e9)


# -- the plant's status -------------------------------------------------------------------
# the key of the plant's interlocks status that says its experiment is over ("true"), sent
# with its last sample: the controller then goes quiet instead of alarming at the silence
EXPERIMENT_FINISHED_KEY = "experiment_finished"
# realtime: the stamp (graph-clock ns) of the plant's sample 0, on its status once it has
# chosen it; the sources started by hand take it as theirs
SAMPLE_0_KEY = "sample_0_stamp_ns"
# realtime: "true" once a stall of the plant's ticks has exceeded its overload threshold
# (protocol/overload.py), with the longest stall (s) beside it
OVERLOADED_KEY = "overloaded"
LONGEST_STALL_KEY = "longest_stall_s"


def plant_status(statuses: Iterable[Mapping[str, str]]) -> Mapping[str, str] | None:
    """Of the key-values of each status in a ``status`` message, the plant's interlocks
    (the one that says whether its experiment is over), or None."""
    for values in statuses:
        if EXPERIMENT_FINISHED_KEY in values:
            return values
    return None


def plant_overload(values: Mapping[str, str]) -> dict[str, Any] | None:
    """From the plant's status key-values (realtime): whether it was overloaded and its
    longest stall (s); None where they do not say (lockstep, another node's status)."""
    if OVERLOADED_KEY not in values:
        return None
    try:
        longest = float(values.get(LONGEST_STALL_KEY, "nan"))
    except ValueError:
        longest = float("nan")
    return {"overloaded": values[OVERLOADED_KEY] == "true", "longest_stall_s": longest}


def plant_sample_0_ns(statuses: Iterable[Mapping[str, str]]) -> int | None:
    """The plant's sample-0 stamp from the key-values of a ``status`` message, if it says one."""
    values = plant_status(statuses)
    try:
        return int(values[SAMPLE_0_KEY]) if values and SAMPLE_0_KEY in values else None
    except ValueError:
        return None


def markdown_table() -> str:
    """The topic table of docs/architecture.md, from :data:`TOPICS`."""
    lines = ["| topic | type | publisher | subscribers | QoS | field: meaning [unit] |",
             "|---|---|---|---|---|---|"]
    for t in TOPICS:
        q = t.qos
        qos = f"{q.reliability}, {q.durability}, depth {q.depth}"
        fields = "<br>".join(f"`{f.path}`: {f.meaning}" + (f" [{f.unit}]" if f.unit else "")
                             for f in t.fields)
        lines.append(f"| `{t.name}` | `{t.msgtype}` | {t.publisher} | "
                     f"{', '.join(t.subscribers)} | {qos} | {fields} |")
    return "\n".join(lines)
