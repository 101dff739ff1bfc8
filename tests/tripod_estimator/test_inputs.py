"""The estimator node's inputs (tripod_estimator.inputs, issue 30): CDR bytes of each sensor,
judged by their stamp before they are decoded, into the stream, in the registry's order.
Pure: the bytes are the contract's own conversions'."""
import numpy as np
import pytest

from tripod_common.errors import MessageError
from tripod_description import ACTUATED, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.inputs import SENSOR_INPUTS, SOURCES, EstimatorInputs
from tripod_estimator.stream import STAMP_MAX_FUTURE_S, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_msgs_py.names import ACTUATED_JOINTS
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_scenario.sensors import SENSOR_NAMES, WAITING

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

PERIOD_S = 0.002
Q0 = RobotModel.load().stance_q()
IMU_Z = np.array([1.0, 0, 0, 0, 0.1, 0.2, 0.3, 0.0, 0.0, 9.81])
POSE_Z = np.r_[Q0[:3], 1.0, 0.0, 0.0, 0.0]


def imu_cdr(t_s: float, z=IMU_Z) -> bytes:
    cov = np.eye(3) * 1e-4
    return conv.ImuOut(orientation_cov=cov, angular_velocity_cov=cov,
                       linear_acceleration_cov=cov).cdr(conv.s_to_stamp(t_s), z[:4], z[4:7], z[7:])


def pose_cdr(t_s: float) -> bytes:
    return conv.PoseOut(np.eye(6) * 1e-6).cdr(conv.s_to_stamp(t_s), POSE_Z[:3], POSE_Z[3:])


def joints_cdr(t_s: float) -> bytes:
    return conv.JointStateOut(ACTUATED_JOINTS).cdr(
        conv.s_to_stamp(t_s), position=Q0[ACTUATED], velocity=np.zeros(12), effort=np.zeros(12))


def raw_inputs(**kw) -> EstimatorInputs:
    return EstimatorInputs(SensorStream(None, Q0, control_period_s=PERIOD_S),
                           predict_ahead=kw.get("predict_ahead", True))


def test_the_subscriptions_follow_the_registry_waiting_sensors_first():
    """The order the node subscribes in is the registry's publish order (IMU and base pose
    before the encoders whose sample steps the filter), each on its contract topic; the
    sources checked for a second run are the clock and those topics."""
    assert [s.sensor for s in SENSOR_INPUTS] == list(SENSOR_NAMES)
    assert [s.topic for s in SENSOR_INPUTS] == [topics.SENSOR_TOPICS[n] for n in SENSOR_NAMES]
    assert [s.steps for s in SENSOR_INPUTS] == [False] * len(WAITING) + [True]
    assert SOURCES == (topics.CLOCK, *(s.topic for s in SENSOR_INPUTS))


def test_a_waiting_sample_is_decoded_into_the_stream_once():
    """Its values reach the stream's queue as sent; a copy of it is dropped and counted."""
    inputs = raw_inputs()
    assert inputs.sample("imu", imu_cdr(0.5))
    assert inputs.sample("base_pose", pose_cdr(0.5))
    (t_s, z), = inputs.stream.pending["imu"]
    assert t_s == 0.5
    np.testing.assert_array_equal(z, IMU_Z)
    np.testing.assert_array_equal(inputs.stream.pending["base_pose"][0][1], POSE_Z)
    assert not inputs.sample("imu", imu_cdr(0.5))  # the same stamp again: a copy
    assert inputs.stream.duplicate_samples == 1 and len(inputs.stream.pending["imu"]) == 1


def test_a_stamp_is_judged_against_the_clock_before_the_message_is_decoded():
    """With the sim clock at 1 s, a sample stamped beyond STAMP_MAX_FUTURE_S ahead is refused
    by its stamp, the bytes after it never read (a body cut short would otherwise fail to
    decode); without a clock (use_sim_time switched off) the same stamp is taken."""
    inputs = raw_inputs()
    inputs.clock(1.0)
    future = imu_cdr(1.0 + STAMP_MAX_FUTURE_S + 0.01)
    with pytest.raises(MessageError, match="stamp"):
        inputs.sample("imu", future[:24])
    class P:  # (rclpy's Parameter: name, value)
        def __init__(self, name, value):
            self.name, self.value = name, value
    inputs.parameters_set([P("use_sim_time", True), P("other", False)])
    assert inputs.now_s == 1.0
    inputs.parameters_set([P("use_sim_time", False)])
    assert inputs.now_s is None and inputs.sample("imu", future)


def test_an_encoder_sample_steps_the_filter_after_the_changes_are_taken():
    """``before`` runs once the sample is admitted, and only then; the step echoes the exact
    stamp; a re-sent sample filters nothing (estimate None); a stamp from the future runs
    nothing."""
    inputs = raw_inputs()
    calls = []
    inputs.clock(0.0)
    with pytest.raises(MessageError):
        inputs.joints(joints_cdr(STAMP_MAX_FUTURE_S + 0.01), before=lambda: calls.append(1))
    assert calls == []
    step = inputs.joints(joints_cdr(0.002), before=lambda: calls.append(2))
    assert calls == [2] and step.stamp_ns == 2_000_000 and step.warnings == ()
    np.testing.assert_array_equal(step.estimate.q[ACTUATED], Q0[ACTUATED])
    again = inputs.joints(joints_cdr(0.002), before=lambda: calls.append(3))
    assert again.estimate is None and calls == [2, 3]


def test_the_filters_recoveries_are_said_once_each():
    """The warnings of a step: each recovery counter of the filter that grew since the last
    step, once (the node logs them throttled)."""
    stream, _ = SensorStream.for_node(EstimatorConfig(), ScenarioConfig(), SensorSpec())
    inputs = EstimatorInputs(stream, predict_ahead=False)
    assert inputs.joints(joints_cdr(0.002), before=lambda: None).warnings == ()
    stream.ukf.status.reinitializations += 1
    stream.ukf.status.last_event = "test"
    step = inputs.joints(joints_cdr(0.004), before=lambda: None)
    assert step.warnings == ("UKF re-initialized from the sensors (1 so far): test",)
    assert inputs.joints(joints_cdr(0.006), before=lambda: None).warnings == ()


def test_a_command_is_decoded_only_when_the_stream_wants_it():
    """The raw pass-through predicts nothing: a command is judged by its stamp and neither
    ``before`` runs nor its body is read (cut short: no decode error)."""
    inputs = raw_inputs()
    data = conv.JointStateOut(ACTUATED_JOINTS).cdr(conv.s_to_stamp(0.002), effort=np.zeros(12))
    assert not inputs.command(data[:24], before=lambda: pytest.fail("before ran"))
    assert not inputs.stream.predict_held() and inputs.answered() is None


def test_the_answer_to_the_last_step_is_predicted_ahead_once():
    """With the UKF, a command stamped with the last step's stamp is decoded after
    ``before`` and predicts the coming period (`SensorStream.command`); another for the
    same step is decoded but not taken (one prediction a step)."""
    stream, _ = SensorStream.for_node(EstimatorConfig(), ScenarioConfig(), SensorSpec())
    inputs = EstimatorInputs(stream, predict_ahead=True)
    inputs.joints(joints_cdr(0.002), before=lambda: None)
    calls = []
    data = conv.JointStateOut(ACTUATED_JOINTS).cdr(conv.s_to_stamp(0.002), effort=np.ones(12))
    assert inputs.command(data, before=lambda: calls.append(1)) and calls == [1]
    assert stream.ukf._ahead  # the coming period predicted with it
    assert not inputs.command(data, before=lambda: calls.append(2)) and calls == [1, 2]
