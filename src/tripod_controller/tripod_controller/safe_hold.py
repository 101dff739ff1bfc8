"""The controller's safe behaviour when its estimate goes stale (DESIGN.md section 8)."""
from __future__ import annotations

import numpy as np

SAFE_MODES = ("damping", "zero_torque")


def safe_torque(mode: str, qd_joints, damping_nms: float, torque_limits) -> np.ndarray:
    """[12] τ = −D q̇ (joint damping hold, saturated) or zero torque."""
    qd_joints = np.nan_to_num(np.asarray(qd_joints, dtype=np.float64))
    if mode == "zero_torque":
        return np.zeros_like(qd_joints)
    if mode == "damping":
        return np.clip(-damping_nms * qd_joints, -torque_limits, torque_limits)
    raise ValueError(f"safe mode must be one of {SAFE_MODES}, got {mode!r}")
