"""estimator_node's outgoing messages and diagnostics without ROS (estimate_messages.py,
status.node_status, config.live_noise, SensorStream.for_node)."""
import numpy as np
import pytest

from tripod_common.errors import MessageError
from tripod_description import RobotModel
from tripod_estimator.config import NOISE_PARAMETERS, EstimatorConfig, live_noise
from tripod_estimator.estimate_messages import EstimateMessages
from tripod_estimator.status import estimator_status, node_status
from tripod_estimator.stream import Estimate, SensorStream
from tripod_msgs_py import conversions as conv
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
    assert out.markers is None and out.messages(odom=True) is None  # nothing answered yet
    est = _estimate(robot)
    out.answer(1_234_567_891, est)  # 1.234567891 s: whole nanoseconds, echoed exactly
    state, odom = out.messages(odom=False)
    assert odom is None
    read = conv.coordinates_from_cdr(state)
    assert read.t_s == 1_234_567_891 * 1e-9
    np.testing.assert_array_equal(read.position, est.q)
    assert out.messages(odom=False)[0] == state  # a re-sent sample: the same answer
    assert out.messages(odom=True)[1].pose.pose.position.z == pytest.approx(est.q[2])
    out.forget()
    assert out.messages(odom=True) is None


def test_a_non_finite_estimate_is_refused_not_published(robot):
    out = EstimateMessages(robot, MarkersConfig(rate_hz=0.0))
    q = robot.stance_q().copy()
    q[5] = np.nan
    out.answer(0, Estimate(0.0, q, np.zeros(18)))
    with pytest.raises(MessageError):
        out.messages(odom=False)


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
