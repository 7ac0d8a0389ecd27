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
from ..core.detectors import Sensed
from ..core.disturbance import DisturbanceSample
from ..core.faults import PLANT_TARGETS, Fault, FaultSet, change_text
from ..core.hifi import load_side
from ..core.mismatch import design_model, scaled
from ..core.rig import DisturbanceMotion, dac_output
from ..core.safety import Event, Readings, SafetySupervisor, load_safety
from ..interface import (
    CHAMBER_A_FRAME,
    CHAMBER_B_FRAME,
    CHAMBER_TOPICS,
    DISTURBANCE_JOINT,
    DISTURBANCE_TRUE_JOINT,
    EXPERIMENT_FINISHED_KEY,
    FORCE_FRAME,
    LOAD_JOINT,
    LONGEST_STALL_KEY,
    OVERLOADED_KEY,
    PLANT_OUTPUTS,
    SAMPLE_0_KEY,
    SOURCE_OUTPUTS,
    sample_index,
    sample_ns,
)
from ..parameters import PlantParams, parse_faults, parse_mismatch
from ..protocol.arbiter import UNKNOWN, CommandArbiter
from ..protocol.overload import OverloadWatch
from ..protocol.plant import (
    Apply,
    Clock,
    Done,
    LockstepStepper,
    RealtimeStepper,
    RunEnd,
    Sample,
    WaitHost,
    timeout_decision,
)
from ..protocol.timing import Stats, TickTimer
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
from ..ros.handshake import HostsHeard
from ..ros.params import declare_params, refuse_invalid, updated
from ..ros.qos import CLOCK_QOS, SIGNAL_QOS, STATUS_QOS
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
WAITING_SAY_PERIOD = 2.0  # s: how often the plant says what it waits for at start-up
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
        self.rig = load_side(self.rig_params, self.p.seed)
        # injected faults (core/faults.py): on the readings, the valve and the cylinder
        self.faults = FaultSet(seed=self.p.seed)
        self.peak_true_force = 0.0  # N, with faults: what the specimen took (not the reading)
        self._last_out_at = 0.0
        # s from the last sample out to the hosts' having it (None: not, or given up)
        self.hosts_drain_s: float | None = None
        self.hosts_max_lag_s = 0.0  # realtime: the hosts' readers' largest lag behind it, s
        self.n_samples = round(self.p.duration / self.dt) if self.p.duration > 0 else -1
        spath = self.p.safety_config
        # the error detectors work from the rig's design model (its catalogue values), not
        # from the truth
        self.safety = SafetySupervisor(load_safety(Path(spath) if spath else None),
                                       piston_area=self.rig_params.load_cylinder.piston_area,
                                       design=design_model(self.p.preset,
                                                           self.p.design_config or None))
        # the force reference by stamp, for the following-error detector (the reference
        # generator runs ahead of the plant)
        self.references: dict[int, float] = {}
        self.reference = 0.0
        self.pub_status = self.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        self.create_service(Trigger, "~/reset_faults", self._on_reset)
        self.create_timer(0.5, self._publish_status)

        self.pub_force = publish_raw(self, WrenchStamped, "force", SIGNAL_QOS)
        self.pub_disp = publish_raw(self, JointState, "displacement", SIGNAL_QOS)
        self.pub_pres = publish_raw(self, FluidPressure, "pressure", SIGNAL_QOS)
        # the chamber transducers, where the load side has them (plant_model hifi)
        self.pub_chambers = tuple(publish_raw(self, FluidPressure, t, SIGNAL_QOS)
                                  for t in CHAMBER_TOPICS) if self.rig.has_chambers else ()
        self.pub_clock = (self.create_publisher(ClockMsg, "/clock", CLOCK_QOS) if self.lockstep
                          else None)
        # exclusive control of the valve: the writers in the graph (protocol/arbiter.py)
        self.arbiter = CommandArbiter(self.p.command_source)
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
        self.host_stalls = 0
        self.hosts_given_up = 0  # hosts gone: no longer waited for (pacing, end of a run)
        self.timeouts = 0  # lockstep: went on without a command or a disturbance sample
        self.clock_resends = 0
        # message templates built once; each sample packs only the stamp and the numbers
        self.enc_force = WrenchEncoder(FORCE_FRAME)
        self.enc_disp = JointsEncoder((LOAD_JOINT,), has_effort=False)
        self.enc_pres = PressureEncoder(LOAD_JOINT)
        self.enc_chambers = (PressureEncoder(CHAMBER_A_FRAME), PressureEncoder(CHAMBER_B_FRAME))
        self.enc_clock = TimeEncoder()

        self.origin_ns = 0
        self.started = False
        self.rig_started = False
        self.last_measurement: Any = None
        # the disturbance cylinder's true motion (the coupling) and what its sensors read
        self.last_dist = DisturbanceSample(DisturbanceMotion(0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        self.held = 0.0
        self.latency = Stats()
        self.wait_disturbance = Stats()  # lockstep: /clock sent -> disturbance sample k in
        self.wait_command = Stats()  # lockstep: sample k sent -> its command in
        self._clock_ns = 0  # the last /clock sent
        self._clock_sent = self._sample_sent = 0.0
        self._lockstep_t0 = 0.0
        self.lockstep_wall = 0.0
        self.ticks = TickTimer(self.dt)
        self.overload = OverloadWatch(self.p.overload_stall, self.p.overload_action)
        self._wait_since = time.monotonic()
        self._host_moves, self._hosts_moved_at = 0, time.monotonic()  # hosts' last progress
        self._peer_deadline = time.monotonic() + self.p.peer_timeout
        self._waiting_said = time.monotonic()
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

    def _advance(self, k: int) -> None:
        """Integrate sample k with the held voltage, through the valve's and the cylinder's
        injected faults."""
        u = self.held
        if self.faults.faults:
            t = k * self.dt
            u = self.faults.valve(t, u)
            self.rig.leak_factor = self.faults.leak_factor(t)
        self.rig.advance(u, self.last_dist.true)

    # -- start-up ------------------------------------------------------------------------
    def _missing_peers(self) -> list[str]:
        """What sample 0 still waits for (nothing: the peers are there)."""
        missing = []
        outlets = (self.pub_force, self.pub_disp, self.pub_pres)
        for name, outlet, need in zip(PLANT_OUTPUTS, outlets, self.p.expected_subscribers):
            if (have := outlet.get_subscription_count()) < need:
                missing.append(f"{name}: {have} of {need} readers")
        for name, outlet in zip(CHAMBER_TOPICS, self.pub_chambers):  # pressure's readers
            need = self.p.expected_subscribers[2]
            if (have := outlet.get_subscription_count()) < need:
                missing.append(f"{name}: {have} of {need} readers")
        # a controller (the valve's), the sources (the controller answers no sample without
        # a reference)
        for topic, who in (("valve_command", "a controller publishing valve_command"),
                           ("disturbance/displacement", "the disturbance actuator"),
                           ("reference", "a reference generator")):
            if self.count_publishers(self.resolve_topic_name(topic)) == 0:
                missing.append(who)
        for topic, need in zip(SOURCE_OUTPUTS, self.p.expected_source_subscribers):
            if (have := self.count_subscribers(self.resolve_topic_name(topic))) < need:
                missing.append(f"{topic}: {have} of {need} readers")
        if self.lockstep and self.pub_clock is not None and \
                self.pub_clock.get_subscription_count() < 1:
            missing.append("a /clock reader")
        # lockstep: every host has said its readers have matched (HostProgress), or it would
        # lose what is sent before they have (realtime: the outlets hold until matched)
        if self.lockstep and not self.hosts.table.all_heard:
            missing.append(f"host_progress from {self.hosts.table.expected} hosts "
                           f"({len(self.hosts.table.samples)} heard)")
        return missing

    def _check_peers(self) -> None:
        if self.started:
            return
        missing = self._missing_peers()
        if missing:
            now = time.monotonic()
            if now > self._peer_deadline:
                logger(self).error(f"peers did not appear in time ({'; '.join(missing)}); "
                                   "starting anyway")
            else:
                if now - self._waiting_said >= WAITING_SAY_PERIOD:
                    self._waiting_said = now
                    logger(self).info(f"waiting for {'; '.join(missing)} (sample 0 in at most "
                                      f"{self._peer_deadline - now:.0f} s)")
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
            self._lockstep_t0 = time.perf_counter()
            self._do_clock(self.lock.start())
            self._lockstep_progress()
            self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)
        else:
            self.origin_ns = self.rt.origin_ns = realtime_origin_ns(
                self.p.start_time, self.dt, BY_HAND_START_DELAY_NS)
            ahead = (self.origin_ns - grid_now_ns()) / 1e9
            if ahead >= 0:
                logger(self).info(f"realtime: sample 0 in {ahead:.3f} s")
            else:
                logger(self).warn(f"realtime: starting {-ahead:.3f} s after sample 0 was "
                                       "due (peers late)")
            self._publish_status()  # says sample 0's stamp: the sources started by hand follow
            # on the grid just before sample 0, so that its first tick is sample 0's
            delay = max(0.0, ahead - 0.9 * self.dt)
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
        try:
            i = msg.name.index(DISTURBANCE_TRUE_JOINT)
            motion = DisturbanceMotion(float(msg.position[i]), float(msg.velocity[i]),
                                       float(msg.effort[i]))
        except (ValueError, IndexError):
            logger(self).warn("disturbance/displacement without a true-motion entry; ignored",
                                   throttle_duration_sec=5.0)
            return
        if not all(map(_finite, motion)):
            logger(self).warn("non-finite disturbance motion ignored", throttle_duration_sec=5.0)
            return
        if not self.guard.accept("disturbance/displacement", msg.stamp_ns):
            return  # a second writer's (protocol/writers.py)
        try:  # what the rig's controller reads of it, for the error detectors
            j = msg.name.index(DISTURBANCE_JOINT)
            sensed = DisturbanceSample(motion, float(msg.position[j]), float(msg.velocity[j]),
                                       float(msg.effort[j]))
        except (ValueError, IndexError):
            sensed = DisturbanceSample(motion, motion.position, motion.velocity,
                                       motion.acceleration)
        if self.lockstep:
            self.lock.disturbance(msg.stamp_ns, sensed)
            self._lockstep_progress()
        else:
            self.rt.disturbance(msg.stamp_ns, sensed)

    def _on_reference(self, msg: Wrench, _received_ns: int) -> None:
        if _finite(msg.force_x):
            refs = self.references
            refs[msg.stamp_ns] = msg.force_x
            while len(refs) > 200:  # the sources' lead is a dozen samples
                del refs[next(iter(refs))]

    def _reference_at(self, k: int) -> float:
        """Sample k's reference: the one with its stamp, else the last one had (one that
        comes late in realtime: the band and the time of the detector span samples)."""
        ns = sample_ns(k, self.dt, self.origin_ns)
        refs = self.references
        while refs:
            first = next(iter(refs))
            if first > ns:
                break
            self.reference = refs.pop(first)
        return self.reference

    def _on_command(self, msg: Vector3, received_ns: int) -> None:
        u = msg.x
        if not _finite(u):
            logger(self).warn("non-finite valve command ignored", throttle_duration_sec=5.0)
            return
        if self.arbiter.command(msg.stamp_ns, time.monotonic()):
            self._conflict_started(f"a second command for sample {msg.stamp_ns} "
                                   f"({msg.frame_id!r})")
        if self.lockstep:
            self.lock.command(msg.stamp_ns, u)
            self._lockstep_progress()
            return
        if self.rt.command(msg.stamp_ns, u, time.monotonic()).accepted:
            self.latency.add((received_ns - msg.stamp_ns) / 1e9)

    # -- exclusive control -------------------------------------------------------------------
    def _conflict_started(self, why: str) -> None:
        logger(self).error(f"command source conflict: a second writer on valve_command ({why}; "
                           f"writers {', '.join(self.arbiter.writers) or 'none seen yet'}); "
                           f"{self.arbiter.owner or 'none'} has control")
        for ev in self.safety.conflict(self.k, max(len(self.arbiter.writers), 2), 0.0,
                                       self.held):
            self._report(ev)

    def _watch_writers(self) -> None:
        """The writers of valve_command in the graph; during a conflict, its escalation and
        its end."""
        now = time.monotonic()
        count = self.count_publishers(self._command_topic)
        conflict = self.arbiter.conflict_since is not None
        if count != self._writers_count or conflict:
            self._writers_count = count
            names = writer_names(self, self._command_topic)
            if UNKNOWN in names:
                self._writers_count = -1  # look again at the next check
            if self.arbiter.graph(names, now):
                self._conflict_started(f"{len(names)} writers in the graph")
                return
        if not conflict:
            return
        if self.arbiter.one_writer_left(now):
            self.safety.conflict_over()
            logger(self).warn(f"command source conflict over: one writer left "
                              f"({', '.join(self.arbiter.writers) or 'none'}); `ehfls rig "
                              "reset` clears the fault")
            self._publish_status()
            return
        for ev in self.safety.conflict(self.k, len(self.arbiter.writers),
                                       self.arbiter.conflict_lasted(now), self.held):
            self._report(ev)

    # -- the sample ----------------------------------------------------------------------------
    def _measure_and_publish(self, stamp_ns: int, sample: DisturbanceSample) -> None:
        dist = sample.true
        if not self.rig_started:
            self.rig.reset(dist)  # at rest, the sensor unloaded, wherever x_ex starts
            self.rig_started = True
        self.rig.set_disturbance_position(dist.position)
        m = self.rig.measure()
        if self.pub_chambers:  # the chamber transducers (injected faults do not reach them)
            for outlet, enc, value in zip(self.pub_chambers, self.enc_chambers,
                                          (m.pressure_a, m.pressure_b)):
                outlet.publish(enc.encode(stamp_ns, value))
        if not self.faults.faults:
            self.last_measurement = m
            self.pub_force.publish(self.enc_force.encode(stamp_ns, m.force))
            self.pub_disp.publish(self.enc_disp.encode(stamp_ns, (m.position,), (m.velocity,),
                                                       ()))
            self.pub_pres.publish(self.enc_pres.encode(stamp_ns, m.pressure))
            return
        # the readings as the faulty transducers give them, to the controller and to the
        # interlocks alike (a dropped one: no message, the interlocks keep the last)
        t = sample_index(stamp_ns, self.dt, self.origin_ns) * self.dt
        self._faults_changed(t)
        self.peak_true_force = max(self.peak_true_force, abs(self.rig.true_force()))
        self.last_measurement, force, pos, pres = self.faults.load_readings(
            t, m, self.last_measurement or m)
        vel = self.last_measurement.velocity
        if force is not None:
            self.pub_force.publish(self.enc_force.encode(stamp_ns, force))
        if pos is not None:
            self.pub_disp.publish(self.enc_disp.encode(stamp_ns, (pos,), (vel,), ()))
        if pres is not None:
            self.pub_pres.publish(self.enc_pres.encode(stamp_ns, pres))

    def _do_clock(self, c: Clock) -> None:
        assert self.pub_clock is not None
        if c.send:
            self._clock_ns = c.stamp_ns
            self.pub_clock.publish(self.enc_clock.encode(self._clock_ns))
        self._wait_since = time.monotonic()
        self._clock_sent = time.perf_counter()

    def _lockstep_progress(self) -> None:
        while (action := self.lock.next_action()) is not None:
            if isinstance(action, Sample):
                self.last_dist = action.disturbance
                self._measure_and_publish(action.stamp_ns, action.disturbance)
                now = time.perf_counter()
                self.wait_disturbance.add(now - self._clock_sent)
                self._sample_sent = now
            elif isinstance(action, Apply):
                if action.command is not None:
                    self.wait_command.add(time.perf_counter() - self._sample_sent)
                self._apply(action.k, action.command)
                self._advance(action.k)
            elif isinstance(action, Done):
                self.lockstep_wall = time.perf_counter() - self._lockstep_t0
                speed = action.samples * self.dt / self.lockstep_wall
                logger(self).info(f"lockstep: {action.samples} samples done in "
                                       f"{self.lockstep_wall:.2f} s ({speed:.2f}x real time)")
                self.last_answered_ns = self.lock.last_answered_ns
                self._end_when_hosts_have_all()
            elif isinstance(action, WaitHost):
                self._wait_since = time.monotonic()
                return  # until a host's progress, or the next input, moves it on
            else:
                self._do_clock(action)

    def _last_sample_ns(self) -> int:
        return sample_ns(self.k - 1, self.dt, self.origin_ns)

    def _on_host_progress(self) -> None:
        if not self.lockstep and self.rig_started and not self.end.over:
            # how far the hosts' readers are behind the newest sample (beyond the writers'
            # history they lose samples: starved of CPU)
            taken = [v for v in self.hosts.table.samples.values() if v >= 0]
            if taken:
                lag = (self._last_sample_ns() - min(taken)) / 1e9
                if lag > self.hosts_max_lag_s:
                    self.hosts_max_lag_s = lag
        if self.lockstep and (clock := self.lock.host_progress()) is not None:
            self._do_clock(clock)
            self._lockstep_progress()
        elif self.end.host_progress(self.hosts.table, self._last_sample_ns(),
                                    self.last_answered_ns):
            self.hosts_drain_s = time.monotonic() - self._last_out_at
            logger(self).info(f"{self.clock_mode}: the hosts had taken the last sample "
                                   f"{self.hosts_drain_s:.3f} s after it")

    def _end_when_hosts_have_all(self) -> None:
        """The last sample is out: say so (the controller expects no more), and end when the
        hosts have taken it and the last command (the process's writers must outlive that)."""
        self.end.over = True
        self._last_out_at = time.monotonic()
        self.hosts_drain_s = 0.0 if not self.hosts.table.required else None
        self._publish_status()
        if not self.end.last_sample_out(self.hosts.table, self._last_sample_ns(),
                                        self.last_answered_ns):
            self._wait_since = time.monotonic()
            if not self.lockstep:  # bounded as in lockstep (command_timeout)
                self._timeout_timer = self.create_timer(CLOCK_RESEND_PERIOD, self._check_timeout)

    def _check_timeout(self) -> None:
        if self.end.finished:
            return
        waited = time.monotonic() - self._wait_since
        limit = self.p.command_timeout
        waiting_hosts = self.lock.waiting_host or self.end.draining
        alive = (self.count_publishers(self.resolve_topic_name("host_progress"))
                 if waiting_hosts and waited > limit else 0)
        now = time.monotonic()
        if self.hosts.table.moves != self._host_moves:
            self._host_moves, self._hosts_moved_at = self.hosts.table.moves, now
        d = timeout_decision(waited, limit, CLOCK_RESEND_PERIOD, waiting_hosts, alive,
                             self.hosts.table.required, self.lockstep,
                             now - self._hosts_moved_at)
        if d.hosts == "slow":
            self.host_stalls += 1
            self._wait_since = time.monotonic()
            logger(self).warn(f"{self.clock_mode}: the host's readers are {limit:.1f} s "
                                   f"behind at sample {self.k} ({self.hosts.table.samples}); "
                                   "waiting for them")
            return
        if d.hosts == "gone":
            self.hosts_given_up += 1
            draining = self.end.draining
            logger(self).error(f"{self.clock_mode}: no progress from the host's readers "
                                    f"({self.hosts.table.samples}; {alive} of "
                                    f"{self.hosts.table.required} there) for {limit:.1f} s at "
                                    f"sample {self.k}; "
                                    + ("ending without them" if draining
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
            self.clock_resends += 1
        if d.input_timeout:
            self.timeouts += 1
            what = "command" if self.lock.sampled else "disturbance sample"
            logger(self).error(f"lockstep: no {what} for sample {self.k} after {limit:.1f} s")
            self._wait_since = time.monotonic()
            if self.lock.sampled:
                # the controller is gone: go on without it (the watchdog trips, the valve
                # goes to null) rather than freeze the rig; a command for the current sample
                # brings it back
                self.lock.lose_controller()
                self._lockstep_progress()

    # -- safety ------------------------------------------------------------------------------
    def _apply(self, k: int, command: float | None, silent: float | None = None,
               lag: float | None = None) -> None:
        """Decide the valve voltage for sample k through the interlocks."""
        m = self.last_measurement
        readings = sensed = None
        if m is not None:
            readings = Readings(m.force, m.position, m.pressure, self.last_dist.true.position)
            d = self.last_dist
            sensed = Sensed(self._reference_at(k), m.force, m.position, m.pressure, m.pressure_a,
                            m.pressure_b, d.position, d.acceleration)
        u, events = self.safety.step(k, None if command is None else
                                     dac_output(command, self.rig_params), self.held, readings,
                                     silent, lag, sensed)
        self.held = u
        for ev in events:
            self._report(ev)

    def _report(self, ev: Event) -> None:
        t = sample_ns(ev.sample, self.dt, self.origin_ns) / 1e9
        text = (f"{ev.source} trip at sample {ev.sample} (t = {t:.3f} s): value {ev.value:.6g}, "
                f"limit {ev.limit:.6g}, action {ev.action}")
        if ev.action == "indicate":  # one severity per call site (rclpy requires it)
            logger(self).warn(text)
        else:
            logger(self).error(text)
        self._publish_status(ev)

    def _publish_status(self, ev: Event | None = None, fault_change: str = "") -> None:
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
        elif self.overload.halted:
            st.level = DiagnosticStatus.ERROR
            st.message = "halted: overload"
        elif self.end.over:
            st.level = DiagnosticStatus.OK
            st.message = "experiment finished"
        else:
            st.level = DiagnosticStatus.OK
            st.message = "ok"
        values = {"latched": latched.source if latched else "", "trips": len(self.safety.events),
                  "missed_commands": self.safety.missed, "sample": self.k,
                  "command_source": self.arbiter.owner or "",
                  "command_conflict": "true" if self.safety.conflicting else "false",
                  "command_writers": ";".join(self.arbiter.writers),
                  # read by the controller: no sample after this is late, the run is over
                  EXPERIMENT_FINISHED_KEY: "true" if self.end.over else "false"}
        if self.started and not self.lockstep:
            values[SAMPLE_0_KEY] = self.origin_ns
            values[OVERLOADED_KEY] = "true" if self.overload.stalls_over else "false"
            values[LONGEST_STALL_KEY] = f"{self.overload.longest_s:.6f}"
            values["overload_halted"] = "true" if self.overload.halted else "false"
        values["faults_active"] = "; ".join(f.describe() for f in self.faults.active_now)
        if fault_change:
            values["fault_change"] = fault_change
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
        if late > 0.0 and self.rig_started:
            self._check_overload(late + self.dt)
            if self.end.over:
                return
        if not self.rig_started:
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
        what = self.overload.report().describe()
        if halt:
            logger(self).error(f"realtime: overload, a stall of {period * 1e3:.1f} ms (limit "
                               f"{self.p.overload_stall * 1e3:.1f} ms) at sample {self.rt.k}; "
                               "halting: valve to null, the run ends")
            self.held = 0.0
            if self._cancel_tick is not None:
                self._cancel_tick()
            self.last_answered_ns = self.rt.latest_command_ns
            self._end_when_hosts_have_all()
        else:
            logger(self).warn(f"realtime: overload, a stall of {period * 1e3:.1f} ms (limit "
                              f"{self.p.overload_stall * 1e3:.1f} ms) at sample {self.rt.k}; "
                              f"the run goes on, marked overloaded ({what})")
            self._publish_status()

    def _realtime_sample(self) -> None:
        if self.rig_started:
            a = self.rt.answer(time.monotonic())
            self._apply(self.rt.k - 1, a.command, a.silent, a.lag)
            self._advance(self.rt.k - 1)
        stamp, dist = self.rt.take_sample()
        if dist is not None:
            self.last_dist = dist
        # said out before its messages go: a controller in this process (the composed
        # layout) answers while they are being delivered
        last = self.rt.published(stamp, time.monotonic())
        self._measure_and_publish(stamp, self.last_dist)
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
            "lockstep_timeouts": self.timeouts, "hosts_given_up": self.hosts_given_up,
            "lockstep_clock_resends": self.clock_resends,
            "lockstep_host_waits": self.lock.host_waits, "lockstep_host_stalls": self.host_stalls,
            "stale_disturbance_samples": self.rt.stale_disturbance,
            "catch_up_samples": self.rt.catch_up,
            "timer": timer_summary(self.ticks), "command_latency_s": self.latency.summary(),
            "lockstep_wait_disturbance_s": self.wait_disturbance.summary(),
            "lockstep_wait_command_s": self.wait_command.summary(),
            "lockstep_wall_s": self.lockstep_wall,
            "safety_events": [ev._asdict() for ev in self.safety.events],
            "command_source": self.arbiter.owner, "command_conflicts": self.arbiter.conflicts,
            "duplicate_commands": self.arbiter.duplicates,
            "other_command_writers": sorted(self.arbiter.others),
            "overload": self.overload.report().as_dict() if not self.lockstep else None,
            "writers": self.guard.report(),
            "sample_0_stamp_ns": self.origin_ns if self.started and not self.lockstep else None,
            # the newest sample each host said it had taken (graph-clock ns)
            "hosts_taken_ns": dict(self.hosts.table.last_taken),
            "valve_voltage_at_end": self.held,  # V, what the D/A held at the last sample
            "hosts_drain_s": self.hosts_drain_s, "hosts_max_lag_s": self.hosts_max_lag_s,
            "peak_true_force_N": self.peak_true_force if self.faults.faults else None,
        })


def _finite(x: float) -> bool:
    return x == x and x not in (float("inf"), float("-inf"))


def main(args: list[str] | None = None) -> int:
    if node_help("plant_sim", args):
        return 0
    return run_nodes([lambda a: PlantSim(a)], args)
