"""The per-sample messages on the wire: CDR encoders and decoders for the five types.

rclpy converts every message between Python objects and C structures; at 1 kHz on this
machine that costs about 20 us per received message and 10-20 us per publication, a fifth of
the graph's CPU (docs/decisions/003-process-bus.md). The hot paths therefore publish serialized bytes
(``Publisher.publish(bytes)``) and take serialized bytes (``raw=True`` subscriptions), and this
module writes and reads them: plain CDR (XCDR1) as rmw_fastrtps_cpp uses for these types,
checked field by field against rclpy's own serializer in test/test_wire.py.

Decoders accept any valid message of the type (any frame_id, any joint names, either byte
order) and raise WireError on a truncated or malformed one; encoders are built once per
constant part (frame_id, joint names, array lengths) and then only pack the numbers.
"""

from __future__ import annotations

import struct
from typing import Any, NamedTuple

from ..core.errors import EhflsError

LITTLE_ENDIAN = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0
_LE_STAMP = struct.Struct("<iI")  # a header's stamp, little-endian
_LE_HEADER = struct.Struct("<iII")  # a header's stamp and its frame_id's length


class WireError(EhflsError):
    """A serialized message that is not a valid message of the expected type."""


class Stamped(NamedTuple):
    stamp_ns: int
    frame_id: str


class Wrench(NamedTuple):
    stamp_ns: int
    force_x: float
    force_y: float
    force_z: float
    torque_x: float
    torque_y: float
    torque_z: float


class Vector3(NamedTuple):
    stamp_ns: int
    frame_id: str
    x: float
    y: float
    z: float


class Pressure(NamedTuple):
    stamp_ns: int
    fluid_pressure: float
    variance: float


class Joints(NamedTuple):
    stamp_ns: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    """Sequential CDR reads; alignment is relative to the end of the 4-byte encapsulation."""

    __slots__ = ("data", "order", "pos")

    def __init__(self, data: bytes):
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise WireError("not a plain CDR message (bad encapsulation header)")
        self.data = data
        self.pos = 4
        self.order = "<" if data[1] == 1 else ">"

    def _align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def take(self, fmt: str, size: int, align: int) -> tuple[Any, ...]:
        self._align(align)
        try:
            out = struct.unpack_from(self.order + fmt, self.data, self.pos)
        except struct.error:
            raise WireError("message truncated") from None
        self.pos += size
        return out

    def u32(self) -> int:
        return int(self.take("I", 4, 4)[0])

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if n == 0 or end > len(self.data) or self.data[end - 1] != 0:
            raise WireError("malformed string")
        text = self.data[self.pos:end - 1].decode("utf-8", errors="replace")
        self.pos = end
        return text

    def header(self) -> Stamped:
        sec, nanosec = self.take("iI", 8, 4)
        return Stamped(int(sec) * 1_000_000_000 + int(nanosec), self.string())

    def doubles(self, n: int) -> tuple[float, ...]:
        if n == 0:
            return ()
        return self.take(f"{n}d", 8 * n, 8)

    def double_sequence(self) -> tuple[float, ...]:
        n = self.u32()
        if 8 * n > len(self.data):
            raise WireError("malformed sequence length")
        return self.doubles(n)


def stamp_of(data: bytes) -> int:
    """The header stamp (ns) of any message that starts with a std_msgs/Header."""
    if len(data) >= 12 and data[0] == 0 and data[1] == 1:  # little-endian: one unpack
        sec, nanosec = _LE_STAMP.unpack_from(data, 4)
    else:
        sec, nanosec = _Reader(data).take("iI", 8, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


_LE_DOUBLES: dict[int, struct.Struct] = {}


def _header_doubles(data: bytes, count: int) -> tuple[Stamped, tuple[float, ...]]:
    """A header followed by ``count`` doubles (the layout HeaderDoublesEncoder writes).

    A well-formed little-endian message (every one the nodes write) is read with two
    precompiled unpacks, where the general reader makes a call and a format string a field
    (half of a decode's time); anything else goes to the general reader, which reads the
    same values or raises the same WireError."""
    size = len(data)
    if count and size >= 16 and data[0] == 0 and data[1] == 1:
        sec, nanosec, n = _LE_HEADER.unpack_from(data, 4)
        end = 16 + n
        at = end + (-(end - 4) % 8)
        if n and at + 8 * count <= size and data[end - 1] == 0:
            values = _LE_DOUBLES.get(count)
            if values is None:
                values = _LE_DOUBLES[count] = struct.Struct(f"<{count}d")
            return (Stamped(sec * 1_000_000_000 + nanosec,
                            data[16:end - 1].decode("utf-8", errors="replace")),
                    values.unpack_from(data, at))
    r = _Reader(data)
    return r.header(), r.doubles(count)


def decode_wrench(data: bytes) -> Wrench:
    """geometry_msgs/msg/WrenchStamped."""
    h, values = _header_doubles(data, 6)
    return Wrench(h.stamp_ns, *values)


def decode_vector3(data: bytes) -> Vector3:
    """geometry_msgs/msg/Vector3Stamped."""
    h, values = _header_doubles(data, 3)
    return Vector3(h.stamp_ns, h.frame_id, *values)


def decode_pressure(data: bytes) -> Pressure:
    """sensor_msgs/msg/FluidPressure."""
    h, values = _header_doubles(data, 2)
    return Pressure(h.stamp_ns, *values)


_LE_U32 = struct.Struct("<I")


def _joints_le(data: bytes) -> Joints | None:
    """decode_joints for a well-formed little-endian message, None for anything else (the
    general reader then reads it, or raises): precompiled unpacks, no call a field."""
    size = len(data)
    if size < 16 or data[0] != 0 or data[1] != 1:
        return None
    sec, nanosec, n = _LE_HEADER.unpack_from(data, 4)
    pos = 16 + n
    if not n or pos > size or data[pos - 1] != 0:
        return None
    pos += -(pos - 4) % 4
    if pos + 4 > size:
        return None
    (count,) = _LE_U32.unpack_from(data, pos)
    pos += 4
    if 4 * count > size:
        return None
    names = []
    for _ in range(count):
        pos += -(pos - 4) % 4
        if pos + 4 > size:
            return None
        (n,) = _LE_U32.unpack_from(data, pos)
        end = pos + 4 + n
        if not n or end > size or data[end - 1] != 0:
            return None
        names.append(data[pos + 4:end - 1].decode("utf-8", errors="replace"))
        pos = end
    arrays: list[tuple[float, ...]] = []
    for _ in range(3):
        pos += -(pos - 4) % 4
        if pos + 4 > size:
            return None
        (n,) = _LE_U32.unpack_from(data, pos)
        pos += 4
        if n:
            pos += -(pos - 4) % 8
            if pos + 8 * n > size:
                return None
            arrays.append(struct.unpack_from(f"<{n}d", data, pos))
            pos += 8 * n
        else:
            arrays.append(())
    return Joints(sec * 1_000_000_000 + nanosec, tuple(names), *arrays)


def decode_joints(data: bytes) -> Joints:
    """sensor_msgs/msg/JointState (a little-endian one by :func:`_joints_le`)."""
    fast = _joints_le(data)
    return fast if fast is not None else _joints_general(data)


def _joints_general(data: bytes) -> Joints:
    r = _Reader(data)
    stamp = r.header().stamp_ns
    count = r.u32()
    if 4 * count > len(data):
        raise WireError("malformed name sequence length")
    names = tuple(r.string() for _ in range(count))
    return Joints(stamp, names, r.double_sequence(), r.double_sequence(), r.double_sequence())


class _Layout:
    """Builds a message's constant bytes (little-endian) and records where the numbers go."""

    def __init__(self) -> None:
        self.buf = bytearray(LITTLE_ENDIAN)

    def _align(self, n: int) -> None:
        self.buf += bytes(-(len(self.buf) - 4) % n)

    def stamp(self) -> int:
        self._align(4)
        at = len(self.buf)
        self.buf += bytes(8)
        return at

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", value)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.u32(len(raw) + 1)
        self.buf += raw + b"\x00"

    def doubles(self, n: int) -> int:
        if n == 0:
            return len(self.buf)
        self._align(8)
        at = len(self.buf)
        self.buf += bytes(8 * n)
        return at

    def double_sequence(self, n: int) -> int:
        self.u32(n)
        return self.doubles(n)

    def done(self) -> bytearray:
        self._align(4)  # whole 4-byte words; readers (rosbags) allow at most 3 bytes of padding
        return self.buf


class _Encoder:
    """A message template: ``encode(stamp_ns, *numbers)`` packs stamp and numbers into it."""

    def __init__(self, layout: _Layout, stamp_at: int, blocks: list[tuple[int, int]]):
        self._buf = layout.done()
        self._stamp_at = stamp_at
        self._blocks = [(at, struct.Struct(f"<{n}d")) for at, n in blocks]

    def _stamp(self, stamp_ns: int) -> None:
        struct.pack_into("<iI", self._buf, self._stamp_at, *divmod(stamp_ns, 1_000_000_000))


class HeaderDoublesEncoder(_Encoder):
    """A std_msgs/Header, then ``count`` float64: ``encode(stamp_ns, *numbers)``; numbers not
    given are 0."""

    def __init__(self, count: int, frame_id: str = ""):
        lay = _Layout()
        stamp_at = lay.stamp()
        lay.string(frame_id)
        super().__init__(lay, stamp_at, [(lay.doubles(count), count)])
        self._zeros = (0.0,) * count

    def encode(self, stamp_ns: int, *numbers: float) -> bytes:
        self._stamp(stamp_ns)
        at, s = self._blocks[0]
        s.pack_into(self._buf, at, *numbers, *self._zeros[len(numbers):])
        return bytes(self._buf)


class WrenchEncoder(HeaderDoublesEncoder):
    """geometry_msgs/msg/WrenchStamped: force x, y, z, torque x, y, z."""

    def __init__(self, frame_id: str = ""):
        super().__init__(6, frame_id)


class Vector3Encoder(HeaderDoublesEncoder):
    """geometry_msgs/msg/Vector3Stamped: x, y, z."""

    def __init__(self, frame_id: str = ""):
        super().__init__(3, frame_id)


class PressureEncoder(HeaderDoublesEncoder):
    """sensor_msgs/msg/FluidPressure: fluid_pressure, variance."""

    def __init__(self, frame_id: str = ""):
        super().__init__(2, frame_id)


class JointsEncoder(_Encoder):
    """JointState with fixed names; position, velocity and effort have ``len(names)`` entries
    each, or none where ``has_effort`` / ``has_velocity`` is False."""

    def __init__(self, names: tuple[str, ...], frame_id: str = "", has_velocity: bool = True,
                 has_effort: bool = True):
        n = len(names)
        self.width = n
        lay = _Layout()
        stamp_at = lay.stamp()
        lay.string(frame_id)
        lay.u32(n)
        for name in names:
            lay.string(name)
        blocks = [(lay.double_sequence(n), n)]
        blocks.append((lay.double_sequence(n if has_velocity else 0), n if has_velocity else 0))
        blocks.append((lay.double_sequence(n if has_effort else 0), n if has_effort else 0))
        super().__init__(lay, stamp_at, blocks)

    def encode(self, stamp_ns: int, *arrays: tuple[float, ...]) -> bytes:
        """``encode(stamp, position, velocity, effort)``, each a tuple of ``len(names)``."""
        self._stamp(stamp_ns)
        if len(arrays) != len(self._blocks):
            raise WireError(f"JointsEncoder: expected {len(self._blocks)} arrays, got {len(arrays)}")
        for (at, s), values in zip(self._blocks, arrays):
            s.pack_into(self._buf, at, *values)
        return bytes(self._buf)


class TimeEncoder:
    """rosgraph_msgs/msg/Clock (one builtin_interfaces/Time)."""

    _S = struct.Struct("<4siI")

    def encode(self, stamp_ns: int) -> bytes:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return self._S.pack(LITTLE_ENDIAN, sec, nanosec)
