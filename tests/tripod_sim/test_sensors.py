"""Sensor models of tripod_sim.sensors (issue 4): noise statistics, bias, seeds, rates, IMU.

tripod_sim.sensors: quaternion algebra against MuJoCo, the hemisphere of measured
orientations, the bias draws and the IMU's rate noise, with tolerances from sample counts.

tripod_sim.sensors: the base pose sensor's statistics and frame, and sampling on a given clock.

The truth each test compares with comes from MuJoCo (the base body's world pose), not from the
sensor code; tolerances are derived from the sample counts.
"""
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tripod_common.quaternions import quat_from_rotvec, quat_multiply
from tripod_scenario.sensors import BasePoseNoise, EncoderNoise, ImuNoise, SensorSpec
from tripod_sim.plant import Plant
from tripod_sim.sensors import SensorSuite

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


CONFIG = Path(__file__).resolve().parents[2] / "config" / "noise.yaml"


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


def _unit_quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quat_multiply_is_mujocos_hamilton_product():
    rng = np.random.default_rng(0)
    a, b = _unit_quats(rng, 6), _unit_quats(rng, 6)
    b[0] = [0.3, -0.2, 0.5, 0.1]  # not unit: the product is bilinear, no normalisation
    out = quat_multiply(a, b)
    assert out.shape == (6, 4)
    for i in range(6):
        ref = np.zeros(4)
        mujoco.mju_mulQuat(ref, a[i], b[i])
        np.testing.assert_allclose(out[i], ref, atol=1e-15)
    np.testing.assert_allclose(quat_multiply(a[2], b[2]), out[2], atol=0)  # a single pair


def test_the_noise_rotation_of_one_quaternion_is_the_batched_algebra():
    # _perturb_quat writes quat ⊗ exp(v/2) out for one quaternion (issue 10): it must equal
    # MuJoCo's product of the axis-angle quaternion, normalized, w >= 0, for rotations from
    # the series branch (|v| < 1e-8: exp(v/2) = (1, v/2) to double precision) to nearly π
    from tripod_sim.sensors import _perturb_quat
    rng = np.random.default_rng(3)
    for angle in (0.0, 1e-9, 1e-4, 0.3, 1.0, 2.0, 3.1):
        q = _unit_quats(rng, 1)[0]
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        v = axis * angle
        e = np.zeros(4)
        if angle > 0:
            mujoco.mju_axisAngle2Quat(e, axis, angle)
        else:
            e[0] = 1.0
        ref = np.zeros(4)
        mujoco.mju_mulQuat(ref, q, e)
        ref /= np.linalg.norm(ref)
        ref = ref if ref[0] >= 0 else -ref
        # rounding of a few products of unit numbers: 1e-15 (measured below 3e-16)
        np.testing.assert_allclose(_perturb_quat(q, v), ref, rtol=0, atol=1e-15,
                                   err_msg=str(angle))


def test_quat_from_rotvec_is_the_exponential_map():
    # exp(v/2) = (cos(|v|/2), sin(|v|/2) v/|v|), MuJoCo's axis-angle quaternion; a batch of
    # rows is converted row by row (each with its own angle), including a zero row
    rng = np.random.default_rng(1)
    axes = rng.standard_normal((5, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([1e-6, 0.3, 0.9, 2.5, 3.1])
    v = axes * angles[:, None]
    batch = np.vstack([v, np.zeros(3)])
    out = quat_from_rotvec(batch)
    assert out.shape == (6, 4)
    for i in range(5):
        ref = np.zeros(4)
        mujoco.mju_axisAngle2Quat(ref, axes[i], angles[i])
        np.testing.assert_allclose(out[i], ref, atol=1e-15)
        np.testing.assert_allclose(quat_from_rotvec(v[i]), ref, atol=1e-15)
    np.testing.assert_array_equal(out[5], [1.0, 0.0, 0.0, 0.0])
    # below 1e-8 rad the series sin(a/2)/a = 1/2 − a²/48 is 1/2 to double precision
    tiny = np.array([3e-10, -1e-10, 2e-10])
    np.testing.assert_allclose(quat_from_rotvec(tiny), [1.0, *(0.5 * tiny)], rtol=0, atol=1e-25)


@pytest.fixture(scope="module")
def turned_plant(robot):
    # yaw just short of π: the true quaternion's w is cos(π/2 − 0.002) = 0.002, so noise of
    # 0.01 rad rotates many samples past w = 0
    p = Plant(robot)
    q = robot.stance_q()
    q[3:6] = [0.0, 0.0, np.pi - 0.004]
    p.reset(q, np.zeros(18))
    return p


def test_measured_orientations_keep_w_nonnegative_across_the_seam(robot, turned_plant):
    suite = SensorSuite(robot, SensorSpec(), np.random.default_rng(5))
    truth = suite.imu_truth(turned_plant)[:4]
    zs = np.array([suite.imu(turned_plant)[:4] for _ in range(400)])
    poses = np.array([suite.base_pose(turned_plant)[3:] for _ in range(400)])
    for q in (zs, poses):
        assert np.all(q[:, 0] >= 0)
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # the same rotations as q_true ⊗ exp(δθ/2): small δθ whichever sign the truth has
    assert np.abs(_rotvec_between(truth, zs)).max() < 0.06  # 6σ of 0.01 rad
    # at the seam indeed: w_true = 0.002 ≪ σ, so without the flip about half would have w < 0
    assert abs(truth[0]) < 0.003


BIAS = SensorSpec(
    encoders=EncoderNoise(position_bias_std_rad=0.01, velocity_bias_std_rad_s=0.2),
    imu=ImuNoise(orientation_bias_std_rad=0.02, gyro_bias_std_rad_s=0.03,
                 accel_bias_std_m_s2=0.4),
    base_pose=BasePoseNoise(position_bias_std_m=0.05, orientation_bias_std_rad=0.06))


def test_biases_are_drawn_per_axis_from_zero_mean_normals_of_the_configured_std(robot):
    n = 300  # seeds: a mean within 5σ/√n = 0.29σ, a std within 25 % (standard error 4 %)
    draws = {k: [] for k in ("encoder_bias", "imu_orientation_bias", "imu_rate_bias",
                             "base_position_bias", "base_orientation_bias")}
    for seed in range(n):
        suite = SensorSuite(robot, BIAS, np.random.default_rng(seed))
        for k in draws:
            draws[k].append(getattr(suite, k))
    std = {"encoder_bias": np.repeat([0.01, 0.2], 12), "imu_orientation_bias": np.full(3, 0.02),
           "imu_rate_bias": np.repeat([0.03, 0.4], 3), "base_position_bias": np.full(3, 0.05),
           "base_orientation_bias": np.full(3, 0.06)}
    for k, d in draws.items():
        d = np.array(d)
        assert d.shape == (n, len(std[k])), k
        np.testing.assert_array_less(np.abs(d.mean(0)), 5 * std[k] / np.sqrt(n), err_msg=k)
        np.testing.assert_allclose(d.std(0), std[k], rtol=0.25, err_msg=k)
        # one draw per axis: the axes of a suite are not copies of one number
        assert np.all(np.ptp(d / std[k], axis=1) > 0), k


def test_imu_rates_carry_the_bias_and_white_noise_of_the_configuration(robot):
    p = Plant(robot)
    q = robot.stance_q()
    q[3:6] = [0.05, -0.04, 0.3]
    qd = np.zeros(18)
    qd[3:6] = [0.2, -0.1, 0.4]
    p.reset(q, qd)
    spec = SensorSpec(imu=ImuNoise(gyro_std_rad_s=0.005, accel_std_m_s2=0.05,
                                   orientation_std_rad=0.01, gyro_bias_std_rad_s=0.03,
                                   accel_bias_std_m_s2=0.4))
    suite = SensorSuite(robot, spec, np.random.default_rng(8))
    truth = suite.imu_truth(p)
    n = 3000  # a mean within 5σ/√n = 0.09σ, a std within 7 % (standard error 1.3 %)
    zs = np.array([suite.imu(p) for _ in range(n)])
    err = zs[:, 4:] - truth[4:]
    std = np.repeat([0.005, 0.05], 3)
    np.testing.assert_array_less(np.abs(err.mean(0) - suite.imu_rate_bias), 5 * std / np.sqrt(n))
    np.testing.assert_allclose(err.std(0), std, rtol=0.07)
    # orientation noise: a separate draw per axis (|correlation| ~ 1/√n = 0.02; bound 0.1)
    dtheta = _rotvec_between(truth[:4], zs[:, :4])
    c = np.corrcoef(dtheta.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.1
    np.testing.assert_allclose(dtheta.std(0), 0.01, rtol=0.07)


def test_the_noise_source_must_be_a_generator(robot):
    with pytest.raises(ValueError, match=r"^rng: expected a numpy.random.Generator, got int"):
        SensorSuite(robot, SensorSpec(), 42)


N = 4000  # samples: the standard error of a mean is σ/63, of a std about 1.1 % of σ


@pytest.fixture(scope="module")
def posed_plant(robot):
    p = Plant(robot)
    q = robot.stance_q()
    q[0:3] += [0.3, -0.2, 0.01]
    q[3:6] = [0.2, -0.15, 1.1]  # roll, pitch and yaw all large enough to tell the conventions
    p.reset(q, np.zeros(18))
    return p


def _true_pose(robot, posed_plant):
    d = robot.make_data()
    robot.set_state(d, posed_plant.q, posed_plant.qd)
    b = robot.mj.body("base").id
    quat = d.xquat[b].copy()
    return d.xpos[b].copy(), quat * np.sign(quat[0])


def test_noise_free_base_pose_is_the_base_bodys_world_pose(robot, posed_plant):
    exact = SensorSpec(base_pose=BasePoseNoise(position_std_m=0.0, orientation_std_rad=0.0))
    z = SensorSuite(robot, exact, np.random.default_rng(0)).base_pose(posed_plant)
    p, quat = _true_pose(robot, posed_plant)
    np.testing.assert_allclose(z[:3], posed_plant.q[:3], atol=1e-15)
    # the base body's origin is where the free coordinates put it (MJCF: slide joints at it)
    np.testing.assert_allclose(z[:3], p, atol=1e-12)
    np.testing.assert_allclose(z[3:], quat, atol=1e-12)  # same roll-pitch-yaw convention


@pytest.mark.parametrize("bias_m, bias_rad", [(0.0, 0.0), (0.02, 0.03)])
def test_base_pose_noise_has_the_configured_bias_std_and_independent_axes(
        robot, posed_plant, bias_m, bias_rad):
    spec = SensorSpec(base_pose=BasePoseNoise(position_std_m=2e-3, orientation_std_rad=4e-3,
                                              position_bias_std_m=bias_m,
                                              orientation_bias_std_rad=bias_rad))
    suite = SensorSuite(robot, spec, np.random.default_rng(21))
    if bias_m:
        assert np.all(np.abs(suite.base_position_bias) > 0)
    zs = np.array([suite.base_pose(posed_plant) for _ in range(N)])
    p, quat = _true_pose(robot, posed_plant)
    dp = zs[:, :3] - p
    dtheta = _rotvec_between(quat, zs[:, 3:])
    np.testing.assert_allclose(np.linalg.norm(zs[:, 3:], axis=1), 1.0, atol=1e-12)
    assert np.all(zs[:, 3] >= 0)  # one hemisphere
    for err, bias, std in ((dp, suite.base_position_bias, 2e-3),
                           (dtheta, suite.base_orientation_bias, 4e-3)):
        # mean = the constant bias within 5 standard errors (5σ/√N = 0.08σ); δθ read back as
        # 2·vec(q) is short of the angle by |θ|³/24 = 1.1e-6 rad at |θ| = 0.03: bound 1e-5
        np.testing.assert_allclose(err.mean(0), bias, rtol=0, atol=5 * std / np.sqrt(N) + 1e-5)
        # std per axis within 5 % (the standard error of a std is σ/√(2N) = 1.1 %)
        np.testing.assert_allclose(err.std(0), std, rtol=0.05)
        # the three axes draw separate noise: |correlation| of independent samples is about
        # 1/√N = 0.016; bound 0.08
        c = np.corrcoef(err.T)
        assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.08


def test_sampling_on_a_given_clock_follows_each_sensors_rate(robot, posed_plant):
    # sample(plant, t_s) at 1 kHz on its own clock (the plant stands still): 500 Hz encoders
    # every second call, the 250 Hz IMU every fourth, the 100 Hz pose every tenth
    spec = SensorSpec(encoders=EncoderNoise(rate_hz=500.0), imu=ImuNoise(rate_hz=250.0),
                      base_pose=BasePoseNoise(rate_hz=100.0))
    suite = SensorSuite(robot, spec, np.random.default_rng(0))
    seen = {"encoders": [], "imu": [], "base_pose": []}
    for k in range(40):
        t = 5.0 + k * 1e-3
        m = suite.sample(posed_plant, t_s=t)
        assert m.t_s == t
        for name in seen:
            if getattr(m, name) is not None:
                seen[name].append(k)
    assert seen == {"encoders": list(range(0, 40, 2)), "imu": list(range(0, 40, 4)),
                    "base_pose": list(range(0, 40, 10))}
