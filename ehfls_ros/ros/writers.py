"""A reader node's watch of the writers of its per-sample topics (protocol/writers.py is
what it decides): the graph looked at every ``CHECK_PERIOD``, and a ``<node>/writers``
diagnostic on ``status`` when a second writer shows or a message is rejected, repeated at
most once a second while it lasts and once when it is over."""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ..protocol.arbiter import UNKNOWN
from ..protocol.writers import SampleGuard
from .clock import steady_timer
from .log import logger
from .qos import STATUS_QOS

CHECK_PERIOD = 0.1  # s
SAY_PERIOD = 1.0  # s


def writer_names(node: Node, topic: str) -> list[str]:
    """The nodes writing ``topic`` (resolved), UNKNOWN for one discovery has not named yet."""
    return [UNKNOWN if "_UNKNOWN_" in i.node_name else
            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in node.get_publishers_info_by_topic(topic)]


class WriterWatch:
    """``guard`` (its topics named relative to the namespace, as in interface.TOPIC_TYPES)
    fed with the graph's writers of ``topics``; the node's status says what it found."""

    def __init__(self, node: Node, topics: list[str], guard: SampleGuard):
        self._node, self.guard = node, guard
        self._topics = {rel: node.resolve_topic_name(rel) for rel in topics}
        self._counts = dict.fromkeys(topics, 0)
        self._pub = node.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        self._said: dict[str, Any] = {}
        self._said_at = 0.0
        steady_timer(node, CHECK_PERIOD, self._check)

    def _check(self) -> None:
        for rel, full in self._topics.items():
            count = self._node.count_publishers(full)
            if count == self._counts[rel]:
                continue
            names = writer_names(self._node, full)
            self._counts[rel] = -1 if UNKNOWN in names else count  # look again until named
            if self.guard.graph(rel, names):
                logger(self._node).error(
                    f"a second writer on {full}: {', '.join(names)}; the first writer's "
                    "samples are kept, the others' rejected by stamp")
        report = self.guard.report()
        now = time.monotonic()
        if report != self._said and (now - self._said_at >= SAY_PERIOD or
                                     set(report) != set(self._said)):
            self._say(report)
            self._said, self._said_at = report, now

    def _say(self, report: dict[str, dict[str, Any]]) -> None:
        st = DiagnosticStatus(name=f"{self._node.get_fully_qualified_name()}/writers",
                              hardware_id="ehfls")
        conflicted = self.guard.conflicted
        st.level = DiagnosticStatus.WARN if conflicted else DiagnosticStatus.OK
        st.message = (f"a second writer on {', '.join(conflicted)}" if conflicted else
                      "one writer per topic")
        values = []
        for rel, r in report.items():
            values += [KeyValue(key=f"{rel}.writers", value=";".join(r["writers"])),
                       KeyValue(key=f"{rel}.rejected", value=str(r["rejected"])),
                       KeyValue(key=f"{rel}.nonfinite", value=str(r["nonfinite"]))]
        st.values = values
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [st]
        self._pub.publish(arr)
