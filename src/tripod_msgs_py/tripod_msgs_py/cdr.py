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
the same rules as the decoded messages (``*_from_msg``). The loop's own messages (little-endian,
the canonical names in order) are read in a few operations (issue 24: `read_joint_state_fields`
and the fast paths of `_header` and `read_header_doubles`); any other takes the general
reader, which gives the same result or says why the bytes are no message.

The writers (`JointStateWriter`, `HeaderDoublesWriter`, `clock_bytes`) lay out the messages
the nodes publish as bytes (issues 10 and 24).
"""
from __future__ import annotations

import itertools
import struct
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tripod_common.errors import MessageError
from tripod_common.stamps import NS_PER_S, ns_to_s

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
    if not in_sequence and type(data) is bytes and data[0:2] == _LE and len(data) >= 12:
        sec, nanosec = _STAMP.unpack_from(data, 4)  # (the common case, in a few operations)
        return max(0, sec * NS_PER_S + nanosec)
    offset = 8 if in_sequence else 4
    if len(data) < offset + 8:
        raise ValueError(f"CDR buffer of {len(data)} bytes is too short for a stamp")
    order = _CDR_ENCAPSULATIONS.get(bytes(data[0:2]))
    if order is None:
        raise ValueError(f"unsupported CDR encapsulation {bytes(data[0:2]).hex()}")
    if in_sequence and struct.unpack_from(order + "I", data, 4)[0] == 0:
        raise ValueError("an empty sequence has no stamp")
    sec, nanosec = struct.unpack_from(order + "iI", data, offset)
    return max(0, sec * NS_PER_S + nanosec)


def cdr_stamp_s(data: bytes) -> float:
    """The leading stamp in seconds, with the arithmetic of `stamps.ns_to_s`; MessageError
    ("stamp") for bytes that hold none (a negative ``sec`` reads as 0: too old anyway)."""
    if type(data) is bytes and data[0:2] == _LE and len(data) >= 12:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        if sec >= 0 and 0 <= nanosec < NS_PER_S:
            return sec + 1e-9 * nanosec  # (ns_to_s's arithmetic, as below)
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


_LE = b"\x00\x01"  # CDR_LE: what rmw and our writers produce
_LE_STAMP_AND_LENGTH = struct.Struct("<iII")  # stamp sec, nanosec, frame_id length
_LE_U32 = struct.Struct("<I")


def _header(data: bytes) -> tuple[str, int, int, int]:
    """(byte order, sec, nanosec, offset after frame_id) of a message that starts with a
    std_msgs/Header."""
    if type(data) is bytes and data[0:2] == _LE and len(data) >= 16:
        # the common case in a few operations; anything unusual takes the general path below,
        # which gives the same result or raises
        sec, nanosec, n = _LE_STAMP_AND_LENGTH.unpack_from(data, 4)
        end = 16 + n
        if n and end <= len(data) and data[end - 1] == 0:
            try:
                data[16:end - 1].decode()
            except UnicodeDecodeError:
                pass
            else:
                return "<", sec, nanosec, end
    return _header_general(data)


def _header_general(data: bytes) -> tuple[str, int, int, int]:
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
        self._zero_padded = bytes(value)  # as our writers pad: one comparison of bytes
        self._value = int.from_bytes(value, "little")
        self._mask = int.from_bytes(mask, "little")

    def at(self, data: bytes, offset: int) -> bool:
        chunk = data[offset:offset + self.size]
        return chunk == self._zero_padded or len(chunk) == self.size and \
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
    fast = read_joint_state_fields(data, expected) if expected is not None else None
    if fast is not None:
        return JointStateView(fast[0], fast[1], None, *fast[2:])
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
    if order == "<":
        offset = 4 + ((offset + 3) & ~7)  # 8-aligned from the encapsulation's end
        st = _LE_DOUBLES.get(n)
        if st is not None and offset + st.size <= len(data):
            return sec, nanosec, st.unpack_from(data, offset)
    values, _ = _doubles(data, offset, order, n)
    return sec, nanosec, values


# the loop's fixed blocks and arrays: sensor_msgs/Imu (37), PoseWithCovarianceStamped (43), the
# JointStates of the 12 actuated joints and of the 18 coordinates
_LE_DOUBLES = {n: struct.Struct(f"<{n}d") for n in (12, 18, 37, 43)}


def read_joint_state_fields(data: bytes, expected: NameBlock
                            ) -> tuple[int, int, tuple, tuple, tuple] | None:
    """(sec, nanosec, position, velocity, effort) of a little-endian JointState that carries
    exactly the names of ``expected`` in that order, each array empty or of len(names) values
    (the loop's own messages), read in a few operations; None for any other (valid or not:
    `read_joint_state` reads it in full, or says why it is not a JointState)."""
    if type(data) is not bytes or data[0:2] != _LE:
        return None
    size = len(data)
    if size < 16:
        return None
    sec, nanosec, n = _LE_STAMP_AND_LENGTH.unpack_from(data, 4)
    offset = 16 + n
    if not n or offset > size or data[offset - 1] != 0:
        return None
    if n > 1:
        try:
            data[16:offset - 1].decode()  # (the general reader's check of the frame_id)
        except UnicodeDecodeError:
            return None
    offset = 4 + ((offset - 1) & ~3)  # 4-aligned from the encapsulation's end
    if not expected.at(data, offset):
        return None
    offset += expected.size
    count = len(expected.names)
    st = _LE_DOUBLES.get(count) or struct.Struct(f"<{count}d")
    nbytes = st.size
    out = [sec, nanosec]
    for _ in range(3):
        offset = 4 + ((offset - 1) & ~3)
        if offset + 4 > size:
            return None
        k = _LE_U32.unpack_from(data, offset)[0]
        if k == 0:
            out.append(())
            offset += 4
        elif k == count:
            offset = 4 + ((offset + 7) & ~7)  # (the values 8-aligned after the length)
            if offset + nbytes > size:
                return None
            out.append(st.unpack_from(data, offset))
            offset += nbytes
        else:
            return None
    return tuple(out)


# --- writing ---------------------------------------------------------------------------------
# Our writers lay messages out as rmw does (CDR_LE, XCDR1), with zero padding where rmw leaves
# whatever its buffer held: rclpy's deserialization, rosbags and the readers above read them as
# the message rclpy would have serialized. ``Publisher.publish`` sends bytes as they are
# (issue 10: building a message object and rclpy's serialization of it cost tens of us).

_LE_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0
_STAMP = struct.Struct("<iI")


def _pad(buf: bytearray, size: int) -> None:
    """Zero padding up to the next multiple of ``size`` from the end of the encapsulation."""
    buf += bytes(-(len(buf) - 4) % size)


def _cdr_string(text: str) -> bytes:
    b = text.encode() + b"\0"
    return struct.pack("<I", len(b)) + b


def clock_bytes(sec: int, nanosec: int) -> bytes:
    """The CDR of a rosgraph_msgs/Clock (a builtin_interfaces/Time: int32 sec, uint32 nanosec)."""
    return _LE_HEADER + _STAMP.pack(sec, nanosec)


class HeaderDoublesWriter:
    """The CDR of a type whose body is a std_msgs/Header and a fixed block of ``n`` float64 (the
    layout `read_header_doubles` reads: sensor_msgs/Imu, PoseWithCovarianceStamped), or a
    header, a ``child_frame_id`` string and the block (nav_msgs/Odometry).

    A template holds the message: `set` writes the block's constant values once (a sensor's
    covariances), and `pack` writes each message's stamp and its ``variable`` runs of values
    (``(index, count)`` into the block) and returns a copy. One writer per publisher: it is
    not shared between threads.
    """

    def __init__(self, frame_id: str, n: int, variable: Sequence[tuple[int, int]], *,
                 child_frame_id: str | None = None):
        buf = bytearray(_LE_HEADER) + _STAMP.pack(0, 0) + _cdr_string(frame_id)
        if child_frame_id is not None:  # a string after the header (nav_msgs/Odometry)
            _pad(buf, 4)
            buf += _cdr_string(child_frame_id)
        _pad(buf, 8)
        self.offset = len(buf)  # of the block
        self.n = n
        buf += bytes(8 * n)
        self._buf = buf
        for index, count in variable:
            if not (0 <= index and index + count <= n):
                raise ValueError(f"variable run ({index}, {count}) outside the block of {n}")
        self._runs = tuple((self.offset + 8 * index, struct.Struct(f"<{count}d"))
                           for index, count in variable)

    def set(self, index: int, values: Sequence[float]) -> None:
        """The constant values from ``index`` of the block on."""
        if not (0 <= index and index + len(values) <= self.n):
            raise ValueError(f"{len(values)} values at {index} do not fit the block of {self.n}")
        struct.pack_into(f"<{len(values)}d", self._buf, self.offset + 8 * index, *values)

    def pack(self, sec: int, nanosec: int, *runs: Sequence[float]) -> bytes:
        """The message's bytes with this stamp and the values of each variable run (floats)."""
        buf = self._buf
        _STAMP.pack_into(buf, 4, sec, nanosec)
        for (offset, st), values in zip(self._runs, runs):
            st.pack_into(buf, offset, *values)
        return bytes(buf)


def joint_state_prefix(names: Sequence[str], frame_id: str) -> bytes:
    """The CDR of a sensor_msgs/JointState up to its arrays, the stamp zero: encapsulation,
    header (stamp, frame_id), the names (fixed for a publisher: built once)."""
    buf = bytearray(_LE_HEADER) + _STAMP.pack(0, 0) + _cdr_string(frame_id)
    _pad(buf, 4)
    buf += struct.pack("<I", len(names))
    for name in names:
        _pad(buf, 4)
        buf += _cdr_string(name)
    return bytes(buf)


class JointStateWriter:
    """The CDR of sensor_msgs/JointStates over fixed ``names``: for each combination of
    present arrays (position, velocity, effort; each len(names) values or empty) a template,
    made once, and one Struct that writes the three arrays (their lengths, padding and
    values) into it. One writer per publisher: it is not shared between threads."""

    def __init__(self, names: Sequence[str], frame_id: str = ""):
        self.count = len(names)
        self._prefix = joint_state_prefix(names, frame_id)
        self._layouts: dict[tuple[bool, bool, bool], tuple[bytearray, int, struct.Struct]] = {}

    def _layout(self, present: tuple[bool, bool, bool]):
        buf = bytearray(self._prefix)
        _pad(buf, 4)
        start, fmt = len(buf), "<"
        for here in present:
            _pad(buf, 4)
            buf += bytes(4)
            fmt += "I"
            if here:
                pad = -(len(buf) - 4) % 8
                buf += bytes(pad + 8 * self.count)
                fmt += f"{pad}x{self.count}d"
        layout = (buf, start, struct.Struct(fmt))  # (its size: len(buf) - start)
        self._layouts[present] = layout
        return layout

    def pack(self, sec: int, nanosec: int, fields) -> bytes:
        """A JointState's bytes from its three arrays (position, velocity, effort): each a
        sequence of len(names) floats, or None (empty)."""
        present = (fields[0] is not None, fields[1] is not None, fields[2] is not None)
        buf, start, st = self._layouts.get(present) or self._layout(present)
        _STAMP.pack_into(buf, 4, sec, nanosec)
        values = []
        for a in fields:
            if a is None:
                values.append(0)
            else:
                if len(a) != self.count:
                    raise ValueError(f"expected {self.count} values, got {len(a)}")
                values.append(self.count)
                values += a
        st.pack_into(buf, start, *values)
        return bytes(buf)


class FixedLayoutWriter:
    """The CDR of one message object whose layout never changes (the same strings and sequence
    lengths in every message: a MarkerArray of a fixed robot), rewriting only its stamps and a
    fixed list of its float64 fields. rclpy serializes the message once, with a sentinel in
    each of those fields, to find where CDR puts them; `pack` writes a message's values there
    with two numpy assignments (issue 24: rclpy's serializing of the robot's 32 markers cost
    0.6 ms, which made a period late 30 times a second while recording). The sentinels are
    new to the process at every writer: rclpy leaves padding bytes as its buffer held them,
    which may be an earlier writer's serialization (sentinels reused made 34 stamps of 25).

    ``doubles``: (object, attribute) of each float64 field, in the order `pack` takes their
    values; ``stamps``: the builtin_interfaces/Time objects every message stamps alike.
    """

    _made = itertools.count()  # writers made in this process: their sentinels differ

    def __init__(self, msg, doubles: Sequence[tuple[object, str]], stamps: Sequence[object]):
        from rclpy.serialization import serialize_message  # (the one use: finding the layout)

        if len(doubles) >= _FIELDS_MAX or len(stamps) >= _FIELDS_MAX:
            raise ValueError(f"at most {_FIELDS_MAX - 1} fields and stamps, got "
                             f"{len(doubles)} and {len(stamps)}")
        first = (next(self._made) * _FIELDS_MAX) % _STAMP_SENTINELS
        saved = [getattr(o, a) for o, a in doubles], [(t.sec, t.nanosec) for t in stamps]
        sentinels = [float(2.0 ** -1000 * (1 + first + k)) for k in range(len(doubles))]
        stamp_sentinels = [_STAMP_SENTINEL_BASE + first + k for k in range(len(stamps))]
        try:
            for (o, a), v in zip(doubles, sentinels):
                setattr(o, a, v)
            for t, sec in zip(stamps, stamp_sentinels):
                t.sec, t.nanosec = sec, 0
            self._buf = bytearray(serialize_message(msg))
        finally:
            for (o, a), v in zip(doubles, saved[0]):
                setattr(o, a, v)
            for t, (sec, nanosec) in zip(stamps, saved[1]):
                t.sec, t.nanosec = sec, nanosec
        if self._buf[:4] != _LE_HEADER:
            raise ValueError(f"expected little-endian CDR, got encapsulation {self._buf[:4]!r}")
        words = (len(self._buf) - 4) // 8
        self._f64 = np.frombuffer(self._buf, dtype="<f8", count=words, offset=4)
        self._u32 = np.frombuffer(self._buf, dtype="<u4", count=2 * words, offset=4)
        self.double_index = _positions(self._f64, sentinels, "float64 field")
        self.stamp_index = _positions(self._u32, stamp_sentinels, "stamp")
        self._f64[self.double_index] = saved[0]  # the message as it was, until `pack`
        self._u32[self.stamp_index] = [sec for sec, _ in saved[1]]
        self._u32[self.stamp_index + 1] = [ns for _, ns in saved[1]]

    def pack(self, sec: int, nanosec: int, values) -> bytes:
        """The message's bytes with every stamp (sec, nanosec) and these values [n] of the
        float64 fields (checked by the caller: nothing here refuses a NaN)."""
        self._u32[self.stamp_index] = sec
        self._u32[self.stamp_index + 1] = nanosec
        self._f64[self.double_index] = values
        return bytes(self._buf)


def _positions(words, sentinels, what: str) -> np.ndarray:
    """[k] the word index of sentinel k (ascending); ValueError unless each is found once."""
    sentinels = np.asarray(sentinels, dtype=words.dtype)
    hits = np.flatnonzero(np.isin(words, sentinels))
    hits = hits[np.argsort(words[hits], kind="stable")]
    if len(hits) != len(sentinels) or not np.array_equal(words[hits], sentinels):
        raise ValueError(f"every {what} must be found once in the serialized message "
                         f"({len(sentinels)} asked, {len(hits)} found)")
    return hits


_FIELDS_MAX = 1 << 12  # fields (and stamps) of one writer: each writer's sentinels a block
_STAMP_SENTINEL_BASE = 0x40000000  # a stamp's seconds while the layout is found: base + ...
_STAMP_SENTINELS = 1 << 29  # ... below 2**29 (a valid int32 second); blocks wrap after 2**17


