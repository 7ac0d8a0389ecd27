"""``ehfls play``: republish a bag's messages (serialized, as recorded) with their timing."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy
import rclpy.utilities
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.interfaces import Connection
from rosgraph_msgs.msg import Clock

from .bag import BagError, open_reader
from .bag.base import CONFIG_PREFIX
from .bag.signals import bag_directory, custom_data, namespace_of
from .interface import qualify
from .ros.clock import ns_to_stamp
from .ros.messages import message_class
from .ros.qos import CLOCK_QOS, SIGNAL_QOS, STATUS_QOS
from .ros.runner import use_middleware_profile
from .tools import DISCOVERY_WAIT


def matched_text(topics: int, unread: list[str], messages: int, span: float, rate: float
                 ) -> str:
    """What play says once it has waited for its subscribers: whom it found, what it plays."""
    found = ("every topic has a subscriber" if not unread else
             f"{topics - len(unread)} of {topics} topics have a subscriber (none yet: "
             f"{', '.join(unread)}; their messages go out unread)")
    return f"{found}; playing {messages} messages of a {span:.3f} s bag at rate {rate:g}"


def _messages(conns: list[Connection]) -> int:
    return sum(c.msgcount for c in conns)


def _say(text: str) -> None:
    print(f"play: {text}", file=sys.stderr, flush=True)


def play(path: Path, rate: float = 1.0, topics: list[str] | None = None, clock: bool = False,
         loop: bool = False) -> int:
    reader = open_reader(path)
    try:
        if topics:  # as `bag info` shows them (under the bag's namespace) or in full
            ns = custom_data(bag_directory(path)).get(f"{CONFIG_PREFIX}namespace") or \
                namespace_of(c.topic for c in reader.connections)
            topics = [qualify(t, ns) for t in topics]
        conns = [c for c in reader.connections if not topics or c.topic in topics]
        if topics:
            missing = sorted(set(topics) - {c.topic for c in conns})
            if missing:
                raise BagError(f"{path}: no topic {', '.join(missing)} in the bag")
        use_middleware_profile()
        rclpy.init(args=["ehfls-play"])
        node = Node("ehfls_play")
        pubs = {c.id: node.create_publisher(message_class(c.msgtype), c.topic,
                                            STATUS_QOS if c.topic.endswith("/metrics") else SIGNAL_QOS)
                for c in conns}
        clock_pub = node.create_publisher(Clock, "/clock", CLOCK_QOS) if clock else None
        clock_msg = Clock()
        # volatile topics deliver nothing published before a subscription matches: wait until
        # every publisher has one (or the discovery time has passed), then a moment more for
        # the subscriber's side of the match
        names = {c.id: c.topic for c in conns}
        played = sorted(set(names.values()))
        _say(f"waiting up to {2 * DISCOVERY_WAIT:g} s for a subscriber of each of "
             f"{len(played)} topics ({', '.join(played)})")
        end = time.monotonic() + 2 * DISCOVERY_WAIT
        while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        unread = sorted({names[i] for i, p in pubs.items() if not p.get_subscription_count()})
        _say(matched_text(len(played), unread, _messages(conns), reader.duration / 1e9, rate))
        end = time.monotonic() + 1.5  # the reader's side of the match can lag the writer's
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        sent = 0
        while True:
            start_wall, start_bag = time.monotonic(), None
            for conn, ts, raw in reader.messages(connections=conns):
                if start_bag is None:
                    start_bag = ts
                due = start_wall + (ts - start_bag) / 1e9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if clock_pub is not None:
                    ns_to_stamp(ts, clock_msg.clock)
                    clock_pub.publish(clock_msg)
                pubs[conn.id].publish(bytes(raw))
                sent += 1
            if not loop:
                break
        # a reliable writer destroyed before its data is acknowledged loses the tail
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=5))
        print(f"played {sent} messages from {path}")
        node.destroy_node()
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        reader.close()
        rclpy.utilities.try_shutdown()
