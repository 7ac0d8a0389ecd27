"""reference_generator: the force reference, every sample.

Publishes ``reference`` (geometry_msgs/WrenchStamped): ``wrench.force.x`` is the reference
force (N); ``wrench.torque.x/y/z`` carry its first three time derivatives (N/s, N/s^2, N/s^3),
the analytic derivatives the model-based laws need (the controller never differentiates a
sampled signal). Signal parameters: ``reference.*`` (schema in core/reference.py).
"""

from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import WrenchStamped

from ..core.config import load_experiment, load_rig
from ..core.reference import Reference
from ..interface import FORCE_FRAME
from ..parameters import ReferenceParams
from ..ros.bus import publish_raw
from ..ros.params import declare_dataclass
from ..ros.qos import SIGNAL_QOS
from ..ros.runner import node_help, run_nodes
from ..ros.wire import WrenchEncoder
from .source import ClockedSource


class ReferenceNode(ClockedSource[ReferenceParams]):
    def __init__(self, args: list[str] | None = None):
        super().__init__("reference_generator", load_rig("ideal").integration.sample_time,
                         ReferenceParams)
        path = self.p.experiment_config
        defaults = load_experiment(Path(path) if path else None).reference
        self.params = declare_dataclass(self, "reference.", defaults, read_only=True)
        self.reference = Reference(self.params, self.p.seed)
        self.pub = publish_raw(self, WrenchStamped, "reference", SIGNAL_QOS)
        self.encoder = WrenchEncoder(FORCE_FRAME)
        self.start(self.pub)

    def emit(self, k: int, stamp_ns: int) -> None:
        r, r1, r2, r3 = self.reference.at_sample(k, self.dt)
        self.pub.publish(self.encoder.encode(stamp_ns, r, 0.0, 0.0, r1, r2, r3))


def main(args: list[str] | None = None) -> int:
    if node_help("reference_generator", args):
        return 0
    return run_nodes([ReferenceNode], args)
