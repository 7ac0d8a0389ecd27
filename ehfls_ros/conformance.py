"""``ehfls check-controller``: the rig, reference, monitor and recorder against whatever
controller runs in the namespace, and every violation of docs/interface.md it showed."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bag import read_signals
from .core.config import load_rig
from .interface import DEFAULT_NAMESPACE
from .launch import LaunchOptions, launch

# lockstep: how long the plant waits for a missing command before it goes on without the
# controller (the default, 2 s, would make a check of a controller that skips samples slow)
CHECK_COMMAND_TIMEOUT = 0.25  # s

KINDS = {
    "wrong_stamp": "commands whose stamp is no sample's",
    "unanswered": "samples without a command",
    "duplicate": "commands beyond the first for a sample",
    "late": "answers later than one period (realtime)",
    "future": "commands stamped after the plant's newest sample (realtime)",
    "nonfinite": "non-finite commands (NaN, inf)",
    "out_of_range": "commands beyond the valve's +-{umax:g} V",
}


@dataclass
class Violation:
    kind: str
    count: int
    example: str = ""

    def line(self, umax: float) -> str:
        what = KINDS[self.kind].format(umax=umax)
        return f"{self.kind}: {self.count} {what}" + (f" (first: {self.example})"
                                                       if self.example else "")


@dataclass
class CheckReport:
    clock: str
    samples: int
    commands: int
    controllers: dict[str, int]
    violations: list[Violation] = field(default_factory=list)
    bag: Path | None = None
    umax: float = 10.0

    @property
    def ok(self) -> bool:
        return not self.violations


def _t(ns: int) -> str:
    return f"t = {ns / 1e9:.3f} s"


def analyse(bag: Path, plant_stats: dict[str, Any], clock: str, umax: float) -> CheckReport:
    """The violations a recorded run shows (its bag and the plant's statistics)."""
    sig = read_signals(bag)
    samples = sig.stamps.get("force", np.zeros(0, dtype=np.int64))
    commands = sig.stamps.get("valve_command", np.zeros(0, dtype=np.int64))
    u = sig.values.get("valve_command", {}).get("value", np.zeros(0))
    report = CheckReport(clock, int(samples.size), int(commands.size), dict(sig.controllers),
                         bag=bag, umax=umax)
    out = report.violations
    known = np.isin(commands, samples)
    if (~known).any():
        out.append(Violation("wrong_stamp", int((~known).sum()), _t(int(commands[~known][0]))))
    answered = np.isin(samples, commands)
    if (~answered).any():
        out.append(Violation("unanswered", int((~answered).sum()), _t(int(samples[~answered][0]))))
    # the recorder keeps one command per stamp (protocol/writers.py): the others are the
    # plant's count of second answers, and in a bag another recorder wrote, its repeats
    uniq, counts = np.unique(commands, return_counts=True)
    repeats = int((counts - 1).sum()) + int(sig.duplicates.get("valve_command", 0))
    dropped = int(plant_stats.get("duplicate_commands", 0))
    if repeats or dropped:
        first = (_t(int(uniq[counts > 1][0])) if (counts > 1).any() else
                 "counted by the plant; the bag keeps the first of each")
        out.append(Violation("duplicate", max(repeats, dropped), first))
    if clock == "realtime":
        if plant_stats.get("late_commands", 0):
            out.append(Violation("late", int(plant_stats["late_commands"])))
        if plant_stats.get("future_commands", 0):
            out.append(Violation("future", int(plant_stats["future_commands"])))
    finite = np.isfinite(u)
    if (~finite).any():
        out.append(Violation("nonfinite", int((~finite).sum()), _t(int(commands[~finite][0]))))
    big = finite & (np.abs(np.where(finite, u, 0.0)) > umax)
    if big.any():
        out.append(Violation("out_of_range", int(big.sum()),
                             f"{u[big][0]:+.3g} V at {_t(int(commands[big][0]))}"))
    return report


def check_controller(duration: float = 2.0, clock: str = "lockstep",
                     namespace: str = DEFAULT_NAMESPACE, out_dir: Path | None = None,
                     quiet: bool = True) -> CheckReport:
    out = out_dir or Path(tempfile.mkdtemp(prefix="ehfls-check-"))
    bag = out / "bag"
    res = launch(LaunchOptions(controller="external", clock=clock, duration=duration,
                               namespace=namespace, bag=str(bag), out_dir=str(out / "run"),
                               quiet=quiet,
                               extra={"plant_sim": {"command_timeout": CHECK_COMMAND_TIMEOUT}}))
    umax = load_rig("ideal").valve.max_voltage
    report = analyse(bag, res.stats.get("plant_sim", {}), clock, umax)
    for v in report.violations:
        if v.kind == "unanswered" and report.commands == 0:
            v.example = "no controller answered at all"
    return report
