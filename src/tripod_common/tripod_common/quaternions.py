"""Quaternions (w, x, y, z), MuJoCo's convention (DESIGN.md section 2): the Hamilton product
and the exponential of a rotation vector, on one quaternion or a stack [..., 4].

(tripod_sim.kernels.quat_times_exp fuses the two for one sample inside a compiled kernel.)
"""
from __future__ import annotations

import numpy as np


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
