"""Command delay (issue 15): lock-step runs in which the simulator applies each command three
control periods (6 ms) after the measurement it answers, on the UKF's estimate.

Reproducible (`ClosedLoop`, no wall clock), over the first 3 s of the paper scenario: the
shock (1.0-1.25 s), the onset of the constant load (1.5 s) and the first corner of the square.
"""
from dataclasses import replace

import numpy as np
import pytest

from tripod_controller.controller import DelayPredictor, make_controller
from tripod_controller.laws import CONTROLLERS
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop
from tripod_scenario import SensorSpec, load_scenario

DELAY_PERIODS = 3
DURATION_S = 3.0
# Issue 15's target was 2 mm for DHSMC and ISMC; measured over this span (seed 0, d = 3,
# compensated): DHSMC 0.369, ISMC 0.499, ID 1.966 mm (bench/delay.py, whole scenario: 0.39 and
# 0.50 mm at d = 3, 0.38 and 0.47 mm without delay). Bounds about 2x the measured (issue 26):
# a prediction that lost a period shows far above (uncompensated DHSMC falls, below). ID's
# error is its static error under the load (eps/Kp, test_control_closed_loop), there without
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


def prediction_errors(observer_gain: float):
    """RMS of (predicted − true) joint angles, 3 periods ahead, in the shock and under the
    load; DHSMC on the true state (the prediction alone is judged, not the filter)."""
    scenario = replace(load_scenario("config/scenario.yaml"),
                       command_delay_periods=DELAY_PERIODS)
    robot = RobotModel.load()
    ctrl = make_controller("dhsmc", robot, scenario, "config/dhsmc.yaml")
    ctrl.predictor.OBSERVER_GAIN = observer_gain
    predicted, predict = {}, ctrl.predictor.predict

    def recording(t_s, q, qd):
        out = predict(t_s, q, qd)
        predicted[round(t_s / scenario.control_period_s)] = out[0].copy()
        return out

    ctrl.predictor.predict = recording
    log = ClosedLoop(scenario, controller=ctrl, estimator="truth", nominal_robot=robot).run(2.5)
    index = {round(t / scenario.control_period_s): i for i, t in enumerate(log["t"])}
    out = []
    for lo, hi in ((scenario.shock_start_s, scenario.shock_end_s),
                   (scenario.load_start_s + 0.1, 2.5)):  # (the observer's settling excluded)
        e = np.array([q[6:] - log["q"][index[k + DELAY_PERIODS]][6:]
                      for k, q in predicted.items()
                      if lo <= k * scenario.control_period_s < hi and k + DELAY_PERIODS in index])
        out.append(float(np.sqrt(np.mean(e ** 2))))
    return out


def test_the_disturbance_observer_keeps_the_prediction_on_the_plant():
    """The nominal model lacks the shock and the load; the predictor's observer of the
    unmodelled acceleration learns them (measured, joint RMS 3 periods ahead: 0.39 vs 1.32
    mrad in the shock, 0.011 vs 0.62 mrad under the constant load)."""
    shock, load = prediction_errors(DelayPredictor.OBSERVER_GAIN)
    shock0, load0 = prediction_errors(0.0)
    assert shock < 0.5 * shock0
    assert load < 0.1 * load0
