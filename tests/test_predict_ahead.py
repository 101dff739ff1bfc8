"""Predicting ahead on the command (issue 10): the same filter, off the critical path.

`Estimator.predict_ahead` makes the coming period's prediction as soon as the command is
known; the next `predict` keeps it only for the torque the plant applied, and any other
change of the filter undoes it first. Each test compares with the filter that never predicts
ahead, bit for bit: the speculation must not change a single number.
"""
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from tripod_bringup.closed_loop import ClosedLoop
from tripod_description import RobotModel
from tripod_scenario import SensorSpec, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIO = load_scenario(CONFIG / "scenario.yaml")
SENSORS = SensorSpec.from_yaml(CONFIG / "noise.yaml")


def loop() -> ClosedLoop:
    return ClosedLoop(SCENARIO, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="ukf", sensors=SENSORS, seed=3)


def counters(est) -> dict:
    c = asdict(est.status)
    c.pop("predictions_ahead"), c.pop("predictions_ahead_missed")
    return c


def test_a_run_that_predicts_ahead_is_the_run_that_does_not():
    # 1.3 s: the shock (from 1.0 s) gates encoder updates and reopens the acceleration, the
    # paths where a prediction's side effects (counters, the last good state) matter
    plain, ahead = loop(), loop()
    for _ in range(650):
        plain.step()
        rec = ahead.step()
        assert ahead.stream.command(rec.t_s, rec.tau)  # what the node does on the command
    for key in ("q", "q_est", "qd_est", "tau"):
        np.testing.assert_array_equal(plain.log.arrays()[key], ahead.log.arrays()[key])
    a, b = plain.estimator, ahead.estimator
    assert b.status.predictions_ahead == 649  # every one taken (the 650th waits for its step)
    assert b.status.predictions_ahead_missed == 0
    assert b.status.disturbance_reopenings > 0  # the shock was in the window
    a.predict(rec.tau)  # the one made ahead by the last command
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert counters(a) == counters(b)


def test_another_applied_torque_undoes_the_prediction_made_ahead():
    plain, ahead = loop(), loop()
    for _ in range(200):
        plain.step()
        ahead.step()
    a, b = plain.estimator, ahead.estimator
    tau = plain.sim.plant.applied_torque()
    b.predict_ahead(tau + 0.5)           # a command the plant did not apply (late, delayed)
    assert not np.array_equal(b.x, a.x)  # (until then the filter holds that prediction)
    b.predict(tau)
    a.predict(tau)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert counters(a) == counters(b)
    assert b.status.predictions_ahead_missed == 1


def test_an_update_or_a_restart_before_the_predict_undoes_it_too():
    plain, ahead = loop(), loop()
    for _ in range(100):
        plain.step()
        ahead.step()
    a, b = plain.estimator, ahead.estimator
    z = plain.log.arrays()["z_enc"][-1]
    b.predict_ahead(plain.sim.plant.applied_torque())
    b.update_encoders(z)                  # no predict in between: the prediction is undone
    a.update_encoders(z)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert counters(a) == counters(b)
    b.predict_ahead(np.zeros(12))
    b.reinitialize_from(z, "test")
    a.reinitialize_from(z, "test")
    np.testing.assert_array_equal(a.x, b.x)
    assert counters(a) == counters(b)
    assert b.status.predictions_ahead_missed == 2


def test_the_stream_predicts_ahead_only_on_an_answer_to_its_last_step():
    s = loop().stream
    tau = np.zeros(12)
    assert not s.command(0.0, tau)        # before the first step
    s.joints(0.0, np.concatenate([SCENARIO_Q_ACT, np.zeros(12)]), tau, now_s=0.0)
    assert not s.command(0.002, tau)      # a command of a stamp not estimated
    assert s.command(0.0, tau)
    # a second command for the step, the same or another (re-sent, or a second publisher's):
    # no more filter work, whatever comes (a flood costs a stamp read each)
    assert not s.command(0.0, tau) and not s.command(0.0, tau + 1.0)
    assert s.ukf.status.predictions == 1
    # the wrong one would have been undone anyway: predict_ahead itself redoes on another τ
    s.ukf.predict_ahead(tau + 1.0)
    assert s.ukf.status.predictions_ahead_missed == 1


SCENARIO_Q_ACT = RobotModel.load().stance_q()[6:]
