"""The monitor's accounting without ROS: samples missing from a per-sample topic."""

from __future__ import annotations


class StampGaps:
    """Samples missing from one per-sample topic: gaps between consecutive stamps (a reader
    gets a writer's samples in order) and, when sample 0's stamp is known (lockstep: 0),
    the samples before the first one received."""

    def __init__(self, period_ns: int, first_ns: int | None):
        self.period_ns = period_ns
        self.last_ns = None if first_ns is None else first_ns - period_ns
        self.missing = 0

    def seen(self, ns: int) -> None:
        if self.last_ns is not None and 2 * (ns - self.last_ns) > 3 * self.period_ns:
            self.missing += round((ns - self.last_ns) / self.period_ns) - 1
        if self.last_ns is None or ns > self.last_ns:
            self.last_ns = ns


class LawSwitches:
    """The laws that computed the commands (their ``frame_id``), as the monitor reports them.

    A new name counts as a swap once it has held for ``confirm`` commands in a row, and the
    swap is dated at its first command. Two writers interleaving on ``valve_command`` never
    hold that long: their changes of name are counted (``flips``), not reported one by one (a
    log line per command starved the host's process, and its monitor and recorder lost
    samples)."""

    def __init__(self, confirm: int = 20):
        self.confirm = confirm
        self.current = ""
        self.switches: list[tuple[float, str]] = []
        self.flips = 0
        self._candidate = ""
        self._since = 0.0
        self._run = 0

    def command(self, frame_id: str, t: float) -> tuple[float, str] | None:
        """A command of ``frame_id`` at time ``t`` (s); the swap it completes, if any."""
        if frame_id == self.current:
            if self._candidate:
                self.flips += 1
                self._candidate = ""
            return None
        if not self.current:
            self.current = frame_id
            self.switches.append((t, frame_id))
            return t, frame_id
        if frame_id != self._candidate:
            if self._candidate:
                self.flips += 1
            self._candidate, self._since, self._run = frame_id, t, 0
        self._run += 1
        if self._run < self.confirm:
            return None
        self.current, self._candidate = frame_id, ""
        self.switches.append((self._since, frame_id))
        return self._since, frame_id
