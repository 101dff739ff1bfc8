"""The estimator's per-step checks of its own state, compiled (issue 10).

Run after every predict and update; with numpy each cost 10-35 us in call overhead on a
33-vector and a 33 x 33 matrix, a third of the arithmetic of the step they guard.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def all_finite(a) -> bool:  # pragma: no cover - compiled
    """Every entry of the vector a finite (np.isfinite(a).all() costs 2 us, this 0.3)."""
    for v in a:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True, nogil=True)
def finite_with_positive_variances(x, P) -> bool:  # pragma: no cover - compiled
    """x and P finite, and every diagonal entry of P positive."""
    for v in x:
        if not math.isfinite(v):
            return False
    n = P.shape[0]
    for i in range(n):
        if not P[i, i] > 0.0:
            return False
        for j in range(n):
            if not math.isfinite(P[i, j]):
                return False
    return True


@njit(cache=True, nogil=True)
def standing_state(x, base_height, tilt, foot_distance, speed, rate,
                   acceleration) -> bool:  # pragma: no cover - compiled
    """The bounds of `Estimator._plausible` on a stance state x [33] or [36] (layout `Sx`):
    finite; 0 < base z < base_height; |roll|, |pitch| < tilt; every foot (x[9:15] as 3 x
    (x, y)) within foot_distance of the base horizontally; |base velocity| < speed; |angular
    and arm rates| < rate; |unmodelled acceleration| < acceleration; with the foot heights
    (x[33:36]), every foot centre less than base_height from the base vertically."""
    for v in x:
        if not math.isfinite(v):
            return False
    if not 0.0 < x[2] < base_height:
        return False
    if not (abs(x[3]) < tilt and abs(x[4]) < tilt):
        return False
    for i in range(3):
        if not math.hypot(x[9 + 2 * i] - x[0], x[10 + 2 * i] - x[1]) < foot_distance:
            return False
    for k in range(15, 18):
        if not abs(x[k]) < speed:
            return False
    for k in range(18, 24):
        if not abs(x[k]) < rate:
            return False
    for k in range(24, min(33, x.shape[0])):
        if not abs(x[k]) < acceleration:
            return False
    for k in range(33, x.shape[0]):
        if not abs(x[2] - x[k]) < base_height:
            return False
    return True


def as_contiguous(a: np.ndarray) -> np.ndarray:
    """The compiled checks take C-contiguous float64 (the filter's x and P already are)."""
    return np.ascontiguousarray(a, dtype=np.float64)
