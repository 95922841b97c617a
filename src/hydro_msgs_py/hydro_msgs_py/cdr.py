"""The graph's hot messages in their serialized form (CDR, as rmw publishes them).

A node publishes ``bytes`` (``Publisher.publish`` takes a serialized message) and takes
``bytes`` (``create_subscription(..., raw=True)``), so neither side builds or reads a
Python message object on the 1 kHz path: building a ``JointState`` through its property
setters and converting it to C, and converting a taken one back, cost 10-15 us per
message, more than the delivery itself within one process (``hydro bench``). The bytes
deserialize to the message ``rclpy.serialization.serialize_message`` would give for
the same content (tested with rclpy's and rosbags' readers; only the padding bytes,
which rmw leaves uninitialised and the encoders zero, differ), so recorders, ``ros2
topic echo`` and every typed subscriber see the same messages.

Only the two types of the data topics are handled, ``sensor_msgs/JointState`` and
``sensor_msgs/FluidPressure``: :class:`JointStateEncoder` and
:class:`FluidPressureEncoder` fill a template (names, frame id and array lengths fixed
when the encoder is made) with a stamp and values; :func:`decode_joint_state`,
:func:`decode_fluid_pressure` and :func:`stamp_ns` read any message of the type
(little endian, as rmw writes it on the machines this runs on). Layout (OMG CDR,
XCDR1 plain types, as Fast DDS writes ROS 2 messages): a 4-byte encapsulation header
(``00 01``: little endian), then the fields in order, each aligned to its size counted
from the end of that header; a string is a uint32 length (with the NUL) and its bytes,
a sequence a uint32 count and its elements.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from hydro_msgs_py.units import NS_PER_S

__all__ = ["stamp_ns", "decode_joint_state", "decode_fluid_pressure", "JointStateEncoder",
           "FluidPressureEncoder", "CdrError"]

_ORIGIN = 4  # alignment counts from the end of the encapsulation header
_LITTLE_ENDIAN_IDS = (1, 3)  # encapsulation 00 01 / 00 03: CDR_LE, PL_CDR_LE (rmw on x86/ARM)
_STAMP = struct.Struct("<iI")  # Header.stamp: int32 sec, uint32 nanosec
_STAMP_AND_LENGTH = struct.Struct("<iII")  # ... and the frame_id's length (4-aligned)
_TWO_DOUBLES = struct.Struct("<dd")


class CdrError(ValueError):
    """Bytes that are not a serialized message of the expected type."""


def _order(buf: bytes) -> str:
    if len(buf) < 2 or buf[0] != 0 or buf[1] not in _LITTLE_ENDIAN_IDS:
        raise CdrError(f"not little-endian CDR: encapsulation {bytes(buf[:4])!r}")
    return "<"


def _align(pos: int, size: int) -> int:
    return pos + (-(pos - _ORIGIN) % size)


def _string(buf: bytes, pos: int, bo: str) -> tuple[str, int]:
    pos = _align(pos, 4)
    (n,) = struct.unpack_from(bo + "I", buf, pos)
    pos += 4
    if n == 0 or pos + n > len(buf):
        raise CdrError("string runs past the end of the message")
    return bytes(buf[pos:pos + n - 1]).decode("utf-8"), pos + n


def _doubles(buf: bytes, pos: int, bo: str) -> tuple[int, int, int]:
    """(offset of the first element, count, position after the sequence)."""
    pos = _align(pos, 4)
    (n,) = struct.unpack_from(bo + "I", buf, pos)
    pos += 4
    if n:
        pos = _align(pos, 8)
    end = pos + 8 * n
    if end > len(buf):
        raise CdrError("sequence runs past the end of the message")
    return pos, n, end


def header_stamp(buf: bytes) -> tuple[int, int]:
    """The header stamp ``(sec, nanosec)`` of a serialized message whose first field is a
    Header."""
    try:
        _order(buf)
        return _STAMP.unpack_from(buf, _ORIGIN)
    except struct.error:
        raise CdrError("message too short for a header stamp") from None


def stamp_ns(buf: bytes) -> int:
    """The header stamp [ns] of a serialized message whose first field is a Header
    (:func:`header_stamp` in one frame: it is read for every message of the 1 kHz path)."""
    if len(buf) < 12 or buf[0] != 0 or buf[1] not in _LITTLE_ENDIAN_IDS:
        header_stamp(buf)  # raises the reason
    sec, nanosec = _STAMP.unpack_from(buf, _ORIGIN)
    return sec * NS_PER_S + nanosec


def _joint_state_layout(buf: bytes) -> tuple[str, str, list[str], list[tuple[int, int]]]:
    """(byte order, frame_id, names, [(offset, count)] of position, velocity, effort)."""
    bo = _order(buf)
    try:
        frame_id, pos = _string(buf, _ORIGIN + 8, bo)
        pos = _align(pos, 4)
        (n_names,) = struct.unpack_from(bo + "I", buf, pos)
        pos += 4
        names = []
        for _ in range(n_names):
            name, pos = _string(buf, pos, bo)
            names.append(name)
        arrays = []
        for _ in range(3):
            offset, n, pos = _doubles(buf, pos, bo)
            arrays.append((offset, n))
    except struct.error:
        raise CdrError("JointState runs past the end of the message") from None
    return bo, frame_id, names, arrays


class _Layout:
    """What a JointState's bytes look like apart from its stamp and values: a message of
    the same length with the same bytes before its position values and the same
    velocity and effort counts has the same layout (a publisher's messages all do)."""

    __slots__ = ("prefix_end", "prefix", "counts", "names", "unpack")

    def __init__(self, buf: bytes) -> None:
        bo, _frame, names, arrays = _joint_state_layout(buf)
        self.names = names
        self.prefix_end = arrays[0][0]
        self.prefix = bytes(buf[_ORIGIN + 8:self.prefix_end])
        # the uint32 counts of velocity and effort precede their values
        self.counts = [(o, bytes(buf[o:o + 4])) for o in
                       (_count_offset(arrays[0], arrays[1]), _count_offset(arrays[1], arrays[2]))]
        self.unpack = [(struct.Struct(f"{bo}{n}d"), off) for off, n in arrays]

    def matches(self, buf: bytes) -> bool:
        (o1, c1), (o2, c2) = self.counts
        return (buf[_ORIGIN + 8:self.prefix_end] == self.prefix and buf[o1:o1 + 4] == c1
                and buf[o2:o2 + 4] == c2)


def _count_offset(before: tuple[int, int], array: tuple[int, int]) -> int:
    """Offset of the uint32 count of ``array`` (offset, n) that follows ``before``."""
    return _align(before[0] + 8 * before[1], 4)


_LAYOUTS: dict[int, _Layout] = {}  # by message length


def _layout(buf: bytes) -> _Layout:
    layout = _LAYOUTS.get(len(buf))
    if layout is None or not layout.matches(buf):
        layout = _LAYOUTS[len(buf)] = _Layout(buf)
    return layout


def decode_joint_state(buf: bytes) -> tuple[int, list[str], tuple[float, ...],
                                            tuple[float, ...], tuple[float, ...]]:
    """(stamp [ns], names, position, velocity, effort) of a serialized JointState."""
    layout = _LAYOUTS.get(len(buf))
    if layout is None or not layout.matches(buf):
        layout = _layout(buf)
    (fp, op), (fv, ov), (fe, oe) = layout.unpack
    return (stamp_ns(buf), layout.names, fp.unpack_from(buf, op), fv.unpack_from(buf, ov),
            fe.unpack_from(buf, oe))


def decode_fluid_pressure(buf: bytes) -> tuple[int, float, float]:
    """(stamp [ns], fluid_pressure [Pa], variance) of a serialized FluidPressure."""
    _order(buf)
    try:
        sec, nanosec, n = _STAMP_AND_LENGTH.unpack_from(buf, _ORIGIN)  # then frame_id
        pos = _ORIGIN + _STAMP_AND_LENGTH.size + n  # the frame_id's bytes are not read
        if n == 0 or pos > len(buf):
            raise CdrError("string runs past the end of the message")
        pressure, variance = _TWO_DOUBLES.unpack_from(buf, _align(pos, 8))
    except struct.error:
        raise CdrError("FluidPressure runs past the end of the message") from None
    return sec * NS_PER_S + nanosec, pressure, variance


_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR little endian, no options


def _pad(buf: bytearray, size: int) -> None:
    buf += bytes(-(len(buf) - _ORIGIN) % size)


def _put_string(buf: bytearray, text: str) -> None:
    data = text.encode("utf-8") + b"\x00"
    _pad(buf, 4)
    buf += struct.pack("<I", len(data)) + data


def _header(frame_id: str) -> bytearray:
    buf = bytearray(_CDR_LE)
    buf += struct.pack("<iI", 0, 0)  # stamp, written per message
    _put_string(buf, frame_id)
    return buf


class _Template:
    """A serialized message to fill in: stamp at offset 4, values at fixed offsets.
    Padding bytes are zero (rmw leaves its own uninitialised), so equal content gives
    equal bytes."""

    def __init__(self, template: bytearray) -> None:
        self.buf = template

    def _stamp_into(self, ns: int) -> None:
        _STAMP.pack_into(self.buf, _ORIGIN, ns // NS_PER_S, ns % NS_PER_S)


class JointStateEncoder(_Template):
    """JointStates with fixed ``names``, ``frame_id`` and array lengths (``n_position``,
    ``n_velocity``, ``n_effort``: each 0 or ``len(names)``)."""

    def __init__(self, names: Sequence[str], frame_id: str, *, n_position: int = 0,
                 n_velocity: int = 0, n_effort: int = 0) -> None:
        buf = _header(frame_id)
        _pad(buf, 4)
        buf += struct.pack("<I", len(names))
        for name in names:
            _put_string(buf, name)
        self._arrays = []  # (values' Struct, offset) of position, velocity, effort
        for n in (n_position, n_velocity, n_effort):
            _pad(buf, 4)
            buf += struct.pack("<I", n)
            if n:
                _pad(buf, 8)
            self._arrays.append((struct.Struct(f"<{n}d"), len(buf)))
            buf += bytes(8 * n)
        super().__init__(buf)

    def encode(self, ns: int, position: Sequence[float] = (), velocity: Sequence[float] = (),
               effort: Sequence[float] = ()) -> bytes:
        """The serialized message stamped ``ns`` (values: as many as the encoder's
        lengths)."""
        buf = self.buf
        _STAMP.pack_into(buf, _ORIGIN, ns // NS_PER_S, ns % NS_PER_S)
        (fp, op), (fv, ov), (fe, oe) = self._arrays
        if fp.size:
            fp.pack_into(buf, op, *position)
        if fv.size:
            fv.pack_into(buf, ov, *velocity)
        if fe.size:
            fe.pack_into(buf, oe, *effort)
        return bytes(buf)


class FluidPressureEncoder(_Template):
    """FluidPressures with a fixed ``frame_id`` and ``variance``."""

    def __init__(self, frame_id: str, variance: float = 0.0) -> None:
        buf = _header(frame_id)
        _pad(buf, 8)
        self._offset = len(buf)
        buf += struct.pack("<dd", 0.0, variance)
        super().__init__(buf)
        self._value = struct.Struct("<d")

    def encode(self, ns: int, pressure_pa: float) -> bytes:
        self._stamp_into(ns)
        self._value.pack_into(self.buf, self._offset, pressure_pa)
        return bytes(self.buf)
