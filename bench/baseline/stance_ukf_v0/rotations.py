# Frozen copy of src/tripod_estimator/tripod_estimator/rotations.py at commit 51be05b (the stance UKF before issue 24): the baseline of
# bench/estimator.py and tests/test_estimator_exactness.py. Do not edit; imports made local.
"""Base orientation helpers for R = Rx(roll) Ry(pitch) Rz(yaw) (the MJCF's hinge order).

Quaternions are (w, x, y, z). DESIGN.md section 2. The filter calls these on one sample or on
its 67 sigma points every period, so they are written for that: closed forms on one vector
(numpy's per-call overhead on 3-vectors costs more than the arithmetic), and `body_rates`
compiled over a batch (issue 10: the IMU update spent 0.15 ms in these three alone).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def wrap_angle(a):
    """Angles [...] mapped to [-π, π)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def rpy_from_quat(quat) -> np.ndarray:
    """[4] unit quaternion (normalized here) -> [3] (roll, pitch, yaw) with R = Rx Ry Rz.

    From R₀₂ = sin p, R₁₂ = -sin r cos p, R₂₂ = cos r cos p, R₀₁ = -cos p sin y,
    R₀₀ = cos p cos y.
    """
    w, x, y, z = (float(v) for v in np.asarray(quat, dtype=np.float64).reshape(4))
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    r02 = min(1.0, max(-1.0, 2.0 * (x * z + w * y)))
    return np.array([math.atan2(-2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
                     math.asin(r02),
                     math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (y * y + z * z))])


def body_rate_matrix(rpy) -> np.ndarray:
    r"""[3x3] E_b with ω_body = E_b(rpy) · d(rpy)/dt, for one rpy [3].

    For R = Rx(r) Ry(p) Rz(y): :math:`\omega_b = \dot r\,R_z^T R_y^T e_x + \dot p\,R_z^T e_y
    + \dot y\,e_z`, so the columns of E_b are (cp·cy, -cp·sy, sp), (sy, cy, 0), (0, 0, 1).
    """
    _, p, y = (float(v) for v in np.asarray(rpy, dtype=np.float64).reshape(3))
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cp * cy, sy, 0.0], [-cp * sy, cy, 0.0], [sp, 0.0, 1.0]])


def body_rate_matrix_inverse(rpy) -> np.ndarray:
    """[3x3] E_b⁻¹ in closed form (det E_b = cos p; singular at pitch = ±90°): from the rows of
    E_b, ṙ = (cy ωx − sy ωy)/cp, ṗ = sy ωx + cy ωy, ẏ = ωz − sp ṙ."""
    _, p, y = (float(v) for v in np.asarray(rpy, dtype=np.float64).reshape(3))
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy / cp, -sy / cp, 0.0], [sy, cy, 0.0],
                     [-sp * cy / cp, sp * sy / cp, 1.0]])


@njit(cache=True, nogil=True)
def _body_rates(rpy, rpy_dot, out):  # pragma: no cover - compiled
    for n in range(rpy.shape[0]):
        cp, sp = math.cos(rpy[n, 1]), math.sin(rpy[n, 1])
        cy, sy = math.cos(rpy[n, 2]), math.sin(rpy[n, 2])
        rd, pd, yd = rpy_dot[n, 0], rpy_dot[n, 1], rpy_dot[n, 2]
        out[n, 0] = cp * cy * rd + sy * pd
        out[n, 1] = -cp * sy * rd + cy * pd
        out[n, 2] = sp * rd + yd


def body_rates(rpy, rpy_dot) -> np.ndarray:
    """[N, 3] (or [3]) base-frame angular velocity (what a gyro on the base reads) of rpy and
    d(rpy)/dt [N, 3] (or [3])."""
    a = np.ascontiguousarray(np.atleast_2d(rpy), dtype=np.float64)
    b = np.ascontiguousarray(np.atleast_2d(rpy_dot), dtype=np.float64)
    if a.shape != b.shape or a.shape[1] != 3:
        raise ValueError(f"rpy {a.shape} and rpy_dot {b.shape}: expected equal [N, 3]")
    out = np.empty_like(a)
    _body_rates(a, b, out)
    return out[0] if np.ndim(rpy) == 1 else out


def orientation_noise_in_rpy(rpy, std_rad: float) -> np.ndarray:
    r"""[3x3] covariance of (roll, pitch, yaw) for a base-frame rotation noise δθ ~ N(0, σ²I).

    A body-frame perturbation R' = R exp([δθ]×) moves the angles by E_b⁻¹ δθ, so
    :math:`R_{rpy} = σ^2 E_b^{-1} E_b^{-T}` (first order; singular at pitch = ±90°).
    """
    Einv = body_rate_matrix_inverse(rpy)
    return std_rad ** 2 * Einv @ Einv.T
