"""UKF pieces of tripod_estimator (issue 4): algebra against filterpy and the textbook Kalman
update, robust Cholesky, rotations against MuJoCo, the cheap process model against the full
one, gating of outliers, and recovery from a broken covariance."""
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

import tripod_estimator
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import ENCODER_IDX, Estimator
from tripod_estimator.process_model import ContactDynamicsModel
from tripod_estimator.robust import CholeskyPath, robust_cholesky
from tripod_estimator.rotations import body_rates, rpy_from_quat
from tripod_estimator.ukf import BatchedUKF, RobustSigmaPoints
from tripod_sim.plant import Plant

CONFIG = Path(__file__).resolve().parents[1] / "config" / "estimator.yaml"


def _random_spd(n, rng):
    A = rng.standard_normal((n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


@pytest.fixture(scope="module")
def standing(robot):
    """A settled standing state [36] and the torque [12] that holds it."""
    p = Plant(robot)
    qs = robot.stance_q()
    for _ in range(400):
        tau = 80.0 * (qs[6:] - p.q[6:]) - 2.0 * p.qd[6:]
        p.step(tau)
    return np.concatenate([p.q, p.qd]), p.applied_torque()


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
    with pytest.raises(ValueError, match="q_joint_rad"):
        EstimatorConfig(q_joint_rad=-1.0)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) alhpa"):
        EstimatorConfig.from_dict({"alhpa": 0.1})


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
def test_robust_cholesky_never_raises(case):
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
    if case in ("spd", "singular"):
        # jitter is at most 1e-12·100⁵ = 1e-2 relative... in practice the first tries succeed
        np.testing.assert_allclose(L @ L.T, P, atol=1e-6 * np.abs(P).max())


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


def test_cheap_prediction_model_agrees_with_the_full_model(robot, standing):
    """Validates the speed choices (one 2 ms Euler step, no noslip) against the plant's own
    settings (two 1 ms implicitfast steps, noslip 2) on the sigma points of a steady-state
    covariance (the estimator after 0.4 s of noisy encoders on a standing robot)."""
    x0, tau = standing
    with Estimator(robot, EstimatorConfig(), q0=x0[:18], qd0=x0[18:]) as est:
        _run_standing(est, standing, 200, np.random.default_rng(5))
        X = est.ukf.points_fn.sigma_points(est.x, est.P)
    with ContactDynamicsModel(robot, threads=2) as cheap, \
            ContactDynamicsModel(robot, substeps=2, noslip_iterations=2, euler=False,
                                 threads=0) as full:
        Yc, Yf = cheap.propagate(X, tau), full.propagate(X, tau)
    assert np.isfinite(Yc).all()
    dv = np.abs(Yc[:, 24:] - Yf[:, 24:]).max()
    dq = np.abs(Yc[:, 6:18] - Yf[:, 6:18]).max()
    # joint velocities per period: well inside the process noise (0.02 rad/s) and a tenth of
    # the encoder velocity noise (0.1 rad/s; measured 0.004); positions far below 1e-3 rad
    assert dv < 0.01, dv
    assert dq < 1e-4, dq


def test_threaded_rollout_equals_single_thread(robot, standing):
    x0, tau = standing
    X = x0 + 1e-4 * np.random.default_rng(6).standard_normal((73, 36))
    with ContactDynamicsModel(robot, threads=2) as a, ContactDynamicsModel(robot, threads=0) as b:
        np.testing.assert_array_equal(a.propagate(X, tau), b.propagate(X, tau))


@pytest.fixture
def estimator(robot, standing):
    x0, _ = standing
    est = Estimator(robot, EstimatorConfig(), q0=x0[:18], qd0=x0[18:])
    yield est
    est.close()


def _run_standing(est, standing, n, rng, z_hook=None):
    x0, tau = standing
    z_true = x0[ENCODER_IDX]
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
    x_before = estimator.x
    estimator.predict(standing[1])
    x_pred = estimator.x
    z = standing[0][ENCODER_IDX] + np.repeat([1e-3, 0.1], 12) * rng.standard_normal(24)
    z[1] += 50 * 1e-3  # leg1 hip pitch position, 50 σ
    info = estimator.update_encoders(z)
    assert info.gated and not info.accepted and info.d2 > info.gate_d2
    assert estimator.status.gated["encoders"] == gated0 + 1
    # no correction at all: the state is the prediction, within the model's one-step motion
    np.testing.assert_array_equal(estimator.x, x_pred)
    # (an accepted outlier would move hip pitch by a good part of 0.05 rad; half an encoder
    # σ bounds the one-period motion of the prediction)
    assert np.abs(estimator.x[6:18] - x_before[6:18]).max() < 5e-4
    # the next good sample is accepted again (the outlier did not lock the filter out)
    assert _run_standing(estimator, standing, 1, rng)[0].accepted


def test_non_finite_measurement_is_counted_not_used(estimator, standing):
    x = estimator.x
    z = standing[0][ENCODER_IDX].copy()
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
        v = rng.standard_normal(36)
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
    assert np.abs(estimator.x[6:18] - standing[0][6:18]).max() < 5e-3
