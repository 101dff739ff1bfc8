"""robust.py against its documented fallback order, on matrices with known eigenvalues.

Each matrix is built as V diag(w) Vᵀ from a seeded orthogonal V, so the jitter that must
succeed, the eigenvalue floor and the nearest clipped matrix are known independently of the
code: the module docstring says plain Cholesky, then P + εI with ε = jitter·mean|diag P|
growing ×100 (at most 6 tries), then eigenvalue clipping.
"""
import numpy as np
import pytest

from tripod_estimator.robust import (
    CholeskyPath,
    cholesky_or_none,
    clip_eigenvalues,
    robust_cholesky,
)

pytestmark = pytest.mark.core


def _with_eigenvalues(w, seed=0):
    V, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((len(w), len(w))))
    return (V * np.asarray(w, dtype=float)) @ V.T, V


def test_plain_path_is_the_exact_lower_factor():
    P, _ = _with_eigenvalues([5.0, 3.0, 2.0, 1.0, 0.5])
    L, path = robust_cholesky(P)
    assert path == CholeskyPath.PLAIN
    assert np.array_equal(np.triu(L, 1), np.zeros_like(L))  # nothing left above the diagonal
    np.testing.assert_allclose(L @ L.T, P, rtol=0, atol=1e-14 * np.abs(P).max())
    np.testing.assert_allclose(L, np.linalg.cholesky(P), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scale", [40.0, 0.02])
def test_jitter_is_the_first_of_the_documented_sequence_that_factors(scale):
    # smallest eigenvalue -3e-9·s (s = mean|diag P|): 1e-12·s and 1e-10·s are too small,
    # 1e-8·s is the first of the sequence jitter·s·100^k that makes P + εI positive definite
    w = scale * np.array([2.0, 1.0, 0.6, 0.4, 0.0])
    s = w.sum() / len(w)                       # mean|diag P| = trace / n for a PSD P
    w[-1] = -3e-9 * s
    P, _ = _with_eigenvalues(w, seed=1)
    s = np.mean(np.abs(np.diag(P)))
    L, path = robust_cholesky(P)
    assert path == CholeskyPath.JITTER
    eps = 1e-12 * s * 100.0**2
    # L Lᵀ - P = εI up to rounding (about 1e-16·s·n = 5e-16·s, against ε = 1e-8·s);
    # rtol 1e-3 of ε tells 1e-8·s from any other step or growth factor
    np.testing.assert_allclose(L @ L.T - P, eps * np.eye(5), rtol=0, atol=1e-3 * eps)


def test_clipping_comes_after_six_tries_and_floors_at_min_eigenvalue():
    # smallest eigenvalue -0.5e-3 with s = 1.2e-3: the sixth try adds 1e-12·s·100⁵ = 1.2e-5,
    # too little, so the eigenvalues are clipped. For s < 1 the floor is min_eigenvalue itself
    # (1e-14 by default): V diag(max(w, 1e-14)) Vᵀ.
    w = 1e-3 * np.array([3.0, 2.0, 1.0, 0.5, -0.5])
    P, V = _with_eigenvalues(w, seed=2)
    s = np.mean(np.abs(np.diag(P)))
    assert 1e-12 * s * 100.0**5 < 0.5e-3 < 1e-12 * s * 100.0**6  # a seventh try would succeed
    L, path = robust_cholesky(P)
    assert path == CholeskyPath.CLIPPED
    clipped = np.maximum(w, 1e-14)
    # rounding in V diag(w) Vᵀ is about 1e-16·|w|max·n = 2e-18: far below the 1e-14 floor
    np.testing.assert_allclose(L @ L.T, (V * clipped) @ V.T, rtol=0, atol=1e-16)
    v = V[:, -1]
    np.testing.assert_allclose(v @ L @ L.T @ v, 1e-14, rtol=1e-2)


def test_cholesky_or_none_tells_definite_from_not():
    P, _ = _with_eigenvalues([2.0, 1.0, 1e-3])
    L = cholesky_or_none(P)
    np.testing.assert_allclose(L @ L.T, P, atol=1e-14)
    assert np.array_equal(np.triu(L, 1), np.zeros((3, 3)))
    assert cholesky_or_none(_with_eigenvalues([2.0, 1.0, -1e-3])[0]) is None


def test_clip_eigenvalues_is_the_nearest_matrix_with_the_floor():
    w = np.array([4.0, 1.0, 0.05, -0.3, -2.0])
    P, V = _with_eigenvalues(w, seed=3)
    m = 0.1
    C = clip_eigenvalues(P + 1e-9 * np.triu(np.ones((5, 5)), 1), m)  # asymmetric input
    np.testing.assert_allclose(C, C.T, atol=0)
    np.testing.assert_allclose(C, (V * np.maximum(w, m)) @ V.T, atol=1e-8)
    assert np.linalg.eigvalsh(C).min() >= m - 1e-12
    # Frobenius-nearest: no other symmetric matrix with eigenvalues >= m is closer to P
    rng = np.random.default_rng(4)
    d_best = np.linalg.norm(P - C)
    for _ in range(50):
        Q, _ = _with_eigenvalues(m + rng.exponential(1.0, 5), seed=int(rng.integers(1 << 30)))
        assert np.linalg.norm(P - Q) >= d_best
    # a matrix that already meets the floor comes back unchanged
    F, _ = _with_eigenvalues([3.0, 2.0, 0.5, 0.2, 0.1001], seed=5)
    np.testing.assert_allclose(clip_eigenvalues(F, m), F, atol=1e-14)
