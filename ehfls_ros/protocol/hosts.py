"""The hosts' progress as the rig sees it: who has taken which sample and command.

A host node (monitor, recorder) says on ``host_progress`` the stamp of the newest sample and
of the newest command it has taken (``ros/handshake.py`` sends and reads it). From that the
rig decides three things, all here:

- start-up (lockstep): every expected host has said something, so its readers are matched;
- pacing (lockstep): the plant keeps at most ``window`` ahead of the slowest host, so the
  hosts' queues never overflow however the CPU is shared;
- the end of a run (both modes): every host has the last sample and the last command, so the
  plant's process may end (its writers must outlive the hosts' taking them).
"""

from __future__ import annotations


class HostTable:
    """The newest sample and command each host has said it took (graph-clock ns by host).

    ``expected``: hosts the launcher said there are (0: none said; the hosts heard are then
    waited for at the end). Once :meth:`stop_reading` or :meth:`give_up` is called, a message
    still delivered (queued before) is ignored: after give_up it would count a gone host
    again and the plant would wait for it for ever.
    """

    def __init__(self, expected: int, reading: bool = True):
        self.expected = expected
        self.reading = reading
        self.samples: dict[str, int] = {}
        self.commands: dict[str, int] = {}
        self.moves = 0  # progress messages that changed what a host has taken
        self.last_taken: dict[str, int] = {}  # the newest sample each host said, kept after give_up

    def heard(self, host: str, sample_ns: int, command_ns: int) -> bool:
        """A host's progress message; False when it is ignored (no longer reading)."""
        if not self.reading:
            return False
        if self.samples.get(host) != sample_ns or self.commands.get(host) != command_ns:
            self.moves += 1
        self.samples[host] = self.last_taken[host] = sample_ns
        self.commands[host] = command_ns
        return True

    @property
    def all_heard(self) -> bool:
        """Every expected host has said something (its readers are matched)."""
        return len(self.samples) >= self.expected

    @property
    def required(self) -> int:
        """The hosts to wait for: the expected ones, or as many as have been heard."""
        return max(self.expected, len(self.samples))

    def behind(self, next_sample_ns: int, window_ns: int) -> bool:
        """Lockstep pacing: is the slowest expected host more than ``window_ns`` behind the
        sample the plant would take next? (Never, when no host is expected.)"""
        if not self.expected:
            return False
        slowest = min(self.samples.values()) if self.all_heard else -1
        return next_sample_ns - slowest > window_ns

    def have_all(self, last_sample_ns: int, last_command_ns: int) -> bool:
        """Has every host taken the last sample and the last command?"""
        if not self.all_heard:
            return False
        return (min(self.samples.values(), default=last_sample_ns) >= last_sample_ns
                and min(self.commands.values(), default=last_sample_ns) >= last_command_ns)

    def give_up(self) -> None:
        """Wait for no host from now on (one of them is gone)."""
        self.expected = 0
        self.samples.clear()
        self.commands.clear()
        self.stop_reading()

    def stop_reading(self) -> None:
        self.reading = False


class ProgressReport:
    """What a host says on ``host_progress``: the stamps of the newest sample and the newest
    command it has taken (-1: none yet)."""

    # a host that takes no per-sample topic is never behind: the largest stamp Time can hold
    UNBOUNDED_NS = (2**31 - 1) * 1_000_000_000

    def __init__(self) -> None:
        self.newest_ns = -1
        self.newest_command_ns = -1

    def taken(self, stamp_ns: int) -> None:
        if stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns

    def answered(self, stamp_ns: int) -> None:
        """The command answering sample ``stamp_ns`` has been taken."""
        if stamp_ns > self.newest_command_ns:
            self.newest_command_ns = stamp_ns

    def unbounded(self) -> None:
        self.newest_ns = self.newest_command_ns = self.UNBOUNDED_NS


class PlantEnd:
    """When a host that ends with the plant (a host PC apart from the rig) is done.

    The plant says on ``status`` that its experiment is over once every expected host has
    its last sample and command (:class:`HostTable`). A host that has taken at least one
    sample and then hears that is done ``grace_s`` later (messages still in flight on the
    network); a word from before its first sample belongs to an earlier experiment.
    """

    def __init__(self, grace_s: float):
        self.grace_s = grace_s
        self.heard_at: float | None = None  # monotonic s

    def plant_said(self, finished: bool, newest_taken_ns: int, now_s: float) -> None:
        """The plant's status: ``finished`` or not; ``newest_taken_ns`` this host's newest
        sample (-1: none yet)."""
        if finished and newest_taken_ns >= 0 and self.heard_at is None:
            self.heard_at = now_s

    def over(self, now_s: float) -> bool:
        return self.heard_at is not None and now_s - self.heard_at >= self.grace_s
