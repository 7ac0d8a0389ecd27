"""A node's diagnostic on its own topic (the rig's contract: ``status``, ``metrics``) and on
``/diagnostics`` beside it (ROS's convention: diagnostic_aggregator and rqt_robot_monitor read
it), the same message on both; each status names its node as the hardware id."""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from ..interface import DIAGNOSTICS_TOPIC
from .qos import STATUS_QOS


class DiagnosticsOut:
    def __init__(self, node: Node, topic: str):
        self._own = node.create_publisher(DiagnosticArray, topic, STATUS_QOS)
        self._all = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, STATUS_QOS)
        self.hardware_id = node.get_fully_qualified_name()

    def publish(self, arr: Any) -> None:
        for st in arr.status:
            st.hardware_id = self.hardware_id
        self._own.publish(arr)
        self._all.publish(arr)
