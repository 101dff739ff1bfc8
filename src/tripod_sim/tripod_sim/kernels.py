"""The simulator's per-period arithmetic, compiled (issue 24).

In numpy, a dozen calls a period on 3- to 24-vectors cost far more than their arithmetic
(30 to 40 us of the plant's step and the sensors' sample). Here: the plant's inputs and state
checks (`set_inputs`, `state_ok`, for `plant.Plant.step`), and each sensor's truth + bias +
white noise with the noise rotation of the orientations (`noisy_samples`, for
`sensors.SensorSuite`).

Every expression is the numpy code's, in its order and without fast-math, so every sample is
the same float as before: numpy's ``rng.normal(0, std)`` made each noise value
``0.0 + std * z`` of the next standard normal z, which is computed here from the same z.
The orientations are divided by their norm as numpy's dot sums it (``q @ q``: the machine's
BLAS ddot, whose order of summation and use of fused multiply-adds may differ from one build
or processor to another): `SEQUENTIAL_DOT` says whether this machine's dot of four values is
the plain sequential sum, and then the kernel normalizes (`normalize_hemisphere`); otherwise
the caller does, through numpy's dot (`sensors._normalize_hemisphere`). The samples are the
numpy code's on every machine.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from tripod_description import ACTUATED

A0 = ACTUATED.start  # qpos / qvel index of the first actuated joint (12 from there)
# layout of `SensorSuite`'s bias vector [39] (and of the noise of all sensors due at once):
ENC, IMU_ORIENTATION, IMU_RATES, BASE_POSITION, BASE_ORIENTATION = 0, 24, 27, 33, 36


@njit(cache=True, nogil=True, error_model="numpy")
def quat_times_exp(quat, vx, vy, vz, out, at):  # pragma: no cover - compiled
    """out[at:at + 4] = quat ⊗ exp(v / 2) (w, x, y, z), not normalized: a rotation vector v
    [3] applied in the body frame (DESIGN.md section 4); sin(a/2)/a -> 1/2 below 1e-8 rad."""
    w1, x1, y1, z1 = quat[0], quat[1], quat[2], quat[3]
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    k = math.sin(0.5 * angle) / angle if angle > 1e-8 else 0.5
    w2, x2, y2, z2 = math.cos(0.5 * angle), k * vx, k * vy, k * vz
    out[at] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    out[at + 1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[at + 2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[at + 3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2


@njit(cache=True, nogil=True, error_model="numpy")
def set_inputs(ctrl, tau, qfrc_applied, disturbance):  # pragma: no cover - compiled
    """ctrl[:] = tau; qfrc_applied[:] = disturbance (zeros: an empty array). (Loops, not
    slice assignments: those take numba seconds to compile.)"""
    for i in range(ctrl.size):
        ctrl[i] = tau[i]
    for i in range(qfrc_applied.size):
        qfrc_applied[i] = disturbance[i] if disturbance.size else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def state_ok(qpos, qvel, qacc, warnings, bad_kinds) -> bool:  # pragma: no cover - compiled
    """qpos, qvel and qacc finite, and none of MuJoCo's warnings ``bad_kinds`` counted."""
    for a in (qpos, qvel, qacc):
        for v in a:
            if not math.isfinite(v):
                return False
    for k in bad_kinds:
        if warnings[k]:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def normalize_hemisphere(q, at):  # pragma: no cover - compiled
    """q[at:at + 4] divided by its norm (summed in order: ((q0² + q1²) + q2²) + q3²) and
    turned to w >= 0, in place (a zero quaternion: NaN, as numpy's division gave)."""
    s = math.sqrt(q[at] * q[at] + q[at + 1] * q[at + 1] + q[at + 2] * q[at + 2]
                  + q[at + 3] * q[at + 3])
    for j in range(4):
        q[at + j] = q[at + j] / s
    if not q[at] >= 0.0:
        for j in range(4):
            q[at + j] = -q[at + j]


def _dot_is_sequential(trials: int = 2000) -> bool:
    """Whether numpy's ``q @ q`` of a [4] equals the sequential sum of squares on this machine,
    for ``trials`` quaternions of the kind the sensors normalize (unit ones, rotated by a
    small noise, so of norm 1 within 1e-3). Another order of summation, or fused
    multiply-adds, rounds differently for a fifth to a quarter of such vectors: 2000 of them
    agreeing means the same arithmetic."""
    rng = np.random.default_rng(24)
    q = rng.standard_normal((trials, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= 1.0 + 1e-3 * rng.standard_normal((trials, 1))
    for row in q:
        v = np.array(row)  # a fresh [4], as the sensors' quaternion
        a, b, c, d = v.tolist()
        if float(v @ v) != a * a + b * b + c * c + d * d:  # (`normalize_hemisphere`'s sum)
            return False
    return True


SEQUENTIAL_DOT = _dot_is_sequential()


@njit(cache=True, nogil=True, error_model="numpy")
def copy_state(qpos, qvel, ctrl, qfrc_applied, src_qpos, src_qvel, src_ctrl,
               src_qfrc_applied):  # pragma: no cover - compiled
    """The plant's state and inputs into the IMU's scratch data (four numpy copies' worth)."""
    for dst, src in ((qpos, src_qpos), (qvel, src_qvel), (ctrl, src_ctrl),
                     (qfrc_applied, src_qfrc_applied)):
        for i in range(dst.size):
            dst[i] = src[i]


@njit(cache=True, nogil=True, error_model="numpy")
def noisy_samples(qpos, qvel, imu_truth, base_quat, z, std, bias, enc, imu, pose, z_enc,
                  z_imu, z_pose, normalize):  # pragma: no cover - compiled
    """The measurements of the sensors flagged (enc, imu, pose), the orientations normalized
    if ``normalize`` (`SEQUENTIAL_DOT`; else left for the caller):

    - z_enc [24] = [qpos[ACTUATED], qvel[ACTUATED]] + bias[ENC:] + noise;
    - z_imu [10] = [imu_truth[:4] ⊗ exp(δθ/2), imu_truth[4:10] + bias[IMU_RATES:] + noise],
      δθ = bias[IMU_ORIENTATION:] + noise;
    - z_pose [7] = [qpos[0:3] + bias[BASE_POSITION:] + noise, base_quat ⊗ exp(δθ/2)],
      δθ = bias[BASE_ORIENTATION:] + noise;

    the noise values, in that order over the sensors due, ``0.0 + std[i] * z[i]``."""
    i = 0
    if enc:
        for j in range(12):
            z_enc[j] = qpos[A0 + j] + bias[ENC + j] + (0.0 + std[i + j] * z[i + j])
        for j in range(12):
            z_enc[12 + j] = qvel[A0 + j] + bias[ENC + 12 + j] + \
                (0.0 + std[i + 12 + j] * z[i + 12 + j])
        i += 24
    if imu:
        vx = bias[IMU_ORIENTATION] + (0.0 + std[i] * z[i])
        vy = bias[IMU_ORIENTATION + 1] + (0.0 + std[i + 1] * z[i + 1])
        vz = bias[IMU_ORIENTATION + 2] + (0.0 + std[i + 2] * z[i + 2])
        for j in range(6):
            z_imu[4 + j] = imu_truth[4 + j] + bias[IMU_RATES + j] + \
                (0.0 + std[i + 3 + j] * z[i + 3 + j])
        quat_times_exp(imu_truth, vx, vy, vz, z_imu, 0)
        if normalize:
            normalize_hemisphere(z_imu, 0)
        i += 9
    if pose:
        for j in range(3):
            z_pose[j] = qpos[j] + bias[BASE_POSITION + j] + (0.0 + std[i + j] * z[i + j])
        vx = bias[BASE_ORIENTATION] + (0.0 + std[i + 3] * z[i + 3])
        vy = bias[BASE_ORIENTATION + 1] + (0.0 + std[i + 4] * z[i + 4])
        vz = bias[BASE_ORIENTATION + 2] + (0.0 + std[i + 5] * z[i + 5])
        quat_times_exp(base_quat, vx, vy, vz, z_pose, 3)
        if normalize:
            normalize_hemisphere(z_pose, 3)
