"""MuJoCo's own warnings are counted, not printed past the nodes' throttled loggers (issue 11)."""
import mujoco
import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_description.mujoco_warnings import capture, kind

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def test_kind_is_the_text_before_the_dof_and_time():
    assert kind("Nan, Inf or huge value in QACC at DOF 3. The simulation is unstable. "
                "Time = 0.1200.") == "Nan, Inf or huge value in QACC"
    assert kind("Pre-allocated constraint buffer is full. Increase memory to 1M.") == \
        "Pre-allocated constraint buffer is full"


def test_a_blown_up_state_is_counted_and_nothing_reaches_stderr(capfd):
    """A state the sigma points of a diverging filter can reach: MuJoCo's warning is counted
    (and its text kept) instead of printed."""
    w = capture()
    assert capture() is w and mujoco.get_mju_user_warning() is w  # one per process
    before = w.counts["Nan, Inf or huge value in QACC"] + w.counts["Nan, Inf or huge value in QVEL"]
    robot = RobotModel.load()
    for _ in range(3):  # MuJoCo says it once per MjData (as each sigma point batch has its own)
        data = robot.make_data()
        data.qvel[:] = 1e30
        mujoco.mj_step(robot.mj, data)
    after = w.counts["Nan, Inf or huge value in QACC"] + w.counts["Nan, Inf or huge value in QVEL"]
    assert after - before == 3
    assert "Nan, Inf or huge value" in w.last and "simulation is unstable" in w.last
    # MuJoCo's own per-data counter (the plant's divergence check) still counts
    bad = data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number + \
        data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number
    assert bad >= 1 and np.isfinite(data.qpos).all()  # MuJoCo reset the state
    out, err = capfd.readouterr()
    assert "Nan, Inf" not in err + out
