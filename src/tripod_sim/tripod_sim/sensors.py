"""Seeded sensor models of the tripod: joint encoders, a base IMU and an optional base pose sensor.

Each sensor samples the plant's true state (`tripod_sim.plant.Plant`) at its own rate and adds
Gaussian white noise plus an optional constant bias (drawn once, from the same seeded
``np.random.Generator``, at construction). DESIGN.md sections 4 and 6; issue 4.

Measurement layouts (float64 vectors):

- encoders ``z[24]`` = [positions (12, rad), velocities (12, rad/s)] of ACTUATED_JOINTS.
- imu ``z[10]`` = [orientation quaternion w, x, y, z (4) of the base in the world,
  angular velocity (3, rad/s, base frame), specific force (3, m/s², base frame; reads
  +9.81 along the base z axis at rest)]. Orientation noise is a small rotation
  δθ ~ N(0, σ² I) applied in the base frame: q_meas = q_true ⊗ exp(δθ / 2).
- base_pose ``z[7]`` = [position (3, m, world), orientation quaternion w, x, y, z (4)], like a
  motion-capture system; orientation noise as for the IMU.

The specification (rates, noise, biases) is `tripod_scenario.sensors.SensorSpec`, read from
``config/noise.yaml``; the estimator takes its R from the same object.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from tripod_description import ACTUATED, NU, RobotModel
from tripod_msgs_py.schedule import RateSchedule
from tripod_scenario.sensors import SensorSpec

# --- quaternion helpers (w, x, y, z) --------------------------------------------------------
def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of quaternions [..., 4] (w, x, y, z)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quat_from_rotvec(v) -> np.ndarray:
    """[..., 3] rotation vector -> [..., 4] unit quaternion exp(v / 2)."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a -> 1/2 as a -> 0 (series keeps it exact to double precision below 1e-8)
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), k * v], axis=-1)


def _perturb_quat(quat, rotvec) -> np.ndarray:
    """[4] quat ⊗ exp(rotvec / 2), normalized, w >= 0: `quat_multiply` and `quat_from_rotvec`
    written out for one quaternion (numpy's per-call overhead on 4-vectors cost 50 us a
    sample, issue 10)."""
    w1, x1, y1, z1 = (float(v) for v in quat)
    vx, vy, vz = (float(v) for v in rotvec)
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    k = math.sin(0.5 * angle) / angle if angle > 1e-8 else 0.5
    w2, x2, y2, z2 = math.cos(0.5 * angle), k * vx, k * vy, k * vz
    out = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                    w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                    w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                    w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    out /= math.sqrt(float(out @ out))
    return out if out[0] >= 0 else -out  # one hemisphere, w >= 0


@dataclass(frozen=True)
class Measurements:
    """One sampling instant: each field is None when that sensor was not due."""

    t_s: float
    encoders: np.ndarray | None = None   # [24]
    imu: np.ndarray | None = None        # [10]
    base_pose: np.ndarray | None = None  # [7]


class SensorSuite:
    """Samples encoders, IMU and (if enabled) base pose from a `Plant`, each at its rate.

    ``rng`` draws the constant biases at construction and the white noise at every sample,
    so one seed reproduces a run. ``sample(plant)`` returns `Measurements` at ``plant.t_s``
    (each sensor None unless due); ``encoders(plant)``, ``imu(plant)``, ``base_pose(plant)``
    sample one sensor now, ignoring its rate.
    """

    def __init__(self, robot: RobotModel, config: SensorSpec, rng: np.random.Generator):
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        self.robot = robot
        self.config = config
        self._rng = rng
        self._data = robot.make_data()  # scratch for the IMU's MuJoCo sensors
        m = robot.mj
        self._imu_adr = {name: (int(m.sensor(name).adr[0]), int(m.sensor(name).dim[0]))
                         for name in ("imu_orientation", "imu_gyro", "imu_accel")}
        e, i, b = config.encoders, config.imu, config.base_pose
        self.encoder_bias = np.concatenate([rng.normal(0.0, e.position_bias_std_rad, NU),
                                            rng.normal(0.0, e.velocity_bias_std_rad_s, NU)])
        self.imu_orientation_bias = rng.normal(0.0, i.orientation_bias_std_rad, 3)
        self.imu_rate_bias = np.concatenate([rng.normal(0.0, i.gyro_bias_std_rad_s, 3),
                                             rng.normal(0.0, i.accel_bias_std_m_s2, 3)])
        self.base_position_bias = rng.normal(0.0, b.position_bias_std_m, 3)
        self.base_orientation_bias = rng.normal(0.0, b.orientation_bias_std_rad, 3)
        self._encoder_std = np.repeat([e.position_std_rad, e.velocity_std_rad_s], NU)
        self._imu_rate_std = np.repeat([i.gyro_std_rad_s, i.accel_std_m_s2], 3)
        self.reset()

    def reset(self) -> None:
        """Restart the rate schedules (biases stay: they belong to the hardware)."""
        self._schedules = {"encoders": RateSchedule(self.config.encoders.rate_hz),
                           "imu": RateSchedule(self.config.imu.rate_hz),
                           "base_pose": RateSchedule(self.config.base_pose.rate_hz)}

    def sample(self, plant, t_s: float | None = None) -> Measurements:
        """The measurements due at ``t_s`` (default: the plant's time)."""
        t = plant.t_s if t_s is None else t_s
        enc = self.encoders(plant) if self._schedules["encoders"].due(t) else None
        imu = self.imu(plant) if self._schedules["imu"].due(t) else None
        pose = None
        if self.config.base_pose.enabled and self._schedules["base_pose"].due(t):
            pose = self.base_pose(plant)
        return Measurements(t_s=t, encoders=enc, imu=imu, base_pose=pose)

    def encoders(self, plant) -> np.ndarray:
        """[24] noisy [q_act, q̇_act] of the 12 actuated joints."""
        truth = np.concatenate([plant.data.qpos[ACTUATED], plant.data.qvel[ACTUATED]])
        return truth + self.encoder_bias + self._rng.normal(0.0, self._encoder_std)

    def imu_truth(self, plant) -> np.ndarray:
        """[10] exact IMU reading at the plant's current state (MuJoCo's site sensors)."""
        d = self._data
        d.qpos[:] = plant.data.qpos
        d.qvel[:] = plant.data.qvel
        d.ctrl[:] = plant.data.ctrl
        d.qfrc_applied[:] = plant.data.qfrc_applied
        mujoco.mj_forward(self.robot.mj, d)
        return np.concatenate([d.sensordata[a:a + n] for a, n in self._imu_adr.values()])

    def imu(self, plant) -> np.ndarray:
        """[10] noisy [quaternion (4), gyro (3), accelerometer (3)]."""
        truth = self.imu_truth(plant)
        i = self.config.imu
        dtheta = self.imu_orientation_bias + self._rng.normal(0.0, i.orientation_std_rad, 3)
        rates = truth[4:] + self.imu_rate_bias + self._rng.normal(0.0, self._imu_rate_std)
        return np.concatenate([_perturb_quat(truth[:4], dtheta), rates])

    def base_pose(self, plant) -> np.ndarray:
        """[7] noisy [position (3), quaternion (4)] of the base."""
        b = self.config.base_pose
        q = plant.data.qpos
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, q[3:6], "xyz")  # R = Rx(roll) Ry(pitch) Rz(yaw), as the MJCF
        p = q[0:3] + self.base_position_bias + self._rng.normal(0.0, b.position_std_m, 3)
        dtheta = self.base_orientation_bias + self._rng.normal(0.0, b.orientation_std_rad, 3)
        return np.concatenate([p, _perturb_quat(quat, dtheta)])
