"""Reading CDR-serialized messages of the contract without rclpy's deserialization.

Every type of the contract begins with a builtin_interfaces/Time (``std_msgs/Header.stamp``,
or ``rosgraph_msgs/Clock.clock``; a MarkerArray's first marker's header). Reading those 8
bytes costs a microsecond, deserializing the message into Python objects tens: the recorder
stamps what it writes with it, and the nodes judge an incoming message by it before paying
for the rest (issue 11: a flood of stale messages costs little).

The nodes' inputs are read from their bytes too (issue 11: a flood with plausible stamps must
be cheap to reject, and rclpy's deserialization into Python objects costs 40 to 60 us a
message): `read_joint_state` gives a JointState's names and arrays, `read_header_doubles`
the body of a type that is a Header and a fixed block of float64 (sensor_msgs/Imu,
geometry_msgs/PoseWithCovarianceStamped). They read plain CDR (XCDR1, the encoding rmw
writes): 4-byte encapsulation, then fields aligned to their size relative to its end. Arrays
come as tuples of floats; `tripod_msgs_py.conversions` validates them (``*_from_cdr``) with
the same rules as the decoded messages (``*_from_msg``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Sequence


from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.stamps import ns_to_s

_CDR_ENCAPSULATIONS = {b"\x00\x00": ">", b"\x00\x01": "<"}  # CDR_BE, CDR_LE (XCDR1 plain)
# Types that start with a sequence of stamped messages instead of a stamp: their stamp is the
# first element's, after the sequence's uint32 length (visualization_msgs/MarkerArray).
SEQUENCE_STAMPED_TYPES = frozenset({"visualization_msgs/msg/MarkerArray"})


def cdr_leading_stamp_ns(data: bytes, *, in_sequence: bool = False) -> int:
    """Integer ns of the builtin_interfaces/Time that a CDR message starts with.

    Every type of the contract begins with one (``std_msgs/Header.stamp``, or
    ``rosgraph_msgs/Clock.clock``): int32 sec and uint32 nanosec right after the 4-byte
    encapsulation header; ``in_sequence`` (a type of `SEQUENCE_STAMPED_TYPES`): the stamp of
    the first element of the sequence the message starts with. Raises ValueError for a buffer
    that is too short (an empty sequence included) or not plain CDR.
    """
    offset = 8 if in_sequence else 4
    if len(data) < offset + 8:
        raise ValueError(f"CDR buffer of {len(data)} bytes is too short for a stamp")
    order = _CDR_ENCAPSULATIONS.get(bytes(data[0:2]))
    if order is None:
        raise ValueError(f"unsupported CDR encapsulation {bytes(data[0:2]).hex()}")
    if in_sequence and struct.unpack_from(order + "I", data, 4)[0] == 0:
        raise ValueError("an empty sequence has no stamp")
    sec, nanosec = struct.unpack_from(order + "iI", data, offset)
    return max(0, sec * 1_000_000_000 + nanosec)


def cdr_stamp_s(data: bytes) -> float:
    """The leading stamp in seconds, with the arithmetic of `stamps.ns_to_s`; MessageError
    ("stamp") for bytes that hold none (a negative ``sec`` reads as 0: too old anyway)."""
    try:
        return ns_to_s(cdr_leading_stamp_ns(data))
    except ValueError as exc:
        raise MessageError("stamp", f"no stamp in the message: {exc}") from None


# --- whole messages --------------------------------------------------------------------------

def _order(data: bytes) -> str:
    order = _CDR_ENCAPSULATIONS.get(bytes(data[0:2]))
    if order is None:
        raise ValueError(f"unsupported CDR encapsulation {bytes(data[0:2]).hex()}")
    return order


def _align(offset: int, size: int) -> int:
    """``offset`` (from the buffer's start) moved up to a multiple of ``size`` from the end of
    the 4-byte encapsulation header, where CDR alignment counts from."""
    return 4 + -(-(offset - 4) // size) * size


def _u32(data: bytes, offset: int, order: str) -> tuple[int, int]:
    offset = _align(offset, 4)
    if offset + 4 > len(data):
        raise ValueError(f"the message ends at byte {len(data)}, inside a length field")
    return struct.unpack_from(order + "I", data, offset)[0], offset + 4


def _string(data: bytes, offset: int, order: str) -> tuple[str, int]:
    n, offset = _u32(data, offset, order)
    end = offset + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError(f"a string of {n} bytes at byte {offset} does not fit the message or "
                         "lacks its terminating NUL")
    return bytes(data[offset:end - 1]).decode(), end


_STRUCTS: dict[str, struct.Struct] = {}  # "<12d" -> its Struct (a few lengths and orders)


def _doubles(data: bytes, offset: int, order: str, n: int | None = None) -> tuple[tuple, int]:
    """A float64 sequence (``n`` None: its uint32 length first) or fixed array of ``n``, as a
    tuple of floats (struct reads a short array faster than numpy's per-call overhead)."""
    if n is None:
        n, offset = _u32(data, offset, order)
        if n == 0:  # an empty sequence has no alignment padding
            return (), offset
    offset = _align(offset, 8)
    end = offset + 8 * n
    if end > len(data):
        raise ValueError(f"{n} float64 values at byte {offset} do not fit the message of "
                         f"{len(data)} bytes")
    fmt = f"{order}{n}d"
    st = _STRUCTS.get(fmt)
    if st is None:
        st = struct.Struct(fmt)
        if len(_STRUCTS) < 64:  # lengths come from the wire: remember a few
            _STRUCTS[fmt] = st
    return st.unpack_from(data, offset), end


def _header(data: bytes) -> tuple[str, int, int, int]:
    """(byte order, sec, nanosec, offset after frame_id) of a message that starts with a
    std_msgs/Header."""
    order = _order(data)
    if len(data) < 16:
        raise ValueError(f"a message of {len(data)} bytes is too short for a header")
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    _, offset = _string(data, 12, order)
    return order, sec, nanosec, offset


class NameBlock:
    """The CDR bytes of a ``sequence<string>`` of fixed names, to recognise it in a message
    with one masked integer comparison instead of reading every string: a node's inputs
    carry the canonical names (the padding between the strings is whatever the writer's
    buffer held, hence the mask). Little-endian messages only; others are read in full."""

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        value, mask = bytearray(struct.pack("<I", len(self.names))), bytearray(b"\xff" * 4)
        for name in self.names:
            b = name.encode() + b"\0"
            value += struct.pack("<I", len(b)) + b
            mask += b"\xff" * (4 + len(b))
            pad = -len(value) % 4  # the block starts 4-aligned, so its padding is fixed
            value += bytes(pad)
            mask += bytes(pad)
        self.size = len(value)
        self._value = int.from_bytes(value, "little")
        self._mask = int.from_bytes(mask, "little")

    def at(self, data: bytes, offset: int) -> bool:
        chunk = data[offset:offset + self.size]
        return len(chunk) == self.size and \
            int.from_bytes(chunk, "little") & self._mask == self._value


@dataclass(frozen=True)
class JointStateView:
    """A sensor_msgs/JointState read from CDR: the stamp as sent (not validated), ``names``
    (None: exactly the `NameBlock`'s), and its three arrays as tuples of floats."""

    sec: int
    nanosec: int
    names: tuple[str, ...] | None
    position: tuple
    velocity: tuple
    effort: tuple


def read_joint_state(data: bytes, expected: NameBlock | None = None) -> JointStateView:
    """A JointState's fields from its CDR bytes; ValueError for bytes that are not one."""
    order, sec, nanosec, offset = _header(data)
    if expected is not None and order == "<" and expected.at(data, _align(offset, 4)):
        names, offset = None, _align(offset, 4) + expected.size
    else:
        count, offset = _u32(data, offset, order)
        if count > (len(data) - offset) // 5:  # a string takes at least 5 bytes
            raise ValueError(f"{count} names cannot fit in a message of {len(data)} bytes")
        names = []
        for _ in range(count):
            name, offset = _string(data, offset, order)
            names.append(name)
        names = tuple(names)
    position, offset = _doubles(data, offset, order)
    velocity, offset = _doubles(data, offset, order)
    effort, _ = _doubles(data, offset, order)
    return JointStateView(sec, nanosec, names, position, velocity, effort)


def read_header_doubles(data: bytes, n: int) -> tuple[int, int, tuple]:
    """(sec, nanosec, the ``n`` float64 after the header) of a type whose body is a Header
    and a fixed block of float64: sensor_msgs/Imu (37: orientation x y z w, its covariance,
    angular velocity, its covariance, linear acceleration, its covariance),
    geometry_msgs/PoseWithCovarianceStamped (43: position, orientation x y z w,
    covariance). ValueError for bytes that are not one."""
    order, sec, nanosec, offset = _header(data)
    values, _ = _doubles(data, offset, order, n)
    return sec, nanosec, values


# --- writing ---------------------------------------------------------------------------------

_LE_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0


def _pad(buf: bytearray, size: int) -> None:
    """Zero padding up to the next multiple of ``size`` from the end of the encapsulation."""
    buf += bytes(-(len(buf) - 4) % size)


def joint_state_prefix(names: Sequence[str], frame_id: str) -> bytes:
    """The CDR of a sensor_msgs/JointState up to its arrays, the stamp zero: encapsulation,
    header (stamp, frame_id), the names (fixed for a publisher: built once)."""
    buf = bytearray(_LE_HEADER) + struct.pack("<iI", 0, 0)
    for text in (frame_id,):
        b = text.encode() + b"\0"
        buf += struct.pack("<I", len(b)) + b
    _pad(buf, 4)
    buf += struct.pack("<I", len(names))
    for name in names:
        _pad(buf, 4)
        b = name.encode() + b"\0"
        buf += struct.pack("<I", len(b)) + b
    return bytes(buf)


def joint_state_bytes(prefix: bytes, sec: int, nanosec: int, fields) -> bytes:
    """A JointState's CDR from `joint_state_prefix` and its three arrays (float64 numpy
    arrays, None: empty)."""
    buf = bytearray(prefix)
    struct.pack_into("<iI", buf, 4, sec, nanosec)
    for a in fields:
        _pad(buf, 4)
        if a is None:
            buf += b"\0\0\0\0"
            continue
        buf += struct.pack("<I", len(a))
        _pad(buf, 8)
        buf += a.astype("<f8", copy=False).tobytes()
    return bytes(buf)
