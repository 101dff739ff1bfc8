"""The interface contract (tripod_msgs_py): names, topics, QoS and numpy <-> message conversions.

Round trips go through rclpy.serialization (CDR bytes), so "exact" means what a subscriber in
another process receives. No rclpy.init anywhere: the contract must be usable without it.
"""
import math

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, TimeReference
from visualization_msgs.msg import MarkerArray

import tripod_description
from tripod_common.errors import REASONS, MessageError
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import names, topics

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

RNG_SEED = 20240605


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


def wire(msg):
    """The message as a subscriber receives it: CDR serialization and back."""
    return deserialize_message(serialize_message(msg), type(msg))


def unit_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def spd(rng, n):
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


# --- names and topics -------------------------------------------------------------------------

def test_names_equal_robot_model(robot):
    # the names of the MJCF the plant runs (its joints in qpos order, its motors in ctrl
    # order), not the model's properties, which return these very constants
    m = robot.mj
    assert names.COORDINATES == tuple(m.joint(j).name for j in range(m.njnt))
    assert names.ACTUATED_JOINTS == tuple(m.joint(int(j)).name for j in m.actuator_trnid[:, 0])
    assert len(names.COORDINATES) == 18 and len(names.ACTUATED_JOINTS) == 12
    # Re-exported, not redefined: the very objects of tripod_description.
    assert names.COORDINATES is tripod_description.COORDINATES
    assert names.ACTUATED_JOINTS is tripod_description.ACTUATED_JOINTS


def test_index_helpers():
    for i, n in enumerate(names.COORDINATES):
        assert names.coordinate_index(n) == i
    for i, n in enumerate(names.ACTUATED_JOINTS):
        assert names.actuated_index(n) == i
        # an actuated joint's place in q is 6 + its place in tau (DESIGN.md section 2)
        assert names.coordinate_index(n) == 6 + i
    with pytest.raises(KeyError, match="unknown coordinate 'elbow'"):
        names.coordinate_index("elbow")
    with pytest.raises(KeyError, match="unknown actuated joint 'base_x'"):
        names.actuated_index("base_x")


def test_canonical_permutation_reorders(rng):
    canonical = names.COORDINATES
    order = rng.permutation(18)
    shuffled = [canonical[i] for i in order]
    p = names.canonical_permutation(shuffled, canonical)
    values = np.arange(18.0)[order]  # value i belongs to canonical[i]
    np.testing.assert_array_equal(values[p], np.arange(18.0))


# The table of DESIGN.md section 6 plus /diagnostics (issue 7), written out independently.
DESIGN_TOPICS = {
    "/clock": Clock, "/joint_states": JointState, "/imu": Imu,
    "/base_pose": PoseWithCovarianceStamped, "/ground_truth/state": JointState,
    "/disturbance": JointState, "/estimator/state": JointState, "/estimator/odom": Odometry,
    "/controller/reference": JointState, "/controller/effort_commands": JointState,
    "/controller/sliding_surface": JointState, "/diagnostics": DiagnosticArray,
    "/robot/markers": MarkerArray,
    "/sim/run": TimeReference,  # issue 11: the simulator announces a reset
}


def test_topic_table_is_design_section_6():
    assert dict(topics.TOPIC_TYPES) == DESIGN_TOPICS
    constants = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)}
    assert constants == set(DESIGN_TOPICS)
    assert topics.topic_type("/imu") is Imu
    with pytest.raises(KeyError, match="unknown topic '/imu_raw'"):
        topics.topic_type("/imu_raw")


# --- QoS ----------------------------------------------------------------------------------------

def test_qos_profiles_and_yaml():
    from rclpy.qos import (
        DurabilityPolicy,
        QoSCompatibility,
        QoSProfile,
        ReliabilityPolicy,
        qos_check_compatible,
    )

    from tripod_msgs_py import qos
    assert set(qos.TOPIC_QOS) == set(topics.TOPIC_TYPES)
    for topic, profile in qos.TOPIC_QOS.items():
        assert profile.reliability == ReliabilityPolicy.RELIABLE, topic  # lock-step loses nothing
        # only the run announcement is latched: a late joiner learns which run it is in
        latched = topic == topics.SIM_RUN
        assert profile.durability == (DurabilityPolicy.TRANSIENT_LOCAL if latched else
                                      DurabilityPolicy.VOLATILE), topic
        assert 1 <= profile.depth <= 10, topic  # bounded queue under a flood (issue 7)
        entries = yaml.safe_load(qos.topic_offered_qos_yaml(topic))
        assert isinstance(entries, list) and len(entries) == 1
        e = entries[0]
        # publishers keep a deep history for a reader that fell behind (the recorder), /clock
        # too (a recorder on a loaded machine lost 858 clocks of a 10 s run with a writer
        # history of one); only the latched announcement keeps its newest sample alone
        assert e["history"] == "keep_last" and \
            e["depth"] == (1 if latched else qos.WRITER_DEPTH)
        assert e["reliability"] == "reliable"
        assert e["durability"] == ("transient_local" if latched else "volatile")
        assert e["deadline"] == {"sec": 0, "nsec": 0}
        assert set(e) == {"history", "depth", "reliability", "durability", "deadline",
                          "lifespan", "liveliness", "liveliness_lease_duration",
                          "avoid_ros_namespace_conventions"}
    # Several offers in one string, and a duration split into sec/nsec.
    from rclpy.duration import Duration
    p = QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT,
                   deadline=Duration(seconds=2, nanoseconds=5))
    two = yaml.safe_load(qos.offered_qos_profiles_yaml([p, qos.CLOCK_QOS]))
    assert two[0]["reliability"] == "best_effort" and two[0]["depth"] == 3
    assert two[0]["deadline"] == {"sec": 2, "nsec": 5}
    assert two[1]["depth"] == 1
    # rclpy's TimeSource subscribes to /clock BEST_EFFORT depth 1: our offer must match it.
    clock_sub = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert qos_check_compatible(qos.CLOCK_QOS, clock_sub)[0] != QoSCompatibility.ERROR


# --- time ---------------------------------------------------------------------------------------

def test_stamp_round_trips(rng):
    for ns in [0, 1, 999_999_999, 1_000_000_000, 2_000_000_001, 123_456_789_012_345]:
        stamp = conv.ns_to_stamp(ns)
        assert conv.stamp_to_ns(stamp) == ns
    for _ in range(1000):
        stamp = Time(sec=int(rng.integers(0, 100_000)), nanosec=int(rng.integers(0, 10**9)))
        # float64 spacing at 1e5 s is 1.5e-11 s << 0.5 ns, so rounding recovers the stamp
        back = conv.s_to_stamp(conv.stamp_to_s(stamp))
        assert (back.sec, back.nanosec) == (stamp.sec, stamp.nanosec)
    assert conv.s_to_stamp(1.9999999999) == Time(sec=2, nanosec=0)  # carry into seconds
    assert conv.s_to_stamp(0.002) == Time(sec=0, nanosec=2_000_000)


@pytest.mark.parametrize("bad", [-1e-3, math.nan, math.inf])
def test_s_to_stamp_refuses(bad):
    with pytest.raises(MessageError, match="finite and >= 0") as err:
        conv.s_to_stamp(bad)
    assert err.value.reason == "stamp"


def test_check_stamp():
    assert conv.check_stamp(1.0, 1.01, max_age_s=0.02, max_future_s=0.0) == pytest.approx(0.01)
    assert conv.check_stamp(1.0, 1.0, max_age_s=0.0, max_future_s=0.0) == 0.0
    with pytest.raises(MessageError, match="older than") as err:
        conv.check_stamp(1.0, 1.5, max_age_s=0.1, max_future_s=0.1)
    assert err.value.reason == "stamp"
    with pytest.raises(MessageError, match="ahead of") as err:
        conv.check_stamp(2.0, 1.5, max_age_s=0.1, max_future_s=0.1)
    assert err.value.reason == "stamp"
    with pytest.raises(MessageError, match="not finite"):
        conv.check_stamp(math.nan, 1.0, max_age_s=1.0, max_future_s=1.0)
    with pytest.raises(ValueError, match="must be >= 0"):
        conv.check_stamp(1.0, 1.0, max_age_s=-1.0, max_future_s=0.0)


def test_clock_guard_takes_the_simulators_clock_and_refuses_far_jumps():
    from tripod_common.stamps import MAX_SIM_SPEED, ClockGuard
    g = ClockGuard(0.5)
    assert g.take(7.0, wall_s=100.0) is False  # the first clock: joined a running simulation
    assert g.take(7.002, wall_s=100.001) is False
    assert g.take(7.002, wall_s=100.1) is False  # a re-send of the same instant
    with pytest.raises(MessageError, match="jumps 3.998 s ahead") as err:
        g.take(11.0, wall_s=100.101)  # 1 ms of wall later: no simulator runs that fast
    assert err.value.reason == "stamp" and g.last_s == 7.002
    # held up for a second (descheduled, or /clock lost a stretch): it follows the simulator
    assert g.take(9.0, wall_s=101.101) is False
    with pytest.raises(MessageError, match="ahead"):
        g.take(9.0 + 0.5 + MAX_SIM_SPEED * 0.01 + 0.01, wall_s=101.111)


def test_clock_guard_takes_a_clock_going_back_only_after_a_new_run_is_announced():
    """Only the simulator resets a run (DESIGN.md section 8, issue 11): a valid past /clock
    from anyone else changes nothing."""
    from tripod_common.stamps import ClockGuard
    g = ClockGuard(0.5)
    g.take(3.0, wall_s=0.0)
    with pytest.raises(MessageError, match="announced no new run") as err:
        g.take(1.0, wall_s=0.01)  # no announcement at all
    assert err.value.reason == "stamp"
    g.announce(1_000)  # the run the node joined (latched on /sim/run)
    with pytest.raises(MessageError, match="not a reset"):
        g.take(0.0, wall_s=0.02)
    g.announce(500)  # an older run's announcement (a replayed recording): not a new run
    with pytest.raises(MessageError, match="not a reset"):
        g.take(0.0, wall_s=0.03)
    assert g.take(3.002, wall_s=0.04) is False and g.resets == 0
    g.announce(2_000)  # the simulator's ~/reset
    assert g.take(0.0, wall_s=0.05) is True and g.resets == 1
    assert g.take(0.002, wall_s=0.06) is False
    with pytest.raises(MessageError, match="not a reset"):
        g.take(0.0, wall_s=0.07)  # once per announced run
    assert g.run_ns == 2_000


def test_run_start_round_trip():
    msg = wire(conv.run_start_to_msg(1_797_000_000_123_456_789))
    assert conv.stamp_to_s(msg.header.stamp) == 0.0 and msg.source == "sim_node"
    assert conv.run_start_from_msg(msg) == 1_797_000_000_123_456_789


# --- round trips (exact: float64 survives CDR bit for bit) --------------------------------------

def test_encoders_round_trip(rng):
    q, qd, tau = rng.normal(size=(3, 12))
    got = conv.encoders_from_msg(wire(conv.encoders_to_msg(12.5, q, qd, tau)))
    assert got.t_s == 12.5
    np.testing.assert_array_equal(got.position, q)
    np.testing.assert_array_equal(got.velocity, qd)
    np.testing.assert_array_equal(got.effort, tau)


def test_effort_command_echoes_stamp_exactly(rng):
    tau = rng.normal(size=12)
    estimate_stamp = Time(sec=3, nanosec=141_592_653)
    msg = wire(conv.effort_command_to_msg(estimate_stamp, tau))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 141_592_653)
    assert len(msg.position) == 0 and len(msg.velocity) == 0
    t_s, got = conv.effort_command_from_msg(msg)
    assert t_s == conv.stamp_to_s(estimate_stamp)
    np.testing.assert_array_equal(got, tau)


@pytest.mark.parametrize("fields", [("position", "velocity"),   # truth, estimate, reference
                                    ("position",),              # sliding surface
                                    ("effort",)])               # disturbance
def test_coordinates_round_trip(rng, fields):
    values = {f: rng.normal(size=18) for f in fields}
    got = conv.coordinates_from_msg(wire(conv.coordinates_to_msg(0.25, **values)),
                                    require=fields)
    assert got.t_s == 0.25
    for f in ("position", "velocity", "effort"):
        if f in fields:
            np.testing.assert_array_equal(getattr(got, f), values[f])
        else:
            assert getattr(got, f) is None


@pytest.mark.parametrize("canonical", [names.ACTUATED_JOINTS, names.COORDINATES])
def test_reordered_names_are_permuted(rng, canonical):
    n = len(canonical)
    q, qd, tau = rng.normal(size=(3, n))
    order = rng.permutation(n)
    msg = JointState(name=[canonical[i] for i in order], position=q[order].tolist(),
                     velocity=qd[order].tolist(), effort=tau[order].tolist())
    got = conv.joint_state_from_msg(wire(msg), canonical,
                                    require=("position", "velocity", "effort"))
    np.testing.assert_array_equal(got.position, q)
    np.testing.assert_array_equal(got.velocity, qd)
    np.testing.assert_array_equal(got.effort, tau)


def test_imu_round_trip(rng):
    quat, w, a = unit_quat(rng), rng.normal(size=3), rng.normal(size=3)
    covs = [spd(rng, 3) for _ in range(3)]
    msg = wire(conv.imu_to_msg(1.5, quat, w, a, orientation_cov=covs[0],
                               angular_velocity_cov=covs[1], linear_acceleration_cov=covs[2]))
    # wxyz on the numpy side, x y z w fields in the message
    assert (msg.orientation.w, msg.orientation.x) == (quat[0], quat[1])
    got = conv.imu_from_msg(msg)
    assert got.t_s == 1.5
    np.testing.assert_array_equal(got.quat_wxyz, quat)
    np.testing.assert_array_equal(got.angular_velocity, w)
    np.testing.assert_array_equal(got.linear_acceleration, a)
    np.testing.assert_array_equal(got.orientation_cov, covs[0])  # row-major (3, 3)
    np.testing.assert_array_equal(got.angular_velocity_cov, covs[1])
    np.testing.assert_array_equal(got.linear_acceleration_cov, covs[2])


def test_pose_round_trip(rng):
    p, quat, cov = rng.normal(size=3), unit_quat(rng), spd(rng, 6)
    got = conv.pose_from_msg(wire(conv.pose_to_msg(2.0, p, quat, cov)))
    assert got.t_s == 2.0
    np.testing.assert_array_equal(got.position, p)
    np.testing.assert_array_equal(got.quat_wxyz, quat)
    np.testing.assert_array_equal(got.cov, cov)


def test_preallocated_imu_and_pose_messages_are_the_built_ones(rng):
    # the simulator refills one message per sensor (issue 10): every sample's bytes must be
    # those of a message built afresh, and a bad sample is refused as there
    covs = [spd(rng, 3) for _ in range(3)]
    imu_out = conv.ImuOut(orientation_cov=covs[0], angular_velocity_cov=covs[1],
                          linear_acceleration_cov=covs[2])
    pose_cov = spd(rng, 6)
    pose_out = conv.PoseOut(pose_cov)
    for k in range(3):
        quat, w, a, p = unit_quat(rng), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        built = conv.imu_to_msg(0.1 * k, quat, w, a, orientation_cov=covs[0],
                                angular_velocity_cov=covs[1], linear_acceleration_cov=covs[2])
        assert serialize_message(imu_out.fill(0.1 * k, quat, w, a)) == serialize_message(built)
        assert serialize_message(pose_out.fill(conv.s_to_stamp(0.1 * k), p, quat)) == \
            serialize_message(conv.pose_to_msg(0.1 * k, p, quat, pose_cov))
    with pytest.raises(MessageError, match="NaN"):
        imu_out.fill(1.0, quat, [np.nan, 0.0, 0.0], a)
    with pytest.raises(MessageError, match="norm"):
        pose_out.fill(1.0, p, 2.0 * quat)


@pytest.mark.parametrize("canonical", [names.ACTUATED_JOINTS, names.COORDINATES])
def test_joint_state_bytes_written_directly_are_the_filled_message(rng, canonical):
    # JointStateOut.cdr (issue 10): the nodes publish these bytes as they are; rclpy's
    # deserialization and our own reader must both give the message `fill` builds (the
    # bytes themselves differ from rmw's only where rmw leaves padding uninitialized)
    from tripod_msgs_py import cdr
    out, n = conv.JointStateOut(canonical), len(canonical)
    for fields in ({"position": rng.normal(size=n), "velocity": rng.normal(size=n)},
                   {"effort": rng.normal(size=n)},
                   {"position": rng.normal(size=n), "velocity": rng.normal(size=n),
                    "effort": rng.normal(size=n)}):
        stamp = conv.s_to_stamp(float(rng.uniform(0, 100)))
        data = out.cdr(stamp, **fields)
        assert deserialize_message(data, JointState) == out.fill(stamp, **fields)
        view = cdr.read_joint_state(data, cdr.NameBlock(canonical))
        assert view.names is None and (view.sec, view.nanosec) == (stamp.sec, stamp.nanosec)
        for f in ("position", "velocity", "effort"):
            np.testing.assert_array_equal(getattr(view, f), fields.get(f, ()))
    with pytest.raises(MessageError, match="NaN"):
        out.cdr(1.0, effort=np.full(n, np.nan))


def test_odom_round_trip(rng):
    p, quat, v, w = rng.normal(size=3), unit_quat(rng), rng.normal(size=3), rng.normal(size=3)
    pc, tc = spd(rng, 6), spd(rng, 6)
    msg = wire(conv.odom_to_msg(3.0, p, quat, v, w, pose_cov=pc, twist_cov=tc))
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "base_link")
    got = conv.odom_from_msg(msg)
    assert got.t_s == 3.0
    for name, want in [("position", p), ("quat_wxyz", quat), ("linear_velocity", v),
                       ("angular_velocity", w), ("pose_cov", pc), ("twist_cov", tc)]:
        np.testing.assert_array_equal(getattr(got, name), want, err_msg=name)


def test_clock_round_trip():
    msg = wire(conv.clock_to_msg(conv.ns_to_stamp(7_002_000_000)))
    assert (msg.clock.sec, msg.clock.nanosec) == (7, 2_000_000)
    assert conv.clock_from_msg(msg) == 7.002
    assert conv.clock_from_msg(wire(conv.clock_to_msg(0.5))) == 0.5


def test_diagnostics_round_trip():
    counters = {"rejected_nonfinite": 3, "late_commands": 0, "rtf": 0.975, "mode": "lockstep",
                "paused": False}
    msg = wire(conv.counters_to_msg(4.0, "sim_node", counters, level=conv.DIAG_WARN,
                                    message="late commands"))
    assert msg.status[0].level == bytes([conv.DIAG_WARN])
    assert msg.status[0].message == "late commands"
    got = conv.counters_from_msg(msg)
    assert got == {"sim_node": {"rejected_nonfinite": 3, "late_commands": 0, "rtf": 0.975,
                                "mode": "lockstep", "paused": "false"}}
    assert isinstance(got["sim_node"]["rejected_nonfinite"], int)


# --- rejections on the way in -----------------------------------------------------------------

def _encoder_msg(**override):
    msg = conv.encoders_to_msg(1.0, np.zeros(12), np.zeros(12), np.zeros(12))
    for k, v in override.items():
        setattr(msg, k, v)
    return msg


def _with(values, i, x):
    out = list(values)
    out[i] = x
    return out


J = list(names.ACTUATED_JOINTS)
BAD_JOINT_STATES = [
    ("nonfinite", "position: NaN/Inf at indices \\[4\\]",
     {"position": _with([0.0] * 12, 4, math.nan)}),
    ("nonfinite", "velocity: NaN/Inf", {"velocity": _with([0.0] * 12, 0, math.inf)}),
    ("nonfinite", "effort: NaN/Inf", {"effort": _with([0.0] * 12, 11, -math.inf)}),
    ("length", "position: expected 12 values, got 11", {"position": [0.0] * 11}),
    ("length", "effort: expected 12 values, got 0", {"effort": []}),  # required field empty
    ("unknown_name", "unknown names \\['elbow'\\]", {"name": _with(J, 3, "elbow")}),
    ("missing_name", "missing names \\['arm_joint3'\\]", {"name": J[:11],
                                                          "position": [0.0] * 11}),
    ("duplicate_name", "'leg1_knee' appears twice", {"name": _with(J, 0, "leg1_knee")}),
    ("stamp", "nanosec < 1e9", {"header": type(_encoder_msg().header)(
        stamp=Time(sec=1, nanosec=1_500_000_000))}),
    ("stamp", "sec >= 0", {"header": type(_encoder_msg().header)(stamp=Time(sec=-2))}),
    # finite but absurd (issue 11: a flood with plausible stamps): would overflow the filter
    ("range", "position: \\|value\\| > 1e\\+06 at indices \\[2\\]",
     {"position": _with([0.0] * 12, 2, 1e300)}),
    ("range", "effort", {"effort": _with([0.0] * 12, 7, -2e6)}),
    ("length", "velocity: expected 12 values, got 9", {"velocity": [0.0] * 9,  # ragged
                                                       "effort": [0.0] * 2}),
]


@pytest.mark.parametrize("path", ["msg", "cdr"])
@pytest.mark.parametrize("reason,match,override", BAD_JOINT_STATES,
                         ids=[f"{r}-{i}" for i, (r, _, _) in enumerate(BAD_JOINT_STATES)])
def test_joint_state_rejections(reason, match, override, path):
    """The same reason and text whether the node reads the decoded message or its bytes."""
    msg = _encoder_msg(**override)
    with pytest.raises(MessageError, match=match) as err:
        if path == "msg":
            conv.encoders_from_msg(wire(msg))
        else:
            conv.encoders_from_cdr(serialize_message(msg))
    assert err.value.reason == reason


def test_values_up_to_the_range_limit_are_taken_and_covariances_are_not_bound():
    edge = _with([0.0] * 12, 0, -conv.MAX_ABS_INPUT)
    got = conv.encoders_from_cdr(serialize_message(_encoder_msg(position=edge)))
    assert got.position[0] == -conv.MAX_ABS_INPUT
    imu = conv.imu_to_msg(0.0, [1.0, 0, 0, 0], np.zeros(3), np.zeros(3),
                          orientation_cov=np.eye(3) * 1e9, angular_velocity_cov=np.eye(3),
                          linear_acceleration_cov=np.eye(3))  # "unknown": a huge variance
    assert conv.imu_from_cdr(serialize_message(imu)).orientation_cov[0, 0] == 1e9


def _cdr_equal(a, b) -> None:
    for f in a.__dataclass_fields__:
        x, y = getattr(a, f), getattr(b, f)
        if x is None or isinstance(x, float):
            assert x == y, f
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)
            assert x.dtype == y.dtype == np.float64 and x.flags.writeable, f


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "world"])  # every padding
def test_reading_the_bytes_gives_what_the_decoded_message_gives(rng, frame_id):
    """*_from_cdr (the nodes, issue 11) and *_from_msg (analysis, tests) agree bit for bit,
    for every alignment of the arrays after the header's frame_id."""
    q, qd, tau = rng.normal(size=(3, 12))
    enc = conv.encoders_to_msg(Time(sec=7, nanosec=123_456_789), q, qd, tau)
    order = rng.permutation(18)
    coords = JointState(name=[names.COORDINATES[i] for i in order],
                        position=rng.normal(size=18).tolist(),
                        velocity=rng.normal(size=18).tolist())
    cmd = conv.effort_command_to_msg(0.5, tau)
    imu = conv.imu_to_msg(1.5, unit_quat(rng), rng.normal(size=3), rng.normal(size=3),
                          orientation_cov=spd(rng, 3), angular_velocity_cov=spd(rng, 3),
                          linear_acceleration_cov=spd(rng, 3))
    pose = conv.pose_to_msg(2.0, rng.normal(size=3), unit_quat(rng), spd(rng, 6))
    for m in (enc, coords, cmd, imu, pose):
        m.header.frame_id = frame_id
    _cdr_equal(conv.encoders_from_cdr(serialize_message(enc)), conv.encoders_from_msg(enc))
    _cdr_equal(conv.coordinates_from_cdr(serialize_message(coords)),
               conv.coordinates_from_msg(coords))
    t_cdr, tau_cdr = conv.effort_command_from_cdr(serialize_message(cmd))
    assert t_cdr == 0.5
    np.testing.assert_array_equal(tau_cdr, tau)
    _cdr_equal(conv.imu_from_cdr(serialize_message(imu)), conv.imu_from_msg(imu))
    _cdr_equal(conv.pose_from_cdr(serialize_message(pose)), conv.pose_from_msg(pose))


def test_bytes_that_are_no_message_are_rejected_as_value():
    good = serialize_message(_encoder_msg())
    imu = serialize_message(_imu(None))
    cases = [b"", good[:3], b"\x07\x07" + good[2:], good[:40], good[:-30], imu[:100]]
    huge = bytearray(good)
    huge[20:24] = (2 ** 31).to_bytes(4, "little")  # a name count no message can hold
    cases.append(bytes(huge))
    for data in cases[:-2] + cases[-1:]:
        with pytest.raises(MessageError, match="not a JointState") as err:
            conv.encoders_from_cdr(data)
        assert err.value.reason == "value"
    with pytest.raises(MessageError, match="not an Imu") as err:
        conv.imu_from_cdr(cases[-2])
    assert err.value.reason == "value"


def test_optional_field_may_be_empty_but_not_short():
    msg = conv.coordinates_to_msg(0.0, position=np.zeros(18))
    assert conv.coordinates_from_msg(msg, require=("position",)).velocity is None
    with pytest.raises(MessageError, match="velocity: expected 18 values") as err:
        conv.coordinates_from_msg(msg, require=("position", "velocity"))
    assert err.value.reason == "length"
    msg.velocity = [0.0] * 5  # present but wrong: rejected even though not required
    with pytest.raises(MessageError, match="velocity: expected 18 values, got 5"):
        conv.coordinates_from_msg(msg, require=("position",))


def _imu(rng, **k):
    args = dict(quat_wxyz=[1.0, 0, 0, 0], angular_velocity=np.zeros(3),
                linear_acceleration=[0, 0, 9.81], orientation_cov=np.eye(3),
                angular_velocity_cov=np.eye(3), linear_acceleration_cov=np.eye(3))
    args.update(k)
    return conv.imu_to_msg(0.0, args.pop("quat_wxyz"), args.pop("angular_velocity"),
                           args.pop("linear_acceleration"), **args)


@pytest.mark.parametrize("path", ["msg", "cdr"])
def test_imu_pose_odom_rejections(rng, path):
    imu_in, pose_in = ((lambda m: conv.imu_from_msg(wire(m)), lambda m: conv.pose_from_msg(
        wire(m))) if path == "msg" else (lambda m: conv.imu_from_cdr(serialize_message(m)),
                                         lambda m: conv.pose_from_cdr(serialize_message(m))))
    msg = _imu(rng)
    msg.angular_velocity.y = math.nan
    with pytest.raises(MessageError, match="angular_velocity") as err:
        imu_in(msg)
    assert err.value.reason == "nonfinite"
    msg = _imu(rng)
    msg.linear_acceleration_covariance[8] = math.inf
    with pytest.raises(MessageError, match="linear_acceleration_covariance") as err:
        imu_in(msg)
    assert err.value.reason == "nonfinite"
    msg = _imu(rng)
    msg.orientation.w = 0.0  # all-zero quaternion: "no orientation" is not a rotation
    with pytest.raises(MessageError, match="orientation: norm 0") as err:
        imu_in(msg)
    assert err.value.reason == "quaternion"
    msg = _imu(rng)
    msg.linear_acceleration.x = 1e300
    with pytest.raises(MessageError, match="linear_acceleration: \\|value\\|") as err:
        imu_in(msg)
    assert err.value.reason == "range"
    pose = conv.pose_to_msg(0.0, np.zeros(3), [1.0, 0, 0, 0], np.eye(6))
    pose.pose.pose.position.z = math.nan
    with pytest.raises(MessageError, match="position") as err:
        pose_in(pose)
    assert err.value.reason == "nonfinite"
    if path == "cdr":
        return
    odom = conv.odom_to_msg(0.0, np.zeros(3), [1.0, 0, 0, 0], np.zeros(3), np.zeros(3),
                            pose_cov=np.eye(6), twist_cov=np.eye(6))
    odom.twist.twist.angular.z = -math.inf
    with pytest.raises(MessageError, match="angular_velocity") as err:
        conv.odom_from_msg(wire(odom))
    assert err.value.reason == "nonfinite"
    clock = Clock(clock=Time(sec=0, nanosec=1_000_000_000))
    with pytest.raises(MessageError) as err:
        conv.clock_from_msg(clock)
    assert err.value.reason == "stamp"


# --- refusals on the way out: nodes never publish NaN ----------------------------------------

Z12, Z18, Q1 = np.zeros(12), np.zeros(18), np.array([1.0, 0, 0, 0])
I3, I6 = np.eye(3), np.eye(6)


def _nan_at(a, i=0, x=math.nan):
    a = np.array(a, dtype=float)
    a.flat[i] = x
    return a


OUTGOING = {
    "encoders.position": lambda: conv.encoders_to_msg(0.0, _nan_at(Z12), Z12, Z12),
    "encoders.effort": lambda: conv.encoders_to_msg(0.0, Z12, Z12, _nan_at(Z12, 5, math.inf)),
    "effort_command": lambda: conv.effort_command_to_msg(0.0, _nan_at(Z12, 11)),
    "coordinates.velocity": lambda: conv.coordinates_to_msg(0.0, Z18, _nan_at(Z18, 17)),
    "coordinates.effort": lambda: conv.coordinates_to_msg(
        0.0, effort=_nan_at(Z18, 2, -math.inf)),
    "imu.quat": lambda: conv.imu_to_msg(0.0, _nan_at(Q1, 3), np.zeros(3), np.zeros(3),
                                        orientation_cov=I3, angular_velocity_cov=I3,
                                        linear_acceleration_cov=I3),
    "imu.cov": lambda: conv.imu_to_msg(0.0, Q1, np.zeros(3), np.zeros(3),
                                       orientation_cov=I3, angular_velocity_cov=_nan_at(I3, 4),
                                       linear_acceleration_cov=I3),
    "pose.position": lambda: conv.pose_to_msg(0.0, _nan_at(np.zeros(3)), Q1, I6),
    "pose.cov": lambda: conv.pose_to_msg(0.0, np.zeros(3), Q1, _nan_at(I6, 35)),
    "odom.twist": lambda: conv.odom_to_msg(0.0, np.zeros(3), Q1, np.zeros(3),
                                           _nan_at(np.zeros(3), 1), pose_cov=I6, twist_cov=I6),
    "odom.twist_cov": lambda: conv.odom_to_msg(0.0, np.zeros(3), Q1, np.zeros(3), np.zeros(3),
                                               pose_cov=I6, twist_cov=_nan_at(I6, 7)),
    "diagnostics": lambda: conv.counters_to_msg(0.0, "n", {"rtf": math.nan}),
}


@pytest.mark.parametrize("case", list(OUTGOING))
def test_to_msg_refuses_nonfinite(case):
    with pytest.raises(MessageError, match="refusing to publish") as err:
        OUTGOING[case]()
    assert err.value.reason == "nonfinite"


def test_to_msg_refuses_bad_shapes_and_quaternions():
    with pytest.raises(MessageError, match=r"position: expected shape \(12,\), got \(18,\)"):
        conv.encoders_to_msg(0.0, Z18, Z12, Z12)
    with pytest.raises(MessageError, match=r"pose_cov: expected shape \(6, 6\)"):
        conv.pose_to_msg(0.0, np.zeros(3), Q1, np.eye(3))
    with pytest.raises(MessageError, match="norm 2 is not 1") as err:
        conv.pose_to_msg(0.0, np.zeros(3), 2 * Q1, I6)
    assert err.value.reason == "quaternion"
    with pytest.raises(MessageError, match="time must be finite") as err:
        conv.clock_to_msg(-1.0)
    assert err.value.reason == "stamp"


def test_message_error_reasons():
    assert {"nonfinite", "length", "unknown_name", "missing_name", "duplicate_name",
            "stamp"} <= REASONS
    e = MessageError("length", "x: expected 3", field="x")
    assert isinstance(e, ValueError) and e.reason == "length" and e.field == "x"
    with pytest.raises(ValueError, match="reason must be one of"):
        MessageError("bogus", "?")
