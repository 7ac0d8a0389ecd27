"""The plant's protocols, without ROS: how it steps in each clock mode and when a run ends.

``nodes/plant_sim.py`` is the wiring: it feeds these classes the messages it receives and
the times it reads, and carries out what they decide (measure and publish a sample, put a
command through the interlocks and integrate, send ``/clock``, end).

- :class:`LockstepStepper`: the plant is the clock master. It takes sample k when the
  disturbance sample k is in and integrates it only when the command answering sample k has
  come; it keeps within the hosts' window (pacing) and says when the last sample is done.
- :class:`RealtimeStepper`: a 1 kHz tick on the sample grid. Each sample integrates the
  previous one with the newest command that has come, then samples the sensors; samples
  missed by a late tick are taken in a burst (catch-up). It keeps the watchdog's time
  accounting: the time the plant itself stood still is not the controller's silence.
- :class:`RunEnd`: after the last sample the plant's process waits for the hosts to have
  it (both modes), bounded by the command timeout.
- :func:`timeout_decision`: what the plant does when it has waited too long;
  :class:`TimeoutWatch` keeps the books of its waits.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

from ..interface import CLOCK_EVERY, sample_ns
from .hosts import HostTable

D = TypeVar("D")  # the disturbance motion (core.rig.DisturbanceMotion in the node)


# -- lockstep ------------------------------------------------------------------------------
class Sample(NamedTuple, Generic[D]):
    """Measure and publish sample ``k`` (stamp ``stamp_ns``) with this disturbance motion."""

    k: int
    stamp_ns: int
    disturbance: D


class Apply(NamedTuple):
    """Put ``command`` (None: the controller is lost) for sample ``k`` through the
    interlocks and integrate one sample."""

    k: int
    stamp_ns: int
    command: float | None


class Clock(NamedTuple):
    """Sample ``k`` is next: its inputs are awaited from now on; ``send``: /clock goes out
    with ``stamp_ns`` (every CLOCK_EVERY samples)."""

    k: int
    stamp_ns: int
    send: bool


class WaitHost(NamedTuple):
    """The slowest host is more than the window behind sample ``k``: wait for it."""

    k: int


class Done(NamedTuple):
    """The last sample is integrated: ``samples`` in all."""

    samples: int


class LockstepStepper(Generic[D]):
    """Lockstep stepping and host pacing. Feed it the disturbance samples and commands as
    they come; then take :meth:`next_action` until it returns None (waiting for an input).

    Stamps are ``sample_ns(k, dt)`` (lockstep time starts at 0). ``n_samples`` < 0 runs
    until stopped. ``window_ns``: how far ahead of the slowest host it may run."""

    def __init__(self, dt: float, n_samples: int, hosts: HostTable, window_ns: int):
        self.dt, self.n_samples = dt, n_samples
        self.hosts, self.window_ns = hosts, window_ns
        self.k = 0
        self.sampled = False  # sample k measured and published
        self.started = False
        self.done = False
        self.waiting_host = False
        self.controller_lost = False  # go on without commands (the watchdog takes over)
        self.last_answered_ns = -1  # the newest sample whose command came
        self.host_waits = 0
        self.dist: dict[int, D] = {}
        self.commands: dict[int, float] = {}
        self._stepped = False  # the last action was an Apply: the checks after it are due
        self._next_clock = 0  # the sample at which /clock is due

    def start(self) -> Clock:
        self.started = True
        return self._clock()

    def disturbance(self, stamp_ns: int, motion: D) -> None:
        self.dist[stamp_ns] = motion

    def command(self, stamp_ns: int, u: float) -> bool:
        """A command; False when it is ignored: one for a sample already integrated, or a
        second one for a stamp (the first for a sample is the one used)."""
        if stamp_ns < sample_ns(self.k, self.dt) or stamp_ns in self.commands:
            return False
        self.commands[stamp_ns] = u
        return True

    def next_action(self) -> Sample[D] | Apply | Clock | WaitHost | Done | None:
        """The next thing to do, or None while an input is awaited (or the run is done).
        Note: a disturbance sample that comes while the plant waits for a host is taken
        (the sources run at most their lookahead ahead of the last /clock)."""
        if not self.started or self.done:
            return None
        if self._stepped:
            self._stepped = False
            if 0 <= self.n_samples <= self.k:
                self.done = True
                return Done(self.k)
            if self.hosts.behind(sample_ns(self.k, self.dt), self.window_ns):
                self.waiting_host = True
                self.host_waits += 1
                return WaitHost(self.k)
            return self._clock()
        t_ns = sample_ns(self.k, self.dt)
        if not self.sampled:
            d = self.dist.get(t_ns)
            if d is None:
                return None
            self.sampled = True
            return Sample(self.k, t_ns, d)
        u = self.commands.pop(t_ns, None)
        if u is None and not self.controller_lost:
            return None
        if u is not None:
            self.controller_lost = False
            self.last_answered_ns = t_ns
        self.dist.pop(t_ns, None)
        k = self.k
        self.k += 1
        self.sampled = False
        self._stepped = True
        return Apply(k, t_ns, u)

    def host_progress(self) -> Clock | None:
        """A host said how far it is: the Clock to go on with, if the plant was waiting for
        it and it is now within the window."""
        if self.waiting_host and not self.hosts.behind(sample_ns(self.k, self.dt),
                                                       self.window_ns):
            return self.resume()
        return None

    def resume(self) -> Clock:
        """Go on after a wait for the hosts (they caught up, or were given up)."""
        self.waiting_host = False
        return self._clock()

    def lose_controller(self) -> None:
        """No command came within the timeout: go on without one."""
        self.controller_lost = True

    def _clock(self) -> Clock:
        """/clock goes out at the first sample of every CLOCK_EVERY, or at the first after it
        when the plant went past it while it waited for a host (it takes the inputs that
        come meanwhile): the sources run ahead of the last /clock only, and a skipped one
        left them, and the run, waiting for ever."""
        send = self.k >= self._next_clock
        if send:
            self._next_clock = (self.k // CLOCK_EVERY + 1) * CLOCK_EVERY
        return Clock(self.k, sample_ns(self.k, self.dt), send)


# -- realtime ------------------------------------------------------------------------------
# realtime: disturbance samples kept, the plant's catch-up bound when it starts late (peers
# slow to match): later than this, it joins the running experiment instead (ahead of the
# writers' 200-sample history, so a catch-up burst loses nothing downstream)
PENDING_DISTURBANCE = 50
MAX_UNANSWERED = 10000


class CommandVerdict(NamedTuple):
    accepted: bool
    reason: str  # "newest" | "future" (answers no sample yet) | "older" (a newer one is in)


class Answer(NamedTuple):
    """The command for the sample being integrated, with the watchdog's inputs in sample
    periods: ``silent``, since a new command last came, less the time the plant stood still
    since then; ``lag``, how long the oldest unanswered sample has waited, less the
    plant's own lateness at this tick."""

    command: float | None  # None: no new command since the last sample
    silent: float
    lag: float


class RealtimeStepper(Generic[D]):
    """Realtime stepping, catch-up and the watchdog's time accounting. Times: ``now_ns`` on
    the graph clock (ns), ``now`` monotonic seconds, as the node reads them."""

    def __init__(self, dt: float, origin_ns: int, n_samples: int,
                 pending: int = PENDING_DISTURBANCE):
        self.dt, self.origin_ns, self.n_samples = dt, origin_ns, n_samples
        self.period_ns = round(dt * 1e9)
        self.pending = pending
        self.k = 0
        self.first_k = 0  # the sample it began at (0 unless it joined late)
        self.started = False
        self.dist: dict[int, D] = {}
        self.latest_dist: D | None = None
        self.latest_command = 0.0
        self.latest_command_ns = -1
        self.last_command_seen_ns = -1
        self.newest_sample_ns = -1
        self.unanswered: deque[tuple[int, float]] = deque()  # (stamp, monotonic s published)
        self.late_commands = 0  # the command answering sample k-1 had not come at sample k
        self.future_commands = 0
        self.stale_disturbance = 0
        self.catch_up = 0
        self._heard_at = 0.0
        self._excused = 0.0  # how long the plant has stood still since a command came
        self._blind = 0.0  # how late the current tick is

    def start(self, now: float) -> None:
        self._heard_at = now

    def disturbance(self, stamp_ns: int, motion: D) -> None:
        self.dist[stamp_ns] = motion
        self.latest_dist = motion
        while len(self.dist) > self.pending:
            self.dist.pop(next(iter(self.dist)))

    def command(self, stamp_ns: int, u: float, now: float) -> CommandVerdict:
        if stamp_ns > self.newest_sample_ns:
            # stamped after the newest sample: it answers none (a controller's safe command
            # after its inputs went stale is stamped at the wall clock). Taken as the newest,
            # it would make the answers to the samples before it look old
            self.future_commands += 1
            return CommandVerdict(False, "future")
        if stamp_ns <= self.latest_command_ns:
            return CommandVerdict(False, "older")
        self.latest_command, self.latest_command_ns = u, stamp_ns
        self._heard_at, self._excused = now, 0.0
        return CommandVerdict(True, "newest")

    def tick(self, blind: float) -> None:
        """A tick came ``blind`` seconds later than one period after the last: time the
        plant stood still, not the controller's silence."""
        self._blind = blind
        self._excused += blind

    def first_sample(self) -> int | None:
        """Before the first sample: the sample to begin at once its disturbance sample is
        in, else None. Sample 0, or, when the plant starts more than ``pending`` samples
        late (or was restarted), the earliest it has: it joins the running experiment
        there rather than emulate seconds of an uncontrolled rig in one burst."""
        stamps = [s for s in self.dist if s >= self.origin_ns]
        if not stamps:
            return None
        first = min(stamps)
        if first != self.origin_ns:
            self.k = self.first_k = round((first - self.origin_ns) / self.period_ns)
        return self.k

    def due(self, now_ns: int) -> int:
        """The newest sample whose instant has come; the samples behind it are catch-up."""
        due = (now_ns - self.origin_ns) // self.period_ns
        if due > self.k:
            self.catch_up += due - self.k
        return due

    def answer(self, now: float) -> Answer:
        """The command to integrate sample k-1 with (call only once started)."""
        if self.latest_command_ns < sample_ns(self.k - 1, self.dt, self.origin_ns):
            self.late_commands += 1
        fresh = self.latest_command_ns > self.last_command_seen_ns
        self.last_command_seen_ns = self.latest_command_ns
        while self.unanswered and self.unanswered[0][0] <= self.latest_command_ns:
            self.unanswered.popleft()
        silent = max(0.0, now - self._heard_at - self._excused) / self.dt
        lag = (max(0.0, now - self.unanswered[0][1] - self._blind) / self.dt
               if self.unanswered else 0.0)
        return Answer(self.latest_command if fresh else None, silent, lag)

    def take_sample(self) -> tuple[int, D | None]:
        """Sample k's stamp and its disturbance motion: the one with its stamp, else the
        newest (counted stale), else None (keep the last)."""
        stamp = sample_ns(self.k, self.dt, self.origin_ns)
        exact = self.dist.pop(stamp, None)
        self.started = True
        if exact is not None:
            return stamp, exact
        if self.latest_dist is not None:
            self.stale_disturbance += 1
        return stamp, self.latest_dist

    def published(self, stamp_ns: int, now: float) -> bool:
        """Sample k is out; True when it was the run's last."""
        self.newest_sample_ns = stamp_ns
        self.unanswered.append((stamp_ns, now))
        if len(self.unanswered) > MAX_UNANSWERED:
            self.unanswered.popleft()
        self.k += 1
        return 0 <= self.n_samples <= self.k


# -- the end of a run and timeouts ---------------------------------------------------------
class RunEnd:
    """After the last sample: the plant says its experiment is over, and its process ends
    when every host has the last sample and command (``over`` -> ``draining`` ->
    ``finished``). It keeps how long the hosts took to have it (``drain_s``) and, during
    the run, how far they fell behind (``max_lag_s``)."""

    def __init__(self) -> None:
        self.over = False  # the last sample is out
        self.draining = False  # the samples are done, the hosts not yet
        self.finished = False
        self.drain_s: float | None = None  # s from the last sample out to the hosts' having it
        self.max_lag_s = 0.0  # s, the hosts' readers' largest lag behind the newest sample
        self._out_at = 0.0

    def progress(self, hosts: HostTable, newest_sample_ns: int) -> None:
        """During a realtime run: how far the hosts' readers are behind the newest sample
        (beyond the writers' history they lose samples: starved of CPU)."""
        taken = [v for v in hosts.samples.values() if v >= 0]
        if taken and not self.over:
            self.max_lag_s = max(self.max_lag_s, (newest_sample_ns - min(taken)) / 1e9)

    def last_sample_out(self, hosts: HostTable, last_sample_ns: int,
                        last_command_ns: int, now: float = 0.0) -> bool:
        """True when the run ends at once (no host to wait for, or they have it all)."""
        self.over = True
        self._out_at = now
        if not hosts.required or hosts.have_all(last_sample_ns, last_command_ns):
            self.drain_s = 0.0
            self.finish()
            return True
        self.draining = True
        return False

    def host_progress(self, hosts: HostTable, last_sample_ns: int, last_command_ns: int,
                      now: float = 0.0) -> bool:
        """True when this progress lets a draining run end."""
        if self.draining and hosts.have_all(last_sample_ns, last_command_ns):
            self.drain_s = now - self._out_at
            self.finish()
            return True
        return False

    def finish(self) -> None:
        self.draining = False
        self.finished = True


@dataclass(frozen=True)
class TimeoutDecision:
    """``hosts``: "slow" (still there: wait on), "gone" (give them up), or "";
    ``resend_clock``: say /clock again; ``input_timeout``: the awaited input is late."""

    hosts: str = ""
    resend_clock: bool = False
    input_timeout: bool = False


STILL_LIMITS = 5  # hosts that have not moved for this many command timeouts are given up


def timeout_decision(waited: float, limit: float, resend_period: float, waiting_hosts: bool,
                     hosts_alive: int, hosts_required: int, lockstep: bool,
                     hosts_still: float = 0.0) -> TimeoutDecision:
    """What the plant does after waiting ``waited`` s (``limit``: the command timeout).

    Waiting for hosts (pacing, or at the end): past the limit, a host whose writer is still
    in the graph is slow, not gone (starved of CPU, say), and waiting loses nothing; one
    that is gone is given up so the rig does not freeze. So is one still in the graph whose
    progress has not moved for ``hosts_still`` > STILL_LIMITS limits (hung, or never
    matched its readers): the rig does not wait for ever. Lockstep, waiting for an input: a
    /clock reader matched after the clock was sent never saw it (VOLATILE), so it is said
    again after ``resend_period``; past the limit the input is late."""
    if waiting_hosts:
        if waited <= limit:
            return TimeoutDecision()
        slow = hosts_alive >= hosts_required and hosts_still <= STILL_LIMITS * limit
        return TimeoutDecision(hosts="slow" if slow else "gone")
    return TimeoutDecision(resend_clock=lockstep and waited > resend_period,
                           input_timeout=waited > limit)


class TimeoutWatch:
    """The plant's waits: since when it waits, when the hosts last moved, and the counts of
    what the waits led to (the stats file's). :meth:`check` decides by
    :func:`timeout_decision` and keeps the books; the node carries the decision out."""

    def __init__(self, now: float, resend_period: float):
        self.since = now
        self.resend_period = resend_period
        self._moves, self._moved_at = 0, now
        self.host_stalls = 0  # waited on for slow hosts
        self.hosts_given_up = 0  # hosts gone: no longer waited for (pacing, end of a run)
        self.timeouts = 0  # lockstep: went on without a command or a disturbance sample
        self.clock_resends = 0
        self.alive = 0  # the hosts' writers in the graph when last asked

    def waiting(self, now: float) -> None:
        """The plant waits from ``now`` (it sent a clock, or a sample, or resumed)."""
        self.since = now

    def check(self, now: float, limit: float, waiting_hosts: bool, hosts: HostTable,
              hosts_alive: Callable[[], int], lockstep: bool) -> TimeoutDecision:
        """``hosts_alive``: how many hosts' writers are in the graph, asked only when the
        answer matters (past the limit, waiting for hosts)."""
        waited = now - self.since
        alive = self.alive = hosts_alive() if waiting_hosts and waited > limit else 0
        if hosts.moves != self._moves:
            self._moves, self._moved_at = hosts.moves, now
        d = timeout_decision(waited, limit, self.resend_period, waiting_hosts, alive,
                             hosts.required, lockstep, now - self._moved_at)
        if d.hosts == "slow":
            self.host_stalls += 1
            self.since = now
        elif d.hosts == "gone":
            self.hosts_given_up += 1
        if d.resend_clock:
            self.clock_resends += 1
        if d.input_timeout:
            self.timeouts += 1
            self.since = now
        return d
