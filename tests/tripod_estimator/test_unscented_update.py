"""BatchedUKF.update_sigma with a nonlinear measurement (issue 17): the README's "the encoder
update ... and the IMU update ... are unscented" rests on this update, which the other UKF
tests only check with a linear h (where it must equal the Kalman update).

Two independent references:
- closed form: for a Gaussian x and the quadratic h(x) = x₀², the moments the update needs are
  known exactly (E h = μ₀² + P₀₀, var h = 4μ₀²P₀₀ + 2P₀₀², cov(x, h) = 2μ₀ P[:, 0]), and the
  unscented transform with Julier's parameters (α = 1, β = 0, κ = 3 − n) reproduces them
  exactly (derived in `test_quadratic_measurement_gives_the_exact_linear_mmse_update`), so
  the update must be the linear-MMSE update computed from them, to rounding;
- filterpy's own UnscentedKalmanFilter.update (another implementation of the same textbook
  algorithm) on a range-bearing h, with a wrapped angle residual.
"""
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from tripod_estimator.ukf import BatchedUKF, RobustSigmaPoints

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

# float64 rounding over sums of ~2n+1 terms of order 1: 1e-12 is a thousand ulps
ATOL = 1e-12


def _random_spd(n, rng):
    A = rng.standard_normal((n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quadratic_measurement_gives_the_exact_linear_mmse_update(seed):
    """Sigma points χ = μ ± s L e_i (s² = n + λ = α²(n + κ) = 3) with L the lower Cholesky
    factor: x₀ = μ₀ + L₀₀ ξ₀ depends on the first direction only, so h = x₀² is a scalar
    quadratic in ξ₀, for which the transform's mean is exact for any weights, its variance
    Wc₀σ⁴ + 4μ²σ² + (s² − 1)²σ⁴/s² + (n − 1)σ⁴/s² (σ² = P₀₀) is exact when Wc₀ = (3 − n)/3,
    i.e. β = 0, and its cross-covariance 2μ₀ L[:, 0] L₀₀ = 2μ₀ P[:, 0] is exact always."""
    rng = np.random.default_rng(seed)
    n = 3
    x, P = rng.standard_normal(n), _random_spd(n, rng)
    R = np.array([[0.05]])
    z = np.array([x[0] ** 2 + P[0, 0] + 0.3])
    ukf = BatchedUKF(n, 0.002, RobustSigmaPoints(n, alpha=1.0, beta=0.0, kappa=3.0 - n),
                     fx_batch=None)
    ukf.x, ukf.P = x.copy(), P.copy()
    applied, d2 = ukf.update_sigma(z, lambda s: s[:, :1] ** 2, R)
    assert applied

    mu0, var0 = x[0], P[0, 0]
    z_hat = mu0 ** 2 + var0
    S = 4 * mu0 ** 2 * var0 + 2 * var0 ** 2 + R[0, 0]
    Pxz = 2 * mu0 * P[:, 0]
    K = Pxz / S
    y = z[0] - z_hat
    np.testing.assert_allclose(ukf.x, x + K * y, atol=ATOL)
    np.testing.assert_allclose(ukf.P, P - np.outer(K, K) * S, atol=ATOL)
    assert d2 == pytest.approx(y ** 2 / S, rel=1e-10)
    # nonlinear for real: the update of a linearised h (EKF, H = [2μ₀ 0 0]) is another one
    H = np.array([2 * mu0, 0.0, 0.0])
    K_ekf = P @ H / (H @ P @ H + R[0, 0])
    assert np.abs(K_ekf - K).max() > 1e-3


def _range_bearing(s):
    """[N, 4] -> [N, 2]: distance and bearing of (x₀, x₁) seen from (2, 0.2)."""
    dx, dy = s[:, 0] - 2.0, s[:, 1] - 0.2
    return np.column_stack([np.hypot(dx, dy), np.arctan2(dy, dx)])


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
def test_range_bearing_update_matches_filterpys_ukf(alpha):
    """The same textbook update as filterpy's (its mean the plain weighted one, residuals
    wrapped by ``residual_z``): equal to rounding. The prediction's bearing is 3.08 rad, the
    sigma points' within ±0.1 rad of it (position std ~0.07 m at 1.5 m), and the measured
    bearing 0.2 rad beyond it, across ±π: only a wrapped residual makes it a small one."""
    rng = np.random.default_rng(7)
    n = 4
    x = np.array([0.5, 0.3, -0.2, 0.1])
    P = 0.005 * _random_spd(n, rng)
    R = np.diag([0.01, 0.002])
    z = _range_bearing(x[None])[0] + np.array([0.05, 0.2])
    z[1] -= 2 * np.pi  # (3.28 rad, reported in [−π, π))
    wrap = np.array([False, True])

    ours = BatchedUKF(n, 0.002, RobustSigmaPoints(n, alpha, 2.0, 0.0), fx_batch=None)
    ours.x, ours.P = x.copy(), P.copy()
    applied, d2 = ours.update_sigma(z, _range_bearing, R, gate_d2=100.0, wrap=wrap)
    assert applied

    def residual(a, b):
        d = np.subtract(a, b)
        d[1] = (d[1] + np.pi) % (2 * np.pi) - np.pi
        return d

    ref = UnscentedKalmanFilter(n, 2, 0.002, hx=lambda s: _range_bearing(s[None])[0],
                                fx=lambda s, dt: s,
                                points=MerweScaledSigmaPoints(n, alpha, 2.0, 0.0),
                                residual_z=residual)
    ref.x, ref.P, ref.R = x.copy(), P.copy(), R
    ref.sigmas_f = ref.points_fn.sigma_points(x, P)  # (no prediction: the prior is x, P)
    ref.update(z)
    # (alpha 0.1 scales the weights to ~±100: rounding grows by that factor)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-10)
    np.testing.assert_allclose(ours.P, ref.P, atol=1e-10)
    assert d2 == pytest.approx(ref.y @ np.linalg.solve(ref.S, ref.y), rel=1e-8)
    assert ours.y[1] == pytest.approx(0.2, abs=0.02)  # wrapped: not 0.2 − 2π
    assert np.abs(ours.x - x).max() > 1e-2  # and the update did move the state


def _numpy_update(ukf, z, hx, R, wrap):
    """The unscented update written out in numpy (the implementation before the compiled
    kernel, issue 10), with the robust solve of `ukf._solve_spd`."""
    from tripod_estimator.ukf import _solve_spd
    sig = ukf.points_fn.sigma_points(ukf.x, ukf.P)
    Z = hx(sig)
    zp = ukf.Wm @ Z
    dZ, y = Z - zp, z - zp
    dZ[:, wrap] = (dZ[:, wrap] + np.pi) % (2.0 * np.pi) - np.pi
    y[wrap] = (y[wrap] + np.pi) % (2.0 * np.pi) - np.pi
    S = (dZ.T * ukf.Wc) @ dZ + R
    S = 0.5 * (S + S.T)
    Pxz = ((sig - ukf.x).T * ukf.Wc) @ dZ
    sol = _solve_spd(S, np.column_stack([y, Pxz.T]))
    K = sol[:, 1:].T
    return ukf.x + K @ y, ukf.P - K @ Pxz.T, float(y @ sol[:, 0])


@pytest.mark.parametrize("negative_R", [False, True])
def test_the_compiled_update_is_the_numpy_update(negative_R):
    """The compiled correction (`sigma_kernels.unscented_correction`) against the numpy
    formulas on a 33-state filter with a wrapped angle (1e-10: sums of 67 terms of order 1,
    in another order). With R so negative that S is not positive definite, the kernel
    declines and update_sigma takes the robust solve (eigenvalues clipped): still the numpy
    result, and finite."""
    rng = np.random.default_rng(7)
    n = 33
    ukf = BatchedUKF(n, 0.002, RobustSigmaPoints(n, alpha=0.5, beta=2.0, kappa=0.0),
                     fx_batch=None)
    ukf.x, ukf.P = rng.standard_normal(n), _random_spd(n, rng)

    def hx(s):
        return np.column_stack([np.sin(s[:, 0]) * s[:, 1], np.arctan2(s[:, 2], s[:, 3] + 3.0),
                                s[:, 4] ** 2])

    wrap = np.array([False, True, False])
    R = -50.0 * np.eye(3) if negative_R else np.diag([0.1, 0.05, 0.2])
    z = hx(ukf.x[None])[0] + np.array([0.3, 3.0, -0.2])  # the angle residual wraps
    x_ref, P_ref, d2_ref = _numpy_update(ukf, z, hx, R, wrap)
    applied, d2 = ukf.update_sigma(z, hx, R, wrap=wrap)
    assert applied
    # (relative too: with the clipped S the correction reaches 1e12)
    np.testing.assert_allclose(ukf.x, x_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ukf.P, 0.5 * (P_ref + P_ref.T), rtol=1e-10, atol=1e-10)
    assert d2 == pytest.approx(d2_ref, rel=1e-10)
    assert np.isfinite(ukf.x).all() and np.isfinite(ukf.P).all()
