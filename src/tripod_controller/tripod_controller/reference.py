"""The desired trajectory q_d(t), q̇_d(t), q̈_d(t) of the paper's scenario (DESIGN.md section 3).

Base x-y and arm joints 1 and 3 are analytic (minimum-jerk segments or steps). The nine leg
coordinates follow from the contact constraint of the rolling feet, so that the reference is
exactly consistent with what the contacts allow:

    J_c(q_d) q̇_d = 0,        J_c(q_d) q̈_d + J̇_c q̇_d = 0                       (DESIGN.md §3)

In stance coordinates (`tripod_description.stance`) this is: the base and the arm follow the
analytic path, and each foot centre advances by its rolling, ċ = r ω_shank × ẑ. The foot
centres are that velocity integrated (RK4 on a 2 ms grid; cubic Hermite with the exact slopes
between nodes), and the legs are the inverse kinematics of the desired base pose with the feet
where they have rolled to; the leg rates come from the contacts and the leg accelerations
from their derivative, q̈_leg = −J_ll⁻¹ (J_l,rest q̈_rest + J̇_c q̇) (J_c of RobotModel: its
leg columns are block diagonal and invertible away from a straight knee).

The whole reference is tabulated once on the control grid, so a controller's lookup at a
period's stamp costs an index, not a kinematics pass (issue 10); other times are computed.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tripod_common.shapes import as_shape
from tripod_description import ACTUATED, ARM, NQ, RobotModel
from tripod_description.stance import FEET, StanceKinematics, ground_under_feet
from tripod_scenario import ScenarioConfig

LEGS_ALL = slice(6, 15)
ARM_MOVING = (0, 2)  # arm joints 1 and 3 (paper, section 3)
STAMP_EPS_S = 1e-7   # a time this close to a control period's stamp reads the table


@dataclass(frozen=True)
class Reference:
    """q [18], qd [18], qdd [18] of the desired trajectory at one time."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def min_jerk(tau, T: float):
    """Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ = t/T ∈ [0, 1] -> (s, ṡ, s̈)."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    sd = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / T
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T ** 2
    return s, sd, sdd


class ReferenceTrajectory:
    """q_d(t) of `ScenarioConfig` for a robot starting at rest at ``q0`` (default: stance).

    ``at(t_s)`` -> Reference. Times before 0 or after ``duration_s`` give the end points at
    rest. ``grid_step_s`` is the RK4 step of the feet's rolling. Immutable after
    construction, so controllers may share one.
    """

    def __init__(self, robot: RobotModel, scenario: ScenarioConfig, *, q0=None,
                 grid_step_s: float = 0.002):
        self.robot = robot
        self.scenario = scenario
        self.q0 = robot.stance_q() if q0 is None else as_shape("q0", q0, (NQ,)).copy()
        # the feet stand where q0 has them (on the plant's soft contacts: a little sunk)
        self.kinematics = StanceKinematics(robot, foot_heights=robot.feet_fk(self.q0)[:, 2],
                                           ground_heights=ground_under_feet(robot, self.q0))
        self._data = robot.make_data()  # scratch of the leg accelerations
        self.duration_s = scenario.duration_s
        c = self.q0[0:2]
        corners = list(scenario.square_corners_xy(c))
        self._waypoints = np.array([c] + corners * scenario.laps + [corners[0], c])
        starts = scenario.start_hold_s + np.concatenate(
            [[0.0], np.cumsum(scenario.segment_durations_s)])
        self._seg_start = starts[:-1]
        self._seg_T = np.array(scenario.segment_durations_s)
        c0, _ = self.kinematics.stance_of(self.q0, np.zeros(NQ))
        self._feet0 = c0[0, FEET]
        if scenario.profile == "min_jerk":
            self._build_feet_grid(grid_step_s)
        self._period_s = scenario.control_period_s
        self._table = self._tabulate(np.arange(scenario.n_steps + 1) * self._period_s)
        for a in self._table:  # `at` hands out its rows, not copies: nobody may write them
            a.setflags(write=False)

    # --- the analytic parts, for many times at once -------------------------------------
    def _base_arm(self, t: np.ndarray):
        """q, q̇, q̈ [n, 18] at times t [n] with the base and arm filled in, the legs at q0."""
        sc = self.scenario
        n = len(t)
        q, qd, qdd = np.tile(self.q0, (n, 1)), np.zeros((n, NQ)), np.zeros((n, NQ))
        xy = np.tile(self._waypoints[0], (n, 1))
        for k, (t0, T) in enumerate(zip(self._seg_start, self._seg_T)):
            a, b = self._waypoints[k], self._waypoints[k + 1]
            started = t >= t0
            if sc.profile == "step":
                xy[started] = b
                continue
            s, sd, sdd = min_jerk((t[started] - t0) / T, T)
            xy[started] = a + s[:, None] * (b - a)
            moving = started & (t < t0 + T)
            s, sd, sdd = min_jerk((t[moving] - t0) / T, T)
            qd[moving, 0:2] = sd[:, None] * (b - a)
            qdd[moving, 0:2] = sdd[:, None] * (b - a)
        q[:, 0:2] = xy
        arm = [ARM.start + j for j in ARM_MOVING]
        if sc.profile == "step":
            s, sd, sdd = (t >= sc.arm_start_s).astype(float), np.zeros(n), np.zeros(n)
        else:
            s, sd, sdd = min_jerk((t - sc.arm_start_s) / sc.arm_duration_s, sc.arm_duration_s)
        for j in arm:
            q[:, j] = self.q0[j] + s * sc.arm_target_rad
            qd[:, j], qdd[:, j] = sd * sc.arm_target_rad, sdd * sc.arm_target_rad
        return q, qd, qdd

    @staticmethod
    def _stance(q, qd, feet):
        """Stance coordinates (c [n, 15], v [n, 9]) of base/arm rows and foot centres."""
        c = np.concatenate([q[:, 0:6], q[:, ARM], feet], axis=1)
        v = np.concatenate([qd[:, 0:6], qd[:, ARM]], axis=1)
        return c, v

    # --- the feet's rolling -------------------------------------------------------------
    def _build_feet_grid(self, h: float):
        n = int(np.ceil(self.duration_s / h)) + 1
        self._h = h
        t_half = np.arange(2 * n - 1) * (h / 2)        # every node and midpoint
        q, qd, _ = self._base_arm(t_half)
        kin = self.kinematics

        def f(i, feet):  # ċ_feet at half-step index i
            c, v = self._stance(q[i:i + 1], qd[i:i + 1], feet[None])
            return kin.leg_rates(c, v)[1][0]

        self._grid_c = np.empty((n, 6))
        self._grid_cd = np.empty((n, 6))
        feet = self._feet0.copy()
        for k in range(n):
            k1 = f(2 * k, feet)
            self._grid_c[k], self._grid_cd[k] = feet, k1
            if k == n - 1:
                break
            k2 = f(2 * k + 1, feet + h / 2 * k1)
            k3 = f(2 * k + 1, feet + h / 2 * k2)
            k4 = f(2 * k + 2, feet + h * k3)
            feet = feet + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _feet(self, t: np.ndarray) -> np.ndarray:
        """[n, 6] foot centres x, y at times t: cubic Hermite between the RK4 nodes."""
        if self.scenario.profile == "step":
            return np.tile(self._feet0, (len(t), 1))
        h = self._h
        k = np.minimum((t / h).astype(int), len(self._grid_c) - 2)
        u = ((t - k * h) / h)[:, None]
        p0, p1 = self._grid_c[k], self._grid_c[k + 1]
        m0, m1 = self._grid_cd[k] * h, self._grid_cd[k + 1] * h
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1

    def _legs(self, t: np.ndarray):
        """Leg angles and rates [n, 9] of the reference at times t [n]."""
        q, qd, _ = self._base_arm(t)
        c, v = self._stance(q, qd, self._feet(t))
        angles, rates, _ = self.kinematics.kinematics(c, v)
        return angles, rates

    def _tabulate(self, t: np.ndarray):
        """q, q̇, q̈ [n, 18] at times t [n] (clamped to the scenario)."""
        t = np.clip(t, 0.0, self.duration_s)
        q, qd, qdd = self._base_arm(t)
        q[:, LEGS_ALL], qd[:, LEGS_ALL] = self._legs(t)
        if self.scenario.profile == "step":
            qd[:, LEGS_ALL] = 0.0  # steps: the legs jump with the base, at rest in between
            return q, qd, qdd
        robot, data = self.robot, self._data
        for k in range(len(t)):
            data.qpos[:], data.qvel[:] = q[k], qd[k]
            mujoco.mj_kinematics(robot.mj, data)
            mujoco.mj_comPos(robot.mj, data)
            mujoco.mj_comVel(robot.mj, data)
            J, Jd_qd = robot.contact_jacobian(data, with_dot=True)
            rest = J @ qdd[k]                  # the legs' columns of qdd are still zero
            qdd[k, LEGS_ALL] = -np.linalg.solve(J[:, LEGS_ALL], rest + Jd_qd)
        return q, qd, qdd

    def at(self, t_s: float) -> Reference:
        """The reference at time t_s (clamped to [0, duration_s]); on the control grid a table
        lookup, whose arrays are read-only rows of the table."""
        t = min(max(float(t_s), 0.0), self.duration_s)  # np.clip costs 5 us on a scalar
        k = int(round(t / self._period_s))
        q, qd, qdd = self._table
        if k < len(q) and abs(t - k * self._period_s) < STAMP_EPS_S:
            return Reference(q=q[k], qd=qd[k], qdd=qdd[k])
        q, qd, qdd = self._tabulate(np.array([t]))
        return Reference(q=q[0], qd=qd[0], qdd=qdd[0])

    def nearest_period(self, joints, first: int, last: int) -> int:
        """The control period k in [first, last] whose planned actuated joint angles are
        nearest to ``joints`` [12] (least squares, rad); of periods within 1e-8 rad² of the
        nearest, the latest (the plan dwells at rest at its corners: the robot waited there,
        it did not go back)."""
        q = self._table[0]
        first, last = max(0, int(first)), min(len(q) - 1, int(last))
        if last <= first:
            return max(first, min(last, len(q) - 1))
        d2 = np.sum((q[first:last + 1, ACTUATED] - np.asarray(joints, dtype=np.float64)) ** 2,
                    axis=1)
        return first + int(np.flatnonzero(d2 <= d2.min() + 1e-8)[-1])

    def period_of(self, t_s: float) -> int:
        """The control period of time t_s (clamped to the plan)."""
        t = min(max(float(t_s), 0.0), self.duration_s)
        return int(round(t / self._period_s))

    def planned_contact_points(self, t_s: float) -> np.ndarray:
        """[3x3] contact points of the reference: the feet's planned positions with rolling."""
        centres = self.robot.feet_fk(self.at(t_s).q)
        return centres - np.array([0.0, 0.0, self.robot.foot_radius])
