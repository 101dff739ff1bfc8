"""tripod_sim.sensors: quaternion algebra against MuJoCo, the hemisphere of measured
orientations, the bias draws and the IMU's rate noise, with tolerances from sample counts."""
import mujoco
import numpy as np
import pytest

from tripod_common.quaternions import quat_from_rotvec, quat_multiply
from tripod_scenario.sensors import BasePoseNoise, EncoderNoise, ImuNoise, SensorSpec
from tripod_sim.plant import Plant
from tripod_sim.sensors import SensorSuite

pytestmark = pytest.mark.core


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


def _rotvec_between(q_true, q_meas):
    d = quat_multiply(q_true * np.array([1.0, -1.0, -1.0, -1.0]), q_meas)
    d *= np.sign(d[..., :1])
    return 2.0 * d[..., 1:]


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
