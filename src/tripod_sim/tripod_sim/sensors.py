"""Seeded sensor models of the tripod: joint encoders, a base IMU and an optional base pose sensor.

Each sensor samples the plant's true state (`tripod_sim.plant.Plant`) at its own rate and adds
Gaussian white noise plus an optional constant bias (drawn once, from the same seeded
``np.random.Generator``, at construction). DESIGN.md sections 4 and 6; issue 4.

Measurement layouts (float64 vectors): the sensor registry's (tripod_scenario.sensors:
ENCODERS [24], IMU [10], BASE_POSE [7], their fields in order). The accelerometer reads the
specific force (+9.81 along the base z axis at rest). Orientation noise, of the IMU and of
the base pose, is a small rotation δθ ~ N(0, σ² I) applied in the base frame:
q_meas = q_true ⊗ exp(δθ / 2).

The specification (rates, noise, biases) is `tripod_scenario.sensors.SensorSpec`, read from
``config/noise.yaml``; the estimator takes its R from the same object.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from tripod_common.schedule import RateSchedule
from tripod_description import RobotModel
from tripod_scenario.sensors import (
    BASE_POSE,
    ENCODERS,
    IMU,
    REGISTRY,
    SensorDef,
    SensorSpec,
    noise_offsets,
)
from tripod_sim import kernels
from tripod_sim.kernels import SEQUENTIAL_DOT, copy_state, noisy_samples, quat_times_exp

# The compiled sampler (`kernels.noisy_samples`) is the per-sensor code of what each sensor
# measures; its layout of the biases is a constant numba freezes at compile time (and caches),
# so it is written there and checked against the registry's here.
_KERNEL_LAYOUT = {("encoders", "position"): kernels.ENC,
                  ("imu", "orientation"): kernels.IMU_ORIENTATION,
                  ("imu", "angular_velocity"): kernels.IMU_RATES,
                  ("base_pose", "position"): kernels.BASE_POSITION,
                  ("base_pose", "orientation"): kernels.BASE_ORIENTATION}
if any(noise_offsets()[k] != v for k, v in _KERNEL_LAYOUT.items()) \
        or [s.name for s in REGISTRY] != ["encoders", "imu", "base_pose"]:
    raise ImportError(f"tripod_sim.kernels' sensor layout {_KERNEL_LAYOUT} is not the "
                      f"registry's {noise_offsets()}: write the new sensor's sampling there")


def _draw_bias(sensor: SensorDef, spec: SensorSpec, rng: np.random.Generator) -> np.ndarray:
    """[noise_size] the constant bias of ``sensor``: each field's ``rng.normal(0, bias_std)``
    in turn (one call per field: the draws a seed has always given)."""
    section = sensor.section(spec)
    return np.concatenate([rng.normal(0.0, getattr(section, f.bias), f.noise_size)
                           for f in sensor.fields])


def _perturb_quat(quat, rotvec) -> np.ndarray:
    """[4] quat ⊗ exp(rotvec / 2), normalized, w >= 0: `quat_multiply` and `quat_from_rotvec`
    written out for one quaternion (numpy's per-call overhead on 4-vectors cost 50 us a
    sample, issue 10; compiled, issue 24: `kernels.quat_times_exp`)."""
    vx, vy, vz = (float(v) for v in rotvec)
    out = np.empty(4)
    quat_times_exp(np.asarray(quat, dtype=np.float64), vx, vy, vz, out, 0)
    _normalize_hemisphere(out)
    return out


def _normalize_hemisphere(q: np.ndarray) -> None:
    """q [4] (a view) divided by its norm and turned to w >= 0, in place."""
    # the norm through numpy's dot, as ever: summed in another order (or with fused
    # multiply-adds) it could differ in the last bit on some machine, and a seed's samples
    # must not
    q /= math.sqrt(float(q @ q))
    if not q[0] >= 0:  # one hemisphere, w >= 0
        np.negative(q, out=q)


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
    so one seed reproduces a run: each in the sensor registry's order and noise layout
    (tripod_scenario.sensors.REGISTRY, `noise_offsets`), its standard deviations the
    specification's (`SensorDef.noise_std`, `bias_std`). ``sample(plant)`` returns
    `Measurements` at ``plant.t_s`` (each sensor None unless due); ``encoders(plant)``,
    ``imu(plant)``, ``base_pose(plant)`` sample one sensor now, ignoring its rate.
    """

    def __init__(self, robot: RobotModel, config: SensorSpec, rng: np.random.Generator):
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        self.robot = robot
        self.config = config
        self._rng = rng
        self._data = robot.make_data()  # scratch for the IMU's MuJoCo sensors
        m = robot.mj
        imu_index = np.concatenate([
            np.arange(int(m.sensor(name).adr[0]), int(m.sensor(name).adr[0])
                      + int(m.sensor(name).dim[0]))
            for name in ("imu_orientation", "imu_gyro", "imu_accel")])
        # [10] of sensordata (IMU.size): a slice where they are stored in this order (as in
        # the MJCF)
        start, n = int(imu_index[0]), IMU.size
        self._imu_index = slice(start, start + n) if np.array_equal(
            imu_index, np.arange(start, start + n)) else imu_index
        # the constant biases, drawn once in the registry's order (each field's in turn)
        self.bias = {sensor.name: _draw_bias(sensor, config, rng) for sensor in REGISTRY}
        enc_bias, imu_bias, pose_bias = (self.bias[s.name] for s in (ENCODERS, IMU, BASE_POSE))
        self.encoder_bias = enc_bias
        self.imu_orientation_bias = imu_bias[IMU.noise_slice("orientation")]
        self.imu_rate_bias = imu_bias[IMU.noise_slice("orientation").stop:]
        self.base_position_bias = pose_bias[BASE_POSE.noise_slice("position")]
        self.base_orientation_bias = pose_bias[BASE_POSE.noise_slice("orientation")]
        # the white noise of the sensors due in a sample, one draw in the registry's order,
        # by which are due (a flag per sensor of the registry)
        stds = [sensor.noise_std(config) for sensor in REGISTRY]
        self._noise_std = {due: np.concatenate([std for d, std in zip(due, stds) if d])
                           for due in itertools.product((False, True), repeat=len(REGISTRY))
                           if any(due)}
        # every bias, in kernels' layout (the registry's: `noise_offsets`)
        self._bias = np.concatenate([self.bias[sensor.name] for sensor in REGISTRY])
        self.reset()

    def reset(self) -> None:
        """Restart the rate schedules (biases stay: they belong to the hardware)."""
        # whether each sensor of the registry is due at t (a disabled one never: its schedule
        # is not asked)
        self._dues = tuple(RateSchedule(sensor.rate_hz(self.config)).due
                           if sensor.enabled(self.config) else _never for sensor in REGISTRY)

    def sample(self, plant, t_s: float | None = None) -> Measurements:
        """The measurements due at ``t_s`` (default: the plant's time)."""
        t = plant.t_s if t_s is None else t_s
        enc, imu, pose = self._dues  # (the registry's order: `_measure`'s flags; a list
        #                              comprehension here cost 1.3 us a sample)
        return self._measure(plant, t, enc(t), imu(t), pose(t))

    def encoders(self, plant) -> np.ndarray:
        """[24] noisy [q_act, q̇_act] of the 12 actuated joints."""
        return self._measure(plant, plant.t_s, True, False, False).encoders

    def imu_truth(self, plant) -> np.ndarray:
        """[10] exact IMU reading at the plant's current state (MuJoCo's site sensors)."""
        return self._imu_truth(plant).copy()

    def _imu_truth(self, plant) -> np.ndarray:
        """`imu_truth`, a view of the scratch data's sensordata (valid until the next)."""
        d, pd = self._data, plant.data
        copy_state(d.qpos, d.qvel, d.ctrl, d.qfrc_applied, pd.qpos, pd.qvel, pd.ctrl,
                   pd.qfrc_applied)
        mujoco.mj_forward(self.robot.mj, d)
        return d.sensordata[self._imu_index]

    def imu(self, plant) -> np.ndarray:
        """[10] noisy [quaternion (4), gyro (3), accelerometer (3)]."""
        return self._measure(plant, plant.t_s, False, True, False).imu

    def base_pose(self, plant) -> np.ndarray:
        """[7] noisy [position (3), quaternion (4)] of the base."""
        return self._measure(plant, plant.t_s, False, False, True).base_pose

    def _measure(self, plant, t_s: float, enc: bool, imu: bool, pose: bool) -> Measurements:
        """The sensors flagged, sampled now: truth + bias + white noise (the IMU's and the
        base pose's orientation noise a rotation, `_perturb_quat`).

        The noise of all of them is one draw of standard normals, scaled in
        `kernels.noisy_samples`: what the sensors' own draws of ``rng.normal(0, std)``
        in turn gave (numpy makes each value loc + scale z of the next standard normal z),
        without a dozen numpy calls (issue 24)."""
        due = (enc, imu, pose)
        if not any(due):
            return Measurements(t_s=t_s)
        std = self._noise_std[due]
        z = self._rng.standard_normal(std.size)
        qpos = plant.data.qpos
        z_enc = np.empty(ENCODERS.size) if enc else _NOTHING
        z_imu = np.empty(IMU.size) if imu else _NOTHING
        z_pose = np.empty(BASE_POSE.size) if pose else _NOTHING
        imu_truth = self._imu_truth(plant) if imu else _NOTHING
        base_quat = _NOTHING
        if pose:
            base_quat = np.zeros(4)
            # R = Rx(roll) Ry(pitch) Rz(yaw), as the MJCF
            mujoco.mju_euler2Quat(base_quat, qpos[3:6], "xyz")
        noisy_samples(qpos, plant.data.qvel, imu_truth, base_quat, z, std, self._bias, enc,
                      imu, pose, z_enc, z_imu, z_pose, SEQUENTIAL_DOT)
        if not SEQUENTIAL_DOT:
            if imu:
                _normalize_hemisphere(z_imu[IMU.slice("orientation")])
            if pose:
                _normalize_hemisphere(z_pose[BASE_POSE.slice("orientation")])
        return Measurements(t_s=t_s, encoders=z_enc if enc else None,
                            imu=z_imu if imu else None, base_pose=z_pose if pose else None)


def _never(t_s: float) -> bool:
    return False


_NOTHING = np.zeros(10)  # stands for the arrays of a sensor not due (never read or written)
