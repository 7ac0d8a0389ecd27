"""Faults a real rig has, as data and as functions of the emulated time (no ROS).

A :class:`Fault` is one injection: what it acts on (a sensor, the servo-valve, the load
cylinder), its kind, a value whose unit the kind says, and when (start and duration in
seconds of the experiment, t = k * dt). A :class:`FaultSet` applies the active ones, sample
by sample, where the hardware would have them:

- **sensors** (force [N], displacement [m], pressure [Pa]: the plant's transducers;
  disturbance [m]: the disturbance cylinder's LVDT, applied by the disturbance actuator) act
  on the reading the A/D delivers, never on the plant's state: ``offset`` (+value), ``gain``
  (x value), ``drift`` (+value per second since the start), ``stuck`` (the reading at the
  start, held), ``dropout`` (no message), ``noise`` (+ Gaussian noise of std value),
  ``saturation`` (clipped to +-value); the displacement's velocity channel follows a gain
  and is 0 while the sensor is stuck;
- **valve** acts on the voltage the D/A holds: ``stuck_spool`` (the voltage at the start,
  held), ``dead_band`` (|u| <= value gives no flow, beyond it u - value), ``flow_loss``
  (the flow gain times 1 - value: the valve's flow is proportional to the spool), and
  ``command_ignored`` (the null, 0 V: the amplifier lost the command);
- **cylinder** ``leak``: the leakage coefficient C_t times value.

Noise is drawn from a generator seeded by the rig's seed and the fault's index, so a
lockstep run with faults is the same run after run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConfigError
from .rig import LoadMeasurement

SENSORS = ("force", "displacement", "pressure", "disturbance")
PLANT_TARGETS = ("force", "displacement", "pressure", "valve", "cylinder")  # plant_sim's
DISTURBANCE_TARGETS = ("disturbance",)  # the disturbance actuator's sensor (its LVDT)
SENSOR_KINDS = ("offset", "gain", "drift", "stuck", "dropout", "noise", "saturation")
VALVE_KINDS = ("stuck_spool", "dead_band", "flow_loss", "command_ignored")
CYLINDER_KINDS = ("leak",)
KINDS: dict[str, tuple[str, ...]] = {**dict.fromkeys(SENSORS, SENSOR_KINDS),
                                     "valve": VALVE_KINDS, "cylinder": CYLINDER_KINDS}
SENSOR_UNITS = {"force": "N", "displacement": "m", "pressure": "Pa", "disturbance": "m"}
NEEDS_VALUE = ("offset", "gain", "drift", "noise", "saturation", "dead_band", "flow_loss", "leak")
# the value each kind needs, and what it means (for docs and the CLI's help); its unit is
# value_unit's
VALUE_MEANING = {
    "offset": "added to the reading", "gain": "factor on the reading",
    "drift": "added per second since the start", "stuck": "unused",
    "dropout": "unused", "noise": "standard deviation",
    "saturation": "the reading clipped to +-value", "stuck_spool": "unused",
    "dead_band": "half-width", "flow_loss": "fraction of the flow gain lost, 0-1",
    "command_ignored": "unused", "leak": "factor on the leakage coefficient C_t",
}


def value_unit(target: str, kind: str) -> str:
    """The SI unit of a fault's value on ``target`` ("1": a factor; "": none needed)."""
    if kind not in NEEDS_VALUE:
        return ""
    if kind in ("offset", "noise", "saturation"):
        return SENSOR_UNITS[target]
    if kind == "drift":
        return SENSOR_UNITS[target] + "/s"
    return "V" if kind == "dead_band" else "1"


def value_meaning(target: str, kind: str) -> str:
    """What a fault's value means on ``target``, with its unit: ``added to the reading [N]``."""
    unit = value_unit(target, kind)
    return f"{VALUE_MEANING[kind]} [{unit}]" if unit else VALUE_MEANING[kind]
AT_ONCE = -1.0  # a start < 0: the moment the fault is injected (FaultSet.replace fills it in)
# The fault table's injections (target, kind, value): one of each kind, the value a rig's
# fault of that kind could have; bench/faults.py puts each 1 s into a 3 s lockstep run for
# 1 s, bench/detectors.py and test_detectors.py offline
FAULT_TABLE: tuple[tuple[str, str, float], ...] = (
    ("force", "offset", 3000.0), ("force", "gain", -1.0), ("force", "drift", 4000.0),
    ("force", "stuck", 0.0), ("force", "dropout", 0.0), ("force", "noise", 500.0),
    ("force", "saturation", 1000.0),
    ("displacement", "offset", 0.005), ("displacement", "stuck", 0.0),
    ("displacement", "dropout", 0.0),
    ("pressure", "gain", -1.0), ("pressure", "stuck", 0.0), ("pressure", "dropout", 0.0),
    ("valve", "stuck_spool", 0.0), ("valve", "dead_band", 1.0), ("valve", "flow_loss", 0.5),
    ("valve", "command_ignored", 0.0), ("cylinder", "leak", 3.0),
    ("disturbance", "offset", 0.005), ("disturbance", "stuck", 0.0),
    ("disturbance", "dropout", 0.0),
)


def change_text(started: Iterable[Fault], ended: Iterable[Fault]) -> str:
    """A fault change as the nodes say it on status (``fault_change``)."""
    return "; ".join([f"started: {f.describe()}" for f in started] +
                     [f"ended: {f.describe()}" for f in ended])


@dataclass(frozen=True)
class Fault:
    target: str
    kind: str
    value: float = 0.0
    start: float = 0.0  # s of the experiment; < 0: at once
    duration: float = math.inf  # s; inf: until cleared

    def __post_init__(self) -> None:
        if self.target not in KINDS:
            raise ConfigError(f"fault target must be one of {', '.join(KINDS)}, got "
                              f"{self.target!r}")
        if self.kind not in KINDS[self.target]:
            raise ConfigError(f"fault kind for {self.target} must be one of "
                              f"{', '.join(KINDS[self.target])}, got {self.kind!r}")
        if not math.isfinite(self.value):
            raise ConfigError(f"fault {self.target} {self.kind}: value must be finite, got "
                              f"{self.value!r}")
        if self.kind == "flow_loss" and not 0.0 <= self.value <= 1.0:
            raise ConfigError(f"fault valve flow_loss: value is the fraction lost, 0 to 1, got "
                              f"{self.value!r}")
        if self.kind in ("saturation", "dead_band", "noise", "leak") and self.value < 0.0:
            raise ConfigError(f"fault {self.target} {self.kind}: value must be >= 0, got "
                              f"{self.value!r}")
        if not (math.isfinite(self.start) and self.duration > 0.0):
            raise ConfigError(f"fault {self.target} {self.kind}: start must be finite and "
                              f"duration > 0, got {self.start!r}, {self.duration!r}")

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration

    def describe(self) -> str:
        unit = value_unit(self.target, self.kind)
        unit = "" if unit == "1" else unit  # a factor: the number alone
        value = f" {self.value:g}{(' ' + unit) if unit else ''}" if self.kind in NEEDS_VALUE else ""
        until = "" if math.isinf(self.duration) else f" for {self.duration:g} s"
        return f"{self.target} {self.kind}{value} from {self.start:g} s{until}"

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"target": self.target, "kind": self.kind, "value": self.value,
                               "start": self.start}
        if not math.isinf(self.duration):
            out["duration"] = self.duration
        return out


def fault_from(data: Mapping[str, Any], where: str = "fault") -> Fault:
    """A Fault from a mapping (YAML, JSON), every key checked; a ConfigError naming it."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping with target and kind, got {data!r}")
    known = ("target", "kind", "value", "start", "duration")
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(known)})")
    for key in ("target", "kind"):
        if not isinstance(data.get(key), str):
            raise ConfigError(f"{where}.{key}: expected a string, got {data.get(key)!r}")
    numbers = {}
    for key, default in (("value", 0.0), ("start", 0.0), ("duration", math.inf)):
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}.{key}: expected a number, got {v!r}")
        numbers[key] = float(v)
    try:
        return Fault(str(data["target"]), str(data["kind"]), **numbers)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def faults_from(items: Any, where: str = "faults",
                targets: tuple[str, ...] | None = None) -> tuple[Fault, ...]:
    """A list of fault mappings (the ``faults`` parameter's JSON, a ``--faults`` YAML file);
    ``targets``: the ones the node that applies them has."""
    if items is None:
        return ()
    if isinstance(items, Mapping) and "faults" in items:
        items = items["faults"]
    if not isinstance(items, list):
        raise ConfigError(f"{where}: expected a list of faults, got {type(items).__name__}")
    faults = tuple(fault_from(f, f"{where}[{i}]") for i, f in enumerate(items))
    for i, f in enumerate(faults):
        if targets is not None and f.target not in targets:
            raise ConfigError(f"{where}[{i}]: target {f.target} is not this node's (its "
                              f"targets: {', '.join(targets)}; disturbance faults go to "
                              "disturbance_actuator, the others to plant_sim)")
    return faults


@dataclass
class FaultSet:
    """The faults of a run, applied sample by sample (``t``: the sample's time, s)."""

    faults: tuple[Fault, ...] = ()
    seed: int = 0
    _held: dict[int, float] = field(default_factory=dict)
    _rngs: dict[int, np.random.Generator] = field(default_factory=dict)
    _at_once: dict[Fault, float] = field(default_factory=dict)
    _active: tuple[Fault, ...] = ()

    def replace(self, faults: Iterable[Fault], now: float = 0.0) -> None:
        """A new list at experiment time ``now``: a fault given at once (start < 0) starts
        at ``now`` the first time it is listed and keeps that start while it stays listed;
        a fault's state (its held reading) is kept while it stays in the list."""
        given = tuple(faults)
        self._at_once = {f: self._at_once.get(f, now) for f in given if f.start < 0}
        new = tuple(dataclasses.replace(f, start=self._at_once[f]) if f.start < 0 else f
                    for f in given)
        kept = {i: self._held[j] for i, f in enumerate(new) for j, g in enumerate(self.faults)
                if f == g and j in self._held}
        self.faults, self._held = new, kept
        self._rngs = {}

    def active(self, t: float) -> list[Fault]:
        return [f for f in self.faults if f.active(t)]

    def changes(self, t: float) -> tuple[list[Fault], list[Fault]] | None:
        """The faults that started and ended since the last call, or None if none did (for
        saying so on status; per sample it compares, it formats nothing)."""
        active = tuple(f for f in self.faults if f.active(t))
        if active == self._active:
            return None
        started = [f for f in active if f not in self._active]
        ended = [f for f in self._active if f not in active]
        self._active = active
        return started, ended

    @property
    def active_now(self) -> tuple[Fault, ...]:
        """The active faults as of the last :meth:`changes`."""
        return self._active

    def _noise(self, i: int) -> float:
        rng = self._rngs.get(i)
        if rng is None:
            rng = self._rngs[i] = np.random.default_rng([self.seed, 500 + i])
        return float(rng.standard_normal())

    def sensor(self, target: str, t: float, value: float) -> float | None:
        """The reading of sensor ``target`` at ``t`` with its active faults; None: dropout."""
        out: float | None = value
        for i, f in enumerate(self.faults):
            if f.target != target:
                continue
            if not f.active(t):
                self._held.pop(i, None)
                continue
            if out is None:
                break
            k = f.kind
            if k == "offset":
                out += f.value
            elif k == "gain":
                out *= f.value
            elif k == "drift":
                out += f.value * (t - f.start)
            elif k == "stuck":
                out = self._held.setdefault(i, out)
            elif k == "dropout":
                out = None
            elif k == "noise":
                out += f.value * self._noise(i)
            elif k == "saturation":
                out = max(-f.value, min(f.value, out))
        return out

    def velocity(self, t: float, v: float, target: str = "displacement") -> float:
        """A position sensor's velocity channel (derived from the position): a gain scales
        it and a stuck sensor gives 0; the other kinds act on the position only."""
        for f in self.faults:
            if f.target == target and f.active(t):
                if f.kind == "gain":
                    v *= f.value
                elif f.kind == "stuck":
                    v = 0.0
        return v

    def valve(self, t: float, u: float) -> float:
        """The voltage on the valve at ``t`` (after the D/A) with the valve's active faults."""
        for i, f in enumerate(self.faults):
            if f.target != "valve":
                continue
            if not f.active(t):
                self._held.pop(i, None)
                continue
            k = f.kind
            if k == "stuck_spool":
                u = self._held.setdefault(i, u)
            elif k == "dead_band":
                u = 0.0 if abs(u) <= f.value else u - math.copysign(f.value, u)
            elif k == "flow_loss":
                u *= 1.0 - f.value
            elif k == "command_ignored":
                u = 0.0
        return u

    def load_readings(self, t: float, m: LoadMeasurement, last: LoadMeasurement
                      ) -> tuple[LoadMeasurement, float | None, float | None, float | None]:
        """The load side's readings at ``t`` as its faulty transducers give them: the
        measurement the interlocks and detectors take (a dropped reading: ``last``'s held),
        and the force, position and pressure to publish (None: dropped, no message). The
        chamber transducers take no injected fault."""
        force = self.sensor("force", t, m.force)
        pos = self.sensor("displacement", t, m.position)
        vel = self.velocity(t, m.velocity)
        pres = self.sensor("pressure", t, m.pressure)
        held = LoadMeasurement(
            last.force if force is None else force, last.position if pos is None else pos,
            last.velocity if pos is None else vel, last.pressure if pres is None else pres,
            m.pressure_a, m.pressure_b)
        return held, force, pos, pres

    def leak_factor(self, t: float) -> float:
        factor = 1.0
        for f in self.faults:
            if f.target == "cylinder" and f.kind == "leak" and f.active(t):
                factor *= f.value
        return factor
