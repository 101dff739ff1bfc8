"""Base orientation helpers for R = Rx(roll) Ry(pitch) Rz(yaw) (the MJCF's hinge order).

Vectorized over leading dimensions so that measurement models evaluate all sigma points at
once. Quaternions are (w, x, y, z). DESIGN.md section 2.
"""
from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Angles [...] mapped to [-π, π)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def rpy_from_quat(quat) -> np.ndarray:
    """[..., 4] unit quaternion -> [..., 3] (roll, pitch, yaw) with R = Rx Ry Rz.

    From R₀₂ = sin p, R₁₂ = -sin r cos p, R₂₂ = cos r cos p, R₀₁ = -cos p sin y,
    R₀₀ = cos p cos y.
    """
    quat = np.asarray(quat, dtype=np.float64)
    w, x, y, z = np.moveaxis(quat / np.linalg.norm(quat, axis=-1, keepdims=True), -1, 0)
    r02 = np.clip(2.0 * (x * z + w * y), -1.0, 1.0)
    roll = np.arctan2(-2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    yaw = np.arctan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, np.arcsin(r02), yaw], axis=-1)


def body_rate_matrix(rpy) -> np.ndarray:
    r"""[..., 3, 3] E_b with ω_body = E_b(rpy) · d(rpy)/dt.

    For R = Rx(r) Ry(p) Rz(y): :math:`\omega_b = \dot r\,R_z^T R_y^T e_x + \dot p\,R_z^T e_y
    + \dot y\,e_z`, so the columns of E_b are (cp·cy, -cp·sy, sp), (sy, cy, 0), (0, 0, 1).
    """
    rpy = np.asarray(rpy, dtype=np.float64)
    _, p, y = np.moveaxis(rpy, -1, 0)
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    zero, one = np.zeros_like(p), np.ones_like(p)
    rows = [np.stack([cp * cy, sy, zero], axis=-1),
            np.stack([-cp * sy, cy, zero], axis=-1),
            np.stack([sp, zero, one], axis=-1)]
    return np.stack(rows, axis=-2)


def body_rates(rpy, rpy_dot) -> np.ndarray:
    """[..., 3] base-frame angular velocity (what a gyro on the base reads)."""
    return np.einsum("...ij,...j->...i", body_rate_matrix(rpy), np.asarray(rpy_dot))


def orientation_noise_in_rpy(rpy, std_rad: float) -> np.ndarray:
    r"""[3x3] covariance of (roll, pitch, yaw) for a base-frame rotation noise δθ ~ N(0, σ²I).

    A body-frame perturbation R' = R exp([δθ]×) moves the angles by E_b⁻¹ δθ, so
    :math:`R_{rpy} = σ^2 E_b^{-1} E_b^{-T}` (first order; singular at pitch = ±90°).
    """
    Einv = np.linalg.inv(body_rate_matrix(rpy))
    return std_rad ** 2 * Einv @ Einv.T
