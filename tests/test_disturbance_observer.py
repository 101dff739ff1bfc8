"""The controller's disturbance observer against the known load (issue 17).

README ("When the loop is late"): with a command delay the controller predicts the state
forward "plus an integrating observer of the unmodelled acceleration (the shock and the load,
which no model knows)" (`DelayPredictor.disturbance`, controller.py). tests/test_delay.py
shows the prediction improves with it; here its estimate itself is checked against the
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

from tripod_controller.controller import make_controller
from tripod_description import NU, RobotModel
from tripod_loop.closed_loop import ClosedLoop
from tripod_msgs_py.names import ACTUATED_JOINTS
from tripod_scenario import load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

END_S = 2.5
QUIET = (0.5, 1.0)      # standing and tracking, before the shock: no disturbance
UNDER_LOAD = (2.0, END_S)  # 0.5 s after the load began: 25 observer time constants (40 ms)


@pytest.fixture(scope="module")
def observed():
    scenario = replace(load_scenario("config/scenario.yaml"), command_delay_periods=3)
    assert scenario.disturbance_joint == ACTUATED_JOINTS[0] == "leg1_hip_yaw"
    assert scenario.load_torque_nm == 1.5  # the README's load
    robot = RobotModel.load()  # nominal = plant: the load is all the model lacks
    ctrl = make_controller("dhsmc", robot, scenario, "config/dhsmc.yaml")
    pred, predict = ctrl.predictor, ctrl.predictor.predict
    load = np.zeros(NU)
    load[0] = scenario.load_torque_nm
    rows = []

    def recording(t_s, q, qd):
        out = predict(t_s, q, qd)
        if pred._previous is not None:  # the stance state this estimate was observed at
            x, tau = pred._previous[1], pred._applied(0)
            expected = pred.dynamics.acceleration(x, tau + load) - \
                pred.dynamics.acceleration(x, tau)
            rows.append((t_s, pred.disturbance.copy(), expected))
        return out

    pred.predict = recording
    ClosedLoop(scenario, controller=ctrl, estimator="truth", nominal_robot=robot).run(END_S)
    t = np.array([r[0] for r in rows])
    return t, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]), pred.BOUND


def _window(t, lo, hi):
    return (t > lo) & (t <= hi)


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


def test_the_observer_sees_nothing_before_any_disturbance(observed):
    t, a_hat, a_load, _ = observed
    quiet = a_hat[_window(t, *QUIET)].mean(axis=0)
    loaded = a_load[_window(t, *UNDER_LOAD)].mean(axis=0)
    # measured 0.03 rad/s² (norm): tracking the reference on the exact model leaves nothing
    # unmodelled; 1 % of the load's 54 rad/s²
    assert np.linalg.norm(quiet) < 0.01 * np.linalg.norm(loaded), quiet
