"""The feet as 3-D landmarks (issue 28; DESIGN.md section 4): on uneven ground the stance UKF
learns the foot centres' heights (x[33:36]); on level ground it keeps the 33-state filter.

The compiled kernels read the heights from the state where it has them, and give what they
give from the kinematics' table where the two are the same numbers; in the loop on 3 cm of
roughness (real MuJoCo) learned heights started 2 mm wrong converge to the plant's, where
held ones stay wrong, and the filter stays consistent.
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_description.stance import StanceKinematics
from tripod_description.stance_dynamics import NX, NX_HEIGHTS, propagate_kernel
from tripod_estimator import sigma_kernels, step_kernels
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import KINEMATIC, Estimator, Sx
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import ScenarioConfig, SensorSpec, load_scenario
from tripod_scenario.terrain import start_configuration

CONFIG = Path(__file__).resolve().parents[2] / "config"
ROBOT = RobotModel.load()
ROUGH = (0.03, -0.03, 0.0)  # front foot 3 cm up, back left 3 cm down (the roughness)


def _estimator(terrain=(0.0, 0.0, 0.0), **cfg) -> Estimator:
    q0 = start_configuration(ROBOT, ScenarioConfig(terrain_heights_m=terrain))
    return Estimator(ROBOT, replace(EstimatorConfig(), **cfg), q0=q0)


def _with_heights(x33: np.ndarray, heights) -> np.ndarray:
    """33-state rows with the foot heights appended (the 36-state layout)."""
    x33 = np.atleast_2d(x33)
    return np.ascontiguousarray(np.column_stack([x33, np.tile(heights, (len(x33), 1))]))


@pytest.mark.core
def test_auto_learns_the_heights_on_uneven_ground_and_holds_them_on_level_ground():
    """Flat ground: the 33 states (the filter before issue 28, bit for bit:
    tests/tripod_estimator/test_estimator_exactness.py); the start on 3 cm of roughness: 36,
    the heights where the start configuration's kinematics put the feet (sunk as the held ones),
    P0 their σ."""
    flat, rough = _estimator(), _estimator(ROUGH)
    assert (flat.nx, flat.learns_foot_heights, flat.x.shape) == (NX, False, (NX,))
    assert (rough.nx, rough.learns_foot_heights, rough.P.shape) == (
        NX_HEIGHTS, True, (NX_HEIGHTS, NX_HEIGHTS))
    np.testing.assert_allclose(rough.x[Sx.FOOT_HEIGHTS:], rough.kinematics.foot_heights,
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(rough.foot_centres[:, 2] - flat.foot_centres[:, 2], ROUGH,
                               rtol=0, atol=1e-9)  # (the leg IK's 1e-12 m)
    p0 = EstimatorConfig().p0_foot_height_m
    np.testing.assert_array_equal(np.diag(rough.P)[Sx.FOOT_HEIGHTS:], np.full(3, p0 ** 2))
    assert _estimator(ROUGH, foot_heights="held").nx == NX
    assert _estimator(foot_heights="learned").nx == NX_HEIGHTS
    # within the tolerance (1 mm) the ground counts as level
    assert _estimator((0.0005, 0.0, 0.0)).nx == NX
    with pytest.raises(ValueError, match="foot_heights"):
        EstimatorConfig(foot_heights="sometimes")


@pytest.mark.core
def test_the_kernels_read_the_heights_from_the_state_as_from_the_table():
    """With the state's heights equal to the table's the 36-state kernels compute the
    33-state ones' numbers, bit for bit (the same arithmetic on the same values): a kernel
    that read a wrong column (another leg's height, an acceleration) would not."""
    est = _estimator(ROUGH)
    kin, legs = est.kinematics, est._legs
    rng = np.random.default_rng(3)
    x33 = est.x[:NX] + rng.normal(0, 1, (13, NX)) * np.r_[[1e-3] * 15, [1e-2] * 9, [1.0] * 9]
    x33 = np.ascontiguousarray(x33)
    x36 = _with_heights(x33, kin.foot_heights)
    np.testing.assert_array_equal(step_kernels.encoder_h(x36, legs),
                                  step_kernels.encoder_h(x33, legs))
    vdot = rng.normal(0, 1, 9)
    out33, out36 = np.empty_like(x33), np.empty_like(x36)
    propagate_kernel(x33, vdot, 0.002, legs, out33)
    propagate_kernel(x36, vdot, 0.002, legs, out36)
    np.testing.assert_array_equal(out36[:, :NX], out33)
    np.testing.assert_array_equal(out36[:, NX:], x36[:, NX:])  # h⁺ = h
    q33, qd33 = est.model.generalized(x33[0])
    q36, qd36 = est.model.generalized(x36[0])
    np.testing.assert_array_equal(q36, q33)
    np.testing.assert_array_equal(qd36, qd33)


@pytest.mark.core
def test_a_learned_height_moves_its_leg_as_the_leg_ik_does():
    """A foot centre 1 mm higher in the state: its leg's angles are the leg IK's for the foot
    there (RobotModel.feet_ik, to its 1e-12 rad), the other legs' unchanged bit for bit."""
    est = _estimator(ROUGH)
    x = est.x
    x[Sx.FOOT_HEIGHTS] += 1e-3
    angles = step_kernels.encoder_h(np.ascontiguousarray(x[None]), est._legs)[0, :9]
    feet = est.kinematics.foot_centres(np.r_[x[:15], x[Sx.FOOT_HEIGHTS:]])[0]
    np.testing.assert_allclose(angles, ROBOT.feet_ik(x[:6], feet)[:9], rtol=0, atol=1e-12)
    before = step_kernels.encoder_h(np.ascontiguousarray(est.x[None]), est._legs)[0, :9]
    assert np.abs(angles[:3] - before[:3]).max() > 1e-3  # 1 mm over 0.17 m: ~6 mrad
    np.testing.assert_array_equal(angles[3:], before[3:])


@pytest.mark.core
def test_on_36_states_the_prediction_on_the_linear_rows_is_the_unscented_transform():
    """`predict_moments` takes the heights' rows as linear (h⁺ = h) and their covariance with
    the feet's rolling from the points: the textbook transform of every propagated point
    agrees to rounding (bound and reason as tests/tripod_estimator/test_step_kernels.py's
    33-state test)."""
    est = _estimator(ROUGH)
    rng = np.random.default_rng(5)
    q = est.q
    for _ in range(30):
        est.predict(np.zeros(12) + 0.1)
        est.update_encoders(np.r_[q[6:], np.zeros(12)] + rng.normal(0, 1e-3, 24))
        est.update_imu(np.r_[1.0, 0, 0, 0, rng.normal(0, 0.01, 3), 0, 0, 9.81])
    u = est.ukf
    x, P = u.x.copy(), u.P.copy()
    x[15:24] += [0.02, -0.01, 0.005, 0.3, -0.2, 0.1, 1.0, -0.5, 0.2]  # moving: rolling feet
    vdot = np.array([0.1, -0.2, 0.3, 1.0, -2.0, 0.5, 3.0, -1.0, 2.0])
    sig, ok = sigma_kernels.sigma_points(x, P, est._scale)
    assert ok and sig.shape == (2 * NX_HEIGHTS + 1, NX_HEIGHTS)
    args = (vdot, est._period_s, est._legs, u.Wm, u.Wc)
    x_ref, P_ref = step_kernels.predict_from(sig, *args, u.Q)
    x_new, P_new = step_kernels.predict_moments(sig, *args, P, u.Q)
    sd = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(x_new - x_ref) / sd) < 1e-10
    assert np.max(np.abs(P_new - P_ref) / np.outer(sd, sd)) < 1e-10
    # the heights correlate with the feet's rolling (the rates depend on them)
    assert np.abs(P_new[Sx.FOOT_HEIGHTS:, 9:15]).max() > 0


# --- in the loop (real MuJoCo) ------------------------------------------------------------
SECONDS = 2.0     # the square's first side, the paper's shock at 1.0-1.25 s
OFFSET_M = 2e-3   # the front foot's start height this much too high (4σ of P0's 0.5 mm)


def _offset_run(heights: str, *, mocap: bool, offset_m: float = OFFSET_M):
    """DHSMC + UKF on 3 cm of roughness (seed 1) with the estimator's front foot started
    ``offset_m`` too high: per period the estimated and the plant's foot centre heights, and
    the base x-y error."""
    scenario = replace(load_scenario(CONFIG / "scenario.yaml"), terrain_heights_m=ROUGH)
    spec = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    cfg = replace(EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"), foot_heights=heights)
    if not mocap:
        spec, cfg = spec.without_base_pose(), replace(cfg, use_base_pose=False)
    loop = ClosedLoop(scenario, controller="dhsmc", estimator="ukf", estimator_config=cfg,
                      sensors=spec, seed=1)
    est = loop.estimator
    if est.learns_foot_heights:
        x = est.x
        x[Sx.FOOT_HEIGHTS] += offset_m
        est.ukf.x = x
    else:  # the held heights are the kinematics' constants
        k = est.kinematics
        est.kinematics = StanceKinematics(ROBOT, k.foot_heights + [offset_m, 0, 0],
                                          k.ground_heights)
        est.model.kinematics, est._legs = est.kinematics, est.kinematics.legs
    t, h_est, h_true = [], [], []
    for _ in range(int(round(SECONDS / scenario.control_period_s))):
        loop.step()
        assert not loop.log.diverged, loop.log.diverged
        t.append(loop.log.t[-1])
        h_est.append(est.foot_centres[:, 2])
        h_true.append(loop.robot.feet_fk(loop.log.q[-1])[:, 2])
    a = loop.log.arrays()
    xy = np.linalg.norm(a["q_est"][:, :2] - a["q"][:, :2], axis=1)
    return np.array(t), np.array(h_est) - np.array(h_true), xy, est


def _relative(err):
    """Each foot's height error less the three's mean (what the sensors can tell)."""
    return err - err.mean(axis=1, keepdims=True)


def test_learned_heights_started_2_mm_off_converge_where_held_ones_stay_off():
    """Without motion capture the encoders tell the feet relative to the base, the IMU the
    base's tilt: the heights relative to one another. Learned, the front foot's 1.33 mm
    relative error (2 mm, less the mean 0.67) is 0.14 mm at 0.5 s; after 0.5 s the three
    stay within 0.46 / 0.71 / 0.54 mm (the IMU's 0.01 rad samples averaged, the shock;
    measured, seed 1); their common height is unobservable and keeps the 0.67 mm the start
    gave it (0.64-0.66 mm after 0.5 s). Held, the 1.33 mm stays, the base is tilted by it
    (tilt RMSE 3.2 mrad, learned 0.7) and its x-y estimate is 3.0x worse (0.437 mm RMSE,
    learned 0.145). Bounds: 1.0 mm relative (a filter that does not learn stays at 1.33),
    the common offset within 0.2 mm of the start's (nothing observed it), the base 1.5x
    better than held."""
    t, err, xy, est = _offset_run("learned", mocap=False)
    late = t >= 0.5
    rel = _relative(err)
    assert np.abs(rel[0, 0] - 2 * OFFSET_M / 3) < 0.2e-3  # (it starts off, as set)
    assert np.abs(rel[late]).max() < 1.0e-3, np.abs(rel[late]).max(axis=0)
    assert np.abs(err[late].mean(axis=1) - OFFSET_M / 3).max() < 0.2e-3
    assert est.status.reinitializations == 0
    t, err_held, xy_held, _ = _offset_run("held", mocap=False)
    assert np.abs(_relative(err_held)[late, 0]).min() > 1.2e-3  # held: never learned
    rms = lambda e: float(np.sqrt(np.mean(e[late] ** 2)))  # noqa: E731
    assert 1.5 * rms(xy) < rms(xy_held), (rms(xy), rms(xy_held))


def test_with_motion_capture_the_learned_heights_converge_absolutely():
    """Motion capture measures the base's height: the feet's common height is observable
    too, and every learned height converges to the plant's foot centre (sunk into its soft
    contact). Measured (seed 1) after 0.5 s: each within 0.19 / 0.54 / 0.45 mm, their mean
    within 0.24 mm (without motion capture it keeps the start's 0.67 mm). Bounds: 0.8 mm
    each (a filter that kept the start's 2 mm fails), 0.4 mm the mean (one that could not
    see the common height keeps 0.67)."""
    t, err, _, _ = _offset_run("learned", mocap=True)
    late = t >= 0.5
    assert np.abs(err[late]).max() < 0.8e-3, np.abs(err[late]).max(axis=0)
    mean = np.abs(err[late].mean(axis=1)).max()
    assert mean < 0.4e-3, mean


def test_on_rough_ground_the_36_state_filter_is_consistent():
    """Time-averaged NEES over the 27 states with a true value (the 24 kinematic ones and the
    three heights, the plant's foot centres) within [n/2, 2n], the band of
    tests/tripod_estimator/test_estimator_closed_loop.py and its reason; measured 29.8 (seed 1,
    5 s, without motion capture; the 33-state filter on flat ground 34.3 over its 24)."""
    scenario = replace(load_scenario(CONFIG / "scenario.yaml"), terrain_heights_m=ROUGH)
    spec = SensorSpec.from_yaml(CONFIG / "noise.yaml").without_base_pose()
    cfg = replace(EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"), use_base_pose=False)
    loop = ClosedLoop(scenario, controller="dhsmc", estimator="ukf", estimator_config=cfg,
                      sensors=spec, seed=1)
    est = loop.estimator
    assert est.learns_foot_heights  # (auto, on this ground)
    idx = np.r_[np.arange(KINEMATIC.start, KINEMATIC.stop), np.arange(NX, NX_HEIGHTS)]
    nees = []
    for _ in range(int(round(scenario.duration_s / scenario.control_period_s))):
        loop.step()
        assert not loop.log.diverged, loop.log.diverged
        q, qd = loop.log.q[-1], loop.log.qd[-1]
        c, v = est.kinematics.stance_of(q, qd)
        e = est.x[idx] - np.concatenate([c[0], v[0], ROBOT.feet_fk(q)[:, 2]])
        if loop.log.t[-1] >= 0.5:
            nees.append(e @ np.linalg.solve(est.P[np.ix_(idx, idx)], e))
    n = len(idx)
    assert n / 2 <= np.mean(nees) <= 2 * n, np.mean(nees)


@pytest.mark.core
def test_a_restart_from_the_sensors_keeps_the_learned_heights_and_a_retune_their_noise():
    """Re-initialized from the encoders, the feet stay where the estimate had them, their
    heights too (the landmarks: nothing else says where the robot stands), and the base
    pose is the one the encoders' legs give on them: at the start configuration's encoder
    reading, the start's base (the rigid fit, exact for consistent points: 1e-9). A live
    retune of the noise gives the 36-state Q its new heights' entries."""
    est = _estimator(ROUGH)
    x0 = est.x
    heights = x0[Sx.FOOT_HEIGHTS:] + [1e-4, -2e-4, 0.0]  # learned a little off the start
    x = x0.copy()
    x[Sx.FOOT_HEIGHTS:] = heights
    est.ukf.x = x
    q0 = est.q
    z = np.r_[q0[6:], np.zeros(12)]
    est.reinitialize_from(z, "test")
    np.testing.assert_array_equal(est.x[Sx.FOOT_HEIGHTS:], heights)
    np.testing.assert_allclose(est.x[:6], x[:6], rtol=0, atol=1e-9)
    assert est.status.reinitializations_by_cause["requested"] == 1
    est.retune_noise(replace(est.config, q_foot_height_m=5e-6))
    assert est.ukf.Q.shape == (NX_HEIGHTS, NX_HEIGHTS)
    np.testing.assert_array_equal(np.diag(est.ukf.Q)[Sx.FOOT_HEIGHTS:], np.full(3, 5e-6 ** 2))
