"""The open-loop sources' schedule, without ROS: which samples to emit, and when.

A source's output (disturbance motion, reference) does not depend on the closed loop, so it
runs ahead: in lockstep up to ``lookahead`` samples past the last ``/clock`` (which comes
every CLOCK_EVERY samples), in realtime ``lookahead`` samples past the one due on its own
tick. The plant and the controller then find the sample with their own stamp waiting.
"""

from __future__ import annotations

from ..interface import sample_ns
from .plant import PENDING_DISTURBANCE

LOOKAHEAD = 2
# samples: how late a source's first tick must be for it to be a restarted one, which joins
# the present. A process takes over a second to start again, while the first tick of a
# source started with the rig is late by the milliseconds of the first samples' work of the
# nodes it shares its process with (the single layout) and catches up as any late tick
# does: a burst the plant keeps whole before its first sample (PENDING_DISTURBANCE), or it
# would join the run itself
RESTARTED_AFTER = PENDING_DISTURBANCE - LOOKAHEAD - 1


class SourceSchedule:
    """Sample indices and stamps to emit, in order, each once. ``n_samples`` < 0 runs until
    stopped; otherwise ``n_samples + LOOKAHEAD`` are emitted (the plant's last sample finds
    its successors' too)."""

    def __init__(self, dt: float, lookahead: int = LOOKAHEAD):
        self.dt = dt
        self.period_ns = round(dt * 1e9)
        self.lookahead = lookahead
        self.n_samples = -1
        self.next_k = 0
        self.origin_ns = 0
        self.emitted_all = False

    def _take(self, last_k: int, origin_ns: int) -> list[tuple[int, int]]:
        out = []
        while self.next_k <= last_k and not self.emitted_all:
            out.append((self.next_k, sample_ns(self.next_k, self.dt, origin_ns)))
            self.next_k += 1
            if self.n_samples >= 0 and self.next_k >= self.n_samples + LOOKAHEAD:
                self.emitted_all = True
        return out

    def ahead_of_clock(self, clock_ns: int) -> list[tuple[int, int]]:
        """Lockstep: the samples to emit now that the clock reads ``clock_ns`` (stamps from
        0). A repeated clock emits nothing."""
        return self._take(round(clock_ns / (self.dt * 1e9)) + self.lookahead, 0)

    def restart(self, origin_ns: int) -> None:
        """Realtime: sample 0 is at ``origin_ns`` (again, for a restart)."""
        self.origin_ns = origin_ns
        self.next_k = 0
        self.emitted_all = False

    def at_tick(self, now_ns: int, first_tick: bool
                ) -> tuple[int | None, list[tuple[int, int]]] | None:
        """Realtime, on a tick at ``now_ns`` (graph clock): None while it is more than
        ``LOOKAHEAD`` samples before sample 0 (the tick does not count); else (the sample it
        joins a running experiment at, or None; the samples to emit). A source whose first
        tick is more than RESTARTED_AFTER samples past its next sample (it restarted) joins
        at the current sample instead of replaying the past."""
        due = (now_ns - self.origin_ns) // self.period_ns
        if due < -LOOKAHEAD:
            return None
        joined = None
        if first_tick and due - self.next_k > RESTARTED_AFTER:
            self.next_k = joined = due
        return joined, self._take(due + LOOKAHEAD, self.origin_ns)

    def finished(self, holding: bool) -> bool:
        """Every sample emitted and sent: a source whose outlet still holds samples (a
        reader that died before it was matched, waited for until the peer timeout) must
        not end its process with them unsent."""
        return self.emitted_all and not holding
