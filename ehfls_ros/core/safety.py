"""The rig's interlocks, evaluated every sample on the plant (hardware) side.

- Command watchdog: once armed (the controller online: ARM_AFTER consecutive valid commands
  that kept up, see ``step``), no valid valve command for ``watchdog_samples`` samples sends
  the valve to null (0 V, the G761's safe spool position on lost command) and latches a fault.
- Limit detectors on force, load-cylinder stroke, load pressure and disturbance-cylinder
  stroke, each with lower/upper limits and an action, as on MTS controllers:
  ``indicate`` (report only), ``hold`` (freeze the valve command, latch), ``stop`` (valve to
  null, latch). A latched fault stays until ``reset()``, which is refused while a limit is
  still violated.
- Command source conflict: a second writer on the valve command (``conflict``), with its
  action; a ``hold`` that lasts ``command_conflict_stop_after`` becomes a ``stop``. Reset is
  refused while the conflict lasts.
- Plausibility of the readings, as a rig's controller checks its transducers: a reading of
  force, stroke or pressure that stays bit-identical for ``stuck_samples`` samples (a live
  transducer's noise and the A/D never give that; a stuck or frozen one does:
  ``<channel>_stuck``), and a load-cell force whose sign disagrees with the cylinder's
  force A P_L while both exceed ``sign_min_force`` for ``sign_samples`` samples (inertia and
  friction are far below that here: ``force_pressure_sign``), each with its action.
- Error detectors (``detectors.py``), given the rig's design model: the force loop's
  following error, the load cell against the LVDTs, its noise, the pressure equation's flow
  residual, the disturbance LVDT against its accelerometer; each trip an event with its
  action, as the limits'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, NamedTuple

from librt.vecs import vec
from mypy_extensions import mypyc_attr

from .detectors import DetectorParams, ErrorDetectors, Sensed
from .errors import ConfigError
from .params import RigParams, config_dir
from .records import SampleRecord
from .schema import from_mapping, param, read_yaml, validate_fields

ACTIONS = ("indicate", "hold", "stop")
# The watchdog arms when the controller has delivered this many valid commands in a row while
# keeping up: its first answers are slow and come in bursts behind the clock (imports, first
# use of the middleware, a machine busy starting it), and a rig arms its watchdog once the
# controller is online, not while it boots.
ARM_AFTER: Final = 100
CHANNELS: Final = ("force", "stroke", "pressure", "disturbance_stroke")


@dataclass(frozen=True)
class LimitParams:
    lower: float = param(-1.0, "SI", "lower limit (N, m or Pa by channel)", -1e12, 1e12)
    upper: float = param(1.0, "SI", "upper limit (N, m or Pa by channel)", -1e12, 1e12)
    action: str = param("stop", "", "what a trip does", choices=ACTIONS)

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.lower >= self.upper:
            raise ConfigError(f"LimitParams: lower ({self.lower}) must be below upper ({self.upper})")


@dataclass(frozen=True)
class PlausibilityParams:
    stuck_samples: int = param(50, "samples", "a reading bit-identical this long is a stuck "
                               "transducer (0: not checked)", 0, 100000)
    stuck_action: str = param("indicate", "", "what a stuck reading does", choices=ACTIONS)
    sign_min_force: float = param(2000.0, "N", "the load cell's force and A P_L both above this "
                                  "with opposite signs disagree", 0.0, 1e7)
    sign_samples: int = param(20, "samples", "for this long before it is reported (0: not "
                              "checked)", 0, 100000)
    sign_action: str = param("indicate", "", "what a disagreement does", choices=ACTIONS)

    def __post_init__(self) -> None:
        validate_fields(self)


@dataclass(frozen=True)
class SafetyParams:
    watchdog_samples: int = param(5, "samples", "missed commands before the watchdog trips", 1, 10000)
    force: LimitParams = LimitParams(-18000.0, 18000.0, "stop")
    stroke: LimitParams = LimitParams(-0.045, 0.045, "stop")
    pressure: LimitParams = LimitParams(-8.5e6, 8.5e6, "indicate")
    disturbance_stroke: LimitParams = LimitParams(-0.045, 0.045, "stop")
    command_conflict: str = param("stop", "", "a second writer on valve_command: stop the valve "
                                  "(null), hold the last accepted command, or indicate only",
                                  choices=ACTIONS)
    command_conflict_stop_after: float = param(0.05, "s", "a held conflict that lasts this long "
                                               "stops the valve", 0.0, 3600.0)
    plausibility: PlausibilityParams = PlausibilityParams()
    detectors: DetectorParams = DetectorParams()

    def __post_init__(self) -> None:
        validate_fields(self)


_LOADED: dict[tuple[str, int, int], SafetyParams] = {}


def load_safety(path: Path | None = None) -> SafetyParams:
    """The interlocks' settings from ``path`` (default config/safety.yaml). Read once per
    version of the file: every offline run builds a supervisor, and parsing the YAML took
    most of a 5 s run's set-up (a study's 1000 runs parsed it 1000 times)."""
    path = path or config_dir() / "safety.yaml"
    try:
        st = path.stat()
    except OSError:
        return from_mapping(SafetyParams, read_yaml(path), f"{path}:")  # says what is wrong
    key = (str(path), st.st_mtime_ns, st.st_size)
    found = _LOADED.get(key)
    if found is None:
        found = _LOADED[key] = from_mapping(SafetyParams, read_yaml(path), f"{path}:")
    return found


class Event(NamedTuple):
    """A trip (or a watchdog fault) at a sample: what, the value, the limit and the action."""

    sample: int
    source: str  # "watchdog" or a channel name
    value: float
    limit: float
    action: str


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class Readings(SampleRecord):
    """The channels the limit detectors watch, at one sample (N, m, Pa, m)."""

    _fields = ('force', 'stroke', 'pressure', 'disturbance_stroke')

    def __init__(self, force: float, stroke: float, pressure: float,
                 disturbance_stroke: float) -> None:
        self.force = force
        self.stroke = stroke
        self.pressure = pressure
        self.disturbance_stroke = disturbance_stroke


NO_EVENTS: Final[tuple[Event, ...]] = ()


@dataclass
class SafetySupervisor:
    params: SafetyParams
    latched: Event | None = None
    hold_value: float = 0.0
    missed: int = 0
    armed: bool = False  # armed once the controller has kept up for ARM_AFTER commands
    commands_kept_up: int = 0
    events: list[Event] = field(default_factory=list)
    conflicting: bool = False  # a second writer on the valve command, now
    piston_area: float | None = None  # m^2, for the force-pressure check (None: not checked)
    design: RigParams | None = None  # the rig's design model, for the error detectors (None: none)
    _violating: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        limits = [getattr(self.params, name) for name in CHANNELS]
        # what step() reads each sample, as plain attributes (compiled: C fields and lists,
        # where the parameter dataclasses' are Python lookups)
        self._lower = vec[float]([lim.lower for lim in limits])  # unboxed: read each sample
        self._upper = vec[float]([lim.upper for lim in limits])
        self._action: list[str] = [lim.action for lim in limits]
        self._watchdog = self.params.watchdog_samples
        pp = self.params.plausibility
        self._stuck_samples, self._stuck_action = pp.stuck_samples, pp.stuck_action
        self._sign_samples, self._sign_action = pp.sign_samples, pp.sign_action
        self._sign_min = pp.sign_min_force
        self.detectors = (ErrorDetectors(self.params.detectors, self.design)
                          if self.design is not None else None)
        self._last: Readings | None = None
        self._same = [0, 0, 0]  # force, stroke, pressure: samples equal to the one before
        self._disagree = 0

    def _plausibility(self, k: int, r: Readings, new: list[Event] | None
                      ) -> list[Event] | None:
        """``new`` with the plausibility checks' trips at sample k added, if any (a list is
        made only for a trip, as in :meth:`_limit`)."""
        last = self._last
        self._last = r
        if self._stuck_samples and last is not None:
            new = self._stuck(k, 0, r.force, last.force, new)
            new = self._stuck(k, 1, r.stroke, last.stroke, new)
            new = self._stuck(k, 2, r.pressure, last.pressure, new)
        if self._sign_samples and self.piston_area is not None:
            cyl = self.piston_area * r.pressure
            m = self._sign_min
            if (r.force > m and cyl < -m) or (r.force < -m and cyl > m):
                self._disagree += 1
                if self._disagree == self._sign_samples:
                    new = (new or []) + [Event(k, "force_pressure_sign", r.force, cyl,
                                               self._sign_action)]
            else:
                self._disagree = 0
        return new

    def _stuck(self, k: int, i: int, value: float, last: float, new: list[Event] | None
               ) -> list[Event] | None:
        """Channel ``i`` of CHANNELS at ``value``, ``last`` the sample before: ``new`` with
        its trip added, if it trips."""
        if value == last:
            self._same[i] += 1
            if self._same[i] + 1 == self._stuck_samples:
                return (new or []) + [Event(k, f"{CHANNELS[i]}_stuck", value,
                                            float(self._stuck_samples), self._stuck_action)]
        else:
            self._same[i] = 0
        return new

    def step(self, k: int, command: float | None, applied_before: float,
             readings: Readings | None, silent: float | None = None,
             lag: float | None = None, sensed: Sensed | None = None
             ) -> tuple[float, tuple[Event, ...]]:
        """The valve voltage to apply for sample k, and the new events (:meth:`step_value`
        with the command as an optional value)."""
        return self.step_value(k, 0.0 if command is None else command, command is not None,
                               applied_before, readings, silent, lag, sensed)

    def step_value(self, k: int, command: float, arrived: bool, applied_before: float,
                   readings: Readings | None, silent: float | None = None,
                   lag: float | None = None, sensed: Sensed | None = None
                   ) -> tuple[float, tuple[Event, ...]]:
        """The valve voltage to apply for sample k, and the new events; the command a float
        and whether it came (compiled: a ``float | None`` is a Python float made a sample).

        ``command`` is the valid command answering sample k (``arrived`` false when none
        arrived in time), ``applied_before`` what the valve had until now, ``readings`` the
        channels (None before the first sample). In realtime the watchdog works in wall
        time: ``silent`` is how many sample periods have passed since the controller's last
        new command arrived, not counting time the plant itself stood still; when given it
        replaces the count of missed samples, so a controller working through a backlog (new
        commands arriving, for older samples) is alive and does not trip it. ``lag``: how
        many periods the oldest unanswered sample has waited. Before the watchdog is armed,
        a command counts towards arming only while the controller keeps up (``lag`` within
        the watchdog window); one that lags behind starts the count again. ``sensed``: what
        the rig's controller reads at sample k, for the error detectors (None: they are not
        stepped).
        """
        new: list[Event] | None = None
        if not arrived:
            if self.armed:
                self.missed += 1
        else:
            self.missed = 0
            if not self.armed:
                keeping_up = lag is None or lag < self._watchdog
                self.commands_kept_up = self.commands_kept_up + 1 if keeping_up else 0
                self.armed = self.commands_kept_up >= ARM_AFTER
        if silent is not None and self.armed:
            self.missed = int(silent)
        if self.missed >= self._watchdog and self.latched is None:
            new = [Event(k, "watchdog", float(self.missed), float(self._watchdog), "stop")]
        if readings is not None:
            new = self._limit(k, 0, readings.force, new)
            new = self._limit(k, 1, readings.stroke, new)
            new = self._limit(k, 2, readings.pressure, new)
            new = self._limit(k, 3, readings.disturbance_stroke, new)
            new = self._plausibility(k, readings, new)
        if sensed is not None and self.detectors is not None:
            trips = self.detectors.step(sensed, applied_before)
            if trips:
                new = (new or []) + [Event(k, t.source, t.value, t.limit, t.action)
                                     for t in trips]
        if new is None:
            if self.latched is not None:
                return (self.hold_value if self.latched.action == "hold" else 0.0), NO_EVENTS
            return (command if arrived else applied_before), NO_EVENTS
        for ev in new:
            if ev.action in ("hold", "stop") and self.latched is None:
                self.latched = ev
                self.hold_value = applied_before
        self.events.extend(new)
        if self.latched is not None:
            return (self.hold_value if self.latched.action == "hold" else 0.0), tuple(new)
        return (command if arrived else applied_before), tuple(new)

    def _limit(self, k: int, i: int, v: float, new: list[Event] | None) -> list[Event] | None:
        """Channel ``i`` of CHANNELS reading ``v``: ``new`` with its trip added, if it trips."""
        lower, upper = self._lower[i], self._upper[i]
        if v < lower or v > upper or v != v:
            name = CHANNELS[i]
            if name not in self._violating:
                self._violating.add(name)
                bound = lower if v < lower else upper
                return (new or []) + [Event(k, name, v, bound, self._action[i])]
        elif len(self._violating):  # (a set's truth is a Python call; its len is not)
            self._violating.discard(CHANNELS[i])
        return new

    def conflict(self, k: int, writers: int, lasted: float, applied_before: float
                 ) -> tuple[Event, ...]:
        """A command source conflict at sample k: ``writers`` heard on the valve command,
        the conflict ``lasted`` s so far; ``applied_before``: the valve's voltage (the last
        accepted command of the controller with control). The new events: the conflict's
        start (once per conflict), and a held conflict turning into a stop."""
        if not self.conflicting:
            self.conflicting = True
            action = self.params.command_conflict
            ev = Event(k, "command_conflict", float(writers), 1.0, action)
            if action in ("hold", "stop") and self.latched is None:
                self.latched = ev
                self.hold_value = applied_before
            self.events.append(ev)
            return (ev,)
        latched = self.latched
        if (latched is not None and latched.source == "command_conflict"
                and latched.action == "hold"
                and lasted >= self.params.command_conflict_stop_after):
            ev = Event(k, "command_conflict", lasted, self.params.command_conflict_stop_after,
                       "stop")
            self.latched = ev
            self.events.append(ev)
            return (ev,)
        return NO_EVENTS

    def conflict_over(self) -> None:
        """One writer remains (the latched fault stays until reset)."""
        self.conflicting = False

    def reset(self) -> tuple[bool, str]:
        if self.conflicting:
            return False, "cannot reset: a second writer is still on the valve command"
        if self.latched is None:
            return True, "no fault latched"
        still = sorted(n for n in self._violating
                       if getattr(self.params, n).action in ("hold", "stop"))
        if still:
            return False, f"cannot reset: {', '.join(still)} still outside its limits"
        was = self.latched
        self.latched = None
        self.missed = 0
        # re-arm only once the controller is online again (a restarted one answers slowly)
        self.armed = False
        self.commands_kept_up = 0
        return True, f"reset {was.source} fault (tripped at sample {was.sample})"
