"""reference_generator: the force reference, every sample.

Publishes ``reference`` (geometry_msgs/WrenchStamped): ``wrench.force.x`` is the reference
force (N); ``wrench.torque.x/y/z`` carry its first three time derivatives (N/s, N/s^2, N/s^3),
the analytic derivatives the model-based laws need (the controller never differentiates a
sampled signal). Signal parameters: ``reference.*`` (docs, schema in core/reference.py).
"""

from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import WrenchStamped

from ..core.config import load_experiment, load_rig
from ..core.reference import Reference
from .common import SIGNAL_QOS, declare, declare_dataclass, publish_raw
from .source import ClockedSource
from .wire import WrenchEncoder


class ReferenceNode(ClockedSource):
    def __init__(self, args: list[str] | None = None):
        super().__init__("reference_generator", load_rig("ideal").integration.sample_time)
        declare(self, "seed", 0, "seed of the random reference", "", 0, 2**31 - 1)
        declare(self, "experiment_config", "", "experiment YAML (empty: config/experiment.yaml)")
        exp_path = self.get_parameter("experiment_config").value
        defaults = load_experiment(Path(exp_path) if exp_path else None).reference
        self.params = declare_dataclass(self, "reference.", defaults, read_only=True)
        self.reference = Reference(self.params, int(self.get_parameter("seed").value))
        self.pub = publish_raw(self, WrenchStamped, "reference", SIGNAL_QOS)
        self.encoder = WrenchEncoder("load_cell")
        self.start(self.pub)

    def emit(self, k: int, stamp_ns: int) -> None:
        r, r1, r2, r3 = self.reference.at_sample(k, self.dt)
        self.pub.publish(self.encoder.encode(stamp_ns, r, 0.0, 0.0, r1, r2, r3))


def main(args: list[str] | None = None) -> int:
    from .common import run_nodes

    return run_nodes([ReferenceNode], args)
