"""Command delay (issue 15): lock-step runs in which the simulator applies each command three
control periods (6 ms) after the measurement it answers, on the UKF's estimate.

Reproducible (`ClosedLoop`, no wall clock), over the first 3 s of the paper scenario: the
shock (1.0-1.25 s), the onset of the constant load (1.5 s) and the first corner of the square.

The controller's disturbance observer against the known load (issue 17), in one run of
DHSMC on the true state shared with the prediction test (`observer_run`).

README ("When the loop is late"): with a command delay the controller predicts the state
forward "plus an integrating observer of the unmodelled acceleration (the shock and the load,
which no model knows)" (`DelayPredictor.disturbance`, controller.py).
`test_the_disturbance_observer_keeps_the_prediction_on_the_plant` shows the prediction
improves with it; the observer tests (`-m core`) check its estimate itself against the
paper's constant load, 1.5 N m on leg1_hip_yaw from t = 1.5 s, which the plant receives and
the nominal model lacks.

What the load should look like to the observer, computed independently of it: the same
torque added to the applied command, through the nominal robot's rigid-contact dynamics
(`StanceDynamics.acceleration`, affine in τ), at every state of the window:
a_load = v̇(x, τ + d) − v̇(x, τ), d = 1.5 N m on leg1_hip_yaw (a motor joint: a disturbance
there is an extra torque). DHSMC on the true state, three periods of delay (6 ms), seed-free.
"""
from dataclasses import replace

import numpy as np
import pytest

from tripod_controller.controller import DelayPredictor, make_controller
from tripod_controller.laws import CONTROLLERS
from tripod_description import NU, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop
from tripod_msgs_py.names import ACTUATED_JOINTS
from tripod_scenario import SensorSpec, load_scenario

DELAY_PERIODS = 3
DURATION_S = 3.0
END_S = 2.5  # the predictor's runs: the shock and 1 s of the load
# Issue 15's target was 2 mm for DHSMC and ISMC; measured over this span (seed 0, d = 3,
# compensated): DHSMC 0.369, ISMC 0.499, ID 1.966 mm (bench/delay.py, whole scenario: 0.39 and
# 0.50 mm at d = 3, 0.38 and 0.47 mm without delay). Bounds about 2x the measured (issue 26):
# a prediction that lost a period shows far above (uncompensated DHSMC falls, below). ID's
# error is its static error under the load (eps/Kp, test_controller_closed_loop), there without
# any delay: its bound keeps a quarter of headroom.
RMSE_BOUND_MM = {"dhsmc": 0.75, "ismc": 1.0, "id": 2.5}


def run(law: str, *, compensate: bool):
    scenario = replace(load_scenario("config/scenario.yaml"),
                       command_delay_periods=DELAY_PERIODS)
    robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    ctrl = make_controller(law, robot, scenario, f"config/{law}.yaml",
                           compensate_delay=compensate)
    loop = ClosedLoop(scenario, controller=ctrl, estimator="ukf",
                      estimator_config=EstimatorConfig.from_yaml("config/estimator.yaml"),
                      sensors=SensorSpec.from_yaml("config/noise.yaml"), seed=0,
                      nominal_robot=robot)
    log = loop.run(DURATION_S)
    return compute_metrics(from_loop(log, scenario, controller=law, estimator="ukf",
                                     diverged=loop.log.diverged), robot)


@pytest.fixture(scope="module")
def compensated():
    return {law: run(law, compensate=True) for law in CONTROLLERS}


@pytest.mark.parametrize("law", CONTROLLERS)
def test_every_law_keeps_its_footing_and_tracks_under_a_three_period_delay(compensated, law):
    m = compensated[law]
    assert m["diverged"] == "no" and m["kept_footing"], m
    assert m["base_xy_rmse_mm"] <= RMSE_BOUND_MM[law]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the lost run's overflowing numbers
def test_the_compensation_is_what_keeps_dhsmc_standing(compensated):
    """Without the prediction the high-gain DHSMC answers states 6 ms old and loses the robot
    (bench/delay.py: 7.1 mm RMSE and a fall); with it, 0.39 mm."""
    m = run("dhsmc", compensate=False)
    assert not m["kept_footing"] or m["base_xy_rmse_mm"] > 5 * compensated["dhsmc"][
        "base_xy_rmse_mm"]


def _predictor_run(observer_gain: float, *, observe_load: bool = False):
    """DHSMC on the true state under the three-period delay to 2.5 s (the prediction alone is
    judged, not the filter), the nominal model the plant's: the log, {period k: the joint
    angles predicted at k for k + DELAY_PERIODS}, and with ``observe_load`` the observer's
    rows (t_s, its estimate, a_load at the state it observed: the module docstring)."""
    scenario = replace(load_scenario("config/scenario.yaml"),
                       command_delay_periods=DELAY_PERIODS)
    robot = RobotModel.load()  # nominal = plant: the disturbance is all the model lacks
    ctrl = make_controller("dhsmc", robot, scenario, "config/dhsmc.yaml")
    ctrl.predictor.OBSERVER_GAIN = observer_gain
    pred, predict = ctrl.predictor, ctrl.predictor.predict
    load = np.zeros(NU)
    load[0] = scenario.load_torque_nm
    predicted, rows = {}, []

    def recording(t_s, q, qd):
        out = predict(t_s, q, qd)
        predicted[round(t_s / scenario.control_period_s)] = out[0].copy()
        if observe_load and pred._previous is not None:  # the stance state it observed
            x, tau = pred._previous[1], pred._applied(0)
            expected = pred.dynamics.acceleration(x, tau + load) - \
                pred.dynamics.acceleration(x, tau)
            rows.append((t_s, pred.disturbance.copy(), expected))
        return out

    pred.predict = recording
    log = ClosedLoop(scenario, controller=ctrl, estimator="truth", nominal_robot=robot).run(END_S)
    return scenario, log, predicted, rows, pred.BOUND


@pytest.fixture(scope="module")
def observer_run():
    """The run with the shipped observer gain, shared by the prediction test and the
    observer's own tests (one run: each only reads it)."""
    return _predictor_run(DelayPredictor.OBSERVER_GAIN, observe_load=True)


def prediction_errors(run):
    """RMS of (predicted − true) joint angles, 3 periods ahead, in the shock and under the
    load, of a `_predictor_run`."""
    scenario, log, predicted = run[:3]
    index = {round(t / scenario.control_period_s): i for i, t in enumerate(log["t"])}
    out = []
    for lo, hi in ((scenario.shock_start_s, scenario.shock_end_s),
                   (scenario.load_start_s + 0.1, END_S)):  # (the observer's settling excluded)
        e = np.array([q[6:] - log["q"][index[k + DELAY_PERIODS]][6:]
                      for k, q in predicted.items()
                      if lo <= k * scenario.control_period_s < hi and k + DELAY_PERIODS in index])
        out.append(float(np.sqrt(np.mean(e ** 2))))
    return out


def test_the_disturbance_observer_keeps_the_prediction_on_the_plant(observer_run):
    """The nominal model lacks the shock and the load; the predictor's observer of the
    unmodelled acceleration learns them (measured, joint RMS 3 periods ahead: 0.39 vs 1.32
    mrad in the shock, 0.011 vs 0.62 mrad under the constant load)."""
    shock, load = prediction_errors(observer_run)
    shock0, load0 = prediction_errors(_predictor_run(0.0))
    assert shock < 0.5 * shock0
    assert load < 0.1 * load0


QUIET = (0.5, 1.0)      # standing and tracking, before the shock: no disturbance
UNDER_LOAD = (2.0, END_S)  # 0.5 s after the load began: 25 observer time constants (40 ms)


@pytest.fixture(scope="module")
def observed(observer_run):
    scenario, _, _, rows, bound = observer_run
    assert scenario.disturbance_joint == ACTUATED_JOINTS[0] == "leg1_hip_yaw"
    assert scenario.load_torque_nm == 1.5  # the README's load
    t = np.array([r[0] for r in rows])
    return t, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]), bound


def _window(t, lo, hi):
    return (t > lo) & (t <= hi)


@pytest.mark.core  # no ROS node, no process: `pytest -m core`
def test_the_observer_learns_the_acceleration_of_the_known_load(observed):
    t, a_hat, a_load, bound = observed
    w = _window(t, *UNDER_LOAD)
    est, expected = a_hat[w].mean(axis=0), a_load[w].mean(axis=0)
    # measured: 1.4 % of |a_load| apart (the largest gap 0.7 rad/s² on arm_joint1, whose
    # per-period observer noise is 2.8 rad/s² while the arm swings to 90°; the soft contacts
    # of the plant against the rigid ones of the model do the rest). 5 %: a wrong gain, sign,
    # joint or period in the observer is off by far more
    assert np.linalg.norm(est - expected) < 0.05 * np.linalg.norm(expected), (est, expected)
    # the large components each (base yaw −41, roll −16, arm 1 +27 rad/s²) within 5 %
    big = np.abs(expected) > 10.0
    assert big.sum() >= 3
    np.testing.assert_allclose(est[big], expected[big], rtol=0.05)
    # learnt, not clipped: inside the bound it may never exceed
    assert np.all(np.abs(a_hat[w]) < bound)


@pytest.mark.core  # no ROS node, no process: `pytest -m core`
def test_the_observer_sees_nothing_before_any_disturbance(observed):
    t, a_hat, a_load, _ = observed
    quiet = a_hat[_window(t, *QUIET)].mean(axis=0)
    loaded = a_load[_window(t, *UNDER_LOAD)].mean(axis=0)
    # measured 0.03 rad/s² (norm): tracking the reference on the exact model leaves nothing
    # unmodelled; 1 % of the load's 54 rad/s²
    assert np.linalg.norm(quiet) < 0.01 * np.linalg.norm(loaded), quiet
