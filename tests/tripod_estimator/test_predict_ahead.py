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

from tripod_description import RobotModel
from tripod_estimator.stream import HELD_PERIODS
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import SensorSpec, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

CONFIG = Path(__file__).resolve().parents[2] / "config"
SCENARIO = load_scenario(CONFIG / "scenario.yaml")
SENSORS = SensorSpec.from_yaml(CONFIG / "noise.yaml")


def loop() -> ClosedLoop:
    return ClosedLoop(SCENARIO, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="ukf", sensors=SENSORS, seed=3)


def stepped_pair(periods: int) -> tuple[ClosedLoop, ClosedLoop]:
    """Two runs of the same seed, stepped ``periods`` periods without predicting ahead."""
    plain, ahead = loop(), loop()
    for _ in range(periods):
        plain.step()
        ahead.step()
    return plain, ahead


def assert_same_filter(a, b) -> None:
    """x, P and every counter but those of predicting ahead equal, bit for bit."""
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert counters(a) == counters(b)


def counters(est) -> dict:
    c = asdict(est.status)
    for key in ("predictions_ahead", "predictions_ahead_missed", "predictions_ahead_unused"):
        c.pop(key)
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
    assert_same_filter(a, b)


def test_another_applied_torque_undoes_the_prediction_made_ahead():
    plain, ahead = stepped_pair(200)
    a, b = plain.estimator, ahead.estimator
    tau = plain.sim.plant.applied_torque()
    b.predict_ahead(tau + 0.5)           # a command the plant did not apply (late, delayed)
    assert not np.array_equal(b.x, a.x)  # (until then the filter holds that prediction)
    b.predict(tau)
    a.predict(tau)
    assert_same_filter(a, b)
    assert b.status.predictions_ahead_missed == 1


def test_an_update_or_a_restart_before_the_predict_undoes_it_too():
    plain, ahead = stepped_pair(100)
    a, b = plain.estimator, ahead.estimator
    z = plain.log.arrays()["z_enc"][-1]
    b.predict_ahead(plain.sim.plant.applied_torque())
    b.update_encoders(z)                  # no predict in between: the prediction is undone
    a.update_encoders(z)
    assert_same_filter(a, b)
    b.predict_ahead(np.zeros(12))
    b.reinitialize_from(z, "test")
    a.reinitialize_from(z, "test")
    assert_same_filter(a, b)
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
    # another τ for the same alternative replaces its prediction (the first one unused)
    s.ukf.predict_ahead(tau + 1.0)
    assert s.ukf.status.predictions == 1 and s.ukf.status.predictions_ahead_unused == 1
    assert s.ukf.status.predictions_ahead_missed == 0


def test_two_alternatives_keep_whichever_torque_was_applied():
    # the free run's late period: the command (here 0.5 N m off, as a command the plant did
    # not apply in time) and the held torque (the one applied) are both predicted ahead, in
    # either order; predict keeps the applied one, and nothing differs from never predicting
    plain, ahead = loop(), loop()
    for k in range(300):
        plain.step()
        rec = ahead.step()
        applied = rec.tau  # what the next step's predict will be given
        b = ahead.estimator
        if k % 2:
            b.predict_ahead(applied + 0.5)
            b.predict_ahead(applied, "held")  # the filter holds this one (made last)
        else:
            b.predict_ahead(applied, "held")
            b.predict_ahead(applied + 0.5)    # taking "held" goes back to its snapshot
    for key in ("q", "q_est", "qd_est", "tau"):
        np.testing.assert_array_equal(plain.log.arrays()[key], ahead.log.arrays()[key])
    a, b = plain.estimator, ahead.estimator
    a.predict(rec.tau)
    b.predict(rec.tau)
    assert_same_filter(a, b)
    # (300 made ahead in the loop's steps after the first, plus the final predict)
    assert b.status.predictions_ahead == 300 and b.status.predictions_ahead_unused == 300
    assert b.status.predictions_ahead_missed == 0


def test_a_late_period_turns_on_the_held_prediction():
    plain, s = loop().stream, loop().stream
    z = np.concatenate([SCENARIO_Q_ACT, np.zeros(12)])
    tau = [np.full(12, v) for v in (0.0, 0.1, 0.2, 0.3, 0.4)]

    def both(t, effort):
        plain.joints(t, z, effort, now_s=t)
        return s.joints(t, z, effort, now_s=t)

    both(0.0, tau[0])
    assert not s.predict_held()           # no late period yet: no speculation
    assert s.command(0.0, tau[1])
    both(0.002, tau[1])                   # the command was applied: on time
    assert s.late_periods == 0 and not s.predict_held()
    assert s.command(0.002, tau[2])       # ...but the plant held tau[1]: a late period
    both(0.004, tau[1])
    assert s.late_periods == 1 and s.held_left == HELD_PERIODS
    assert s.ukf.status.predictions_ahead_missed == 1
    assert s.predict_held() and not s.predict_held()  # once a step: the last applied torque
    assert s.wants_command(0.002)         # the late answer to the step before...
    assert s.command(0.002, tau[3])       # ...replaces it: the plant holds that one now
    assert not s.wants_command(0.002) and not s.command(0.002, tau[3] + 1.0)  # once a step
    assert s.command(0.004, tau[4])       # this step's command, too late again
    both(0.006, tau[3])                   # the held torque applied: its prediction kept
    st = s.ukf.status
    assert st.predictions_ahead == 2 and st.predictions_ahead_missed == 1
    assert st.predictions_ahead_unused == 3  # tau[2]; held tau[1], replaced; tau[4]
    assert s.late_periods == 2
    assert_same_filter(plain.ukf, s.ukf)
    for _ in range(HELD_PERIODS):         # on time again: the speculation stops
        t = s.t_s + 0.002
        s.command(s.t_s, tau[0])
        s.joints(t, z, tau[0], now_s=t)
    assert s.held_left == 0 and not s.predict_held()


SCENARIO_Q_ACT = RobotModel.load().stance_q()[6:]


@pytest.mark.parametrize("then", ["command", "held"])
def test_a_prediction_ahead_that_restarts_the_filter_then_another_alternative(then):
    # A free run at 1x with its controller paused (bench/stall.py pause): a command's
    # prediction made ahead was implausible, the guard re-initialized the filter inside
    # predict_ahead, and the held torque's prediction after it left the command's with no
    # snapshot to go back to: the estimator died on the next predict (TypeError). The restart
    # stands for both alternatives; whichever torque is applied, the filter is the one that
    # never predicted ahead, bit for bit, when that torque is the one that restarted it.
    plain, ahead = stepped_pair(200)
    a, b = plain.estimator, ahead.estimator
    tau = plain.sim.plant.applied_torque()
    wild = tau + 1e4  # N m: a prediction no standing robot survives (the guard restarts)
    before = b.status.reinitializations
    b.predict_ahead(wild)
    assert b.status.reinitializations == before + 1
    b.predict_ahead(tau, "held")
    if then == "command":  # the restarting torque applied: exactly the plain filter's step
        b.predict(wild)
        a.predict(wild)
        assert_same_filter(a, b)
    else:  # the held torque applied: predicted from the restarted filter, finite, counted
        b.predict(tau)
        assert np.isfinite(b.x).all() and np.isfinite(b.P).all()
        assert b.status.reinitializations == before + 1
        assert b.status.predictions_ahead_unused >= 1
