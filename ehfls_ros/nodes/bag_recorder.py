"""bag_recorder: writes the experiment's topics to a rosbag2 bag (format 9; MCAP or sqlite3).

Raw subscriptions: the serialized CDR is stored exactly as received, with each topic's type
and the QoS its publishers offer. Log time: in realtime the middleware's receive time (wall
clock; for status topics the time they are taken); in lockstep a message's own header stamp,
in sim time: a per-sample message's sample instant (so a lockstep bag is the same run after
run), a status message's stamp from its node's sim clock. The
per-sample topics are taken in batches (ProcessBus), which is why the receive time comes
from the middleware and not from the moment the callback runs. The run's configuration
(``run_config``, JSON) is the bag's custom metadata. Every ``flush_period`` seconds the data
written so far is made durable, so a SIGKILL loses at most that much (``ehfls bag recover``
completes such a bag). SIGINT closes the bag properly.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from ..bag import BagError, BagWriter, QosInfo
from ..core.errors import ConfigError
from ..interface import PER_SAMPLE_TOPICS, TOPIC_TYPES, plant_overload, plant_status
from ..parameters import RecorderParams
from ..protocol.timing import Stats
from ..protocol.writers import SampleGuard
from ..ros.bus import process_bus
from ..ros.clock import grid_now_ns
from ..ros.handshake import EndWithPlant, HostProgress
from ..ros.log import logger
from ..ros.messages import message_class
from ..ros.params import declare_params
from ..ros.qos import RECORDER_QOS, STATUS_QOS
from ..ros.runner import node_help, run_nodes, write_json
from ..ros.wire import WireError, stamp_of
from ..ros.writers import WriterWatch

# what a storage that cannot take more raises (a full disk: ENOSPC; sqlite3: "database or
# disk is full")
STORAGE_ERRORS = (OSError, sqlite3.Error)


class BagRecorderNode(Node):
    PREPARE_PERIOD = 0.02  # s

    def __init__(self, args: list[str] | None = None):
        super().__init__("bag_recorder")
        self.p = p = declare_params(self, RecorderParams)
        if not p.output:
            raise ConfigError("bag_recorder: parameter output (the bag directory) is required")
        try:
            run = json.loads(p.run_config)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"bag_recorder: run_config is not JSON ({exc})") from None
        # what this recorder knows of the run, for a bag recorded without the launcher (its
        # readers look for the topics under this namespace)
        run.setdefault("namespace", self.get_namespace())
        run.setdefault("clock", p.clock_mode)
        self.writer = BagWriter(Path(p.output), p.storage, run)
        self.finished = False
        self.topics: dict[str, str] = {}
        self.relative: dict[str, str] = {}
        for rel in p.topics:
            if rel not in TOPIC_TYPES:
                raise ConfigError(f"bag_recorder: unknown topic {rel!r} (known: {', '.join(TOPIC_TYPES)})")
            full = self.resolve_topic_name(rel)
            self.topics[full] = TOPIC_TYPES[rel]
            self.relative[full] = rel
        lockstep = p.clock_mode == "lockstep"
        self.guard = SampleGuard()
        # the per-sample topics recorded (the others: status and metrics, a few a second)
        self._sample_topics = [t for t in self.topics if self.relative[t] in PER_SAMPLE_TOPICS]
        per_sample = self._sample_topics
        self.writers = WriterWatch(self, [self.relative[t] for t in per_sample], self.guard)
        # progress (lockstep: pacing; both modes: the plant ends when the hosts have its last
        # sample) by the force and the command when they are recorded, else by a per-sample
        # topic that is; a recorder of none is never behind (the plant would wait for ever)
        self.progress = HostProgress(self, True)
        force_topic = self.resolve_topic_name("force")
        command_topic = self.resolve_topic_name("valve_command")
        if force_topic not in self.topics:
            force_topic = per_sample[0] if per_sample else ""
        if command_topic not in self.topics:
            command_topic = force_topic
        if not per_sample:
            self.progress.unbounded()
        for topic, msgtype in self.topics.items():
            if topic not in per_sample:
                def on_status(data: bytes, t: str = topic) -> None:
                    # lockstep: at its header stamp, sim time (this node's clock is the wall's)
                    try:
                        log_ns = stamp_of(data) if lockstep else grid_now_ns()
                    except WireError:
                        log_ns = grid_now_ns()
                    self._on_message(t, log_ns, data)
                    if t.endswith("/status"):
                        self._note_status(data)

                self.create_subscription(message_class(msgtype), topic, on_status, STATUS_QOS,
                                         raw=True)
                continue

            # the sample stamp: one message per stamp in the signal streams (a second
            # writer's are counted, not recorded: protocol/writers.py), the log time in
            # lockstep, the progress (by stamps, in either mode) on the force and the command
            def on_sample(data: bytes, received_ns: int, t: str = topic,
                          rel: str = self.relative[topic]) -> None:
                try:
                    stamp = stamp_of(data)
                except WireError:
                    self.undecodable += 1
                    return
                if not self.guard.accept(rel, stamp):
                    return
                self._on_message(t, stamp if lockstep else received_ns, data)
                if t == force_topic:
                    self.progress.taken(stamp)
                if t == command_topic:
                    self.progress.answered(stamp)

            # shared with this process's other subscribers, in batches (ProcessBus)
            process_bus().subscribe(self, message_class(msgtype), topic, on_sample, RECORDER_QOS,
                                    batch=True)
        # each topic's connection (the QoS its publishers offer, rosbags' YAML) made once its
        # publishers are seen, before the first message where they are up by then: 1-3 ms a
        # topic, a stall of the loop when the recorder shares the rig's process (single)
        self._prepare_timer = self.create_timer(self.PREPARE_PERIOD, self._prepare)
        self.flushes = Stats(4096)  # s each flush took (the soak bench reads its p99)
        self.create_timer(p.flush_period, self._flush)
        self.received = 0
        self.late_connections: list[str] = []  # topics connected at their first message
        self.write_errors = 0
        self.undecodable = 0
        self.storage_error = ""  # set when the storage refused a write: the recording ended
        self.dropped = 0  # messages not written since
        self.pub_status = self.create_publisher(DiagnosticArray, "status", STATUS_QOS)
        self.overload: dict[str, Any] | None = None  # the plant's last word on it
        if p.end_with_plant:
            EndWithPlant(self, self.progress)

    def _prepare(self) -> None:
        """The connection of the first topic in ``topics`` that has a publisher and none yet,
        one a tick (each is 1-3 ms of rosbags' YAML); until every topic has one, or until
        the first sample's message, from which on a topic not connected yet is at its first
        message. (The status topics' messages, seconds before the run, do not end it.)"""
        if self.storage_error or any(self.writer.counts.get(t) for t in self._sample_topics):
            self._prepare_timer.cancel()
            return
        waiting = [t for t in self.topics if t not in self.writer.counts]
        ready = next((t for t in waiting if self.count_publishers(t) > 0), None)
        if ready is not None:
            try:
                self._connect(ready)
                waiting.remove(ready)
            except STORAGE_ERRORS as exc:
                self._storage_failed(exc)
            except (BagError, ValueError) as exc:
                self.write_errors += 1
                logger(self).error(f"bag_recorder: {ready}: no connection ({exc})")
                waiting = []  # at its first message, as without this timer
        if not waiting or self.storage_error:
            self._prepare_timer.cancel()

    def _connect(self, topic: str) -> None:
        self.writer.add_topic(topic, self.topics[topic], self._offered(topic) or [QosInfo()])

    def _offered(self, topic: str) -> list[QosInfo]:
        out = []
        for info in self.get_publishers_info_by_topic(topic):
            q = info.qos_profile
            out.append(QosInfo(reliability=q.reliability.name.lower(),
                               durability=q.durability.name.lower(),
                               history=q.history.name.lower(), depth=int(q.depth)))
        return out

    def _on_message(self, topic: str, log_ns: int, data: bytes) -> None:
        if self.storage_error:
            self.dropped += 1
            return
        try:
            # the connection, with the QoS its publishers offer, if not made yet (_prepare)
            if topic not in self.writer.counts:
                self._connect(topic)
                self.late_connections.append(topic)
            self.writer.write(topic, log_ns, data)
            self.received += 1
        except STORAGE_ERRORS as exc:
            self._storage_failed(exc)
        except (BagError, ValueError) as exc:
            self.write_errors += 1
            logger(self).error(f"bag_recorder: write failed ({exc})", throttle_duration_sec=5.0)

    def _storage_failed(self, exc: Exception) -> None:
        """The storage refused a write (a full disk, say): the recording ends here, said on
        status and in the stats (the launcher prints it); what was flushed stays, and the
        recorder no longer holds the plant back (the rig goes on)."""
        self.storage_error = f"{self.p.output}: {getattr(exc, 'strerror', None) or exc}"
        self.dropped += 1
        logger(self).error(f"bag_recorder: the recording stopped: {self.storage_error}; the "
                           "bag holds what was flushed before (`ehfls bag recover` completes "
                           "it where there is room)")
        self.progress.unbounded()
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}/recording",
                              hardware_id="ehfls", level=DiagnosticStatus.ERROR,
                              message=f"recording stopped: {self.storage_error}")
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_status.publish(arr)

    def _note_status(self, data: bytes) -> None:
        """The plant's overload flag, for the bag's end-of-run metadata."""
        try:
            arr = deserialize_message(data, DiagnosticArray)
        except Exception:
            return
        values = plant_status({kv.key: kv.value for kv in st.values} for st in arr.status)
        if values is not None and (found := plant_overload(values)) is not None:
            self.overload = found

    def _flush(self) -> None:
        if self.storage_error:
            return
        t0 = time.perf_counter()
        try:
            self.writer.flush()
        except STORAGE_ERRORS as exc:
            self._storage_failed(exc)
        self.flush_time = time.perf_counter() - t0
        self.flushes.add(self.flush_time)

    def close(self) -> None:
        if self.overload is not None:
            self.writer.set_result("overload", self.overload)
        if self.guard.report():
            self.writer.set_result("writers", self.guard.report())
        try:
            self.writer.close()
        except STORAGE_ERRORS as exc:  # the metadata could not be written: recover completes it
            if not self.storage_error:
                self._storage_failed(exc)
        write_json(self.p.stats_file, {
            "node": self.get_fully_qualified_name(), "received": self.received,
            "write_errors": self.write_errors, "undecodable": self.undecodable,
            "storage_error": self.storage_error, "dropped": self.dropped,
            "counts": self.writer.counts, "connected_at_first_message": self.late_connections,
            "writers": self.guard.report(),
            "flush_s": self.flushes.summary()})


def main(args: list[str] | None = None) -> int:
    if node_help("bag_recorder", args):
        return 0
    return run_nodes([BagRecorderNode], args)
