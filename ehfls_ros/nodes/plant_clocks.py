"""The plant node's two clock modes, each the wiring of its stepper (protocol/plant.py) to the
node's timers and outlets: :class:`LockstepClock` (the plant is the clock master) and
:class:`RealtimeClock` (a 1 kHz tick on the sample grid). ``nodes/plant_sim.py`` holds
what both share (the load side, its outlets and inputs, the interlocks' status, the end of a
run) and hands each input to its mode.
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

from rosgraph_msgs.msg import Clock as ClockMsg

from ..core.disturbance import DisturbanceSample
from ..interface import sample_index
from ..protocol.overload import OverloadWatch
from ..protocol.plant import (
    Apply,
    Clock,
    Done,
    LockstepStepper,
    RealtimeStepper,
    Sample,
    TimeoutDecision,
    WaitHost,
)
from ..protocol.startup import Need, realtime_start, start_wait
from ..protocol.status import RealtimeState
from ..protocol.timing import LockstepTiming, Stats, TickTimer
from ..ros.clock import grid_now_ns, realtime_origin_ns, shared_grid_tick, timer_summary
from ..ros.log import logger
from ..ros.qos import CLOCK_QOS
from ..ros.sched import RIG_PRIORITY, RT_PRIORITY_ENV, realtime_priority
from ..ros.wire import TimeEncoder

if TYPE_CHECKING:
    from .plant_sim import PlantSim

CLOCK_RESEND_PERIOD = 0.1  # s: lockstep, repeat /clock while waiting this long
# started by hand (no start_time): sample 0 this long after the peers are there. The sources
# start again from their sample 0 there once they hear it on status; a source whose process
# has just started can hear it a few tenths of a second after it is said
BY_HAND_START_DELAY_NS = 1_000_000_000


class LockstepClock:
    """The plant is the clock master: it sends ``/clock``, takes sample k when the
    disturbance sample k is in, integrates it when its command has come, keeps within the
    hosts' window, and goes on without a controller that is gone."""

    name = "lockstep"

    def __init__(self, plant: PlantSim):
        self.plant = plant
        self.stepper: LockstepStepper[DisturbanceSample] = LockstepStepper(
            plant.dt, plant.n_samples, plant.hosts.table, round(plant.p.host_window * 1e9))
        self.pub = plant.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self.enc = TimeEncoder()
        self.timing = LockstepTiming()
        self._clock_ns = 0  # the last /clock sent

    @property
    def k(self) -> int:
        return self.stepper.k

    @property
    def waiting_host(self) -> bool:
        return self.stepper.waiting_host

    def needs(self) -> list[Need]:
        return [Need("a /clock reader", self.pub.get_subscription_count(), 1, False)]

    def hosts_heard(self) -> int | None:
        """Every host must have said its readers matched, or it loses what is sent before."""
        return len(self.plant.hosts.table.samples)

    def start(self) -> None:
        p = self.plant
        time.sleep(0.5)  # discovery is asymmetric: the reverse direction matches as well
        logger(p).info("lockstep: starting")
        if not p.hosts.table.expected:
            # nodes that come up after a source miss its first samples (docs/architecture.md)
            logger(p).warn(
                "lockstep without the launcher's counts (expected_hosts 0, started by "
                "hand?): nodes that come up after a source miss its first samples, and "
                "the run is then neither complete nor deterministic; `ehfls launch "
                "--clock lockstep` counts them")
        self.timing.start(time.perf_counter())
        self._clock(self.stepper.start())
        self.progress()
        p.create_timer(CLOCK_RESEND_PERIOD, p.check_timeout)

    def disturbance(self, stamp_ns: int, sample: DisturbanceSample) -> None:
        self.stepper.disturbance(stamp_ns, sample)
        self.progress()

    def command(self, stamp_ns: int, u: float, _received_ns: int) -> None:
        self.stepper.command(stamp_ns, u)
        self.progress()

    def host_progress(self) -> bool:
        """A host's progress; True when it moved the clock on (pacing)."""
        if (clock := self.stepper.host_progress()) is None:
            return False
        self._clock(clock)
        self.progress()
        return True

    def _clock(self, c: Clock) -> None:
        if c.send:
            self._clock_ns = c.stamp_ns
            self.pub.publish(self.enc.encode(self._clock_ns))
        self.plant.waits.waiting(time.monotonic())
        self.timing.clock_sent(time.perf_counter())

    def progress(self) -> None:
        p = self.plant
        while (action := self.stepper.next_action()) is not None:
            if isinstance(action, Sample):
                p.last_dist = action.disturbance
                # taken before the sample goes out: a controller in this process (composed)
                # answers, and its command is applied, while it is being delivered
                self.timing.sample_sent(time.perf_counter())
                p.measure_and_publish(action.k, action.stamp_ns)
            elif isinstance(action, Apply):
                if action.command is not None:
                    self.timing.command_in(time.perf_counter())
                p.apply(action.k, action.command)
            elif isinstance(action, Done):
                logger(p).info(self.timing.done(time.perf_counter(), action.samples, p.dt))
                p.last_answered_ns = self.stepper.last_answered_ns
                p.end_when_hosts_have_all()
            elif isinstance(action, WaitHost):
                p.waits.waiting(time.monotonic())
                return  # until a host's progress, or the next input, moves it on
            else:
                self._clock(action)

    def hosts_gone(self) -> None:
        """The hosts were given up during the run: on without pacing by them."""
        self._clock(self.stepper.resume())
        self.progress()

    def on_timeout(self, d: TimeoutDecision, limit: float) -> None:
        p = self.plant
        if d.resend_clock:
            # a /clock reader matched after the clock was sent never saw it (VOLATILE; the
            # time sources' readers are not counted before the start): say it again. Sources
            # and time sources take a repeated clock as no change.
            self.pub.publish(self.enc.encode(self._clock_ns))
        if d.input_timeout:
            sampled = self.stepper.sampled
            what = "command" if sampled else "disturbance sample"
            logger(p).error(f"lockstep: no {what} for sample {self.k} after {limit:.1f} s")
            if sampled:
                # the controller is gone: go on without it (the watchdog trips, the valve
                # goes to null) rather than freeze the rig; a command for the current sample
                # brings it back
                self.stepper.lose_controller()
                self.progress()

    def realtime_state(self) -> RealtimeState | None:
        return None

    def stats(self) -> dict[str, Any]:
        return {**RealtimeClock.idle_stats(self.plant.dt),
                "lockstep_host_waits": self.stepper.host_waits,
                "lockstep_wait_disturbance_s": self.timing.wait_disturbance.summary(),
                "lockstep_wait_command_s": self.timing.wait_command.summary(),
                "lockstep_wall_s": self.timing.wall}

    @staticmethod
    def idle_stats() -> dict[str, Any]:
        return {"lockstep_host_waits": 0, "lockstep_wait_disturbance_s": {"count": 0},
                "lockstep_wait_command_s": {"count": 0}, "lockstep_wall_s": 0.0}


class RealtimeClock:
    """A 1 kHz tick on the sample grid: each sample integrates the previous one with the
    newest command that has come, then samples the sensors; samples missed by a late tick
    are taken in a burst (catch-up); a stall over the threshold marks the run overloaded
    (or halts it)."""

    name = "realtime"
    waiting_host = False

    def __init__(self, plant: PlantSim):
        self.plant = plant
        self.stepper: RealtimeStepper[DisturbanceSample] = RealtimeStepper(
            plant.dt, 0, plant.n_samples)
        self.ticks = TickTimer(plant.dt)
        self.overload = OverloadWatch(plant.p.overload_stall, plant.p.overload_action)
        self.latency = Stats()
        self._cancel_tick: Any = None
        self._start_timer: Any = None

    @property
    def k(self) -> int:
        return self.stepper.k

    def needs(self) -> list[Need]:
        return []

    def hosts_heard(self) -> int | None:
        return None  # the outlets hold until matched

    def start(self) -> None:
        p = self.plant
        p.origin_ns = self.stepper.origin_ns = realtime_origin_ns(
            p.p.start_time, p.dt, BY_HAND_START_DELAY_NS)
        text, late = realtime_start(p.origin_ns, grid_now_ns())
        if late:  # one severity per call site (rclpy requires it)
            logger(p).warn(text)
        else:
            logger(p).info(text)
        if realtime_priority() == 0 and not os.environ.get(RT_PRIORITY_ENV, "").strip():
            # unasked (asked for 0, or refused, it has said so already)
            logger(p).warn("realtime at normal scheduling: a loaded machine delays the ticks "
                           f"(`ehfls run --rt-priority {RIG_PRIORITY}` or {RT_PRIORITY_ENV}="
                           f"{RIG_PRIORITY} asks for SCHED_FIFO, as the launcher's rig has; "
                           "docs/decisions/006-priorities.md)")
        p.publish_status()  # says sample 0's stamp: the sources started by hand follow
        self._start_timer = p.create_timer(start_wait(p.origin_ns, grid_now_ns(), p.dt),
                                           self._start_ticks)

    def _start_ticks(self) -> None:
        self._start_timer.cancel()
        self.stepper.start(time.monotonic())
        # ticks on the sample instants, as the A/D interrupt of the xPC target, first of the
        # nodes of its process that tick
        self.ticks.on_grid(self.plant.origin_ns)
        self._cancel_tick = shared_grid_tick(self.plant.dt, self.plant.origin_ns, 0.0,
                                             self._tick)

    def disturbance(self, stamp_ns: int, sample: DisturbanceSample) -> None:
        self.stepper.disturbance(stamp_ns, sample)

    def command(self, stamp_ns: int, u: float, received_ns: int) -> None:
        if self.stepper.command(stamp_ns, u, time.monotonic()).accepted:
            self.latency.add((received_ns - stamp_ns) / 1e9)

    def host_progress(self) -> bool:
        p = self.plant
        if p.hw.started:  # how far the hosts' readers are behind the newest sample
            p.end.progress(p.hosts.table, p.last_sample_ns())
        return False

    def hosts_gone(self) -> None:
        pass  # realtime: the hosts are waited for only at the end

    def on_timeout(self, d: TimeoutDecision, limit: float) -> None:
        pass  # realtime: no input is waited for

    def _tick(self) -> None:
        # samples missed by a late tick are integrated and published in a burst (catch-up);
        # how late this tick is, is time the plant itself was not running, which the
        # watchdog does not count against the controller
        p = self.plant
        now_ns = grid_now_ns()
        late = self.ticks.tick(now_ns)
        self.stepper.tick(late)
        if late > 0.0 and p.hw.started:
            self._check_overload(late + p.dt)
            if p.end.over:
                return
        if not p.hw.started:
            first = self.stepper.first_sample()
            if first is None:
                return  # the rig starts at rest where the disturbance cylinder is: wait for it
            if first:
                logger(p).warn(f"joining the running experiment at sample {first}")
        due = self.stepper.due(now_ns)
        while self.stepper.k <= due and not p.end.over:
            self._sample()

    def _check_overload(self, period: float) -> None:
        first = self.overload.stalls_over == 0
        halt = self.overload.period(self.stepper.k, period)
        if not (first and self.overload.stalls_over):
            return
        p = self.plant
        text = self.overload.stall_text(self.stepper.k, period, halt)
        if not halt:
            logger(p).warn(text)
            p.publish_status()
            return
        logger(p).error(text)
        p.hw.held = 0.0
        self._end()

    def _sample(self) -> None:
        p, rt = self.plant, self.stepper
        if p.hw.started:
            a = rt.answer(time.monotonic())
            p.apply(rt.k - 1, a.command, a.silent, a.lag)
        stamp, dist = rt.take_sample()
        if dist is not None:
            p.last_dist = dist
        # said out before its messages go: a controller in this process (the composed
        # layout) answers while they are being delivered
        last = rt.published(stamp, time.monotonic())
        p.measure_and_publish(sample_index(stamp, p.dt, p.origin_ns), stamp)
        if last:
            self._end()

    def _end(self) -> None:
        if self._cancel_tick is not None:
            self._cancel_tick()
        self.plant.last_answered_ns = self.stepper.latest_command_ns
        self.plant.end_when_hosts_have_all()
        if self.plant.end.draining:  # bounded as in lockstep (command_timeout)
            self.plant.create_timer(CLOCK_RESEND_PERIOD, self.plant.check_timeout)

    def realtime_state(self) -> RealtimeState | None:
        if not self.plant.started:
            return None
        ov = self.overload
        return RealtimeState(self.plant.origin_ns, ov.stalls_over > 0, ov.longest_s, ov.halted)

    def stats(self) -> dict[str, Any]:
        rt, p = self.stepper, self.plant
        return {**LockstepClock.idle_stats(),
                "first_sample": rt.first_k, "late_commands": rt.late_commands,
                "future_commands": rt.future_commands,
                "stale_disturbance_samples": rt.stale_disturbance,
                "catch_up_samples": rt.catch_up, "timer": timer_summary(self.ticks),
                "command_latency_s": self.latency.summary(),
                "overload": self.overload.report().as_dict(),
                "sample_0_stamp_ns": p.origin_ns if p.started else None}

    @staticmethod
    def idle_stats(dt: float) -> dict[str, Any]:
        return {"first_sample": 0, "late_commands": 0, "future_commands": 0,
                "stale_disturbance_samples": 0, "catch_up_samples": 0,
                "timer": timer_summary(TickTimer(dt)), "command_latency_s": {"count": 0},
                "overload": None, "sample_0_stamp_ns": None}
