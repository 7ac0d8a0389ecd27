"""plant_sim: the emulated hardware (load cylinder, servo-valve, force sensor, A/D, D/A).

Publishes ``force``, ``displacement`` and ``pressure`` for every sample; subscribes
``valve_command`` and ``disturbance/displacement`` (interface.py). realtime: a 1 kHz tick on
the sample grid; each tick integrates the last sample with the newest command that has
arrived, then samples the sensors. lockstep: the node is the clock master; it publishes
``/clock``, samples when the disturbance sample k is in, and integrates sample k only when
the command answering sample k has arrived. The stepping, pacing and end-of-run decisions
are ``protocol/plant.py``'s, the load side at one sample ``core/hardware.py``'s; this module
and its clock modes (``plant_clocks.py``) are their wiring (docs/architecture.md).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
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
    sample_ns,
)
from ..parameters import PlantParams, parse_faults, parse_mismatch
from ..protocol.arbiter import UNKNOWN, CommandArbiter, ConflictNews, ValveControl
from ..protocol.plant import RunEnd, TimeoutWatch
from ..protocol.plant_inputs import ReferenceBuffer, disturbance_sample
from ..protocol.startup import Need, StartGate, missing_peers
from ..protocol.status import PlantState, event_text, interlocks_status
from ..protocol.writers import SampleGuard
from ..ros.bus import publish_raw, subscribe_raw
from ..ros.clock import ns_to_stamp, steady_timer
from ..ros.diagnostics import DiagnosticsOut
from ..ros.handshake import HostsHeard
from ..ros.log import logger
from ..ros.params import declare_params, refuse_invalid, updated
from ..ros.qos import SIGNAL_QOS
from ..ros.runner import node_help, run_nodes, write_json
from ..ros.sched import realtime_priority
from ..ros.wire import (
    Joints,
    JointsEncoder,
    PressureEncoder,
    Vector3,
    Wrench,
    WrenchEncoder,
    decode_joints,
    decode_vector3,
    decode_wrench,
)
from ..ros.writers import WriterWatch, writer_names
from .plant_clocks import CLOCK_RESEND_PERIOD, LockstepClock, RealtimeClock

WRITERS_CHECK_PERIOD = 0.01  # s: how often the writers of valve_command are looked at


class PlantSim(Node):
    def __init__(self, args: list[str] | None = None, name: str = "plant_sim"):
        super().__init__(name)
        self.p = declare_params(self, PlantParams)
        refuse_invalid(self, lambda: self.p)
        self.add_post_set_parameters_callback(self._after_set)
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
        self.create_timer(0.5, self.publish_status)

        self.pub_force = publish_raw(self, WrenchStamped, "force", SIGNAL_QOS)
        self.pub_disp = publish_raw(self, JointState, "displacement", SIGNAL_QOS)
        self.pub_pres = publish_raw(self, FluidPressure, "pressure", SIGNAL_QOS)
        # the chamber transducers, where the load side has them (plant_model hifi)
        self.pub_chambers = tuple(publish_raw(self, FluidPressure, t, SIGNAL_QOS)
                                  for t in CHAMBER_TOPICS) if self.hw.plant.has_chambers else ()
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
        self.end = RunEnd()
        self.last_answered_ns = -1  # the newest sample whose command came (at the end)
        self.waits = TimeoutWatch(time.monotonic(), CLOCK_RESEND_PERIOD)
        # message templates built once; each sample packs only the stamp and the numbers
        self.enc_force = WrenchEncoder(FORCE_FRAME)
        self.enc_disp = JointsEncoder((LOAD_JOINT,), has_effort=False)
        self.enc_pres = PressureEncoder(LOAD_JOINT)
        self.enc_chambers = (PressureEncoder(CHAMBER_A_FRAME), PressureEncoder(CHAMBER_B_FRAME))

        self.origin_ns = 0  # sample 0's stamp (the realtime grid's; 0 in lockstep)
        self.started = False
        # the disturbance cylinder's true motion (the coupling) and what its sensors read
        self.last_dist = DisturbanceSample(DisturbanceMotion(0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        self.mode = (LockstepClock(self) if self.p.clock_mode == "lockstep"
                     else RealtimeClock(self))
        self.gate = StartGate(time.monotonic(), self.p.peer_timeout)
        self._ready_timer = self.create_timer(0.05, self._check_peers)
        if self.p.faults != "[]":
            self._set_faults(parse_faults(self.p.faults, PLANT_TARGETS))

    @property
    def k(self) -> int:
        """The sample the plant is at."""
        return self.mode.k

    @property
    def finished(self) -> bool:
        return self.end.finished

    @property
    def clock_mode(self) -> str:
        return self.mode.name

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
            self.publish_status(fault_change=change_text(*change))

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
        return needs + self.mode.needs()

    def _check_peers(self) -> None:
        table = self.hosts.table
        step = self.gate.check(time.monotonic(), missing_peers(
            self._needs(), table.expected, self.mode.hosts_heard()))
        if step.error:  # one severity per call site (rclpy requires it)
            logger(self).error(step.say)
        elif step.say:
            logger(self).info(step.say)
        if not step.start:
            return
        self._ready_timer.cancel()
        self.started = True
        self.mode.start()

    # -- subscriptions -----------------------------------------------------------------------
    def _on_disturbance(self, msg: Joints, _received_ns: int) -> None:
        sample = disturbance_sample(msg.name, msg.position, msg.velocity, msg.effort)
        if isinstance(sample, str):
            logger(self).warn(sample, throttle_duration_sec=5.0)
            return
        if not self.guard.accept("disturbance/displacement", msg.stamp_ns):
            return  # a second writer's (protocol/writers.py)
        self.mode.disturbance(msg.stamp_ns, sample)

    def _on_reference(self, msg: Wrench, _received_ns: int) -> None:
        self.references.add(msg.stamp_ns, msg.force_x)

    def _on_command(self, msg: Vector3, received_ns: int) -> None:
        u = msg.x
        if not math.isfinite(u):
            logger(self).warn("non-finite valve command ignored", throttle_duration_sec=5.0)
            return
        self._conflict(self.control.command(msg.stamp_ns, msg.frame_id, time.monotonic(),
                                            self.k, self.hw.held))
        self.mode.command(msg.stamp_ns, u, received_ns)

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
            self.publish_status()

    # -- the sample ----------------------------------------------------------------------------
    def measure_and_publish(self, k: int, stamp_ns: int) -> None:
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

    def last_sample_ns(self) -> int:
        return sample_ns(self.k - 1, self.dt, self.origin_ns)

    def _on_host_progress(self) -> None:
        if self.mode.host_progress():
            return  # it moved the lockstep clock on
        if self.end.host_progress(self.hosts.table, self.last_sample_ns(),
                                    self.last_answered_ns, time.monotonic()):
            logger(self).info(f"{self.clock_mode}: the hosts had taken the last sample "
                              f"{self.end.drain_s:.3f} s after it")

    def end_when_hosts_have_all(self) -> None:
        """The last sample is out: say so (the controller expects no more), and end when the
        hosts have taken it and the last command (the process's writers must outlive that)."""
        done = self.end.last_sample_out(self.hosts.table, self.last_sample_ns(),
                                        self.last_answered_ns, time.monotonic())
        self.publish_status()
        if not done:
            self.waits.waiting(time.monotonic())

    def check_timeout(self) -> None:
        if self.end.finished:
            return
        limit = self.p.command_timeout
        d = self.waits.check(time.monotonic(), limit, self.mode.waiting_host or self.end.draining,
                             self.hosts.table, lambda: self.count_publishers(
                                 self.resolve_topic_name("host_progress")),
                             self.mode.name == "lockstep")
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
                self.mode.hosts_gone()
            return
        self.mode.on_timeout(d, limit)

    # -- safety ------------------------------------------------------------------------------
    def apply(self, k: int, command: float | None, silent: float | None = None,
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
        self.publish_status(ev)

    def publish_status(self, ev: Event | None = None, fault_change: str = "") -> None:
        sup = self.safety
        status = interlocks_status(PlantState(
            self.k, sup.latched, len(sup.events), sup.missed, self.arbiter.owner or "",
            sup.conflicting, self.arbiter.writers, self.end.over,
            [f.describe() for f in self.faults.active_now], self.mode.realtime_state(), ev,
            fault_change))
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
        self.publish_status()
        return response

    def close(self) -> None:
        w = self.waits
        write_json(self.p.stats_file, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.k, **self.mode.stats(),
            "lockstep_timeouts": w.timeouts, "hosts_given_up": w.hosts_given_up,
            "lockstep_clock_resends": w.clock_resends, "lockstep_host_stalls": w.host_stalls,
            "safety_events": [ev._asdict() for ev in self.safety.events],
            "command_source": self.arbiter.owner, "command_conflicts": self.arbiter.conflicts,
            "duplicate_commands": self.arbiter.duplicates,
            "other_command_writers": sorted(self.arbiter.others),
            "writers": self.guard.report(),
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
