"""The controller's safe behaviour when its estimate goes stale (DESIGN.md section 8, issue 15).

A robot standing on three legs collapses under "damping" (τ = −D q̇) or zero torque: nothing
holds it up against gravity. The default safe action, ``stance_hold``, holds the stance without
the estimate: the feedforward torque of the plan on the nominal model (the constrained inverse
dynamics at the reference q_d(t), q̇_d(t) with q̈* = q̈_d(t), which carries the weight, the arm
and the planned motion) plus a joint PD on the raw encoders around the plan's joint angles,

    τ = τ_ID(q_d, q̇_d, q̈_d) + K_p (θ_d − θ_enc) + K_d (θ̇_d − θ̇_enc)          (saturated)

With the feet standing still, the leg angles fix the base pose, so servoing the joints to the
plan keeps the whole robot on its plan, blind; when estimates return, the law takes over from a
state close to its reference instead of one the reference has long left (an outage of seconds
would otherwise end in a saturated lunge). The raw encoders keep coming when only the estimate
is missing; without a fresh encoder sample the PD part is left out. ``damping`` and
``zero_torque`` stay as explicit options.
"""
from __future__ import annotations

import numpy as np

from tripod_description import ACTUATED, RobotModel
from tripod_scenario.sensors import ENCODERS

SAFE_MODES = ("stance_hold", "damping", "zero_torque")


def safe_torque(mode: str, qd_joints, damping_nms: float, torque_limits) -> np.ndarray:
    """[12] τ = −D q̇ (joint damping, saturated) or zero torque: the modes without a model."""
    qd_joints = np.nan_to_num(np.asarray(qd_joints, dtype=np.float64))
    if mode == "zero_torque":
        return np.zeros_like(qd_joints)
    if mode == "damping":
        return np.clip(-damping_nms * qd_joints, -torque_limits, torque_limits)
    raise ValueError(f"safe_torque has no model for mode {mode!r}; modes {SAFE_MODES}")


class StanceHold:
    """The ``stance_hold`` safe action: `torque` every period of the outage, at the clock's
    time, with the latest fresh encoders (or None)."""

    def __init__(self, robot: RobotModel, inverse_dynamics, reference, *, kp_nm_rad: float,
                 kd_nms_rad: float):
        self.robot = robot
        self.inverse_dynamics = inverse_dynamics
        self.reference = reference
        self.kp, self.kd = float(kp_nm_rad), float(kd_nms_rad)
        self._data = robot.make_data()

    def torque(self, t_s: float, encoders=None) -> np.ndarray:
        """[12] the hold torque at time t_s; ``encoders`` [24] = [θ (12), θ̇ (12)] or None."""
        ref = self.reference.at(t_s)
        terms = self.robot.terms(self._data, ref.q, ref.qd, geometry=False)
        tau = self.inverse_dynamics.compute(terms, ref.qdd).tau
        if encoders is not None:
            angles, rates = ENCODERS.split(np.asarray(encoders, dtype=np.float64))
            tau = tau + self.kp * (ref.q[ACTUATED] - angles) + \
                self.kd * (ref.qd[ACTUATED] - rates)
        limits = self.robot.torque_limits
        return np.clip(tau, -limits, limits)


class SafeAction:
    """The configured safe action: `StanceHold` for ``stance_hold``, else `safe_torque` on
    the joint rates of the last estimate."""

    def __init__(self, mode: str, robot: RobotModel, inverse_dynamics, reference, *,
                 kp_nm_rad: float, kd_nms_rad: float, damping_nms: float):
        if mode not in SAFE_MODES:
            raise ValueError(f"safe_mode must be one of {SAFE_MODES}, got {mode!r}")
        self.mode, self.damping_nms, self.limits = mode, float(damping_nms), robot.torque_limits
        self.stance = StanceHold(robot, inverse_dynamics, reference, kp_nm_rad=kp_nm_rad,
                                 kd_nms_rad=kd_nms_rad) if mode == "stance_hold" else None

    def torque(self, t_s: float, qd_last, encoders=None) -> np.ndarray:
        """[12] at time t_s; qd_last [18] the last estimate's rates; encoders [24] or None
        (fresh raw encoders, for stance_hold)."""
        if self.stance is not None:
            return self.stance.torque(t_s, encoders)
        return safe_torque(self.mode, np.asarray(qd_last)[ACTUATED], self.damping_nms,
                           self.limits)
