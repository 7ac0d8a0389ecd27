"""The hosts' progress on ``host_progress`` (sensor_msgs/TimeReference): the host nodes send
it, the rig's nodes read it. What it means and what the rig decides from it:
``protocol/hosts.py``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from ..interface import EXPERIMENT_FINISHED_KEY, plant_status
from ..protocol.hosts import HostTable, PlantEnd, ProgressReport
from .bus import process_bus
from .clock import ns_to_stamp, stamp_to_ns, steady_timer
from .qos import PROGRESS_QOS

TOPIC = "host_progress"


class HostProgress(ProgressReport):
    """A host node's (monitor's, recorder's) progress, sent every ``PERIOD`` of wall time,
    changed or not (a lost message is made good one period later): ``time_ref`` = the stamp
    of the newest sample (force) it has taken, ``header.stamp`` = that of the newest command.

    It sends nothing until every middleware reader of its process has matched a writer, and
    then -1 until it has taken a sample: the plant and the sources wait for that before
    their first sample. A writer sees a reader matched before the reader has matched it, and
    what it sends in between never reaches that reader; a host at normal priority beside
    rig processes at real-time priority can match up to a second late."""

    PERIOD = 0.02  # s

    def __init__(self, node: Node, enabled: bool):
        from sensor_msgs.msg import TimeReference

        super().__init__()
        self._ready = False
        self._pub: Any = None
        if not enabled:
            return
        self._msg = TimeReference(source=node.get_name())
        self._pub = node.create_publisher(TimeReference, TOPIC, PROGRESS_QOS)
        steady_timer(node, self.PERIOD, self._send)

    def _send(self) -> None:
        if not self._ready:
            bus = process_bus()
            readers = list(bus.readers.values())
            if not bus.opened:
                return  # its readers not made yet (ProcessBus.open)
            if not all(r.subscription.get_publisher_count() >= 1 for r in readers):
                return
            self._ready = True
        ns_to_stamp(self.newest_ns, self._msg.time_ref)
        ns_to_stamp(self.newest_command_ns, self._msg.header.stamp)
        self._pub.publish(self._msg)


class EndWithPlant:
    """A host node that ends with the plant (``end_with_plant``): reads the plant's word on
    ``status`` and sets ``node.finished`` (protocol/hosts.PlantEnd), so that its process
    ends and writes its summary, bag and statistics."""

    GRACE = 0.5  # s after the plant's word, for what is still on the network

    def __init__(self, node: Node, progress: HostProgress):
        from diagnostic_msgs.msg import DiagnosticArray

        from .qos import STATUS_QOS

        self._node = node
        self._progress = progress
        self.end = PlantEnd(self.GRACE)
        node.create_subscription(DiagnosticArray, "status", self._on_status, STATUS_QOS)
        steady_timer(node, 0.1, self._check)

    def _on_status(self, msg: Any) -> None:
        values = plant_status({kv.key: kv.value for kv in st.values} for st in msg.status)
        if values is not None:
            self.end.plant_said(values[EXPERIMENT_FINISHED_KEY] == "true",
                                self._progress.newest_ns, time.monotonic())

    def _check(self) -> None:
        if self.end.over(time.monotonic()):
            self._node.finished = True  # type: ignore[attr-defined]


class HostsHeard:
    """The rig's reader of ``host_progress`` into a :class:`HostTable` (``table``), while
    ``expected`` > 0, or always with ``listen`` (the plant: it also waits at the end for
    hosts nobody told it of, started by hand); ``on_update`` is called after each message
    taken."""

    def __init__(self, node: Node, expected: int, on_update: Callable[[], None] | None = None,
                 listen: bool = False):
        from sensor_msgs.msg import TimeReference

        self.table = HostTable(expected)
        self._node, self._on_update = node, on_update
        self._sub: Any = node.create_subscription(
            TimeReference, TOPIC, self.on_progress, PROGRESS_QOS,
        ) if expected or listen else None

    def on_progress(self, msg: Any) -> None:
        taken = self.table.heard(msg.source, stamp_to_ns(msg.time_ref),
                                 stamp_to_ns(msg.header.stamp))
        if taken and self._on_update is not None:
            self._on_update()

    def give_up(self) -> None:
        self.table.give_up()
        self.stop_reading()

    def stop_reading(self) -> None:
        self.table.stop_reading()
        if self._sub is not None:
            self._node.destroy_subscription(self._sub)
            self._sub = None
