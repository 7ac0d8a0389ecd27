"""The plant's ``status`` without ROS: what its interlocks' diagnostic says, and the log line
of an interlock event.

The node takes a :class:`PlantState` (a snapshot of its supervisor, arbiter, overload watch,
end of run and faults) whenever it says its status (twice a second and at every event);
:func:`interlocks_status` makes the level, the message and the key-value pairs a reader
(the controller, the launcher, the monitor, the bag) takes from it (interface.py names the
keys the contract fixes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..core.safety import Event
from ..interface import (
    EXPERIMENT_FINISHED_KEY,
    LONGEST_STALL_KEY,
    OVERLOADED_KEY,
    SAMPLE_0_KEY,
)

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels


@dataclass(frozen=True)
class RealtimeState:
    """A realtime run's clock and overload, said once it has started."""

    sample_0_ns: int
    overloaded: bool
    longest_stall_s: float
    halted: bool


@dataclass(frozen=True)
class PlantState:
    sample: int
    latched: Event | None  # the latched fault (commands are ignored while it holds)
    trips: int  # the interlocks' events so far
    missed_commands: int
    command_source: str  # the writer that has control of the valve ("" none yet)
    conflicting: bool  # a second writer on the valve: a command source conflict
    writers: Sequence[str]
    over: bool  # the last sample is out
    faults_active: Sequence[str]  # the injected faults active now, described
    realtime: RealtimeState | None = None
    event: Event | None = None  # the event this status is said for
    fault_change: str = ""  # the change of the active faults this status is said for


@dataclass(frozen=True)
class Status:
    level: int
    message: str
    values: dict[str, str]


def interlocks_status(s: PlantState) -> Status:
    latched, ev, rt = s.latched, s.event, s.realtime
    if latched is not None:
        level, message = ERROR, f"{latched.source} fault latched: valve {latched.action}"
    elif ev is not None:
        level, message = WARN, f"{ev.source} limit indicated"
    elif rt is not None and rt.halted:
        level, message = ERROR, "halted: overload"
    elif s.over:
        level, message = OK, "experiment finished"
    else:
        level, message = OK, "ok"
    values = {"latched": latched.source if latched else "", "trips": str(s.trips),
              "missed_commands": str(s.missed_commands), "sample": str(s.sample),
              "command_source": s.command_source,
              "command_conflict": _flag(s.conflicting),
              "command_writers": ";".join(s.writers),
              # read by the controller: no sample after this is late, the run is over
              EXPERIMENT_FINISHED_KEY: _flag(s.over)}
    if rt is not None:
        values[SAMPLE_0_KEY] = str(rt.sample_0_ns)
        values[OVERLOADED_KEY] = _flag(rt.overloaded)
        values[LONGEST_STALL_KEY] = f"{rt.longest_stall_s:.6f}"
        values["overload_halted"] = _flag(rt.halted)
    values["faults_active"] = "; ".join(s.faults_active)
    if s.fault_change:
        values["fault_change"] = s.fault_change
    if ev is not None:
        values.update({"event": ev.source, "event_sample": str(ev.sample),
                       "event_value": f"{ev.value:.9g}", "event_limit": f"{ev.limit:.9g}",
                       "event_action": ev.action})
    return Status(level, message, values)


def event_text(ev: Event, t: float) -> str:
    """The log line of an interlock event at time ``t`` (s)."""
    return (f"{ev.source} trip at sample {ev.sample} (t = {t:.3f} s): value {ev.value:.6g}, "
            f"limit {ev.limit:.6g}, action {ev.action}")


def _flag(b: bool) -> str:
    return "true" if b else "false"


def run_events_text(events: Sequence[Event]) -> str:
    """One line of what stopped, held or flagged a run from the plant's interlock events
    ('' when none): the event that latched (the first hold or stop; the metrics are then the
    stopped or held rig's) and every other source's first event."""
    parts = []
    latched = next((e for e in events if e.action in ("hold", "stop")), None)
    if latched is not None:
        what = "STOPPED" if latched.action == "stop" else "HELD"
        parts.append(f"{what}: the {latched.source} interlock latched at sample "
                     f"{latched.sample} (the metrics are the {what.lower()} rig's)")
    first: dict[str, int] = {}
    for e in events:
        first.setdefault(e.source, e.sample)
    others = [f"{src} at sample {k}" for src, k in first.items()
              if latched is None or src != latched.source]
    if others:
        parts.append("events: " + ", ".join(others))
    return "; ".join(parts)
