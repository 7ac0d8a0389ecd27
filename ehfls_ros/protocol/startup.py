"""The plant's start-up, without ROS: what sample 0 still waits for, and when it starts.

The node counts the graph (each outlet's readers, each input's writers, the hosts heard) into
:class:`Need` rows; :func:`missing_peers` says which are short, :class:`StartGate` decides
from them and the time whether sample 0 goes now, waits (saying so every few seconds) or
goes anyway past the peer timeout (an error: the run is then not complete).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

WAITING_SAY_PERIOD = 2.0  # s: how often the plant says what it waits for at start-up


class Need(NamedTuple):
    """One peer sample 0 waits for: ``what`` has ``have`` of ``need``. ``readers``: said as
    "what: have of need readers" (an outlet's subscriptions), else as ``what`` alone (a
    writer, a /clock reader)."""

    what: str
    have: int
    need: int
    readers: bool = True


def missing_peers(needs: Sequence[Need], hosts_expected: int = 0,
                  hosts_heard: int | None = None) -> list[str]:
    """What is short, in the order given; with ``hosts_heard`` (lockstep), the hosts that
    have not yet said their readers matched (it would lose what is sent before they have)."""
    missing = [f"{n.what}: {n.have} of {n.need} readers" if n.readers else n.what
               for n in needs if n.have < n.need]
    if hosts_heard is not None and hosts_heard < hosts_expected:
        missing.append(f"host_progress from {hosts_expected} hosts ({hosts_heard} heard)")
    return missing


class StartStep(NamedTuple):
    """``start``: sample 0 goes now; ``say``: a line for the log ("" none), an error when
    ``error`` (the peers did not come in time)."""

    start: bool
    say: str = ""
    error: bool = False


class StartGate:
    """Sample 0 waits for its peers, at most ``timeout`` s from ``now``."""

    def __init__(self, now: float, timeout: float, say_period: float = WAITING_SAY_PERIOD):
        if not timeout > 0.0:
            raise ValueError(f"peer timeout must be > 0 s, got {timeout}")
        self.deadline = now + timeout
        self.say_period = say_period
        self._said = now
        self.started = False

    def check(self, now: float, missing: Sequence[str]) -> StartStep:
        if self.started:
            return StartStep(False)
        if not missing:
            self.started = True
            return StartStep(True)
        what = "; ".join(missing)
        if now > self.deadline:
            self.started = True
            return StartStep(True, f"peers did not appear in time ({what}); starting anyway",
                             error=True)
        if now - self._said >= self.say_period:
            self._said = now
            return StartStep(False, f"waiting for {what} (sample 0 in at most "
                                    f"{self.deadline - now:.0f} s)")
        return StartStep(False)


def realtime_start(origin_ns: int, now_ns: int) -> tuple[str, bool]:
    """A realtime run's sample 0 at ``origin_ns`` (graph clock) seen at ``now_ns``: the log
    line, and whether it is late (the peers came after it was due)."""
    ahead = (origin_ns - now_ns) / 1e9
    if ahead >= 0:
        return f"realtime: sample 0 in {ahead:.3f} s", False
    return f"realtime: starting {-ahead:.3f} s after sample 0 was due (peers late)", True


def start_wait(origin_ns: int, now_ns: int, dt: float) -> float:
    """How long to wait at ``now_ns`` before the first tick (s): until just before sample 0,
    so that the first tick is sample 0's; 0 when it is due. Taken just before the wait is
    set, after the start's log line and status (rclpy's logger took 19 ms a first line
    here, and a wait taken before it started the ticks that late)."""
    return max(0.0, (origin_ns - now_ns) / 1e9 - 0.9 * dt)
