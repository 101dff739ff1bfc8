"""/robot/markers (issue 13): the robot's shapes from the MJCF, the conversion, the schedule."""
import math

import mujoco
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from tripod_common.errors import MessageError
from tripod_common.schedule import RateSchedule
from tripod_description import GEOM_KINDS, rpy_matrix
from tripod_msgs_py.markers import (
    ESTIMATE_ALPHA,
    MarkersConfig,
    estimate_markers,
    robot_markers_to_msg,
    truth_markers,
)
from tripod_scenario.scenario import ScenarioConfig

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def _posed(robot, rng):
    """A state away from the stance (base moved and tilted, every joint bent) and its data."""
    q = robot.stance_q() + rng.uniform(-0.2, 0.2, 18)
    data = robot.make_data()
    robot.set_state(data, q, np.zeros(18))
    return q, data


def _quat_matrix(quat_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=np.float64))
    return R.reshape(3, 3)


def test_geom_shapes_are_the_mjcf_geoms_placed_by_the_state(robot):
    q, data = _posed(robot, np.random.default_rng(1))
    shapes = robot.geom_shapes(data)
    robot_geoms = [g for g in range(robot.mj.ngeom) if robot.mj.geom_bodyid[g] != 0]
    assert len(shapes.names) == len(robot_geoms) == 17  # the floor is not the robot
    assert set(shapes.kinds) <= set(GEOM_KINDS.values())
    i = {n: k for k, n in enumerate(shapes.names)}
    # the base cylinder sits at the base position with the base orientation R = Rx Ry Rz
    np.testing.assert_allclose(shapes.pos[i["base"]], q[0:3], atol=1e-12)
    np.testing.assert_allclose(_quat_matrix(shapes.quat_wxyz[i["base"]]), rpy_matrix(q[3:6]),
                               atol=1e-12)
    np.testing.assert_allclose(shapes.size[i["base"]], (0.12, 0.03, 0.0))  # MJCF: r, half h
    # each foot sphere is centred on its foot site (the analytic FK agrees to rounding)
    centres = robot.feet_fk(q)
    for leg, c in zip(("leg1", "leg2", "leg3"), centres):
        np.testing.assert_allclose(shapes.pos[i[f"{leg}_foot"]], c, atol=1e-12)
        assert shapes.kinds[i[f"{leg}_foot"]] == "sphere"
        np.testing.assert_allclose(shapes.rgba[i[f"{leg}_foot"]], (0.1, 0.1, 0.1, 1.0))
    np.testing.assert_allclose(np.linalg.norm(shapes.quat_wxyz, axis=1), 1.0, atol=1e-12)


def test_marker_shapes_follow_the_geoms(robot):
    q, data = _posed(robot, np.random.default_rng(2))
    shapes = robot.geom_shapes(data)
    msg = robot_markers_to_msg(1.5, shapes, ns="truth")
    links = [m for m in msg.markers if m.ns == "truth/links"]
    assert len({m.id for m in links}) == len(links)  # ids unique within the namespace
    by_kind = {"sphere": Marker.SPHERE, "box": Marker.CUBE, "cylinder": Marker.CYLINDER,
               "capsule": Marker.CYLINDER}
    k = 0
    for kind, size, pos, quat in zip(shapes.kinds, shapes.size, shapes.pos, shapes.quat_wxyz):
        m = links[k]
        assert m.type == by_kind[kind] and m.header.frame_id == "world"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 500_000_000)
        np.testing.assert_array_equal([m.pose.position.x, m.pose.position.y, m.pose.position.z],
                                      pos)
        scale = [m.scale.x, m.scale.y, m.scale.z]
        want = {"sphere": [2 * size[0]] * 3, "box": 2 * size,
                "cylinder": [2 * size[0], 2 * size[0], 2 * size[1]],
                "capsule": [2 * size[0], 2 * size[0], 2 * size[1]]}[kind]
        np.testing.assert_allclose(scale, want, rtol=1e-15)
        k += 1
        if kind == "capsule":  # end caps at ±half-length on the geom's z axis
            caps = links[k]
            assert caps.type == Marker.SPHERE_LIST
            ends = np.array([[p.x, p.y, p.z] for p in caps.points])
            world = pos + ends @ _quat_matrix(quat).T
            tip = pos + _quat_matrix(quat)[:, 2] * size[1]
            np.testing.assert_allclose(world[1], tip, atol=1e-12)
            k += 1
    assert k == len(links)


def test_markers_refuse_nan_and_leave_a_reused_message_untouched(robot):
    q, data = _posed(robot, np.random.default_rng(3))
    shapes = robot.geom_shapes(data)
    com = robot.com(data)
    msg = robot_markers_to_msg(0.0, shapes, ns="truth", com=com)
    before = serialize_message(msg)
    bad = com.copy()
    bad[1] = math.nan
    with pytest.raises(MessageError, match="nonfinite") as err:
        robot_markers_to_msg(0.0, shapes, ns="truth", com=bad, out=msg)
    assert err.value.reason == "nonfinite"
    assert deserialize_message(serialize_message(msg), MarkerArray) == \
        deserialize_message(before, MarkerArray)
    with pytest.raises(MessageError, match="length"):
        robot_markers_to_msg(0.0, shapes, ns="truth", contact_points=np.zeros((2, 3)))


def test_reused_message_equals_a_fresh_one(robot):
    markers = truth_markers(robot, MarkersConfig(), square_xy=np.zeros((4, 2)))
    rng = np.random.default_rng(4)
    first = markers.to_msg(0.1, robot.stance_q())
    q, data = _posed(robot, rng)
    again = markers.to_msg(0.2, q)
    assert again is first  # refilled, nothing allocated
    fresh = robot_markers_to_msg(0.2, robot.geom_shapes(data), ns="truth",
                                 contact_points=robot.contact_points(data), com=robot.com(data),
                                 square_xy=np.zeros((4, 2)))
    assert again == fresh


def test_truth_overlays_and_estimate_copy(robot):
    scenario = ScenarioConfig()
    sq = scenario.square_corners_xy(robot.stance_q()[:2])
    np.testing.assert_allclose(sq, [[0.045, 0.045], [-0.045, 0.045], [-0.045, -0.045],
                                    [0.045, -0.045]])
    q, data = _posed(robot, np.random.default_rng(5))
    msg = truth_markers(robot, MarkersConfig(), square_xy=sq).to_msg(0.0, q)
    ns = {}
    for m in msg.markers:
        ns.setdefault(m.ns, []).append(m)
    feet = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                     for m in ns["truth/feet"]])
    np.testing.assert_array_equal(feet, robot.contact_points(data))
    tri = np.array([[p.x, p.y, p.z] for p in ns["truth/support"][0].points])
    np.testing.assert_array_equal(tri, np.vstack([feet, feet[:1]]))
    com = robot.com(data)
    c = ns["truth/com_projection"][0].pose.position
    assert (c.x, c.y, c.z) == (com[0], com[1], 0.0)
    square = np.array([[p.x, p.y, p.z] for p in ns["reference/square"][0].points])
    np.testing.assert_array_equal(square[:4, :2], sq)
    assert np.all(square[:, 2] == 0.0) and np.array_equal(square[0], square[-1])
    # the estimate: the robot alone, see-through
    est = estimate_markers(robot, MarkersConfig()).to_msg(0.0, q)
    assert {m.ns for m in est.markers} == {"estimate/links"}
    assert all(m.color.a == pytest.approx(ESTIMATE_ALPHA) for m in est.markers)
    assert truth_markers(robot, MarkersConfig(rate_hz=0.0), square_xy=sq) is None
    assert estimate_markers(robot, MarkersConfig(rate_hz=0.0)) is None
    with pytest.raises(ValueError, match="rate_hz must be a finite number >= 0"):
        MarkersConfig(rate_hz=-1.0)


def test_rate_schedule_on_sim_time():
    s = RateSchedule(30.0)
    stamps = np.arange(0, 1000) * 0.002  # 2 s of 500 Hz stamps
    due = [t for t in stamps if s.due(t)]
    # the first stamp at or after each k/30 s: 60 in 2 s, the first at t = 0
    assert len(due) == 60 and due[0] == 0.0
    k = np.arange(60)
    np.testing.assert_allclose(due, np.ceil(k / 30 / 0.002 - 1e-6) * 0.002, atol=1e-12)
    # a reset (time back to 0) starts the schedule over
    assert s.due(0.0) and not s.due(0.002)
    # a gap of several periods gives one sample, not a burst
    assert s.due(1.0) and not s.due(1.002)
    off = RateSchedule(0.0)
    assert not any(off.due(t) for t in stamps)
    with pytest.raises(ValueError, match="rate_hz"):
        RateSchedule(math.inf)


def test_marker_array_stamp_is_its_first_markers(robot):
    """The recorder's publish time of a MarkerArray (which has no header of its own)."""
    from tripod_msgs_py.cdr import cdr_leading_stamp_ns
    msg = truth_markers(robot, MarkersConfig(), square_xy=np.zeros((4, 2))).to_msg(
        12.345678901, robot.stance_q())
    assert cdr_leading_stamp_ns(serialize_message(msg), in_sequence=True) == 12_345_678_901
    with pytest.raises(ValueError, match="empty sequence"):
        cdr_leading_stamp_ns(serialize_message(MarkerArray()) + bytes(8), in_sequence=True)


@pytest.mark.parametrize("which", ["truth", "estimate"])
def test_the_bytes_the_nodes_publish_are_the_message_to_msg_builds(robot, which):
    """`RobotMarkers.to_cdr` (the poses written into the first message's bytes) reads back as
    `to_msg` of the same state and stamp, for states and stamps unlike the first's."""
    rng = np.random.default_rng(6)
    sq = rng.normal(size=(4, 2))

    def make():
        if which == "truth":
            return truth_markers(robot, MarkersConfig(), square_xy=sq)
        return estimate_markers(robot, MarkersConfig())
    fast, reference = make(), make()
    for k in range(4):
        q, _ = _posed(robot, rng)
        stamp = 0.002 * k + float(rng.uniform(0, 50))
        got = deserialize_message(fast.to_cdr(stamp, q), MarkerArray)
        assert got == reference.to_msg(stamp, q), k
    q[4] = np.nan
    with pytest.raises(MessageError, match="nonfinite"):
        fast.to_cdr(0.0, q)


def test_many_writers_in_one_process_each_find_their_own_layout(robot):
    """rclpy leaves a serialization's padding as its buffer held it, which may be an earlier
    writer's sentinels (in a test worker that had made other writers one found 34 stamps of
    25): writers of two layouts made one after the other each read back as `to_msg`."""
    rng = np.random.default_rng(7)
    for k in range(6):
        for make in (lambda: truth_markers(robot, MarkersConfig(), square_xy=np.zeros((4, 2))),
                     lambda: estimate_markers(robot, MarkersConfig())):
            fast, reference = make(), make()
            q, _ = _posed(robot, rng)
            got = deserialize_message(fast.to_cdr(0.5 + k, q), MarkerArray)
            assert got == reference.to_msg(0.5 + k, q), k
