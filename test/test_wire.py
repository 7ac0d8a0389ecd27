"""The hand-written CDR against rclpy's own serializer, both directions.

(Lengths are not compared: rclpy's serializer sometimes appends padding beyond the body.)
"""

from __future__ import annotations

import math
import random
import struct

import pytest
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from ehfls_ros.ros.wire import (
    JointsEncoder,
    PressureEncoder,
    TimeEncoder,
    Vector3Encoder,
    WireError,
    WrenchEncoder,
    decode_joints,
    decode_pressure,
    decode_vector3,
    decode_wrench,
)

FRAMES = ["", "a", "ab", "abc", "load_cell", "disturbance_cylinder", "päth/ü"]
STAMPS = [0, 1, 999_999_999, 1_000_000_000, 1_797_296_410_327_337_216, 2**31 * 10**9 - 1]


def _ns(msg_stamp) -> int:
    return msg_stamp.sec * 1_000_000_000 + msg_stamp.nanosec


def _values(rng: random.Random, n: int) -> list[float]:
    pool = [0.0, -0.0, 1.5, -2.25e7, 1e-300, math.inf, -math.inf]
    return [rng.choice(pool) if rng.random() < 0.3 else rng.uniform(-1e6, 1e6) for _ in range(n)]


@pytest.mark.parametrize("frame", FRAMES)
def test_wrench_both_ways(frame):
    rng = random.Random(frame)
    enc = WrenchEncoder(frame)
    for stamp in STAMPS:
        v = _values(rng, 6)
        msg = deserialize_message(enc.encode(stamp, *v), WrenchStamped)
        assert msg.header.frame_id == frame and _ns(msg.header.stamp) == stamp
        f, t = msg.wrench.force, msg.wrench.torque
        assert [f.x, f.y, f.z, t.x, t.y, t.z] == v
        back = decode_wrench(serialize_message(msg))
        assert back.stamp_ns == stamp and list(back[1:]) == v


@pytest.mark.parametrize("frame", FRAMES)
def test_vector3_and_pressure_both_ways(frame):
    rng = random.Random(frame)
    venc, penc = Vector3Encoder(frame), PressureEncoder(frame)
    for stamp in STAMPS:
        v = _values(rng, 3)
        msg = deserialize_message(venc.encode(stamp, *v), Vector3Stamped)
        assert (msg.header.frame_id, _ns(msg.header.stamp)) == (frame, stamp)
        assert [msg.vector.x, msg.vector.y, msg.vector.z] == v
        assert decode_vector3(serialize_message(msg)) == (stamp, frame, *v)
        p = _values(rng, 2)
        msg = deserialize_message(penc.encode(stamp, *p), FluidPressure)
        assert [msg.fluid_pressure, msg.variance] == p and _ns(msg.header.stamp) == stamp
        assert decode_pressure(serialize_message(msg)) == (stamp, *p)


@pytest.mark.parametrize("names", [(), ("a",), ("load_cylinder",), ("bb", "c"),
                                   ("disturbance_cylinder", "disturbance_cylinder_true"),
                                   ("j1", "joint_two", "j3")])
@pytest.mark.parametrize("has_velocity,has_effort", [(True, True), (True, False), (False, True)])
def test_joint_state_both_ways(names, has_velocity, has_effort):
    rng = random.Random(str(names))
    n = len(names)
    for frame in ("", "abc", "disturbance_cylinder"):
        enc = JointsEncoder(names, frame, has_velocity=has_velocity, has_effort=has_effort)
        for stamp in STAMPS[:3]:
            pos = tuple(_values(rng, n))
            vel = tuple(_values(rng, n)) if has_velocity else ()
            eff = tuple(_values(rng, n)) if has_effort else ()
            data = enc.encode(stamp, pos, vel, eff)
            msg = deserialize_message(data, JointState)
            assert (msg.header.frame_id, _ns(msg.header.stamp)) == (frame, stamp)
            assert tuple(msg.name) == names
            assert (tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)) == (pos, vel, eff)
            assert decode_joints(serialize_message(msg)) == (stamp, names, pos, vel, eff)


def test_joint_state_with_unequal_arrays_decodes():
    msg = JointState(name=["a", "bb", "ccc"], position=[1.0], velocity=[], effort=[2.0, 3.0, 4.0])
    msg.header.stamp.sec = 7
    assert decode_joints(serialize_message(msg)) == (
        7_000_000_000, ("a", "bb", "ccc"), (1.0,), (), (2.0, 3.0, 4.0))


def test_clock():
    enc = TimeEncoder()
    for stamp in STAMPS:
        msg = deserialize_message(enc.encode(stamp), Clock)
        assert _ns(msg.clock) == stamp


def test_a_standard_reader_reads_what_the_encoders_write():
    """rosbags (what bags are read with) is strict about the payload's length."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for frame in FRAMES:
        w = ts.deserialize_cdr(WrenchEncoder(frame).encode(5, 1.0, 2.0), "geometry_msgs/msg/WrenchStamped")
        assert (w.header.frame_id, w.wrench.force.x, w.wrench.force.y) == (frame, 1.0, 2.0)
        v = ts.deserialize_cdr(Vector3Encoder(frame).encode(5, 3.0), "geometry_msgs/msg/Vector3Stamped")
        assert v.vector.x == 3.0
        p = ts.deserialize_cdr(PressureEncoder(frame).encode(5, 4.0), "sensor_msgs/msg/FluidPressure")
        assert p.fluid_pressure == 4.0
        for names in ((), ("load_cylinder",), ("disturbance_cylinder", "disturbance_cylinder_true")):
            for has_effort in (True, False):
                n = len(names)
                data = JointsEncoder(names, frame, has_effort=has_effort).encode(
                    5, (1.0,) * n, (2.0,) * n, (3.0,) * n if has_effort else ())
                j = ts.deserialize_cdr(data, "sensor_msgs/msg/JointState")
                assert list(j.name) == list(names) and list(j.position) == [1.0] * n
    c = ts.deserialize_cdr(TimeEncoder().encode(3_000_000_005), "rosgraph_msgs/msg/Clock")
    assert (c.clock.sec, c.clock.nanosec) == (3, 5)


def test_big_endian_is_read():
    # a big-endian writer (another DDS vendor) sends the same fields byte-swapped
    import struct

    frame = b"ab\x00"
    body = struct.pack(">iII", 3, 5, len(frame)) + frame + b"\x00" + struct.pack(">3d", 1.0, 2.0, 3.0)
    assert decode_vector3(b"\x00\x00\x00\x00" + body) == (3_000_000_005, "ab", 1.0, 2.0, 3.0)


@pytest.mark.parametrize("decode", [decode_wrench, decode_vector3, decode_pressure, decode_joints])
def test_malformed_input_raises_wire_error(decode):
    good = {decode_wrench: serialize_message(WrenchStamped()),
            decode_vector3: serialize_message(Vector3Stamped()),
            decode_pressure: serialize_message(FluidPressure()),
            decode_joints: serialize_message(JointState(name=["a"], position=[1.0]))}[decode]
    decode(good)
    bad = [b"", b"\x00", b"\x07\x01\x00\x00" + good[4:], good[:-9], good[:13],
           good[:12] + b"\xff\xff\xff\x7f" + good[16:]]
    for data in bad:
        with pytest.raises(WireError):
            decode(data)


@pytest.mark.parametrize("count", [2, 3, 6])
def test_the_little_endian_fast_path_reads_as_the_general_reader(count):
    """_header_doubles' precompiled unpacks against the general reader on every frame,
    every prefix of each message, and corrupted lengths and terminators: the same values
    or the same WireError (NaN compared by its bits)."""
    from ehfls_ros.ros.wire import HeaderDoublesEncoder, _header_doubles, _Reader

    def general(data):
        r = _Reader(data)
        return r.header(), r.doubles(count)

    def outcome(read, data):
        try:
            h, values = read(data)
        except WireError as exc:
            return ("error", str(exc))
        return (h, tuple(struct.pack("<d", v) for v in values))

    rng = random.Random(count)
    for frame in FRAMES:
        good = HeaderDoublesEncoder(count, frame).encode(
            rng.choice(STAMPS), *_values(rng, count - 1), math.nan)
        cases = [good[:n] for n in range(len(good) + 1)]
        for at, byte in ((12, 0), (12, 0xFF), (15, 0x7F), (16 + len(frame.encode()), 1)):
            if at < len(good):
                cases.append(good[:at] + bytes([byte]) + good[at + 1:])
        for data in cases:
            assert outcome(lambda d: _header_doubles(d, count), data) == outcome(general, data), data


def test_the_little_endian_joint_state_path_reads_as_the_general_reader():
    """_joints_le against the general reader: every prefix of messages with 0-3 names and
    arrays of 0-3 values, and corrupted lengths and terminators."""
    from ehfls_ros.ros.wire import _joints_general, _joints_le

    def outcome(read, data):
        try:
            j = read(data)
        except WireError as exc:
            return ("error", str(exc))
        if j is None:
            return None
        return (j.stamp_ns, j.name, *(tuple(struct.pack("<d", v) for v in a)
                                      for a in (j.position, j.velocity, j.effort)))

    rng = random.Random(5)
    for names in ([], ["a"], ["load", "abc"], ["päth/ü", ""], ["j1", "j22", "j333"]):
        for sizes in ((len(names), len(names), 0), (0, 0, 0), (1, 2, 3), (3, 0, 1)):
            msg = JointState(name=names, position=_values(rng, sizes[0]),
                             velocity=_values(rng, sizes[1]), effort=_values(rng, sizes[2]))
            msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 11
            good = serialize_message(msg)
            cases = [good[:n] for n in range(len(good) + 1)]
            for at in (12, 16, 20, len(good) - 9, len(good) - 5):
                if 0 < at < len(good):
                    cases += [good[:at] + bytes([b]) + good[at + 1:] for b in (0, 1, 0x7F, 0xFF)]
            for data in cases:
                fast = outcome(_joints_le, data)
                if fast is not None:  # the fast path's answer is the general reader's
                    assert fast == outcome(_joints_general, data), data
                assert outcome(decode_joints, data) == outcome(_joints_general, data), data
            assert outcome(_joints_le, good) is not None  # every well-formed one takes it
