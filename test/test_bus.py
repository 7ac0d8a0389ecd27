"""ProcessBus: in-process delivery, shared readers, batches (real rclpy nodes, own domain)."""

from __future__ import annotations

import time

import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ehfls_ros.ros.bus import ProcessBus
from ehfls_ros.ros.qos import RECORDER_QOS, SIGNAL_QOS
from ehfls_ros.ros.wire import WrenchEncoder, decode_wrench

from .rosutil import ros_domain

ENC = WrenchEncoder("load_cell")


@pytest.fixture
def nodes():
    with ros_domain(151):
        rclpy.init()
        made = [Node(f"bus_test_{i}", namespace="/bus") for i in range(3)]
        try:
            yield made
        finally:
            for n in made:
                n.destroy_node()
            rclpy.try_shutdown()


def _spin(nodes, until, timeout=5.0):
    ex = SingleThreadedExecutor()
    for n in nodes:
        ex.add_node(n)
    end = time.monotonic() + timeout
    while time.monotonic() < end and not until():
        ex.spin_once(timeout_sec=0.02)
    for n in nodes:
        ex.remove_node(n)
    return until()


def _collect(bus, node, topic, field, qos=SIGNAL_QOS):
    """Subscribe ``node`` to ``topic`` on ``bus``; the list it returns fills with ``field``
    of every WrenchStamped delivered."""
    got: list = []
    bus.subscribe(node, WrenchStamped, topic, lambda d, t: got.append(getattr(decode_wrench(d), field)), qos)
    return got


def test_a_local_subscriber_gets_the_message_by_call_and_has_no_reader(nodes):
    pub_node, sub_node, _ = nodes
    bus = ProcessBus()
    # subscribed before the publisher exists: a reader first, moved to local delivery after
    early = _collect(bus, sub_node, "force", "force_x")
    assert len(list(sub_node.subscriptions)) == 1
    outlet = bus.publisher(pub_node, WrenchStamped, "force", SIGNAL_QOS)
    late = _collect(bus, sub_node, "force", "force_x")
    assert len(list(sub_node.subscriptions)) == 0
    assert outlet.get_subscription_count() == 2
    outlet.publish(ENC.encode(1, 7.5))
    assert early == [7.5] and late == [7.5]  # delivered during publish(), no spinning


def test_a_callback_that_publishes_locally_does_not_nest(nodes):
    a, b, c = nodes
    bus = ProcessBus()
    order: list[str] = []
    first = bus.publisher(a, WrenchStamped, "reference", SIGNAL_QOS)
    second = bus.publisher(b, WrenchStamped, "force", SIGNAL_QOS)

    def on_reference(data: bytes, t: int) -> None:
        order.append("reference in")
        second.publish(ENC.encode(2, 2.0))
        order.append("reference out")

    bus.subscribe(c, WrenchStamped, "reference", on_reference, SIGNAL_QOS)
    bus.subscribe(c, WrenchStamped, "force", lambda d, t: order.append("force"), SIGNAL_QOS)
    first.publish(ENC.encode(1, 1.0))
    assert order == ["reference in", "reference out", "force"]


def test_local_batch_subscribers_take_a_sample_after_the_answer_it_causes(nodes):
    # single layout: the recorder beside the plant and the controller; the command for a
    # sample is published (and reaches the plant) before the recorder takes the sample,
    # and the recorder gets both with the receive time of their publication
    # (the recorder subscribed before either publisher exists, beside a per-message subscriber
    # of the force: each keeps its own kind when the publisher comes)
    plant, controller, recorder = nodes
    bus = ProcessBus()
    order: list[tuple[str, int]] = []
    for topic in ("force", "valve_command"):
        bus.subscribe(recorder, WrenchStamped, topic,
                      lambda d, t, topic=topic: order.append((f"recorder {topic}", t)),
                      RECORDER_QOS, batch=True)

    def answer(data: bytes, t: int) -> None:
        order.append(("controller force", t))
        command.publish(ENC.encode(decode_wrench(data).stamp_ns, 1.0))

    bus.subscribe(controller, WrenchStamped, "force", answer, SIGNAL_QOS)
    force = bus.publisher(plant, WrenchStamped, "force", SIGNAL_QOS)
    command = bus.publisher(controller, WrenchStamped, "valve_command", SIGNAL_QOS)
    bus.subscribe(plant, WrenchStamped, "valve_command",
                  lambda d, t: order.append(("plant valve_command", t)), SIGNAL_QOS)
    assert len(list(recorder.subscriptions)) == 0  # its readers closed: no middleware reader
    assert force.get_subscription_count() == 2
    force.publish(ENC.encode(1, 5.0))
    assert [who for who, _ in order] == ["controller force", "plant valve_command",
                                         "recorder force", "recorder valve_command"]
    times = dict(order)
    assert times["recorder force"] == times["controller force"]
    assert times["recorder valve_command"] == times["plant valve_command"]


def test_subscribers_of_a_remote_topic_share_one_reader_with_the_deepest_queue(nodes):
    external, metrics, recorder = nodes
    bus = ProcessBus()
    got_m = _collect(bus, metrics, "force", "stamp_ns")
    got_r = _collect(bus, recorder, "force", "stamp_ns", RECORDER_QOS)
    readers = external.get_subscriptions_info_by_topic("/bus/force")
    assert len(readers) == 1 and bus.readers["/bus/force"].qos.depth == RECORDER_QOS.depth
    pub = external.create_publisher(WrenchStamped, "force", SIGNAL_QOS)  # another process's
    assert _spin([external, metrics, recorder], lambda: pub.get_subscription_count() == 1)
    for k in range(5):
        pub.publish(ENC.encode(k, 0.0))
    assert _spin([external, metrics, recorder], lambda: len(got_r) == 5)
    assert got_m == got_r == [0, 1, 2, 3, 4]


def test_batch_readers_wait_for_the_drain_and_deliver_in_receive_order(nodes):
    external, metrics, recorder = nodes
    bus = ProcessBus()
    got: list[tuple[str, int, int]] = []
    for topic in ("force", "reference"):
        bus.subscribe(recorder, WrenchStamped, topic,
                      lambda d, t, topic=topic: got.append((topic, decode_wrench(d).stamp_ns, t)),
                      RECORDER_QOS, batch=True)
    assert len(list(recorder.subscriptions)) == 0  # on the bus's reader node, not watched
    pubs = {t: external.create_publisher(WrenchStamped, t, SIGNAL_QOS) for t in ("force", "reference")}
    assert _spin([external], lambda: all(p.get_subscription_count() == 1 for p in pubs.values()))
    for k in range(4):
        for t in ("force", "reference"):
            pubs[t].publish(ENC.encode(k, 0.0))
    _spin([external, recorder], lambda: False, timeout=0.1)  # the drain timer is not running
    time.sleep(0.3)
    bus.drain()
    assert sorted((t, k) for t, k, _ in got) == sorted((t, k) for k in range(4) for t in ("force", "reference"))
    times = [r for _, _, r in got]
    assert times == sorted(times) and all(r > 1e18 for r in times)  # wall-clock receive times
    # a per-message subscriber joining turns the shared reader into a per-message one
    _collect(bus, metrics, "force", "stamp_ns")
    assert not bus.readers["/bus/force"].batch and bus.readers["/bus/reference"].batch
    bus.close()


def test_an_outlet_holds_what_it_publishes_until_its_readers_are_matched(nodes):
    _, sub_node, _ = nodes
    # a lockstep node: its ROS-time timers stand still without /clock, the hold must not
    pub_node = Node("bus_test_sim_time", namespace="/bus",
                    parameter_overrides=[Parameter("use_sim_time", value=True)])
    nodes.append(pub_node)
    bus = ProcessBus()
    outlet = bus.publisher(pub_node, WrenchStamped, "held", SIGNAL_QOS)
    outlet.hold_until_matched(pub_node, 1, timeout=30.0)
    for k in range(3):  # no reader exists yet: VOLATILE samples would be gone for good
        outlet.publish(ENC.encode(k, float(k)))
    assert outlet.holding
    got: list[float] = []
    sub_node.create_subscription(WrenchStamped, "held", lambda m: got.append(m.wrench.force.x),
                                 SIGNAL_QOS)
    assert _spin([pub_node, sub_node], lambda: len(got) >= 3)
    outlet.publish(ENC.encode(3, 3.0))  # released: straight through
    assert _spin([pub_node, sub_node], lambda: len(got) >= 4)
    assert got == [0.0, 1.0, 2.0, 3.0]
    assert not outlet.holding


def test_an_outlet_whose_reader_never_comes_sends_at_the_timeout(nodes):
    pub_node, _, _ = nodes
    bus = ProcessBus()
    outlet = bus.publisher(pub_node, WrenchStamped, "orphan", SIGNAL_QOS)
    outlet.hold_until_matched(pub_node, 1, timeout=0.3)
    outlet.publish(ENC.encode(0, 1.0))
    t0 = time.monotonic()
    assert _spin([pub_node], lambda: time.monotonic() - t0 > 0.15)
    assert outlet.holding  # not before the timeout
    assert _spin([pub_node], lambda: not outlet.holding)
    assert 0.3 <= time.monotonic() - t0 < 5.0
    outlet.publish(ENC.encode(1, 2.0))  # straight through from now on
    assert not outlet.holding


def test_an_outlet_with_its_readers_already_matched_does_not_hold(nodes):
    pub_node, _, _ = nodes
    bus = ProcessBus()
    outlet = bus.publisher(pub_node, WrenchStamped, "free", SIGNAL_QOS)
    got = _collect(bus, pub_node, "free", "force_x")
    outlet.hold_until_matched(pub_node, 1, timeout=30.0)  # the in-process subscriber counts
    outlet.publish(ENC.encode(0, 4.0))
    assert not outlet.holding and got == [4.0]


def test_a_deferred_bus_makes_no_reader_for_a_topic_published_in_the_process(nodes):
    """run_nodes' bus: readers only once every node exists. A reader made before the
    publisher and closed when it came was still counted as matched by the new writer,
    whose hold then took it for a reader in another process."""
    pub_node, sub_node, other = nodes
    bus = ProcessBus(deferred=True)
    local = _collect(bus, sub_node, "force", "force_x")
    remote = _collect(bus, sub_node, "reference", "force_x")
    assert len(list(sub_node.subscriptions)) == 0  # nothing before open()
    outlet = bus.publisher(pub_node, WrenchStamped, "force", SIGNAL_QOS)
    bus.open()
    assert sorted(bus.readers) == ["/bus/reference"]  # the one published elsewhere
    assert len(list(sub_node.subscriptions)) == 1
    pub = other.create_publisher(WrenchStamped, "reference", SIGNAL_QOS)
    assert _spin([other, sub_node], lambda: pub.get_subscription_count() == 1)
    # no middleware reader of its own to count, ever: only this process's subscriber
    assert _spin([pub_node, sub_node], lambda: False, timeout=0.3) is False
    assert outlet.get_subscription_count() == 1
    outlet.publish(ENC.encode(1, 7.5))
    pub.publish(ENC.encode(2, 2.5))
    assert _spin([other, sub_node], lambda: remote == [2.5])
    assert local == [7.5]
    bus.close()


class _CountingPublisher:
    """An rclpy publisher whose writes are counted (the middleware's share of a publish)."""

    def __init__(self, publisher):
        self.inner, self.writes = publisher, 0

    def publish(self, data):
        self.writes += 1
        self.inner.publish(data)

    def get_subscription_count(self):
        return self.inner.get_subscription_count()


def test_an_outlet_writes_to_the_middleware_only_while_a_reader_is_matched(nodes):
    """The in-process subscriber gets every sample; the middleware only those from the
    count after an external reader matched (VOLATILE: a write nobody matched reaches
    nobody)."""
    pub_node, sub_node, _ = nodes
    bus = ProcessBus()
    outlet = bus.publisher(pub_node, WrenchStamped, "quiet", SIGNAL_QOS)
    outlet.publisher = spy = _CountingPublisher(outlet.publisher)
    local = _collect(bus, pub_node, "quiet", "force_x")
    outlet.publish(ENC.encode(0, 1.0))
    assert outlet.remote_readers == 0 and spy.writes == 0 and local == [1.0]
    got: list[float] = []
    sub_node.create_subscription(WrenchStamped, "quiet", lambda m: got.append(m.wrench.force.x),
                                 SIGNAL_QOS)
    assert _spin([pub_node, sub_node], lambda: outlet.remote_readers == 1)  # the count's timer
    outlet.publish(ENC.encode(1, 2.0))
    assert _spin([pub_node, sub_node], lambda: got == [2.0])
    assert spy.writes == 1 and local == [1.0, 2.0]
    sub_node.destroy_subscription(next(iter(sub_node.subscriptions)))
    assert _spin([pub_node, sub_node], lambda: outlet.remote_readers == 0)
    outlet.publish(ENC.encode(2, 3.0))
    assert spy.writes == 1 and local == [1.0, 2.0, 3.0]


def test_subscribers_of_a_topic_in_the_process_share_one_decode_a_message(nodes):
    from ehfls_ros.ros.bus import publish_raw, reset_process_bus, subscribe_raw

    pub_node, sub_node, other = nodes
    reset_process_bus()
    decoded: list[bytes] = []

    def decode(data):
        decoded.append(data)
        return decode_wrench(data)

    now: list[float] = []
    later: list[float] = []
    subscribe_raw(sub_node, WrenchStamped, "shared", decode, lambda m, t: now.append(m.force_x),
                  SIGNAL_QOS)
    subscribe_raw(other, WrenchStamped, "shared", decode, lambda m, t: later.append(m.force_x),
                  RECORDER_QOS, batch=True)
    outlet = publish_raw(pub_node, WrenchStamped, "shared", SIGNAL_QOS)
    for k in range(3):
        outlet.publish(ENC.encode(k, float(k)))
    assert now == later == [0.0, 1.0, 2.0]
    assert len(decoded) == 3  # one a message, not one a subscriber
    reset_process_bus()


def test_a_host_says_nothing_until_its_readers_have_matched_a_writer(nodes):
    """Lockstep start-up: the plant and the sources wait for this word, since what a writer
    sends before the reader's side has matched it never reaches that reader."""
    from sensor_msgs.msg import TimeReference

    from ehfls_ros.ros import bus
    from ehfls_ros.ros.clock import stamp_to_ns
    from ehfls_ros.ros.handshake import HostProgress
    from ehfls_ros.ros.qos import PROGRESS_QOS

    host, external, listener = nodes
    bus.reset_process_bus()
    try:
        bus.process_bus().subscribe(host, WrenchStamped, "force", lambda d, t: None,
                                    RECORDER_QOS, batch=True)
        progress = HostProgress(host, enabled=True)
        heard: list[int] = []
        listener.create_subscription(TimeReference, "host_progress",
                                     lambda m: heard.append(stamp_to_ns(m.time_ref)),
                                     PROGRESS_QOS)
        assert not _spin([host, listener], lambda: bool(heard), timeout=0.5)  # no writer yet
        external.create_publisher(WrenchStamped, "force", SIGNAL_QOS)
        assert _spin([host, external, listener], lambda: bool(heard))
        assert heard[0] == -1  # matched, nothing taken yet
        progress.taken(5_000_000)
        assert _spin([host, external, listener], lambda: heard[-1] == 5_000_000)
    finally:
        bus.reset_process_bus()


def test_hosts_given_up_stay_given_up_when_a_queued_message_comes_late(nodes):
    """The plant gives the hosts up when one is gone; a host_progress message the executor
    had queued before the subscription was destroyed used to count that host again, and a
    lockstep plant then waited at its end for a host it no longer heard (a test with a
    killed recorder did not finish)."""
    from sensor_msgs.msg import TimeReference

    from ehfls_ros.ros.clock import ns_to_stamp
    from ehfls_ros.ros.handshake import HostsHeard
    from ehfls_ros.ros.qos import PROGRESS_QOS

    plant, host, _ = nodes
    heard = HostsHeard(plant, expected=2, listen=True)
    pub = host.create_publisher(TimeReference, "host_progress", PROGRESS_QOS)
    msg = TimeReference(source="metrics")
    msg.time_ref = ns_to_stamp(149_000_000)
    pub.publish(msg)
    assert _spin([plant, host], lambda: heard.table.samples == {"metrics": 149_000_000})
    assert heard.table.required == 2
    heard.give_up()
    heard.on_progress(msg)  # what the executor still had queued
    assert heard.table.samples == {} and heard.table.required == 0
