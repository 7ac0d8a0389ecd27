"""view: the rig's topics live in Foxglove, over the Foxglove WebSocket protocol.

A host-side node: it takes the recorded topics (interface.RECORDED) as serialized CDR, in
batches through the process bus, and passes the bytes on unchanged to a ``foxglove-sdk``
WebSocket server, each topic a channel with its ros2msg schema (the message definitions,
from the ``rosbags`` type store), so nothing is decoded at 1 kHz; the per-sample topics
can be decimated (every ``decimation``-th message). Log time: the sample's stamp for the
per-sample topics, the receive time for status and metrics. ``serve_bag`` serves a
recorded bag the same way, at its recorded pace. docs/view.md says how to open it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rclpy.node import Node

from ..bag import BagError, open_reader
from ..bag.base import typestore
from ..core.errors import ConfigError
from ..interface import TOPIC_TYPES
from ..parameters import ViewParams
from ..ros.bus import process_bus
from ..ros.clock import grid_now_ns
from ..ros.log import logger
from ..ros.messages import message_class
from ..ros.params import declare_params
from ..ros.qos import RECORDER_QOS, STATUS_QOS
from ..ros.runner import node_help, run_nodes
from ..ros.wire import WireError, stamp_of

SLOW = ("/metrics", "/status")


def schema(msgtype: str) -> Any:
    """The Foxglove schema of a ROS 2 message type: its ros2msg definition."""
    import foxglove

    text, _md5 = typestore().generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())


def start_server(host: str, port: int, name: str) -> Any:
    try:
        import foxglove
    except ImportError:  # pragma: no cover - a requirement; said in one line if missing
        raise ConfigError("view: the foxglove-sdk package is not installed "
                          "(pip install foxglove-sdk)") from None
    try:
        return foxglove.start_server(name=name, host=host, port=port)
    except Exception as exc:  # the port taken, say: one line, no traceback
        raise ConfigError(f"view: cannot serve on {host}:{port} ({exc})") from None


class ViewNode(Node):
    def __init__(self, args: list[str] | None = None):
        import foxglove

        super().__init__("view")
        self.p = p = declare_params(self, ViewParams)
        for rel in p.topics:
            if rel not in TOPIC_TYPES:
                raise ConfigError(f"view: unknown topic {rel!r} (known: {', '.join(TOPIC_TYPES)})")
        self.channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.sent = 0
        for rel in p.topics:
            full = self.resolve_topic_name(rel)
            msgtype = TOPIC_TYPES[rel]
            channel = foxglove.Channel(full, schema=schema(msgtype), message_encoding="cdr")
            self.channels[full] = channel
            self.counts[full] = 0
            if full.endswith(SLOW):
                def on_slow(data: bytes, c: Any = channel) -> None:
                    c.log(data, log_time=grid_now_ns())
                    self.sent += 1

                self.create_subscription(message_class(msgtype), rel, on_slow, STATUS_QOS,
                                         raw=True)
                continue

            def on_sample(data: bytes, _received_ns: int, c: Any = channel, t: str = full) -> None:
                n = self.counts[t] = self.counts[t] + 1
                if (n - 1) % self.p.decimation:
                    return
                try:
                    stamp = stamp_of(data)
                except WireError:
                    return
                c.log(data, log_time=stamp)
                self.sent += 1

            process_bus().subscribe(self, message_class(msgtype), rel, on_sample, RECORDER_QOS,
                                    batch=True)
        # the channels before the server: a client that connects is advertised them all at
        # once; a channel added while a client is connected can be advertised before the
        # server can take its subscription ("subscribe to unknown channel", foxglove-sdk 0.x)
        self.server = start_server(p.host, p.port, f"ehfls {self.get_namespace()}")
        logger(self).info(f"view: serving {len(self.channels)} topics on ws://{p.host}:{p.port} "
                          f"(Foxglove: Open connection, Foxglove WebSocket), per-sample topics "
                          f"every {p.decimation}th message")

    def close(self) -> None:
        self.server.stop()


def serve_bag(path: Path, host: str = "127.0.0.1", port: int = 8765, rate: float = 1.0,
              decimation: int = 1, wait_for_client: float = 0.0, loop: bool = False) -> int:
    """Serve a recorded bag's topics over the Foxglove WebSocket protocol at its recorded
    pace times ``rate``; ``wait_for_client`` s: hold the start until a client subscribes."""
    import foxglove

    reader = open_reader(path)
    try:
        channels = {c.id: foxglove.Channel(c.topic, schema=schema(c.msgtype),
                                           message_encoding="cdr")
                    for c in reader.connections}
        server = start_server(host, port, f"ehfls {path.name}")  # after its channels (ViewNode)
        print(f"view: serving {path} ({len(channels)} topics) on ws://{host}:{port}", flush=True)
        deadline = time.monotonic() + wait_for_client
        while time.monotonic() < deadline and not any(c.has_sinks() for c in channels.values()):
            time.sleep(0.05)
        sent = 0
        while True:
            start_wall, start_bag = time.monotonic(), None
            counts: dict[int, int] = {}
            for conn, ts, raw in reader.messages():
                if start_bag is None:
                    start_bag = ts
                n = counts[conn.id] = counts.get(conn.id, 0) + 1
                if not conn.topic.endswith(SLOW) and (n - 1) % decimation:
                    continue
                delay = start_wall + (ts - start_bag) / 1e9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                channels[conn.id].log(bytes(raw), log_time=ts)
                sent += 1
            if not loop:
                break
        print(f"view: served {sent} messages from {path}", flush=True)
        server.stop()
        return 0
    except KeyboardInterrupt:
        return 0
    except BagError:
        raise
    finally:
        reader.close()


def main(args: list[str] | None = None) -> int:
    if node_help("view", args):
        return 0
    return run_nodes([ViewNode], args)
