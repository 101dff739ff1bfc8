r"""The nominal robot's contact dynamics over one control period, in stance coordinates.

One model, two users (DESIGN.md section 4, issue 15): the estimator's process model and the
controller's prediction of the state at the time its command will be applied. A state is
x = [c (15), v (9), a (9)], the stance position and velocity of `tripod_description.stance`
and an unmodelled acceleration a on the nine degrees of freedom. One period T under the
applied torque τ [12] (zero-order hold, as the plant applies it):

    (1) at the mean x̄: q̈ from the rigid-contact dynamics M q̈ + h = Sᵀτ + J_cᵀλ,
        J_c q̈ + J̇_c q̇ = 0 (`constrained_acceleration`, eq. 1 of [GEA] with the feet held),
        v̇(x̄) = [q̈_base; q̈_arm];
    (2) for every state of a batch (the UKF's sigma points): v⁺ = v + T (v̇(x̄) + a),
        c⁺ = c + T v̄ on the base and the arm, v̄ = (v + v⁺)/2, and each foot centre advances
        by its own rolling r ω_shank × ẑ at (c, v̄); a⁺ = a.

On uneven ground the estimator's state carries the feet's heights too (issue 28, the feet as
3-D landmarks): x = [c (15), v (9), a (9), h (3)] (36), the heights last, so that the 33-state
layout is the first 33 entries of the 36-state one (every index the same; one kernel for
both, the flat-ground numbers unchanged). Rolling on ground taken level under each foot does
not change a foot centre's height: h⁺ = h (the estimator's random walk is the rest: rolling on
a slope, sinking into the soft contact).

The dynamics are taken at the mean only: across the sigma points (spread ~1e-4 rad, ~1e-2
rad/s) the acceleration changes by ∂v̇/∂x δx ≈ 10 1/s x 1e-2 rad/s (joint damping over
armature, the largest rate) = 0.1 rad/s², 2e-4 rad/s over a period, a hundredth of the
process noise on the velocities, while one dynamics evaluation costs as much as the rest of a
filter step. The kinematics, which carry the contacts, are exact for every point.

.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from tripod_description.robot_model import NQ, NU, RobotModel, constrained_acceleration
from tripod_description.stance import (
    NC,
    NH,
    NV,
    StanceKinematics,
    generalized_kernel,
    stance_kinematics_rows,
)

C = slice(0, NC)               # stance position
V = slice(NC, NC + NV)         # stance velocity
A = slice(NC + NV, NC + 2 * NV)  # unmodelled acceleration
NX = NC + 2 * NV               # 33
H = slice(NX, NX + NH)         # the foot heights, when learned (the 36-state layout)
NX_HEIGHTS = NX + NH           # 36


@njit(cache=True, nogil=True, error_model="numpy")
def propagate_kernel(X, vdot, T, legs, out):  # pragma: no cover - compiled
    """Step (2) for every row of X [N, 33] (or [N, 36]: the foot heights last, carried
    over) into out (one compiled pass: numpy's slicing of a 67 x 33 batch cost more than its
    arithmetic, issue 10). Only the rolling of the feet is asked of the kinematics (no joint
    angles), and rows whose legs read what row 0's read (`stance_kinematics_rows`) take row
    0's rolling. legs [3, 10]: the kinematics' table (foot heights and rolling radii apart
    since issue 28). Numba compiles the callee into this kernel and keys its cache on this
    file alone: a change of the kinematics needs a change here for a cached build to see it
    (issue 28: the kinematics read the heights from c [N, 18])."""
    n_rows = X.shape[0]
    nh = X.shape[1] - NX  # 3 with the foot heights, else 0
    v_mid = np.empty((n_rows, NV))
    for n in range(n_rows):
        for k in range(NV):
            v0 = X[n, NC + k]
            v1 = v0 + T * (vdot[k] + X[n, NC + NV + k])
            v_mid[n, k] = 0.5 * (v0 + v1)
            out[n, NC + k] = v1
            out[n, NC + NV + k] = X[n, NC + NV + k]
    rates, rolling = np.empty((n_rows, 9)), np.empty((n_rows, 6))
    c = np.empty((n_rows, NC + nh))
    for n in range(n_rows):
        for k in range(NC):
            c[n, k] = X[n, k]
        for k in range(nh):
            c[n, NC + k] = X[n, NX + k]
            out[n, NX + k] = X[n, NX + k]  # h⁺ = h
    stance_kinematics_rows(c, v_mid, legs, np.empty((0, 9)), rates, rolling)
    for n in range(n_rows):
        for k in range(9):  # base pose and arm
            out[n, k] = X[n, k] + T * v_mid[n, k]
        for k in range(6):  # foot centres
            out[n, 9 + k] = X[n, 9 + k] + T * rolling[n, k]


class StanceDynamics:
    """One control period of the stance state: `acceleration` at one state, `propagate` a
    batch with it, `step` one state (both together)."""

    def __init__(self, robot: RobotModel, kinematics: StanceKinematics | None = None, *,
                 period_s: float):
        self.robot = robot
        self.kinematics = kinematics or StanceKinematics(robot)
        self.period_s = float(period_s)
        self._data = robot.make_data()
        self._force = np.zeros(NQ)
        self._terms_key: bytes | None = None  # (q, q̇) bytes of the terms kept (`acceleration`)
        self._terms = None

    def generalized(self, x: np.ndarray):
        """(q [18], q̇ [18]) of one stance state x [24, 33 or 36 (the foot heights last)]."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 1 or x.shape[0] < NC + NV:
            raise ValueError(f"x: expected a vector of at least {NC + NV}, got {x.shape}")
        q, qd = np.empty((1, NQ)), np.empty((1, NQ))
        if x.shape[0] < NX_HEIGHTS:
            generalized_kernel(x[None, C], x[None, V], self.kinematics.legs, q, qd)
        else:  # the foot heights after c (`stance_kinematics_rows`' c [N, 18])
            generalized_kernel(np.concatenate([x[C], x[H]])[None], x[None, V],
                               self.kinematics.legs, q, qd)
        return q[0], qd[0]

    def acceleration(self, x: np.ndarray, tau: np.ndarray, generalized=None) -> np.ndarray:
        """v̇ [9] at the stance state x under τ [12]: step (1). Non-finite where the dynamics
        are singular (the caller treats the prediction as failed). ``generalized``: x's
        (q, q̇) if the caller has them already (`generalized(x)`, computed once).

        The robot's terms at (q, q̇) are kept for the next call at the same (q, q̇), bit for
        bit: a second torque at the same state (the estimator's prediction of the held
        torque beside the command's) costs the constrained solve alone."""
        q, qd = self.generalized(x) if generalized is None else generalized
        key = q.tobytes() + qd.tobytes()
        if key != self._terms_key:
            self._terms = self.robot.terms(self._data, q, qd, geometry=False)
            self._terms_key = key
        self._force[NQ - NU:] = tau
        try:
            qdd, _ = constrained_acceleration(self._terms, self._force)
        except np.linalg.LinAlgError:
            return np.full(NV, np.nan)
        vdot = np.empty(NV)
        vdot[:6], vdot[6:] = qdd[0:6], qdd[15:18]
        return vdot

    def propagate(self, X: np.ndarray, vdot: np.ndarray) -> np.ndarray:
        """States X [N, 33 or 36] one period on, with the mean's v̇ [9]: step (2)."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        vdot = np.ascontiguousarray(vdot, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] not in (NX, NX_HEIGHTS) or vdot.shape != (NV,):
            raise ValueError(f"X [N, {NX} or {NX_HEIGHTS}] and vdot [{NV}] expected, got "
                             f"{X.shape}, {vdot.shape}")
        out = np.empty_like(X)
        propagate_kernel(X, vdot, self.period_s, self.kinematics.legs, out)
        return out

    def step(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """One state x [33 or 36] one period on under τ [12]: (1) then (2)."""
        return self.propagate(x[None], self.acceleration(x, tau))[0]
