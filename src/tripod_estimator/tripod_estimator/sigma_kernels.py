"""The UKF's sigma points, unscented transform and corrections, compiled (issues 10, 24).

The arithmetic of one update on 33 states (67 points, 24 measured values) is about 0.1 M
multiply-adds; in numpy its dozen calls cost more in overhead than in arithmetic. These
kernels do the steps of `tripod_estimator.ukf` in one call each, and report instead of
raising where the numpy path has a fallback (a matrix that is not positive definite), so the
caller keeps that fallback.

They compute what the numpy formulas compute, to rounding, with less arithmetic where the
sigma points' structure allows it (χ₀ = x, χ_{1+j} = x + u_j, χ_{1+n+j} = x − u_j, with u_j
the j-th column of a lower-triangular square root, so zero above row j; the weights of all
points but the centre equal):

- P_xz = Σ_j W (χ_{1+j} − x)(Z_{1+j} − Z_{1+n+j})ᵀ, only the rows where u_j is not zero, and
  no pair whose two measurements are the same (a direction h does not depend on);
- points with the same measurement as the centre enter S with their weights summed;
- P⁺ = P − BᵀB with B = L⁻¹ P_xzᵀ, S = L Lᵀ (= P − K S Kᵀ, K = P_xz S⁻¹), the lower triangle
  computed and mirrored, so P⁺ is symmetric by construction.

Relative to the numpy formulas the results differ by rounding only: the deviations
χ − x̄ of the old formulas lose the digits of x̄ (|x̄|/σ reaches 4e3 for the base height), so
the old results themselves carry ~1e-12 relative error in those entries (tests:
`tests/test_unscented_update.py`, `tests/test_step_kernels.py`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

APPLIED, GATED, NOT_POSITIVE_DEFINITE = 0, 1, 2  # the corrections' codes


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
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
    for j in range(n):
        sig[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            u = L[j, i]  # U[i, j]
            sig[1 + i, j] = x[j] + u
            sig[1 + n + i, j] = x[j] - u
    return sig, True


@njit(cache=True, nogil=True, error_model="numpy")
def _wrapped(v):  # pragma: no cover - compiled
    """An angle difference into [−π, π) (Python's float modulo, as numpy's)."""
    return (v + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, nogil=True, error_model="numpy")
def unscented_moments(Y, Wm, Wc, Q):  # pragma: no cover - compiled
    """(ȳ = Σ Wm Y [m], Σ Wc (Y − ȳ)(Y − ȳ)ᵀ + Q [m x m]) of points Y [N x m]: the
    prediction's unscented transform. Symmetric by construction (the lower triangle,
    mirrored)."""
    N, m = Y.shape
    mean = np.zeros(m)
    for i in range(N):
        w = Wm[i]
        for j in range(m):
            mean[j] += w * Y[i, j]
    C = np.zeros((m, m))
    d = np.empty(m)
    for i in range(N):
        w = Wc[i]
        for j in range(m):
            d[j] = Y[i, j] - mean[j]
        for r in range(m):
            a = w * d[r]
            for c in range(r + 1):
                C[r, c] += a * d[c]
    for r in range(m):
        for c in range(r + 1):
            v = C[r, c] + 0.5 * (Q[r, c] + Q[c, r])
            C[r, c] = v
            C[c, r] = v
    return mean, C


@njit(cache=True, nogil=True, error_model="numpy")
def _same_row(Z, i, k):  # pragma: no cover - compiled
    """Rows i and k of Z equal, bit for bit."""
    for j in range(Z.shape[1]):
        a, b = Z[i, j], Z[k, j]
        if not (a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))):
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _forward(L, B):  # pragma: no cover - compiled
    """B ← L⁻¹ B in place, L [m x m] lower triangular, B [m x k] (row axpys)."""
    m, k = B.shape
    for i in range(m):
        for p in range(i):
            a = L[i, p]
            for c in range(k):
                B[i, c] -= a * B[p, c]
        d = L[i, i]
        for c in range(k):
            B[i, c] /= d


@njit(cache=True, nogil=True, error_model="numpy")
def _gain_step(x, P, B, u):  # pragma: no cover - compiled
    """(x + Bᵀu, P − BᵀB) with B = L⁻¹ P_xzᵀ [m x n], u = L⁻¹ y: the Kalman correction
    (K y and K S Kᵀ with K = P_xz S⁻¹, S = L Lᵀ); P read as its symmetric part, the result
    symmetric by construction."""
    m, n = B.shape
    x_new = x.copy()
    for i in range(m):
        a = u[i]
        for r in range(n):
            x_new[r] += B[i, r] * a
    G = np.zeros((n, n))
    for i in range(m):
        for r in range(n):
            a = B[i, r]
            for c in range(r + 1):
                G[r, c] += a * B[i, c]
    P_new = np.empty((n, n))
    for r in range(n):
        for c in range(r + 1):
            v = 0.5 * (P[r, c] + P[c, r]) - G[r, c]
            P_new[r, c] = v
            P_new[c, r] = v
    return x_new, P_new


@njit(cache=True, nogil=True, error_model="numpy")
def unscented_correction(sig, Z, x, P, z, R, Wm, Wc, wrap, gate_d2):  # pragma: no cover
    """The unscented update of `BatchedUKF.update_sigma` from its scaled sigma points sig
    [2n+1 x n] (χ₀ = x, χ_{1+j} = x + u_j, χ_{1+n+j} = x − u_j, u_j zero above row j; Wc
    equal but for the centre) and their measurements Z [2n+1 x m]: ẑ = Σ Wm Z,
    S = Σ Wc (Z − ẑ)(Z − ẑ)ᵀ + R (residuals wrapped where ``wrap``),
    P_xz = Σ Wc (χ − x)(Z − ẑ)ᵀ, d² = yᵀ S⁻¹ y; when d² <= gate_d2, x + K y and P − K S Kᵀ
    (K = P_xz S⁻¹), symmetric.

    Returns (code, d², x', P', y, S, P_xz): code APPLIED, GATED (x', P' are x, P), or
    NOT_POSITIVE_DEFINITE (S was not: nothing computed past P_xz, the caller's robust
    solve)."""
    N, m = Z.shape
    n = x.shape[0]
    zp = np.zeros(m)
    for i in range(N):
        w = Wm[i]
        for j in range(m):
            zp[j] += w * Z[i, j]
    y = np.empty(m)
    for j in range(m):
        y[j] = z[j] - zp[j]
    dZ = np.empty((N, m))
    for i in range(N):
        for j in range(m):
            dZ[i, j] = Z[i, j] - zp[j]
    for j in range(m):
        if wrap[j]:
            y[j] = _wrapped(y[j])
            for i in range(N):
                dZ[i, j] = _wrapped(dZ[i, j])
    # S: the points measured as the centre is (directions h does not see) as one, their
    # weights summed
    S = np.zeros((m, m))
    w0 = Wc[0]
    for i in range(1, N):
        if _same_row(Z, i, 0):
            w0 += Wc[i]
            continue
        w = Wc[i]
        for r in range(m):
            a = w * dZ[i, r]
            for c in range(r + 1):
                S[r, c] += a * dZ[i, c]
    for r in range(m):
        a = w0 * dZ[0, r]
        for c in range(r + 1):
            S[r, c] += a * dZ[0, c]
    for r in range(m):
        for c in range(r + 1):
            v = S[r, c] + 0.5 * (R[r, c] + R[c, r])
            S[r, c] = v
            S[c, r] = v
    # P_xz from the pairs: row r of χ_{1+j} − x is zero for r < j
    half = (N - 1) // 2
    w = Wc[1]
    Pxz = np.zeros((n, m))
    D = np.empty(m)
    for j in range(half):
        if _same_row(Z, 1 + j, 1 + half + j):
            continue
        for k in range(m):
            D[k] = w * (dZ[1 + j, k] - dZ[1 + half + j, k])
        for r in range(j, n):
            a = sig[1 + j, r] - x[r]
            for k in range(m):
                Pxz[r, k] += a * D[k]
    L, ok = cholesky_lower(S)
    if not ok:
        return NOT_POSITIVE_DEFINITE, math.nan, x, P, y, S, Pxz
    u = np.empty((m, 1))
    for i in range(m):
        u[i, 0] = y[i]
    _forward(L, u)
    d2 = 0.0
    for i in range(m):
        d2 += u[i, 0] * u[i, 0]
    if not d2 <= gate_d2:  # also catches NaN
        return GATED, d2, x, P, y, S, Pxz
    B = np.empty((m, n))
    for r in range(n):
        for k in range(m):
            B[k, r] = Pxz[r, k]
    _forward(L, B)
    x_new, P_new = _gain_step(x, P, B, u[:, 0])
    return APPLIED, d2, x_new, P_new, y, S, Pxz


@njit(cache=True, nogil=True, error_model="numpy")
def linear_correction(x, P, z, idx, R, wrap, gate_d2):  # pragma: no cover - compiled
    """The Kalman update of `BatchedUKF.update_linear` for z = x[idx] + v, v ~ N(0, R):
    y = z − x[idx] (wrapped where ``wrap``), S = P[idx, idx] + R, d² = yᵀS⁻¹y; when
    d² <= gate_d2, x + K y and the Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ with
    K = P[:, idx] S⁻¹, symmetrized; the products with I − KH taken on the m columns of
    idx only.

    Returns (code, d², x', P', y, S, Kᵀ) with the codes of `unscented_correction` (Kᵀ
    only when APPLIED)."""
    n, m = x.shape[0], idx.shape[0]
    y = np.empty(m)
    S = np.empty((m, m))
    for a in range(m):
        v = z[a] - x[idx[a]]
        y[a] = _wrapped(v) if wrap[a] else v
    for a in range(m):
        for b in range(m):
            S[a, b] = P[idx[a], idx[b]] + R[a, b]
    for a in range(m):
        for b in range(a):
            v = 0.5 * (S[a, b] + S[b, a])
            S[a, b] = v
            S[b, a] = v
    Kt = np.empty((m, n))
    L, ok = cholesky_lower(S)
    if not ok:
        return NOT_POSITIVE_DEFINITE, math.nan, x, P, y, S, Kt
    u = np.empty((m, 1))
    for i in range(m):
        u[i, 0] = y[i]
    _forward(L, u)
    d2 = 0.0
    for i in range(m):
        d2 += u[i, 0] * u[i, 0]
    if not d2 <= gate_d2:
        return GATED, d2, x, P, y, S, Kt
    # K = P[:, idx] S⁻¹: Kᵀ = L⁻ᵀ (L⁻¹ P[idx, :])
    for a in range(m):
        for r in range(n):
            Kt[a, r] = P[idx[a], r]
    _forward(L, Kt)
    for i in range(m - 1, -1, -1):  # back substitution with Lᵀ
        for p in range(i + 1, m):
            a = L[p, i]
            for r in range(n):
                Kt[i, r] -= a * Kt[p, r]
        d = L[i, i]
        for r in range(n):
            Kt[i, r] /= d
    x_new = x.copy()
    for a in range(m):
        for r in range(n):
            x_new[r] += Kt[a, r] * y[a]
    # A P with A = I − K H: P − K P[idx, :]
    AP = P.copy()
    for a in range(m):
        for r in range(n):
            k = Kt[a, r]
            for c in range(n):
                AP[r, c] -= k * P[idx[a], c]
    # (A P) Aᵀ = A P − (A P)[:, idx] Kᵀ
    APA = AP.copy()
    for r in range(n):
        for a in range(m):
            v = AP[r, idx[a]]
            for c in range(n):
                APA[r, c] -= v * Kt[a, c]
    # + K R Kᵀ
    KR = np.zeros((n, m))
    for r in range(n):
        for a in range(m):
            for b in range(m):
                KR[r, b] += Kt[a, r] * R[a, b]
    P_new = np.empty((n, n))
    for r in range(n):
        for c in range(r + 1):
            v = 0.0
            for b in range(m):
                v += KR[r, b] * Kt[b, c]
            w = 0.0
            for b in range(m):
                w += KR[c, b] * Kt[b, r]
            s = 0.5 * ((APA[r, c] + v) + (APA[c, r] + w))
            P_new[r, c] = s
            P_new[c, r] = s
    return APPLIED, d2, x_new, P_new, y, S, Kt
