"""Exclusive control of the valve, without ROS: which writer of ``valve_command`` has control.

The plant sees the writers of ``valve_command`` in the ROS graph (each publisher's node) and
the stamp of every command. The controller with control is the first writer seen, or the node
``named`` (the plant's ``command_source`` parameter). A second writer is a conflict:

- in the graph: a second publisher of ``valve_command`` (another controller, a stray
  ``ehfls topic pub``, a bag played into the rig), seen within a check period of its
  discovery, usually before its first command comes;
- in the commands: a second command for a sample already answered (a controller answers each
  sample once), which shows a second writer even before the graph does.

A controller that swaps its law is the same writer (its name in ``frame_id`` changes, its
node does not). The commands do not say which writer sent them (rclpy's EventsExecutor
passes no message info to a callback), so during a conflict the plant cannot tell them
apart; its action (``command_conflict`` in config/safety.yaml) holds the valve. The conflict
ends when one writer has been left for ``quiet_after``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

from ..core.safety import Event, SafetySupervisor

RECENT = 256  # stamps answered, remembered to see a second answer to one sample
UNKNOWN = "?"  # a writer whose node the graph does not name yet (discovery under way)


class CommandArbiter:
    """Feed it the writers in the graph (node names) and each command's stamp, with the
    time (monotonic s); it says when a conflict starts and ends."""

    def __init__(self, named: str = "", quiet_after: float = 0.2):
        self.named = named
        self.quiet_after = quiet_after
        self.owner: str | None = None  # the node of the controller with control
        self.writers: tuple[str, ...] = ()
        self.conflict_since: float | None = None
        self.conflicts = 0
        self.duplicates = 0  # second answers to one sample
        self.others: dict[str, float] = {}  # writers seen besides the owner: when last seen
        self._stamps: deque[int] = deque(maxlen=RECENT)
        self._stamp_set: set[int] = set()
        self._single_since: float | None = None

    def graph(self, writers: Sequence[str], now: float) -> bool:
        """The writers now in the graph; True when a conflict starts with this."""
        self.writers = tuple(writers)
        if self.owner in (None, UNKNOWN) or (self.owner not in writers and len(writers) == 1
                                             and self.conflict_since is None):
            # control goes to the named node, else the first writer (or the one writer left
            # after the controller with control went away: a restarted one)
            candidates = [w for w in writers if not self.named or w == self.named]
            self.owner = candidates[0] if candidates else self.owner
        for w in writers:
            if w not in (self.owner, UNKNOWN):
                self.others[w] = now
        if len(writers) > 1 or (self.named and writers and self.named not in writers):
            self._single_since = None
            return self._start(now)
        if self._single_since is None:
            self._single_since = now
        return False

    def command(self, stamp_ns: int, now: float) -> bool:
        """A command's stamp; True when it starts a conflict (a second answer to a sample)."""
        if stamp_ns in self._stamp_set:
            self.duplicates += 1
            self._single_since = None
            return self._start(now)
        if len(self._stamps) == RECENT:
            self._stamp_set.discard(self._stamps[0])
        self._stamps.append(stamp_ns)
        self._stamp_set.add(stamp_ns)
        return False

    def _start(self, now: float) -> bool:
        if self.conflict_since is not None:
            return False
        self.conflict_since = now
        self.conflicts += 1
        return True

    def conflict_lasted(self, now: float) -> float:
        return 0.0 if self.conflict_since is None else now - self.conflict_since

    def one_writer_left(self, now: float) -> bool:
        """During a conflict: has one writer (at most) been left for ``quiet_after``, with no
        second answer to a sample? Ends the conflict if so."""
        if self.conflict_since is None:
            return True
        if self._single_since is not None and now - self._single_since >= self.quiet_after:
            self.conflict_since = None
            return True
        return False


class ConflictNews(NamedTuple):
    """What a conflict's start, escalation or end brings: a line for the log ("" none; an
    error when ``error``), the interlocks' new events, and ``over`` (one writer left)."""

    say: str
    error: bool = False
    events: tuple[Event, ...] = ()
    over: bool = False


class ValveControl:
    """The arbiter's verdicts carried to the interlocks (core/safety.py): a conflict that
    starts trips ``command_conflict``, one that lasts escalates, and one that is over lets
    ``reset`` clear the latched fault."""

    def __init__(self, arbiter: CommandArbiter, safety: SafetySupervisor):
        self.arbiter = arbiter
        self.safety = safety

    def command(self, stamp_ns: int, frame_id: str, now: float, k: int, held: float
                ) -> ConflictNews | None:
        """A command's stamp (``frame_id``: the law that sent it) at the plant's sample k
        with the valve at ``held`` V."""
        if self.arbiter.command(stamp_ns, now):
            return self._started(f"a second command for sample {stamp_ns} ({frame_id!r})",
                                 k, held)
        return None

    def watch(self, writers: Sequence[str] | None, now: float, k: int, held: float
              ) -> ConflictNews | None:
        """The writers now in the graph (None: not looked at); a conflict's course."""
        a = self.arbiter
        conflict = a.conflict_since is not None
        if writers is not None and a.graph(writers, now):
            return self._started(f"{len(writers)} writers in the graph", k, held)
        if not conflict:
            return None
        if a.one_writer_left(now):
            self.safety.conflict_over()
            return ConflictNews(f"command source conflict over: one writer left "
                                f"({', '.join(a.writers) or 'none'}); `ehfls rig reset` "
                                "clears the fault", over=True)
        events = self.safety.conflict(k, len(a.writers), a.conflict_lasted(now), held)
        return ConflictNews("", events=events) if events else None

    def _started(self, why: str, k: int, held: float) -> ConflictNews:
        a = self.arbiter
        return ConflictNews(
            f"command source conflict: a second writer on valve_command ({why}; writers "
            f"{', '.join(a.writers) or 'none seen yet'}); {a.owner or 'none'} has control",
            True, self.safety.conflict(k, max(len(a.writers), 2), 0.0, held))
