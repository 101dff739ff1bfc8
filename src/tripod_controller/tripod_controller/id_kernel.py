"""Steps (1)-(5) of the constrained inverse dynamics, compiled (issues 10, 24).

The same factorizations as `tripod_controller.inverse_dynamics` (its docstring has the
mathematics): a Householder QR of J_cᵀ = [Q₁ Q₀] R gives J_c⁺ = Q₁R⁻ᵀ and the basis Q₀ of
the allowed motions, one of Aᵀ = Q₀ᵀ Sᵀ... transposed (Q₀'s actuated rows) gives A⁺ and the
null space N, and the three internal forces z solve the 3 x 3 normal equations. The
reflectors are kept and applied to vectors (a reflection costs 2(18 − k) products) instead
of forming Q, J_c⁺ or A⁺ and multiplying by them: each product becomes a triangular solve
and one or two sweeps of reflections, a third of the arithmetic and no BLAS call on
matrices of 9 x 18, whose overhead was most of the cost (issue 24). In numpy the steps cost
about 130 us, nearly all of it in the overhead of some thirty calls on 9 x 18 matrices. Where
the numpy path would take another way (a matrix short of full row rank: the SVD; normal
equations that are not positive definite: least squares) the kernel says so and the caller
takes it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _reflectors(A, V, f):  # pragma: no cover - compiled
    """Householder QR of A [m x n], m >= n, in place: A's upper n x n triangle becomes R
    (diagonal of either sign), column k of V [m x n] the vector v_k (zero above k) of the
    reflection H_k = I − f_k v_k v_kᵀ (f_k = 0: H_k = I), so A = H_0 ⋯ H_{n−1} [R; 0]."""
    m, n = A.shape
    s = np.empty(n)
    for k in range(n):
        f[k] = 0.0
        norm = 0.0
        for i in range(k, m):
            V[i, k] = A[i, k]
            norm += A[i, k] * A[i, k]
        for i in range(k):
            V[i, k] = 0.0
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        V[k, k] -= -norm if A[k, k] >= 0.0 else norm
        vv = 0.0
        for i in range(k, m):
            vv += V[i, k] * V[i, k]
        if vv == 0.0:
            continue
        f[k] = 2.0 / vv
        _reflect(V, f, k, A, k, s)


@njit(cache=True, nogil=True)
def _reflect(V, f, k, X, first, s):  # pragma: no cover - compiled
    """X[:, first:] ← H_k X[:, first:] (s [≥ columns] scratch). Rows outer, columns inner:
    each column's sum runs in the same order as one vector's would, the columns' sums side by
    side (independent chains the processor overlaps)."""
    m, p = X.shape
    for j in range(first, p):
        s[j] = 0.0
    for i in range(k, m):
        v = V[i, k]
        for j in range(first, p):
            s[j] += v * X[i, j]
    for j in range(first, p):
        s[j] *= f[k]
    for i in range(k, m):
        v = V[i, k]
        for j in range(first, p):
            X[i, j] -= s[j] * v


@njit(cache=True, nogil=True)
def _reflect_vector(V, f, k, x):  # pragma: no cover - compiled
    """x ← H_k x, x [m] (`_reflect` for one column, without its column loops)."""
    s = 0.0
    for i in range(k, V.shape[0]):
        s += V[i, k] * x[i]
    s *= f[k]
    for i in range(k, V.shape[0]):
        x[i] -= s * V[i, k]


@njit(cache=True, nogil=True)
def _qt_vector(V, f, x):  # pragma: no cover - compiled
    """x ← Qᵀ x, x [m]."""
    for k in range(V.shape[1]):
        if f[k] != 0.0:
            _reflect_vector(V, f, k, x)


@njit(cache=True, nogil=True)
def _q_vector(V, f, x):  # pragma: no cover - compiled
    """x ← Q x, x [m]."""
    for k in range(V.shape[1] - 1, -1, -1):
        if f[k] != 0.0:
            _reflect_vector(V, f, k, x)


@njit(cache=True, nogil=True)
def _apply_qt(V, f, X, s):  # pragma: no cover - compiled
    """X ← Qᵀ X = H_{n−1} ⋯ H_0 X, in place, X [m x p] (Q of `_reflectors`)."""
    for k in range(V.shape[1]):
        if f[k] != 0.0:
            _reflect(V, f, k, X, 0, s)


@njit(cache=True, nogil=True)
def _apply_q(V, f, X, s):  # pragma: no cover - compiled
    """X ← Q X = H_0 ⋯ H_{n−1} X, in place, X [m x p]."""
    for k in range(V.shape[1] - 1, -1, -1):
        if f[k] != 0.0:
            _reflect(V, f, k, X, 0, s)


@njit(cache=True, nogil=True)
def _full_rank(R, n, rcond):  # pragma: no cover - compiled
    """|R_ii| > 10 rcond max |R_ii| (the numpy path's test: |R_ii| bound σ_min loosely)."""
    dmin, dmax = math.inf, 0.0
    for i in range(n):
        d = abs(R[i, i])
        dmin, dmax = min(dmin, d), max(dmax, d)
    return dmin > 10.0 * rcond * dmax


@njit(cache=True, nogil=True)
def _solve_rt(R, y, n):  # pragma: no cover - compiled
    """y ← R⁻ᵀ y on its first n entries (R upper triangular: forward substitution)."""
    for i in range(n):
        s = y[i]
        for k in range(i):
            s -= R[k, i] * y[k]
        y[i] = s / R[i, i]


@njit(cache=True, nogil=True)
def _solve_r(R, y, n):  # pragma: no cover - compiled
    """y ← R⁻¹ y on its first n entries (back substitution)."""
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= R[i, k] * y[k]
        y[i] = s / R[i, i]


@njit(cache=True, nogil=True)
def inverse_dynamics_into(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond, tangential_rows,
                          minimise_tangential, tau, qdd_c, lam):  # pragma: no cover
    """Steps (1)-(4) into tau [12] (unsaturated), qdd_c [18], lam [9]; True, or False where
    the numpy path's SVD or least squares is needed (the outputs then undefined).

    With J_cᵀ = Q [R; 0] (Q = [Q₁ Q₀]): (1) q̈*_c = Q [−R⁻ᵀ J̇_c q̇; (Qᵀq̈*)₀] (P q̈* = Q₀Q₀ᵀq̈*,
    J_c⁺y = Q₁R⁻ᵀy); (2) with Q₀'s actuated rows Q₀,a = Aᵀ = Q' [R'; 0]:
    τ₀ = Q' [R'⁻ᵀ (Qᵀb)₀; 0] and N = Q' [0; I]; (4) λ = R⁻¹ (Qᵀ(b − Sᵀτ))₁ ((J_cᵀ)⁺ =
    R⁻¹Q₁ᵀ); (3) dλ/dz = G = −R⁻¹ (Qᵀ Sᵀ N)₁."""
    nc, nq = J.shape
    nu = nq - n_unactuated
    nf = nq - nc  # allowed motions, 9
    s = np.empty(nq)  # the reflections' scratch
    # J_cᵀ = Q [R; 0]
    Jt = np.empty((nq, nc))
    for i in range(nc):
        for j in range(nq):
            Jt[j, i] = J[i, j]
    V1, f1 = np.empty((nq, nc)), np.empty(nc)
    _reflectors(Jt, V1, f1)
    if not _full_rank(Jt, nc, 1e-15):  # numpy's pinv cut for J_c
        return False
    # (1) q̈*_c
    y = np.empty(nq)
    for i in range(nq):
        y[i] = qdd_star[i]
    _qt_vector(V1, f1, y)
    for i in range(nc):
        y[i] = -Jdot_qdot[i]
    _solve_rt(Jt, y, nc)
    _q_vector(V1, f1, y)
    for i in range(nq):
        qdd_c[i] = y[i]
    b = np.empty(nq)
    for i in range(nq):
        d = 0.0
        for j in range(nq):
            d += M[i, j] * qdd_c[j]
        b[i] = h[i] + d
    # Q₀ = Q [0; I]: its actuated rows are Aᵀ [nu x nf]
    Q0 = np.zeros((nq, nf))
    for c in range(nf):
        Q0[nc + c, c] = 1.0
    _apply_q(V1, f1, Q0, s)
    At = np.empty((nu, nf))
    for i in range(nu):
        for c in range(nf):
            At[i, c] = Q0[n_unactuated + i, c]
    V2, f2 = np.empty((nu, nf)), np.empty(nf)
    _reflectors(At, V2, f2)
    if not _full_rank(At, nf, rcond):
        return False
    # (2) τ₀ = A⁺ Q₀ᵀ b = Q' [R'⁻ᵀ (Qᵀb)₀; 0]
    qb = np.empty(nq)
    for i in range(nq):
        qb[i] = b[i]
    _qt_vector(V1, f1, qb)
    t = np.zeros(nu)
    for i in range(nf):
        t[i] = qb[nc + i]
    _solve_rt(At, t, nf)
    _q_vector(V2, f2, t)
    for i in range(nu):
        tau[i] = t[i]
    # (4) λ = R⁻¹ (Qᵀ (b − Sᵀτ))₁
    u = b
    for i in range(nu):
        u[n_unactuated + i] -= tau[i]
    _qt_vector(V1, f1, u)
    _solve_r(Jt, u, nc)
    for i in range(nc):
        lam[i] = u[i]
    n_null = nu - nf
    if not minimise_tangential or n_null == 0:
        return True
    # (3) N = Q' [0; I], G = −R⁻¹ (Qᵀ Sᵀ N)₁, z of the normal equations of min ‖G_T z + λ_T‖
    N = np.zeros((nu, n_null))
    for c in range(n_null):
        N[nf + c, c] = 1.0
    _apply_q(V2, f2, N, s)
    SN = np.zeros((nq, n_null))
    for i in range(nu):
        for c in range(n_null):
            SN[n_unactuated + i, c] = N[i, c]
    _apply_qt(V1, f1, SN, s)
    G = np.empty((nc, n_null))
    col = np.empty(nc)
    for c in range(n_null):
        for i in range(nc):
            col[i] = SN[i, c]
        _solve_r(Jt, col, nc)
        for i in range(nc):
            G[i, c] = -col[i]
    nt = tangential_rows.shape[0]
    H = np.zeros((n_null, n_null))
    g = np.zeros(n_null)
    for a in range(n_null):
        for r in range(nt):
            g[a] -= G[tangential_rows[r], a] * lam[tangential_rows[r]]
        for c in range(n_null):
            for r in range(nt):
                H[a, c] += G[tangential_rows[r], a] * G[tangential_rows[r], c]
    L = np.zeros((n_null, n_null))  # Cholesky of the normal equations
    for j in range(n_null):
        d = H[j, j]
        for i in range(j):
            d -= L[j, i] * L[j, i]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n_null):
            v = H[i, j]
            for c in range(j):
                v -= L[i, c] * L[j, c]
            L[i, j] = v / L[j, j]
    z = g
    for i in range(n_null):
        for c in range(i):
            z[i] -= L[i, c] * z[c]
        z[i] /= L[i, i]
    for i in range(n_null - 1, -1, -1):
        for c in range(i + 1, n_null):
            z[i] -= L[c, i] * z[c]
        z[i] /= L[i, i]
    for c in range(n_null):
        for i in range(nu):
            tau[i] += N[i, c] * z[c]
        for i in range(nc):
            lam[i] += G[i, c] * z[c]
    return True


@njit(cache=True, nogil=True)
def constrained_inverse_dynamics(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond,
                                 tangential_rows, minimise_tangential):  # pragma: no cover
    """(τ [12] unsaturated, q̈*_c [18], λ [9], True) of steps (1)-(4), or False (with
    undefined arrays) where the numpy path's SVD or least squares is needed."""
    nq = M.shape[0]
    tau, qdd_c, lam = np.empty(nq - n_unactuated), np.empty(nq), np.empty(J.shape[0])
    ok = inverse_dynamics_into(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond,
                               tangential_rows, minimise_tangential, tau, qdd_c, lam)
    return tau, qdd_c, lam, ok


@njit(cache=True, nogil=True)
def _saturate_into(tau, lam, tau_max, mu, min_normal_force, tau_sat):  # pragma: no cover
    """Step (5) and the friction report in one pass: τ clipped to ±tau_max into tau_sat [12];
    (the largest tangential/normal ratio of the foot forces λ [9] (x, y, z per foot), in the
    cone: every normal force ≥ min_normal_force and that ratio ≤ μ, saturated: some τ
    clipped).

    The numbers of numpy's np.clip, np.hypot, np.maximum(normal, 1e-12) and max, NaN
    included (a NaN goes through the clip, makes the ratio NaN and the cone False)."""
    saturated = False
    for i in range(tau.shape[0]):
        v = tau[i]
        if v > tau_max[i]:
            v = tau_max[i]
        elif v < -tau_max[i]:
            v = -tau_max[i]
        tau_sat[i] = v
        saturated = saturated or v != tau[i]
    ratio_max = -math.inf
    normal_ok = True
    for f in range(lam.shape[0] // 3):
        normal = lam[3 * f + 2]
        ratio = math.hypot(lam[3 * f], lam[3 * f + 1]) / (normal if not normal < 1e-12
                                                          else 1e-12)
        if ratio > ratio_max or math.isnan(ratio):  # once NaN, ratio > NaN stays False
            ratio_max = ratio
        normal_ok = normal_ok and normal >= min_normal_force
    return ratio_max, normal_ok and ratio_max <= mu, saturated


@njit(cache=True, nogil=True)
def saturate_and_check_cone(tau, lam, tau_max, mu, min_normal_force):  # pragma: no cover
    """(τ clipped [12], ratio, in cone, saturated) of `_saturate_into`."""
    tau_sat = np.empty(tau.shape[0])
    ratio_max, in_cone, saturated = _saturate_into(tau, lam, tau_max, mu, min_normal_force,
                                                   tau_sat)
    return tau_sat, ratio_max, in_cone, saturated


@njit(cache=True, nogil=True)
def inverse_dynamics_step(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond, tangential_rows,
                          minimise_tangential, tau_max, mu, min_normal_force, tau, qdd_c, lam,
                          tau_sat):  # pragma: no cover - compiled
    """`inverse_dynamics_into` then, if it succeeded, `saturate_and_check_cone` into tau_sat:
    (ok, largest friction ratio, in the cone, saturated), one call from Python."""
    if not inverse_dynamics_into(M, h, J, Jdot_qdot, qdd_star, n_unactuated, rcond,
                                 tangential_rows, minimise_tangential, tau, qdd_c, lam):
        return False, math.nan, False, False
    ratio_max, in_cone, saturated = _saturate_into(tau, lam, tau_max, mu, min_normal_force,
                                                   tau_sat)
    return True, ratio_max, in_cone, saturated
