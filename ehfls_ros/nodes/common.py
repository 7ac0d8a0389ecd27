"""What every ehfls node shares: QoS, stamps, schema-driven parameters, start-up and main()."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..core.errors import ConfigError, EhflsError
from ..core.schema import ParamSpec, check_value
from .sched import RIG_PRIORITY, apply_realtime_priority
from .timing import grid_now_ns, reset_shared_ticks, spin_once_on_grid

# Per-sample signals: RELIABLE so that a recorder and the lockstep handshake lose nothing;
# KEEP_LAST 200 absorbs a 200 ms stall of a subscriber at 1 kHz. (1000 was tried: once a
# reader was SIGKILLed, the plant's writers then blocked and the plant stopped publishing.)
SIGNAL_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=200,
    durability=DurabilityPolicy.VOLATILE,
)
# The host's readers (recorder, monitor): the same contract with a 2 s queue. The queue lives
# on the reader's side (filled by the middleware's threads while Python is busy), so a host
# process starved for a while, as when a process starts beside it on this 2-core machine or
# a real-time-priority rig runs flat out in lockstep, still loses nothing;
# the writers' depth, and what they keep for a dead reader, is unchanged.
RECORDER_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=2000,
    durability=DurabilityPolicy.VOLATILE,
)
# The lockstep clock: RELIABLE, a late joiner needs no history.
CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50,
    durability=DurabilityPolicy.VOLATILE,
)
# Low-rate status (metrics, faults): the last value is kept for late joiners.
STATUS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# the key of the plant's interlocks status that says its experiment is over ("true"), sent
# with its last sample: the controller then goes quiet instead of alarming at the silence
EXPERIMENT_FINISHED_KEY = "experiment_finished"
# realtime: the stamp (graph-clock ns) of the plant's sample 0, on its status once it has
# chosen it; the sources started by hand take it as theirs (ClockedSource)
SAMPLE_0_KEY = "sample_0_stamp_ns"


def plant_status(msg: Any) -> dict[str, str] | None:
    """The values of the plant's interlocks status in a ``status`` DiagnosticArray (the one
    that says whether its experiment is over), or None: the controller's status is there too."""
    for st in msg.status:
        values = {kv.key: kv.value for kv in st.values}
        if EXPERIMENT_FINISHED_KEY in values:
            return values
    return None


def plant_sample_0_ns(msg: Any) -> int | None:
    """The plant's sample-0 stamp from a ``status`` DiagnosticArray, if it says one."""
    values = plant_status(msg)
    try:
        return int(values[SAMPLE_0_KEY]) if values and SAMPLE_0_KEY in values else None
    except ValueError:
        return None

# Host progress (lockstep back-pressure): RELIABLE, kept for a reader that matches late
# (TRANSIENT_LOCAL). Depth 10, not 1: the type has no key, so the plant's one reader holds
# the hosts' messages in one history, and with depth 1 one host's value could overwrite
# another's before it was taken; the plant then waited for ever (a CI run here)
PROGRESS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

CLOCK_MODES = ("realtime", "lockstep")
# lockstep: /clock goes out every this many samples, not every sample (each /clock costs
# every use_sim_time node a reception); the sources run this much further ahead
CLOCK_EVERY = 10
DEFAULT_NAMESPACE = "/ehfls"


def ns_to_stamp(ns: int, out: Time | None = None) -> Time:
    msg = out if out is not None else Time()
    msg.sec, msg.nanosec = divmod(ns, 1_000_000_000)
    return msg


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def sample_ns(k: int, sample_time: float, origin_ns: int = 0) -> int:
    """The stamp of sample k: exact integer nanoseconds, identical in every node."""
    return origin_ns + k * round(sample_time * 1e9)


def steady_timer(node: Node, period: float, callback: Callable[[], None]) -> Any:
    """A timer on the steady clock. A use_sim_time node's own timers run on /clock, which in
    lockstep stands still while the plant waits: the timers that let it go on must not."""
    return node.create_timer(period, callback, clock=RosClock(clock_type=ClockType.STEADY_TIME))


Deliver = Callable[[bytes, int], None]  # (serialized message, receive time in ns since epoch)


class Outlet:
    """A per-sample publisher: to the middleware (other processes, tools, bags) and, without
    the middleware, to subscribers of the same topic in this process (see ProcessBus)."""

    HOLD_CHECK_PERIOD = 0.01  # s

    def __init__(self, bus: ProcessBus, publisher: Any):
        self._bus = bus
        self.publisher = publisher
        self.local: list[Deliver] = []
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
        self.publisher.publish(data)
        if self.local:
            self._bus.deliver(self.local, data)

    def get_subscription_count(self) -> int:
        return int(self.publisher.get_subscription_count()) + len(self.local)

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
            self._hold_node.get_logger().error(
                f"{self.publisher.topic_name}: {have} of {self._readers_needed} readers matched "
                f"at the peer timeout; sending {len(self._held)} held samples anyway"
                f"{'' if also else ' (the hosts had not said their readers were matched)'}")
        held, self._held = self._held, None
        self._hold_timer.cancel()
        for data in held:
            self.publish(data)


def declare_peer_timeout(node: Node) -> float:
    """The one start-up deadline every node that waits for its peers uses (seconds)."""
    return float(declare(node, "peer_timeout", 20.0, "how long to wait for peers at start-up "
                         "before going on without them", "s", 0.1, 3600.0))


@dataclasses.dataclass
class _Wanted:
    """What the subscribers in this process of a topic published elsewhere ask of their
    shared reader: the deepest queue, batches only if all of them take batches."""

    node: Node
    msg_type: Any
    qos: QoSProfile
    batch: bool
    callbacks: list[Deliver]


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
    delivery of the same bus. docs/timing.md has the measurements.

    ``deferred`` (run_nodes): the middleware readers are created by :meth:`open`, once every
    node of the process exists, so a topic that a later node of this process publishes never
    gets one, and each topic gets one reader with the deepest queue, not one rebuilt for
    every deeper subscriber. Created at once and closed when the publisher came, such a
    reader was still counted by the new writer as matched for a while: its hold
    (Outlet.hold_until_matched) took it for a reader in another process and sent before
    that one was there (seen in a two-rig lockstep test: a writer with one remote reader to
    wait for counted 2 at once).
    """

    BATCH_PERIOD = 0.02

    def __init__(self, deferred: bool = False) -> None:
        self.outlets: dict[str, Outlet] = {}
        self.readers: dict[str, _SharedReader] = {}
        self._wanted: dict[str, _Wanted] = {}  # by topic published elsewhere
        self._open = not deferred
        self._queue: deque[tuple[list[Deliver], bytes]] = deque()
        self._delivering = False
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
        outlet = self.outlets[name] = Outlet(self, node.create_publisher(msg_type, topic, qos))
        wanted = self._wanted.pop(name, None)
        if wanted is not None:  # subscribers created earlier now take it from here
            outlet.local.extend(wanted.callbacks)
            reader = self.readers.pop(name, None)
            if reader is not None:
                reader.close()
        return outlet

    def subscribe(self, node: Node, msg_type: Any, topic: str, callback: Deliver,
                  qos: QoSProfile, batch: bool = False) -> None:
        name = node.resolve_topic_name(topic)
        if name in self.outlets:
            self.outlets[name].local.append(callback)
            return
        wanted = self._wanted.get(name)
        if wanted is None:
            self._wanted[name] = _Wanted(node, msg_type, qos, batch, [callback])
        else:
            if qos.depth > wanted.qos.depth:
                wanted.qos = qos
            wanted.batch = wanted.batch and batch  # per-message if any subscriber is
            wanted.callbacks.append(callback)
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

    def open(self) -> None:
        """Create the middleware readers deferred so far; later subscriptions get theirs at
        once."""
        self._open = True
        for name in self._wanted:
            self._make_reader(name)

    def deliver(self, callbacks: list[Deliver], data: bytes) -> None:
        self._queue.append((callbacks, data))
        if self._delivering:
            return
        self._delivering = True
        try:
            while self._queue:
                cbs, payload = self._queue.popleft()
                now = grid_now_ns()
                for cb in cbs:
                    cb(payload, now)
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


class HostProgress:
    """A host node's (monitor's, recorder's) progress, sent on ``host_progress``
    (sensor_msgs/TimeReference, ``source`` = the node) every 20 ms of wall time, changed or
    not (a lost message is made good 20 ms later): ``time_ref`` = the stamp of the newest
    sample (force) it has taken, ``header.stamp`` = that of the newest command. The plant
    keeps at most ``host_window`` ahead of the slowest host by the first, so their 2 s
    queues never overflow however the CPU is shared (lockstep), and ends a run only when every
    host has both of the last sample (both modes; a command is the last message of its
    sample; docs/timing.md).

    It sends nothing until every middleware reader of its process has matched a writer, and
    then -1 until it has taken a sample: the plant and the sources wait for that before
    their first sample. A writer sees a reader matched before the reader has matched it, and
    what it sends in between never reaches that reader; a host at normal priority beside
    rig processes at real-time priority matched up to a second late (two rigs side by side:
    the monitor lost the reference's first 13-800 samples in 7 runs of 27)."""

    PERIOD = 0.02  # s

    def __init__(self, node: Node, enabled: bool):
        from sensor_msgs.msg import TimeReference

        self.newest_ns = -1
        self.newest_command_ns = -1
        self._ready = False
        self._pub: Any = None
        if not enabled:
            return
        self._msg = TimeReference(source=node.get_name())
        self._pub = node.create_publisher(TimeReference, "host_progress", PROGRESS_QOS)
        steady_timer(node, self.PERIOD, self._send)

    def taken(self, stamp_ns: int) -> None:
        if stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns

    def unbounded(self) -> None:
        """A host that takes no per-sample topic: never behind."""
        self.newest_ns = self.newest_command_ns = (2**31 - 1) * 1_000_000_000  # Time.sec max

    def answered(self, stamp_ns: int) -> None:
        """The command answering sample ``stamp_ns`` has been taken."""
        if stamp_ns > self.newest_command_ns:
            self.newest_command_ns = stamp_ns

    def _send(self) -> None:
        if not self._ready:
            readers = list(_BUS.readers.values())
            if not readers and self.newest_ns < 0:
                return  # its readers not made yet (ProcessBus.open)
            if not all(r.subscription.get_publisher_count() >= 1 for r in readers):
                return
            self._ready = True
        ns_to_stamp(self.newest_ns, self._msg.time_ref)
        ns_to_stamp(self.newest_command_ns, self._msg.header.stamp)
        self._pub.publish(self._msg)


class HostsHeard:
    """The rig's side of HostProgress: the newest sample and command each host has said it
    took (``samples``, ``commands``: graph-clock ns by host), read from ``host_progress``
    while ``expected`` > 0, or always with ``listen`` (the plant: it also waits at the end
    for hosts nobody told it of, started by hand); ``on_update`` is called after each
    message."""

    def __init__(self, node: Node, expected: int, on_update: Callable[[], None] | None = None,
                 listen: bool = False):
        from sensor_msgs.msg import TimeReference

        self.expected = expected
        self.samples: dict[str, int] = {}
        self.commands: dict[str, int] = {}
        self._node, self._on_update = node, on_update
        self._sub: Any = node.create_subscription(
            TimeReference, "host_progress", self._on_progress, PROGRESS_QOS,
        ) if expected or listen else None

    def _on_progress(self, msg: Any) -> None:
        if self._sub is None:
            # delivered after stop_reading (queued before it): after give_up it would count
            # a host again that is no longer heard, and the plant waited for ever at the end
            return
        self.samples[msg.source] = stamp_to_ns(msg.time_ref)
        self.commands[msg.source] = stamp_to_ns(msg.header.stamp)
        if self._on_update is not None:
            self._on_update()

    @property
    def all_heard(self) -> bool:
        """Every expected host has said something (its readers are matched, HostProgress)."""
        return len(self.samples) >= self.expected

    @property
    def required(self) -> int:
        """The hosts to wait for: the expected ones, or as many as have been heard."""
        return max(self.expected, len(self.samples))

    def give_up(self) -> None:
        """Wait for no host from now on (one of them is gone)."""
        self.expected = 0
        self.samples.clear()
        self.commands.clear()
        self.stop_reading()

    def stop_reading(self) -> None:
        if self._sub is not None:
            self._node.destroy_subscription(self._sub)
            self._sub = None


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
    time in ns)``, the message decoded from its serialized form by ``decode`` (nodes/wire.py;
    about 20 us less per message than rclpy's conversion). ``batch``: no per-message wake-up
    is needed (ProcessBus). A message that does not decode is reported (throttled) and
    dropped; the node goes on."""
    from .wire import WireError

    def on_data(data: bytes, received_ns: int) -> None:
        try:
            msg = decode(data)
        except WireError as exc:
            node.get_logger().warn(f"{topic}: undecodable message ignored ({exc})",
                                   throttle_duration_sec=5.0)
            return
        callback(msg, received_ns)

    _BUS.subscribe(node, msg_type, topic, on_data, qos, batch)


def publish_raw(node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> Outlet:
    """A per-sample publisher through the process bus; ``publish(bytes)`` (nodes/wire.py)."""
    return _BUS.publisher(node, msg_type, topic, qos)


def descriptor(spec: ParamSpec, name: str) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit else ""
    extra = f" (one of: {', '.join(spec.choices)})" if spec.choices else ""
    d = ParameterDescriptor(name=name, description=f"{spec.description}{unit}{extra}")
    if spec.low is not None and spec.high is not None:
        if isinstance(spec.low, int) and isinstance(spec.high, int):
            d.integer_range = [IntegerRange(from_value=spec.low, to_value=spec.high, step=1)]
        else:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    return d


def declare(node: Node, name: str, default: Any, description: str, unit: str = "",
            low: float | None = None, high: float | None = None,
            choices: tuple[str, ...] | None = None, read_only: bool = True) -> Any:
    """Declare a parameter with its descriptor (description, unit, range or choices).

    ``read_only`` parameters are fixed once the node runs: rclpy refuses to set them and says
    so. Ranges are checked by rclpy from the descriptor; choices here, at start-up.
    """
    d = descriptor(ParamSpec(unit, description, low, high, choices), name)
    d.read_only = read_only
    value = node.declare_parameter(name, default, d).value
    if choices is not None and value not in choices:
        raise ConfigError(f"{node.get_name()}: parameter {name} must be one of "
                          f"{', '.join(choices)}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{node.get_name()}: parameter {name} must be finite")
    return value


def declare_dataclass(node: Node, prefix: str, value: Any, read_only: bool = False,
                      skip: tuple[str, ...] = ()) -> Any:
    """Declare one parameter per schema field of ``value`` (its values are the defaults) and
    return ``value`` rebuilt from them (the schema validates it). ``skip``: fields another
    parameter already sets."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(value):
        if f.name in skip:
            continue
        name = f"{prefix}{f.name}"
        current = getattr(value, f.name)
        if dataclasses.is_dataclass(current):
            changes[f.name] = declare_dataclass(node, f"{name}.", current, read_only)
            continue
        spec = f.metadata.get("spec")
        d = descriptor(spec, name) if isinstance(spec, ParamSpec) else ParameterDescriptor(name=name)
        d.read_only = read_only
        changes[f.name] = node.declare_parameter(name, current, d).value
    return dataclasses.replace(value, **changes)


def check_parameter(spec: ParamSpec | None, param: Parameter, expected: Any) -> str | None:
    """Why ``param`` is not an acceptable new value for a field like ``expected``, or None."""
    value = param.value
    if isinstance(expected, bool):
        ok = isinstance(value, bool)
    elif isinstance(expected, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif isinstance(expected, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(expected))
    if not ok:
        return f"{param.name}: expected {type(expected).__name__}, got {value!r}"
    if isinstance(value, float) and not math.isfinite(value):
        return f"{param.name}: must be finite, got {value!r}"
    if spec is not None:
        reason = check_value(spec, value)
        if reason is not None:
            return f"{param.name} {reason}"
    return None


def result(reason: str | None) -> SetParametersResult:
    return SetParametersResult(successful=reason is None, reason=reason or "")


def make_executor() -> Any:
    """EventsExecutor (about 2.5x less CPU here); set EHFLS_EXECUTOR=single to fall back."""
    choice = os.environ.get("EHFLS_EXECUTOR", "events")
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except Exception as exc:
            print(f"ehfls: EventsExecutor unavailable ({exc}); using SingleThreadedExecutor",
                  file=sys.stderr)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def die_with_launcher() -> None:
    """Started by ``ehfls launch``: end (SIGTERM) when the launcher ends, so no node outlives
    it. Done here, after exec: a preexec_fn is unsafe when the launcher has threads."""
    parent = os.environ.get("EHFLS_PARENT_PID")
    if not parent:
        return
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except OSError:
        return
    if os.getppid() != int(parent):  # the launcher is already gone
        os.kill(os.getpid(), signal.SIGTERM)


MIDDLEWARE_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_middleware_profile() -> None:
    """Load config/fastdds.xml (a shared-memory queue deep enough for a catch-up burst, a
    1 s participant lease) unless a Fast DDS profile file is already set. Before rclpy.init,
    in every process of the project that joins the graph (nodes, tools, player)."""
    from ..core.params import config_dir

    profile = config_dir() / "fastdds.xml"
    if profile.is_file() and not os.environ.get(MIDDLEWARE_PROFILE_ENV):
        os.environ[MIDDLEWARE_PROFILE_ENV] = str(profile)


def run_nodes(factories: list[Callable[[list[str] | None], Node]], args: list[str] | None = None,
              rig_side: bool = True) -> int:
    """Create the nodes, spin them on one executor until shutdown (SIGINT), clean up.

    A configuration error prints one line and returns 2 (no traceback). Without a namespace
    remap the nodes run in the default namespace ``/ehfls``. ``rig_side``: a process with a
    rig node (plant, sources, controller) runs at SCHED_FIFO RIG_PRIORITY unless
    EHFLS_RT_PRIORITY says otherwise; the host's (monitor, recorder) at normal priority.
    """
    args = list(sys.argv if args is None else args)
    if not any(a.startswith("__ns:=") for a in args):
        args += ["--ros-args", "-r", f"__ns:={DEFAULT_NAMESPACE}"]
    # before rclpy.init: the middleware's threads inherit it
    apply_realtime_priority(RIG_PRIORITY if rig_side else 0)
    use_middleware_profile()
    # SIGINT and SIGTERM end the loop, and the nodes close with rclpy still up: rclpy's own
    # SIGINT handler shut the context down at once, and a timer already queued then failed
    # on it (a FATAL "Exception in 'timers' callback" in the hosts' logs at the end of runs)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)

    stop = {"requested": False}

    def _terminate(_sig: int, _frame: object) -> None:
        stop["requested"] = True  # stats written, bag closed, as at the end of a run

    signal.signal(signal.SIGINT, _terminate)
    signal.signal(signal.SIGTERM, _terminate)
    die_with_launcher()
    nodes: list[Node] = []
    executor = None
    reset_process_bus(deferred=True)
    reset_shared_ticks()
    try:
        for factory in factories:
            nodes.append(factory(args))
        _BUS.open()  # the readers of the topics no node of this process publishes
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        while (rclpy.ok() and not stop["requested"]
               and not all(getattr(n, "finished", False) for n in nodes)):
            spin_once_on_grid(executor, 0.1)
        return 0
    except EhflsError as exc:
        print(f"ehfls: {exc}", file=sys.stderr)
        return 2
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # a bad `-p` or params-file value, refused by the parameter's descriptor
        print(f"ehfls: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    except Exception as exc:
        if rclpy.ok():
            raise
        del exc
        return 0
    finally:
        _BUS.close()  # drains the batch readers first: the recorder gets the last messages
        for n in nodes:
            close = getattr(n, "close", None)
            if close is not None:
                close()
            n.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
