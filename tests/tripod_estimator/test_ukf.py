"""The stance UKF of tripod_estimator (issues 4, 10, 14): the generic UKF pieces against
filterpy and the textbook, the stance kinematics and dynamics against MuJoCo, the filter's
numerics on a standing robot, and the filter against a plain UKF on the same data.

ukf.py against independent computations: the unscented transform's moments, the linear
prediction, the wrapped innovation and the unscented update with a nonlinear h (filterpy's
UnscentedKalmanFilter.update as the reference implementation).

BatchedUKF.update_sigma with a nonlinear measurement (issue 17): the README's "the encoder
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
import re
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

import tripod_estimator
from tripod_description import NQ
from tripod_description.robot_model import constrained_acceleration
from tripod_description.stance import StanceKinematics
from tripod_description.stance_dynamics import NX, StanceDynamics
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.reference_filter import ENCODER_IDX, plain_covariances, plain_ukf
from tripod_estimator.robust import CholeskyPath, robust_cholesky
from tripod_estimator.rotations import body_rates, rpy_from_quat
from tripod_estimator.ukf import (
    BatchedUKF,
    CovarianceFailure,
    RobustSigmaPoints,
    unscented_transform,
)
from tripod_scenario import DisturbanceSchedule, SensorSpec, load_scenario
from tripod_sim.plant import Plant
from tripod_sim.sensors import SensorSuite

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "estimator.yaml"


def _random_spd(n, rng):
    A = rng.standard_normal((n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


@pytest.fixture(scope="module")
def standing(robot):
    """A settled standing state (q, q̇ [18] each) and the torque [12] that holds it."""
    p = Plant(robot)
    qs = robot.stance_q()
    for _ in range(400):
        tau = 80.0 * (qs[6:] - p.q[6:]) - 2.0 * p.qd[6:]
        p.step(tau)
    return p.q, p.qd, p.applied_torque()


def test_core_is_ros_free():
    for f in Path(tripod_estimator.__file__).parent.rglob("*.py"):
        if f.name.endswith("_node.py"):
            continue
        bad = re.search(r"^\s*(import|from) rclpy", f.read_text(), re.M)
        assert bad is None, f"{f} imports rclpy"


def test_estimator_yaml_holds_the_defaults_and_bad_values_name_themselves():
    assert EstimatorConfig.from_yaml(CONFIG) == EstimatorConfig()
    with pytest.raises(ValueError, match="alpha"):
        EstimatorConfig(alpha=0.0)
    with pytest.raises(ValueError, match="q_arm_rad"):
        EstimatorConfig(q_arm_rad=-1.0)
    with pytest.raises(ValueError, match="r_encoder_position_rad"):
        EstimatorConfig(r_encoder_position_rad=-1.0)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) alhpa"):
        EstimatorConfig.from_dict({"alhpa": 0.1})


def test_measurement_noise_is_the_sensor_specifications_unless_overridden():
    # issue 19: one sensor model; R follows the specification the simulator samples from
    spec = SensorSpec().with_encoder_noise_scale(3.0)
    n = EstimatorConfig().noise(spec)
    assert n.encoder_position_rad == 3 * SensorSpec().encoders.position_std_rad
    assert n.encoder_velocity_rad_s == 3 * SensorSpec().encoders.velocity_std_rad_s
    assert n.imu_gyro_rad_s == spec.imu.gyro_std_rad_s
    mismatched = EstimatorConfig(r_encoder_position_rad=1e-2).noise(spec)  # on purpose
    assert mismatched.encoder_position_rad == 1e-2
    assert mismatched.encoder_velocity_rad_s == n.encoder_velocity_rad_s


@pytest.mark.parametrize("alpha", [1e-2, 0.5, 1.0])
def test_sigma_points_equal_filterpys(alpha):
    rng = np.random.default_rng(0)
    n = 8
    x, P = rng.standard_normal(n), _random_spd(n, rng)
    ours = RobustSigmaPoints(n, alpha, 2.0, 0.0)
    ref = MerweScaledSigmaPoints(n, alpha, 2.0, 0.0)
    np.testing.assert_allclose(ours.sigma_points(x, P), ref.sigma_points(x, P), atol=1e-12)
    np.testing.assert_allclose(ours.Wm, ref.Wm)


def test_linear_update_is_the_kalman_update_and_matches_filterpys_ukf():
    rng = np.random.default_rng(1)
    n, idx = 6, np.array([1, 4])
    x, P, R = rng.standard_normal(n), _random_spd(n, rng), np.diag([0.3, 0.2])
    z = rng.standard_normal(2)
    H = np.zeros((2, n))
    H[[0, 1], idx] = 1.0
    # textbook: K = P Hᵀ (H P Hᵀ + R)⁻¹, x⁺ = x + K (z − H x), P⁺ = (I − K H) P
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    x_kf, P_kf = x + K @ (z - H @ x), (np.eye(n) - K @ H) @ P
    ours = BatchedUKF(n, 0.01, RobustSigmaPoints(n, 0.5, 2.0, 0.0), fx_batch=None)
    ours.x, ours.P = x.copy(), P.copy()
    applied, d2 = ours.update_linear(z, idx, R)
    assert applied
    np.testing.assert_allclose(ours.x, x_kf, atol=1e-12)
    np.testing.assert_allclose(ours.P, P_kf, atol=1e-12)
    y = z - H @ x
    np.testing.assert_allclose(d2, y @ np.linalg.solve(H @ P @ H.T + R, y), rtol=1e-12)
    # filterpy's UKF with a linear h is exact too: the same numbers
    ref = UnscentedKalmanFilter(n, 2, 0.01, hx=lambda s: s[idx], fx=lambda s, dt: s,
                                points=MerweScaledSigmaPoints(n, 0.5, 2.0, 0.0))
    ref.x, ref.P, ref.R = x.copy(), P.copy(), R
    ref.sigmas_f = ref.points_fn.sigma_points(x, P)
    ref.update(z)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-10)
    np.testing.assert_allclose(ours.P, ref.P, atol=1e-10)
    # and our unscented update with the same linear h agrees
    sig = BatchedUKF(n, 0.01, RobustSigmaPoints(n, 0.5, 2.0, 0.0), fx_batch=None)
    sig.x, sig.P = x.copy(), P.copy()
    sig.update_sigma(z, lambda s: s[:, idx], R)
    np.testing.assert_allclose(sig.x, x_kf, atol=1e-10)
    np.testing.assert_allclose(sig.P, P_kf, atol=1e-10)


@pytest.mark.parametrize("p", [1e-6, 1e-3, 0.05])
def test_the_gates_are_the_chi_square_quantiles_of_their_dimensions(robot, p):
    """The Mahalanobis gate of each sensor is the χ² quantile with that false-rejection
    probability: P(χ²_k > gate) = p for k = 24 (encoders) and 6 (IMU, base pose), and the
    very numbers scipy.stats.chi2.isf gives."""
    from scipy.stats import chi2
    ukf = Estimator(robot, replace(EstimatorConfig(), gate_probability=p), SensorSpec())
    for sensor, k in (("encoders", 24), ("imu", 6), ("base_pose", 6)):
        assert ukf._gate[sensor] == chi2.isf(p, k)
        assert chi2.sf(ukf._gate[sensor], k) == pytest.approx(p, rel=1e-9)


def test_gate_rejects_without_touching_the_state():
    rng = np.random.default_rng(2)
    ukf = BatchedUKF(4, 0.01, RobustSigmaPoints(4, 0.5, 2.0, 0.0), fx_batch=None)
    ukf.x, ukf.P = np.zeros(4), np.eye(4)
    applied, d2 = ukf.update_linear(np.array([50.0, 0.0]), np.array([0, 1]), np.eye(2) * 1e-6,
                                    gate_d2=20.0)
    assert not applied and d2 > 2000  # (50)² / (1 + 1e-6)
    np.testing.assert_array_equal(ukf.x, 0.0)
    np.testing.assert_array_equal(ukf.P, np.eye(4))
    del rng


@pytest.mark.parametrize("case", ["spd", "singular", "indefinite", "nan"])
def test_robust_cholesky_never_raises_and_changes_only_what_it_must(case):
    rng = np.random.default_rng(3)
    n = 12
    P = _random_spd(n, rng)
    if case == "singular":
        v = rng.standard_normal((n, 3))
        P = v @ v.T  # rank 3
    elif case == "indefinite":
        P = P - 3.0 * np.outer(P[0], P[0]) / P[0, 0]
    elif case == "nan":
        P[2, 3] = np.nan
    L, path = robust_cholesky(P)
    expected = {"spd": CholeskyPath.PLAIN, "singular": CholeskyPath.JITTER,
                "indefinite": CholeskyPath.CLIPPED, "nan": CholeskyPath.FAILED}[case]
    assert path == expected
    if case == "nan":
        assert L is None
        return
    assert np.isfinite(L).all()
    np.testing.assert_array_equal(L, np.tril(L))  # a Cholesky factor: lower triangular
    LLt = L @ L.T
    scale = np.mean(np.abs(np.diag(P)))  # robust.py's jitter and clipping scale
    # Round-off of a factorization and of an eigendecomposition of an n = 12 matrix, measured
    # (seed 3) at most 7e-17·‖P‖ in each case here; 1e-14·‖P‖ is 100x that and still below
    # the smallest change a fallback makes: the singular case's jitter ε = 2.5e-12 (the first
    # try, 1e-12·scale) against a tolerance of 1.5e-13 there; the clipped eigenvalue, −6.5.
    tol = 1e-14 * np.linalg.norm(P, 2)
    if case == "spd":
        np.testing.assert_allclose(LLt, P, rtol=0, atol=tol)  # untouched
    elif case == "singular":
        # P + εI exactly, ε = 1e-12·scale·100^k for the k-th of the six tries (robust.py):
        # the jitter adds a multiple of the identity and nothing else
        D = LLt - P
        eps = np.mean(np.diag(D))
        np.testing.assert_allclose(D, eps * np.eye(n), rtol=0, atol=tol)
        k = np.log(eps / (1e-12 * scale)) / np.log(100.0)
        assert abs(k - round(k)) < 1e-3 and 0 <= round(k) < 6, k
    else:
        # eigenvalue clipping, written out: V diag(max(w, floor)) Vᵀ with floor =
        # 1e-14·scale (robust.py's min_eigenvalue relative to the diagonal); the factor
        # reproduces P on the eigenvectors it keeps and raises only the negative ones
        w, V = np.linalg.eigh(P)
        floor = 1e-14 * max(scale, 1.0)
        neg = w < floor
        assert neg.sum() == 1  # the one direction removed by the rank-one subtraction
        np.testing.assert_allclose(LLt, (V * np.maximum(w, floor)) @ V.T, rtol=0, atol=tol)
        keep = V[:, ~neg]
        np.testing.assert_allclose(keep.T @ LLt @ keep, np.diag(w[~neg]), rtol=0, atol=tol)
        np.testing.assert_allclose(keep.T @ (LLt - P), 0.0, rtol=0, atol=tol)
        v = V[:, neg][:, 0]
        assert abs(v @ LLt @ v - floor) < tol  # raised to the floor, not beyond
        # the nearest positive semi-definite matrix (Frobenius): the change is |w_neg|
        np.testing.assert_allclose(np.linalg.norm(LLt - P), floor - w[neg][0], rtol=1e-9)


def test_rotations_match_mujoco(robot):
    d = robot.make_data()
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = robot.stance_q()
        q[3:6] = rng.uniform(-0.6, 0.6, 3)
        qd = np.zeros(18)
        qd[3:6] = rng.standard_normal(3)
        robot.set_state(d, q, qd)
        mujoco.mj_forward(robot.mj, d)
        quat = d.xquat[robot.mj.body("base").id]
        np.testing.assert_allclose(rpy_from_quat(quat), q[3:6], atol=1e-12)
        gyro = d.sensordata[robot.mj.sensor("imu_gyro").adr[0]:][:3]
        np.testing.assert_allclose(body_rates(q[3:6], qd[3:6]), gyro, atol=1e-12)


def _random_stance(robot, rng, n):
    kin = StanceKinematics(robot)
    c0, _ = kin.stance_of(robot.stance_q(), np.zeros(NQ))
    c = c0 + rng.normal(0, 1, (n, 15)) * np.r_[[0.01] * 3, [0.05] * 3, [0.3] * 3, [0.005] * 6]
    v = rng.normal(0, 1, (n, 9)) * np.r_[[0.1] * 3, [0.5] * 3, [1.0] * 3]
    return kin, c, v


def test_stance_states_satisfy_the_contacts_of_robot_model(robot):
    # every generalized state made from stance coordinates keeps the contact points still
    # (J_c q̇ = 0 with MuJoCo's Jacobian) and puts the foot centres where the state says
    kin, c, v = _random_stance(robot, np.random.default_rng(10), 40)
    q, qd = kin.generalized(c, v)
    d = robot.make_data()
    for i in range(len(c)):
        robot.set_state(d, q[i], qd[i])
        np.testing.assert_allclose(robot.contact_jacobian(d) @ qd[i], 0.0, atol=1e-12)
        np.testing.assert_allclose(robot.feet_fk(q[i]), kin.foot_centres(c[i])[0], atol=1e-12)
    c2, v2 = kin.stance_of(q, qd)  # and back
    np.testing.assert_allclose(c2, c, atol=1e-12)
    np.testing.assert_allclose(v2, v, atol=1e-15)


def test_foot_rolling_is_the_motion_of_the_foot_centres(robot):
    # ċ = r ω_shank × ẑ against a finite difference of the foot centres along the motion:
    # central difference over ±h, truncation ~h² x 1e2 (a few 1e-10 m/s at h = 1e-6)
    kin, c, v = _random_stance(robot, np.random.default_rng(11), 20)
    q, qd = kin.generalized(c, v)
    _, rolling = kin.leg_rates(c, v)
    h = 1e-6
    up, _ = kin.stance_of(q + h * qd, qd)
    down, _ = kin.stance_of(q - h * qd, qd)
    np.testing.assert_allclose((up[:, 9:] - down[:, 9:]) / (2 * h), rolling, atol=1e-8)
    assert np.abs(rolling).max() > 1e-3  # the test moves the feet measurably


def test_stance_dynamics_obey_the_constrained_equations_of_motion(robot, standing):
    # (1) of StanceDynamics: q̈ with M q̈ + h = Sᵀτ + J_cᵀλ and J_c q̈ + J̇_c q̇ = 0
    q, qd, tau = standing
    dyn = StanceDynamics(robot, period_s=0.002)
    d = robot.make_data()
    t = robot.terms(d, q, qd)
    f = np.zeros(NQ)
    f[6:] = tau
    qdd, lam = constrained_acceleration(t, f)
    np.testing.assert_allclose(t.M @ qdd + t.h - f - t.J_c.T @ lam, 0.0, atol=1e-9)
    np.testing.assert_allclose(t.J_c @ qdd + t.Jdot_qdot, 0.0, atol=1e-9)
    c, v = dyn.kinematics.stance_of(q, qd)
    x = np.concatenate([c[0], v[0], np.zeros(9)])
    # the standing robot under its holding torque stays put: a few 1e-2 of gravity at most
    assert np.abs(dyn.acceleration(x, tau)).max() < 0.5
    x1 = dyn.step(x, tau)
    assert np.abs(x1[9:15] - x[9:15]).max() < 1e-6  # the feet stay (they only roll)


def test_stance_dynamics_step_is_its_equations_term_by_term(robot, standing):
    """(1): v̇ is the constrained q̈'s base and arm rows at x's (q, q̇) under Sᵀτ, bit for bit
    (the same solve), also for a second torque at the same state (the kept terms); (2): v⁺ =
    v + T (v̇ + a), a⁺ = a, c⁺ = c + T (v + v⁺)/2 on the base and the arm, h⁺ = h. The sums
    are the kernel's in another order: 1e-15 of values of order 1."""
    q, qd, tau = standing
    T = 0.002
    dyn = StanceDynamics(robot, period_s=T)
    c, v = dyn.kinematics.stance_of(q, qd)
    x = np.concatenate([c[0], v[0] + 0.01, np.linspace(-1.0, 1.0, 9)])  # moving, a ≠ 0
    qx, qdx = dyn.generalized(x)
    for torque in (tau, tau + 0.5):
        f = np.zeros(NQ)
        f[6:] = torque
        qdd, _ = constrained_acceleration(robot.terms(robot.make_data(), qx, qdx), f)
        np.testing.assert_array_equal(dyn.acceleration(x, torque),
                                      np.concatenate([qdd[0:6], qdd[15:18]]))
    vdot = dyn.acceleration(x, tau)
    heights = np.array([0.01, -0.02, 0.03])
    X = np.stack([x, x + 1e-4])
    for layout in (X, np.concatenate([X, np.tile(heights, (2, 1))], axis=1)):
        out = dyn.propagate(layout, vdot)
        v0, a = layout[:, 15:24], layout[:, 24:33]
        v1 = v0 + T * (vdot + a)
        np.testing.assert_allclose(out[:, 15:24], v1, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(out[:, 24:33], a)
        np.testing.assert_allclose(out[:, 0:9], layout[:, 0:9] + T * 0.5 * (v0 + v1),
                                   rtol=0, atol=1e-15)
        np.testing.assert_array_equal(out[:, 33:], layout[:, 33:])
    np.testing.assert_array_equal(dyn.step(x, tau), dyn.propagate(x[None], vdot)[0])


def test_stance_dynamics_name_bad_shapes(robot):
    dyn = StanceDynamics(robot, period_s=0.002)
    with pytest.raises(ValueError) as e:
        dyn.generalized(np.zeros(23))
    assert str(e.value) == "x: expected a vector of at least 24, got (23,)"
    with pytest.raises(ValueError) as e:
        dyn.propagate(np.zeros((2, 34)), np.zeros(9))
    assert str(e.value) == "X [N, 33 or 36] and vdot [9] expected, got (2, 34), (9,)"
    with pytest.raises(ValueError, match=r"got \(2, 33\), \(8,\)"):
        dyn.propagate(np.zeros((2, 33)), np.zeros(8))


def test_stance_dynamics_predict_the_plant_over_a_period(robot, standing):
    # the rigid-contact model against the plant's soft contacts and two 1 ms steps, from a
    # moving state: the velocity after one period agrees to a fraction of the process noise
    # (q_*_velocity 1e-3 m/s, 1e-2 rad/s per period)
    q, qd, tau = standing
    rng = np.random.default_rng(12)
    tau = tau + rng.normal(0, 0.5, 12)
    p = Plant(robot)
    p.reset(q, qd)
    dyn = StanceDynamics(robot, period_s=0.002)
    c, v = dyn.kinematics.stance_of(p.q, p.qd)
    x1 = dyn.step(np.concatenate([c[0], v[0], np.zeros(9)]), tau)
    p.step(tau)
    c1, v1 = dyn.kinematics.stance_of(p.q, p.qd)
    assert np.abs(x1[15:18] - v1[0, 0:3]).max() < 1e-3
    assert np.abs(x1[18:24] - v1[0, 3:9]).max() < 1e-2


@pytest.fixture
def estimator(robot, standing):
    q, qd, _ = standing
    return Estimator(robot, EstimatorConfig(), SensorSpec(), q0=q, qd0=qd)


def _run_standing(est, standing, n, rng, z_hook=None):
    q, qd, tau = standing
    z_true = np.concatenate([q[6:], qd[6:]])
    std = np.repeat([1e-3, 0.1], 12)
    infos = []
    for k in range(n):
        est.predict(tau)
        z = z_true + std * rng.standard_normal(24)
        if z_hook is not None:
            z = z_hook(k, z)
        infos.append(est.update_encoders(z))
    return infos


def test_outlier_of_50_sigma_is_rejected_counted_and_does_not_move_the_estimate(
        estimator, standing):
    rng = np.random.default_rng(7)
    _run_standing(estimator, standing, 100, rng)
    gated0 = estimator.status.gated["encoders"]
    q_before = estimator.q
    estimator.predict(standing[2])
    x_pred = estimator.x
    z = np.concatenate([standing[0][6:], standing[1][6:]]) + np.repeat([1e-3, 0.1], 12) * \
        rng.standard_normal(24)
    z[1] += 50 * 1e-3  # leg1 hip pitch position, 50 σ
    info = estimator.update_encoders(z)
    assert info.gated and not info.accepted and info.d2 > info.gate_d2
    assert estimator.status.gated["encoders"] == gated0 + 1
    np.testing.assert_array_equal(estimator.x, x_pred)  # no correction: the prediction
    # (an accepted outlier would move hip pitch by a good part of 0.05 rad; half an encoder
    # σ bounds the one-period motion of the prediction)
    assert np.abs(estimator.q[6:18] - q_before[6:18]).max() < 5e-4
    assert _run_standing(estimator, standing, 1, rng)[0].accepted  # not locked out


def test_non_finite_measurement_is_counted_not_used(estimator, standing):
    x = estimator.x
    z = np.concatenate([standing[0][6:], standing[1][6:]])
    z[3] = np.nan
    info = estimator.update_encoders(z)
    assert not info.accepted and info.reason == "non-finite measurement"
    assert estimator.status.non_finite_measurements == 1
    np.testing.assert_array_equal(estimator.x, x)
    with pytest.raises(ValueError, match="encoders z"):
        estimator.update_encoders(np.zeros(23))


@pytest.mark.parametrize("damage", ["indefinite", "nan"])
def test_broken_covariance_never_raises_or_returns_nan(estimator, standing, damage):
    rng = np.random.default_rng(8)
    _run_standing(estimator, standing, 20, rng)
    P = estimator.P
    if damage == "indefinite":
        # drive P towards indefiniteness: subtract more than it holds along one direction
        v = rng.standard_normal(NX)
        estimator.P = P - 5.0 * (v @ P @ v) / (v @ v) ** 2 * np.outer(v, v)
    else:
        P[5, 7] = np.nan
        estimator.P = P
    _run_standing(estimator, standing, 20, rng)
    s = estimator.status
    assert np.isfinite(estimator.x).all() and np.isfinite(estimator.P).all()
    assert np.all(np.linalg.eigvalsh(estimator.P) > 0)
    if damage == "indefinite":
        assert s.cholesky_jitter + s.cholesky_clipped >= 1  # the fallback ran and was counted
    else:
        assert s.covariance_resets >= 1
    # and the estimate is still good: joints within 5 mrad of the truth
    assert np.abs(estimator.q[6:18] - standing[0][6:18]).max() < 5e-3


def test_a_filter_that_lost_track_says_so_and_starts_over(estimator, standing):
    # issue 19: encoders far from the state for a whole window (here: the state pushed
    # 0.2 rad off on the arm, with P too confident to correct it) -> the NIS average leaves
    # its bound, the filter reports it and re-initializes from the sensors
    rng = np.random.default_rng(9)
    _run_standing(estimator, standing, 60, rng)
    assert not estimator.status.inconsistent and estimator.status.reinitializations == 0
    x = estimator.x
    x[6:9] += 0.2
    estimator.ukf.x = x
    estimator.P = estimator.P * 1e-6
    _run_standing(estimator, standing, 60, rng)
    s = estimator.status
    assert s.reinitializations >= 1
    assert "inconsistent" in s.last_event or s.inconsistent
    assert np.abs(estimator.q[15:18] - standing[0][15:18]).max() < 5e-3  # back on the arm


def test_the_stance_filter_is_at_least_as_good_as_a_plain_ukf_on_the_same_data(robot):
    """Issue 10: validated against the plain filter (filterpy, 36 states, one MuJoCo step of
    the plant's physics per sigma point) on the same recorded data: the paper's scenario
    under DHSMC on the true state, the applied torques and the seeded encoder noise. Before
    the shock (0.2 to 1.0 s: the plain filter has no disturbance model) the stance filter's
    joint errors are no larger (measured: q 3.3e-4 vs 3.4e-4 rad, q̇ 0.023 vs 0.023 rad/s;
    the bound allows 10 % for the seed)."""
    from tripod_controller.controller import make_controller
    sc = load_scenario(ROOT / "config" / "scenario.yaml")
    spec = SensorSpec.from_yaml(ROOT / "config" / "noise.yaml")
    plant = Plant(robot)
    ctrl = make_controller("dhsmc", robot, sc)
    dist = DisturbanceSchedule(sc)
    sensors = SensorSuite(robot, spec, np.random.default_rng(1))
    taus, zs, truth = [], [], []
    for _ in range(500):  # 1.0 s
        t = plant.t_s
        plant.step(ctrl.compute(t, plant.q, plant.qd).tau, dist.at(t))
        taus.append(plant.applied_torque())
        zs.append(sensors.encoders(plant))
        truth.append(np.concatenate([plant.q, plant.qd]))
    truth = np.array(truth)
    ours = Estimator(robot, replace(EstimatorConfig(), use_imu=False, use_base_pose=False), spec)
    Q, P0, R = plain_covariances(encoder_position_rad=spec.encoders.position_std_rad,
                                 encoder_velocity_rad_s=spec.encoders.velocity_std_rad_s)
    plain = plain_ukf(robot, np.concatenate([robot.stance_q(), np.zeros(NQ)]),
                      period_s=sc.control_period_s, Q=Q, P0=P0, R=R)
    ours_x, plain_x = [], []
    for tau, z in zip(taus, zs):
        ours.predict(tau)
        ours.update_encoders(z)
        ours_x.append(np.concatenate([ours.q, ours.qd]))
        plain.predict(tau=tau)
        plain.update(z)
        plain_x.append(plain.x.copy())
    pre = slice(100, 500)

    def err(xs, idx):
        return np.sqrt(np.mean((np.array(xs)[pre][:, idx] - truth[pre][:, idx]) ** 2))
    q_idx, qd_idx = ENCODER_IDX[:12], ENCODER_IDX[12:]
    print(f"q RMSE ours {err(ours_x, q_idx):.2e}, plain {err(plain_x, q_idx):.2e}; "
          f"q̇ ours {err(ours_x, qd_idx):.4f}, plain {err(plain_x, qd_idx):.4f}")
    assert err(ours_x, q_idx) <= 1.1 * err(plain_x, q_idx)
    assert err(ours_x, qd_idx) <= 1.1 * err(plain_x, qd_idx)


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


# float64 rounding over sums of ~2n+1 terms of order 1: 1e-12 is a thousand ulps
ATOL = 1e-12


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


def _range_bearing_from_a_beacon(s):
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
    z = _range_bearing_from_a_beacon(x[None])[0] + np.array([0.05, 0.2])
    z[1] -= 2 * np.pi  # (3.28 rad, reported in [−π, π))
    wrap = np.array([False, True])

    ours = BatchedUKF(n, 0.002, RobustSigmaPoints(n, alpha, 2.0, 0.0), fx_batch=None)
    ours.x, ours.P = x.copy(), P.copy()
    applied, d2 = ours.update_sigma(z, _range_bearing_from_a_beacon, R, gate_d2=100.0, wrap=wrap)
    assert applied

    def residual(a, b):
        d = np.subtract(a, b)
        d[1] = (d[1] + np.pi) % (2 * np.pi) - np.pi
        return d

    ref = UnscentedKalmanFilter(n, 2, 0.002, hx=lambda s: _range_bearing_from_a_beacon(s[None])[0],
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
