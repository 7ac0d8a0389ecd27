"""Base of the open-loop sources (disturbance actuator, reference generator).

Their outputs do not depend on the closed loop, so they run ahead of the plant
(``protocol/source.py``): in lockstep of ``/clock``, in realtime of their own tick on the
sample grid from the common ``start_time``. Started by hand (no ``start_time``), they run
on their own grid until the plant says on ``status`` which stamp its sample 0 has, and then
start again from their sample 0 there, so that the experiment's signals start together.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ..interface import CLOCK_EVERY, EXPERIMENT_FINISHED_KEY, plant_sample_0_ns, plant_status
from ..parameters import SourceParams
from ..protocol.source import LOOKAHEAD, SourceSchedule
from ..protocol.timing import TickTimer
from ..ros.bus import Outlet
from ..ros.clock import (
    grid_now_ns,
    realtime_origin_ns,
    shared_grid_tick,
    stamp_to_ns,
    timer_summary,
)
from ..ros.handshake import HostsHeard
from ..ros.log import logger
from ..ros.params import declare_params
from ..ros.qos import CLOCK_QOS, STATUS_QOS
from ..ros.runner import write_json
from ..ros.sched import realtime_priority

SOURCE_ORDER = 1.0  # on a shared tick, after the plant (0)
P = TypeVar("P", bound=SourceParams)


class ClockedSource(Node, Generic[P]):
    """Calls ``emit(k, stamp_ns)`` once per sample, in order, lockstep or realtime."""

    def __init__(self, name: str, sample_time: float, params: type[P]):
        super().__init__(name)
        self.p: P = declare_params(self, params)
        self.lockstep = self.p.clock_mode == "lockstep"
        self.hosts = HostsHeard(self, self.p.expected_hosts if self.lockstep else 0)
        # lockstep: /clock comes every CLOCK_EVERY samples, so run that much further ahead
        self.schedule = SourceSchedule(sample_time,
                                       LOOKAHEAD + (CLOCK_EVERY if self.lockstep else 0))
        self.outlet: Outlet | None = None
        self.ticks = TickTimer(sample_time)
        self._cancel_tick: Any = None
        self._start_timer: Any = None
        self.plant_origin_ns: int | None = None  # by hand, realtime: the plant's sample 0
        self.restarts = 0  # by hand: times it started again on the plant's sample 0
        # the plant's experiment is over: only then may this source's process end, or a
        # reader in another process (a controller) could lose its last samples with it
        self.plant_over = False
        self.create_subscription(DiagnosticArray, "status", self._on_status, STATUS_QOS)

    @property
    def dt(self) -> float:
        return self.schedule.dt

    def set_sample_time(self, dt: float) -> None:
        """The rig's sample time, once a subclass has read its configuration."""
        self.schedule = SourceSchedule(dt, self.schedule.lookahead)
        self.ticks = TickTimer(dt)

    def start(self, outlet: Outlet) -> None:
        """Call at the end of the subclass constructor, when emit() can run; ``outlet`` is
        where emit() publishes. Nothing leaves it before the expected subscribers are
        matched (samples sent earlier are held, then sent in order)."""
        self.outlet = outlet
        outlet.hold_until_matched(self, self.p.expected_subscribers, self.p.peer_timeout,
                                  also=self._hosts_are_ready)
        self.schedule.n_samples = (round(self.p.duration / self.dt) if self.p.duration > 0
                                   else -1)
        if self.lockstep:
            if self.get_parameter("use_sim_time").value:
                # the node's clock already follows /clock: a second reader of it would cost
                # every /clock one more delivery (the plant's time, on the critical path)
                self._jump = self.get_clock().create_jump_callback(
                    JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None,
                                  on_clock_change=False),
                    post_callback=lambda _jump: self._run_ahead_of(
                        self.get_clock().now().nanoseconds))
            else:
                self.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)
            # the clock starts at 0, which is no jump: run ahead of it now
            self._run_ahead_of(0)
        else:
            self._wait_timer = self.create_timer(0.05, self._arm_realtime)

    def _hosts_are_ready(self) -> bool:
        """Lockstep: every expected host has said its readers are matched (HostProgress);
        then its progress, 50 messages a second from each, is no longer read here."""
        if not self.hosts.table.all_heard:
            return False
        self.hosts.stop_reading()
        return True

    @property
    def finished(self) -> bool:
        return (self.schedule.finished(self.outlet is not None and self.outlet.holding)
                and self.plant_over)

    def emit(self, k: int, stamp_ns: int) -> None:
        raise NotImplementedError

    def restart_signal(self) -> None:
        """Put the signal back to its sample 0 (a source with state overrides this)."""

    def _emit(self, samples: list[tuple[int, int]]) -> None:
        for k, stamp_ns in samples:
            self.emit(k, stamp_ns)

    def _on_status(self, msg: DiagnosticArray) -> None:
        statuses = [{kv.key: kv.value for kv in st.values} for st in msg.status]
        plant = plant_status(statuses)
        if plant is not None:  # the newest word: "false" again for a new experiment
            self.plant_over = plant[EXPERIMENT_FINISHED_KEY] == "true"
        if self.lockstep or self.p.start_time > 0:
            return  # the sample 0 of a launched run is the launcher's
        origin = plant_sample_0_ns(statuses)
        if origin is None or origin == self.plant_origin_ns:
            return
        self.plant_origin_ns = origin
        if self._start_timer is None or origin == self.schedule.origin_ns:
            return  # not armed yet (_arm_realtime takes it), or there already
        # the plant chose its sample 0 (a new experiment): start again from ours there; the
        # samples sent so far were on this source's own grid, before the experiment
        self.restarts += 1
        logger(self).info(f"realtime: the plant's sample 0 is in "
                               f"{(origin - grid_now_ns()) / 1e9:.3f} s; starting again from "
                               "sample 0 there")
        self.restart_signal()
        self.ticks = TickTimer(self.dt)  # the statistics are the experiment's
        self._schedule(origin)

    def _on_clock(self, msg: Clock) -> None:
        self._run_ahead_of(stamp_to_ns(msg.clock))

    def _run_ahead_of(self, clock_ns: int) -> None:
        self._emit(self.schedule.ahead_of_clock(clock_ns))

    def _arm_realtime(self) -> None:
        assert self.outlet is not None
        if self.p.start_time <= 0 and self.outlet.holding:
            return  # sample 0 when the readers are matched (or the hold gave up on them)
        self._wait_timer.cancel()
        self._schedule(self.plant_origin_ns if self.p.start_time <= 0
                       and self.plant_origin_ns is not None
                       else realtime_origin_ns(self.p.start_time, self.dt))

    def _schedule(self, origin_ns: int) -> None:
        """Sample 0 at ``origin_ns``: tick from 50 ms before it (publishing nothing until 2
        samples before it), so the plant finds disturbance sample 0 waiting when it starts."""
        self.schedule.restart(origin_ns)
        if self._start_timer is not None:
            self.destroy_timer(self._start_timer)
        if self._cancel_tick is not None:
            self._cancel_tick()
            self._cancel_tick = None
        delay = max(0.0, (origin_ns - grid_now_ns()) / 1e9 - 0.05)
        self._start_timer = self.create_timer(delay, self._begin)

    def _begin(self) -> None:
        self._start_timer.cancel()
        # on the process's shared tick, after the plant when it is in the same process (the
        # samples go out two ahead anyway)
        self.ticks.on_grid(self.schedule.origin_ns)
        self._cancel_tick = shared_grid_tick(self.dt, self.schedule.origin_ns, SOURCE_ORDER,
                                             self._tick)

    def _tick(self) -> None:
        now_ns = grid_now_ns()
        step = self.schedule.at_tick(now_ns, self.ticks.ticks == 0)
        if step is None:
            return
        joined, samples = step
        if joined is not None:
            # a restarted source joins at the current sample instead of replaying the past
            logger(self).warn(f"joining a running experiment at sample {joined}")
        self.ticks.tick(now_ns)
        self._emit(samples)
        if self.schedule.emitted_all and self._cancel_tick is not None:
            self._cancel_tick()
            self._cancel_tick = None

    def close(self) -> None:
        write_json(self.p.stats_file, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.schedule.next_k, "restarts": self.restarts,
            "timer": timer_summary(self.ticks)})
