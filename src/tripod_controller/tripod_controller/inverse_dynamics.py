r"""Constrained inverse dynamics: any desired q̈* -> joint torques, shared by all three laws.

Support phase (DESIGN.md section 3), S = [0 I₁₂], λ [9] the foot forces on the robot:

    M q̈ + h = Sᵀτ + J_cᵀλ (+ d),        J_c q̈ + J̇_c q̇ = 0

With the orthogonal projector P = I − J_c⁺J_c onto the motions the contacts allow
(Aghili 2005; [MR]):

    (1) q̈*_c = P q̈* − J_c⁺ J̇_c q̇                  (the constraint-consistent part of q̈*)
    (2) τ₀ = (P Sᵀ)⁺ P (M q̈*_c + h)                 (rcond 1e-8: P Sᵀ has rank 9 of 12)
    (3) τ = τ₀ + N z, N [12x3] the null space of P Sᵀ (internal forces between the feet),
        z = argmin ‖T λ(τ)‖², T the tangential (x, y) rows of the foot forces
    (4) λ = (J_cᵀ)⁺ (M q̈*_c + h − Sᵀτ)               (the foot forces the torques imply)
    (5) saturate τ to the motor limits.

One factorization serves every pseudo-inverse of J_c: the QR factorization J_cᵀ = [Q₁ Q₀] R
(J_c has full row rank 9 in stance) gives J_c⁺ = Q₁ R⁻ᵀ, (J_cᵀ)⁺ = (J_c⁺)ᵀ and P = Q₀ Q₀ᵀ
with Q₀ (18 x 9) an orthonormal basis of the motions the contacts allow, so P Sᵀ = Q₀ A,
A = Q₀ᵀ Sᵀ (9 x 12), and (P Sᵀ)⁺ P = A⁺ Q₀ᵀ: step (2) needs only the QR of Aᵀ, whose last
three columns of Q are the null space N of step (3). This gives the pseudo-inverses of the
SVD definition (rcond 1e-8) whenever both matrices have full row rank, which R's diagonal
tells; otherwise (a singular leg) the SVD path does exactly that. The steps run compiled
(`tripod_controller.id_kernel`, Householder QR); the numpy path (LAPACK directly: numpy's
wrappers cost more than the factorizations at this size) takes the SVD and least-squares
cases.

The plain minimum-norm τ₀ splays the feet (tangential/normal ratio up to 0.72 in the issue 3
prototype) until they creep; step (3) keeps them near 0.02.

.. [MR] Mistry, Righetti: Operational space control of constrained and underactuated systems
   (RSS 2011).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgeqrf, dorgqr, dposv, dtrtri

from tripod_common.shapes import as_shape
from tripod_controller import id_kernel
from tripod_description import N_CONTACT, NQ, NU, RigidBodyTerms, RobotModel

RCOND = 1e-8  # singular values of P Sᵀ are about 1 or about 1e-15 (issue 3); 1e-15 kept one
TANGENTIAL_ROWS = np.array([0, 1, 3, 4, 6, 7])  # x, y of each foot in λ [9]


@dataclass(frozen=True)
class IdResult:
    """tau [12] saturated torques; tau_unsaturated [12]; qdd_c [18] the constraint-consistent
    acceleration they produce on the nominal model (when not saturated); foot_forces [3x3]
    world forces of the ground on each foot; in_friction_cone: every normal force ≥
    ``min_normal_force_n`` and every tangential/normal ratio ≤ μ; friction_ratio_max;
    saturated: some torque was clipped."""

    tau: np.ndarray
    tau_unsaturated: np.ndarray
    qdd_c: np.ndarray
    foot_forces: np.ndarray
    in_friction_cone: bool
    friction_ratio_max: float
    saturated: bool


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _rank(sv: np.ndarray, rcond: float) -> int:
    return int(np.count_nonzero(sv > rcond * sv[0])) if sv.size and sv[0] > 0 else 0


_UPPER: dict[int, np.ndarray] = {}


def _upper(m: int) -> np.ndarray:
    """The upper-triangle mask of an m x m matrix (np.triu costs ten times a product)."""
    if m not in _UPPER:
        _UPPER[m] = np.triu(np.ones((m, m)))
    return _UPPER[m]


def _pinv_and_null(A: np.ndarray, rcond: float):
    """(A⁺ [n x m], orthonormal basis of the null space of A [n x (n − rank)]) of A [m x n],
    m <= n, by the QR of Aᵀ when A has full row rank (|R_ii| > rcond max |R_ii|), else by
    the SVD with the cut rcond."""
    m, n = A.shape
    qr, tau, _, info = dgeqrf(A.T)
    d = np.abs(qr.diagonal())
    if info == 0 and d.min() > 10.0 * rcond * d.max():  # margin: |R_ii| bound σ_min loosely
        R_inv, info = dtrtri(qr[:m], lower=0)           # upper triangle; the rest is stale
        full = np.zeros((n, n))
        full[:, :m] = qr
        Q, _, info_q = dorgqr(full, tau)
        if info == 0 and info_q == 0:
            return Q[:, :m] @ (R_inv * _upper(m)).T, Q[:, m:]
    U, sv, Vt = np.linalg.svd(A, full_matrices=True)
    r = _rank(sv, rcond)
    return (Vt[:r].T / sv[:r]) @ U[:, :r].T, Vt[r:].T


class ConstrainedInverseDynamics:
    """Steps (1)-(5) above for a nominal `RobotModel`.

    ``friction_coefficient`` μ for the cone check defaults to the smaller of the foot's and
    the floor's sliding friction in the MJCF.
    """

    def __init__(self, robot: RobotModel, *, rcond: float = RCOND,
                 friction_coefficient: float | None = None, min_normal_force_n: float = 0.0,
                 minimise_tangential: bool = True):
        if not (np.isfinite(rcond) and 0 < rcond < 1):
            raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
        if friction_coefficient is None:
            friction_coefficient = float(min(robot.mj.geom("leg1_foot").friction[0],
                                             robot.mj.geom("floor").friction[0]))
        if not (np.isfinite(friction_coefficient) and friction_coefficient > 0):
            raise ValueError(f"friction_coefficient must be > 0, got {friction_coefficient!r}")
        self.robot = robot
        self.rcond = float(rcond)
        self.mu = float(friction_coefficient)
        self.min_normal_force_n = float(min_normal_force_n)
        self.minimise_tangential = bool(minimise_tangential)
        self.tau_max = robot.torque_limits
        self._joints = slice(NQ - NU, NQ)  # S = [0 I]: Sᵀτ fills the actuated coordinates

    def compute(self, terms: RigidBodyTerms, qdd_star, qd=None) -> IdResult:
        """terms at the current (q, q̇) of the nominal model; qdd_star [18] (``qd`` is
        unused: J̇_c q̇ comes with ``terms``)."""
        qdd_star = as_shape("qdd_star", qdd_star, (NQ,))
        tau, qdd_c, lam, tau_sat = np.empty(NU), np.empty(NQ), np.empty(N_CONTACT), np.empty(NU)
        ok, ratio_max, in_cone, saturated = id_kernel.inverse_dynamics_step(
            _f64(terms.M), _f64(terms.h), _f64(terms.J_c), _f64(terms.Jdot_qdot), qdd_star,
            NQ - NU, self.rcond, TANGENTIAL_ROWS, self.minimise_tangential, self.tau_max,
            self.mu, self.min_normal_force_n, tau, qdd_c, lam, tau_sat)
        if not ok:  # short of full rank, or degenerate normal equations: numpy's way
            tau, qdd_c, lam = self._steps(terms, qdd_star)
            # (5) saturation, and the friction cone of the forces
            tau_sat, ratio_max, in_cone, saturated = id_kernel.saturate_and_check_cone(
                tau, lam, self.tau_max, self.mu, self.min_normal_force_n)
        return IdResult(tau=tau_sat, tau_unsaturated=tau, qdd_c=qdd_c,
                        foot_forces=lam.reshape(3, 3), in_friction_cone=in_cone,
                        friction_ratio_max=ratio_max, saturated=saturated)

    def _steps(self, terms: RigidBodyTerms, qdd_star: np.ndarray):
        """Steps (1)-(4) in numpy, with the SVD where a matrix is short of full row rank and
        least squares for degenerate normal equations: (τ, q̈*_c, λ)."""
        M, h, J = terms.M, terms.h, terms.J_c
        # one factorization of J_c: J⁺ and the basis Q₀ of the allowed motions (P = Q₀Q₀ᵀ)
        J_pinv, Q0 = _pinv_and_null(J, 1e-15)          # numpy's pinv cut for J_c
        # (1) constraint-consistent acceleration
        qdd_c = Q0 @ (Q0.T @ qdd_star) - J_pinv @ terms.Jdot_qdot
        # (2) τ₀ = A⁺ Q₀ᵀ b, A = Q₀ᵀ Sᵀ
        b = M @ qdd_c + h
        A_pinv, N = _pinv_and_null(Q0[self._joints].T, self.rcond)
        tau = A_pinv @ (Q0.T @ b)
        # (3)-(4) spend the null space (internal foot forces) on the tangential forces
        JpS = J_pinv[self._joints]                       # S J⁺ [12 x 9]
        lam = J_pinv.T @ b - JpS.T @ tau                 # λ = (J⁺)ᵀ (b − Sᵀτ)
        if self.minimise_tangential and N.shape[1]:
            G = -JpS.T @ N                               # dλ/dz = −(J⁺)ᵀ Sᵀ N
            Gt = G[TANGENTIAL_ROWS]
            z, info = dposv(Gt.T @ Gt, -Gt.T @ lam[TANGENTIAL_ROWS])[1:]  # normal equations
            if info != 0:  # G_T short of rank 3 (a degenerate stance): the minimum-norm z
                z = np.linalg.lstsq(Gt, -lam[TANGENTIAL_ROWS], rcond=None)[0]
            tau = tau + N @ z
            lam = lam + G @ z
        return tau, qdd_c, lam
