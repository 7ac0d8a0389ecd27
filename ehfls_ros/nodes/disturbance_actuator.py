"""disturbance_actuator: the second cylinder and its position servo.

Publishes ``disturbance/displacement`` (sensor_msgs/JointState) every sample with two joints:

- ``disturbance_cylinder``: what its sensors give — position (LVDT, m), velocity (filtered
  differentiator, m/s) and, in ``effort``, the platform accelerometer's acceleration (m/s^2).
  JointState has no acceleration field; for this prismatic joint ``effort`` carries it.
- ``disturbance_cylinder_true``: the emulator's ground truth (position, velocity, acceleration
  in ``effort``), which the plant needs for the physical coupling of eq. (6). A real rig has
  no such signal; controllers must use the first entry.
"""

from __future__ import annotations

from pathlib import Path

from sensor_msgs.msg import JointState

from ..core.config import load_experiment, load_rig
from ..core.disturbance import SCENARIOS, DisturbanceActuator, PositionProfile
from .common import SIGNAL_QOS, declare, declare_dataclass, publish_raw
from .source import ClockedSource
from .wire import JointsEncoder


class DisturbanceNode(ClockedSource):
    def __init__(self, args: list[str] | None = None):
        super().__init__("disturbance_actuator", load_rig("ideal").integration.sample_time)
        declare(self, "preset", "rig", "ideal or rig (sensor effects of the disturbance side)",
                choices=("ideal", "rig"))
        declare(self, "seed", 0, "seed of the profile and the sensor noise", "", 0, 2**31 - 1)
        declare(self, "rig_config", "", "rig YAML file (empty: config/rig.yaml)")
        declare(self, "experiment_config", "", "experiment YAML (empty: config/experiment.yaml)")
        scenario = declare(self, "scenario", "random", "disturbance position profile",
                           choices=SCENARIOS)
        exp_path = self.get_parameter("experiment_config").value
        experiment = load_experiment(Path(exp_path) if exp_path else None)
        # the profile's fields are parameters, fixed while running; its scenario is `scenario`
        profile = declare_dataclass(self, "profile.", experiment.disturbance(scenario),
                                    read_only=True, skip=("scenario",))
        rig_path = self.get_parameter("rig_config").value
        rig = load_rig(self.get_parameter("preset").value, Path(rig_path) if rig_path else None)
        self.dt = rig.integration.sample_time
        seed = int(self.get_parameter("seed").value)
        self._actuator_args = (rig, profile, seed)
        self.restart_signal()
        self.pub = publish_raw(self, JointState, "disturbance/displacement", SIGNAL_QOS)
        self.encoder = JointsEncoder(("disturbance_cylinder", "disturbance_cylinder_true"),
                                     "disturbance_cylinder")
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
    from .common import run_nodes

    return run_nodes([DisturbanceNode], args)
