"""The options of a launch and its result."""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..core.disturbance import DisturbanceProfileParams
from ..core.errors import EhflsError
from ..core.faults import Fault, faults_from
from ..core.mismatch import Rigs, load_rigs
from ..core.params import PRESETS
from ..core.reference import ReferenceParams
from ..core.scenarios import names as scenario_names
from ..core.schema import load_yaml_text, yaml_error_line
from ..interface import CLOCK_MODES, DEFAULT_LAYOUT, DEFAULT_NAMESPACE, STORAGES


class LaunchError(EhflsError):
    """The graph could not be started, run or stopped as asked."""


@dataclass
class LaunchOptions:
    scenario: str = "random"
    algorithm: str = "nafbc"
    duration: float = 5.0
    clock: str = "lockstep"
    preset: str = "rig"
    seed: int = 0
    namespace: str = DEFAULT_NAMESPACE
    processes: str = DEFAULT_LAYOUT  # interface.LAYOUTS (launch/topology.py)
    params_file: str | None = None
    bag: str | None = None
    storage: str = "mcap"
    out_dir: str | None = None
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    quiet: bool = False
    rt_priority: int | None = None  # SCHED_FIFO of the rig's processes; None: the default
    controller: str = "builtin"  # "external": no controller node; one by docs/interface.md
    faults_file: str | None = None  # YAML list of faults for the plant (core/faults.py)
    view: bool = False  # serve the topics to Foxglove during the run (nodes/view.py)
    view_port: int = 8765
    # "rig": the rig's processes only (plant, disturbance actuator, controller, reference);
    # "host": the host PC's only (monitor, recorder, view), ending with the plant; "all": both
    part: str = "all"
    # the plant's truth apart from the controller's model (core/mismatch.py)
    plant_config: str | None = None  # rig YAML of the plant (and the disturbance cylinder)
    model_config: str | None = None  # rig YAML of the controller's nominal model
    mismatch: str = "nominal"  # a named case of config/mismatch.yaml, on the plant's truth
    plant_model: str | None = None  # paper or hifi (core/hifi.py); None: the plant config's
    # the force reference and the disturbance cylinder's profile instead of the experiment's
    # (config/experiment.yaml) and the scenario's: the frequency response's stepped sines
    reference: ReferenceParams | None = None
    profile: DisturbanceProfileParams | None = None


@dataclass
class LaunchResult:
    summary: dict[str, Any]
    out_dir: Path
    returncodes: dict[str, int]
    wall_time: float
    stats: dict[str, Any]
    cpu: dict[str, float] = field(default_factory=dict)  # cores used per process, whole run
    failed: dict[str, int] = field(default_factory=dict)  # processes that died on their own
    failure_log: str = ""
    forced: list[str] = field(default_factory=list)  # processes that ignored SIGINT for 10 s
    start_time: float = 0.0  # realtime: wall time of sample 0 (s since epoch); lockstep 0
    clock_offset_ns: int = 0  # the graph's clock is CLOCK_MONOTONIC + this (EHFLS_CLOCK_OFFSET_NS)
    # realtime: cores per process in the steady state (2 s after sample 0 to 1 s before the
    # end: no imports, no discovery); empty for lockstep and runs of 4 s or less
    cpu_steady: dict[str, float] = field(default_factory=dict)
    memory_peak_mb: dict[str, float] = field(default_factory=dict)  # peak resident set per process

    @property
    def overload(self) -> dict[str, Any] | None:
        """The plant's overload report (protocol/overload.py) in realtime; None in lockstep."""
        plant = self.stats.get("plant_sim") or {}
        report = plant.get("overload")
        return report if isinstance(report, dict) else None

    @property
    def recording_error(self) -> str:
        """Why the recorder stopped recording during the run ('' if it did not)."""
        return str((self.stats.get("bag_recorder") or {}).get("storage_error") or "")

    @property
    def overloaded(self) -> bool:
        return bool(self.overload and self.overload.get("overloaded"))

    def on_graph_clock(self, monotonic_ns: int) -> int:
        """A ``time.monotonic_ns()`` reading on the graph's clock, that of the stamps."""
        return monotonic_ns + self.clock_offset_ns




def normalized(o: LaunchOptions) -> LaunchOptions:
    """A copy with the duration a float (the nodes declare it a double) and the namespace
    absolute; the caller's options are not changed."""
    ns = o.namespace if o.namespace.startswith("/") else "/" + o.namespace
    return dataclasses.replace(o, duration=float(o.duration), namespace=ns,
                               extra={k: dict(v) for k, v in o.extra.items()})


# a ROS namespace: absolute, tokens of letters, digits and underscores not starting with a
# digit, no empty token (design.ros2.org, "Topic and Service name mapping to DDS")
_NAMESPACE = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$|^/$")
CONTROLLER_KINDS = ("builtin", "external")
PARTS = ("all", "rig", "host")


def check(o: LaunchOptions, layouts: tuple[str, ...]) -> None:
    """Every option of a normalized launch checked before a process starts: a LaunchError
    naming the first bad one, in one line."""
    if o.clock not in CLOCK_MODES:
        raise LaunchError(f"--clock must be lockstep or realtime, got {o.clock!r}")
    if o.processes not in layouts:
        raise LaunchError(f"--processes must be one of {', '.join(layouts)}, got {o.processes!r}")
    if o.rt_priority is not None and not 0 <= o.rt_priority <= 99:
        raise LaunchError(f"--rt-priority must be 0 (off) to 99, got {o.rt_priority}")
    if o.controller not in CONTROLLER_KINDS:
        raise LaunchError(f"--controller must be builtin or external, got {o.controller!r}")
    if o.part not in PARTS:
        raise LaunchError(f"--part must be one of {', '.join(PARTS)}, got {o.part!r}")
    if o.part == "rig" and o.view:
        raise LaunchError("--view: the view runs on the host PC's part (--part host or all)")
    if not _NAMESPACE.match(o.namespace) or o.namespace == "/":
        raise LaunchError(f"--namespace {o.namespace!r} is not a ROS namespace (tokens of "
                          "letters, digits and _, not starting with a digit, separated by "
                          "single /)")
    if not (math.isfinite(o.duration) and 0.0 < o.duration <= 1e6):
        raise LaunchError(f"--duration must be a number of seconds in (0, 1e6], got "
                          f"{o.duration!r}")
    try:  # the base scenarios and the named ones (config/scenarios.yaml, config/holdout.yaml)
        scenarios = scenario_names()
    except EhflsError as exc:
        raise LaunchError(f"--scenario: {exc}") from None
    if o.scenario not in scenarios:
        raise LaunchError(f"--scenario must be one of {', '.join(scenarios)}, got {o.scenario!r}")
    if o.preset not in PRESETS:
        raise LaunchError(f"--preset must be one of {', '.join(PRESETS)}, got {o.preset!r}")
    if not 0 <= o.seed <= 2**31 - 1:
        raise LaunchError(f"--seed must be 0 to 2147483647, got {o.seed}")
    if o.storage not in STORAGES:
        raise LaunchError(f"--storage must be one of {', '.join(STORAGES)}, got {o.storage!r}")
    if o.params_file:
        p = Path(o.params_file)
        if not p.is_file() or not os.access(p, os.R_OK):
            raise LaunchError(f"--params-file {p}: no such readable file")
    if o.faults_file:
        read_faults(o.faults_file)
    rigs(o)
    if o.view and not 1 <= o.view_port <= 65535:
        raise LaunchError(f"--view-port must be 1 to 65535, got {o.view_port}")
    if o.out_dir:
        _writable_dir(Path(o.out_dir), f"--out {o.out_dir}")
    if o.bag and o.part != "rig":  # the rig's part only counts the recorder of the other host
        bag = Path(o.bag)
        if bag.exists():
            raise LaunchError(f"--bag {bag}: already exists (a bag is never overwritten)")
        _writable_dir(bag.parent, f"--bag {bag}")


def _writable_dir(d: Path, what: str) -> None:
    """``d`` exists as a writable directory or can be made as one (``what``: the option)."""
    existing = d
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise LaunchError(f"{what}: {existing} is not a directory")
    try:  # as root, os.access says yes to what the filesystem refuses (/proc, read-only)
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise LaunchError(f"{what}: {existing} is not writable ({exc.strerror})") from None


def rigs(o: LaunchOptions) -> Rigs:
    """The plant's truth and the controller's model of a launch; a LaunchError naming the bad
    option."""
    for flag, path in (("--plant-config", o.plant_config), ("--model-config", o.model_config)):
        if path and not Path(path).is_file():
            raise LaunchError(f"{flag} {path}: no such file")
    try:
        return load_rigs(o.preset, o.plant_config, o.model_config, o.mismatch, o.plant_model)
    except EhflsError as exc:
        raise LaunchError(f"--plant-model/--mismatch/--plant-config/--model-config: {exc}") from None


def read_faults(path: str) -> tuple[Fault, ...]:
    """The faults of a ``--faults`` YAML file; a LaunchError naming the file and the entry."""
    p = Path(path)
    try:
        data = load_yaml_text(p.read_text())
        return faults_from(data, f"--faults {p}")
    except OSError as exc:
        raise LaunchError(f"--faults {p}: cannot be read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        n = yaml_error_line(exc)
        line = f" at line {n}" if n is not None else ""
        raise LaunchError(f"--faults {p}: not valid YAML{line}") from None
    except EhflsError as exc:
        raise LaunchError(str(exc)) from None
