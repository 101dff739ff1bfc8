# Frozen copy of src/tripod_estimator/tripod_estimator/sigma_kernels.py at commit 51be05b (the stance UKF before issue 24): the baseline of
# bench/estimator.py and tests/test_estimator_exactness.py. Do not edit; imports made local.
"""The UKF's sigma points and unscented correction, compiled (issue 10).

The arithmetic of one update on 33 states (67 points, 24 measured values) is about 0.2 M
flops; in numpy its dozen calls cost more in overhead than in arithmetic. These kernels do
the same steps (`tripod_estimator.ukf`) in one call each, and report instead of raising
where the numpy path has a fallback (a matrix that is not positive definite), so the caller
keeps that fallback.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

APPLIED, GATED, NOT_POSITIVE_DEFINITE = 0, 1, 2  # `unscented_correction`'s codes


@njit(cache=True, nogil=True)
def cholesky_lower(A):  # pragma: no cover - compiled
    """(L, True) with L Lᵀ = A for a symmetric positive definite A [n x n] (its lower
    triangle read); (partial L, False) when a pivot is not positive or not finite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0 or not math.isfinite(s):
            return L, False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L, True


@njit(cache=True, nogil=True)
def sigma_points(x, P, scale):  # pragma: no cover - compiled
    """([2n+1 x n] scaled sigma points χ₀ = x, χ_i = x + U_i, χ_{n+i} = x − U_i with
    UᵀU = scale·P (U = Lᵀ, rows of U the columns of L), True) for a finite positive definite
    P (symmetrized first); (undefined, False) otherwise: the caller's robust square root."""
    n = x.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.5 * (P[i, j] + P[j, i]) * scale
            if not math.isfinite(v):
                return np.empty((2 * n + 1, n)), False
            S[i, j] = v
    L, ok = cholesky_lower(S)
    sig = np.empty((2 * n + 1, n))
    if not ok:
        return sig, False
    sig[0] = x
    for i in range(n):
        for j in range(n):
            u = L[j, i]  # U[i, j]
            sig[1 + i, j] = x[j] + u
            sig[1 + n + i, j] = x[j] - u
    return sig, True


@njit(cache=True, nogil=True)
def _wrapped(v):  # pragma: no cover - compiled
    """An angle difference into [−π, π) (Python's float modulo, as numpy's)."""
    return (v + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, nogil=True)
def unscented_correction(sig, Z, x, P, z, R, Wm, Wc, wrap, gate_d2):  # pragma: no cover
    """The unscented update of `BatchedUKF.update_sigma` from its sigma points sig [N x n]
    and their measurements Z [N x m]: ẑ = Σ Wm Z, S = Σ Wc (Z − ẑ)(Z − ẑ)ᵀ + R (residuals
    wrapped where ``wrap``), P_xz = Σ Wc (χ − x)(Z − ẑ)ᵀ, d² = yᵀ S⁻¹ y; when d² <= gate_d2,
    K = P_xz S⁻¹, x + K y and P − K S Kᵀ (= P − K P_xzᵀ).

    Returns (code, d², x', P', y, K, S, P_xz): code APPLIED, GATED (x', P' are x, P), or
    NOT_POSITIVE_DEFINITE (S was not: nothing computed past P_xz, the caller's robust
    solve)."""
    N, m = Z.shape
    n = x.shape[0]
    zp = np.zeros(m)
    for i in range(N):
        for j in range(m):
            zp[j] += Wm[i] * Z[i, j]
    y = z - zp
    dZ = Z - zp
    for j in range(m):
        if wrap[j]:
            y[j] = _wrapped(y[j])
            for i in range(N):
                dZ[i, j] = _wrapped(dZ[i, j])
    wdZ = dZ * Wc.reshape(N, 1)
    S = dZ.T @ wdZ + R
    S = 0.5 * (S + S.T)
    Pxz = (sig - x).T @ wdZ  # [n x m]
    K = np.zeros((n, m))
    L, ok = cholesky_lower(S)
    if not ok:
        return NOT_POSITIVE_DEFINITE, math.nan, x, P, y, K, S, Pxz
    # S⁻¹ = L⁻ᵀL⁻¹: L⁻¹ by forward substitution (m³/6), the rest as matrix products
    Linv = np.zeros((m, m))
    for j in range(m):
        Linv[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Linv[k, j]
            Linv[i, j] = s / L[i, i]
    u = Linv @ y
    d2 = 0.0
    for i in range(m):
        d2 += u[i] * u[i]
    if not d2 <= gate_d2:  # also catches NaN
        return GATED, d2, x, P, y, K, S, Pxz
    Sinv = Linv.T @ Linv
    K[:, :] = Pxz @ Sinv
    x_new = x + K @ y
    P_new = P - K @ Pxz.T
    return APPLIED, d2, x_new, 0.5 * (P_new + P_new.T), y, K, S, Pxz
