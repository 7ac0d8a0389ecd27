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

from pathlib import Path

from sensor_msgs.msg import JointState

from ..core.config import load_experiment, load_rig
from ..core.disturbance import DisturbanceActuator, PositionProfile
from ..interface import DISTURBANCE_JOINT, DISTURBANCE_TRUE_JOINT
from ..parameters import DisturbanceParams
from ..ros.bus import publish_raw
from ..ros.params import declare_dataclass
from ..ros.qos import SIGNAL_QOS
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
        self.start(self.pub)

    def restart_signal(self) -> None:
        """The cylinder back at rest and its profile at t = 0 (a fresh servo loop)."""
        rig, profile, seed = self._actuator_args
        self.actuator: DisturbanceActuator = DisturbanceActuator(
            rig, PositionProfile(profile, seed), seed)

    def emit(self, k: int, stamp_ns: int) -> None:
        s = self.actuator.sample()
        self.pub.publish(self.encoder.encode(
            stamp_ns, (s.position, s.true.position), (s.velocity, s.true.velocity),
            (s.acceleration, s.true.acceleration)))
        self.actuator.advance()


def main(args: list[str] | None = None) -> int:
    if node_help("disturbance_actuator", args):
        return 0
    return run_nodes([DisturbanceNode], args)
