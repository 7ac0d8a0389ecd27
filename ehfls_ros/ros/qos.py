"""The interface's QoS (``interface.QosSpec``) as rclpy profiles."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import interface
from ..interface import QosSpec


def profile(spec: QosSpec) -> QoSProfile:
    return QoSProfile(
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        history=HistoryPolicy.KEEP_LAST if spec.history == "keep_last" else HistoryPolicy.KEEP_ALL,
        depth=spec.depth,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


SIGNAL_QOS = profile(interface.SIGNAL_QOS)
RECORDER_QOS = profile(interface.RECORDER_QOS)
CLOCK_QOS = profile(interface.CLOCK_QOS)
STATUS_QOS = profile(interface.STATUS_QOS)
PROGRESS_QOS = profile(interface.PROGRESS_QOS)
