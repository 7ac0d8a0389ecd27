"""Base of the open-loop sources (disturbance actuator, reference generator).

Their outputs do not depend on the closed loop, so in lockstep they run one sample ahead of
``/clock``: when the clock reads t_k they publish samples up to k+1, and the plant finds
sample k+1 waiting when it gets there. In realtime they run their own 1 kHz wall timer from
the common ``start_time`` and also publish one sample ahead, so that the plant and the
controller find the sample with their own stamp (docs/timing.md). Started by hand (no
``start_time``), they run on their own grid until the plant says on ``status`` which stamp
its sample 0 has, and then start again from their sample 0 there, so that the experiment's
signals start together.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from .common import (
    CLOCK_EVERY,
    CLOCK_MODES,
    CLOCK_QOS,
    STATUS_QOS,
    HostsHeard,
    Outlet,
    declare,
    declare_peer_timeout,
    plant_sample_0_ns,
    sample_ns,
    stamp_to_ns,
)
from .sched import realtime_priority
from .timing import (
    TickTimer,
    grid_now_ns,
    realtime_origin_ns,
    sample_due,
    shared_grid_tick,
    write_json,
)

LOOKAHEAD = 2
SOURCE_ORDER = 1.0  # on a shared tick, after the plant (0)


class ClockedSource(Node):
    """Calls ``emit(k, stamp_ns)`` once per sample, in order, lockstep or realtime."""

    def __init__(self, name: str, sample_time: float):
        super().__init__(name)
        mode = declare(self, "clock_mode", "realtime", "realtime: own 1 kHz timer; lockstep: "
                       "follow /clock", choices=CLOCK_MODES)
        start = declare(self, "start_time", 0.0, "realtime: wall time of sample 0; 0 (started "
                        "by hand): the plant's sample 0, which its status says",
                        "s since epoch", 0.0, 1e11)
        declare(self, "duration", 0.0, "emulated time to run; 0 runs until stopped", "s", 0.0, 1e7)
        declare(self, "stats_file", "", "JSON file for timing statistics at shutdown")
        declare(self, "expected_subscribers", 1, "subscribers of the output to wait for before "
                "the first sample is sent (middleware readers, one per subscribing process, "
                "plus subscribers in this process)", "", 0, 1000)
        declare(self, "expected_hosts", 0, "lockstep: host nodes (monitor, recorder) whose "
                "readers must have matched before the first sample is sent (host_progress)",
                "", 0, 100)
        self.peer_timeout = declare_peer_timeout(self)
        self.lockstep = mode == "lockstep"
        self.hosts = HostsHeard(
            self, int(self.get_parameter("expected_hosts").value) if self.lockstep else 0)
        # lockstep: /clock comes every CLOCK_EVERY samples, so run that much further ahead
        self.lookahead = LOOKAHEAD + (CLOCK_EVERY if self.lockstep else 0)
        self.dt = sample_time  # a subclass may set its rig's sample time before start()
        self.n_samples = -1
        self.next_k = 0
        self.origin_ns = 0
        self.emitted_all = False
        self.outlet: Outlet | None = None
        self.ticks = TickTimer(self.dt)
        self._cancel_tick: Any = None
        self._start_timer: Any = None
        self.plant_origin_ns: int | None = None  # by hand, realtime: the plant's sample 0
        self.restarts = 0  # by hand: times it started again on the plant's sample 0
        if not self.lockstep and float(start) <= 0:
            self.create_subscription(DiagnosticArray, "status", self._on_status, STATUS_QOS)

    def start(self, outlet: Outlet) -> None:
        """Call at the end of the subclass constructor, when emit() can run; ``outlet`` is
        where emit() publishes. Nothing leaves it before the expected subscribers are
        matched (samples sent earlier are held, then sent in order)."""
        self.outlet = outlet
        outlet.hold_until_matched(self, int(self.get_parameter("expected_subscribers").value),
                                  self.peer_timeout,
                                  also=self._hosts_are_ready)
        duration = float(self.get_parameter("duration").value)
        self.n_samples = round(duration / self.dt) if duration > 0 else -1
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
        if not self.hosts.all_heard:
            return False
        self.hosts.stop_reading()
        return True

    @property
    def finished(self) -> bool:
        """Every sample emitted and sent: a source that finishes while its outlet still
        holds them (a reader that died before it was matched, waited for until the peer
        timeout) must not end its process with them unsent."""
        return self.emitted_all and not (self.outlet is not None and self.outlet.holding)

    def emit(self, k: int, stamp_ns: int) -> None:
        raise NotImplementedError

    def restart_signal(self) -> None:
        """Put the signal back to its sample 0 (a source with state overrides this)."""

    def _on_status(self, msg: DiagnosticArray) -> None:
        origin = plant_sample_0_ns(msg)
        if origin is None or origin == self.plant_origin_ns:
            return
        self.plant_origin_ns = origin
        if self._start_timer is None or origin == self.origin_ns:
            return  # not armed yet (_arm_realtime takes it), or there already
        # the plant chose its sample 0 (a new experiment): start again from ours there; the
        # samples sent so far were on this source's own grid, before the experiment
        self.restarts += 1
        self.get_logger().info(f"realtime: the plant's sample 0 is in "
                               f"{(origin - grid_now_ns()) / 1e9:.3f} s; starting again from "
                               "sample 0 there")
        self.next_k = 0
        self.emitted_all = False
        self.restart_signal()
        self.ticks = TickTimer(self.dt)  # the statistics are the experiment's
        self._schedule(origin)

    def _on_clock(self, msg: Clock) -> None:
        self._run_ahead_of(stamp_to_ns(msg.clock))

    def _run_ahead_of(self, clock_ns: int) -> None:
        k = round(clock_ns / (self.dt * 1e9))
        while self.next_k <= k + self.lookahead and not self.emitted_all:
            self._emit_next(sample_ns(self.next_k, self.dt))

    def _emit_next(self, stamp_ns: int) -> None:
        self.emit(self.next_k, stamp_ns)
        self.next_k += 1
        if self.n_samples >= 0 and self.next_k >= self.n_samples + LOOKAHEAD:
            self.emitted_all = True

    def _arm_realtime(self) -> None:
        start = float(self.get_parameter("start_time").value)
        if start <= 0 and self.outlet.holding:
            return  # sample 0 when the readers are matched (or the hold gave up on them)
        self._wait_timer.cancel()
        self._schedule(self.plant_origin_ns if start <= 0 and self.plant_origin_ns is not None
                       else realtime_origin_ns(start, self.dt))

    def _schedule(self, origin_ns: int) -> None:
        """Sample 0 at ``origin_ns``: tick from 50 ms before it (publishing nothing until 2
        samples before it), so the plant finds disturbance sample 0 waiting when it starts."""
        self.origin_ns = origin_ns
        if self._start_timer is not None:
            self.destroy_timer(self._start_timer)
        if self._cancel_tick is not None:
            self._cancel_tick()
            self._cancel_tick = None
        delay = max(0.0, (self.origin_ns - grid_now_ns()) / 1e9 - 0.05)
        self._start_timer = self.create_timer(delay, self._begin)

    def _begin(self) -> None:
        self._start_timer.cancel()
        # on the process's shared tick, after the plant when it is in the same process (the
        # samples go out two ahead anyway)
        self.ticks.on_grid(self.origin_ns)
        self._cancel_tick = shared_grid_tick(self.dt, self.origin_ns, SOURCE_ORDER, self._tick)

    def _tick(self) -> None:
        now_ns = grid_now_ns()
        j = sample_due(now_ns, self.origin_ns, self.dt)
        if j < -LOOKAHEAD:
            return
        if self.ticks.ticks == 0 and j > self.next_k:
            # a restarted source joins at the current sample instead of replaying the past
            self.get_logger().warn(f"joining a running experiment at sample {j}")
            self.next_k = j
        self.ticks.tick(now_ns)
        while self.next_k <= j + LOOKAHEAD and not self.emitted_all:
            self._emit_next(sample_ns(self.next_k, self.dt, self.origin_ns))
        if self.emitted_all and self._cancel_tick is not None:
            self._cancel_tick()
            self._cancel_tick = None

    def close(self) -> None:
        write_json(self.get_parameter("stats_file").value, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.next_k, "restarts": self.restarts,
            "timer": self.ticks.summary()})
