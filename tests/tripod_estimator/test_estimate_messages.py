"""estimator_node's outgoing messages and diagnostics without ROS (estimate_messages.py,
status.node_status, config.live_noise, SensorStream.for_node)."""
import mujoco
import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from tripod_common.errors import MessageError
from tripod_common.quaternions import quat_multiply
from tripod_description import RobotModel, rpy_matrix
from tripod_estimator.config import NOISE_PARAMETERS, EstimatorConfig, live_noise
from tripod_estimator.estimate_messages import EstimateMessages
from tripod_estimator.odometry import quat_from_rpy
from tripod_estimator.rotations import body_rate_matrix
from tripod_estimator.status import estimator_status, node_status
from tripod_estimator.stream import Estimate, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py.conversions import BASE_FRAME, WORLD_FRAME
from tripod_msgs_py.markers import MarkersConfig
from tripod_scenario import ScenarioConfig, SensorSpec

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _estimate(robot, t_s=0.0):
    return Estimate(t_s, robot.stance_q(), np.zeros(18))


def test_the_answer_echoes_its_stamp_and_is_repeated_until_forgotten(robot):
    out = EstimateMessages(robot, MarkersConfig(rate_hz=0.0))
    assert out.markers is None and out.state() is None and out.odometry() is None
    est = _estimate(robot)
    out.answer(1_234_567_891, est)  # 1.234567891 s: whole nanoseconds, echoed exactly
    state = out.state()
    read = conv.coordinates_from_cdr(state)
    assert read.t_s == 1_234_567_891 * 1e-9
    np.testing.assert_array_equal(read.position, est.q)
    assert out.state() == state  # a re-sent sample: the same answer
    out.forget()
    assert out.state() is None and out.odometry() is None


def test_the_odometry_bytes_are_the_message_of_the_estimates_pose_and_body_twist(robot):
    """/estimator/odom's CDR is what rclpy serializes of the Odometry of the estimate: the
    position, the orientation of rpy, the twist in the base frame (v_b = Rᵀ ṗ, ω_b = E ṙpy),
    and the twist covariance mapped by the same J = diag(Rᵀ, E)."""
    out = EstimateMessages(robot, MarkersConfig(rate_hz=0.0))
    rng = np.random.default_rng(3)
    q, qd = robot.stance_q().copy(), rng.normal(size=18)
    q[3:6] = (0.1, -0.2, 0.7)
    a = rng.normal(size=(6, 6))
    pose_cov, twist_cov = a @ a.T, a.T @ a
    out.answer(0, Estimate(0.25, q, qd, pose_cov, twist_cov))
    msg = deserialize_message(out.odometry(), Odometry)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 250_000_000)
    assert (msg.header.frame_id, msg.child_frame_id) == (WORLD_FRAME, BASE_FRAME)
    R, E = rpy_matrix(q[3:6]), body_rate_matrix(q[3:6])
    o = msg.pose.pose.orientation
    # the quaternion's rotation is R = Rx Ry Rz of rpy (to rounding: 1e-15 on unit entries)
    R_of_quat = np.zeros(9)
    mujoco.mju_quat2Mat(R_of_quat, np.array([o.w, o.x, o.y, o.z]))
    np.testing.assert_allclose(R_of_quat.reshape(3, 3), R, atol=1e-15)
    p, v, w = msg.pose.pose.position, msg.twist.twist.linear, msg.twist.twist.angular
    np.testing.assert_array_equal([p.x, p.y, p.z], q[:3])
    np.testing.assert_array_equal([v.x, v.y, v.z], R.T @ qd[:3])
    np.testing.assert_array_equal([w.x, w.y, w.z], E @ qd[3:6])
    np.testing.assert_array_equal(np.reshape(msg.pose.covariance, (6, 6)), pose_cov)
    J = np.zeros((6, 6))
    J[:3, :3], J[3:, 3:] = R.T, E
    np.testing.assert_array_equal(np.reshape(msg.twist.covariance, (6, 6)),
                                  J @ twist_cov @ J.T)
    out.answer(0, Estimate(0.25, q, qd))  # no covariance (raw pass-through): a large one
    msg = deserialize_message(out.odometry(), Odometry)
    assert np.reshape(msg.twist.covariance, (6, 6))[5, 5] == 1e6


def test_a_non_finite_estimate_is_refused_not_published(robot):
    out = EstimateMessages(robot, MarkersConfig(rate_hz=0.0))
    q = robot.stance_q().copy()
    q[5] = np.nan
    out.answer(0, Estimate(0.0, q, np.zeros(18)))
    with pytest.raises(MessageError):
        out.state()
    with pytest.raises(MessageError):
        out.odometry()


def test_markers_when_due_and_wanted_the_schedule_moving_either_way(robot):
    out = EstimateMessages(robot, MarkersConfig(rate_hz=100.0))
    asked = []

    def nobody():
        asked.append(True)
        return 0
    assert out.markers_due(_estimate(robot, 0.0), wanted=nobody) is None and asked
    # due at 0 (taken, though nobody wanted it), next due at 0.01 s: none at 0.002 s
    assert out.markers_due(_estimate(robot, 0.002), wanted=lambda: 1) is None
    assert out.markers_due(_estimate(robot, 0.01), wanted=lambda: 1) is not None


def test_the_node_status_adds_the_shells_counters_and_a_second_source():
    stream, robot = SensorStream.for_node(EstimatorConfig(enabled=False), ScenarioConfig(),
                                          SensorSpec())
    assert stream.ukf is None and robot.mj.nq == 18
    values, level, message, stamp = node_status(stream, None, {"rejected_messages": 2})
    assert values == {**estimator_status(stream, None)[0], "rejected_messages": 2}
    assert (level, message, stamp) == (conv.DIAG_OK, "", 0.0)  # no step yet: stamp 0
    _, level, message, _ = node_status(stream, None, {}, second_source="/imu: 2 publishers")
    assert (level, message) == (conv.DIAG_ERROR, "/imu: 2 publishers")


def test_only_the_noise_is_live_and_nothing_with_the_filter_disabled():
    assert live_noise(True)[0] == NOISE_PARAMETERS and "q_*" in live_noise(True)[1]
    assert live_noise(False) == (frozenset(), "the UKF is disabled: nothing is live")


def test_quat_from_rpy_is_the_product_of_the_three_half_angle_quaternions():
    """The written-out product equals qx ⊗ qy ⊗ qz by `quat_multiply` exactly: the terms it
    leaves out are products with zero (so only a zero's sign could differ)."""
    rng = np.random.default_rng(5)
    for rpy in rng.uniform(-np.pi, np.pi, size=(200, 3)):
        r, p, y = 0.5 * rpy
        qx, qy = [np.cos(r), np.sin(r), 0, 0], [np.cos(p), 0, np.sin(p), 0]
        want = quat_multiply(quat_multiply(qx, qy), [np.cos(y), 0, 0, np.sin(y)])
        np.testing.assert_array_equal(quat_from_rpy(rpy), want)
