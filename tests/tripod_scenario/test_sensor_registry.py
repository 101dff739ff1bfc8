"""The sensor registry (tripod_scenario.sensors.SENSORS, issue 30): each sensor's sample
layout and the order of a period's samples, defined once and read by the simulator, the
contract, the estimator node and ClosedLoop."""
from dataclasses import fields

import numpy as np
import pytest

from tripod_description import NU
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_scenario import SENSORS, SensorSpec
from tripod_scenario.sensors import BASE_POSE, ENCODERS, IMU, SENSOR_NAMES
from tripod_sim.sensors import Measurements
from tripod_sim.sim_messages import SimMessages

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def test_the_layouts_are_the_documented_vectors():
    """[24], [10], [7] (tripod_sim.sensors' module docstring), each field where the
    estimator's measurement models read it."""
    assert (ENCODERS.size, IMU.size, BASE_POSE.size) == (2 * NU, 10, 7)
    assert ENCODERS.slice("velocity") == slice(12, 24)
    assert IMU.slices == (slice(0, 4), slice(4, 7), slice(7, 10))
    assert BASE_POSE.slices == (slice(0, 3), slice(3, 7))
    for sensor in SENSORS:  # contiguous, in order, covering the vector
        assert [s.start for s in sensor.slices] == [0] + [s.stop for s in sensor.slices[:-1]]
        assert sensor.slices[-1].stop == sensor.size


def test_split_gives_views_of_the_fields_and_refuses_a_wrong_length():
    z = np.arange(10.0)
    quat, gyro, accel = IMU.split(z)
    np.testing.assert_array_equal(gyro, z[4:7])
    assert np.shares_memory(quat, z)  # views: nothing copied on the hot path
    with pytest.raises(ValueError, match="imu: expected a sample of 10, got 7"):
        IMU.split(np.zeros(7))
    with pytest.raises(ValueError, match="no field 'gyro'"):
        IMU.slice("gyro")


def test_every_sensor_is_named_alike_in_spec_samples_topics_and_decoders():
    """One name per sensor: its noise in SensorSpec, its sample in Measurements, its topic in
    the contract; the sensors that wait have a decoder, the one that steps is last."""
    assert {f.name for f in fields(SensorSpec)} == set(SENSOR_NAMES)
    assert [f.name for f in fields(Measurements)][1:] == ["encoders", "imu", "base_pose"]
    assert set(SENSOR_NAMES) <= {f.name for f in fields(Measurements)}
    assert set(topics.SENSOR_TOPICS) == set(SENSOR_NAMES)
    assert [s.steps for s in SENSORS] == [False] * (len(SENSORS) - 1) + [True]
    assert set(conv.SAMPLE_FROM_CDR) == {s.name for s in SENSORS if not s.steps}


def test_the_simulator_publishes_in_the_registrys_order_what_the_layout_says():
    out = SimMessages(SensorSpec())
    imu = np.array([1.0, 0, 0, 0, 0.1, 0.2, 0.3, 0.0, 0.0, 9.81])
    pose = np.array([0.1, 0.2, 0.11, 1.0, 0, 0, 0])
    enc = np.arange(24.0) * 0.01
    _, sent = out.measurements(Measurements(0.5, encoders=enc, imu=imu, base_pose=pose),
                               np.zeros(NU))
    assert [k for k, _ in sent] == ["imu", "pose", "joints", "clock"]  # SENSORS, then clock
    t_s, z = conv.SAMPLE_FROM_CDR["imu"](sent[0][1])
    np.testing.assert_array_equal(z[IMU.slice("angular_velocity")], imu[4:7])
    t_s, z, _ = conv.encoder_measurement_from_cdr(sent[2][1])
    np.testing.assert_array_equal(z, enc)
    np.testing.assert_array_equal(conv.SAMPLE_FROM_CDR["base_pose"](sent[1][1])[1], pose)


def test_the_filter_updates_in_the_registrys_order_with_a_model_per_sensor():
    """The estimator steps on the encoders and then updates on the samples that waited, in
    SENSORS' order; each sensor's measurement model is update_<name> (the UKF's and the raw
    pass-through's), and the stream keeps a queue per waiting sensor."""
    from tripod_estimator.estimator import Estimator
    from tripod_estimator.passthrough import RawStateAssembler
    from tripod_estimator.stream import SensorStream
    from tripod_scenario.sensors import UPDATE_ORDER, WAITING
    assert UPDATE_ORDER == ("encoders", "imu", "base_pose") and WAITING == ("imu", "base_pose")
    for name in UPDATE_ORDER:
        assert callable(getattr(Estimator, f"update_{name}"))
        assert callable(getattr(RawStateAssembler, f"update_{name}"))
    stream = SensorStream(None, np.zeros(18), control_period_s=0.002)
    assert tuple(stream.pending) == WAITING == tuple(stream.late_samples)
