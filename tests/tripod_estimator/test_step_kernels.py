"""The compiled steps of the stance UKF (issue 24) against the formulas they re-implement.

- the stance kinematics (leg angles, rates, rolling) against the kernel before issue 24 (what
  the code at bench/baseline.py's BASELINE_REV computed on these states, golden data in
  tests/data/stance_kinematics_v0.npz written once by tools/make_golden.py), also where a
  leg's pitch passes π, and where rows repeat row 0 (taken from it, not computed);
- the prediction that uses the linear rows of the stance dynamics (`predict_moments`)
  against the textbook unscented transform of every propagated sigma point
  (`predict_from`);
- the IMU and base-pose conversions against `tripod_estimator.rotations`.
"""
from pathlib import Path

import numpy as np
import pytest

from tripod_description import NQ, RobotModel
from tripod_description import stance as stance_module
from tripod_description.stance import StanceKinematics, stance_kinematics_rows
from tripod_estimator import rotations, sigma_kernels, step_kernels
from tripod_estimator.estimator import Estimator

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROOT = Path(__file__).resolve().parents[2]
# the old kernel's outputs on seeded states, from the frozen copy (tools/make_golden.py)
GOLDEN_KINEMATICS = ROOT / "tests" / "data" / "stance_kinematics_v0.npz"

ROBOT = RobotModel.load()


def _states(n, rng, spread=1.0):
    kin = StanceKinematics(ROBOT)
    c0, _ = kin.stance_of(ROBOT.stance_q(), np.zeros(NQ))
    c = c0 + spread * rng.normal(0, 1, (n, 15)) * np.r_[[0.01] * 3, [0.05] * 3, [0.3] * 3,
                                                          [0.005] * 6]
    v = rng.normal(0, 1, (n, 9)) * np.r_[[0.1] * 3, [0.5] * 3, [1.0] * 3]
    return kin, np.ascontiguousarray(c), np.ascontiguousarray(v)


def _pitch_states():
    """Leg 1's foot just above its hip and behind the pitch axis, 40 heights (the pitch
    test's states)."""
    kin = StanceKinematics(ROBOT)
    c0, _ = kin.stance_of(ROBOT.stance_q(), np.zeros(NQ))
    rows = []
    for lz in np.linspace(0.002, 0.25, 40):
        c = c0[0].copy()
        c[0:6] = [0.0, 0.0, kin.foot_heights[0] - lz, 0.0, 0.0, 0.0]  # level base, low
        c[9:11] = [kin.legs[0, 0] + 0.002, 0.0]   # 2 mm out from leg 1's yaw axis
        rows.append(c)
    c = np.ascontiguousarray(rows)
    return kin, c, np.zeros((len(c), 9))


def _kinematics(module, kin, c, v):
    n = len(c)
    out = np.empty((n, 9)), np.empty((n, 9)), np.empty((n, 6))
    module.stance_kinematics_kernel(c, v, kin.legs, *out)
    return out


def assert_the_golden_legs(kin, g) -> None:
    """The same robot's legs as the golden data's; the table's last column (issue 28: the
    rolling radius, the foot centre's height above its ground) is on flat ground the foot
    centre's height, which the old kernel took for it."""
    np.testing.assert_array_equal(kin.legs[:, :9], g["legs"])
    np.testing.assert_array_equal(kin.legs[:, 9], kin.legs[:, 8])


@pytest.mark.parametrize("spread", [1.0, 8.0])
def test_the_kinematics_are_the_kernel_before_issue_24(spread):
    """The same leg angles, rates and rolling to rounding: the rates now take the sines and
    cosines of the pitch angles from the leg's triangle instead of calling sin and cos, and
    the pitch is one atan2 of them; 1e-13 relative is a few hundred ulps, measured 1e-15 (at
    8x the spread, a sigma point's tail, the legs reach far from the stance)."""
    g = np.load(GOLDEN_KINEMATICS)
    tag = f"spread{spread:g}"
    kin = StanceKinematics(ROBOT)
    assert_the_golden_legs(kin, g)
    c, v = g[f"{tag}_c"], g[f"{tag}_v"]
    new = _kinematics(stance_module, kin, c, v)
    old = (g[f"{tag}_angles"], g[f"{tag}_rates"], g[f"{tag}_rolling"])
    for a, b in zip(new, old):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())


def test_the_pitch_passes_pi_without_a_jump():
    """Leg 1's foot just above its hip and behind the pitch axis (ρ < 0, lz > 0: α =
    atan2(lz, ρ) near π, the knee folded), a state only a sigma point far in a tail asks for:
    there α + β passes π, the one atan2 of the new kernel returns it less 2π, and the kernel
    puts it back; the sum of the two atan2 of the old kernel, which has no such branch, is
    the reference (to rounding: 1e-12 rad)."""
    g = np.load(GOLDEN_KINEMATICS)
    kin = StanceKinematics(ROBOT)
    assert_the_golden_legs(kin, g)
    new = _kinematics(stance_module, kin, g["pitch_c"], g["pitch_v"])
    pitch_new, pitch_old = new[0][:, 1], g["pitch_angles"][:, 1]
    assert pitch_old.min() < np.pi < pitch_old.max()  # the branch is exercised, both sides
    np.testing.assert_allclose(pitch_new, pitch_old, rtol=0, atol=1e-12)


def test_rows_that_read_what_row_0_reads_take_row_0s_outputs():
    """Sigma points along the arm or the unmodelled acceleration leave every leg input as
    the centre's: those rows are copied from row 0 (bit for bit what computing them gives),
    a row that differs in one leg input is computed."""
    kin, c, v = _states(6, np.random.default_rng(21))
    c[1:], v[1:] = c[0], v[0]
    c[1:3, 6:9] += 0.1                     # the arm: no leg reads it
    v[3, 6:9] += 1.0                       # the arm rates: neither
    c[4, 10] += 1e-9                       # a foot: computed
    v[5, 2] += 1e-9                        # the base velocity: computed
    a, r, ro = (np.full((6, k), np.nan) for k in (9, 9, 6))
    stance_kinematics_rows(c, v, kin.legs, a, r, ro)
    for out in (a, r, ro):
        for row in (1, 2, 3):
            np.testing.assert_array_equal(out[row], out[0])
    one = [np.empty((1, k)) for k in (9, 9, 6)]
    for row in (4, 5):  # computed rows: what the row alone gives
        stance_kinematics_rows(c[row:row + 1], v[row:row + 1], kin.legs, *one)
        for full, alone in zip((a, r, ro), one):
            np.testing.assert_array_equal(full[row], alone[0])
    assert not np.array_equal(ro[5], ro[0])


def _filter_state():
    """x, P of a filter that has run: P with its correlations (the feet with the base)."""
    est = Estimator(ROBOT)
    rng = np.random.default_rng(22)
    q = ROBOT.stance_q()
    for _ in range(30):
        est.predict(np.zeros(12) + 0.1)
        est.update_encoders(np.r_[q[6:], np.zeros(12)] + rng.normal(0, 1e-3, 24))
        est.update_imu(np.r_[1.0, 0, 0, 0, rng.normal(0, 0.01, 3), 0, 0, 9.81])
    return est


def test_the_prediction_on_the_linear_rows_is_the_unscented_transform():
    """`predict_moments` takes the linear rows of the stance dynamics (all but the six foot
    coordinates) by F P Fᵀ: the unscented transform of a linear map is exact, so the two
    agree to rounding. The textbook transform loses the digits of |x|/σ in χ − x̄ (up to
    ~4e3 here), ~1e-12 of a standard deviation; bound 1e-10 (and of the scale
    sqrt(P_ii P_jj) for P)."""
    est = _filter_state()
    u = est.ukf
    x, P = u.x.copy(), u.P.copy()
    x[15:24] += [0.02, -0.01, 0.005, 0.3, -0.2, 0.1, 1.0, -0.5, 0.2]  # moving: rolling feet
    vdot = np.array([0.1, -0.2, 0.3, 1.0, -2.0, 0.5, 3.0, -1.0, 2.0])
    sig, ok = sigma_kernels.sigma_points(x, P, est._scale)
    assert ok
    args = (vdot, est._period_s, est._legs, u.Wm, u.Wc)
    x_ref, P_ref = step_kernels.predict_from(sig, *args, u.Q)
    x_new, P_new = step_kernels.predict_moments(sig, *args, P, u.Q)
    sd = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(x_new - x_ref) / sd) < 1e-10
    assert np.max(np.abs(P_new - P_ref) / np.outer(sd, sd)) < 1e-10
    np.testing.assert_array_equal(P_new, P_new.T)
    assert np.abs(P_new[9:15, 0:9] - P[9:15, 0:9]).max() > 0  # the feet moved with the base


def test_the_measurement_conversions_are_the_rotations_modules():
    """The compiled IMU and pose conversions: the same closed forms as
    `rotations.rpy_from_quat` and `orientation_noise_in_rpy` (1e-15: a few ulps)."""
    rng = np.random.default_rng(23)
    x = np.zeros(33)
    for _ in range(20):
        x[3:6] = rng.uniform(-0.5, 0.5, 3)
        quat = rng.normal(0, 1, 4)
        imu = np.r_[quat, rng.normal(0, 1, 3), 0.0, 0.0, 9.81]
        z, R = step_kernels.imu_measurement(x, imu, 0.01, 0.02)
        np.testing.assert_allclose(z, np.r_[rotations.rpy_from_quat(quat), imu[4:7]],
                                   atol=1e-15)
        R_ref = np.zeros((6, 6))
        R_ref[:3, :3] = rotations.orientation_noise_in_rpy(x[3:6], 0.01)
        R_ref[3:, 3:] = np.eye(3) * 0.02 ** 2
        np.testing.assert_allclose(R, R_ref, rtol=1e-14, atol=1e-20)
        pose = np.r_[rng.normal(0, 1, 3), quat]
        z, R = step_kernels.base_pose_measurement(x, pose, 0.001, 0.01)
        np.testing.assert_allclose(z, np.r_[pose[:3], rotations.rpy_from_quat(quat)],
                                   atol=1e-15)
        np.testing.assert_allclose(R[3:, 3:], R_ref[:3, :3], rtol=1e-14, atol=1e-20)
    z, _ = step_kernels.imu_measurement(x, np.zeros(10), 0.01, 0.02)  # a zero quaternion
    assert np.isnan(z[:3]).all()  # NaN (counted as a non-finite sample), never a raise


def test_on_robust_sigma_points_the_prediction_takes_the_covariance_they_stand_for():
    """Where P has no Cholesky factor (jitter or clipping: `Estimator._predict_points`) the
    sigma points stand for UᵀU / (n + λ), not P: with that covariance the prediction on the
    linear rows is again the unscented transform of the points, to rounding."""
    est = _filter_state()
    u = est.ukf
    v = np.random.default_rng(24).standard_normal(33)
    P = u.P - 5.0 * (v @ u.P @ v) / (v @ v) ** 2 * np.outer(v, v)  # indefinite
    assert np.linalg.eigvalsh(P).min() < 0
    sig = u.points_fn.sigma_points(u.x, P)
    assert u.points_fn.last_path.name in ("JITTER", "CLIPPED")
    U = sig[1:34] - sig[0]
    P_eff = np.ascontiguousarray(U.T @ U / est._scale)
    args = (np.zeros(9), est._period_s, est._legs, u.Wm, u.Wc)
    x_ref, P_ref = step_kernels.predict_from(sig, *args, u.Q)
    x_new, P_new = step_kernels.predict_moments(sig, *args, P_eff, u.Q)
    sd = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(x_new - x_ref) / sd) < 1e-10
    assert np.max(np.abs(P_new - P_ref) / np.outer(sd, sd)) < 1e-10
