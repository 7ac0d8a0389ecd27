"""plant_sim: the emulated hardware (load cylinder, servo-valve, force sensor, A/D, D/A).

Publishes ``force``, ``displacement`` and ``pressure`` for every sample; subscribes
``valve_command`` and ``disturbance/displacement`` (interface.py). realtime: a 1 kHz tick on
the sample grid; each tick integrates the last sample with the newest command that has
arrived, then samples the sensors. lockstep: the node is the clock master; it publishes
``/clock``, samples when the disturbance sample k is in, and integrates sample k only when
the command answering sample k has arrived. The stepping, pacing and end-of-run decisions
are ``protocol/plant.py``'s; this module is their wiring (docs/architecture.md).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger

from ..core.config import load_rig
from ..core.disturbance import DisturbanceSample
from ..core.faults import PLANT_TARGETS, Fault, change_text
from ..core.hardware import LoadHardware
from ..core.mismatch import design_model, scaled
from ..core.rig import DisturbanceMotion
from ..core.safety import Event, SafetySupervisor, load_safety
from ..interface import (
    CHAMBER_A_FRAME,
    CHAMBER_B_FRAME,
    CHAMBER_TOPICS,
    FORCE_FRAME,
    LOAD_JOINT,
    PLANT_OUTPUTS,
    SOURCE_OUTPUTS,
    sample_index,
    sample_ns,
)
from ..parameters import PlantParams, parse_faults, parse_mismatch
from ..protocol.arbiter import UNKNOWN, CommandArbiter, ConflictNews, ValveControl
from ..protocol.overload import OverloadWatch
from ..protocol.plant import (
    Apply,
    Clock,
    Done,
    LockstepStepper,
    RealtimeStepper,
    RunEnd,
    Sample,
    TimeoutWatch,
    WaitHost,
)
from ..protocol.plant_inputs import ReferenceBuffer, disturbance_sample
from ..protocol.startup import Need, StartGate, missing_peers, realtime_start
from ..protocol.status import PlantState, RealtimeState, event_text, interlocks_status
from ..protocol.timing import LockstepTiming, Stats, TickTimer
from ..protocol.writers import SampleGuard
from ..ros.bus import publish_raw, subscribe_raw
from ..ros.clock import (
    grid_now_ns,
    ns_to_stamp,
    realtime_origin_ns,
    shared_grid_tick,
    steady_timer,
    timer_summary,
)
from ..ros.diagnostics import DiagnosticsOut
from ..ros.handshake import HostsHeard
from ..ros.params import declare_params, refuse_invalid, updated
from ..ros.qos import CLOCK_QOS, SIGNAL_QOS
from ..ros.runner import logger, node_help, run_nodes, write_json
from ..ros.sched import realtime_priority
from ..ros.wire import (
    Joints,
    JointsEncoder,
    PressureEncoder,
    TimeEncoder,
    Vector3,
    Wrench,
    WrenchEncoder,
    decode_joints,
    decode_vector3,
    decode_wrench,
)
from ..ros.writers import WriterWatch, writer_names

CLOCK_RESEND_PERIOD = 0.1  # s: lockstep, repeat /clock while waiting this long
WRITERS_CHECK_PERIOD = 0.01  # s: how often the writers of valve_command are looked at
# started by hand (no start_time): sample 0 this long after the peers are there. The sources
# start again from their sample 0 there once they hear it on status; a source whose process
# has just started can hear it a few tenths of a second after it is said
BY_HAND_START_DELAY_NS = 1_000_000_000


class PlantSim(Node):
    def __init__(self, args: list[str] | None = None, name: str = "plant_sim"):
        super().__init__(name)
        self.p = declare_params(self, PlantParams)
        refuse_invalid(self, lambda: self.p)
        self.add_post_set_parameters_callback(self._after_set)
        self.lockstep = self.p.clock_mode == "lockstep"
        # the plant's truth: rig_config's rig, scaled by the mismatch (the controller's model
        # is its own rig_config's, unscaled)
        base = load_rig(self.p.preset, Path(self.p.rig_config) if self.p.rig_config else None)
        if self.p.plant_model:
            base = base.with_plant_model(self.p.plant_model)
        self.rig_params = scaled(base, parse_mismatch(self.p.mismatch))
        self.dt = self.rig_params.integration.sample_time
        self.n_samples = round(self.p.duration / self.dt) if self.p.duration > 0 else -1
        spath = self.p.safety_config
        # the load side, its faults and interlocks (core/hardware.py, as offline); the error
        # detectors work from the rig's design model (its catalogue values), not the truth
        self.hw = LoadHardware(self.rig_params, self.p.seed, SafetySupervisor(
            load_safety(Path(spath) if spath else None),
            piston_area=self.rig_params.load_cylinder.piston_area,
            design=design_model(self.p.preset, self.p.design_config or None)))
        self.safety, self.faults = self.hw.safety, self.hw.faults
        self.references = ReferenceBuffer()  # for the following-error detector
        self.pub_status = DiagnosticsOut(self, "status")
        self.create_service(Trigger, "~/reset_faults", self._on_reset)
        self.create_timer(0.5, self._publish_status)

        self.pub_force = publish_raw(self, WrenchStamped, "force", SIGNAL_QOS)
        self.pub_disp = publish_raw(self, JointState, "displacement", SIGNAL_QOS)
        self.pub_pres = publish_raw(self, FluidPressure, "pressure", SIGNAL_QOS)
        # the chamber transducers, where the load side has them (plant_model hifi)
        self.pub_chambers = tuple(publish_raw(self, FluidPressure, t, SIGNAL_QOS)
                                  for t in CHAMBER_TOPICS) if self.hw.plant.has_chambers else ()
        self.pub_clock = (self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if self.lockstep
                          else None)
        # exclusive control of the valve: the writers in the graph (protocol/arbiter.py)
        self.arbiter = CommandArbiter(self.p.command_source)
        self.control = ValveControl(self.arbiter, self.safety)
        self._writers_count = 0
        self._command_topic = self.resolve_topic_name("valve_command")
        steady_timer(self, WRITERS_CHECK_PERIOD, self._watch_writers)
        subscribe_raw(self, Vector3Stamped, "valve_command", decode_vector3, self._on_command,
                      SIGNAL_QOS)
        subscribe_raw(self, JointState, "disturbance/displacement", decode_joints,
                      self._on_disturbance, SIGNAL_QOS)
        subscribe_raw(self, WrenchStamped, "reference", decode_wrench, self._on_reference,
                      SIGNAL_QOS)
        # one writer of the disturbance (valve_command's is the arbiter's)
        self.guard = SampleGuard()
        self.writers = WriterWatch(self, ["disturbance/displacement"], self.guard)
        # lockstep: paced by the hosts and ended when they have the last sample; realtime:
        # ended when they have it
        self.hosts = HostsHeard(self, self.p.expected_hosts, self._on_host_progress, listen=True)
        window_ns = round(self.p.host_window * 1e9)
        self.lock: LockstepStepper[DisturbanceSample] = LockstepStepper(
            self.dt, self.n_samples, self.hosts.table, window_ns)
        self.rt: RealtimeStepper[DisturbanceSample] = RealtimeStepper(self.dt, 0, self.n_samples)
        self.end = RunEnd()
        self.last_answered_ns = -1  # the newest sample whose command came (at the end)
        self.waits = TimeoutWatch(time.monotonic(), CLOCK_RESEND_PERIOD)
        # message templates built once; each sample packs only the stamp and the numbers
        self.enc_force = WrenchEncoder(FORCE_FRAME)
        self.enc_disp = JointsEncoder((LOAD_JOINT,), has_effort=False)
        self.enc_pres = PressureEncoder(LOAD_JOINT)
        self.enc_chambers = (PressureEncoder(CHAMBER_A_FRAME), PressureEncoder(CHAMBER_B_FRAME))
        self.enc_clock = TimeEncoder()

        self.origin_ns = 0
        self.started = False
        # the disturbance cylinder's true motion (the coupling) and what its sensors read
        self.last_dist = DisturbanceSample(DisturbanceMotion(0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        self.latency = Stats()
        self.timing = LockstepTiming()
        self._clock_ns = 0  # the last /clock sent
        self.ticks = TickTimer(self.dt)
        self.overload = OverloadWatch(self.p.overload_stall, self.p.overload_action)
        self.gate = StartGate(time.monotonic(), self.p.peer_timeout)
        self._ready_timer = self.create_timer(0.05, self._check_peers)
        self._cancel_tick: Any = None
        if self.p.faults != "[]":
            self._set_faults(parse_faults(self.p.faults, PLANT_TARGETS))

    @property
    def k(self) -> int:
        """The sample the plant is at."""
        return self.lock.k if self.lockstep else self.rt.k

    @property
    def finished(self) -> bool:
        return self.end.finished

    @property
    def clock_mode(self) -> str:
        return self.p.clock_mode

    def _after_set(self, params: list[Any]) -> None:
        old = self.p.faults
        self.p = updated(self.p, params)
        if self.p.faults != old:
            self._set_faults(parse_faults(self.p.faults, PLANT_TARGETS))

    # -- faults ------------------------------------------------------------------------------
    def _set_faults(self, faults: tuple[Fault, ...]) -> None:
        """A new list of injected faults; one given at once starts at the current sample."""
        now = self.k * self.dt
        self.faults.replace(faults, now)
        logger(self).warn("faults: " + ("; ".join(f.describe() for f in self.faults.faults)
                                        or "none"))
        self._faults_changed(now)

    def _faults_changed(self, t: float) -> None:
        """Say on status which faults are active when that changes (the bag records it)."""
        change = self.faults.changes(t)
        if change is not None:
            self._publish_status(fault_change=change_text(*change))

    # -- start-up ------------------------------------------------------------------------
    def _needs(self) -> list[Need]:
        """The graph as sample 0 needs it: each outlet's readers, the inputs' writers (a
        controller, the sources: the controller answers no sample without a reference)."""
        readers = self.p.expected_subscribers
        needs = [Need(n, o.get_subscription_count(), need) for n, o, need in
                 zip(PLANT_OUTPUTS, (self.pub_force, self.pub_disp, self.pub_pres), readers)]
        needs += [Need(n, o.get_subscription_count(), readers[2])  # pressure's readers
                  for n, o in zip(CHAMBER_TOPICS, self.pub_chambers)]
        needs += [Need(who, self.count_publishers(self.resolve_topic_name(topic)), 1, False)
                  for topic, who in (("valve_command", "a controller publishing valve_command"),
                                     ("disturbance/displacement", "the disturbance actuator"),
                                     ("reference", "a reference generator"))]
        needs += [Need(t, self.count_subscribers(self.resolve_topic_name(t)), need) for t, need
                  in zip(SOURCE_OUTPUTS, self.p.expected_source_subscribers)]
        if self.pub_clock is not None:
            needs.append(Need("a /clock reader", self.pub_clock.get_subscription_count(), 1,
                              False))
        return needs

    def _check_peers(self) -> None:
        # lockstep: every host has said its readers have matched (HostProgress), or it would
        # lose what is sent before they have (realtime: the outlets hold until matched)
        table = self.hosts.table
        step = self.gate.check(time.monotonic(), missing_peers(
            self._needs(), table.expected, len(table.samples) if self.lockstep else None))
        if step.error:  # one severity per call site (rclpy requires it)
            logger(self).error(step.say)
        elif step.say:
            logger(self).info(step.say)
        if not step.start:
            return
        self._ready_timer.cancel()
        self.started = True
        if self.lockstep:
            # discovery is asymmetric: give the reverse direction a moment to match as well
            time.sleep(0.5)
            logger(self).info("lockstep: starting")
            if not self.hosts.table.expected:
                # nodes that come up after a source miss its first samples (docs/architecture.md)
                logger(self).warn(
                    "lockstep without the launcher's counts (expected_hosts 0, started by "
                    "hand?): nodes that come up after a source miss its first samples, and "
                    "the run is then neither complete nor deterministic; `ehfls launch "
                    "--clock lockstep` counts them")
            self.timing.start(time.perf_counter())
            self._do_clock(self.lock.start())
            self._lockstep_progress()
            self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)
        else:
            self.origin_ns = self.rt.origin_ns = realtime_origin_ns(
                self.p.start_time, self.dt, BY_HAND_START_DELAY_NS)
            delay, text, late = realtime_start(self.origin_ns, grid_now_ns(), self.dt)
            if late:  # one severity per call site (rclpy requires it)
                logger(self).warn(text)
            else:
                logger(self).info(text)
            self._publish_status()  # says sample 0's stamp: the sources started by hand follow
            self._start_timer = self.create_timer(delay, self._start_realtime)

    def _start_realtime(self) -> None:
        self._start_timer.cancel()
        self.rt.start(time.monotonic())
        # ticks on the sample instants, as the A/D interrupt of the xPC target, first of the
        # nodes of its process that tick
        self.ticks.on_grid(self.origin_ns)
        self._cancel_tick = shared_grid_tick(self.dt, self.origin_ns, 0.0, self._tick)

    # -- subscriptions -----------------------------------------------------------------------
    def _on_disturbance(self, msg: Joints, _received_ns: int) -> None:
        sample = disturbance_sample(msg.name, msg.position, msg.velocity, msg.effort)
        if isinstance(sample, str):
            logger(self).warn(sample, throttle_duration_sec=5.0)
            return
        if not self.guard.accept("disturbance/displacement", msg.stamp_ns):
            return  # a second writer's (protocol/writers.py)
        if self.lockstep:
            self.lock.disturbance(msg.stamp_ns, sample)
            self._lockstep_progress()
        else:
            self.rt.disturbance(msg.stamp_ns, sample)

    def _on_reference(self, msg: Wrench, _received_ns: int) -> None:
        self.references.add(msg.stamp_ns, msg.force_x)

    def _on_command(self, msg: Vector3, received_ns: int) -> None:
        u = msg.x
        if not math.isfinite(u):
            logger(self).warn("non-finite valve command ignored", throttle_duration_sec=5.0)
            return
        self._conflict(self.control.command(msg.stamp_ns, msg.frame_id, time.monotonic(),
                                            self.k, self.hw.held))
        if self.lockstep:
            self.lock.command(msg.stamp_ns, u)
            self._lockstep_progress()
            return
        if self.rt.command(msg.stamp_ns, u, time.monotonic()).accepted:
            self.latency.add((received_ns - msg.stamp_ns) / 1e9)

    # -- exclusive control (protocol/arbiter.py) -----------------------------------------
    def _watch_writers(self) -> None:
        """The writers of valve_command in the graph (looked at when their count changes
        and during a conflict)."""
        count, names = self.count_publishers(self._command_topic), None
        if count != self._writers_count or self.arbiter.conflict_since is not None:
            names = writer_names(self, self._command_topic)
            self._writers_count = -1 if UNKNOWN in names else count  # -1: look again
        self._conflict(self.control.watch(names, time.monotonic(), self.k, self.hw.held))

    def _conflict(self, news: ConflictNews | None) -> None:
        if news is None:
            return
        if news.error:  # one severity per call site (rclpy requires it)
            logger(self).error(news.say)
        elif news.say:
            logger(self).warn(news.say)
        for ev in news.events:
            self._report(ev)
        if news.over:
            self._publish_status()

    # -- the sample ----------------------------------------------------------------------------
    def _measure_and_publish(self, k: int, stamp_ns: int) -> None:
        """Sample k through the A/D: the readings as the faulty transducers give them, to
        the controller and to the interlocks alike (a dropped one: no message, the
        interlocks keep the last); the chamber transducers take no injected fault."""
        if self.faults.faults:
            self._faults_changed(k * self.dt)
        m, force, pos, pres = self.hw.sample(k, self.last_dist.true)
        for outlet, enc, value in zip(self.pub_chambers, self.enc_chambers,
                                      (m.pressure_a, m.pressure_b)):
            outlet.publish(enc.encode(stamp_ns, value))
        if force is not None:
            self.pub_force.publish(self.enc_force.encode(stamp_ns, force))
        if pos is not None:
            self.pub_disp.publish(self.enc_disp.encode(stamp_ns, (pos,), (m.velocity,), ()))
        if pres is not None:
            self.pub_pres.publish(self.enc_pres.encode(stamp_ns, pres))

    def _do_clock(self, c: Clock) -> None:
        assert self.pub_clock is not None
        if c.send:
            self._clock_ns = c.stamp_ns
            self.pub_clock.publish(self.enc_clock.encode(self._clock_ns))
        self.waits.waiting(time.monotonic())
        self.timing.clock_sent(time.perf_counter())

    def _lockstep_progress(self) -> None:
        while (action := self.lock.next_action()) is not None:
            if isinstance(action, Sample):
                self.last_dist = action.disturbance
                self._measure_and_publish(action.k, action.stamp_ns)
                self.timing.sample_sent(time.perf_counter())
            elif isinstance(action, Apply):
                if action.command is not None:
                    self.timing.command_in(time.perf_counter())
                self._apply(action.k, action.command)
            elif isinstance(action, Done):
                logger(self).info(self.timing.done(time.perf_counter(), action.samples, self.dt))
                self.last_answered_ns = self.lock.last_answered_ns
                self._end_when_hosts_have_all()
            elif isinstance(action, WaitHost):
                self.waits.waiting(time.monotonic())
                return  # until a host's progress, or the next input, moves it on
            else:
                self._do_clock(action)

    def _last_sample_ns(self) -> int:
        return sample_ns(self.k - 1, self.dt, self.origin_ns)

    def _on_host_progress(self) -> None:
        if not self.lockstep and self.hw.started:
            self.end.progress(self.hosts.table, self._last_sample_ns())
        if self.lockstep and (clock := self.lock.host_progress()) is not None:
            self._do_clock(clock)
            self._lockstep_progress()
        elif self.end.host_progress(self.hosts.table, self._last_sample_ns(),
                                    self.last_answered_ns, time.monotonic()):
            logger(self).info(f"{self.clock_mode}: the hosts had taken the last sample "
                              f"{self.end.drain_s:.3f} s after it")

    def _end_when_hosts_have_all(self) -> None:
        """The last sample is out: say so (the controller expects no more), and end when the
        hosts have taken it and the last command (the process's writers must outlive that)."""
        done = self.end.last_sample_out(self.hosts.table, self._last_sample_ns(),
                                        self.last_answered_ns, time.monotonic())
        self._publish_status()
        if not done:
            self.waits.waiting(time.monotonic())
            if not self.lockstep:  # bounded as in lockstep (command_timeout)
                self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)

    def _check_timeout(self) -> None:
        if self.end.finished:
            return
        limit = self.p.command_timeout
        d = self.waits.check(time.monotonic(), limit, self.lock.waiting_host or self.end.draining,
                             self.hosts.table, lambda: self.count_publishers(
                                 self.resolve_topic_name("host_progress")), self.lockstep)
        at = f"at sample {self.k}"
        if d.hosts == "slow":
            logger(self).warn(f"{self.clock_mode}: the host's readers are {limit:.1f} s behind "
                              f"{at} ({self.hosts.table.samples}); waiting for them")
        elif d.hosts == "gone":
            draining = self.end.draining
            logger(self).error(f"{self.clock_mode}: no progress from the host's readers "
                               f"({self.hosts.table.samples}; {self.waits.alive} of "
                               f"{self.hosts.table.required} there) for {limit:.1f} s {at}; " +
                               ("ending without them" if draining
                                else "going on without pacing by them"))
            self.hosts.give_up()
            if draining:
                self.end.finish()
            else:
                self._do_clock(self.lock.resume())
                self._lockstep_progress()
            return
        if d.resend_clock and self.pub_clock is not None:
            # a /clock reader matched after the clock was sent never saw it (VOLATILE; the
            # time sources' readers are not counted before the start): say it again. Sources
            # and time sources take a repeated clock as no change.
            self.pub_clock.publish(self.enc_clock.encode(self._clock_ns))
        if d.input_timeout:
            what = "command" if self.lock.sampled else "disturbance sample"
            logger(self).error(f"lockstep: no {what} for sample {self.k} after {limit:.1f} s")
            if self.lock.sampled:
                # the controller is gone: go on without it (the watchdog trips, the valve
                # goes to null) rather than freeze the rig; a command for the current sample
                # brings it back
                self.lock.lose_controller()
                self._lockstep_progress()

    # -- safety ------------------------------------------------------------------------------
    def _apply(self, k: int, command: float | None, silent: float | None = None,
               lag: float | None = None) -> None:
        """The command for sample k through the interlocks, and the sample integrated."""
        ref = self.references.at(sample_ns(k, self.dt, self.origin_ns))
        for ev in self.hw.actuate(k, command, self.last_dist, ref, silent, lag):
            self._report(ev)

    def _report(self, ev: Event) -> None:
        text = event_text(ev, sample_ns(ev.sample, self.dt, self.origin_ns) / 1e9)
        if ev.action == "indicate":  # one severity per call site (rclpy requires it)
            logger(self).warn(text)
        else:
            logger(self).error(text)
        self._publish_status(ev)

    def _publish_status(self, ev: Event | None = None, fault_change: str = "") -> None:
        sup, ov = self.safety, self.overload
        rt = (RealtimeState(self.origin_ns, ov.stalls_over > 0, ov.longest_s, ov.halted)
              if self.started and not self.lockstep else None)
        status = interlocks_status(PlantState(
            self.k, sup.latched, len(sup.events), sup.missed, self.arbiter.owner or "",
            sup.conflicting, self.arbiter.writers, self.end.over,
            [f.describe() for f in self.faults.active_now], rt, ev, fault_change))
        arr = DiagnosticArray()
        arr.header.stamp = ns_to_stamp(sample_ns(self.k, self.dt, self.origin_ns))
        arr.status = [DiagnosticStatus(
            level=bytes((status.level,)), name=f"{self.get_fully_qualified_name()}/interlocks",
            message=status.message,
            values=[KeyValue(key=k, value=v) for k, v in status.values.items()])]
        self.pub_status.publish(arr)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self.safety.reset()
        response.success, response.message = ok, message
        if ok:
            logger(self).info(f"reset_faults: {message}")
        else:
            logger(self).warn(f"reset_faults: {message}")
        self._publish_status()
        return response

    # -- realtime ------------------------------------------------------------------------------
    def _tick(self) -> None:
        # samples missed by a late tick are integrated and published in a burst (catch-up);
        # how late this tick is, is time the plant itself was not running, which the
        # watchdog does not count against the controller
        now_ns = grid_now_ns()
        late = self.ticks.tick(now_ns)
        self.rt.tick(late)
        if late > 0.0 and self.hw.started:
            self._check_overload(late + self.dt)
            if self.end.over:
                return
        if not self.hw.started:
            first = self.rt.first_sample()
            if first is None:
                return  # the rig starts at rest where the disturbance cylinder is: wait for it
            if first:
                logger(self).warn(f"joining the running experiment at sample {first}")
        due = self.rt.due(now_ns)
        while self.rt.k <= due and not self.end.over:
            self._realtime_sample()

    def _check_overload(self, period: float) -> None:
        first = self.overload.stalls_over == 0
        halt = self.overload.period(self.rt.k, period)
        if not (first and self.overload.stalls_over):
            return
        text = self.overload.stall_text(self.rt.k, period, halt)
        if not halt:
            logger(self).warn(text)
            self._publish_status()
            return
        logger(self).error(text)
        self.hw.held = 0.0
        if self._cancel_tick is not None:
            self._cancel_tick()
        self.last_answered_ns = self.rt.latest_command_ns
        self._end_when_hosts_have_all()

    def _realtime_sample(self) -> None:
        if self.hw.started:
            a = self.rt.answer(time.monotonic())
            self._apply(self.rt.k - 1, a.command, a.silent, a.lag)
        stamp, dist = self.rt.take_sample()
        if dist is not None:
            self.last_dist = dist
        # said out before its messages go: a controller in this process (the composed
        # layout) answers while they are being delivered
        last = self.rt.published(stamp, time.monotonic())
        self._measure_and_publish(sample_index(stamp, self.dt, self.origin_ns), stamp)
        if last:
            if self._cancel_tick is not None:
                self._cancel_tick()
            self.last_answered_ns = self.rt.latest_command_ns
            self._end_when_hosts_have_all()

    def close(self) -> None:
        write_json(self.p.stats_file, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.k, "first_sample": self.rt.first_k,
            "late_commands": self.rt.late_commands, "future_commands": self.rt.future_commands,
            "lockstep_timeouts": self.waits.timeouts, "hosts_given_up": self.waits.hosts_given_up,
            "lockstep_clock_resends": self.waits.clock_resends,
            "lockstep_host_waits": self.lock.host_waits,
            "lockstep_host_stalls": self.waits.host_stalls,
            "stale_disturbance_samples": self.rt.stale_disturbance,
            "catch_up_samples": self.rt.catch_up,
            "timer": timer_summary(self.ticks), "command_latency_s": self.latency.summary(),
            "lockstep_wait_disturbance_s": self.timing.wait_disturbance.summary(),
            "lockstep_wait_command_s": self.timing.wait_command.summary(),
            "lockstep_wall_s": self.timing.wall,
            "safety_events": [ev._asdict() for ev in self.safety.events],
            "command_source": self.arbiter.owner, "command_conflicts": self.arbiter.conflicts,
            "duplicate_commands": self.arbiter.duplicates,
            "other_command_writers": sorted(self.arbiter.others),
            "overload": self.overload.report().as_dict() if not self.lockstep else None,
            "writers": self.guard.report(),
            "sample_0_stamp_ns": self.origin_ns if self.started and not self.lockstep else None,
            # the newest sample each host said it had taken (graph-clock ns)
            "hosts_taken_ns": dict(self.hosts.table.last_taken),
            "valve_voltage_at_end": self.hw.held,  # V, what the D/A held at the last sample
            "hosts_drain_s": self.end.drain_s, "hosts_max_lag_s": self.end.max_lag_s,
            "peak_true_force_N": self.hw.peak_true_force if self.faults.faults else None,
        })


def main(args: list[str] | None = None) -> int:
    if node_help("plant_sim", args):
        return 0
    return run_nodes([lambda a: PlantSim(a)], args)
