"""tripod_sim.sensors: the base pose sensor's statistics and frame, and sampling on a given clock.

The truth each test compares with comes from MuJoCo (the base body's world pose), not from the
sensor code; tolerances are derived from the sample counts.
"""
import numpy as np
import pytest

from tripod_common.quaternions import quat_multiply
from tripod_scenario.sensors import BasePoseNoise, EncoderNoise, ImuNoise, SensorSpec
from tripod_sim.plant import Plant
from tripod_sim.sensors import SensorSuite

pytestmark = pytest.mark.core

N = 4000  # samples: the standard error of a mean is σ/63, of a std about 1.1 % of σ


@pytest.fixture(scope="module")
def plant(robot):
    p = Plant(robot)
    q = robot.stance_q()
    q[0:3] += [0.3, -0.2, 0.01]
    q[3:6] = [0.2, -0.15, 1.1]  # roll, pitch and yaw all large enough to tell the conventions
    p.reset(q, np.zeros(18))
    return p


def _true_pose(robot, plant):
    d = robot.make_data()
    robot.set_state(d, plant.q, plant.qd)
    b = robot.mj.body("base").id
    quat = d.xquat[b].copy()
    return d.xpos[b].copy(), quat * np.sign(quat[0])


def _rotvec_between(q_true, q_meas):
    """Base-frame δθ with q_meas = q_true ⊗ exp(δθ/2), for small angles."""
    d = quat_multiply(q_true * np.array([1.0, -1.0, -1.0, -1.0]), q_meas)
    d *= np.sign(d[..., :1])
    return 2.0 * d[..., 1:]


def test_noise_free_base_pose_is_the_base_bodys_world_pose(robot, plant):
    exact = SensorSpec(base_pose=BasePoseNoise(position_std_m=0.0, orientation_std_rad=0.0))
    z = SensorSuite(robot, exact, np.random.default_rng(0)).base_pose(plant)
    p, quat = _true_pose(robot, plant)
    np.testing.assert_allclose(z[:3], plant.q[:3], atol=1e-15)
    # the base body's origin is where the free coordinates put it (MJCF: slide joints at it)
    np.testing.assert_allclose(z[:3], p, atol=1e-12)
    np.testing.assert_allclose(z[3:], quat, atol=1e-12)  # same roll-pitch-yaw convention


@pytest.mark.parametrize("bias_m, bias_rad", [(0.0, 0.0), (0.02, 0.03)])
def test_base_pose_noise_has_the_configured_bias_std_and_independent_axes(
        robot, plant, bias_m, bias_rad):
    spec = SensorSpec(base_pose=BasePoseNoise(position_std_m=2e-3, orientation_std_rad=4e-3,
                                              position_bias_std_m=bias_m,
                                              orientation_bias_std_rad=bias_rad))
    suite = SensorSuite(robot, spec, np.random.default_rng(21))
    if bias_m:
        assert np.all(np.abs(suite.base_position_bias) > 0)
    zs = np.array([suite.base_pose(plant) for _ in range(N)])
    p, quat = _true_pose(robot, plant)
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


def test_sampling_on_a_given_clock_follows_each_sensors_rate(robot, plant):
    # sample(plant, t_s) at 1 kHz on its own clock (the plant stands still): 500 Hz encoders
    # every second call, the 250 Hz IMU every fourth, the 100 Hz pose every tenth
    spec = SensorSpec(encoders=EncoderNoise(rate_hz=500.0), imu=ImuNoise(rate_hz=250.0),
                      base_pose=BasePoseNoise(rate_hz=100.0))
    suite = SensorSuite(robot, spec, np.random.default_rng(0))
    seen = {"encoders": [], "imu": [], "base_pose": []}
    for k in range(40):
        t = 5.0 + k * 1e-3
        m = suite.sample(plant, t_s=t)
        assert m.t_s == t
        for name in seen:
            if getattr(m, name) is not None:
                seen[name].append(k)
    assert seen == {"encoders": list(range(0, 40, 2)), "imu": list(range(0, 40, 4)),
                    "base_pose": list(range(0, 40, 10))}
