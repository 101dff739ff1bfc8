"""The loop's messages as CDR bytes (issue 24): the writers and the fast readers of
tripod_msgs_py against rclpy, rosbags and the decoded-message path.

The simulator publishes /imu, /base_pose, /joint_states and /clock as bytes it writes itself,
and every node reads its inputs from their bytes in a few operations. Two properties hold
them to the contract:

- what a writer (``ImuOut.cdr``, ``PoseOut.cdr``, ``JointStateOut.cdr``, ``clock_to_cdr``)
  writes, rclpy's deserialization and rosbags (an independent reader, from our own message
  definitions) read as the message ``fill`` builds, for every padding after the frame_id;
  and a writer refuses exactly what ``fill`` refuses, with the same error;
- a reader of bytes (``*_from_cdr``, and the measurement vectors the nodes take) decides
  every message as the decoded-message path (``*_from_msg`` of rclpy's deserialization)
  does: the same values, or the same reason and text; the fast path only ever accepts what
  the careful checks accept (NaN, Inf, |x| > 1e6, lengths, names, quaternion norms around
  the tolerance, stamps).
"""
import itertools
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from tests.tripod_msgs_py.test_mcap_schema import fields_equal
from tripod_common.errors import MessageError
from tripod_msgs_py import cdr, mcap_schema
from tripod_msgs_py import conversions as conv
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

FRAMES = ["", "a", "ab", "abc", "imu_link", "world"]  # every padding after the frame_id
TOL = conv.QUAT_NORM_TOL


@pytest.fixture
def rng():
    return np.random.default_rng(2024)


def unit_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def rosbags_read(data: bytes, msg_type):
    name = mcap_schema.type_name(msg_type)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(mcap_schema.message_definition(name), name))
    return store.deserialize_cdr(data, name)


def outcome(fn, *args, **kwargs):
    """("ok", value) or ("error", reason, text) of a call: what two paths must agree on (an
    error that is no MessageError: its type for the reason)."""
    try:
        return ("ok", fn(*args, **kwargs))
    except MessageError as exc:
        return ("error", exc.reason, str(exc))
    except Exception as exc:  # (e.g. a stamp beyond int32: rclpy's Time refuses it)
        return ("error", type(exc).__name__, str(exc))


def same(a, b) -> None:
    """Two outcomes alike: the same error, or equal values (arrays bit for bit, fresh float64
    arrays that may be written)."""
    assert a[0] == b[0], (a, b)
    if a[0] == "error":
        assert a[1:] == b[1:]
        return
    x, y = a[1], b[1]
    if hasattr(x, "__dataclass_fields__"):
        for f in x.__dataclass_fields__:
            _equal(getattr(x, f), getattr(y, f), f)
    else:
        _equal(x, y, "value")


def _equal(x, y, what) -> None:
    if isinstance(x, tuple):
        assert isinstance(y, tuple) and len(x) == len(y), what
        for i, (u, v) in enumerate(zip(x, y)):
            _equal(u, v, f"{what}[{i}]")
    elif isinstance(x, np.ndarray):
        assert x.dtype == y.dtype == np.float64 and x.flags.writeable, what
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), what
    else:
        assert (x is None and y is None) or x == y, what


# --- writers -----------------------------------------------------------------------------------

@pytest.mark.parametrize("frame_id", FRAMES)
def test_imu_and_pose_bytes_read_back_as_the_filled_message(rng, frame_id):
    covs = [spd(rng, 3) for _ in range(3)]
    imu_out = conv.ImuOut(orientation_cov=covs[0], angular_velocity_cov=covs[1],
                          linear_acceleration_cov=covs[2], frame_id=frame_id)
    pose_out = conv.PoseOut(spd(rng, 6), frame_id=frame_id)
    for k in range(5):
        stamp = conv.s_to_stamp(float(rng.uniform(0, 100))) if k % 2 else 0.002 * k
        quat, w, a, p = unit_quat(rng), rng.normal(size=3), rng.normal(size=3), \
            rng.normal(size=3)
        if k == 3:  # a signed zero is written as it is
            quat[1] = -0.0
            quat /= np.linalg.norm(quat)
        data = imu_out.cdr(stamp, quat, w, a)
        msg = imu_out.fill(stamp, quat, w, a)
        assert deserialize_message(data, Imu) == msg
        assert fields_equal(msg, rosbags_read(data, Imu))
        same(outcome(conv.imu_from_cdr, data), outcome(conv.imu_from_msg, msg))
        data = pose_out.cdr(stamp, p, quat)
        msg = pose_out.fill(stamp, p, quat)
        assert deserialize_message(data, PoseWithCovarianceStamped) == msg
        assert fields_equal(msg, rosbags_read(data, PoseWithCovarianceStamped))
        same(outcome(conv.pose_from_cdr, data), outcome(conv.pose_from_msg, msg))


@pytest.mark.parametrize("child", FRAMES)
def test_odometry_bytes_read_back_as_odom_to_msg(rng, child):
    """Every padding after the two strings (the child's length runs over every residue): the
    85 doubles start where rclpy puts them."""
    frame_id = "world"
    out = conv.OdomOut(frame_id=frame_id, child_frame_id=child)
    for k in range(2):
        stamp = conv.s_to_stamp(float(rng.uniform(0, 100))) if k % 2 else 0.002 * k
        fields = (rng.normal(size=3), unit_quat(rng), rng.normal(size=3), rng.normal(size=3))
        covs = {"pose_cov": spd(rng, 6), "twist_cov": spd(rng, 6)}
        data = out.cdr(stamp, *fields, **covs)
        msg = conv.odom_to_msg(stamp, *fields, **covs, frame_id=frame_id, child_frame_id=child)
        assert deserialize_message(data, Odometry) == msg
        assert fields_equal(msg, rosbags_read(data, Odometry))


def test_odometry_writer_refuses_what_odom_to_msg_refuses(rng):
    out = conv.OdomOut()
    good = {"position": np.zeros(3), "quat_wxyz": np.array([1.0, 0, 0, 0]),
            "linear_velocity": np.zeros(3), "angular_velocity": np.zeros(3),
            "pose_cov": np.eye(6), "twist_cov": np.eye(6)}
    bad = [(f, v) for f in ("position", "linear_velocity", "angular_velocity")
           for v in _bad_vectors(3)]
    bad += [("quat_wxyz", q) for q in _quats()]
    bad += [(f, v) for f in ("pose_cov", "twist_cov")
            for v in (np.where(np.eye(6) > 0, math.nan, 0.0), np.eye(5), np.ones(36))]
    for field, v in bad:
        kw = dict(good, **{field: v})
        args = [kw.pop(f) for f in ("position", "quat_wxyz", "linear_velocity",
                                    "angular_velocity")]
        got, want = outcome(out.cdr, 1.0, *args, **kw), \
            outcome(conv.odom_to_msg, 1.0, *args, **kw)
        assert got[0] == want[0], (field, v)
        if got[0] == "error":
            assert got[1:] == want[1:]
        else:
            assert deserialize_message(got[1], Odometry) == want[1]
    # two bad fields: the first in odom_to_msg's order is the one named
    kw = dict(good, position=np.full(3, math.nan), twist_cov=np.full((6, 6), math.nan))
    args = [kw.pop(f) for f in ("position", "quat_wxyz", "linear_velocity",
                                "angular_velocity")]
    assert outcome(out.cdr, 1.0, *args, **kw) == outcome(conv.odom_to_msg, 1.0, *args, **kw)


@pytest.mark.parametrize("canonical", [ACTUATED_JOINTS, COORDINATES])
@pytest.mark.parametrize("frame_id", FRAMES)
def test_joint_state_bytes_read_back_as_the_filled_message(rng, canonical, frame_id):
    out, n = conv.JointStateOut(canonical, frame_id), len(canonical)
    for present in itertools.product((False, True), repeat=3):  # every layout, twice each
        for _ in range(2):
            fields = {f: rng.normal(size=n) for f, here in
                      zip(("position", "velocity", "effort"), present) if here}
            stamp = conv.s_to_stamp(float(rng.uniform(0, 100)))
            data = out.cdr(stamp, **fields)
            msg = out.fill(stamp, **fields)
            assert deserialize_message(data, JointState) == msg
            assert fields_equal(msg, rosbags_read(data, JointState))
            view = cdr.read_joint_state(data, cdr.NameBlock(canonical))
            assert view.names is None
            assert cdr.read_joint_state(data) == cdr.JointStateView(
                view.sec, view.nanosec, tuple(canonical), view.position, view.velocity,
                view.effort)  # the general reader, names read one by one, agrees


def test_clock_bytes_read_back_as_the_message():
    for stamp in (0.0, 0.002, 7.002, conv.ns_to_stamp(3_000_000_123),
                  Time(sec=2 ** 31 - 1, nanosec=999_999_999)):
        data = conv.clock_to_cdr(stamp)
        msg = conv.clock_to_msg(stamp)
        assert data == serialize_message(msg)  # (no padding in a Clock: the very bytes)
        assert deserialize_message(data, Clock) == msg
        assert fields_equal(msg, rosbags_read(data, Clock))
    for bad in (-1.0, math.nan, math.inf):
        same(outcome(conv.clock_to_cdr, bad), outcome(conv.clock_to_msg, bad))


def _bad_vectors(n: int):
    """Inputs a writer must refuse (or take) as fill does: NaN and Inf at each index, a huge
    finite value, another length, a list, float32, ints, a 2-D array."""
    yield from (np.where(np.arange(n) == i, bad, 0.5) for i in range(n)
                for bad in (math.nan, math.inf, -math.inf))
    yield np.full(n, 1e300)  # finite, beyond any sum: taken
    yield np.zeros(n + 1)
    yield [0.25] * n
    yield np.full(n, 0.5, dtype=np.float32)
    yield np.arange(n)
    yield np.zeros((1, n))


def _quats():
    """Unit and nearly unit quaternions around the writers' tolerance, and some far off."""
    base = np.array([0.5, 0.5, 0.5, 0.5])
    for scale in (1.0, 1 + TOL, 1 - TOL, 1 + TOL * (1 - 1e-12), 1 - TOL * (1 - 1e-12),
                  1 + TOL * (1 + 1e-12), 1 + 2 * TOL, 0.0, -1.0):
        yield base * scale
    yield from _bad_vectors(4)


def test_imu_and_pose_writers_refuse_what_fill_refuses():
    imu_out = conv.ImuOut(orientation_cov=np.eye(3), angular_velocity_cov=np.eye(3),
                          linear_acceleration_cov=np.eye(3))
    pose_out = conv.PoseOut(np.eye(6))
    good_q, good_v = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.1, -0.2, 9.8])
    cases = [(1.0, q, good_v, good_v) for q in _quats()]
    cases += [(1.0, good_q, v, good_v) for v in _bad_vectors(3)]
    cases += [(1.0, good_q, good_v, v) for v in _bad_vectors(3)]
    cases += [(t, good_q, good_v, good_v) for t in (-1.0, math.nan, math.inf)]
    for stamp, q, w, a in cases:
        got, want = outcome(imu_out.cdr, stamp, q, w, a), outcome(imu_out.fill, stamp, q, w, a)
        assert got[0] == want[0] and got[1:] == want[1:] if got[0] == "error" else \
            deserialize_message(got[1], Imu) == want[1], (stamp, q, w, a)
        got, want = outcome(pose_out.cdr, stamp, w, q), outcome(pose_out.fill, stamp, w, q)
        assert got[0] == want[0] and got[1:] == want[1:] if got[0] == "error" else \
            deserialize_message(got[1], PoseWithCovarianceStamped) == want[1], (stamp, q, w)


def test_writers_refuse_a_time_beyond_a_stamp():
    # fill takes it into a Time, whose serialization silently wraps the seconds round: the
    # writers of bytes say so instead
    imu_out = conv.ImuOut(orientation_cov=np.eye(3), angular_velocity_cov=np.eye(3),
                          linear_acceleration_cov=np.eye(3))
    v = np.zeros(3)
    for write in (lambda t: imu_out.cdr(t, np.array([1.0, 0, 0, 0]), v, v),
                  lambda t: conv.PoseOut(np.eye(6)).cdr(t, v, np.array([1.0, 0, 0, 0])),
                  lambda t: conv.JointStateOut(ACTUATED_JOINTS).cdr(t, effort=np.zeros(12)),
                  conv.clock_to_cdr):
        with pytest.raises(MessageError, match="int32") as err:
            write(2.0 ** 31)
        assert err.value.reason == "stamp"
        write(2.0 ** 31 - 1.0)  # the last second a stamp holds


def test_joint_state_writer_refuses_what_fill_refuses():
    out = conv.JointStateOut(ACTUATED_JOINTS)
    for v in _bad_vectors(12):
        for field in ("position", "velocity", "effort"):
            got = outcome(out.cdr, 1.0, **{field: v})
            want = outcome(out.fill, 1.0, **{field: v})
            assert got[0] == want[0], (field, v)
            if got[0] == "error":
                assert got[1:] == want[1:]
            else:
                assert deserialize_message(got[1], JointState) == want[1]


# --- readers -----------------------------------------------------------------------------------

def _imu_values(rng, frame_id=""):
    """A valid Imu message with random fields."""
    return conv.imu_to_msg(float(rng.uniform(0, 50)), unit_quat(rng), rng.normal(size=3),
                           rng.normal(size=3), orientation_cov=spd(rng, 3),
                           angular_velocity_cov=spd(rng, 3), linear_acceleration_cov=spd(rng, 3),
                           frame_id=frame_id)


_IMU_FIELDS = [("orientation", a) for a in "xyzw"] + \
    [("angular_velocity", a) for a in "xyz"] + [("linear_acceleration", a) for a in "xyz"]
_BAD_VALUES = (math.nan, math.inf, -math.inf, 1e300, -2e6, 1e6, -1e6)


def _imu_cases(rng):
    """Valid and broken /imu messages: each vector field and covariance entry NaN, Inf,
    huge or at the range limit, quaternions around the norm tolerance, bad stamps."""
    for frame_id in FRAMES:
        yield _imu_values(rng, frame_id)
    for (field, axis), bad in itertools.product(_IMU_FIELDS, _BAD_VALUES):
        msg = _imu_values(rng)
        setattr(getattr(msg, field), axis, bad)
        yield msg
    for cov, i, bad in itertools.product(("orientation_covariance",
                                          "angular_velocity_covariance",
                                          "linear_acceleration_covariance"), (0, 4, 8),
                                         (math.nan, math.inf, 1e300)):
        msg = _imu_values(rng)
        getattr(msg, cov)[i] = bad  # a huge variance is taken, NaN and Inf are not
        yield msg
    for scale in (1 + TOL, 1 - TOL, 1 + TOL * (1 - 1e-12), 1 - TOL * (1 - 1e-12),
                  1 + TOL * (1 + 1e-12), 1 - TOL * (1 + 1e-12), 1.01, 0.0):
        msg = _imu_values(rng)
        o = msg.orientation
        o.x, o.y, o.z, o.w = (scale * v for v in (o.x, o.y, o.z, o.w))
        yield msg
    for sec, nanosec in ((-1, 0), (1, 1_000_000_000), (0, 999_999_999), (2 ** 31 - 1, 0)):
        msg = _imu_values(rng)
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        yield msg


def _pose_cases(rng):
    def pose(frame_id=""):
        return conv.pose_to_msg(float(rng.uniform(0, 50)), rng.normal(size=3), unit_quat(rng),
                                spd(rng, 6), frame_id=frame_id)
    for frame_id in FRAMES:
        yield pose(frame_id)
    for (part, axis), bad in itertools.product(
            [("position", a) for a in "xyz"] + [("orientation", a) for a in "xyzw"],
            _BAD_VALUES):
        msg = pose()
        setattr(getattr(msg.pose.pose, part), axis, bad)
        yield msg
    for i, bad in itertools.product((0, 17, 35), (math.nan, -math.inf, 1e300)):
        msg = pose()
        msg.pose.covariance[i] = bad
        yield msg
    for scale in (1 + TOL * (1 - 1e-12), 1 + TOL * (1 + 1e-12), 0.5):
        msg = pose()
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = (scale * v for v in (o.x, o.y, o.z, o.w))
        yield msg
    msg = pose()
    msg.header.stamp = Time(sec=3, nanosec=1_000_000_000)
    yield msg


def _measurement(sample_fn, msg_fn, fields):
    """The measurement vector a node takes, from the decoded-message path."""
    def read(data, msg_type):
        s = msg_fn(deserialize_message(data, msg_type))
        return s.t_s, np.concatenate([getattr(s, f) for f in fields])
    return read


def test_imu_and_pose_reads_decide_as_the_decoded_message(rng):
    checked = {"ok": 0, "error": 0}
    for msg in _imu_cases(rng):
        for data in (serialize_message(msg), bytearray(serialize_message(msg))):
            want = outcome(conv.imu_from_msg, deserialize_message(bytes(data), Imu))
            same(outcome(conv.imu_from_cdr, data), want)
            vector = _measurement(None, conv.imu_from_msg, ("quat_wxyz", "angular_velocity",
                                                             "linear_acceleration"))
            same(outcome(conv.imu_measurement_from_cdr, data),
                 outcome(vector, bytes(data), Imu))
            checked[want[0]] += 1
    for msg in _pose_cases(rng):
        data = serialize_message(msg)
        same(outcome(conv.pose_from_cdr, data),
             outcome(conv.pose_from_msg, deserialize_message(data, PoseWithCovarianceStamped)))
        vector = _measurement(None, conv.pose_from_msg, ("position", "quat_wxyz"))
        same(outcome(conv.pose_measurement_from_cdr, data),
             outcome(vector, data, PoseWithCovarianceStamped))
    assert checked["ok"] > 20 and checked["error"] > 50  # both kinds were exercised


def _joint_cases(rng, canonical):
    n = len(canonical)

    def js(**k):
        msg = conv.joint_state_to_msg(float(rng.uniform(0, 50)), canonical,
                                      position=rng.normal(size=n), velocity=rng.normal(size=n),
                                      effort=rng.normal(size=n))
        for key, v in k.items():
            setattr(msg, key, v)
        return msg
    for frame_id in FRAMES:
        msg = js()
        msg.header.frame_id = frame_id
        yield msg
    for field, i, bad in itertools.product(("position", "velocity", "effort"), (0, n - 1),
                                           _BAD_VALUES):
        msg = js()
        v = list(getattr(msg, field))
        v[i] = bad
        setattr(msg, field, v)
        yield msg
    for field, length in itertools.product(("position", "velocity", "effort"),
                                           (0, n - 1, n + 1)):
        yield js(**{field: [0.1] * length})
    yield js(position=[], velocity=[], effort=[])
    names = list(canonical)
    yield js(name=names[::-1])  # reordered: permuted to the canonical order
    yield js(name=names[:1] + names[:-1])  # a duplicate
    yield js(name=names[:-1] + ["elbow"])  # unknown
    yield js(name=names[:-1], position=[0.0] * (n - 1), velocity=[0.0] * (n - 1),
             effort=[0.0] * (n - 1))  # missing
    for sec, nanosec in ((-5, 0), (0, 1_000_000_000)):
        msg = js()
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        yield msg


@pytest.mark.parametrize("canonical", [ACTUATED_JOINTS, COORDINATES])
def test_joint_state_reads_decide_as_the_decoded_message(rng, canonical):
    requires = [("position",), ("position", "velocity"), ("effort",),
                ("position", "velocity", "effort"), ()]
    for msg in _joint_cases(rng, canonical):
        for data in (serialize_message(msg), conv.JointStateOut(canonical, msg.header.frame_id)
                     .cdr(msg.header.stamp, **_fields(msg, len(canonical)))
                     if _writable(msg, canonical) else None):
            if data is None:
                continue
            decoded = deserialize_message(data, JointState)
            for require in requires:
                same(outcome(conv.joint_state_from_cdr, data, canonical, require=require),
                     outcome(conv.joint_state_from_msg, decoded, canonical, require=require))
    if canonical == ACTUATED_JOINTS:  # the nodes' own readers of /joint_states and commands
        for msg in _joint_cases(rng, canonical):
            data = serialize_message(msg)
            decoded = deserialize_message(data, JointState)
            same(outcome(conv.encoders_from_cdr, data), outcome(conv.encoders_from_msg, decoded))
            same(outcome(conv.effort_command_from_cdr, data),
                 outcome(conv.effort_command_from_msg, decoded))

            def stacked(m):
                a = conv.encoders_from_msg(m)
                return a.t_s, np.concatenate([a.position, a.velocity]), a.effort
            same(outcome(conv.encoder_measurement_from_cdr, data), outcome(stacked, decoded))


def _fields(msg, n):
    return {f: np.array(getattr(msg, f)) for f in ("position", "velocity", "effort")
            if len(getattr(msg, f)) == n}


def _writable(msg, canonical) -> bool:
    """Whether JointStateOut can write this message (canonical names, finite, full arrays)."""
    n = len(canonical)
    arrays = [getattr(msg, f) for f in ("position", "velocity", "effort")]
    return tuple(msg.name) == tuple(canonical) and msg.header.stamp.sec >= 0 and \
        msg.header.stamp.nanosec < 1_000_000_000 and \
        all(len(a) in (0, n) and all(map(math.isfinite, a)) for a in arrays)


def test_stamp_reads_are_the_general_arithmetic():
    for sec, nanosec in ((0, 0), (7, 2_000_000), (1, 999_999_999), (-3, 5), (2, 1_500_000_000),
                         (2 ** 31 - 1, 4_294_967_295)):
        msg = Clock(clock=Time(sec=sec, nanosec=nanosec))
        data = serialize_message(msg)
        ns = max(0, sec * 1_000_000_000 + nanosec)
        assert cdr.cdr_leading_stamp_ns(data) == ns == \
            cdr.cdr_leading_stamp_ns(memoryview(data))  # (the general path)
        assert cdr.cdr_stamp_s(data) == conv.ns_to_s(ns) == cdr.cdr_stamp_s(bytearray(data))
    for bad in (b"", b"\x00\x01\x00\x00\x01", b"\x07\x07" + bytes(10)):
        with pytest.raises(MessageError) as err:
            cdr.cdr_stamp_s(bad)
        assert err.value.reason == "stamp"


def test_a_fixed_layout_writer_writes_its_fields_where_rclpy_puts_them(rng):
    """`FixedLayoutWriter` on an Imu (doubles after a string of every padding): the bytes it
    packs read back as the message with those values and that stamp, the other fields as
    they were; a field that is not in the message is refused when the layout is found."""
    for frame_id in FRAMES:
        msg = Imu()
        msg.header.frame_id = frame_id
        msg.orientation_covariance = rng.normal(size=9)
        fields = [(msg.orientation, a) for a in "xyzw"] + [(msg.linear_acceleration, "z")]
        writer = cdr.FixedLayoutWriter(msg, fields, [msg.header.stamp])
        before = [getattr(o, a) for o, a in fields]
        values = rng.normal(size=5)
        got = deserialize_message(writer.pack(7, 123, values), Imu)
        assert [getattr(o, a) for o, a in fields] == before  # the message is left as it was
        for (o, a), v in zip(fields, values):
            setattr(o, a, float(v))
        msg.header.stamp = Time(sec=7, nanosec=123)
        assert got == msg
    stranger = Imu()
    with pytest.raises(ValueError, match="found once"):
        cdr.FixedLayoutWriter(msg, [(stranger.orientation, "x")], [msg.header.stamp])
