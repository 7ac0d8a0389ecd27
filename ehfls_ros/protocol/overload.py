"""Overload of a realtime run, without ROS: the plant's stalls against a threshold.

xPC Target treats a task overrun as a CPU overload and halts by default. The emulated
target does the same with a threshold: a period between two of the plant's ticks longer
than ``threshold_s`` is a stall of the rig's time base (the samples it missed are then
integrated and published in a burst, late); the first such stall marks the run
overloaded, and with the action ``halt`` it also ends the run with the valve at null.
A run is marked, never silently averaged: its result line, its evaluation and its bag say
so (docs/safety.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..interface import OVERLOAD_ACTIONS


@dataclass(frozen=True)
class OverloadReport:
    """What a run's overload watch saw (results as data)."""

    threshold_s: float
    action: str
    longest_stall_s: float
    stalls_over: int  # periods longer than the threshold
    first_sample: int  # the sample at which the first of them ended; -1: none
    halted: bool

    @property
    def overloaded(self) -> bool:
        return self.stalls_over > 0

    def as_dict(self) -> dict[str, Any]:
        return {"overloaded": self.overloaded, "threshold_s": self.threshold_s,
                "action": self.action, "longest_stall_s": self.longest_stall_s,
                "stalls_over": self.stalls_over, "first_sample": self.first_sample,
                "halted": self.halted}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OverloadReport:
        return cls(float(d["threshold_s"]), str(d["action"]), float(d["longest_stall_s"]),
                   int(d["stalls_over"]), int(d["first_sample"]), bool(d["halted"]))

    def describe(self) -> str:
        """One phrase for a result line ('' when not overloaded)."""
        if not self.overloaded:
            return ""
        what = "HALTED by overload" if self.halted else "OVERLOADED"
        return (f"{what}: {self.stalls_over} stalls of the plant's ticks over "
                f"{self.threshold_s * 1e3:.0f} ms, "
                f"the longest {self.longest_stall_s * 1e3:.1f} ms, the first at sample "
                f"{self.first_sample}")


class OverloadWatch:
    """Each period between two ticks goes in with :meth:`period`; it says when to halt."""

    def __init__(self, threshold_s: float, action: str = "continue"):
        if not threshold_s > 0.0:
            raise ValueError(f"overload threshold must be > 0 s, got {threshold_s!r}")
        if action not in OVERLOAD_ACTIONS:
            raise ValueError(f"overload action must be one of {', '.join(OVERLOAD_ACTIONS)}, "
                             f"got {action!r}")
        self.threshold_s = threshold_s
        self.action = action
        self.longest_s = 0.0
        self.stalls_over = 0
        self.first_sample = -1
        self.halted = False

    def period(self, k: int, length_s: float) -> bool:
        """The period of ``length_s`` s that ended at the tick of sample ``k``. True once:
        at the first stall over the threshold when the action is ``halt``."""
        if length_s > self.longest_s:
            self.longest_s = length_s
        if length_s <= self.threshold_s:
            return False
        self.stalls_over += 1
        if self.first_sample < 0:
            self.first_sample = k
        if self.action == "halt" and not self.halted:
            self.halted = True
            return True
        return False

    def report(self) -> OverloadReport:
        return OverloadReport(self.threshold_s, self.action, self.longest_s, self.stalls_over,
                              self.first_sample, self.halted)

    def stall_text(self, k: int, length_s: float, halt: bool) -> str:
        """The log line of the first stall over the threshold (at the tick of sample k)."""
        return (f"realtime: overload, a stall of {length_s * 1e3:.1f} ms (limit "
                f"{self.threshold_s * 1e3:.1f} ms) at sample {k}; " +
                ("halting: valve to null, the run ends" if halt else
                 f"the run goes on, marked overloaded ({self.report().describe()})"))
