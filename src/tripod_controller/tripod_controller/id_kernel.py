"""Steps (1)-(4) of the constrained inverse dynamics, compiled (issue 10).

The same factorizations as `tripod_controller.inverse_dynamics` (its docstring has the
mathematics): a Householder QR of J_cᵀ gives J_c⁺ and the basis Q₀ of the allowed motions,
one of Aᵀ = (Q₀ᵀSᵀ)ᵀ gives A⁺ and the null space N, and the three internal forces z solve
the 3 x 3 normal equations. In numpy the step costs about 130 us, nearly all of it in the
overhead of some thirty calls on 9 x 18 matrices. Where the numpy path would take another
way (a matrix short of full row rank: the SVD; normal equations that are not positive
definite: least squares) the kernel says so and the caller takes it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def householder_qr(A):  # pragma: no cover - compiled
    """(Q [m x m] orthogonal, R [n x n] upper triangular) with A = Q[:, :n] R, A [m x n],
    m >= n (Householder reflections, R's diagonal of either sign)."""
    m, n = A.shape
    R = A.copy()
    Q = np.eye(m)
    v = np.empty(m)
    for k in range(n):
        norm = 0.0
        for i in range(k, m):
            norm += R[i, k] * R[i, k]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if R[k, k] >= 0.0 else norm
        vv = 0.0
        for i in range(k, m):
            v[i] = R[i, k]
        v[k] -= alpha
        for i in range(k, m):
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        for j in range(k, n):  # R ← H R
            s = 0.0
            for i in range(k, m):
                s += v[i] * R[i, j]
            f = 2.0 * s / vv
            for i in range(k, m):
                R[i, j] -= f * v[i]
        for i in range(m):     # Q ← Q H
            s = 0.0
            for j in range(k, m):
                s += Q[i, j] * v[j]
            f = 2.0 * s / vv
            for j in range(k, m):
                Q[i, j] -= f * v[j]
    return Q, R[:n, :n].copy()


@njit(cache=True, nogil=True)
def pinv_and_null(A, rcond):  # pragma: no cover - compiled
    """(A⁺ [n x m], null-space basis [n x (n − m)], True) of A [m x n], m <= n, by the QR of
    Aᵀ when A has full row rank (|R_ii| > 10 rcond max |R_ii|, as the numpy path decides);
    (undefined, undefined, False) otherwise."""
    m, n = A.shape
    Q, R = householder_qr(A.T.copy())
    dmin, dmax = math.inf, 0.0
    for i in range(m):
        d = abs(R[i, i])
        dmin, dmax = min(dmin, d), max(dmax, d)
    if not dmin > 10.0 * rcond * dmax:
        return np.empty((n, m)), np.empty((n, n - m)), False
    R_inv = np.zeros((m, m))  # upper triangular, by back substitution
    for j in range(m):
        R_inv[j, j] = 1.0 / R[j, j]
        for i in range(j - 1, -1, -1):
            s = 0.0
            for k in range(i + 1, j + 1):
                s += R[i, k] * R_inv[k, j]
            R_inv[i, j] = -s / R[i, i]
    return np.ascontiguousarray(Q[:, :m]) @ R_inv.T, np.ascontiguousarray(Q[:, m:]), True
    # (Aᵀ = Q₁R: A⁺ = Q₁R⁻ᵀ)


@njit(cache=True, nogil=True)
def constrained_inverse_dynamics(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond,
                                 tangential_rows, minimise_tangential):  # pragma: no cover
    """(τ [12] unsaturated, q̈*_c [18], λ [9], True) of steps (1)-(4), or False (with
    undefined arrays) where the numpy path's SVD or least squares is needed."""
    nq = M.shape[0]
    nu = nq - n_unactuated
    J_pinv, Q0, ok = pinv_and_null(J, 1e-15)  # numpy's pinv cut for J_c
    if not ok:
        return np.empty(nu), np.empty(nq), np.empty(J.shape[0]), False
    qdd_c = Q0 @ (Q0.T @ qdd_star) - J_pinv @ Jdot_qdot                  # (1)
    b = M @ qdd_c + h
    A_pinv, N, ok = pinv_and_null(np.ascontiguousarray(Q0[n_unactuated:].T), rcond)  # (2)
    if not ok:
        return np.empty(nu), qdd_c, np.empty(J.shape[0]), False
    tau = A_pinv @ (Q0.T @ b)
    JpS = np.ascontiguousarray(J_pinv[n_unactuated:])
    lam = J_pinv.T @ b - JpS.T @ tau                                     # (4)
    if minimise_tangential and N.shape[1] > 0:                           # (3)
        G = -(JpS.T @ N)
        Gt = np.ascontiguousarray(G[tangential_rows])
        H = Gt.T @ Gt
        g = -(Gt.T @ lam[tangential_rows])
        L = np.zeros_like(H)  # Cholesky of the normal equations
        k = H.shape[0]
        for j in range(k):
            s = H[j, j]
            for i in range(j):
                s -= L[j, i] * L[j, i]
            if not s > 0.0:
                return tau, qdd_c, lam, False
            L[j, j] = math.sqrt(s)
            for i in range(j + 1, k):
                t = H[i, j]
                for c in range(j):
                    t -= L[i, c] * L[j, c]
                L[i, j] = t / L[j, j]
        z = g.copy()
        for i in range(k):
            for c in range(i):
                z[i] -= L[i, c] * z[c]
            z[i] /= L[i, i]
        for i in range(k - 1, -1, -1):
            for c in range(i + 1, k):
                z[i] -= L[c, i] * z[c]
            z[i] /= L[i, i]
        tau = tau + N @ z
        lam = lam + G @ z
    return tau, qdd_c, lam, True
