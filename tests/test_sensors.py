"""Sensor models of tripod_sim.sensors (issue 4): noise statistics, bias, seeds, rates, IMU."""
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tripod_common.quaternions import quat_multiply
from tripod_scenario.sensors import BasePoseNoise, EncoderNoise, SensorSpec
from tripod_sim.plant import Plant
from tripod_sim.sensors import SensorSuite

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

CONFIG = Path(__file__).resolve().parents[1] / "config" / "noise.yaml"


@pytest.fixture(scope="module")
def plant(robot):
    p = Plant(robot)
    q = robot.stance_q()
    q[3:6] = [0.05, -0.04, 0.3]  # a tilted, turned base so that frames matter
    qd = np.zeros(18)
    qd[3:6] = [0.2, -0.1, 0.4]
    qd[6:] = np.linspace(-0.5, 0.5, 12)
    p.reset(q, qd)
    return p


def _rotvec_between(q_true, q_meas):
    """Base-frame rotation vector δθ with q_meas = q_true ⊗ exp(δθ/2) (small angles)."""
    conj = q_true * np.array([1.0, -1.0, -1.0, -1.0])
    d = quat_multiply(conj, q_meas)
    d *= np.sign(d[..., :1])
    return 2.0 * d[..., 1:]


def test_noise_yaml_holds_the_defaults():
    # config/noise.yaml documents the defaults: a drift between the two would be a silent change
    assert SensorSpec.from_yaml(CONFIG) == SensorSpec()


def test_bad_parameters_name_themselves():
    with pytest.raises(ValueError, match="encoders.position_std_rad"):
        EncoderNoise(position_std_rad=-1.0)
    with pytest.raises(ValueError, match="imu.rate_hz"):
        SensorSpec.from_dict({"imu": {"rate_hz": 0.0}})
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) sensors.encoders.position_std"):
        SensorSpec.from_dict({"encoders": {"position_std": 1e-3}})


def test_encoder_noise_has_the_configured_mean_and_std(robot, plant):
    cfg = SensorSpec()
    suite = SensorSuite(robot, cfg, np.random.default_rng(3))
    z = np.array([suite.encoders(plant) for _ in range(4000)])
    truth = np.concatenate([plant.q[6:], plant.qd[6:]])
    std = np.repeat([cfg.encoders.position_std_rad, cfg.encoders.velocity_std_rad_s], 12)
    # mean within 5 standard errors; sample std of 4000 draws within 6 % (≈ 5 standard errors)
    np.testing.assert_array_less(np.abs(z.mean(0) - truth), 5 * std / np.sqrt(len(z)))
    np.testing.assert_allclose(z.std(0), std, rtol=0.06)


def test_bias_is_constant_and_seeded(robot, plant):
    cfg = replace(SensorSpec(), encoders=EncoderNoise(position_bias_std_rad=0.01))
    a = SensorSuite(robot, cfg, np.random.default_rng(5))
    b = SensorSuite(robot, cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(a.encoder_bias, b.encoder_bias)
    assert np.abs(a.encoder_bias[:12]).max() > 1e-4  # drawn, not zero
    z = np.array([a.encoders(plant) for _ in range(2000)])
    # the mean offset is the bias (noise std 1e-3 over 2000 samples: 2.2e-5 standard error)
    np.testing.assert_allclose(z.mean(0)[:12] - plant.q[6:], a.encoder_bias[:12], atol=1.2e-4)


def test_same_seed_same_measurements_other_seed_other(robot, plant):
    runs = []
    for seed in (11, 11, 12):
        s = SensorSuite(robot, SensorSpec(), np.random.default_rng(seed))
        runs.append(np.concatenate([s.encoders(plant), s.imu(plant), s.base_pose(plant)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 0


def test_rates_and_disabled_base_pose(robot):
    p = Plant(robot)
    counts = {"encoders": 0, "imu": 0, "base_pose": 0}
    suite = SensorSuite(robot, SensorSpec(), np.random.default_rng(0))
    tau = np.zeros(12)
    for i in range(101):  # sampled at t = 0, 0.002, ..., 0.2
        if i:
            p.step(tau)
        m = suite.sample(p)
        for k in counts:
            counts[k] += getattr(m, k) is not None
    # 500 Hz, 250 Hz, 100 Hz on [0, 0.2] s, both ends included
    assert counts == {"encoders": 101, "imu": 51, "base_pose": 21}
    off = replace(SensorSpec(), base_pose=BasePoseNoise(enabled=False))
    suite = SensorSuite(robot, off, np.random.default_rng(0))
    assert all(suite.sample(p).base_pose is None for _ in range(5))


def test_imu_truth_matches_the_base_frame(robot, plant):
    suite = SensorSuite(robot, SensorSpec(), np.random.default_rng(0))
    z = suite.imu_truth(plant)
    d = robot.make_data()
    robot.set_state(d, plant.q, plant.qd)
    quat = d.xquat[robot.mj.body("base").id]
    np.testing.assert_allclose(z[:4], quat * np.sign(quat[0]), atol=1e-12)
    # gyro: the base's angular velocity expressed in the base frame
    w = np.zeros(6)
    mujoco.mj_objectVelocity(robot.mj, d, mujoco.mjtObj.mjOBJ_BODY,
                             robot.mj.body("base").id, w, 1)
    np.testing.assert_allclose(z[4:7], w[:3], atol=1e-12)


def test_accelerometer_reads_gravity_at_rest(robot):
    p = Plant(robot)
    qs = robot.stance_q()
    for _ in range(500):  # 1 s standing on a joint PD: settled (at the keyframe it would fall)
        p.step(80.0 * (qs[6:] - p.q[6:]) - 2.0 * p.qd[6:])
    suite = SensorSuite(robot, SensorSpec(), np.random.default_rng(0))
    z = suite.imu_truth(p)
    # specific force +g along the base z axis; a settled stance is within 5e-2 m/s² of rest
    np.testing.assert_allclose(z[7:10], [0.0, 0.0, 9.81], atol=5e-2)


def test_orientation_noise_is_a_base_frame_rotation_of_the_configured_std(robot, plant):
    cfg = SensorSpec()
    suite = SensorSuite(robot, cfg, np.random.default_rng(9))
    truth = suite.imu_truth(plant)[:4]
    zs = np.array([suite.imu(plant)[:4] for _ in range(3000)])
    np.testing.assert_allclose(np.linalg.norm(zs, axis=1), 1.0, atol=1e-12)
    dtheta = _rotvec_between(truth, zs)
    # per-axis std within 7 % (3000 samples), mean ~ 0
    np.testing.assert_allclose(dtheta.std(0), cfg.imu.orientation_std_rad, rtol=0.07)
    np.testing.assert_array_less(np.abs(dtheta.mean(0)), 5 * cfg.imu.orientation_std_rad / 50)
