"""/estimator/odom from the 18-coordinate estimate (nav_msgs/Odometry conventions)."""
from __future__ import annotations

import numpy as np

from tripod_common.quaternions import quat_multiply
from tripod_description import rpy_matrix
from tripod_estimator.rotations import body_rate_matrix
from tripod_msgs_py import conversions as conv

_UNKNOWN = 1e6  # m², rad²: the covariance reported when there is none (raw pass-through)


def quat_from_rpy(rpy) -> np.ndarray:
    """[4] w, x, y, z of R = Rx(roll) Ry(pitch) Rz(yaw)."""
    r, p, y = 0.5 * np.asarray(rpy, dtype=np.float64)
    qx = np.array([np.cos(r), np.sin(r), 0.0, 0.0])
    qy = np.array([np.cos(p), 0.0, np.sin(p), 0.0])
    qz = np.array([np.cos(y), 0.0, 0.0, np.sin(y)])
    return quat_multiply(quat_multiply(qx, qy), qz)


def base_odometry(t_s: float, q, qd, pose_cov=None, twist_cov=None):
    """Odometry: pose = base position and orientation; twist in the base frame (linear
    v_b = Rᵀ v_world, angular ω_b = E_b(rpy) d(rpy)/dt). pose_cov [6x6] of (x, y, z, roll,
    pitch, yaw), as Odometry defines it; twist_cov [6x6] of (ṗ_b, d rpy/dt), mapped the same
    way as the twist (None: unknown, reported as a large variance)."""
    R = rpy_matrix(q[3:6])
    E = body_rate_matrix(q[3:6])
    pose_cov = np.eye(6) * _UNKNOWN if pose_cov is None else pose_cov
    if twist_cov is None:
        twist_cov = np.eye(6) * _UNKNOWN
    else:
        J = np.zeros((6, 6))
        J[:3, :3], J[3:, 3:] = R.T, E
        twist_cov = J @ twist_cov @ J.T
    return conv.odom_to_msg(t_s, q[0:3], quat_from_rpy(q[3:6]), R.T @ qd[0:3], E @ qd[3:6],
                            pose_cov=pose_cov, twist_cov=twist_cov)
