"""/estimator/odom's fields from the 18-coordinate estimate (nav_msgs/Odometry conventions)."""
from __future__ import annotations

import math

import numpy as np

from tripod_description import rpy_matrix
from tripod_estimator.rotations import body_rate_matrix

_UNKNOWN = 1e6  # m², rad²: the covariance reported when there is none (raw pass-through)


def quat_from_rpy(rpy) -> np.ndarray:
    """[4] w, x, y, z of R = Rx(roll) Ry(pitch) Rz(yaw): the product qx ⊗ qy ⊗ qz of the three
    half-angle quaternions written out (a twentieth of three `quat_multiply` calls' cost)."""
    r, p, y = (0.5 * float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    w, x, yy, z = cr * cp, sr * cp, cr * sp, sr * sp  # qx ⊗ qy
    return np.array([w * cy - z * sy, x * cy + yy * sy, yy * cy - x * sy, w * sy + z * cy])


def base_odometry(q, qd, pose_cov=None, twist_cov=None) -> tuple:
    """The fields of an Odometry (`conv.OdomOut.cdr`): position [3], quat_wxyz [4], the twist in
    the base frame (linear v_b = Rᵀ v_world [3], angular ω_b = E_b(rpy) d(rpy)/dt [3]), and
    pose_cov, twist_cov (6, 6). pose_cov [6x6] of (x, y, z, roll, pitch, yaw), as Odometry
    defines it; twist_cov [6x6] of (ṗ_b, d rpy/dt), mapped the same way as the twist (None:
    unknown, reported as a large variance)."""
    R = rpy_matrix(q[3:6])
    E = body_rate_matrix(q[3:6])
    pose_cov = np.eye(6) * _UNKNOWN if pose_cov is None else pose_cov
    if twist_cov is None:
        twist_cov = np.eye(6) * _UNKNOWN
    else:
        J = np.zeros((6, 6))
        J[:3, :3], J[3:, 3:] = R.T, E
        twist_cov = J @ twist_cov @ J.T
    return q[0:3], quat_from_rpy(q[3:6]), R.T @ qd[0:3], E @ qd[3:6], pose_cov, twist_cov
