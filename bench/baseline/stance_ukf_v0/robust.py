# Frozen copy of src/tripod_estimator/tripod_estimator/robust.py at commit 51be05b (the stance UKF before issue 24): the baseline of
# bench/estimator.py and tests/test_estimator_exactness.py. Do not edit; imports made local.
"""Covariance algebra that never raises: symmetrize, Cholesky with fallbacks, checks.

issue 4 (numerical robustness); the fallback order is: plain Cholesky, Cholesky of P + εI
with ε growing ×100 from ``jitter`` × mean(diag P) (at most 6 tries), then eigenvalue clipping
to ``min_eigenvalue`` (always succeeds for a finite matrix).
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np
from scipy.linalg.lapack import dpotrf


class CholeskyPath(IntEnum):
    PLAIN = 0      # P was positive definite
    JITTER = 1     # P + εI was
    CLIPPED = 2    # eigenvalues were clipped
    FAILED = 3     # P was not finite: no factor


def symmetrize(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def robust_cholesky(P: np.ndarray, *, jitter: float = 1e-12,
                    min_eigenvalue: float = 1e-14) -> tuple[np.ndarray | None, CholeskyPath]:
    """Lower-triangular L with L Lᵀ ≈ P [n x n], and which path produced it.

    Returns (None, FAILED) for a non-finite P; the caller resets its covariance.
    """
    if not np.isfinite(P).all():
        return None, CholeskyPath.FAILED
    P = symmetrize(P)
    L = cholesky_or_none(P)  # LAPACK directly: numpy's wrapper costs twice the factorization
    if L is not None:
        return L, CholeskyPath.PLAIN
    scale = max(float(np.mean(np.abs(np.diag(P)))), min_eigenvalue)
    eye = np.eye(P.shape[0])
    eps = jitter * scale
    for _ in range(6):
        L = cholesky_or_none(P + eps * eye)
        if L is not None:
            return L, CholeskyPath.JITTER
        eps *= 100.0
    w, V = np.linalg.eigh(P)
    w = np.maximum(w, max(min_eigenvalue, min_eigenvalue * scale))
    return np.linalg.cholesky(symmetrize((V * w) @ V.T)), CholeskyPath.CLIPPED


def cholesky_or_none(A: np.ndarray) -> np.ndarray | None:
    """Lower-triangular L with L Lᵀ = A for a positive definite A, None otherwise."""
    L, info = dpotrf(A, lower=1, clean=1)
    return L if info == 0 else None


def clip_eigenvalues(P: np.ndarray, min_eigenvalue: float) -> np.ndarray:
    """The nearest (Frobenius) symmetric matrix with eigenvalues >= min_eigenvalue."""
    w, V = np.linalg.eigh(symmetrize(P))
    return symmetrize((V * np.maximum(w, min_eigenvalue)) @ V.T)
