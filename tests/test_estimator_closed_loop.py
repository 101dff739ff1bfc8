"""Issue 4, Done when: the UKF in the loop of the DHSMC on the plant, the paper's scenario
(square, arm motion, shock and constant load), the seeded noise of config/noise.yaml.

One 20 s run (module fixture) serves most asserts; the controller acts on the estimate, as in
the paper's Fig. 2. A 50σ encoder outlier is injected at t = 5 s of that run.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tripod_controller.controller import make_controller
from tripod_controller.scenario import load_scenario
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import ENCODER_IDX, NX, Estimator
from tripod_estimator.rotations import rpy_from_quat
from tripod_sim.disturbance import DisturbanceConfig, DisturbanceSchedule
from tripod_sim.plant import Plant
from tripod_sim.sensors import NoiseConfig, SensorSuite

ROOT = Path(__file__).resolve().parents[1]
RUN_S = 20.0
OUTLIER_T_S = 5.0
OUTLIER_SIGMA = 50.0
SETTLE_S = 0.5  # statistics skip the first 0.5 s (initial covariance)


@dataclass
class Run:
    t: np.ndarray          # [N]
    err: np.ndarray        # [N x 36] estimate − truth
    raw_enc: np.ndarray    # [N x 24] encoder measurement − truth
    raw_pose: np.ndarray   # [M x 6] base pose measurement − truth (position, rpy)
    nees: np.ndarray       # [N]
    outlier: dict
    status: object


def closed_loop(duration_s, *, seed=1, base_offset=None, outlier_at_s=None) -> Run:
    sc = load_scenario(ROOT / "config" / "scenario.yaml")
    plant_robot = RobotModel.load(mass_scale=sc.plant_mass_scale)
    nominal = RobotModel.load(mass_scale=sc.nominal_mass_scale)
    plant = Plant(plant_robot, control_period_s=sc.control_period_s)
    ctrl = make_controller("dhsmc", nominal, sc)
    dist = DisturbanceSchedule(DisturbanceConfig.from_scenario(sc))
    noise = NoiseConfig.from_yaml(ROOT / "config" / "noise.yaml")
    sensors = SensorSuite(plant_robot, noise, np.random.default_rng(seed))
    q0 = plant.q
    if base_offset is not None:
        q0[:6] += base_offset
    est = Estimator(nominal, EstimatorConfig.from_yaml(ROOT / "config" / "estimator.yaml"),
                    q0=q0, qd0=plant.qd)
    ts, errs, raws, poses, nees = [], [], [], [], []
    outlier = {}
    m = sensors.sample(plant)
    with est:
        est.update_encoders(m.encoders)
        for _ in range(int(round(duration_s / sc.control_period_s))):
            t = plant.t_s
            out = ctrl.compute(t, est.q, est.qd)
            bad = plant.step(out.tau, dist.at(t))
            if bad:
                raise RuntimeError(f"plant diverged at {t:.3f} s: {bad}")
            m = sensors.sample(plant)
            truth = np.concatenate([plant.q, plant.qd])
            est.predict(plant.applied_torque())
            z = m.encoders
            if outlier_at_s is not None and not outlier and plant.t_s >= outlier_at_s:
                z = z.copy()
                z[1] += OUTLIER_SIGMA * noise.encoders.position_std_rad
                x_prior = est.x
                outlier = {"info": est.update_encoders(z), "jump": est.x - x_prior,
                           "gated_total": est.status.gated["encoders"]}
            else:
                est.update_encoders(z)
            if m.imu is not None:
                est.update_imu(m.imu)
            if m.base_pose is not None:
                est.update_base_pose(m.base_pose)
                poses.append(np.concatenate([m.base_pose[:3], rpy_from_quat(m.base_pose[3:])])
                             - truth[:6])
            e = est.x - truth
            ts.append(plant.t_s)
            errs.append(e)
            raws.append(z - truth[ENCODER_IDX])
            nees.append(e @ np.linalg.solve(est.P, e))
    return Run(np.array(ts), np.array(errs), np.array(raws), np.array(poses), np.array(nees),
               outlier, est.status)


def rms(a, axis=None):
    return np.sqrt(np.mean(np.square(a), axis=axis))


@pytest.fixture(scope="module")
def run() -> Run:
    return closed_loop(RUN_S, outlier_at_s=OUTLIER_T_S)


def _steady(run):
    return run.t >= SETTLE_S


def test_20_s_run_finishes_and_stays_finite(run):
    # the fixture raised nothing (no exception, the plant did not diverge) over 20 s
    assert run.t[-1] == pytest.approx(RUN_S, abs=1e-6)
    assert np.isfinite(run.err).all() and np.isfinite(run.nees).all()
    assert run.status.covariance_resets == 0


def test_joint_position_rmse_below_half_the_raw_encoder_noise(run):
    s = _steady(run)
    ratio = rms(run.err[s, 6:18]) / rms(run.raw_enc[s, :12])
    print(f"joint position RMSE / raw = {ratio:.3f}")
    assert ratio < 0.5


def test_joint_velocity_rmse_below_0_3_of_the_raw(run):
    s = _steady(run)
    ratio = rms(run.err[s, 24:36]) / rms(run.raw_enc[s, 12:])
    print(f"joint velocity RMSE / raw = {ratio:.3f}")
    assert ratio < 0.3


def test_base_pose_no_worse_than_its_sensor(run):
    s = _steady(run)
    pos, ang = rms(run.err[s, 0:3]), rms(run.err[s, 3:6])
    raw_pos, raw_ang = rms(run.raw_pose[:, :3]), rms(run.raw_pose[:, 3:])
    print(f"base position RMSE {pos:.2e} m (raw {raw_pos:.2e}), "
          f"orientation {ang:.2e} rad (raw {raw_ang:.2e})")
    assert pos < raw_pos and ang < raw_ang


def test_time_averaged_nees_in_band_around_the_state_dimension(run):
    # Band [n/2, 2n] = [18, 72] for n = 36: the filter's covariance is within a factor of
    # two of its actual errors on average (the disturbance onset and the plant's noslip
    # contacts are not in Q's Gaussian model, so a chi-square interval would be too tight).
    mean = run.nees[_steady(run)].mean()
    print(f"time-averaged NEES = {mean:.1f} (n = {NX})")
    assert NX / 2 <= mean <= 2 * NX


def test_outlier_is_rejected_counted_and_the_estimate_does_not_jump(run):
    info = run.outlier["info"]
    assert info.gated and not info.accepted
    assert info.d2 > 10 * info.gate_d2  # (50σ)² ≈ 2500 against a gate of ~72
    # the update left the prediction untouched: no jump at all
    np.testing.assert_array_equal(run.outlier["jump"], 0.0)
    k = np.searchsorted(run.t, OUTLIER_T_S)
    # and the error after it stays at the steady level (a jump would be ~0.05 rad)
    assert np.abs(run.err[k:k + 50, 6:18]).max() < 5e-3


def test_wrong_initial_base_estimate_converges_within_half_a_second(run):
    offset = np.array([0.01, 0.0, 0.0, 0.0, 0.0, np.deg2rad(2.0)])  # 1 cm and 2 degrees
    bad = closed_loop(0.95, base_offset=offset)  # ends before the shock at 1.0 s
    # steady band: the 99.9th percentile of the base error of the well-initialized run
    # (t >= 0.5 s; its yaw error alone is ~1.3e-3 rad at times, so a lower percentile would
    # compare the maximum of 225 samples against a level that the steady run also exceeds)
    steady = _steady(run)
    band_pos = np.percentile(np.linalg.norm(run.err[steady, 0:3], axis=1), 99.9)
    band_ang = np.percentile(np.linalg.norm(run.err[steady, 3:6], axis=1), 99.9)
    late = bad.t >= 0.5
    pos = np.linalg.norm(bad.err[late, 0:3], axis=1).max()
    ang = np.linalg.norm(bad.err[late, 3:6], axis=1).max()
    print(f"after 0.5 s: base position error {pos:.2e} m (band {band_pos:.2e}), "
          f"orientation {ang:.2e} rad (band {band_ang:.2e})")
    assert np.linalg.norm(bad.err[0, [0, 5]]) > 0.5 * 0.01  # it did start wrong
    assert pos < band_pos and ang < band_ang
