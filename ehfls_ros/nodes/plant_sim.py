"""plant_sim: the emulated hardware (load cylinder, servo-valve, force sensor, A/D, D/A).

Publishes ``force`` (WrenchStamped, wrench.force.x in N), ``displacement`` (JointState
``load_cylinder``: position m, velocity m/s) and ``pressure`` (FluidPressure: P_L in Pa) for
every sample; subscribes ``valve_command`` and ``disturbance/displacement``.

realtime: a 1 kHz wall timer; each tick integrates the last sample with the newest command
that has arrived, then samples the sensors. lockstep: the node is the clock master; it
publishes ``/clock`` = t_k, samples when the disturbance sample k is in, and integrates sample
k only when the command answering sample k has arrived (docs/timing.md).
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger

from ..core.config import load_rig
from ..core.rig import DisturbanceMotion, LoadRig, dac_output
from ..core.safety import Event, Readings, SafetySupervisor, load_safety
from .common import (
    CLOCK_EVERY,
    CLOCK_MODES,
    CLOCK_QOS,
    EXPERIMENT_FINISHED_KEY,
    SAMPLE_0_KEY,
    SIGNAL_QOS,
    STATUS_QOS,
    HostsHeard,
    declare,
    declare_peer_timeout,
    ns_to_stamp,
    publish_raw,
    sample_ns,
    subscribe_raw,
)
from .sched import realtime_priority
from .timing import (
    Stats,
    TickTimer,
    grid_now_ns,
    realtime_origin_ns,
    sample_due,
    shared_grid_tick,
    write_json,
)
from .wire import (
    Joints,
    JointsEncoder,
    PressureEncoder,
    TimeEncoder,
    Vector3,
    WrenchEncoder,
    decode_joints,
    decode_vector3,
)

TRUE_JOINT = "disturbance_cylinder_true"
CLOCK_RESEND_PERIOD = 0.1  # s: lockstep, repeat /clock while waiting this long
# realtime: disturbance samples kept, the plant's catch-up bound when it starts late (peers
# slow to match): later than this, it joins the running experiment instead (ahead of the
# writers' 200-sample history, so a catch-up burst loses nothing downstream)
PENDING_DISTURBANCE = 50
# started by hand (no start_time): sample 0 this long after the peers are there. The sources
# start again from their sample 0 there once they hear it on status; a source that had just
# started heard it 0.36 s after it was said (a run under /rig2), against 0.5 s of margin
BY_HAND_START_DELAY_NS = 1_000_000_000


class PlantSim(Node):
    def __init__(self, args: list[str] | None = None, name: str = "plant_sim"):
        super().__init__(name)
        mode = declare(self, "clock_mode", "realtime", "realtime: wall-clock 1 kHz; lockstep: "
                       "this node is the clock master", choices=CLOCK_MODES)
        declare(self, "preset", "rig", "ideal: the paper's model; rig: with the real rig's effects",
                choices=("ideal", "rig"))
        declare(self, "seed", 0, "seed of the sensor noise and parameter drift", "", 0, 2**31 - 1)
        declare(self, "duration", 0.0, "emulated time to run; 0 runs until stopped", "s", 0.0, 1e7)
        declare(self, "rig_config", "", "rig YAML file (empty: config/rig.yaml)")
        declare(self, "safety_config", "", "interlock YAML file (empty: config/safety.yaml)")
        declare(self, "start_time", 0.0, "realtime: wall time of sample 0, 0 = when peers are up",
                "s since epoch", 0.0, 1e11)
        declare(self, "expected_subscribers", [1, 1, 1], "subscribers of force, displacement, "
                "pressure to wait for before sample 0 (middleware readers, one per subscribing "
                "process, plus subscribers in this process)")
        declare(self, "expected_source_subscribers", [1, 1], "middleware readers of reference "
                "and disturbance/displacement (one per subscribing process other than the "
                "publisher's) to wait for before sample 0")
        peer_timeout = declare_peer_timeout(self)
        declare(self, "command_timeout", 2.0, "lockstep: wall time before a missing command is "
                "reported and the controller taken as lost", "s", 0.01, 3600.0, read_only=False)
        declare(self, "stats_file", "", "JSON file for timing statistics at shutdown")
        declare(self, "expected_hosts", 0, "host nodes (monitor, recorder) whose host_progress "
                "paces the plant (lockstep) and must have the last sample before the plant's "
                "process ends (both modes; hosts heard from on host_progress must have it too, "
                "such as one started by hand); 0: none", "", 0, 100)
        declare(self, "host_window", 0.15, "lockstep: how far the plant may run ahead of the "
                "slowest host; below the writers' 200-sample history, so that nothing is lost "
                "even when a host's middleware threads are starved too", "s", 0.03, 1.9)
        self.lockstep = mode == "lockstep"
        path = self.get_parameter("rig_config").value
        self.rig_params = load_rig(self.get_parameter("preset").value, Path(path) if path else None)
        self.dt = self.rig_params.integration.sample_time
        self.rig = LoadRig(self.rig_params, int(self.get_parameter("seed").value))
        duration = float(self.get_parameter("duration").value)
        self.n_samples = round(duration / self.dt) if duration > 0 else -1
        spath = self.get_parameter("safety_config").value
        self.safety = SafetySupervisor(load_safety(Path(spath) if spath else None))
        self.pub_status = self.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        self.create_service(Trigger, "~/reset_faults", self._on_reset)
        self.create_timer(0.5, self._publish_status)
        self.controller_lost = False

        self.pub_force = publish_raw(self, WrenchStamped, "force", SIGNAL_QOS)
        self.pub_disp = publish_raw(self, JointState, "displacement", SIGNAL_QOS)
        self.pub_pres = publish_raw(self, FluidPressure, "pressure", SIGNAL_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", CLOCK_QOS) if self.lockstep else None
        subscribe_raw(self, Vector3Stamped, "valve_command", decode_vector3, self._on_command,
                      SIGNAL_QOS)
        subscribe_raw(self, JointState, "disturbance/displacement", decode_joints,
                      self._on_disturbance, SIGNAL_QOS)
        # lockstep: paced by them and ended when they have the last sample; realtime: ended
        # when they have it (the end of a run, below)
        self.host_window_ns = round(float(self.get_parameter("host_window").value) * 1e9)
        self.hosts = HostsHeard(self, int(self.get_parameter("expected_hosts").value),
                                self._on_host_progress, listen=True)
        self.waiting_host = False
        self.experiment_over = False  # the last sample is out (status: experiment_finished)
        self.draining = False  # the samples are done, the hosts not yet
        self.last_answered_ns = -1  # lockstep: the newest sample whose command came
        self.host_waits = 0
        self.host_stalls = 0
        # message templates built once; each sample packs only the stamp and the numbers
        self.enc_force = WrenchEncoder("load_cell")
        self.enc_disp = JointsEncoder(("load_cylinder",), has_effort=False)
        self.enc_pres = PressureEncoder("load_cylinder")
        self.enc_clock = TimeEncoder()

        self.k = 0
        self.first_k = 0  # realtime: the sample the plant began at (0 unless it joined late)
        self.origin_ns = 0
        self.started = False
        self.rig_started = False
        self.finished = False
        self.sampled = False  # sample k measured and published
        self.dist: dict[int, DisturbanceMotion] = {}
        self.commands: dict[int, float] = {}
        self.latest_dist: DisturbanceMotion | None = None
        self.last_measurement: Any = None
        self.last_command_seen_ns = -1
        self.unanswered: deque[tuple[int, float]] = deque()  # (stamp, wall time published)
        self._blind = 0.0
        self._heard_at = 0.0  # monotonic time the newest command arrived
        self._excused = 0.0  # how long the plant has stood still since then
        self.last_dist = DisturbanceMotion(0.0, 0.0, 0.0)
        self.held = 0.0
        self.latest_command = 0.0
        self.latest_command_ns = -1
        self.late_commands = 0
        self.future_commands = 0  # realtime: commands stamped after the newest sample, ignored
        self.newest_sample_ns = -1  # realtime: the stamp of the newest sample published
        self.stale_disturbance = 0
        self.catch_up = 0
        self.timeouts = 0  # lockstep: went on without a command or a disturbance sample
        self.hosts_given_up = 0  # hosts gone: no longer waited for (pacing, end of a run)
        self.clock_resends = 0
        self._clock_ns = 0  # the last /clock sent
        self.latency = Stats()
        self.wait_disturbance = Stats()  # lockstep: /clock sent -> disturbance sample k in
        self.wait_command = Stats()  # lockstep: sample k sent -> its command in
        self._clock_sent = self._sample_sent = 0.0
        self._lockstep_t0 = 0.0
        self.lockstep_wall = 0.0
        self.ticks = TickTimer(self.dt)
        self._wait_since = time.monotonic()
        self._peer_deadline = time.monotonic() + peer_timeout
        self._ready_timer = self.create_timer(0.05, self._check_peers)
        self._cancel_tick: Any = None

    @property
    def clock_mode(self) -> str:
        return "lockstep" if self.lockstep else "realtime"

    # -- start-up ------------------------------------------------------------------------
    def _peers_ready(self) -> bool:
        need = list(self.get_parameter("expected_subscribers").value)
        have = [self.pub_force.get_subscription_count(), self.pub_disp.get_subscription_count(),
                self.pub_pres.get_subscription_count()]
        have_ctrl = self.count_publishers(self.resolve_topic_name("valve_command")) > 0
        have_dist = self.count_publishers(self.resolve_topic_name("disturbance/displacement")) > 0
        # the controller answers no sample without a reference
        have_ref = self.count_publishers(self.resolve_topic_name("reference")) > 0
        src_need = list(self.get_parameter("expected_source_subscribers").value)
        src_have = [self.count_subscribers(self.resolve_topic_name("reference")),
                    self.count_subscribers(self.resolve_topic_name("disturbance/displacement"))]
        ok = (all(h >= n for h, n in zip(have, need)) and have_ctrl and have_dist and have_ref
              and all(h >= n for h, n in zip(src_have, src_need)))
        if self.lockstep and self.pub_clock is not None:
            ok = ok and self.pub_clock.get_subscription_count() >= 1
        # lockstep: every host has said its readers have matched (HostProgress), or it would
        # lose what is sent before they have (realtime: the outlets hold until matched)
        return ok and (not self.lockstep or self.hosts.all_heard)

    def _check_peers(self) -> None:
        if self.started:
            return
        if not self._peers_ready():
            if time.monotonic() > self._peer_deadline:
                self.get_logger().error("peers did not appear in time; starting anyway")
            else:
                return
        self._ready_timer.cancel()
        self.started = True
        if self.lockstep:
            # discovery is asymmetric: give the reverse direction a moment to match as well
            time.sleep(0.5)
            self.get_logger().info("lockstep: starting")
            if not self.hosts.expected:
                # measured by hand (docs/timing.md): the sources sent their first samples
                # before the controller's readers had matched, sample 0 went unanswered, and
                # the plant went on after its timeout without the controller
                self.get_logger().warn(
                    "lockstep without the launcher's counts (expected_hosts 0, started by "
                    "hand?): nodes that come up after a source miss its first samples, and "
                    "the run is then neither complete nor deterministic; `ehfls launch "
                    "--clock lockstep` counts them")
            self._lockstep_t0 = time.perf_counter()
            self._publish_clock()
            self._lockstep_progress()
            self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)
        else:
            self.origin_ns = realtime_origin_ns(float(self.get_parameter("start_time").value),
                                                self.dt, BY_HAND_START_DELAY_NS)
            ahead = (self.origin_ns - grid_now_ns()) / 1e9
            if ahead >= 0:
                self.get_logger().info(f"realtime: sample 0 in {ahead:.3f} s")
            else:
                self.get_logger().warn(f"realtime: starting {-ahead:.3f} s after sample 0 was "
                                       "due (peers late)")
            self._publish_status()  # says sample 0's stamp: the sources started by hand follow
            # on the grid just before sample 0, so that its first tick is sample 0's
            delay = max(0.0, ahead - 0.9 * self.dt)
            self._start_timer = self.create_timer(delay, self._start_realtime)

    def _start_realtime(self) -> None:
        self._start_timer.cancel()
        self._heard_at = time.monotonic()
        # ticks on the sample instants, as the A/D interrupt of the xPC target, first of the
        # nodes of its process that tick
        self.ticks.on_grid(self.origin_ns)
        self._cancel_tick = shared_grid_tick(self.dt, self.origin_ns, 0.0, self._tick)

    # -- subscriptions -----------------------------------------------------------------------
    def _on_disturbance(self, msg: Joints, _received_ns: int) -> None:
        try:
            i = msg.name.index(TRUE_JOINT)
            motion = DisturbanceMotion(float(msg.position[i]), float(msg.velocity[i]),
                                       float(msg.effort[i]))
        except (ValueError, IndexError):
            self.get_logger().warn("disturbance/displacement without a true-motion entry; ignored",
                                   throttle_duration_sec=5.0)
            return
        if not all(map(_finite, motion)):
            self.get_logger().warn("non-finite disturbance motion ignored", throttle_duration_sec=5.0)
            return
        self.dist[msg.stamp_ns] = motion
        if self.lockstep:
            self._lockstep_progress()
        else:
            self.latest_dist = motion
            while len(self.dist) > PENDING_DISTURBANCE:
                self.dist.pop(next(iter(self.dist)))

    def _on_command(self, msg: Vector3, received_ns: int) -> None:
        u = msg.x
        if not _finite(u):
            self.get_logger().warn("non-finite valve command ignored", throttle_duration_sec=5.0)
            return
        ns = msg.stamp_ns
        if self.lockstep:
            self.commands[ns] = u
            self._lockstep_progress()
            return
        if ns > self.newest_sample_ns:
            # stamped after the newest sample: it answers none. A controller whose inputs
            # went stale after a stall of the plant sends its safe command so, at the wall
            # clock; taken as the newest, it made the answers to the samples before it look
            # old, and the watchdog tripped on a live controller
            self.future_commands += 1
            return
        if ns > self.latest_command_ns:
            self.latest_command, self.latest_command_ns = u, ns
            self._heard_at, self._excused = time.monotonic(), 0.0
            self.latency.add((received_ns - ns) / 1e9)

    # -- the sample ----------------------------------------------------------------------------
    def _measure_and_publish(self, stamp_ns: int, dist: DisturbanceMotion) -> None:
        if not self.rig_started:
            self.rig.reset(dist)  # at rest, the sensor unloaded, wherever x_ex starts
            self.rig_started = True
        self.rig.set_disturbance_position(dist.position)
        m = self.rig.measure()
        self.last_measurement = m
        self.pub_force.publish(self.enc_force.encode(stamp_ns, m.force))
        self.pub_disp.publish(self.enc_disp.encode(stamp_ns, (m.position,), (m.velocity,), ()))
        self.pub_pres.publish(self.enc_pres.encode(stamp_ns, m.pressure))

    def _publish_clock(self) -> None:
        assert self.pub_clock is not None
        if self.k % CLOCK_EVERY == 0:
            self._clock_ns = sample_ns(self.k, self.dt)
            self.pub_clock.publish(self.enc_clock.encode(self._clock_ns))
        self._wait_since = time.monotonic()
        self._clock_sent = time.perf_counter()

    def _lockstep_progress(self) -> None:
        while self.started and not self.finished and not self.draining:
            t_ns = sample_ns(self.k, self.dt)
            if not self.sampled:
                d = self.dist.get(t_ns)
                if d is None:
                    return
                self.last_dist = d
                self._measure_and_publish(t_ns, d)
                self.sampled = True
                now = time.perf_counter()
                self.wait_disturbance.add(now - self._clock_sent)
                self._sample_sent = now
            u = self.commands.pop(t_ns, None)
            if u is None and not self.controller_lost:
                return
            if u is not None:
                self.controller_lost = False
                self.last_answered_ns = t_ns
                self.wait_command.add(time.perf_counter() - self._sample_sent)
            self._apply(self.k, u)
            self.rig.advance(self.held, self.last_dist)
            self.dist.pop(t_ns, None)
            self.k += 1
            self.sampled = False
            if self.n_samples >= 0 and self.k >= self.n_samples:
                self.lockstep_wall = time.perf_counter() - self._lockstep_t0
                self.get_logger().info(f"lockstep: {self.k} samples done in {self.lockstep_wall:.2f} s "
                                       f"({self.k * self.dt / self.lockstep_wall:.2f}x real time)")
                self._end_when_hosts_have_all()
                return
            if self._host_behind():
                self.waiting_host = True
                self.host_waits += 1
                self._wait_since = time.monotonic()
                return
            self._publish_clock()

    def _host_behind(self) -> bool:
        """Lockstep back-pressure: is the slowest host more than host_window behind?"""
        if not self.hosts.expected:
            return False
        slowest = (min(self.hosts.samples.values())
                   if self.hosts.all_heard else -1)
        return sample_ns(self.k, self.dt) - slowest > self.host_window_ns

    def _on_host_progress(self) -> None:
        if self.waiting_host and not self._host_behind():
            self._resume_after_host()
        elif self.draining and self._hosts_have_all():
            self.get_logger().info(f"{self.clock_mode}: the hosts had taken the last sample "
                                   f"{time.monotonic() - self._wait_since:.3f} s after it")
            self._end()

    def _hosts_have_all(self) -> bool:
        """After the last sample: has every host taken it and the last command? (Lockstep: a
        host starved of CPU by a rig at real-time priority, such as another rig's, can be up
        to host_window behind; what its middleware had not yet received when it was stopped
        was lost. Realtime: the plant's process ended right after its last sample, and that
        sample went missing from the bag in 2 of about 20 runs of the whole-graph stall test;
        likely, a reader drops the samples of a writer that has unmatched, docs/timing.md.)"""
        if not self.hosts.all_heard:
            return False
        last = sample_ns(self.k - 1, self.dt, self.origin_ns)
        return (min(self.hosts.samples.values(), default=last) >= last
                and min(self.hosts.commands.values(), default=last) >= self.last_answered_ns)

    def _end_when_hosts_have_all(self) -> None:
        """The last sample is out: say so (the controller expects no more), and end when the
        hosts have taken it and the last command (the process's writers must outlive that)."""
        self.experiment_over = True
        self._publish_status()
        if not self.hosts.required or self._hosts_have_all():
            self._end()
        else:
            self.draining = True
            self._wait_since = time.monotonic()
            if not self.lockstep:  # bounded as in lockstep (command_timeout)
                self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)

    def _end(self) -> None:
        self.draining = False
        self.finished = True

    def _resume_after_host(self) -> None:
        self.waiting_host = False
        self._publish_clock()
        self._lockstep_progress()

    def _check_timeout(self) -> None:
        if self.finished:
            return
        waited = time.monotonic() - self._wait_since
        limit = float(self.get_parameter("command_timeout").value)
        if self.waiting_host or self.draining:
            if waited > limit:
                alive = self.count_publishers(self.resolve_topic_name("host_progress"))
                if alive >= self.hosts.required:
                    # slow, not gone (starved of CPU, say): waiting loses nothing
                    self.host_stalls += 1
                    self._wait_since = time.monotonic()
                    self.get_logger().warn(f"{self.clock_mode}: the host's readers are {limit:.1f} s "
                                           f"behind at sample {self.k} ({self.hosts.samples}); "
                                           "waiting for them")
                    return
                self.hosts_given_up += 1
                self.get_logger().error(f"{self.clock_mode}: no progress from the host's readers "
                                        f"({self.hosts.samples}; {alive} of "
                                        f"{self.hosts.required} there) for {limit:.1f} s at "
                                        f"sample {self.k}; "
                                        + ("ending without them" if self.draining
                                           else "going on without pacing by them"))
                self.hosts.give_up()
                if self.draining:
                    self._end()
                else:
                    self._resume_after_host()
            return
        if waited > CLOCK_RESEND_PERIOD and self.pub_clock is not None:
            # a /clock reader matched after the clock was sent never saw it (VOLATILE; the
            # time sources' readers are not counted before the start): say it again. Sources
            # and time sources take a repeated clock as no change.
            self.pub_clock.publish(self.enc_clock.encode(self._clock_ns))
            self.clock_resends += 1
        if waited > limit:
            self.timeouts += 1
            what = "command" if self.sampled else "disturbance sample"
            self.get_logger().error(f"lockstep: no {what} for sample {self.k} after {limit:.1f} s")
            self._wait_since = time.monotonic()
            if self.sampled:
                # the controller is gone: go on without it (the watchdog trips, the valve
                # goes to null) rather than freeze the rig; a command for the current sample
                # brings it back
                self.controller_lost = True
                self._lockstep_progress()

    # -- safety ------------------------------------------------------------------------------
    def _apply(self, k: int, command: float | None, silent: float | None = None,
               lag: float | None = None) -> None:
        """Decide the valve voltage for sample k through the interlocks."""
        m = self.last_measurement
        readings = (Readings(m.force, m.position, m.pressure, self.last_dist.position)
                    if m is not None else None)
        u, events = self.safety.step(k, None if command is None else
                                     dac_output(command, self.rig_params), self.held, readings,
                                     silent, lag)
        self.held = u
        for ev in events:
            self._report(ev)

    def _report(self, ev: Event) -> None:
        t = sample_ns(ev.sample, self.dt, self.origin_ns) / 1e9
        text = (f"{ev.source} trip at sample {ev.sample} (t = {t:.3f} s): value {ev.value:.6g}, "
                f"limit {ev.limit:.6g}, action {ev.action}")
        if ev.action == "indicate":  # one severity per call site (rclpy requires it)
            self.get_logger().warn(text)
        else:
            self.get_logger().error(text)
        self._publish_status(ev)

    def _publish_status(self, ev: Event | None = None) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = ns_to_stamp(sample_ns(self.k, self.dt, self.origin_ns))
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}/interlocks",
                              hardware_id="ehfls")
        latched = self.safety.latched
        if latched is not None:
            st.level = DiagnosticStatus.ERROR
            st.message = f"{latched.source} fault latched: valve {latched.action}"
        elif ev is not None:
            st.level = DiagnosticStatus.WARN
            st.message = f"{ev.source} limit indicated"
        elif self.experiment_over:
            st.level = DiagnosticStatus.OK
            st.message = "experiment finished"
        else:
            st.level = DiagnosticStatus.OK
            st.message = "ok"
        values = {"latched": latched.source if latched else "", "trips": len(self.safety.events),
                  "missed_commands": self.safety.missed, "sample": self.k,
                  # read by the controller: no sample after this is late, the run is over
                  EXPERIMENT_FINISHED_KEY: "true" if self.experiment_over else "false"}
        if self.started and not self.lockstep:
            values[SAMPLE_0_KEY] = self.origin_ns
        if ev is not None:
            values.update({"event": ev.source, "event_sample": ev.sample,
                           "event_value": f"{ev.value:.9g}", "event_limit": f"{ev.limit:.9g}",
                           "event_action": ev.action})
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub_status.publish(arr)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self.safety.reset()
        response.success, response.message = ok, message
        if ok:
            self.get_logger().info(f"reset_faults: {message}")
        else:
            self.get_logger().warn(f"reset_faults: {message}")
        self._publish_status()
        return response

    def _tick(self) -> None:
        # samples missed by a late tick are integrated and published in a burst, and counted
        # as catch-ups. How late this tick is: time the plant itself was not running, so
        # could not take the commands that arrived; the watchdog does not blame the
        # controller for it
        now_ns = grid_now_ns()
        self._blind = self.ticks.tick(now_ns)
        self._excused += self._blind
        if not self.rig_started and not self._first_sample():
            return  # the rig starts at rest where the disturbance cylinder is: wait for it
        due = sample_due(now_ns, self.origin_ns, self.dt)
        if due > self.k:
            self.catch_up += due - self.k
        while self.k <= due and not self.experiment_over:
            self._realtime_sample()

    def _first_sample(self) -> bool:
        """Realtime: is the disturbance sample to begin at in? Sample 0, or, when the plant
        starts more than PENDING_DISTURBANCE samples late (or was restarted), the earliest it
        has: it joins the running experiment there, as a restarted source does, rather than
        emulate seconds of an uncontrolled rig in one burst."""
        stamps = [s for s in self.dist if s >= self.origin_ns]
        if not stamps:
            return False
        first = min(stamps)
        if first != self.origin_ns:
            self.k = self.first_k = round((first - self.origin_ns) / (self.dt * 1e9))
            self.get_logger().warn(f"joining the running experiment at sample {self.k}")
        return True

    def _realtime_sample(self) -> None:
        if self.rig_started:
            prev_ns = sample_ns(self.k - 1, self.dt, self.origin_ns)
            if self.latest_command_ns < prev_ns:
                self.late_commands += 1  # the command answering sample k-1 has not arrived
            # a command is fresh when a newer one than at the last sample has arrived. The
            # watchdog, in wall time: how long since a new command last arrived, less the time
            # the plant itself stood still since then (a stall of the plant, or of the whole
            # machine, is not the controller's); for arming, how long the oldest unanswered
            # sample has waited
            fresh = self.latest_command_ns > self.last_command_seen_ns
            self.last_command_seen_ns = self.latest_command_ns
            while self.unanswered and self.unanswered[0][0] <= self.latest_command_ns:
                self.unanswered.popleft()
            now = time.monotonic()
            silent = max(0.0, now - self._heard_at - self._excused) / self.dt
            lag = (max(0.0, now - self.unanswered[0][1] - self._blind) / self.dt
                   if self.unanswered else 0.0)
            self._apply(self.k - 1, self.latest_command if fresh else None, silent, lag)
            self.rig.advance(self.held, self.last_dist)
        stamp = sample_ns(self.k, self.dt, self.origin_ns)
        exact = self.dist.pop(stamp, None)
        if exact is not None:
            self.last_dist = exact
        elif self.latest_dist is not None:
            self.last_dist = self.latest_dist
            self.stale_disturbance += 1
        self._measure_and_publish(stamp, self.last_dist)
        self.newest_sample_ns = stamp
        self.unanswered.append((stamp, time.monotonic()))
        if len(self.unanswered) > 10000:
            self.unanswered.popleft()
        self.k += 1
        if self.n_samples >= 0 and self.k >= self.n_samples:
            if self._cancel_tick is not None:
                self._cancel_tick()
            self.last_answered_ns = self.latest_command_ns
            self._end_when_hosts_have_all()

    def close(self) -> None:
        write_json(self.get_parameter("stats_file").value, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.k, "first_sample": self.first_k,
            "late_commands": self.late_commands, "future_commands": self.future_commands,
            "lockstep_timeouts": self.timeouts, "hosts_given_up": self.hosts_given_up,
            "lockstep_clock_resends": self.clock_resends,
            "lockstep_host_waits": self.host_waits, "lockstep_host_stalls": self.host_stalls,
            "stale_disturbance_samples": self.stale_disturbance,
            "catch_up_samples": self.catch_up,
            "timer": self.ticks.summary(), "command_latency_s": self.latency.summary(),
            "lockstep_wait_disturbance_s": self.wait_disturbance.summary(),
            "lockstep_wait_command_s": self.wait_command.summary(),
            "lockstep_wall_s": self.lockstep_wall,
            "safety_events": [ev._asdict() for ev in self.safety.events],
        })


def _finite(x: float) -> bool:
    return x == x and x not in (float("inf"), float("-inf"))


def main(args: list[str] | None = None) -> int:
    from .common import run_nodes

    return run_nodes([lambda a: PlantSim(a)], args)
