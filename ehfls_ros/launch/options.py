"""The options of a launch and its result."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import EhflsError
from ..interface import DEFAULT_NAMESPACE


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
    processes: str = "grouped"
    params_file: str | None = None
    bag: str | None = None
    storage: str = "mcap"
    out_dir: str | None = None
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)
    quiet: bool = False
    rt_priority: int | None = None  # SCHED_FIFO of the rig's processes; None: the default
    controller: str = "builtin"  # "external": no controller node; one by docs/interface.md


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

    def on_graph_clock(self, monotonic_ns: int) -> int:
        """A ``time.monotonic_ns()`` reading on the graph's clock, that of the stamps."""
        return monotonic_ns + self.clock_offset_ns




def normalized(o: LaunchOptions) -> LaunchOptions:
    """A copy with the duration a float (the nodes declare it a double) and the namespace
    absolute; the caller's options are not changed."""
    ns = o.namespace if o.namespace.startswith("/") else "/" + o.namespace
    return dataclasses.replace(o, duration=float(o.duration), namespace=ns,
                               extra={k: dict(v) for k, v in o.extra.items()})
