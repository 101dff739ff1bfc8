"""The sensor registry (tripod_scenario.sensors.REGISTRY, issue 30): each sensor's sample
and noise layout and its place in a period's order, defined once and read by the simulator's
sampler and messages, the contract's topics and QoS, the estimator's R, gates and node, and
ClosedLoop."""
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
    assert [k for k, _ in sent] == ["imu", "base_pose", "encoders", "clock"]  # SENSORS, then clock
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


# --- issue 30: every consumer reads the one definition of each sensor --------------------
def test_every_consumer_takes_the_registrys_orders():
    """The simulator's publish order, its samples' fields, the filter's counters: each the
    registry's (a consumer that listed sensors by hand would drift from it; the gates:
    `test_r_and_the_gates_are_the_registrys_noise`, the estimator node's subscriptions:
    tests/tripod_estimator/test_inputs.py)."""
    from tripod_estimator.estimator import EstimatorStatus
    from tripod_scenario.sensors import REGISTRY, UPDATE_ORDER
    assert [name for name, _ in SimMessages(SensorSpec())._encode] == list(SENSOR_NAMES)
    assert [f.name for f in fields(Measurements)][1:] == [s.name for s in REGISTRY]
    assert tuple(EstimatorStatus().updates) == UPDATE_ORDER == tuple(EstimatorStatus().gated)


def test_each_sensor_topic_has_the_sensor_qos_and_the_simulator_as_its_producer():
    from tripod_msgs_py import qos
    from tripod_scenario.sensors import REGISTRY
    assert list(topics.SENSOR_TOPICS) == [s.name for s in REGISTRY]
    for topic in topics.SENSOR_TOPICS.values():
        assert qos.TOPIC_QOS[topic] == qos.SENSOR_QOS
        assert topics.PRODUCERS[topic] == "simulator"
        assert topic in topics.TOPIC_TYPES


def test_the_noise_layout_is_the_compiled_samplers():
    """tripod_sim.kernels' bias offsets are constants numba compiles in; the registry's noise
    layout must put each field's noise where they say (else the simulator would add one
    sensor's bias to another's reading). [24] encoders, IMU [3 + 3 + 3], pose [3 + 3]."""
    from tripod_scenario.sensors import noise_offsets
    from tripod_sim import kernels
    off = noise_offsets()
    assert (off["encoders", "position"], off["imu", "orientation"],
            off["imu", "angular_velocity"], off["base_pose", "position"],
            off["base_pose", "orientation"]) == (
        kernels.ENC, kernels.IMU_ORIENTATION, kernels.IMU_RATES, kernels.BASE_POSITION,
        kernels.BASE_ORIENTATION)
    assert (ENCODERS.noise_size, IMU.noise_size, BASE_POSE.noise_size) == (24, 9, 6)


SPEC = SensorSpec.from_dict({  # every value distinct: a field read for another shows
    "encoders": {"position_std_rad": 2e-3, "velocity_std_rad_s": 0.3,
                 "position_bias_std_rad": 1e-3, "velocity_bias_std_rad_s": 0.02},
    "imu": {"orientation_std_rad": 0.02, "gyro_std_rad_s": 0.007, "accel_std_m_s2": 0.04,
            "orientation_bias_std_rad": 0.003, "gyro_bias_std_rad_s": 0.004,
            "accel_bias_std_m_s2": 0.05},
    "base_pose": {"position_std_m": 3e-3, "orientation_std_rad": 6e-3,
                  "position_bias_std_m": 7e-4, "orientation_bias_std_rad": 8e-4}})


def test_the_sampler_draws_the_registrys_noise_in_its_order():
    """The simulator's white noise of each sensor is the registry's standard deviations over
    its noise layout, and its biases are drawn field by field in the registry's order: a
    seed's biases are what drawing them by hand in that order gives."""
    from tripod_description import RobotModel
    from tripod_sim.sensors import SensorSuite
    suite = SensorSuite(RobotModel.load(), SPEC, np.random.default_rng(7))
    np.testing.assert_array_equal(suite._noise_std[True, True, True], np.concatenate(
        [np.repeat([2e-3, 0.3], 12), np.repeat([0.02, 0.007, 0.04], 3),
         np.repeat([3e-3, 6e-3], 3)]))
    np.testing.assert_array_equal(suite._noise_std[False, True, False],
                                  IMU.noise_std(SPEC))
    rng = np.random.default_rng(7)
    by_hand = np.concatenate([rng.normal(0.0, s, n) for s, n in (
        (1e-3, 12), (0.02, 12), (0.003, 3), (0.004, 3), (0.05, 3), (7e-4, 3), (8e-4, 3))])
    np.testing.assert_array_equal(suite._bias, by_hand)
    np.testing.assert_array_equal(suite.imu_rate_bias, by_hand[27:33])
    np.testing.assert_array_equal(suite.base_orientation_bias, by_hand[36:39])


def test_r_and_the_gates_are_the_registrys_noise():
    """The filter's R is the specification's noise of each field its models read (the IMU's
    accelerometer is not), an r_* override replacing one; its gates have the dof of those
    fields' noise (a rotation: 3)."""
    from scipy.stats import chi2

    from tripod_description import RobotModel
    from tripod_estimator import step_kernels as steps
    from tripod_estimator.config import EstimatorConfig, MeasurementNoise
    from tripod_estimator.estimator import Estimator
    from tripod_scenario.sensors import REGISTRY
    by_name = {s.name: s for s in REGISTRY}
    for sensor, field_name in MeasurementNoise.OF.values():  # each a field of the registry
        by_name[sensor].field(field_name)
    r_fields = {f.name for f in fields(EstimatorConfig) if f.name.startswith("r_")}
    assert r_fields == {"r_" + name for name in MeasurementNoise.OF}
    assert list(MeasurementNoise.OF) == [f.name for f in fields(MeasurementNoise)]
    n = EstimatorConfig().noise(SPEC)
    np.testing.assert_array_equal(n.std("encoders"), ENCODERS.noise_std(SPEC))
    np.testing.assert_array_equal(n.std("base_pose"), BASE_POSE.noise_std(SPEC))
    np.testing.assert_array_equal(n.std("imu"), IMU.noise_std(SPEC)[:6])  # no accelerometer
    assert EstimatorConfig(r_imu_gyro_rad_s=0.5).noise(SPEC).imu_gyro_rad_s == 0.5
    est = Estimator(RobotModel.load(), EstimatorConfig(), SPEC)
    np.testing.assert_array_equal(est._R_enc, np.diag(ENCODERS.noise_std(SPEC) ** 2))
    x = est.x  # at the stance: roll = pitch = 0, where the IMU's R is diagonal
    _, R = steps.imu_measurement(x, np.r_[1.0, np.zeros(9)], n.imu_orientation_rad,
                                 n.imu_gyro_rad_s)
    np.testing.assert_allclose(np.diag(R)[3:], 0.007 ** 2, rtol=0)
    assert {k: MeasurementNoise.dof(k) for k in est._gate} == {
        "encoders": 24, "imu": 6, "base_pose": 6}
    assert est._gate["imu"] == float(chi2.isf(EstimatorConfig().gate_probability, 6))


def test_a_sensor_added_to_a_copy_of_the_registry_takes_its_place_in_every_order():
    """A magnetometer appended to a copy of the registry: it waits, so it is published and
    subscribed before the encoders and updated after them; its noise follows the others'
    (their layout, hence a seed's draws for them, unchanged); a second sensor that steps is
    refused."""
    from tripod_scenario.sensors import (
        REGISTRY,
        Field,
        SensorDef,
        noise_offsets,
        publish_order,
        update_order,
    )
    mag = SensorDef("magnetometer", (Field("field", 3, "T, base frame", "field_std_t",
                                           "field_bias_std_t"),))
    registry = REGISTRY + (mag,)
    assert [s.name for s in publish_order(registry)] == [
        "imu", "base_pose", "magnetometer", "encoders"]
    assert update_order(registry) == ("encoders", "imu", "base_pose", "magnetometer")
    off = noise_offsets(registry)
    assert {k: v for k, v in off.items() if k[0] != "magnetometer"} == noise_offsets()
    assert off["magnetometer", "field"] == 39
    with pytest.raises(ValueError, match="exactly one sensor that steps"):
        publish_order(registry + (SensorDef("odometer", mag.fields, steps=True),))


def test_each_sensors_message_is_what_its_conversion_class_writes_byte_for_byte():
    """The simulator's messages come from the contract's writer of each sensor
    (`conv.SAMPLE_TO_CDR`, made from the specification's noise): the very bytes the message
    classes write with the covariances of the specification, each field from its slice of
    the sample; a sample of another length is refused, naming the sensor."""
    imu = np.array([0.6, 0.8, 0, 0, 0.1, 0.2, 0.3, 0.4, 0.5, 9.81])
    pose = np.array([0.1, 0.2, 0.11, 0.0, 0.6, 0.8, 0])
    enc, tau = np.arange(24.0) * 0.01, np.arange(12.0)
    stamp, sent = SimMessages(SPEC).measurements(
        Measurements(0.5, encoders=enc, imu=imu, base_pose=pose), tau)
    sent = dict(sent)
    eye = np.eye(3)
    assert sent["imu"] == conv.ImuOut(
        orientation_cov=eye * 0.02 ** 2, angular_velocity_cov=eye * 0.007 ** 2,
        linear_acceleration_cov=eye * 0.04 ** 2).cdr(stamp, imu[:4], imu[4:7], imu[7:])
    assert sent["base_pose"] == conv.PoseOut(np.diag([3e-3 ** 2] * 3 + [6e-3 ** 2] * 3)).cdr(
        stamp, pose[:3], pose[3:])
    from tripod_msgs_py.names import ACTUATED_JOINTS
    assert sent["encoders"] == conv.JointStateOut(ACTUATED_JOINTS).cdr(
        stamp, position=enc[:12], velocity=enc[12:], effort=tau)
    assert set(conv.SAMPLE_TO_CDR) == set(SENSOR_NAMES)
    for sensor in SENSORS:
        write = conv.SAMPLE_TO_CDR[sensor.name](*[1.0] * len(sensor.fields))
        with pytest.raises(ValueError, match=f"{sensor.name}: expected a sample of "
                                             f"{sensor.size}, got {sensor.size - 1}"):
            write(stamp, np.zeros(sensor.size - 1), tau)


def test_each_noise_parameter_of_a_section_is_read_by_exactly_one_field():
    """Every standard deviation of a sensor's SensorSpec section is some field's noise or
    bias, once, and each field names two of them: a parameter of noise.yaml no field reads
    (silently ignored by the simulator and R) or a field naming a typo would fail here."""
    from tripod_scenario.sensors import REGISTRY
    spec = SensorSpec()
    for sensor in REGISTRY:
        section = sensor.section(spec)
        named = [n for f in sensor.fields for n in (f.noise, f.bias)]
        stds = [f.name for f in fields(section) if f.name not in ("rate_hz", "enabled")]
        assert sorted(named) == sorted(stds), sensor.name
        assert sensor.rate_hz(spec) > 0 and sensor.enabled(spec) is True
    assert not BASE_POSE.enabled(spec.without_base_pose())
