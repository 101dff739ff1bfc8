"""The stance UKF in the loop of the DHSMC on the plant (issues 4, 10, 14): the paper's
scenario (square, arm motion, shock and constant load), the seeded noise of config/noise.yaml,
the controller acting on the estimate as in the paper's Fig. 2 — `ClosedLoop`, the loop the
nodes run.

Two paper-scenario runs serve most asserts (module fixtures): with the motion-capture base
pose sensor, and with the robot's own sensors only (encoders and IMU, issue 14).
"""
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from tripod_description.stance_dynamics import NX
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import KINEMATIC
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import SensorSpec, load_scenario

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
SETTLE_S = 0.5  # statistics skip the first 0.5 s (the initial covariance)
SEED = 1
N_KIN = KINEMATIC.stop - KINEMATIC.start  # 24 states with a true value (the 9 accelerations
#                                           are the unmodelled disturbance: no truth)


@dataclass
class Run:
    t: np.ndarray          # [N]
    x_err: np.ndarray      # [N x 24] stance estimate − truth (c, v)
    nees: np.ndarray       # [N] over the 24 kinematic states
    q_err: np.ndarray      # [N x 12] joint estimate − truth
    qd_err: np.ndarray
    q_raw: np.ndarray      # [N x 12] encoder − truth
    qd_raw: np.ndarray
    base_xy_est: np.ndarray   # [N] ‖estimated − true base x, y‖ (m)
    base_xy_track: np.ndarray  # [N] ‖true − desired base x, y‖ (m)
    feet_est: np.ndarray   # [N x 3 x 3] estimated foot centres
    feet_true: np.ndarray
    feet_ref: np.ndarray   # the reference's (planned rolling)
    loop: ClosedLoop


def closed_loop(*, mocap: bool = True, duration_s: float | None = None, laps: int = 1,
                seed: int = SEED, base_offset=None, sensors: SensorSpec | None = None,
                config: EstimatorConfig | None = None, on_step=None) -> Run:
    scenario = replace(load_scenario(CONFIG / "scenario.yaml"), laps=laps)
    spec = sensors or SensorSpec.from_yaml(CONFIG / "noise.yaml")
    cfg = config or EstimatorConfig.from_yaml(CONFIG / "estimator.yaml")
    if not mocap:
        spec, cfg = spec.without_base_pose(), replace(cfg, use_base_pose=False)
    loop = ClosedLoop(scenario, controller="dhsmc", estimator="ukf", estimator_config=cfg,
                      sensors=spec, seed=seed)
    est, kin, robot = loop.estimator, loop.estimator.kinematics, loop.robot
    if base_offset is not None:
        q0 = robot.stance_q()
        q0[:6] += base_offset
        est.initialize(q0, np.zeros(18))
    rows = {k: [] for k in ("t", "x_err", "nees", "feet_true", "feet_ref", "feet_est")}
    n = int(round((duration_s or scenario.duration_s) / scenario.control_period_s))
    for k in range(n):
        if on_step is not None:
            on_step(loop)
        rec = loop.step()
        assert not loop.log.diverged, loop.log.diverged
        p = loop.sim.plant  # (the estimate of this period was made at rec.t_s, before the step)
        q_true, qd_true = loop.log.q[-1], loop.log.qd[-1]
        c, v = kin.stance_of(q_true, qd_true)
        e = est.x[KINEMATIC] - np.concatenate([c[0], v[0]])
        rows["t"].append(rec.t_s)
        rows["x_err"].append(e)
        rows["nees"].append(e @ np.linalg.solve(est.P[KINEMATIC, KINEMATIC], e))
        rows["feet_true"].append(robot.feet_fk(q_true))
        rows["feet_ref"].append(robot.feet_fk(loop.log.q_ref[-1]))
        rows["feet_est"].append(est.foot_centres)
        del p
    a = loop.log.arrays()
    q, qd, z = a["q"][:, 6:18], a["qd"][:, 6:18], a["z_enc"]
    return Run(t=np.array(rows["t"]), x_err=np.array(rows["x_err"]), nees=np.array(rows["nees"]),
               q_err=a["q_est"][:, 6:18] - q, qd_err=a["qd_est"][:, 6:18] - qd,
               q_raw=z[:, :12] - q, qd_raw=z[:, 12:] - qd,
               base_xy_est=np.linalg.norm(a["q_est"][:, :2] - a["q"][:, :2], axis=1),
               base_xy_track=np.linalg.norm(a["q"][:, :2] - a["q_ref"][:, :2], axis=1),
               feet_est=np.array(rows["feet_est"]), feet_true=np.array(rows["feet_true"]),
               feet_ref=np.array(rows["feet_ref"]), loop=loop)


def rms(a, axis=None):
    return np.sqrt(np.mean(np.square(a), axis=axis))


def unplanned_motion(feet, feet_ref):
    """[N, 3] horizontal motion of each foot beyond its planned rolling, as the analysis'
    foot slip (m)."""
    d = (feet - feet[0]) - (feet_ref - feet_ref[0])
    return np.linalg.norm(d[:, :, :2], axis=2)


@pytest.fixture(scope="module")
def mocap_run() -> Run:
    return closed_loop(mocap=True)


@pytest.fixture(scope="module")
def own_sensors_run() -> Run:
    return closed_loop(mocap=False)


def _steady(run):
    return run.t >= SETTLE_S


@pytest.mark.parametrize("which", ["mocap_run", "own_sensors_run"])
def test_joint_estimates_cut_the_encoder_noise(which, request):
    # Issue 10's targets on the paper scenario, shock and load included: q RMSE below half
    # the raw encoders', q̇ below 0.3 of theirs. Measured with seeds 1-5 (seed 1 is this
    # test's), with and without motion capture: q 0.31-0.32, q̇ 0.22-0.23; the README's
    # make demo runs (seed 0, the nodes): q 0.31-0.34, q̇ 0.22-0.23. The targets are the
    # issue's, not fits: the q̇ margin (0.07 over ten seeded runs) is several times the
    # spread between seeds (0.01).
    run = request.getfixturevalue(which)
    s = _steady(run)
    q_ratio = rms(run.q_err[s]) / rms(run.q_raw[s])
    qd_ratio = rms(run.qd_err[s]) / rms(run.qd_raw[s])
    print(f"{which}: joint q RMSE / raw = {q_ratio:.3f}, q̇ = {qd_ratio:.3f}")
    assert q_ratio < 0.5
    assert qd_ratio < 0.3


@pytest.mark.parametrize("which", ["mocap_run", "own_sensors_run"])
def test_time_averaged_nees_in_band_around_the_state_dimension(which, request):
    # Band [n/2, 2n] = [12, 48] for the n = 24 states with a true value: the covariance is
    # within a factor of two of the actual errors on average (the shock and the plant's soft
    # contacts are not in Q's Gaussian model, so a chi-square interval would be too tight).
    run = request.getfixturevalue(which)
    mean = run.nees[_steady(run)].mean()
    print(f"{which}: time-averaged NEES = {mean:.1f} (n = {N_KIN})")
    assert N_KIN / 2 <= mean <= 2 * N_KIN


# Issue 14's targets were 2 mm RMSE and no 1 mm step in the shock (the old 36-state filter:
# 89 mm); measured on encoders + IMU, whole scenario: RMSE 0.117 mm with this test's seed 1,
# 0.307 and 0.351 mm with seeds 0 and 2 (seed 1 is a lucky draw); the largest change of the
# error during the shock 0.106 mm (seed 1), 0.088 and 0.097 mm (seeds 0, 2). Bounds (issue
# 26): 2x the largest over the three seeds, so a legitimate change that moves seed 1 within
# the seeds' spread passes, a filter that lost the feet as landmarks does not.
OWN_SENSORS_BASE_RMSE_M = 0.7e-3
OWN_SENSORS_SHOCK_STEP_M = 0.22e-3


def test_without_motion_capture_the_base_estimate_stays_within_0_7_mm(own_sensors_run):
    run = own_sensors_run
    sc = run.loop.scenario
    print(f"base x-y estimate error: RMSE {rms(run.base_xy_est) * 1e3:.3f} mm, "
          f"max {run.base_xy_est.max() * 1e3:.3f} mm")
    assert rms(run.base_xy_est) < OWN_SENSORS_BASE_RMSE_M
    shock = (run.t >= sc.shock_start_s) & (run.t <= sc.shock_end_s)
    k0 = np.searchsorted(run.t, sc.shock_start_s)
    step = np.abs(run.base_xy_est[shock] - run.base_xy_est[k0]).max()
    print(f"largest change of the error during the shock: {step * 1e3:.3f} mm")
    assert step < OWN_SENSORS_SHOCK_STEP_M


def test_estimated_feet_move_no_more_than_three_times_the_true_slip(own_sensors_run):
    # The feet are landmarks: their estimates follow the plant's slip (~1 mm), not a shock
    # pretending that the whole robot slid (issue 14: the old filter's 10 cm).
    run = own_sensors_run
    true_slip = unplanned_motion(run.feet_true, run.feet_ref).max()
    est_slip = unplanned_motion(run.feet_est, run.feet_ref).max()
    print(f"foot motion beyond the planned rolling: estimated {est_slip * 1e3:.3f} mm, true "
          f"{true_slip * 1e3:.3f} mm")
    assert est_slip <= 3 * true_slip


def test_own_sensors_track_the_base_within_a_quarter_of_the_motion_capture_run(
        mocap_run, own_sensors_run):
    # Issue 14: DHSMC + UKF base tracking within 1.25x of the motion-capture run.
    own, mocap = rms(own_sensors_run.base_xy_track), rms(mocap_run.base_xy_track)
    print(f"base tracking RMSE: own sensors {own * 1e3:.3f} mm, motion capture "
          f"{mocap * 1e3:.3f} mm")
    assert own <= 1.25 * mocap


def test_motion_capture_estimate_beats_its_sensor(mocap_run):
    # The base pose sensor has 1 mm noise (config/noise.yaml): the fused estimate is better.
    s = _steady(mocap_run)
    pos = rms(mocap_run.x_err[s, 0:3])
    print(f"base position RMSE {pos * 1e3:.3f} mm against the 1 mm sensor")
    assert pos < 1e-3


@pytest.mark.slow
def test_a_60_s_run_on_its_own_sensors_does_not_drift():
    # Issue 14: the square repeated (12 laps, 62.3 s), encoders and IMU only: the base
    # estimate stays within the 2 mm of the paper-length run, at the end as well (a drift of
    # the unobservable global position would grow like the square root of time).
    run = closed_loop(mocap=False, laps=12)
    late = run.t >= run.t[-1] - 5.0
    print(f"60 s: base x-y estimate RMSE {rms(run.base_xy_est) * 1e3:.3f} mm, last 5 s "
          f"{rms(run.base_xy_est[late]) * 1e3:.3f} mm, max {run.base_xy_est.max() * 1e3:.3f}")
    assert run.t[-1] > 60.0
    assert rms(run.base_xy_est) < 2e-3
    assert rms(run.base_xy_est[late]) < 2e-3


def test_outlier_of_50_sigma_is_rejected_counted_and_does_not_move_the_estimate():
    seen = {}

    def inject(loop):
        if "info" in seen or loop.t_s < 0.8:
            return
        est, sample = loop.estimator, loop.sim.sample

        def corrupted():
            m = sample()
            z = m.encoders.copy()
            z[1] += 50 * loop.sensors.encoders.position_std_rad
            loop.sim.sample = sample
            return replace(m, encoders=z)

        update = est.update_encoders

        def watched(z):
            before = est.x
            seen["info"], seen["jump"] = update(z), est.x - before
            est.update_encoders = update
            return seen["info"]

        loop.sim.sample, est.update_encoders = corrupted, watched

    run = closed_loop(mocap=True, duration_s=1.0, on_step=inject)
    info = seen["info"]
    assert info.gated and not info.accepted
    assert info.d2 > 10 * info.gate_d2  # (50σ)² ≈ 2500 against a gate of ~63
    np.testing.assert_array_equal(seen["jump"], 0.0)  # the prediction was left untouched
    assert run.loop.estimator.status.gated["encoders"] >= 1


def test_wrong_initial_base_estimate_converges_within_half_a_second(mocap_run):
    offset = np.array([0.01, 0.0, 0.0, 0.0, 0.0, np.deg2rad(2.0)])  # 1 cm and 2 degrees
    bad = closed_loop(mocap=True, duration_s=0.95, base_offset=offset)  # before the shock
    # steady band: the 99.9th percentile of the base error of the well-initialized run
    steady = _steady(mocap_run)
    band_pos = np.percentile(np.linalg.norm(mocap_run.x_err[steady, 0:3], axis=1), 99.9)
    band_ang = np.percentile(np.linalg.norm(mocap_run.x_err[steady, 3:6], axis=1), 99.9)
    late = bad.t >= 0.5
    pos = np.linalg.norm(bad.x_err[late, 0:3], axis=1).max()
    ang = np.linalg.norm(bad.x_err[late, 3:6], axis=1).max()
    print(f"after 0.5 s: base position error {pos:.2e} m (band {band_pos:.2e}), "
          f"orientation {ang:.2e} rad (band {band_ang:.2e})")
    assert np.linalg.norm(bad.x_err[0, [0, 5]]) > 0.5 * 0.01  # it did start wrong
    assert pos < band_pos and ang < band_ang


def test_state_dimension_is_the_stance_state():
    assert NX == 33 and N_KIN == 24
