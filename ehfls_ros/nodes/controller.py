"""controller: the force controller; ``algorithm`` picks the law and can change while running.

Subscribes ``force``, ``displacement``, ``pressure``, ``disturbance/displacement`` and
``reference``; when the plant's three sensor messages of one sample are in (and, in lockstep,
the disturbance and reference samples with the same stamp) it computes the command and
publishes ``valve_command`` (geometry_msgs/Vector3Stamped): ``vector.x`` the command (V),
``header.stamp`` that of the sensor sample it answers, ``header.frame_id`` the algorithm that
computed it (so a bag records when a swap happened).

Parameters: ``algorithm`` and every gain of every law as ``<algorithm>.<gain>`` with the
schema's description, unit and range. A new value is validated first (on-set callback: an
unknown algorithm or an out-of-range gain is rejected with its reason and the running law goes
on); a valid one takes effect at the next sample boundary, where the new law is activated from
the current sample and the previous command (bumpless: PID+VF loads its integrator, the
backstepping laws decay the command offset over ``blend_time``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from ..core.config import ControllerConfig, load_controllers, load_rig
from ..core.controllers import ALGORITHMS, Controller, ControlSample
from ..core.errors import ConfigError
from ..core.schema import ParamSpec
from .common import (
    CLOCK_MODES,
    EXPERIMENT_FINISHED_KEY,
    SIGNAL_QOS,
    STATUS_QOS,
    check_parameter,
    declare,
    declare_dataclass,
    declare_peer_timeout,
    descriptor,
    plant_status,
    publish_raw,
    result,
    stamp_to_ns,
    subscribe_raw,
)
from .sched import realtime_priority
from .timing import Stats, grid_now_ns, write_json
from .wire import (
    Joints,
    Pressure,
    Vector3Encoder,
    Wrench,
    decode_joints,
    decode_pressure,
    decode_wrench,
)

ALGORITHM_SPEC = ParamSpec("", "force control law", choices=ALGORITHMS)
SENSED_JOINT = "disturbance_cylinder"
MAX_PENDING = 200
STALE_CHECK_PERIOD = 0.005  # s: realtime, how often the inputs are checked for staleness


class ControllerNode(Node):
    def __init__(self, args: list[str] | None = None):
        super().__init__("controller")
        self.declare_parameter("algorithm", "nafbc", descriptor(ALGORITHM_SPEC, "algorithm"))
        declare(self, "clock_mode", "realtime", "realtime or lockstep input pairing",
                choices=CLOCK_MODES)
        declare(self, "controllers_config", "", "gains YAML (empty: config/controllers.yaml)")
        declare(self, "rig_config", "", "rig YAML for the nominal model (empty: config/rig.yaml)")
        declare(self, "stats_file", "", "JSON file for statistics at shutdown")
        declare(self, "expected_subscribers", 1, "subscribers of valve_command to wait for "
                "before the first command is sent (middleware readers, one per subscribing "
                "process, plus subscribers in this process)", "", 0, 1000)
        declare(self, "stale_timeout", 0.02, "no complete sensor sample for this long "
                "(realtime): publish the safe command", "s", 1e-3, 10.0, read_only=False)
        self.lockstep = self.get_parameter("clock_mode").value == "lockstep"
        algorithm = self.get_parameter("algorithm").value
        if algorithm not in ALGORITHMS:
            raise ConfigError(f"controller: algorithm must be one of {', '.join(ALGORITHMS)}, "
                              f"got {algorithm!r}")
        cpath = self.get_parameter("controllers_config").value
        self.config: ControllerConfig = load_controllers(Path(cpath) if cpath else None)
        self.config = ControllerConfig(**{
            name: declare_dataclass(self, f"{name}.", self.config.gains(name)) for name in ALGORITHMS})
        rpath = self.get_parameter("rig_config").value
        # the controller's model is the nominal one: rig.yaml's values, not the preset's truth
        self.rig = load_rig("ideal", Path(rpath) if rpath else None)
        self.algorithm = algorithm
        self.law: Controller = self._build(algorithm)
        self.law.activate(None, 0.0)
        self._pending: str | None = None
        self.switches = 0
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)

        self.pub = publish_raw(self, Vector3Stamped, "valve_command", SIGNAL_QOS)
        self.pub.hold_until_matched(self, int(self.get_parameter("expected_subscribers").value),
                                    declare_peer_timeout(self))
        self._encoders: dict[str, Vector3Encoder] = {}  # one per algorithm (the frame_id)
        subscribe_raw(self, WrenchStamped, "force", decode_wrench, self._on_force, SIGNAL_QOS)
        subscribe_raw(self, JointState, "displacement", decode_joints, self._on_disp, SIGNAL_QOS)
        subscribe_raw(self, FluidPressure, "pressure", decode_pressure, self._on_pressure,
                      SIGNAL_QOS)
        subscribe_raw(self, JointState, "disturbance/displacement", decode_joints, self._on_dist,
                      SIGNAL_QOS)
        subscribe_raw(self, WrenchStamped, "reference", decode_wrench, self._on_ref, SIGNAL_QOS)
        self.force: dict[int, float] = {}
        self.disp: dict[int, tuple[float, float]] = {}
        self.pres: dict[int, float] = {}
        self.dist: dict[int, tuple[float, float, float]] = {}
        self.ref: dict[int, tuple[float, float, float, float]] = {}
        self.latest_dist: tuple[float, float, float] | None = None
        self.latest_ref: tuple[float, float, float, float] | None = None
        self.last_command = 0.0
        self.last_sample: ControlSample | None = None
        self.samples = 0
        self.stale_inputs = 0  # times the sensor samples stopped for stale_timeout
        self.inexact_inputs = 0  # realtime: samples answered with the newest, not the same-stamp, inputs
        self.bad_samples = 0
        self.safe_outputs = 0
        self.stale = False
        # realtime: the stamp after the plant's last sample, once it has said its experiment
        # is over; the silence after it is no fault (it was an error and ~100 safe commands
        # stamped after the experiment at the end of every run)
        self.plant_finished_ns: int | None = None
        self._newest_ns = 0
        self._last_sample_wall = time.monotonic()
        self._last_check = 0.0
        self._not_running = 0.0  # how long this process stood still since the last sample
        rig = self.rig
        # plausible ranges of each input: beyond them a reading is a sensor fault, not data
        self._ranges = (
            1.05 * rig.sensors.force.full_scale, 1.5 * rig.load_cylinder.half_stroke, 10.0,
            2.0 * rig.load_cylinder.supply_pressure, 1.5 * rig.disturbance_cylinder.half_stroke,
            10.0, 1.05 * rig.sensors.disturbance_acceleration.full_scale)
        from diagnostic_msgs.msg import DiagnosticArray

        self.pub_status = self.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        if not self.lockstep:
            self.create_timer(STALE_CHECK_PERIOD, self._check_stale)
            self.create_subscription(DiagnosticArray, "status", self._on_status, STATUS_QOS)
        self.compute_time = Stats()
        self.finished = False

    # -- parameters ----------------------------------------------------------------------------
    def _build(self, algorithm: str) -> Controller:
        return self.config.build(algorithm, self.rig)

    def _on_set(self, params: list[Any]) -> Any:
        for prm in params:
            if prm.name == "algorithm":
                reason = check_parameter(ALGORITHM_SPEC, prm, "")
                if reason:
                    return result(f"{reason} (the running law {self.algorithm} goes on)")
            elif "." in prm.name and prm.name.split(".", 1)[0] in ALGORITHMS:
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

    def _after_set(self, params: list[Any]) -> None:
        changed = False
        for prm in params:
            if prm.name == "algorithm":
                self._pending = prm.value
            elif "." in prm.name and prm.name.split(".", 1)[0] in ALGORITHMS:
                algo, field = prm.name.split(".", 1)
                self.config = self.config.with_gains(algo, **{field: prm.value})
                changed = changed or algo == self.algorithm
        if changed and self._pending is None:
            self._pending = self.algorithm

    # -- inputs ----------------------------------------------------------------------------------
    def _on_force(self, msg: Wrench, _received_ns: int) -> None:
        ns = msg.stamp_ns
        self.force[ns] = msg.force_x
        self._try(ns)

    def _on_disp(self, msg: Joints, _received_ns: int) -> None:
        ns = msg.stamp_ns
        try:
            self.disp[ns] = (float(msg.position[0]), float(msg.velocity[0]))
        except IndexError:
            self.get_logger().warn("displacement without position/velocity ignored",
                                   throttle_duration_sec=5.0)
            return
        self._try(ns)

    def _on_pressure(self, msg: Pressure, _received_ns: int) -> None:
        ns = msg.stamp_ns
        self.pres[ns] = msg.fluid_pressure
        self._try(ns)

    def _on_dist(self, msg: Joints, _received_ns: int) -> None:
        try:
            i = msg.name.index(SENSED_JOINT)
            value = (float(msg.position[i]), float(msg.velocity[i]), float(msg.effort[i]))
        except (ValueError, IndexError):
            self.get_logger().warn("disturbance/displacement without disturbance_cylinder ignored",
                                   throttle_duration_sec=5.0)
            return
        ns = msg.stamp_ns
        self.dist[ns] = value
        self.latest_dist = value
        if self.lockstep:
            self._try(ns)

    def _on_ref(self, msg: Wrench, _received_ns: int) -> None:
        value = (msg.force_x, msg.torque_x, msg.torque_y, msg.torque_z)
        ns = msg.stamp_ns
        self.ref[ns] = value
        self.latest_ref = value
        if self.lockstep:
            self._try(ns)

    # -- the control step ------------------------------------------------------------------------
    def _try(self, ns: int) -> None:
        if ns not in self.force or ns not in self.disp or ns not in self.pres:
            self._trim()
            return
        if self.lockstep:
            if ns not in self.dist or ns not in self.ref:
                return
            d, r = self.dist.pop(ns), self.ref.pop(ns)
        else:
            # realtime: the sample with this stamp when it is in (the sources run one sample
            # ahead), else the newest one, counted as stale
            d_exact, r_exact = self.dist.pop(ns, None), self.ref.pop(ns, None)
            if d_exact is None or r_exact is None:
                if self.latest_dist is None or self.latest_ref is None:
                    return
                self.inexact_inputs += 1
            d = d_exact if d_exact is not None else self.latest_dist
            r = r_exact if r_exact is not None else self.latest_ref
        force, (pos, vel), pres = self.force.pop(ns), self.disp.pop(ns), self.pres.pop(ns)
        t0 = time.perf_counter()
        sample = ControlSample(ns * 1e-9, force, pos, vel, pres, d[0], d[1], d[2], *r)
        reason = self._invalid(sample)
        self._last_sample_wall = time.monotonic()
        self._newest_ns = ns
        if self.plant_finished_ns is not None and ns >= self.plant_finished_ns:
            self.plant_finished_ns = None  # a new experiment
        self._not_running = 0.0
        if self.stale:
            self.stale = False
            self._status(0, "inputs fresh again")
        if reason is not None:
            # a bad sample never reaches the law (its state stays clean) nor the valve
            self.bad_samples += 1
            self.get_logger().error(f"controller: bad sample at t = {ns / 1e9:.3f} s ({reason}); "
                                    "safe command 0 V", throttle_duration_sec=1.0)
            self._status(2, f"bad sample: {reason}")
            self._publish(ns, 0.0, safe=True)
            return
        if self._pending is not None:
            self._swap(self._pending, sample)
        u = self.law.update(sample)
        if not math.isfinite(u):  # NaN or inf never leaves this node
            self.get_logger().error("controller: the law returned a non-finite command; 0 V",
                                    throttle_duration_sec=1.0)
            u = 0.0
        self.last_command, self.last_sample = u, sample
        self._publish(ns, u)
        self.samples += 1
        self.compute_time.add(time.perf_counter() - t0)
        if self.samples % 100 == 0:
            self._trim()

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
        limit = float(self.get_parameter("stale_timeout").value)
        # a stall of this process (or of the whole machine) is not the plant's silence: the
        # samples it missed are waiting in its queues. Counted as the plant counts the
        # controller's: the time since the last sample, less the time this check was late
        now = time.monotonic()
        if self.plant_finished_ns is not None:
            self._last_check = now
            return
        if self._last_check:
            self._not_running += max(0.0, now - self._last_check - STALE_CHECK_PERIOD)
        self._last_check = now
        if now - self._last_sample_wall - self._not_running <= limit or self.samples == 0:
            return
        if not self.stale:
            self.stale = True
            self.stale_inputs += 1
            self.get_logger().error(f"controller: no sensor sample for {limit * 1e3:.0f} ms "
                                    "(plant down?); holding the safe command 0 V")
            self._status(2, "stale inputs: holding the safe command")
        self.last_command = 0.0
        self._publish(grid_now_ns(), 0.0, safe=True)

    def _on_status(self, msg: Any) -> None:
        """Realtime: the plant's interlocks status; it says when its experiment is over."""
        values = plant_status(msg)
        if values is None or values[EXPERIMENT_FINISHED_KEY] != "true":
            return
        end_ns = stamp_to_ns(msg.header.stamp)  # the instant after its last sample
        if self.plant_finished_ns is not None or end_ns <= self._newest_ns:
            return  # said already, or an earlier experiment's
        self.plant_finished_ns = end_ns
        self.stale = False
        self.get_logger().info(f"controller: the plant finished its experiment after "
                               f"{values.get('sample', '?')} samples; waiting for the next")
        self._status(0, "the plant finished its experiment")

    def _status(self, level: int, message: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=bytes([level]), name=f"{self.get_fully_qualified_name()}",
                              message=message, hardware_id="ehfls")
        st.values = [KeyValue(key="algorithm", value=self.algorithm),
                     KeyValue(key="bad_samples", value=str(self.bad_samples)),
                     KeyValue(key="safe_outputs", value=str(self.safe_outputs))]
        arr.status = [st]
        self.pub_status.publish(arr)

    def _swap(self, algorithm: str, sample: ControlSample) -> None:
        self._pending = None
        new = self._build(algorithm)
        new.activate(sample, self.last_command)
        previous, self.law, self.algorithm = self.algorithm, new, algorithm
        self.switches += 1
        self.get_logger().info(f"controller: {previous} -> {algorithm} at t = {sample.t:.3f} s "
                               f"(bumpless from {self.last_command:+.3f} V)")

    def _trim(self) -> None:  # keep unmatched buffers bounded (a lost message, a late peer)
        for buf in (self.force, self.disp, self.pres, self.dist, self.ref):
            while len(buf) > MAX_PENDING:
                buf.pop(next(iter(buf)))

    def close(self) -> None:
        write_json(self.get_parameter("stats_file").value, {
            "node": self.get_fully_qualified_name(), "rt_priority": realtime_priority(),
            "samples": self.samples,
            "switches": self.switches, "stale_inputs": self.stale_inputs,
            "inexact_inputs": self.inexact_inputs,
            "bad_samples": self.bad_samples, "safe_outputs": self.safe_outputs,
            "plant_finished": self.plant_finished_ns is not None,
            "compute_time_s": self.compute_time.summary()})


def main(args: list[str] | None = None) -> int:
    from .common import run_nodes

    return run_nodes([ControllerNode], args)
