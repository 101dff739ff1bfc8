"""ukf.py against independent computations: the unscented transform's moments, the linear
prediction, the wrapped innovation and the unscented update with a nonlinear h (filterpy's
UnscentedKalmanFilter.update as the reference implementation)."""
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from tripod_estimator.robust import CholeskyPath
from tripod_estimator.ukf import (
    BatchedUKF,
    CovarianceFailure,
    RobustSigmaPoints,
    unscented_transform,
)

pytestmark = pytest.mark.core


def _spd(n, rng):
    A = rng.standard_normal((n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@pytest.mark.parametrize("alpha, kappa", [(1e-2, 0.0), (0.5, 0.0), (1.0, 3.0 - 5)])
def test_sigma_points_carry_the_mean_and_covariance(alpha, kappa):
    # Σ Wm χ = x and Σ Wc (χ − x)(χ − x)ᵀ = P for any scaling [VdM eq. 3.170-3.176]; the
    # (2, 2·n) weights of the centre point differ only in Wc₀ = Wm₀ + 1 − α² + β
    rng = np.random.default_rng(10)
    n = 5
    x, P = rng.standard_normal(n), _spd(n, rng)
    pts = RobustSigmaPoints(n, alpha, 2.0, kappa)
    sig = pts.sigma_points(x, P)
    assert sig.shape == (2 * n + 1, n)
    np.testing.assert_allclose(sig[0], x, atol=0)
    np.testing.assert_allclose(sig[1:n + 1] - x, -(sig[n + 1:] - x), atol=1e-12)  # symmetric
    d = sig - x
    # measured 1.4e-12 at α = 1e-2, 7e-16 at α = 0.5: the weights, up to 1/α² = 1e4, cancel
    # in Σ Wm χ, so the rounding grows with 1/α²; bound 1e-14/α² (1e-10 at α = 1e-2)
    np.testing.assert_allclose(pts.Wm @ sig, x, rtol=0, atol=1e-14 / alpha**2)
    mean_removed = (d.T * pts.Wc) @ d
    np.testing.assert_allclose(mean_removed, P, rtol=0, atol=1e-10 * np.abs(P).max())
    assert pts.last_path == CholeskyPath.PLAIN
    # the unscented transform of its own points gives back (x, P), plus the noise it is given
    Q = 0.01 * np.eye(n)
    m, C = unscented_transform(sig, pts.Wm, pts.Wc, Q)
    np.testing.assert_allclose(m, x, atol=1e-10)
    np.testing.assert_allclose(C, P + Q, atol=1e-10)
    np.testing.assert_array_equal(C, C.T)


def test_non_finite_covariance_raises_the_covariance_failure():
    pts = RobustSigmaPoints(3, 0.5, 2.0, 0.0)
    P = np.eye(3)
    P[1, 2] = np.nan
    with pytest.raises(CovarianceFailure, match="^covariance is not finite"):
        pts.sigma_points(np.zeros(3), P)
    assert pts.last_path == CholeskyPath.FAILED


def test_prediction_of_a_linear_process_is_the_kalman_prediction():
    # the unscented transform is exact for a linear fx: x⁻ = F x, P⁻ = F P Fᵀ + Q
    rng = np.random.default_rng(11)
    n = 4
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    calls = []

    def fx_batch(sig, **kw):
        calls.append(kw)
        return sig @ F.T

    ukf = BatchedUKF(n, 0.01, RobustSigmaPoints(n, 0.5, 2.0, 0.0), fx_batch=fx_batch)
    x, P, Q = rng.standard_normal(n), _spd(n, rng), 1e-3 * np.eye(n)
    ukf.x, ukf.P, ukf.Q = x.copy(), P.copy(), Q
    ukf.predict(tau=7.0)
    assert calls == [{"tau": 7.0}]  # the keyword arguments reach the process model
    np.testing.assert_allclose(ukf.x, F @ x, atol=1e-12)
    np.testing.assert_allclose(ukf.P, F @ P @ F.T + Q, atol=1e-12)
    np.testing.assert_array_equal(ukf.x_prior, ukf.x)
    np.testing.assert_array_equal(ukf.P_prior, ukf.P)
    np.testing.assert_allclose(ukf.sigmas_f, ukf.points_fn.sigma_points(x, P) @ F.T, atol=1e-12)


def _kalman(x, P, H, R, y):
    """Textbook update with a given innovation y: K = P Hᵀ S⁻¹, Joseph form for P."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    A = np.eye(len(x)) - K @ H
    return x + K @ y, A @ P @ A.T + K @ R @ K.T, float(y @ np.linalg.solve(S, y)), K, S


def test_linear_update_wraps_the_angle_innovation_the_short_way():
    # the estimate is at +π − 0.05, the measurement at −π + 0.05: the angle moved by +0.1, not
    # by −2π + 0.1; the unwrapped coordinate next to it is left as it is
    rng = np.random.default_rng(12)
    n, idx = 5, np.array([2, 4])
    x, P, R = rng.standard_normal(n), _spd(n, rng), np.diag([0.04, 0.09])
    x[2] = np.pi - 0.05
    z = np.array([-np.pi + 0.05, x[4] + 3.5])
    H = np.zeros((2, n))
    H[[0, 1], idx] = 1.0
    x_kf, P_kf, d2_kf, K_kf, S_kf = _kalman(x, P, H, R, np.array([0.1, 3.5]))
    ukf = BatchedUKF(n, 0.01, RobustSigmaPoints(n, 0.5, 2.0, 0.0), fx_batch=None)
    ukf.x, ukf.P = x.copy(), P.copy()
    applied, d2 = ukf.update_linear(z, idx, R, wrap=np.array([True, False]))
    assert applied
    np.testing.assert_allclose(ukf.y, [0.1, 3.5], atol=1e-12)
    np.testing.assert_allclose(d2, d2_kf, rtol=1e-12)
    np.testing.assert_allclose(ukf.x, x_kf, atol=1e-12)
    np.testing.assert_allclose(ukf.P, P_kf, atol=1e-12)
    np.testing.assert_allclose(ukf.K, K_kf, atol=1e-12)
    np.testing.assert_allclose(ukf.S, S_kf, atol=1e-12)
    # Joseph form keeps P symmetric and positive definite
    np.testing.assert_array_equal(ukf.P, ukf.P.T)
    assert np.linalg.eigvalsh(ukf.P).min() > 0


def test_linear_update_gate_is_inclusive_and_rejects_nan():
    ukf = BatchedUKF(2, 0.01, RobustSigmaPoints(2, 0.5, 2.0, 0.0), fx_batch=None)
    P = np.diag([3.0, 1.0])
    ukf.x, ukf.P = np.zeros(2), P.copy()
    R = np.eye(1)
    # y = 2, S = 4 (factor 2, all exact in binary): d² = 1 exactly; a gate of exactly d² lets
    # it through
    applied, d2 = ukf.update_linear(np.array([2.0]), np.array([0]), R, gate_d2=1.0)
    assert applied and d2 == 1.0
    np.testing.assert_allclose(ukf.x, [1.5, 0.0])  # K = 3/4
    ukf.x, ukf.P = np.zeros(2), P.copy()
    applied, d2 = ukf.update_linear(np.array([np.nan]), np.array([0]), R)
    assert not applied and np.isnan(d2)
    np.testing.assert_array_equal(ukf.x, 0.0)


def _range_bearing(sig):
    """h(x) = (|p|, atan2(p_y, p_x)) of the first two state components, vectorized."""
    return np.column_stack([np.hypot(sig[:, 0], sig[:, 1]), np.arctan2(sig[:, 1], sig[:, 0])])


@pytest.mark.parametrize("alpha", [0.3, 1.0])
def test_unscented_update_with_a_nonlinear_h_matches_filterpys(alpha):
    # the estimate's bearing is π − 0.3, the measured one −π + 0.02 across the ±π seam: the
    # innovation is +0.32 wrapped, not −2π + 0.32. (The sigma points' bearings stay on one side
    # of the seam: ẑ is a plain weighted mean, as in filterpy without a z_mean_fn.)
    rng = np.random.default_rng(13)
    n = 4
    x = np.array([3.0 * np.cos(np.pi - 0.3), 3.0 * np.sin(np.pi - 0.3), 0.2, -0.1])
    P = _spd(n, rng) * 0.01
    R = np.diag([0.01, 0.003])
    z = np.array([3.1, -np.pi + 0.02])
    ours = BatchedUKF(n, 0.01, RobustSigmaPoints(n, alpha, 2.0, 0.0), fx_batch=None)
    ours.x, ours.P = x.copy(), P.copy()
    applied, d2 = ours.update_sigma(z, _range_bearing, R, wrap=np.array([False, True]))
    assert applied

    def residual(a, b):
        d = np.subtract(a, b)
        d[1] = _wrap(d[1])
        return d

    ref = UnscentedKalmanFilter(n, 2, 0.01, hx=lambda s: _range_bearing(s[None])[0],
                                fx=lambda s, dt: s, residual_z=residual,
                                points=MerweScaledSigmaPoints(n, alpha, 2.0, 0.0))
    ref.x, ref.P, ref.R = x.copy(), P.copy(), R
    ref.sigmas_f = ref.points_fn.sigma_points(x, P)
    ref.update(z)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-12)
    np.testing.assert_allclose(ours.P, ref.P, atol=1e-12)
    np.testing.assert_allclose(ours.S, ref.S, atol=1e-12)
    np.testing.assert_allclose(ours.y, ref.y, atol=1e-12)
    np.testing.assert_allclose(d2, ref.y @ np.linalg.solve(ref.S, ref.y), rtol=1e-10)
    # the bearing innovation is the short way round the seam, not about 2π
    assert abs(ours.y[1] - 0.32) < 0.05  # ẑ's bearing is π − 0.3 to first order
    # a gate below d² leaves the state untouched
    gated = BatchedUKF(n, 0.01, RobustSigmaPoints(n, alpha, 2.0, 0.0), fx_batch=None)
    gated.x, gated.P = x.copy(), P.copy()
    applied, d2_gated = gated.update_sigma(z, _range_bearing, R, gate_d2=0.5 * d2,
                                           wrap=np.array([False, True]))
    assert not applied and d2_gated == pytest.approx(d2, rel=1e-12)
    np.testing.assert_array_equal(gated.x, x)
    np.testing.assert_array_equal(gated.P, P)


def test_an_indefinite_innovation_covariance_still_gives_a_finite_update():
    # R with a negative entry makes S indefinite: the solve falls back to the robust factor
    # (clipped eigenvalues) instead of raising
    ukf = BatchedUKF(3, 0.01, RobustSigmaPoints(3, 0.5, 2.0, 0.0), fx_batch=None)
    ukf.x, ukf.P = np.zeros(3), np.diag([1.0, 1.0, 1.0])
    R = np.diag([0.5, -2.0])
    applied, d2 = ukf.update_linear(np.array([0.1, 0.2]), np.array([0, 1]), R)
    assert np.isfinite(d2) and np.isfinite(ukf.x).all()
    # S = diag(1.5, -1) clipped to diag(1.5, 1e-14·...): the first coordinate's update is the
    # exact scalar Kalman update, K = 1/1.5
    assert applied
    np.testing.assert_allclose(ukf.x[0], 0.1 / 1.5, rtol=1e-9)


def test_non_finite_innovation_covariance_is_refused_or_gated_never_applied():
    # LAPACK refuses −inf on the diagonal: the robust factor finds S not finite and raises the
    # covariance failure its owner handles; NaN passes the factorization but makes d² NaN,
    # which the gate refuses. Either way the state is not touched.
    ukf = BatchedUKF(3, 0.01, RobustSigmaPoints(3, 0.5, 2.0, 0.0), fx_batch=None)
    ukf.x, ukf.P = np.zeros(3), np.eye(3)
    with pytest.raises(CovarianceFailure, match="^innovation covariance is not finite"):
        ukf.update_linear(np.array([0.1, 0.2]), np.array([0, 1]), np.diag([-np.inf, 1.0]))
    applied, d2 = ukf.update_linear(np.array([0.1, 0.2]), np.array([0, 1]),
                                    np.diag([np.nan, 1.0]))
    assert not applied and np.isnan(d2)
    np.testing.assert_array_equal(ukf.x, 0.0)
    np.testing.assert_array_equal(ukf.P, np.eye(3))


def test_a_fresh_sigma_point_set_reports_the_plain_path_and_the_transform_needs_no_noise():
    pts = RobustSigmaPoints(4, 0.5, 2.0, 0.0)
    assert pts.last_path == CholeskyPath.PLAIN  # nothing factored yet: nothing went wrong
    rng = np.random.default_rng(14)
    x, P = rng.standard_normal(4), _spd(4, rng)
    m, C = unscented_transform(pts.sigma_points(x, P), pts.Wm, pts.Wc)
    np.testing.assert_allclose(m, x, atol=1e-12)
    np.testing.assert_allclose(C, P, atol=1e-12)


def test_sigma_points_use_their_own_jitter_and_eigenvalue_floor():
    # the square root is of A = (n + λ) P. Smallest eigenvalue of P −1e-9·s: the filter's
    # jitter 1e-6 (not the 1e-12 default) succeeds at the first try, so the points carry
    # P + 1e-6·mean|diag A|/(n + λ)·I
    n = 4
    V, _ = np.linalg.qr(np.random.default_rng(15).standard_normal((n, n)))
    w = np.array([2.0, 1.0, 0.5, -1e-9])
    P = (V * w) @ V.T
    pts = RobustSigmaPoints(n, 1.0, 2.0, 0.0, jitter=1e-6)  # α = 1, κ = 0: n + λ = n
    sig = pts.sigma_points(np.zeros(n), P)
    assert pts.last_path == CholeskyPath.JITTER
    d = sig - 0.0
    s = np.mean(np.abs(np.diag(n * P)))
    np.testing.assert_allclose((d.T * pts.Wc) @ d, P + 1e-6 * s / n * np.eye(n), atol=1e-12)
    # strongly indefinite: clipped at the filter's floor, min_eigenvalue·max(1, s)
    w = np.array([2.0, 1.0, 0.5, -1.0])
    P = (V * w) @ V.T
    pts = RobustSigmaPoints(n, 1.0, 2.0, 0.0, min_eigenvalue=1e-3)
    sig = pts.sigma_points(np.zeros(n), P)
    assert pts.last_path == CholeskyPath.CLIPPED
    s = np.mean(np.abs(np.diag(n * P)))
    floor = 1e-3 * max(1.0, s)
    np.testing.assert_allclose((sig.T * pts.Wc) @ sig,
                               (V * np.maximum(n * w, floor)) @ V.T / n, atol=1e-12)


def test_unscented_gate_lets_through_a_distance_equal_to_it():
    # the gate refuses d² > gate_d2 only: an innovation exactly at the gate is applied
    rng = np.random.default_rng(16)
    x, P, R = rng.standard_normal(3), _spd(3, rng), np.diag([0.2])
    z = np.array([x[0] + 1.3])

    def h(sig):
        return sig[:, :1] ** 3  # nonlinear, vectorized

    probe = BatchedUKF(3, 0.01, RobustSigmaPoints(3, 0.5, 2.0, 0.0), fx_batch=None)
    probe.x, probe.P = x.copy(), P.copy()
    _, d2 = probe.update_sigma(z, h, R)
    ukf = BatchedUKF(3, 0.01, RobustSigmaPoints(3, 0.5, 2.0, 0.0), fx_batch=None)
    ukf.x, ukf.P = x.copy(), P.copy()
    applied, d2_again = ukf.update_sigma(z, h, R, gate_d2=d2)
    assert applied and d2_again == d2
    np.testing.assert_array_equal(ukf.x, probe.x)


def test_default_floor_of_the_sigma_points_is_negligible():
    # the default min_eigenvalue (1e-14, as robust_cholesky's) clips a negative direction of
    # (n + λ)P to about 1e-14·mean|diag|, i.e. no spread along it, not to a unit variance
    n = 4
    V, _ = np.linalg.qr(np.random.default_rng(17).standard_normal((n, n)))
    w = np.array([2.0, 1.0, 0.5, -1.0])
    pts = RobustSigmaPoints(n, 1.0, 2.0, 0.0)
    sig = pts.sigma_points(np.zeros(n), (V * w) @ V.T)
    assert pts.last_path == CholeskyPath.CLIPPED
    v = V[:, -1]
    assert v @ ((sig.T * pts.Wc) @ sig) @ v < 1e-12
