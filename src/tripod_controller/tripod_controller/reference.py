"""The desired trajectory q_d(t), q̇_d(t), q̈_d(t) of the paper's scenario (DESIGN.md section 3).

Base x-y and arm joints 1 and 3 are analytic (minimum-jerk segments or steps). The nine leg
coordinates follow from the contact constraint of the rolling feet, so that the reference is
exactly consistent with what the contacts allow:

    J_c(q_d) q̇_d = 0,        J_c(q_d) q̈_d + J̇_c q̇_d = 0                       (DESIGN.md §3)

Leg i's 3x3 block J_ii of J_c is invertible away from a straight knee, so
q̇_leg = −J_ll⁻¹ J_l,rest q̇_rest and q̈_leg = −J_ll⁻¹ (J_l,rest q̈_rest + J̇_c q̇_d). The leg
positions are this velocity integrated (RK4 on a fine grid, cubic Hermite between nodes): the
leg IK of the desired base pose with each foot centre advanced by its rolling, which the
feet-fixed IK alone would miss (a sphere foot rolls by r per radian of shank rotation).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tripod_description import ARM, BASE, LEG_SLICES, NQ, RobotModel

from tripod_controller.scenario import ScenarioConfig

LEGS_ALL = slice(6, 15)
ARM_MOVING = (0, 2)  # arm joints 1 and 3 (paper, section 3)


@dataclass(frozen=True)
class Reference:
    """q [18], qd [18], qdd [18] of the desired trajectory at one time."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def min_jerk(tau: np.ndarray | float, T: float):
    """Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ = t/T ∈ [0, 1] -> (s, ṡ, s̈)."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    sd = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / T
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T ** 2
    return s, sd, sdd


class ReferenceTrajectory:
    """q_d(t) of `ScenarioConfig` for a robot starting at rest at ``q0`` (default: stance).

    ``at(t_s)`` -> Reference. Times before 0 or after ``duration_s`` give the end points at
    rest. ``grid_step_s`` is the RK4 step of the leg integration (positions are accurate to
    about (step)⁴ times the fifth derivative, far below 1e-9 rad at the default).
    """

    def __init__(self, robot: RobotModel, scenario: ScenarioConfig, *, q0=None,
                 grid_step_s: float = 0.002):
        self.robot = robot
        self.scenario = scenario
        self.q0 = robot.stance_q() if q0 is None else np.asarray(q0, dtype=np.float64).copy()
        if self.q0.shape != (NQ,):
            raise ValueError(f"q0: expected shape ({NQ},), got {self.q0.shape}")
        self._data = robot.make_data()
        self.duration_s = scenario.duration_s
        half = 0.5 * scenario.square_side_m
        c = self.q0[0:2]
        corners = [c + half * np.array(v) for v in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        self._waypoints = [c] + corners + [corners[0], c]
        starts = scenario.start_hold_s + np.concatenate(
            [[0.0], np.cumsum(scenario.segment_durations_s)])
        self._seg_start = starts[:-1]
        self._seg_T = np.array(scenario.segment_durations_s)
        if scenario.profile == "min_jerk":
            self._build_leg_grid(grid_step_s)

    # --- analytic parts ---------------------------------------------------------------
    def _base_arm(self, t: float):
        """q, q̇, q̈ [18] with the base and arm filled in and the legs at q0 / zero."""
        sc = self.scenario
        q, qd, qdd = self.q0.copy(), np.zeros(NQ), np.zeros(NQ)
        xy = self._waypoints[0].copy()
        for k, (t0, T) in enumerate(zip(self._seg_start, self._seg_T)):
            a, b = self._waypoints[k], self._waypoints[k + 1]
            if t < t0:
                break
            if sc.profile == "step":
                xy = b.copy()
                continue
            s, sd, sdd = min_jerk((t - t0) / T, T)
            xy = a + s * (b - a)
            if t < t0 + T:
                qd[0:2] = sd * (b - a)
                qdd[0:2] = sdd * (b - a)
        q[0:2] = xy
        arm = np.array([ARM.start + j for j in ARM_MOVING])
        if sc.profile == "step":
            s, sd, sdd = (1.0 if t >= sc.arm_start_s else 0.0), 0.0, 0.0
        else:
            s, sd, sdd = min_jerk((t - sc.arm_start_s) / sc.arm_duration_s, sc.arm_duration_s)
        q[arm] = self.q0[arm] + s * sc.arm_target_rad
        qd[arm], qdd[arm] = sd * sc.arm_target_rad, sdd * sc.arm_target_rad
        return q, qd, qdd

    # --- the legs from the contact constraint -----------------------------------------
    def _jacobian(self, q, qd=None):
        """J_c [9x18] (and J̇_c q̇ [9] when qd is given) from kinematics only."""
        m, d = self.robot.mj, self._data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        if qd is None:
            return self.robot.contact_jacobian(d)
        d.qvel[:] = qd
        mujoco.mj_comVel(m, d)
        return self.robot.contact_jacobian(d, with_dot=True)

    @staticmethod
    def _solve_legs(J, rhs):
        """Per leg: x_i = J_ii⁻¹ rhs_i (J_c is block diagonal in the leg columns)."""
        out = np.empty(9)
        for i, s in enumerate(LEG_SLICES):
            rows = slice(3 * i, 3 * i + 3)
            out[3 * i:3 * i + 3] = np.linalg.solve(J[rows, s], rhs[rows])
        return out

    def _leg_velocity(self, q, qd_rest):
        """q̇_leg [9] = −J_ll⁻¹ J_l,rest q̇_rest with q̇_rest having zero leg entries."""
        J = self._jacobian(q)
        return -self._solve_legs(J, J @ qd_rest)

    def _build_leg_grid(self, h: float):
        n = int(np.ceil(self.duration_s / h)) + 1
        self._h = h
        self._grid_q = np.empty((n, 9))
        self._grid_qd = np.empty((n, 9))
        q_leg = self.q0[LEGS_ALL].copy()

        def f(t, q_leg):
            q, qd, _ = self._base_arm(t)
            q[LEGS_ALL] = q_leg
            return self._leg_velocity(q, qd)

        for k in range(n):
            t = k * h
            k1 = f(t, q_leg)
            self._grid_q[k], self._grid_qd[k] = q_leg, k1
            if k == n - 1:
                break
            k2 = f(t + h / 2, q_leg + h / 2 * k1)
            k3 = f(t + h / 2, q_leg + h / 2 * k2)
            k4 = f(t + h, q_leg + h * k3)
            q_leg = q_leg + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _leg_position(self, t: float) -> np.ndarray:
        """Cubic Hermite between the RK4 nodes (positions and exact slopes at the nodes)."""
        k = min(int(t / self._h), len(self._grid_q) - 2)
        h = self._h
        u = (t - k * h) / h
        p0, p1 = self._grid_q[k], self._grid_q[k + 1]
        m0, m1 = self._grid_qd[k] * h, self._grid_qd[k + 1] * h
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1

    def at(self, t_s: float) -> Reference:
        """The reference at time t_s (clamped to [0, duration_s])."""
        t = float(np.clip(t_s, 0.0, self.duration_s))
        q, qd, qdd = self._base_arm(t)
        if self.scenario.profile == "step":
            centres = self.robot.feet_fk(self.q0)
            q[LEGS_ALL] = self.robot.feet_ik(q[BASE], centres)
            return Reference(q=q, qd=qd, qdd=qdd)
        q[LEGS_ALL] = self._leg_position(t)
        J = self._jacobian(q)
        qd[LEGS_ALL] = -self._solve_legs(J, J @ qd)
        _, Jdot_qdot = self._jacobian(q, qd)
        qdd[LEGS_ALL] = -self._solve_legs(J, J @ qdd + Jdot_qdot)
        return Reference(q=q, qd=qd, qdd=qdd)

    def planned_contact_points(self, t_s: float) -> np.ndarray:
        """[3x3] contact points of the reference: the feet's planned positions with rolling."""
        centres = self.robot.feet_fk(self.at(t_s).q)
        return centres - np.array([0.0, 0.0, self.robot.foot_radius])
