"""disturbance_actuator: the second cylinder and its position servo.

Publishes ``disturbance/displacement`` (sensor_msgs/JointState) every sample with two joints
(interface.py): ``disturbance_cylinder``, what its sensors give (position from the LVDT,
velocity from a filtered differentiator, and in ``effort`` the platform accelerometer's
acceleration: JointState has no acceleration field, and for this prismatic joint ``effort``
carries it); ``disturbance_cylinder_true``, the emulator's ground truth, which the plant
needs for the physical coupling of eq. (6). A real rig has no such signal; controllers must
use the first entry.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from ..core.config import load_experiment, load_rig
from ..core.disturbance import DisturbanceActuator, PositionProfile
from ..core.faults import DISTURBANCE_TARGETS, Fault, FaultSet, change_text
from ..interface import DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT
from ..parameters import DisturbanceParams, parse_faults
from ..ros.bus import publish_raw
from ..ros.clock import ns_to_stamp
from ..ros.log import logger
from ..ros.params import declare_dataclass, refuse_invalid, updated
from ..ros.qos import SIGNAL_QOS, STATUS_QOS
from ..ros.runner import node_help, run_nodes
from ..ros.wire import JointsEncoder
from .source import ClockedSource


class DisturbanceNode(ClockedSource[DisturbanceParams]):
    def __init__(self, args: list[str] | None = None):
        super().__init__("disturbance_actuator", load_rig("ideal").integration.sample_time,
                         DisturbanceParams)
        p = self.p
        experiment = load_experiment(Path(p.experiment_config) if p.experiment_config else None)
        # the profile's fields are parameters, fixed while running; its scenario is `scenario`
        profile = declare_dataclass(self, "profile.", experiment.disturbance(p.scenario),
                                    read_only=True, skip=("scenario",))
        rig = load_rig(p.preset, Path(p.rig_config) if p.rig_config else None)
        self.set_sample_time(rig.integration.sample_time)
        self._actuator_args = (rig, profile, p.seed)
        self.restart_signal()
        self.pub = publish_raw(self, JointState, "disturbance/displacement", SIGNAL_QOS)
        self.encoder = JointsEncoder((DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT), DISTURBANCE_JOINT)
        # injected faults of its position sensor (core/faults.py); the true entry is untouched
        self.faults = FaultSet(seed=p.seed)
        self.faults.replace(parse_faults(p.faults, DISTURBANCE_TARGETS))
        self._k = 0
        self.pub_status = self.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        refuse_invalid(self, lambda: self.p)
        self.add_post_set_parameters_callback(self._after_set)
        self.start(self.pub)

    def _after_set(self, params: list[Any]) -> None:
        old = self.p.faults
        self.p = updated(self.p, params)
        if self.p.faults != old:
            self.faults.replace(parse_faults(self.p.faults, DISTURBANCE_TARGETS),
                                self._k * self.dt)
            logger(self).warn("faults: " + ("; ".join(f.describe() for f in self.faults.faults)
                                            or "none"))

    def restart_signal(self) -> None:
        """The cylinder back at rest and its profile at t = 0 (a fresh servo loop)."""
        rig, profile, seed = self._actuator_args
        self.actuator: DisturbanceActuator = DisturbanceActuator(
            rig, PositionProfile(profile, seed), seed)

    def _say(self, change: tuple[list[Fault], list[Fault]], stamp_ns: int) -> None:
        """A fault's start or end on status, as the plant says its own (the bag has it)."""
        active = "; ".join(f.describe() for f in self.faults.active_now)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}/faults",
                              hardware_id="ehfls",
                              level=DiagnosticStatus.WARN if active else DiagnosticStatus.OK,
                              message=active or "no faults")
        st.values = [KeyValue(key="faults_active", value=active),
                     KeyValue(key="fault_change", value=change_text(*change))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = ns_to_stamp(stamp_ns)
        self.pub_status.publish(arr)

    def emit(self, k: int, stamp_ns: int) -> None:
        s = self.actuator.sample()
        self._k = k
        pos, vel, acc = s.position, s.velocity, s.acceleration
        if self.faults.faults:
            # the sensed entry as the faulty LVDT gives it; a dropped signal reads NaN (the
            # message carries the true motion the plant needs, so it is sent)
            t = k * self.dt
            if (change := self.faults.changes(t)) is not None:
                self._say(change, stamp_ns)
            got = self.faults.sensor("disturbance", t, pos)
            if got is None:
                pos = vel = acc = math.nan
            else:
                pos, vel = got, self.faults.velocity(t, vel, "disturbance")
        self.pub.publish(self.encoder.encode(
            stamp_ns, (pos, s.true.position), (vel, s.true.velocity),
            (acc, s.true.acceleration)))
        self.actuator.advance()


def main(args: list[str] | None = None) -> int:
    if node_help("disturbance_actuator", args):
        return 0
    return run_nodes([DisturbanceNode], args)
