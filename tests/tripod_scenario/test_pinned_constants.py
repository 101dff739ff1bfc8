"""The constants the paper's numbers rest on, pinned (issue 26, item 4).

The disturbance schedule at its edges, the shipped gains and limits (config/*.yaml, the laws'
defaults, the MJCF's motors), the UKF's process noise and the sensors' noise as shipped, and
golden seeded sensor samples (tests/data/sensor_samples.npz, written once by
tools/make_golden.py), so that a changed constant, a stretched window or a flipped noise sign
fails here by name, whatever the closed-loop tests tolerate. A deliberate change of one of
them changes this file with it, in the same commit.
"""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tripod_controller.laws import (
    DISTURBANCE_BOUND,
    LAMBDA,
    LAYER_SLOPE,
    SWITCHING_GAIN,
    DhsmcConfig,
    IdConfig,
    IsmcConfig,
    load_law_params,
)
from tripod_description import ACTUATED, COORDINATES, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_scenario import DisturbanceSchedule, SensorSpec, load_scenario
from tripod_sim.simulation import SimConfig, Simulation

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
GOLDEN_SENSORS = ROOT / "tests" / "data" / "sensor_samples.npz"
EPS_S = 1e-9  # "just inside / outside" an edge: far below a 2 ms period, far above rounding
HIP_YAW_1 = COORDINATES.index("leg1_hip_yaw")


# --- the disturbance (paper section 3; README "the paper scenario") -------------------------
@pytest.fixture(scope="module")
def scenario():
    return load_scenario(CONFIG / "scenario.yaml")


def test_the_shipped_disturbance_is_the_papers(scenario):
    assert scenario.disturbance_joint == "leg1_hip_yaw"
    assert (scenario.shock_start_s, scenario.shock_end_s, scenario.shock_torque_nm) == \
        (1.0, 1.25, 3.0)
    assert (scenario.load_start_s, scenario.load_torque_nm) == (1.5, 1.5)
    assert scenario.duration_s == pytest.approx(7.3, abs=1e-12)


@pytest.mark.parametrize("t_s, torque_nm", [
    (0.0, 0.0), (1.0 - EPS_S, 0.0),            # before the shock
    (1.0, 3.0), (1.0 + EPS_S, 3.0),            # the shock starts at 1.0 s (closed)
    (1.25 - EPS_S, 3.0), (1.25, 0.0),          # and ends at 1.25 s (open)
    (1.25 + EPS_S, 0.0), (1.5 - EPS_S, 0.0),   # quiet between
    (1.5, 1.5), (1.5 + EPS_S, 1.5),            # the load from 1.5 s (closed)...
    (7.3, 1.5), (100.0, 1.5)])                 # ...to the end and beyond
def test_the_disturbance_at_the_edges_of_its_windows(scenario, t_s, torque_nm):
    d = DisturbanceSchedule(scenario).at(t_s)
    assert d[HIP_YAW_1] == torque_nm
    others = np.delete(d, HIP_YAW_1)
    np.testing.assert_array_equal(others, 0.0)  # leg 1's hip yaw only


def test_the_windows_add_where_they_overlap_on_the_configured_joint(scenario):
    """A load starting inside the shock adds to it (3 + 1.5 N m), on whichever joint the
    scenario names; the sums of binary fractions here are exact."""
    knee = dataclasses.replace(scenario, load_start_s=1.125, disturbance_joint="leg2_knee")
    schedule = DisturbanceSchedule(knee)
    index = COORDINATES.index("leg2_knee")
    assert schedule.index == index
    for t_s, torque_nm in ((1.0, 3.0), (1.125, 4.5), (1.25 - EPS_S, 4.5), (1.25, 1.5)):
        d = schedule.at(t_s)
        assert schedule.torque(t_s) == torque_nm and d[index] == torque_nm
        np.testing.assert_array_equal(np.delete(d, index), 0.0)
    # torques given as integers (the scenario accepts them) still sum to a float: the shock
    # adds to the 0.0 it starts from, not replaces it
    whole = DisturbanceSchedule(dataclasses.replace(knee, shock_torque_nm=3, load_torque_nm=1))
    assert type(whole.torque(1.0)) is float and whole.torque(1.0) == 3.0
    assert type(whole.torque(1.125)) is float and whole.torque(1.125) == 4.0


def test_a_disabled_schedule_is_zero_and_a_bad_joint_is_named(scenario):
    off = DisturbanceSchedule(scenario, enabled=False)
    assert off.enabled is False
    for t_s in (0.0, 1.0, 1.5, 7.3):
        assert off.torque(t_s) == 0.0
        np.testing.assert_array_equal(off.at(t_s), np.zeros(len(COORDINATES)))
    with pytest.raises(ValueError) as e:
        DisturbanceSchedule(dataclasses.replace(scenario, disturbance_joint="leg4_knee"))
    assert str(e.value) == f"disturbance_joint must be one of {COORDINATES}, got 'leg4_knee'"


def test_the_plant_gets_the_shock_for_125_periods_and_the_load_from_period_750(scenario):
    """What the simulator applies, period by period (its stamps are whole periods: k × 2 ms):
    the shock on periods 500-624, nothing on 625-749, the load from 750."""
    sim = Simulation(SimConfig(seed=0, lock_step=True), SensorSpec(), scenario)
    applied = []
    for k in range(800):
        sim.k = k  # the time is the period count (no stepping needed to read the schedule)
        applied.append(sim.disturbance_now()[HIP_YAW_1])
    applied = np.array(applied)
    np.testing.assert_array_equal(applied[:500], 0.0)
    np.testing.assert_array_equal(applied[500:625], 3.0)
    np.testing.assert_array_equal(applied[625:750], 0.0)
    np.testing.assert_array_equal(applied[750:], 1.5)


# --- the shipped gains (config/*.yaml; README's table of the laws) --------------------------
# ε per coordinate (eq. 8: the largest disturbance acceleration of an ID run under the 3 N m
# shock, rounded up), [base x y z roll pitch yaw, leg 1, leg 2, leg 3 (hip yaw, pitch, knee),
# arm 1-3]
EPSILON = (2.0, 5.0, 0.5, 40.0, 20.0, 120.0, 250.0, 30.0, 30.0, 150.0, 40.0, 40.0, 150.0,
           60.0, 30.0, 40.0, 20.0, 10.0)
K1 = tuple(1.5 * e for e in EPSILON)  # = K of ISMC: 1.5 ε
# config/dhsmc.yaml writes a = b = 100 / K1 to six significant digits
SIX_DIGITS = 5e-6


def test_the_laws_defaults_are_the_design():
    assert LAMBDA == 25.0 and LAYER_SLOPE == 100.0
    assert DISTURBANCE_BOUND == EPSILON
    assert SWITCHING_GAIN == K1


def test_the_shipped_dhsmc_gains():
    cfg = load_law_params(CONFIG / "dhsmc.yaml", controller="dhsmc")
    assert isinstance(cfg, DhsmcConfig)
    np.testing.assert_array_equal(cfg.lambda_, 25.0)
    np.testing.assert_array_equal(cfg.k1, K1)
    np.testing.assert_allclose(cfg.a, LAYER_SLOPE / np.array(K1), rtol=SIX_DIGITS)
    np.testing.assert_allclose(cfg.b, LAYER_SLOPE / np.array(K1), rtol=SIX_DIGITS)
    np.testing.assert_array_equal(cfg.k2, 100.0)
    assert cfg.q == 1
    # the boundary layer's slope: d(−K1 tanh(a s))/ds at 0 = −K1 a = −100 1/s
    np.testing.assert_allclose(np.asarray(cfg.k1) * cfg.a, LAYER_SLOPE, rtol=SIX_DIGITS)
    # the file is the defaults (to the file's digits)
    default = DhsmcConfig()
    for name in ("lambda_", "k1", "a", "b", "k2"):
        np.testing.assert_allclose(getattr(cfg, name), getattr(default, name), rtol=SIX_DIGITS)


def test_the_shipped_ismc_gains():
    cfg = load_law_params(CONFIG / "ismc.yaml", controller="ismc")
    assert isinstance(cfg, IsmcConfig)
    np.testing.assert_array_equal(cfg.lambda_, 25.0)
    np.testing.assert_array_equal(cfg.ki, 25.0 ** 2 / 4)  # 156.25
    np.testing.assert_array_equal(cfg.k, K1)
    np.testing.assert_allclose(cfg.phi, np.array(K1) / LAYER_SLOPE, rtol=1e-12)  # φ = K/100
    default = IsmcConfig()
    for name in ("lambda_", "ki", "k", "phi"):
        np.testing.assert_allclose(getattr(cfg, name), getattr(default, name), rtol=1e-12)


def test_the_shipped_id_gains():
    cfg = load_law_params(CONFIG / "id.yaml", controller="id")
    assert isinstance(cfg, IdConfig)
    np.testing.assert_array_equal(cfg.kp, 625.0)  # Λ²: critically damped at Λ
    np.testing.assert_array_equal(cfg.kd, 50.0)   # 2Λ
    np.testing.assert_array_equal(cfg.kp, IdConfig().kp)
    np.testing.assert_array_equal(cfg.kd, IdConfig().kd)


def test_the_motor_torque_limits_of_the_mjcf():
    """README's table: hip yaw 6, hip pitch 15, knee 10 N m per leg; arm 5, 5, 3 N m."""
    limits = RobotModel.load().torque_limits
    np.testing.assert_array_equal(limits, [6, 15, 10] * 3 + [5, 5, 3])


# --- the filter's process noise and the sensors (config/estimator.yaml, config/noise.yaml) --
Q_STD = np.r_[[2e-6] * 3, [2e-5] * 3, [2e-5] * 3, [2e-6] * 6,   # c: base, attitude, arm, feet
              [1e-3] * 3, [1e-2] * 3, [2e-2] * 3,                # v
              [0.015] * 3, [0.15] * 3, [0.15] * 3]               # a: unmodelled acceleration


def test_the_ukf_runs_on_the_shipped_process_noise():
    cfg = EstimatorConfig.from_yaml(CONFIG / "estimator.yaml")
    np.testing.assert_array_equal(cfg.Q(), np.diag(Q_STD ** 2))
    np.testing.assert_array_equal(EstimatorConfig().Q(), cfg.Q())  # the defaults are the file
    est = Estimator(RobotModel.load(), cfg, SensorSpec.from_yaml(CONFIG / "noise.yaml"))
    np.testing.assert_array_equal(est.ukf.Q, np.diag(Q_STD ** 2))  # what the filter uses


def test_the_shipped_sensor_noise():
    s = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    e, i, b = s.encoders, s.imu, s.base_pose
    assert (e.rate_hz, e.position_std_rad, e.velocity_std_rad_s) == (500.0, 1e-3, 0.1)
    assert (e.position_bias_std_rad, e.velocity_bias_std_rad_s) == (0.0, 0.0)
    assert (i.rate_hz, i.orientation_std_rad, i.gyro_std_rad_s, i.accel_std_m_s2) == \
        (250.0, 0.01, 0.005, 0.05)
    assert (b.enabled, b.rate_hz, b.position_std_m, b.orientation_std_rad) == \
        (True, 100.0, 1e-3, 5e-3)


def test_seeded_sensor_samples_are_the_golden_ones():
    """The first samples of the seeded sensors at the keyframe (config/noise.yaml, seed 5):
    measurement − truth for the encoders, the gyro and accelerometer and the pose position,
    the measured quaternions as they are; all to 1e-15 (the same draws, the same
    arithmetic: only the truth's subtraction rounds). A flipped sign, a rescaled standard
    deviation or another draw order fails."""
    g = np.load(GOLDEN_SENSORS)
    sim = Simulation(SimConfig(seed=int(g["seed"]), lock_step=True),
                     SensorSpec.from_yaml(CONFIG / "noise.yaml"),
                     load_scenario(CONFIG / "scenario.yaml"))
    p = sim.plant
    q, qd = p.q, p.qd
    imu_truth = sim.sensors.imu_truth(p)
    np.testing.assert_allclose(imu_truth[:4], g["imu_true_quaternion"], rtol=0, atol=1e-15)
    m = sim.sample()
    atol = 1e-15
    np.testing.assert_allclose(m.encoders - np.r_[q[ACTUATED], qd[ACTUATED]],
                               g["encoder_noise"], rtol=0, atol=atol)
    np.testing.assert_allclose(m.imu[:4], g["imu_quaternion"], rtol=0, atol=atol)
    np.testing.assert_allclose(m.imu[4:10] - imu_truth[4:10], g["imu_rate_noise"], rtol=0,
                               atol=atol)
    np.testing.assert_allclose(m.base_pose[:3] - q[:3], g["pose_position_noise"], rtol=0,
                               atol=atol)
    np.testing.assert_allclose(m.base_pose[3:], g["pose_quaternion"], rtol=0, atol=atol)
    # the golden noise is the spec's size: not a file of zeros
    assert 0.5e-3 < np.std(g["encoder_noise"][:12]) < 2e-3
