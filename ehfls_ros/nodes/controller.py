"""controller: the force controller; ``algorithm`` picks the law and can change while running.

Subscribes ``force``, ``displacement``, ``pressure``, ``disturbance/displacement`` and
``reference``; when the plant's three sensor messages of one sample are in (and, in lockstep,
the disturbance and reference samples with the same stamp) it computes the command and
publishes ``valve_command`` (geometry_msgs/Vector3Stamped): ``vector.x`` the command (V),
``header.stamp`` that of the sensor sample it answers, ``header.frame_id`` the algorithm that
computed it (so a bag records when a swap happened).

Inputs are paired by stamp and their staleness watched by ``protocol/pairing.py``. Parameters
(``parameters.ControllerParams``): ``algorithm`` and every gain of every law as
``<algorithm>.<gain>`` with the schema's description, unit and range. A new value is validated
first (on-set callback: an unknown algorithm or an out-of-range gain is rejected with its
reason and the running law goes on); a valid one takes effect at the next sample boundary,
where the new law is activated from the current sample and the previous command (bumpless:
PID+VF loads its integrator, the backstepping laws decay the command offset over
``blend_time``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import FluidPressure, JointState

from ..core import laws
from ..core.config import ControllerConfig, load_controllers
from ..core.controllers import Controller, ControlSample
from ..core.errors import ConfigError, ControllerError
from ..core.mismatch import design_model
from ..interface import DISTURBANCE_JOINT, EXPERIMENT_FINISHED_KEY, plant_status
from ..parameters import ControllerParams
from ..protocol.pairing import InputWatch, Paired, SamplePairing
from ..protocol.timing import Stats
from ..protocol.writers import SampleGuard
from ..ros.bus import publish_raw, subscribe_raw
from ..ros.clock import grid_now_ns, stamp_to_ns
from ..ros.diagnostics import DiagnosticsOut
from ..ros.log import logger
from ..ros.params import check_parameter, declare_dataclass, declare_params, result, updated
from ..ros.qos import SIGNAL_QOS, STATUS_QOS
from ..ros.runner import node_help, run_nodes, write_json
from ..ros.sched import realtime_priority
from ..ros.wire import (
    Joints,
    Pressure,
    Vector3Encoder,
    Wrench,
    decode_joints,
    decode_pressure,
    decode_wrench,
)
from ..ros.writers import WriterWatch

STALE_CHECK_PERIOD = 0.005  # s: realtime, how often the inputs are checked for staleness
RESTART_NS = 100_000_000  # an input stamp this much older than the newest: a new run


class ControllerNode(Node):
    def __init__(self, args: list[str] | None = None):
        super().__init__("controller")
        self.p = declare_params(self, ControllerParams)
        self.lockstep = self.p.clock_mode == "lockstep"
        # every installed law (core/laws.py), its gains as parameters <law>.<gain>
        self.laws = laws.names()
        laws.law(self.p.algorithm)  # an unknown or broken one: a one-line error
        cpath = self.p.controllers_config
        self.config: ControllerConfig = load_controllers(Path(cpath) if cpath else None)
        gains: dict[str, Any] = {name: declare_dataclass(self, f"{name}.", self.config.gains(name))
                                 for name in self.laws}
        self.config = ControllerConfig(gains)
        rpath = self.p.rig_config
        # the design model, built as every offline tool builds it: the nominal rig with the
        # plant's preset, never the plant's truth
        self.rig = design_model(self.p.preset, rpath or None)
        self.algorithm = self.p.algorithm
        self.law: Controller = self._build(self.algorithm)
        self.law.activate(None, 0.0)
        self._pending: str | None = None
        self.switches = 0
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)

        self.pub = publish_raw(self, Vector3Stamped, "valve_command", SIGNAL_QOS)
        self.pub.hold_until_matched(self, self.p.expected_subscribers, self.p.peer_timeout)
        self._encoders: dict[str, Vector3Encoder] = {}  # one per algorithm (the frame_id)
        subscribe_raw(self, WrenchStamped, "force", decode_wrench, self._on_force, SIGNAL_QOS)
        subscribe_raw(self, JointState, "displacement", decode_joints, self._on_disp, SIGNAL_QOS)
        subscribe_raw(self, FluidPressure, "pressure", decode_pressure, self._on_pressure,
                      SIGNAL_QOS)
        subscribe_raw(self, JointState, "disturbance/displacement", decode_joints, self._on_dist,
                      SIGNAL_QOS)
        subscribe_raw(self, WrenchStamped, "reference", decode_wrench, self._on_ref, SIGNAL_QOS)
        if self.p.chamber_pressures:
            subscribe_raw(self, FluidPressure, "pressure_a", decode_pressure, self._on_pa,
                          SIGNAL_QOS)
            subscribe_raw(self, FluidPressure, "pressure_b", decode_pressure, self._on_pb,
                          SIGNAL_QOS)
        self.pairing = SamplePairing(self.lockstep, chambers=self.p.chamber_pressures)
        # one writer per input topic (protocol/writers.py); the controller outlives the
        # plant's runs: a stamp 0.1 s older than the newest is a new run's
        self.guard = SampleGuard(restart_ns=RESTART_NS)
        self.writers = WriterWatch(self, ["force", "displacement", "pressure",
                                          "disturbance/displacement", "reference"], self.guard)
        self.inputs = InputWatch(STALE_CHECK_PERIOD, time.monotonic())
        self.last_command = 0.0
        self.last_sample: ControlSample | None = None
        self.samples = 0
        self.bad_samples = 0
        self.safe_outputs = 0
        rig = self.rig
        # plausible ranges of each input: beyond them a reading is a sensor fault, not data
        self._ranges = (
            1.05 * rig.sensors.force.full_scale, 1.5 * rig.load_cylinder.half_stroke, 10.0,
            2.0 * rig.load_cylinder.supply_pressure, 1.5 * rig.disturbance_cylinder.half_stroke,
            10.0, 1.05 * rig.sensors.disturbance_acceleration.full_scale)
        self.pub_status = DiagnosticsOut(self, "status")
        if not self.lockstep:
            self.create_timer(STALE_CHECK_PERIOD, self._check_stale)
            self.create_subscription(DiagnosticArray, "status", self._on_status, STATUS_QOS)
        self.compute_time = Stats()
        # it serves experiments as they come and decides no end: its process ends with the
        # other nodes of that process (run_nodes), or when it is stopped
        self.finished: bool | None = None

    @staticmethod
    def preflight(args: list[str]) -> None:
        """Before the process takes its real-time priority (run_nodes): started by hand
        beside a running controller, do not become a second writer on the valve (the plant
        would raise a command source conflict, docs/interface.md). Looks with a node of the
        same name in a context of its own, at normal priority, for ``exclusive_check``
        seconds (the launcher, which starts the only controller, sets 0)."""
        import rclpy
        from rclpy.context import Context

        ctx = Context()
        rclpy.init(args=args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        node = Node("controller", context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        try:
            p = declare_params(node, ControllerParams)
            topic = node.resolve_topic_name("valve_command")
            deadline = time.monotonic() + p.exclusive_check
            while time.monotonic() < deadline:  # discovery runs in the middleware's threads
                writers = node.get_publishers_info_by_topic(topic)
                if writers:
                    raise ConfigError(
                        f"controller: {topic} already has a writer "
                        f"({_writer_names(node, topic, writers)}); a second controller on one "
                        "valve is a command source conflict, so this one does not start "
                        "(exclusive_check:=0.0 starts it anyway)")
                time.sleep(0.05)
        finally:
            node.destroy_node()
            ctx.try_shutdown()

    # -- parameters ----------------------------------------------------------------------------
    def _build(self, algorithm: str) -> Controller:
        return self.config.build(algorithm, self.rig)

    def _on_set(self, params: list[Any]) -> Any:
        for prm in params:
            if prm.name == "algorithm":
                reason = self._cannot_run(prm.value)
                if reason:
                    return result(f"{reason} (the running law {self.algorithm} goes on)")
            elif "." in prm.name and prm.name.split(".", 1)[0] in self.laws:
                algo, field = prm.name.split(".", 1)
                gains = self.config.gains(algo)
                if field not in {f.name for f in dataclasses.fields(gains)}:
                    return result(f"{prm.name}: unknown gain")
                spec = next(f.metadata.get("spec") for f in dataclasses.fields(gains)
                            if f.name == field)
                reason = check_parameter(spec, prm, getattr(gains, field))
                if reason is None:
                    try:
                        self.config.with_gains(algo, **{field: prm.value})
                    except ConfigError as exc:
                        reason = str(exc)
                if reason:
                    return result(f"{reason} (gain unchanged)")
        return result(None)

    def _cannot_run(self, value: Any) -> str | None:
        """Why ``value`` is no law this node can swap to, or None (it builds)."""
        if not isinstance(value, str) or value not in self.laws:
            return (f"algorithm must be one of the installed laws {', '.join(self.laws)}, "
                    f"got {value!r}")
        try:
            self._build(value)
        except ControllerError as exc:
            return str(exc)
        return None

    def _after_set(self, params: list[Any]) -> None:
        self.p = updated(self.p, params)
        changed = False
        for prm in params:
            if prm.name == "algorithm":
                self._pending = prm.value
            elif "." in prm.name and prm.name.split(".", 1)[0] in self.laws:
                algo, field = prm.name.split(".", 1)
                self.config = self.config.with_gains(algo, **{field: prm.value})
                changed = changed or algo == self.algorithm
        if changed and self._pending is None:
            self._pending = self.algorithm

    # -- inputs ----------------------------------------------------------------------------------
    def _on_force(self, msg: Wrench, _received_ns: int) -> None:
        if self.guard.accept("force", msg.stamp_ns):
            self._step(self.pairing.force(msg.stamp_ns, msg.force_x))

    def _on_disp(self, msg: Joints, _received_ns: int) -> None:
        try:
            pos, vel = float(msg.position[0]), float(msg.velocity[0])
        except IndexError:
            logger(self).warn("displacement without position/velocity ignored",
                                   throttle_duration_sec=5.0)
            return
        if self.guard.accept("displacement", msg.stamp_ns):
            self._step(self.pairing.displacement(msg.stamp_ns, pos, vel))

    def _on_pressure(self, msg: Pressure, _received_ns: int) -> None:
        if self.guard.accept("pressure", msg.stamp_ns):
            self._step(self.pairing.pressure(msg.stamp_ns, msg.fluid_pressure))

    def _on_pa(self, msg: Pressure, _received_ns: int) -> None:
        if self.guard.accept("pressure_a", msg.stamp_ns):
            self._step(self.pairing.pressure_a(msg.stamp_ns, msg.fluid_pressure))

    def _on_pb(self, msg: Pressure, _received_ns: int) -> None:
        if self.guard.accept("pressure_b", msg.stamp_ns):
            self._step(self.pairing.pressure_b(msg.stamp_ns, msg.fluid_pressure))

    def _on_dist(self, msg: Joints, _received_ns: int) -> None:
        try:
            i = msg.name.index(DISTURBANCE_JOINT)
            value = (float(msg.position[i]), float(msg.velocity[i]), float(msg.effort[i]))
        except (ValueError, IndexError):
            logger(self).warn("disturbance/displacement without disturbance_cylinder ignored",
                                   throttle_duration_sec=5.0)
            return
        if self.guard.accept("disturbance/displacement", msg.stamp_ns):
            self._step(self.pairing.disturbance(msg.stamp_ns, value))

    def _on_ref(self, msg: Wrench, _received_ns: int) -> None:
        if self.guard.accept("reference", msg.stamp_ns):
            self._step(self.pairing.reference(
                msg.stamp_ns, (msg.force_x, msg.torque_x, msg.torque_y, msg.torque_z)))

    # -- the control step ------------------------------------------------------------------------
    def _step(self, paired: Paired | None) -> None:
        if paired is None:
            return
        ns, d, r = paired.stamp_ns, paired.disturbance, paired.reference
        t0 = time.perf_counter()
        sample = ControlSample(ns * 1e-9, paired.force, paired.position, paired.velocity,
                               paired.pressure, d[0], d[1], d[2], *r, paired.pressure_a,
                               paired.pressure_b)
        reason = self._invalid(sample)
        if self.inputs.sample(ns, time.monotonic()):
            self._status(0, "inputs fresh again")
        if reason is not None:
            # a bad sample never reaches the law (its state stays clean) nor the valve
            self.bad_samples += 1
            logger(self).error(f"controller: bad sample at t = {ns / 1e9:.3f} s ({reason}); "
                                    "safe command 0 V", throttle_duration_sec=1.0)
            self._status(2, f"bad sample: {reason}")
            self._publish(ns, 0.0, safe=True)
            return
        if self._pending is not None:
            self._swap(self._pending, sample)
        try:
            u = float(self.law.update(sample))
        except Exception as exc:  # a plugin's fault must not take the node down
            logger(self).error(f"controller: law {self.algorithm} raised {type(exc).__name__}: "
                               f"{exc}; safe command 0 V", throttle_duration_sec=1.0)
            self._status(2, f"law {self.algorithm} failed: {type(exc).__name__}")
            self._publish(ns, 0.0, safe=True)
            return
        if not math.isfinite(u):  # NaN or inf never leaves this node
            logger(self).error("controller: the law returned a non-finite command; 0 V",
                                    throttle_duration_sec=1.0)
            u = 0.0
        self.last_command, self.last_sample = u, sample
        self._publish(ns, u)
        self.samples += 1
        self.compute_time.add(time.perf_counter() - t0)
        if self.samples % 100 == 0:
            self.pairing.trim()

    def _publish(self, ns: int, u: float, safe: bool = False) -> None:
        enc = self._encoders.get(self.algorithm)
        if enc is None:
            enc = self._encoders[self.algorithm] = Vector3Encoder(self.algorithm)
        # vector.y = 1: a safe output, not the law's
        self.pub.publish(enc.encode(ns, u, 1.0 if safe else 0.0))
        if safe:
            self.safe_outputs += 1

    def _invalid(self, s: ControlSample) -> str | None:
        names = ("force", "position", "velocity", "pressure", "disturbance position",
                 "disturbance velocity", "disturbance acceleration")
        values = (s.force, s.position, s.velocity, s.pressure, s.dist_position, s.dist_velocity,
                  s.dist_acceleration)
        for name, v, limit in zip(names, values, self._ranges):
            if not math.isfinite(v):
                return f"{name} is {v}"
            if abs(v) > limit:
                return f"{name} {v:.6g} outside +-{limit:.6g}"
        for name, v in zip(("reference", "its derivatives"), (s.ref, s.ref_d1 + s.ref_d2 + s.ref_d3)):
            if not math.isfinite(v):
                return f"{name} not finite"
        return None

    def _check_stale(self) -> None:
        """Realtime: no sensor sample for stale_timeout -> report and hold the safe output."""
        limit = self.p.stale_timeout
        verdict = self.inputs.check(time.monotonic(), limit, self.samples)
        if not verdict:
            return
        if verdict == "stale":
            logger(self).error(f"controller: no sensor sample for {limit * 1e3:.0f} ms "
                                    "(plant down?); holding the safe command 0 V")
            self._status(2, "stale inputs: holding the safe command")
        self.last_command = 0.0
        self._publish(grid_now_ns(), 0.0, safe=True)

    def _on_status(self, msg: Any) -> None:
        """Realtime: the plant's interlocks status; it says when its experiment is over."""
        values = plant_status({kv.key: kv.value for kv in st.values} for st in msg.status)
        if values is None or values[EXPERIMENT_FINISHED_KEY] != "true":
            return
        # the instant after its last sample; said already, or an earlier experiment's: no news
        if not self.inputs.plant_finished(stamp_to_ns(msg.header.stamp)):
            return
        logger(self).info(f"controller: the plant finished its experiment after "
                               f"{values.get('sample', '?')} samples; waiting for the next")
        self._status(0, "the plant finished its experiment")

    def _status(self, level: int, message: str) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=bytes([level]), name=f"{self.get_fully_qualified_name()}",
                              message=message)
        st.values = [KeyValue(key="algorithm", value=self.algorithm),
                     KeyValue(key="bad_samples", value=str(self.bad_samples)),
                     KeyValue(key="safe_outputs", value=str(self.safe_outputs))]
        arr.status = [st]
        self.pub_status.publish(arr)

    def _swap(self, algorithm: str, sample: ControlSample) -> None:
        self._pending = None
        try:
            new = self._build(algorithm)
            new.activate(sample, self.last_command)
        except Exception as exc:  # built fine when it was set: a plugin fault now
            logger(self).error(f"controller: cannot swap to {algorithm} ({exc}); "
                               f"{self.algorithm} goes on")
            return
        previous, self.law, self.algorithm = self.algorithm, new, algorithm
        self.switches += 1
        logger(self).info(f"controller: {previous} -> {algorithm} at t = {sample.t:.3f} s "
                               f"(bumpless from {self.last_command:+.3f} V)")

    def close(self) -> None:
        write_json(self.p.stats_file, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.samples,
            "switches": self.switches, "stale_inputs": self.inputs.stale_count,
            "inexact_inputs": self.pairing.inexact,
            "bad_samples": self.bad_samples, "safe_outputs": self.safe_outputs,
            "plant_finished": self.inputs.plant_finished_ns is not None,
            "compute_time_s": self.compute_time.summary(), "writers": self.guard.report()})


def _writer_names(node: Node, topic: str, writers: list[Any]) -> str:
    """The writers' nodes, once discovery has told their names (within half a second)."""
    deadline = time.monotonic() + 0.5
    while any("_UNKNOWN_" in w.node_name for w in writers) and time.monotonic() < deadline:
        time.sleep(0.05)
        writers = node.get_publishers_info_by_topic(topic) or writers
    return ", ".join("a node not yet named" if "_UNKNOWN_" in w.node_name else
                     f"{w.node_namespace.rstrip('/')}/{w.node_name}" for w in writers)


def main(args: list[str] | None = None) -> int:
    if node_help("controller", args):
        return 0
    return run_nodes([ControllerNode], args)
