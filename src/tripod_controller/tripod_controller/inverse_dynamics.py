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

The plain minimum-norm τ₀ splays the feet (tangential/normal ratio up to 0.72 in the issue 3
prototype) until they creep; step (3) keeps them near 0.02.

.. [MR] Mistry, Righetti: Operational space control of constrained and underactuated systems
   (RSS 2011).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripod_description import NQ, NU, RigidBodyTerms, RobotModel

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


def _selector() -> np.ndarray:
    S = np.zeros((NU, NQ))
    S[:, NQ - NU:] = np.eye(NU)
    return S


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
        self._S = _selector()

    def compute(self, terms: RigidBodyTerms, qdd_star, qd) -> IdResult:
        """terms at the current (q, q̇) of the nominal model; qdd_star [18]; qd [18] (unused:
        J̇_c q̇ comes with ``terms``; kept so callers pass the state explicitly)."""
        qdd_star = np.asarray(qdd_star, dtype=np.float64)
        if qdd_star.shape != (NQ,):
            raise ValueError(f"qdd_star: expected shape ({NQ},), got {qdd_star.shape}")
        M, h, J = terms.M, terms.h, terms.J_c
        J_pinv = np.linalg.pinv(J)
        P = np.eye(NQ) - J_pinv @ J
        # (1) constraint-consistent acceleration
        qdd_c = P @ qdd_star - J_pinv @ terms.Jdot_qdot
        # (2) minimum-norm torque through the rank-deficient P Sᵀ
        b = M @ qdd_c + h
        PSt = P @ self._S.T
        U, sv, Vt = np.linalg.svd(PSt, full_matrices=True)
        rank = int(np.sum(sv > self.rcond * sv[0]))
        tau = Vt[:rank].T @ ((U[:, :rank].T @ (P @ b)) / sv[:rank])
        # (3)-(4) spend the null space (internal foot forces) on the tangential forces
        Jt_pinv = np.linalg.pinv(J.T)
        lam = Jt_pinv @ (b - self._S.T @ tau)
        N = Vt[rank:].T
        if self.minimise_tangential and N.shape[1]:
            G = -Jt_pinv @ (self._S.T @ N)          # dλ/dz
            z, *_ = np.linalg.lstsq(G[TANGENTIAL_ROWS], -lam[TANGENTIAL_ROWS], rcond=None)
            tau = tau + N @ z
            lam = lam + G @ z
        # (5) saturation
        tau_sat = np.clip(tau, -self.tau_max, self.tau_max)
        forces = lam.reshape(3, 3)
        normal = forces[:, 2]
        tangential = np.linalg.norm(forces[:, :2], axis=1)
        ratio = tangential / np.maximum(normal, 1e-12)
        in_cone = bool(np.all(normal >= self.min_normal_force_n) and np.all(ratio <= self.mu))
        return IdResult(tau=tau_sat, tau_unsaturated=tau, qdd_c=qdd_c, foot_forces=forces,
                        in_friction_cone=in_cone, friction_ratio_max=float(ratio.max()),
                        saturated=bool(np.any(tau_sat != tau)))
