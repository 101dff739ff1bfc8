"""Pure conversions between numpy vectors and the contract's messages (DESIGN.md sections 6, 8).

Time crosses the boundary as float seconds (``t_s``); where a stamp must be echoed exactly (a
command answering an estimate, DESIGN.md section 5) pass the incoming
``builtin_interfaces/Time`` itself: every ``stamp`` argument takes either.

Quaternions are **wxyz** (scalar first, MuJoCo's ``xquat`` order) on the numpy side; the
messages carry x, y, z, w fields. Covariances are (3, 3) or (6, 6) arrays, row-major in the
message.

``*_from_msg`` validate and raise `MessageError` (reason codes in `errors.REASONS`: NaN/Inf
and, except in covariances, values beyond `MAX_ABS_INPUT` are refused); names in
any order are permuted to the canonical order, every returned array is a fresh float64 copy.
``*_to_msg`` refuse NaN/Inf (reason ``nonfinite``), so a node can never publish one.

The control loop's messages travel as CDR bytes (issues 10, 11, 24): the publishers write them
with ``JointStateOut.cdr``, ``ImuOut.cdr``, ``PoseOut.cdr`` and `clock_to_cdr` (the checks and
values of ``fill`` / ``*_to_msg``), the subscribers read them with ``*_from_cdr`` (the checks
and values of ``*_from_msg``), or straight into the measurement vectors the estimator takes
(`imu_measurement_from_cdr`, `pose_measurement_from_cdr`, `encoder_measurement_from_cdr`).
"""
from __future__ import annotations

import array
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, TimeReference

from tripod_common.errors import MessageError
from tripod_common.stamps import NS_PER_S, ns_to_s
from tripod_msgs_py import cdr
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES, canonical_permutation

QUAT_NORM_TOL = 1e-3  # |‖q‖ − 1| accepted on input; float32 IMUs round to ~1e-7, so ample
# |value| accepted in an incoming state, command or sensor field: nothing of this robot comes
# near a million m, rad, rad/s, m/s^2 or N m, and a value like 1e300 is finite but overflows
# the filter's arithmetic (issue 11: a flood with plausible stamps). Covariances are not bound.
MAX_ABS_INPUT = 1e6
WORLD_FRAME = "world"
BASE_FRAME = "base_link"
IMU_FRAME = "imu_link"
_JOINT_FIELDS = ("position", "velocity", "effort")

# Diagnostic levels (diagnostic_msgs/DiagnosticStatus), as ints so callers need no msg import.
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3

StampLike = float | int | Time


# --- time ---------------------------------------------------------------------------------

def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a stamp; `MessageError` ("stamp") if malformed or negative."""
    return _stamp_ns(stamp.sec, stamp.nanosec)


def _stamp_ns(sec: int, nanosec: int) -> int:
    sec, nanosec = int(sec), int(nanosec)
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        raise MessageError("stamp", f"stamp sec={sec} nanosec={nanosec}: need sec >= 0 and "
                           f"0 <= nanosec < 1e9", field="header.stamp")
    return sec * NS_PER_S + nanosec


def ns_to_stamp(ns: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds >= 0 (exact)."""
    ns = int(ns)
    if ns < 0:
        raise MessageError("stamp", f"time must be >= 0 ns, got {ns}", field="header.stamp")
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def stamp_to_s(stamp: Time) -> float:
    """Float seconds of a stamp (validated as in `stamp_to_ns`; `stamps.ns_to_s` arithmetic)."""
    return ns_to_s(stamp_to_ns(stamp))


def s_to_stamp(t_s: float) -> Time:
    """Stamp of ``t_s`` seconds, rounded to the nearest nanosecond; t_s finite and >= 0."""
    sec, nanosec = _s_to_sec_nanosec(t_s)
    return Time(sec=sec, nanosec=nanosec)


def _s_to_sec_nanosec(t_s: float) -> tuple[int, int]:
    t_s = float(t_s)
    if not math.isfinite(t_s) or t_s < 0.0:
        raise MessageError("stamp", f"time must be finite and >= 0 s, got {t_s}",
                           field="header.stamp")
    sec = math.floor(t_s)
    nanosec = round((t_s - sec) * NS_PER_S)
    if nanosec >= NS_PER_S:
        sec, nanosec = sec + 1, nanosec - NS_PER_S
    return int(sec), int(nanosec)


def _stamp(stamp: StampLike) -> Time:
    if isinstance(stamp, Time):
        return Time(sec=stamp.sec, nanosec=stamp.nanosec)
    return s_to_stamp(stamp)


def _sec_nanosec(stamp: StampLike) -> tuple[int, int]:
    """(sec, nanosec) of what `_stamp` makes a stamp of, for the writers of bytes."""
    if isinstance(stamp, Time):
        return stamp.sec, stamp.nanosec
    sec, nanosec = _s_to_sec_nanosec(stamp)
    if sec >= _INT32_END:  # (a Time message takes it, and its serialization wraps it round)
        raise MessageError("stamp", f"time {float(stamp)} s is beyond a stamp's int32 seconds",
                           field="header.stamp")
    return sec, nanosec


_INT32_END = 2 ** 31


def check_stamp(t_s: float, now_s: float, *, max_age_s: float, max_future_s: float) -> float:
    """Age ``now_s − t_s`` of a stamp, if ``−max_future_s <= age <= max_age_s``.

    Raises `MessageError` ("stamp") for a stamp older than ``max_age_s`` or more than
    ``max_future_s`` ahead of the reference time ``now_s`` (both thresholds >= 0, seconds).
    """
    if not (max_age_s >= 0.0 and max_future_s >= 0.0):
        raise ValueError(f"max_age_s and max_future_s must be >= 0, got {max_age_s}, "
                         f"{max_future_s}")
    age_s = float(now_s) - float(t_s)
    if not math.isfinite(age_s):
        raise MessageError("stamp", f"stamp {t_s} or reference {now_s} is not finite")
    if age_s > max_age_s:
        raise MessageError("stamp", f"stamp {t_s:.9f} s is {age_s:.6f} s older than "
                           f"{now_s:.9f} s (limit {max_age_s} s)", field="header.stamp")
    if -age_s > max_future_s:
        raise MessageError("stamp", f"stamp {t_s:.9f} s is {-age_s:.6f} s ahead of "
                           f"{now_s:.9f} s (limit {max_future_s} s)", field="header.stamp")
    return age_s


# --- array helpers --------------------------------------------------------------------------

def _out_array(field: str, a, shape: tuple[int, ...]) -> np.ndarray:
    """Outgoing float64 array of ``shape``; MessageError on wrong shape or NaN/Inf."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != shape:
        raise MessageError("length", f"{field}: expected shape {shape}, got {a.shape}",
                           field=field)
    if not np.all(np.isfinite(a)):
        raise MessageError("nonfinite", f"{field}: refusing to publish NaN/Inf at indices "
                           f"{np.flatnonzero(~np.isfinite(a.ravel())).tolist()}", field=field)
    return a


def _in_array(field: str, values, n: int | None = None, *,
              max_abs: float = MAX_ABS_INPUT) -> np.ndarray:
    """Incoming field (a sequence of floats) as a fresh float64 array; MessageError on wrong
    length, NaN/Inf or a value beyond ``max_abs``. The checks run on the Python floats:
    for a dozen values that is several times cheaper than numpy's per-call overhead."""
    if n is not None and len(values) != n:
        raise MessageError("length", f"{field}: expected {n} values, got {len(values)}",
                           field=field)
    if not all(map(math.isfinite, values)):
        bad = [i for i, v in enumerate(values) if not math.isfinite(v)]
        raise MessageError("nonfinite", f"{field}: NaN/Inf at indices {bad}", field=field)
    if max_abs < math.inf and len(values) and \
            not -max_abs <= min(values) <= max(values) <= max_abs:
        bad = [i for i, v in enumerate(values) if abs(v) > max_abs]
        raise MessageError("range", f"{field}: |value| > {max_abs:g} at indices {bad}",
                           field=field)
    return np.array(values, dtype=np.float64)


# The loop's own messages are checked in a few operations on Python floats (issue 24: every
# message of the control loop costs microseconds); whatever those checks cannot pass at once
# goes through the careful helpers above, which accept it or raise their error. So the fast
# checks only ever accept what the careful ones accept, and return the same values.
_F64 = np.dtype(np.float64)
# |‖q‖ − 1| is taken without the careful check only this far inside QUAT_NORM_TOL: the norm
# summed in another order differs by a few units of 1e-16, so the decision is the same
_NORM_MARGIN = 1e-12


def _out_floats(field: str, a, n: int) -> list[float]:
    """`_out_array` (shape (n,), no NaN/Inf) as Python floats."""
    if type(a) is np.ndarray and a.dtype == _F64 and a.shape == (n,):
        values = a.tolist()
        if math.isfinite(sum(values)):  # a NaN or Inf makes the sum so (so may a huge value)
            return values
    return _out_array(field, a, (n,)).tolist()


def _out_quat_floats(field: str, quat_wxyz) -> list[float]:
    """`_out_quat` as Python floats (w, x, y, z)."""
    q = _out_floats(field, quat_wxyz, 4)
    w, x, y, z = q
    if abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) <= QUAT_NORM_TOL - _NORM_MARGIN:
        return q
    return _out_quat(field, quat_wxyz).tolist()


def _in_values_pass(values, max_abs: float = MAX_ABS_INPUT) -> bool:
    """Whether every value is finite and within ``max_abs`` (`_in_array`'s checks pass)."""
    return math.isfinite(sum(values)) and -max_abs <= min(values) and max(values) <= max_abs


def _in_quat_passes(w: float, x: float, y: float, z: float) -> bool:
    """Whether `_in_quat` takes these finite values (clearly inside its norm tolerance)."""
    return abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) <= \
        QUAT_NORM_TOL - _NORM_MARGIN


def _to_doubles(a: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(a.tobytes())
    return out


def _check_frame(field: str, frame_id: str) -> str:
    if not isinstance(frame_id, str):
        raise MessageError("value", f"{field} must be a str, got {type(frame_id).__name__}",
                           field=field)
    return frame_id


# --- JointState ------------------------------------------------------------------------------

@dataclass(frozen=True)
class JointArrays:
    """A JointState in canonical order: t_s, and position/velocity/effort [n] or None if absent."""

    t_s: float
    position: np.ndarray | None
    velocity: np.ndarray | None
    effort: np.ndarray | None


def joint_state_to_msg(stamp: StampLike, names: Sequence[str], *, position=None, velocity=None,
                       effort=None, frame_id: str = "") -> JointState:
    """JointState with ``names`` and the given fields, each [len(names)] (None -> empty)."""
    n = len(names)
    msg = JointState()
    msg.header.stamp = _stamp(stamp)
    msg.header.frame_id = _check_frame("frame_id", frame_id)
    msg.name = list(names)
    for field, values in zip(_JOINT_FIELDS, (position, velocity, effort)):
        if values is not None:
            setattr(msg, field, _to_doubles(_out_array(field, values, (n,))))
    return msg


class JointStateOut:
    """A preallocated outgoing JointState over fixed ``names`` (issue 10: a node fills the
    stamp and the arrays of one message per publisher each period instead of building a new
    message with its name list; rclpy serializes on publish, so reuse is safe)."""

    def __init__(self, names: Sequence[str], frame_id: str = ""):
        self.names = tuple(names)
        self.msg = JointState()
        self.msg.header.frame_id = _check_frame("frame_id", frame_id)
        self.msg.name = list(self.names)
        self._writer: cdr.JointStateWriter | None = None  # (`cdr`), made on first use

    def fill(self, stamp: StampLike, *, position=None, velocity=None, effort=None) -> JointState:
        """The message with these fields (each [len(names)], None -> empty); refuses NaN."""
        n = len(self.names)
        msg = self.msg
        if isinstance(stamp, Time):
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp.sec, stamp.nanosec
        else:
            msg.header.stamp = s_to_stamp(stamp)
        for field, values in zip(_JOINT_FIELDS, (position, velocity, effort)):
            setattr(msg, field, _to_doubles(_out_array(field, values, (n,)))
                    if values is not None else _EMPTY_DOUBLES)
        return msg


    def cdr(self, stamp: StampLike, *, position=None, velocity=None, effort=None) -> bytes:
        """`fill` as the message's CDR bytes (little-endian XCDR1, what rmw writes), for
        ``Publisher.publish``, which sends bytes as they are (issue 10: building the message
        and rclpy's serialization of it cost about 40 us, these bytes a few). The same checks
        and values: `tripod_msgs_py.cdr.read_joint_state` and rclpy's deserialization read
        them back as `fill`'s message."""
        sec, nanosec = _sec_nanosec(stamp)
        n = len(self.names)
        if self._writer is None:
            self._writer = cdr.JointStateWriter(self.names, self.msg.header.frame_id)
        return self._writer.pack(sec, nanosec, (
            None if position is None else _out_floats("position", position, n),
            None if velocity is None else _out_floats("velocity", velocity, n),
            None if effort is None else _out_floats("effort", effort, n)))


_EMPTY_DOUBLES = array.array("d")
_PERMUTATIONS: dict[tuple, np.ndarray | None] = {}  # (canonical, msg names) -> p, None: identity
_PERMUTATIONS_MAX = 64  # distinct name orders remembered (a flood of random orders is not)


def _permutation(names, canonical: tuple[str, ...]) -> np.ndarray | None:
    """canonical_permutation of a message's names, cached; None for the canonical order."""
    key = (canonical, tuple(names))
    if key in _PERMUTATIONS:
        return _PERMUTATIONS[key]
    p = canonical_permutation(key[1], canonical)  # raises for bad names: never cached
    p = None if np.array_equal(p, np.arange(len(canonical))) else p
    if len(_PERMUTATIONS) < _PERMUTATIONS_MAX:
        _PERMUTATIONS[key] = p
    return p


def joint_state_from_msg(msg: JointState, names: Sequence[str], *,
                         require: Sequence[str] = ("position",)) -> JointArrays:
    """Validate a JointState against the canonical ``names`` and permute it to their order.

    Fields in ``require`` must have len(names) values; the others may be empty (-> None).
    Reasons: duplicate/unknown/missing_name, length, nonfinite, range, stamp.
    """
    _check_require(require)
    t_s = stamp_to_s(msg.header.stamp)
    return _joint_arrays(t_s, msg.name, (msg.position, msg.velocity, msg.effort), tuple(names),
                         require)


def joint_state_from_cdr(data: bytes, names: Sequence[str], *,
                         require: Sequence[str] = ("position",)) -> JointArrays:
    """`joint_state_from_msg` of a JointState's CDR bytes, read without deserializing them
    (issue 11); bytes that are no JointState: reason ``value``."""
    t_s, position, velocity, effort = _joint_reader(names, require).values(data)
    return JointArrays(t_s, np.array(position) if position else None,
                       np.array(velocity) if velocity else None,
                       np.array(effort) if effort else None)


class _JointStateReader:
    """`joint_state_from_cdr` for fixed canonical names and required fields."""

    def __init__(self, names: Sequence[str], require: Sequence[str]):
        _check_require(require)
        self.names, self.require = tuple(names), tuple(require)
        self.block = _NAME_BLOCKS.get(self.names) or _NAME_BLOCKS.setdefault(
            self.names, cdr.NameBlock(self.names))
        self._required = tuple(f in self.require for f in _JOINT_FIELDS)

    def values(self, data: bytes) -> tuple[float, tuple, tuple, tuple]:
        """(t_s, position, velocity, effort) of a JointState's bytes that
        `joint_state_from_cdr` takes, each a tuple of floats in canonical order (empty:
        absent, and not required); its MessageError otherwise."""
        fast = cdr.read_joint_state_fields(data, self.block)
        if fast is not None:  # the canonical names in order: the values' checks in a few steps
            sec, nanosec, p, v, e = fast
            need_p, need_v, need_e = self._required
            if sec >= 0 and 0 <= nanosec < NS_PER_S and (p or not need_p) and \
                    (v or not need_v) and (e or not need_e):
                present = p + v + e
                if not present or _in_values_pass(present):
                    return sec + 1e-9 * nanosec, p, v, e  # (ns_to_s's arithmetic)
        try:
            view = cdr.read_joint_state(data, self.block)
        except ValueError as exc:
            raise MessageError("value", f"not a JointState: {exc}") from None
        t_s = ns_to_s(_stamp_ns(view.sec, view.nanosec))
        arrays = _joint_arrays(t_s, view.names, (view.position, view.velocity, view.effort),
                               self.names, self.require)
        return (t_s, *(() if a is None else tuple(a.tolist())
                       for a in (arrays.position, arrays.velocity, arrays.effort)))


def _joint_reader(names: Sequence[str], require: Sequence[str]) -> _JointStateReader:
    key = (tuple(names), tuple(require))
    reader = _JOINT_READERS.get(key)
    if reader is None:
        reader = _JointStateReader(*key)  # (raises for a bad require: never cached)
        if len(_JOINT_READERS) < 64:  # the callers' few; a flood of odd calls is not kept
            _JOINT_READERS[key] = reader
    return reader


_NAME_BLOCKS: dict[tuple[str, ...], "cdr.NameBlock"] = {}  # canonical names -> their CDR
_JOINT_READERS: dict[tuple, _JointStateReader] = {}  # (names, require) -> its reader


def _check_require(require: Sequence[str]) -> None:
    for field in require:
        if field not in _JOINT_FIELDS:
            raise ValueError(f"require: unknown JointState field {field!r}; use {_JOINT_FIELDS}")


def _joint_arrays(t_s: float, msg_names, values, canonical: tuple[str, ...],
                  require: Sequence[str]) -> JointArrays:
    """The checks of `joint_state_from_msg` after the stamp; ``msg_names`` None: canonical."""
    n = len(canonical)
    # names first: a clearer reason than a length
    p = None if msg_names is None else _permutation(msg_names, canonical)
    out = {}
    for field, v in zip(_JOINT_FIELDS, values):
        if len(v) == 0 and field not in require:
            out[field] = None
            continue
        a = _in_array(field, v, n)
        out[field] = a if p is None else a[p]
    return JointArrays(t_s=t_s, **out)


def encoders_to_msg(stamp: StampLike, position, velocity, effort) -> JointState:
    """/joint_states: the 12 actuated joints, position, velocity [12] and applied effort [12]."""
    return joint_state_to_msg(stamp, ACTUATED_JOINTS, position=position, velocity=velocity,
                              effort=effort)


def encoders_from_msg(msg: JointState) -> JointArrays:
    """/joint_states -> JointArrays [12], all three fields required."""
    return joint_state_from_msg(msg, ACTUATED_JOINTS, require=_JOINT_FIELDS)


def encoders_from_cdr(data: bytes) -> JointArrays:
    """`encoders_from_msg` of the CDR bytes."""
    t_s, position, velocity, effort = _ENCODERS.values(data)
    return JointArrays(t_s, np.array(position), np.array(velocity), np.array(effort))


def encoder_measurement_from_cdr(data: bytes) -> tuple[float, np.ndarray, np.ndarray]:
    """(t_s, z [24] = [position (12), velocity (12)], effort [12]) of /joint_states' bytes:
    `encoders_from_cdr`'s checks and values, as the estimator takes them (issue 24: a node
    that stacks position and velocity need not)."""
    t_s, position, velocity, effort = _ENCODERS.values(data)
    return t_s, np.array(position + velocity), np.array(effort)


_ENCODERS = _JointStateReader(ACTUATED_JOINTS, _JOINT_FIELDS)


def effort_command_to_msg(stamp: StampLike, effort) -> JointState:
    """/controller/effort_commands: effort [12]; pass the estimate's stamp to echo it exactly."""
    return joint_state_to_msg(stamp, ACTUATED_JOINTS, effort=effort)


def effort_command_from_msg(msg: JointState) -> tuple[float, np.ndarray]:
    """/controller/effort_commands -> (t_s, effort [12])."""
    arrays = joint_state_from_msg(msg, ACTUATED_JOINTS, require=("effort",))
    return arrays.t_s, arrays.effort


def effort_command_from_cdr(data: bytes) -> tuple[float, np.ndarray]:
    """`effort_command_from_msg` of the CDR bytes."""
    t_s, _, _, effort = _COMMAND.values(data)
    return t_s, np.array(effort)


_COMMAND = _JointStateReader(ACTUATED_JOINTS, ("effort",))


def coordinates_to_msg(stamp: StampLike, position=None, velocity=None, effort=None) -> JointState:
    """A JointState over all 18 coordinates (fields [18] or None).

    /ground_truth/state and /estimator/state: position = q, velocity = q̇;
    /controller/reference: q_d, q̇_d; /controller/sliding_surface: s in position;
    /disturbance: the generalized disturbance d in effort.
    """
    return joint_state_to_msg(stamp, COORDINATES, position=position, velocity=velocity,
                              effort=effort)


def coordinates_from_msg(msg: JointState, *,
                         require: Sequence[str] = ("position", "velocity")) -> JointArrays:
    """An 18-coordinate JointState -> JointArrays [18] in COORDINATES order."""
    return joint_state_from_msg(msg, COORDINATES, require=require)


def coordinates_from_cdr(data: bytes, *,
                         require: Sequence[str] = ("position", "velocity")) -> JointArrays:
    """`coordinates_from_msg` of the CDR bytes."""
    return joint_state_from_cdr(data, COORDINATES, require=require)


# --- orientation and covariance helpers -----------------------------------------------------------

def _set_quat(q_msg, quat_wxyz: np.ndarray) -> None:
    q_msg.w, q_msg.x, q_msg.y, q_msg.z = (float(v) for v in quat_wxyz)


def _out_quat(field: str, quat_wxyz) -> np.ndarray:
    q = _out_array(field, quat_wxyz, (4,))
    if abs(np.linalg.norm(q) - 1.0) > QUAT_NORM_TOL:
        raise MessageError("quaternion", f"{field}: norm {np.linalg.norm(q):.6g} is not 1",
                           field=field)
    return q


def _in_quat(field: str, wxyz) -> np.ndarray:
    q = _in_array(field, wxyz)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise MessageError("quaternion", f"{field}: norm {norm:.6g} differs from 1 by more "
                           f"than {QUAT_NORM_TOL}", field=field)
    return q


def _vec3(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _set_vec3(v_msg, a: np.ndarray) -> None:
    v_msg.x, v_msg.y, v_msg.z = (float(x) for x in a)


# --- Imu ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ImuSample:
    """t_s; quat_wxyz [4]; angular_velocity [3] rad/s; linear_acceleration [3] m/s^2;
    the three covariances (3, 3) (element [0, 0] = −1 means "no estimate", sensor_msgs/Imu)."""

    t_s: float
    quat_wxyz: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    orientation_cov: np.ndarray
    angular_velocity_cov: np.ndarray
    linear_acceleration_cov: np.ndarray


def imu_to_msg(stamp: StampLike, quat_wxyz, angular_velocity, linear_acceleration, *,
               orientation_cov, angular_velocity_cov, linear_acceleration_cov,
               frame_id: str = IMU_FRAME) -> Imu:
    """/imu from quat_wxyz [4] (unit), angular_velocity [3], linear_acceleration [3] and
    covariances (3, 3) each."""
    msg = Imu()
    msg.header.stamp = _stamp(stamp)
    msg.header.frame_id = _check_frame("frame_id", frame_id)
    _set_quat(msg.orientation, _out_quat("orientation", quat_wxyz))
    _set_vec3(msg.angular_velocity, _out_array("angular_velocity", angular_velocity, (3,)))
    _set_vec3(msg.linear_acceleration,
              _out_array("linear_acceleration", linear_acceleration, (3,)))
    msg.orientation_covariance = _out_array("orientation_cov", orientation_cov, (3, 3)).ravel()
    msg.angular_velocity_covariance = _out_array(
        "angular_velocity_cov", angular_velocity_cov, (3, 3)).ravel()
    msg.linear_acceleration_covariance = _out_array(
        "linear_acceleration_cov", linear_acceleration_cov, (3, 3)).ravel()
    return msg


class ImuOut:
    """A preallocated outgoing /imu with fixed covariances (3, 3) each (issue 10: a sensor's
    covariances do not change, so they are checked and set once, and each sample fills the
    stamp, orientation and rates: `imu_to_msg` with the same checks on those)."""

    def __init__(self, *, orientation_cov, angular_velocity_cov, linear_acceleration_cov,
                 frame_id: str = IMU_FRAME):
        self.msg = imu_to_msg(0.0, (1.0, 0.0, 0.0, 0.0), np.zeros(3), np.zeros(3),
                              orientation_cov=orientation_cov,
                              angular_velocity_cov=angular_velocity_cov,
                              linear_acceleration_cov=linear_acceleration_cov, frame_id=frame_id)
        self._writer = cdr.HeaderDoublesWriter(frame_id, _IMU_DOUBLES, _IMU_SAMPLE_RUNS)
        for index, cov in ((4, self.msg.orientation_covariance),
                           (16, self.msg.angular_velocity_covariance),
                           (28, self.msg.linear_acceleration_covariance)):
            self._writer.set(index, cov)

    def fill(self, stamp: StampLike, quat_wxyz, angular_velocity, linear_acceleration) -> Imu:
        msg = self.msg
        msg.header.stamp = _stamp(stamp)
        _set_quat(msg.orientation, _out_quat("orientation", quat_wxyz))
        _set_vec3(msg.angular_velocity, _out_array("angular_velocity", angular_velocity, (3,)))
        _set_vec3(msg.linear_acceleration,
                  _out_array("linear_acceleration", linear_acceleration, (3,)))
        return msg

    def cdr(self, stamp: StampLike, quat_wxyz, angular_velocity, linear_acceleration) -> bytes:
        """`fill` as the message's CDR bytes, for ``Publisher.publish`` (issue 24: as
        `JointStateOut.cdr`): the same checks and values, a few microseconds."""
        sec, nanosec = _sec_nanosec(stamp)
        w, x, y, z = _out_quat_floats("orientation", quat_wxyz)
        return self._writer.pack(sec, nanosec, (x, y, z, w),
                                 _out_floats("angular_velocity", angular_velocity, 3),
                                 _out_floats("linear_acceleration", linear_acceleration, 3))


# sensor_msgs/Imu after its header: 37 float64, orientation x y z w (0), its covariance (4),
# angular velocity (13), its covariance (16), linear acceleration (25), its covariance (28)
_IMU_DOUBLES = 37
_IMU_SAMPLE_RUNS = ((0, 4), (13, 3), (25, 3))  # what each sample writes


def imu_from_msg(msg: Imu) -> ImuSample:
    """/imu -> ImuSample; reasons: stamp, nonfinite, range, quaternion."""
    o = msg.orientation
    return _imu_sample(stamp_to_s(msg.header.stamp), (o.w, o.x, o.y, o.z),
                       _vec3(msg.angular_velocity), _vec3(msg.linear_acceleration),
                       msg.orientation_covariance, msg.angular_velocity_covariance,
                       msg.linear_acceleration_covariance)


def imu_from_cdr(data: bytes) -> ImuSample:
    """`imu_from_msg` of the CDR bytes, read without deserializing them (issue 11)."""
    t_s, v = _imu_values_from_cdr(data)
    return ImuSample(t_s=t_s, quat_wxyz=np.array((v[3], v[0], v[1], v[2])),
                     angular_velocity=np.array(v[13:16]),
                     linear_acceleration=np.array(v[25:28]),
                     orientation_cov=np.array(v[4:13]).reshape(3, 3),
                     angular_velocity_cov=np.array(v[16:25]).reshape(3, 3),
                     linear_acceleration_cov=np.array(v[28:37]).reshape(3, 3))


def imu_measurement_from_cdr(data: bytes) -> tuple[float, np.ndarray]:
    """(t_s, z [10] = [quaternion w x y z, angular velocity (3), linear acceleration (3)]) of
    /imu's bytes: `imu_from_cdr`'s checks (the covariances' included) and values, as the
    estimator takes them (tripod_sim.sensors' layout; issue 24)."""
    t_s, v = _imu_values_from_cdr(data)
    return t_s, np.array((v[3], v[0], v[1], v[2], *v[13:16], *v[25:28]))


def _imu_values_from_cdr(data: bytes) -> tuple[float, tuple]:
    """(t_s, the 37 float64 after the header) of an Imu's bytes that pass `_imu_sample`'s
    checks; its MessageError otherwise."""
    try:
        sec, nanosec, v = cdr.read_header_doubles(data, _IMU_DOUBLES)
    except ValueError as exc:
        raise MessageError("value", f"not an Imu: {exc}") from None
    if sec >= 0 and 0 <= nanosec < NS_PER_S and math.isfinite(sum(v)):
        ranged = v[0:4] + v[13:16] + v[25:28]  # (the covariances are not bound)
        if -MAX_ABS_INPUT <= min(ranged) and max(ranged) <= MAX_ABS_INPUT and \
                _in_quat_passes(v[3], v[0], v[1], v[2]):
            return sec + 1e-9 * nanosec, v  # (ns_to_s's arithmetic)
    t_s = ns_to_s(_stamp_ns(sec, nanosec))
    _imu_sample(t_s, (v[3], *v[0:3]), v[13:16], v[25:28], v[4:13], v[16:25], v[28:37])
    return t_s, v


def _imu_sample(t_s, wxyz, angular_velocity, linear_acceleration, orientation_cov,
                angular_velocity_cov, linear_acceleration_cov) -> ImuSample:
    return ImuSample(
        t_s=t_s,
        quat_wxyz=_in_quat("orientation", wxyz),
        angular_velocity=_in_array("angular_velocity", angular_velocity),
        linear_acceleration=_in_array("linear_acceleration", linear_acceleration),
        orientation_cov=_in_array("orientation_covariance", orientation_cov,
                                  9, max_abs=math.inf).reshape(3, 3),
        angular_velocity_cov=_in_array("angular_velocity_covariance", angular_velocity_cov, 9,
                                       max_abs=math.inf).reshape(3, 3),
        linear_acceleration_cov=_in_array("linear_acceleration_covariance",
                                          linear_acceleration_cov, 9,
                                          max_abs=math.inf).reshape(3, 3),
    )


# --- PoseWithCovarianceStamped ------------------------------------------------------------------

@dataclass(frozen=True)
class PoseSample:
    """t_s; position [3] m; quat_wxyz [4]; cov (6, 6) over (x, y, z, rot x, rot y, rot z)."""

    t_s: float
    position: np.ndarray
    quat_wxyz: np.ndarray
    cov: np.ndarray


def _fill_pose(pose_msg, position, quat_wxyz, cov) -> None:
    _set_vec3(pose_msg.pose.position, _out_array("position", position, (3,)))
    _set_quat(pose_msg.pose.orientation, _out_quat("orientation", quat_wxyz))
    pose_msg.covariance = _out_array("pose_cov", cov, (6, 6)).ravel()


def _read_pose(pose_msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    o = pose_msg.pose.orientation
    return _pose_arrays(_vec3(pose_msg.pose.position), (o.w, o.x, o.y, o.z),
                        pose_msg.covariance)


def _pose_arrays(position, wxyz, cov) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (_in_array("position", position), _in_quat("orientation", wxyz),
            _in_array("pose_covariance", cov, 36, max_abs=math.inf).reshape(6, 6))


def pose_to_msg(stamp: StampLike, position, quat_wxyz, cov, *,
                frame_id: str = WORLD_FRAME) -> PoseWithCovarianceStamped:
    """/base_pose from position [3], quat_wxyz [4] (unit) and cov (6, 6)."""
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = _stamp(stamp)
    msg.header.frame_id = _check_frame("frame_id", frame_id)
    _fill_pose(msg.pose, position, quat_wxyz, cov)
    return msg


class PoseOut:
    """A preallocated outgoing /base_pose with a fixed covariance (6, 6) (as `ImuOut`)."""

    def __init__(self, cov, *, frame_id: str = WORLD_FRAME):
        self.msg = pose_to_msg(0.0, np.zeros(3), (1.0, 0.0, 0.0, 0.0), cov, frame_id=frame_id)
        self._writer = cdr.HeaderDoublesWriter(frame_id, _POSE_DOUBLES, ((0, 3), (3, 4)))
        self._writer.set(7, self.msg.pose.covariance)

    def fill(self, stamp: StampLike, position, quat_wxyz) -> PoseWithCovarianceStamped:
        msg = self.msg
        msg.header.stamp = _stamp(stamp)
        _set_vec3(msg.pose.pose.position, _out_array("position", position, (3,)))
        _set_quat(msg.pose.pose.orientation, _out_quat("orientation", quat_wxyz))
        return msg

    def cdr(self, stamp: StampLike, position, quat_wxyz) -> bytes:
        """`fill` as the message's CDR bytes (as `ImuOut.cdr`)."""
        sec, nanosec = _sec_nanosec(stamp)
        p = _out_floats("position", position, 3)
        w, x, y, z = _out_quat_floats("orientation", quat_wxyz)
        return self._writer.pack(sec, nanosec, p, (x, y, z, w))


# geometry_msgs/PoseWithCovarianceStamped after its header: 43 float64, position (0),
# orientation x y z w (3), covariance (7)
_POSE_DOUBLES = 43


def pose_from_msg(msg: PoseWithCovarianceStamped) -> PoseSample:
    """/base_pose -> PoseSample; reasons: stamp, nonfinite, range, quaternion."""
    t_s = stamp_to_s(msg.header.stamp)
    position, quat, cov = _read_pose(msg.pose)
    return PoseSample(t_s=t_s, position=position, quat_wxyz=quat, cov=cov)


def pose_from_cdr(data: bytes) -> PoseSample:
    """`pose_from_msg` of the CDR bytes, read without deserializing them (issue 11)."""
    t_s, v = _pose_values_from_cdr(data)
    return PoseSample(t_s=t_s, position=np.array(v[0:3]),
                      quat_wxyz=np.array((v[6], v[3], v[4], v[5])),
                      cov=np.array(v[7:43]).reshape(6, 6))


def pose_measurement_from_cdr(data: bytes) -> tuple[float, np.ndarray]:
    """(t_s, z [7] = [position (3), quaternion w x y z]) of /base_pose's bytes:
    `pose_from_cdr`'s checks (the covariance's included) and values, as the estimator takes
    them (tripod_sim.sensors' layout; issue 24)."""
    t_s, v = _pose_values_from_cdr(data)
    return t_s, np.array((v[0], v[1], v[2], v[6], v[3], v[4], v[5]))


def _pose_values_from_cdr(data: bytes) -> tuple[float, tuple]:
    """(t_s, the 43 float64 after the header) of a PoseWithCovarianceStamped's bytes that
    pass `_pose_arrays`' checks; its MessageError otherwise."""
    try:
        sec, nanosec, v = cdr.read_header_doubles(data, _POSE_DOUBLES)
    except ValueError as exc:
        raise MessageError("value", f"not a PoseWithCovarianceStamped: {exc}") from None
    if sec >= 0 and 0 <= nanosec < NS_PER_S and math.isfinite(sum(v)):
        ranged = v[0:7]  # (the covariance is not bound)
        if -MAX_ABS_INPUT <= min(ranged) and max(ranged) <= MAX_ABS_INPUT and \
                _in_quat_passes(v[6], v[3], v[4], v[5]):
            return sec + 1e-9 * nanosec, v  # (ns_to_s's arithmetic)
    t_s = ns_to_s(_stamp_ns(sec, nanosec))
    _pose_arrays(v[0:3], (v[6], *v[3:6]), v[7:43])
    return t_s, v


# --- Odometry -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class OdomSample:
    """t_s; position [3]; quat_wxyz [4]; linear_velocity [3] and angular_velocity [3] in the
    child (base) frame, as nav_msgs/Odometry defines the twist; pose_cov, twist_cov (6, 6)."""

    t_s: float
    position: np.ndarray
    quat_wxyz: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    pose_cov: np.ndarray
    twist_cov: np.ndarray


def odom_to_msg(stamp: StampLike, position, quat_wxyz, linear_velocity, angular_velocity, *,
                pose_cov, twist_cov, frame_id: str = WORLD_FRAME,
                child_frame_id: str = BASE_FRAME) -> Odometry:
    """/estimator/odom from the base pose, twist [3] + [3] (child frame) and covariances (6, 6)."""
    msg = Odometry()
    msg.header.stamp = _stamp(stamp)
    msg.header.frame_id = _check_frame("frame_id", frame_id)
    msg.child_frame_id = _check_frame("child_frame_id", child_frame_id)
    _fill_pose(msg.pose, position, quat_wxyz, pose_cov)
    _set_vec3(msg.twist.twist.linear, _out_array("linear_velocity", linear_velocity, (3,)))
    _set_vec3(msg.twist.twist.angular, _out_array("angular_velocity", angular_velocity, (3,)))
    msg.twist.covariance = _out_array("twist_cov", twist_cov, (6, 6)).ravel()
    return msg


class OdomOut:
    """An outgoing /estimator/odom as CDR bytes (issue 24: the estimator builds one every
    period while the recorder subscribes, and rclpy's Odometry with its serializing cost
    about 0.1 ms a period): the checks, in their order, and the values of `odom_to_msg`."""

    def __init__(self, *, frame_id: str = WORLD_FRAME, child_frame_id: str = BASE_FRAME):
        self._writer = cdr.HeaderDoublesWriter(
            _check_frame("frame_id", frame_id), _ODOM_DOUBLES, _ODOM_RUNS,
            child_frame_id=_check_frame("child_frame_id", child_frame_id))

    def cdr(self, stamp: StampLike, position, quat_wxyz, linear_velocity, angular_velocity, *,
            pose_cov, twist_cov) -> bytes:
        sec, nanosec = _sec_nanosec(stamp)
        p = _out_floats("position", position, 3)
        w, x, y, z = _out_quat_floats("orientation", quat_wxyz)
        pc = _out_array("pose_cov", pose_cov, (6, 6)).ravel().tolist()
        v = _out_floats("linear_velocity", linear_velocity, 3)
        om = _out_floats("angular_velocity", angular_velocity, 3)
        tc = _out_array("twist_cov", twist_cov, (6, 6)).ravel().tolist()
        return self._writer.pack(sec, nanosec, p, (x, y, z, w), pc, v, om, tc)


# nav_msgs/Odometry after its header and child_frame_id: 85 float64, position (0),
# orientation x y z w (3), pose covariance (7), linear (43) and angular (46) velocity, twist
# covariance (49); every message writes them all
_ODOM_DOUBLES = 85
_ODOM_RUNS = ((0, 3), (3, 4), (7, 36), (43, 3), (46, 3), (49, 36))


def odom_from_msg(msg: Odometry) -> OdomSample:
    """/estimator/odom -> OdomSample; reasons: stamp, nonfinite, quaternion."""
    t_s = stamp_to_s(msg.header.stamp)
    position, quat, pose_cov = _read_pose(msg.pose)
    return OdomSample(
        t_s=t_s, position=position, quat_wxyz=quat,
        linear_velocity=_in_array("linear_velocity", _vec3(msg.twist.twist.linear)),
        angular_velocity=_in_array("angular_velocity", _vec3(msg.twist.twist.angular)),
        pose_cov=pose_cov,
        twist_cov=_in_array("twist_covariance", msg.twist.covariance, 36,
                            max_abs=math.inf).reshape(6, 6))


# --- Clock --------------------------------------------------------------------------------------

def clock_to_msg(stamp: StampLike) -> Clock:
    """/clock at ``stamp`` (float seconds or a Time; use `ns_to_stamp` for exact sim time)."""
    return Clock(clock=_stamp(stamp))


def clock_to_cdr(stamp: StampLike) -> bytes:
    """`clock_to_msg` as the message's CDR bytes, for ``Publisher.publish`` (issue 24)."""
    return cdr.clock_bytes(*_sec_nanosec(stamp))


def clock_from_msg(msg: Clock) -> float:
    """/clock -> seconds; reason: stamp."""
    return stamp_to_s(msg.clock)


def clock_from_cdr(data: bytes) -> float:
    """`clock_from_msg` of the CDR bytes (a Clock is its stamp); reason: stamp."""
    return cdr.cdr_stamp_s(data)


# --- run announcement ---------------------------------------------------------------------------

def run_start_to_msg(wall_ns: int, *, start: StampLike = 0.0) -> TimeReference:
    """/sim/run: the simulator started a run at wall time ``wall_ns`` (system clock, ns since
    the epoch: the run's identity, later for a later run), at sim time ``start``."""
    msg = TimeReference()
    msg.header.stamp = _stamp(start)
    msg.time_ref = ns_to_stamp(wall_ns)
    msg.source = "sim_node"
    return msg


def run_start_from_msg(msg: TimeReference) -> int:
    """/sim/run -> the wall time (ns) the run started at; reason: stamp."""
    return stamp_to_ns(msg.time_ref)


# --- Diagnostics --------------------------------------------------------------------------------

def _diag_value(key: str, value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise MessageError("nonfinite", f"diagnostic {key!r}: refusing to publish {value}",
                               field=key)
        return repr(float(value))
    if isinstance(value, str):
        return value
    raise MessageError("value", f"diagnostic {key!r}: expected int, float, bool or str, got "
                       f"{type(value).__name__}", field=key)


def diagnostic_status(name: str, counters: Mapping[str, object], *, level: int = DIAG_OK,
                      message: str = "", hardware_id: str = "") -> DiagnosticStatus:
    """One DiagnosticStatus with a KeyValue per counter (ints, finite floats, bools, strs)."""
    if level not in (DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE):
        raise MessageError("value", f"diagnostic level must be 0..3, got {level!r}",
                           field="level")
    return DiagnosticStatus(
        level=bytes([level]), name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=_diag_value(str(k), v)) for k, v in counters.items()])


def diagnostics_to_msg(stamp: StampLike, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """/diagnostics: a DiagnosticArray of ``statuses`` (build them with `diagnostic_status`)."""
    msg = DiagnosticArray()
    msg.header.stamp = _stamp(stamp)
    msg.status = list(statuses)
    return msg


def counters_to_msg(stamp: StampLike, name: str, counters: Mapping[str, object], *,
                    level: int = DIAG_OK, message: str = "",
                    hardware_id: str = "") -> DiagnosticArray:
    """/diagnostics with the one status ``name`` holding ``counters`` (issue 7)."""
    return diagnostics_to_msg(stamp, [diagnostic_status(
        name, counters, level=level, message=message, hardware_id=hardware_id)])


def counters_from_msg(msg: DiagnosticArray) -> dict[str, dict[str, int | float | str]]:
    """/diagnostics -> {status name: {key: value}}; integer and float texts are parsed."""
    out: dict[str, dict[str, int | float | str]] = {}
    for status in msg.status:
        values: dict[str, int | float | str] = {}
        for kv in status.values:
            values[kv.key] = _parse_diag_value(kv.value)
        out[status.name] = values
    return out


def _parse_diag_value(text: str) -> int | float | str:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    return value if math.isfinite(value) else text


# --- each sensor's sample vector as its message, both ways (issue 30) ----------------------------
# The sample layouts are the sensor registry's (tripod_scenario.sensors.REGISTRY: encoders
# [24] = [position (12), velocity (12)], IMU [10] = [quaternion w x y z, angular velocity (3),
# linear acceleration (3)], base pose [7] = [position (3), quaternion w x y z]); the contract
# sits below it and keys both tables by the sensor's name.

def _sample(name: str, z, n: int):
    if len(z) != n:
        raise ValueError(f"{name}: expected a sample of {n}, got {len(z)}")
    return z


def _encoders_writer(position_std: float, velocity_std: float):
    """/joint_states has no covariance: the standard deviations are not sent."""
    out = JointStateOut(ACTUATED_JOINTS)

    def write(stamp: StampLike, z, effort) -> bytes:
        z = _sample("encoders", z, 24)
        return out.cdr(stamp, position=z[0:12], velocity=z[12:24], effort=effort)
    return write


def _imu_writer(orientation_std: float, angular_velocity_std: float,
                linear_acceleration_std: float):
    out = ImuOut(orientation_cov=np.eye(3) * orientation_std ** 2,
                 angular_velocity_cov=np.eye(3) * angular_velocity_std ** 2,
                 linear_acceleration_cov=np.eye(3) * linear_acceleration_std ** 2)

    def write(stamp: StampLike, z, effort) -> bytes:
        z = _sample("imu", z, 10)
        return out.cdr(stamp, z[0:4], z[4:7], z[7:10])
    return write


def _pose_writer(position_std: float, orientation_std: float):
    out = PoseOut(np.diag([position_std ** 2] * 3 + [orientation_std ** 2] * 3))

    def write(stamp: StampLike, z, effort) -> bytes:
        z = _sample("base_pose", z, 7)
        return out.cdr(stamp, z[0:3], z[3:7])
    return write


# A writer of each sensor's samples, made once from the white noise's standard deviation of
# each of its fields in the registry's order (the covariances its message carries):
# ``SAMPLE_TO_CDR[name](*stds)(stamp, z, effort) -> CDR bytes`` (effort: the encoders' [12],
# the torque applied during the period that ended at the sample; the others ignore it).
SAMPLE_TO_CDR = {"encoders": _encoders_writer, "imu": _imu_writer, "base_pose": _pose_writer}
# (t_s, z) of a sample's CDR bytes, by the sensor's name, for the sensors whose samples wait
# for the encoders' (those: `encoder_measurement_from_cdr`, which gives the effort too)
SAMPLE_FROM_CDR = {"imu": imu_measurement_from_cdr, "base_pose": pose_measurement_from_cdr}
