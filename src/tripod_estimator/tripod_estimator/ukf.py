"""filterpy's UKF, extended for a batched process model, exact linear updates and gating.

- `RobustSigmaPoints`: `MerweScaledSigmaPoints` [VdM] with the 2n+1 points built in one numpy
  expression and the matrix square root taken by `robust.robust_cholesky` (never raises).
- `BatchedUKF`: `UnscentedKalmanFilter` whose ``fx_batch(sigmas [2n+1 x n]) -> [2n+1 x n]``
  propagates every sigma point in one call, with two measurement updates:
  ``update_linear`` (z = x[idx] + v: the Kalman update, exact for such a model, no sigma
  points) and ``update_sigma`` (the unscented update for a nonlinear, vectorized h).

Both updates return the squared Mahalanobis distance d² = yᵀ S⁻¹ y of the innovation y and
skip the correction when d² exceeds ``gate_d2``.

References
----------
.. [VdM] R. van der Merwe, Sigma-point Kalman filters for probabilistic inference in dynamic
   state-space models, PhD thesis, OGI 2004 (scaled sigma points, eq. 3.170-3.176).
.. [SIM] D. Simon, Optimal State Estimation, Wiley 2006: Joseph form, eq. (5.19).
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.linalg.lapack import dpotrs

from tripod_estimator import sigma_kernels as kernels
from tripod_estimator.robust import CholeskyPath, cholesky_or_none, robust_cholesky, symmetrize


class CovarianceFailure(RuntimeError):
    """P was not finite; the owner resets it."""


class RobustSigmaPoints(MerweScaledSigmaPoints):
    """Scaled sigma points: χ₀ = x, χ_{1..n} = x + U_k, χ_{n+1..2n} = x − U_k, UᵀU = (n+λ)P."""

    def __init__(self, n: int, alpha: float, beta: float, kappa: float, *,
                 jitter: float = 1e-12, min_eigenvalue: float = 1e-14):
        self._jitter, self._min_eig = jitter, min_eigenvalue
        self.last_path = CholeskyPath.PLAIN
        super().__init__(n, alpha, beta, kappa, sqrt_method=self._upper_sqrt)

    def _upper_sqrt(self, A: np.ndarray) -> np.ndarray:
        L, self.last_path = robust_cholesky(A, jitter=self._jitter, min_eigenvalue=self._min_eig)
        if L is None:
            raise CovarianceFailure("covariance is not finite")
        return L.T  # rows of U = Lᵀ are the columns of L

    def sigma_points(self, x, P) -> np.ndarray:
        """[2n+1 x n] for x [n], P [n x n] (compiled; the robust square root where P is not
        positive definite)."""
        n = self.n
        lambda_ = self.alpha ** 2 * (n + self.kappa) - n
        x = np.ascontiguousarray(x, dtype=np.float64)
        sig, ok = kernels.sigma_points(x, np.ascontiguousarray(P, dtype=np.float64),
                                       lambda_ + n)
        if ok:
            self.last_path = CholeskyPath.PLAIN
            return sig
        U = self.sqrt((lambda_ + n) * np.asarray(P))
        return np.vstack([x, x + U, x - U])


def unscented_transform(sigmas, Wm, Wc, noise_cov=None):
    """sigmas [2n+1 x m] -> mean [m], covariance [m x m] (+ noise_cov)."""
    mean = Wm @ sigmas
    d = sigmas - mean
    cov = (d.T * Wc) @ d
    return mean, symmetrize(cov if noise_cov is None else cov + noise_cov)


def _solve_spd(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S⁻¹ B for a symmetric positive definite S (Cholesky; jittered or eigen-clipped if
    needed; LAPACK directly, the wrappers cost more than the solve at this size)."""
    L = cholesky_or_none(S)
    if L is None:
        L, path = robust_cholesky(S)
        if L is None:
            raise CovarianceFailure("innovation covariance is not finite")
    X, _ = dpotrs(L, B, lower=1)
    return X


class BatchedUKF(UnscentedKalmanFilter):
    """`UnscentedKalmanFilter` with a batched process model ``fx_batch(sigmas, **fx_args)``."""

    def __init__(self, dim_x: int, dt: float, points: RobustSigmaPoints, fx_batch):
        super().__init__(dim_x=dim_x, dim_z=1, dt=dt, hx=None, fx=None, points=points)
        self.fx_batch = fx_batch

    def compute_process_sigmas(self, dt=None, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx_batch(sigmas, **fx_args)
        return sigmas

    def predict(self, dt=None, UT=None, fx=None, **fx_args):
        """(1) sigma points of (x, P); (2) propagate all; (3) x⁻, P⁻ = UT(sigmas_f) + Q
        (compiled: `sigma_kernels.unscented_moments`).

        Unlike filterpy 2.0 it does not redraw sigma points after the prediction: both updates
        below draw their own (or need none).
        """
        self.compute_process_sigmas(**fx_args)
        self.x, self.P = kernels.unscented_moments(
            np.ascontiguousarray(self.sigmas_f, dtype=np.float64), self.Wm, self.Wc,
            np.ascontiguousarray(self.Q, dtype=np.float64))
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()

    def update_linear(self, z, idx, R, *, gate_d2=np.inf, wrap=None) -> tuple[bool, float]:
        """Kalman update for z = x[idx] + v, v ~ N(0, R); returns (applied, d²).

        (1) y = z − x[idx] (angles in ``wrap``, a bool mask over z, wrapped to [−π, π));
        (2) S = P[idx, idx] + R; (3) d² = yᵀS⁻¹y, gate; (4) K = P[:, idx] S⁻¹;
        (5) x += K y; (6) P = (I − KH) P (I − KH)ᵀ + K R Kᵀ (Joseph form [SIM]).
        Compiled (`sigma_kernels.linear_correction`); where S is not positive definite, the
        robust solve here.
        """
        idx = np.asarray(idx, dtype=np.int64)
        z = np.ascontiguousarray(z, dtype=np.float64)
        R = np.ascontiguousarray(R, dtype=np.float64)
        wrap_mask = np.zeros(z.shape[0], bool) if wrap is None else np.asarray(wrap, bool)
        out = kernels.linear_correction(
            np.ascontiguousarray(self.x, np.float64), np.ascontiguousarray(self.P, np.float64),
            z, idx, R, wrap_mask, float(gate_d2))
        return self.take_linear_correction(*out, idx=idx, R=R, gate_d2=gate_d2)

    def take_linear_correction(self, code, d2, x, P, y, S, Kt, *, idx, R, gate_d2
                               ) -> tuple[bool, float]:
        """The end of `update_linear`, from what `sigma_kernels.linear_correction`
        returned: (applied, d²); where S was not positive definite, the robust solve here."""
        if code == kernels.GATED:
            return False, d2
        K = Kt.T
        if code == kernels.NOT_POSITIVE_DEFINITE:  # the robust solve (jitter, clipping)
            PHt = self.P[:, idx]
            SinvY_and_HP = _solve_spd(S, np.column_stack([y, PHt.T]))
            d2 = float(y @ SinvY_and_HP[:, 0])
            if not d2 <= gate_d2:  # also catches NaN
                return False, d2
            K = SinvY_and_HP[:, 1:].T  # P Hᵀ S⁻¹ (S symmetric)
            x = self.x + K @ y
            A = np.eye(self.P.shape[0])
            A[:, idx] -= K
            P = symmetrize(A @ self.P @ A.T + K @ R @ K.T)
        self.x, self.P = x, P
        self.y, self.K, self.S = y, K, S
        return True, d2

    def update_sigma(self, z, hx_batch, R, *, gate_d2=np.inf, wrap=None) -> tuple[bool, float]:
        """Unscented update for z = h(x) + v; ``hx_batch(sigmas [2n+1 x n]) -> [2n+1 x m]``.

        (1) sigma points of (x, P); (2) Z = h(χ); (3) ẑ, S = UT(Z) + R (residuals wrapped on
        ``wrap``); (4) P_xz = Σ W_c (χ − x)(Z − ẑ)ᵀ; (5) d², gate; (6) K = P_xz S⁻¹;
        x += K y; P −= K S Kᵀ.
        """
        sig = self.points_fn.sigma_points(self.x, self.P)
        Z = np.ascontiguousarray(hx_batch(sig), dtype=np.float64)
        z = np.ascontiguousarray(z, dtype=np.float64)
        wrap = np.zeros(z.shape[0], bool) if wrap is None else np.asarray(wrap, bool)
        x, P = np.ascontiguousarray(self.x, np.float64), np.ascontiguousarray(self.P, np.float64)
        out = kernels.unscented_correction(sig, Z, x, P, z, np.ascontiguousarray(R, np.float64),
                                           self.Wm, self.Wc, wrap, float(gate_d2))
        return self.take_correction(*out, gate_d2=gate_d2)

    def take_correction(self, code, d2, x, P, y, S, Pxz, *, gate_d2) -> tuple[bool, float]:
        """The end of an unscented update, from what `sigma_kernels.unscented_correction`
        returned: (applied, d²); where S was not positive definite, the robust solve here."""
        if code == kernels.GATED:
            return False, d2
        if code == kernels.NOT_POSITIVE_DEFINITE:  # S: the robust solve (jitter, clipping)
            sol = _solve_spd(S, np.column_stack([y, Pxz.T]))
            d2 = float(y @ sol[:, 0])
            if not d2 <= gate_d2:
                return False, d2
            K = sol[:, 1:].T
            x, P = self.x + K @ y, symmetrize(self.P - K @ Pxz.T)  # K S Kᵀ = P_xz Kᵀ
        self.x, self.P = x, P
        self.y, self.S = y, S
        return True, d2
