"""The per-sample transport within one process (Outlet, ProcessBus).

rclpy has no intra-process communication: two nodes in one process still pay the full
middleware cost per message, and two nodes subscribing one topic pay it twice. The bus
removes both (docs/decisions/003-process-bus.md has the measurements).
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile

from ..core.errors import ConfigError
from .clock import grid_now_ns, steady_timer
from .log import logger
from .wire import WireError

Deliver = Callable[[bytes, int], None]  # (serialized message, receive time in ns since epoch)


class Outlet:
    """A per-sample publisher: to the middleware (other processes, tools, bags) and, without
    the middleware, to subscribers of the same topic in this process (see ProcessBus).

    A write goes to the middleware only while the publisher has matched a reader (counted
    every ``READERS_CHECK_PERIOD`` and whenever :meth:`get_subscription_count` is asked):
    the per-sample topics are VOLATILE, so a write nobody has matched reaches nobody, now or
    later, and in the single layout, where every reader is in the process, the middleware's
    share of a write (rclpy's publish, Fast DDS's history) was 8-11 % of the rig process's
    CPU (py-spy, docs/decisions/018-rig-process-per-message.md). A reader in another process
    (a tool, a view, the other host) gets the samples from at most that period after it
    matched."""

    HOLD_CHECK_PERIOD = 0.01  # s
    READERS_CHECK_PERIOD = 0.05  # s

    def __init__(self, bus: ProcessBus, publisher: Any, node: Node | None = None):
        self._bus = bus
        self.publisher = publisher
        self.remote_readers = int(publisher.get_subscription_count())
        self._count_timer = (steady_timer(node, self.READERS_CHECK_PERIOD, self._recount)
                             if node is not None else None)
        self.local: list[Deliver] = []
        # subscribers in this process that asked for batches (recorder, monitor): called
        # after the immediate ones, once the delivery in progress has run its course
        self.later: list[Deliver] = []
        self._held: list[bytes] | None = None
        self._readers_needed = 0
        self._hold_timer: Any = None
        self._hold_deadline = 0.0
        self._hold_node: Node | None = None
        self._also: Callable[[], bool] | None = None

    def publish(self, data: bytes) -> None:
        if self._held is not None:
            self._held.append(data)
            return
        if self.remote_readers:
            self.publisher.publish(data)
        if self.local or self.later:
            self._bus.deliver(self.local, self.later, data)

    def _recount(self) -> None:
        self.count_remote_readers()

    def count_remote_readers(self) -> int:
        """The middleware readers this publisher has matched, counted now."""
        self.remote_readers = int(self.publisher.get_subscription_count())
        return self.remote_readers

    def get_subscription_count(self) -> int:
        return self.count_remote_readers() + len(self.local) + len(self.later)

    def hold_until_matched(self, node: Node, readers: int, timeout: float,
                           also: Callable[[], bool] | None = None) -> None:
        """Keep what is published until ``readers`` subscribers are there (middleware readers
        this publisher has matched, plus subscribers in this process), then send it in
        order. A VOLATILE sample written before a reader is matched never reaches that
        reader; seeing the reader in the graph is not enough, the match is per publisher.
        After ``timeout`` seconds it is sent anyway: a reader that died before it was
        matched (a killed recorder) must not freeze the rig. ``also``: a further condition
        (lockstep: the hosts say their readers have matched their writers, HostProgress)."""
        self._also = also
        if (readers <= 0 or self.get_subscription_count() >= readers) and (
                also is None or also()):
            return
        self._held, self._readers_needed = [], readers
        self._hold_deadline = time.monotonic() + timeout
        self._hold_node = node
        # in lockstep this node's first sample is what /clock waits for
        self._hold_timer = steady_timer(node, self.HOLD_CHECK_PERIOD, self._release_if_matched)

    @property
    def holding(self) -> bool:
        return self._held is not None

    def _release_if_matched(self) -> None:
        if self._held is None:
            return
        have = self.get_subscription_count()
        also = self._also is None or self._also()
        if have < self._readers_needed or not also:
            if time.monotonic() < self._hold_deadline:
                return
            assert self._hold_node is not None
            logger(self._hold_node).error(
                f"{self.publisher.topic_name}: {have} of {self._readers_needed} readers matched "
                f"at the peer timeout; sending {len(self._held)} held samples anyway"
                f"{'' if also else ' (the hosts had not said their readers were matched)'}")
        held, self._held = self._held, None
        self._hold_timer.cancel()
        for data in held:
            self.publish(data)



@dataclasses.dataclass
class _Wanted:
    """What the subscribers in this process of a topic published elsewhere ask of their
    shared reader: the deepest queue, batches only if all of them take batches."""

    node: Node
    msg_type: Any
    qos: QoSProfile
    callbacks: list[Deliver]
    batched: list[bool]  # each callback's own wish: a batch (after the immediate ones) or not

    @property
    def batch(self) -> bool:
        """The shared reader drains in batches only if every subscriber takes batches."""
        return all(self.batched)


class _SharedReader:
    """One middleware reader of a topic for every subscriber of it in this process: called
    per message by the executor, or, when every subscriber takes batches, drained by the
    bus's timer (from a reader node the executor does not watch)."""

    def __init__(self, bus: ProcessBus, node: Node, msg_type: Any, topic: str,
                 qos: QoSProfile, batch: bool, callbacks: list[Deliver]):
        self.msg_type, self.qos, self.batch = msg_type, qos, batch
        self.callbacks = callbacks
        self._owner = bus.batch_node(node) if batch else node
        self.subscription = self._owner.create_subscription(msg_type, topic, self._on_data,
                                                            qos, raw=True)

    def _on_data(self, data: bytes) -> None:
        now = grid_now_ns()
        for cb in self.callbacks:
            cb(data, now)

    def take_all(self, into: list[tuple[int, list[Deliver], bytes]]) -> None:
        handle = self.subscription.handle
        # the middleware stamps receptions with the wall clock: into the graph's clock
        # (exact unless the wall clock was stepped since; timing.grid_now_ns)
        wall_to_grid = grid_now_ns() - time.time_ns()
        while True:
            with handle:
                got = handle.take_message(self.msg_type, True)
            if got is None:
                return
            data, info = got
            received = info.get("received_timestamp")
            into.append((int(received) + wall_to_grid if received else grid_now_ns(),
                         self.callbacks, data))

    def close(self) -> None:
        self._owner.destroy_subscription(self.subscription)


class ProcessBus:
    """The per-sample topics between the nodes of one process.

    rclpy has no intra-process communication: two nodes in one process still pay the full
    middleware cost per message (about 45 us to receive, 20 us to send to each reader here),
    and two nodes subscribing one topic pay it twice. The bus removes both: a message
    published in this process reaches this process's subscribers of that topic by a function
    call (the middleware still carries it to other processes), and the subscribers of a topic
    published elsewhere share one middleware reader (with the deepest queue any of them asked
    for). Subscribers that need no per-message wake-up (recorder, monitor) ask for batches:
    their readers are drained every ``BATCH_PERIOD``, in receive-time order, which costs
    about half as much per message as the executor's per-message dispatch.

    Delivery is in publication order; a callback that publishes locally itself has its
    message queued until the current delivery returns, so no callback runs inside another's
    delivery of the same bus.

    ``deferred`` (run_nodes): the middleware readers are created by :meth:`open`, once every
    node of the process exists, so a topic that a later node of this process publishes never
    gets one, and each topic gets one reader with the deepest queue, not one rebuilt for
    every deeper subscriber. A reader created at once and closed when the publisher came
    stays counted by the new writer as matched for a while, and its hold
    (Outlet.hold_until_matched) would take it for a reader in another process.
    """

    BATCH_PERIOD = 0.02

    def __init__(self, deferred: bool = False) -> None:
        self.outlets: dict[str, Outlet] = {}
        self.readers: dict[str, _SharedReader] = {}
        self._wanted: dict[str, _Wanted] = {}  # by topic published elsewhere
        self._open = not deferred
        self._queue: deque[tuple[list[Deliver], list[Deliver], bytes]] = deque()
        self._later: deque[tuple[list[Deliver], bytes, int]] = deque()
        self._delivering = False
        # subscribe_raw's last decoded message, by topic and decoder
        self.decoded: dict[tuple[str, Callable[[bytes], Any]], list[Any]] = {}
        self._batch_node: Node | None = None
        self._drain_timer: Any = None

    def batch_node(self, node: Node) -> Node:
        """The node that owns the batch readers: not added to any executor, so their
        messages wait in the middleware's queue until drained."""
        if self._batch_node is None:
            self._batch_node = Node(f"{node.get_name()}_batch_reader",
                                    start_parameter_services=False, enable_rosout=False)
            # in lockstep the plant may be waiting for what the drain delivers
            self._drain_timer = steady_timer(node, self.BATCH_PERIOD, self.drain)
        return self._batch_node

    def publisher(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> Outlet:
        name = node.resolve_topic_name(topic)
        if name in self.outlets:
            raise ConfigError(f"{node.get_name()}: a second publisher of {name} in one process")
        outlet = self.outlets[name] = Outlet(self, node.create_publisher(msg_type, topic, qos),
                                             node)
        wanted = self._wanted.pop(name, None)
        if wanted is not None:  # subscribers created earlier now take it from here
            for cb, batched in zip(wanted.callbacks, wanted.batched, strict=True):
                (outlet.later if batched else outlet.local).append(cb)
            reader = self.readers.pop(name, None)
            if reader is not None:
                reader.close()
        return outlet

    def subscribe(self, node: Node, msg_type: Any, topic: str, callback: Deliver,
                  qos: QoSProfile, batch: bool = False) -> None:
        name = node.resolve_topic_name(topic)
        if name in self.outlets:
            outlet = self.outlets[name]
            (outlet.later if batch else outlet.local).append(callback)
            return
        wanted = self._wanted.get(name)
        if wanted is None:
            self._wanted[name] = _Wanted(node, msg_type, qos, [callback], [batch])
        else:
            if qos.depth > wanted.qos.depth:
                wanted.qos = qos
            wanted.callbacks.append(callback)
            wanted.batched.append(batch)
        if self._open:
            self._make_reader(name)

    def _make_reader(self, name: str) -> None:
        """The shared reader of ``name`` as its subscribers want it, rebuilt if it is not
        (after open(): a subscriber that wants a deeper or a per-message one)."""
        w = self._wanted[name]
        reader = self.readers.get(name)
        if reader is not None:
            if reader.qos is w.qos and reader.batch == w.batch:
                return
            reader.close()
        self.readers[name] = _SharedReader(self, w.node, w.msg_type, name, w.qos, w.batch,
                                           w.callbacks)

    @property
    def opened(self) -> bool:
        return self._open

    def open(self) -> None:
        """Create the middleware readers deferred so far; later subscriptions get theirs at
        once."""
        self._open = True
        for name in self._wanted:
            self._make_reader(name)

    def deliver(self, callbacks: list[Deliver], later: list[Deliver], data: bytes) -> None:
        """``callbacks`` now, ``later`` (the batch subscribers) once every immediate
        delivery this one causes has been made: the plant's sample reaches the controller,
        whose command reaches the plant, before the recorder and the monitor take either
        (with the receive time of their publication)."""
        self._queue.append((callbacks, later, data))
        if self._delivering:
            return
        self._delivering = True
        try:
            while self._queue or self._later:
                if self._queue:
                    cbs, after, payload = self._queue.popleft()
                    now = grid_now_ns()
                    for cb in cbs:
                        cb(payload, now)
                    if after:
                        self._later.append((after, payload, now))
                else:
                    after, payload, now = self._later.popleft()
                    for cb in after:
                        cb(payload, now)
        except BaseException:
            # a failed callback's delivery ends here: nothing of it is delivered later, out
            # of order and with an old receive time
            self._queue.clear()
            self._later.clear()
            raise
        finally:
            self._delivering = False

    def drain(self) -> None:
        taken: list[tuple[int, list[Deliver], bytes]] = []
        for reader in self.readers.values():
            if reader.batch:
                reader.take_all(taken)
        taken.sort(key=lambda item: item[0])
        for received, cbs, data in taken:
            for cb in cbs:
                cb(data, received)

    def close(self) -> None:
        if self._batch_node is not None:
            self.drain()  # what arrived since the last drain
            self._batch_node.destroy_node()
            self._batch_node = None



_BUS = ProcessBus()


def process_bus() -> ProcessBus:
    return _BUS


def reset_process_bus(deferred: bool = False) -> None:
    """A fresh bus for the nodes run_nodes creates next (``deferred``: ProcessBus)."""
    global _BUS
    _BUS.close()
    _BUS = ProcessBus(deferred)


def subscribe_raw(node: Node, msg_type: Any, topic: str, decode: Callable[[bytes], Any],
                  callback: Callable[[Any, int], None], qos: QoSProfile,
                  batch: bool = False) -> None:
    """Subscribe a per-sample topic through the process bus: ``callback(message, receive
    time in ns)``, the message decoded from its serialized form by ``decode`` (ros/wire.py;
    about 20 us less per message than rclpy's conversion), once a message for every subscriber
    of the topic in this process with that decoder. ``batch``: no per-message wake-up
    is needed (ProcessBus). A message that does not decode is reported (throttled) and
    dropped; the node goes on."""
    # the last message of this topic and what ``decode`` made of it, shared by every
    # subscriber of the topic in this process with the same decoder: one decode a message
    # (the decoded messages are tuples of numbers and strings, nothing a subscriber changes)
    last = _BUS.decoded.setdefault((node.resolve_topic_name(topic), decode), [None, None])

    def on_data(data: bytes, received_ns: int) -> None:
        if last[0] is data:
            msg = last[1]
        else:
            try:
                msg = decode(data)
            except WireError as exc:
                logger(node).warn(f"{topic}: undecodable message ignored ({exc})",
                                  throttle_duration_sec=5.0)
                return
            last[0], last[1] = data, msg
        callback(msg, received_ns)

    _BUS.subscribe(node, msg_type, topic, on_data, qos, batch)


def publish_raw(node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> Outlet:
    """A per-sample publisher through the process bus; ``publish(bytes)`` (ros/wire.py)."""
    return _BUS.publisher(node, msg_type, topic, qos)


