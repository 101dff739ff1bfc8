"""The plant's divergence paths (README, failure table: "plant diverges (non-finite
qpos/qvel/qacc, MuJoCo bad-qacc) ... exits 1"), issue 17.

MuJoCo never lets a step leave NaN behind: it checks qpos and qvel before a step and qacc
after it, and on a NaN or a value beyond 1e10 resets the data (qpos0, time 0) and counts a
warning. So the state a divergence leaves is finite, and only MuJoCo's warning tells: each of
the three paths must be reported, not taken for a fresh start. (Before issue 17 only the
bad-qacc warning was read: a bad qpos or qvel restarted the robot from qpos0 silently.)
The last test runs sim_node as the executable and checks its exit code 1.
"""
from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from harness import kill_processes, spin_until
from test_faults_timing import StandInController

from tripod_description import NQ, NU, RobotModel
from tripod_runtime.spinning import make_executor
from tripod_sim.plant import Plant

HUGE_LOAD_NM = 1e30  # on leg1_hip_yaw: q̈ far beyond MuJoCo's 1e10 limit in the first substep


def _plant():
    return Plant(RobotModel.load())


@pytest.mark.core
def test_a_huge_acceleration_is_reported_although_mujoco_left_a_finite_state():
    p = _plant()
    d = np.zeros(NQ)
    d[6] = HUGE_LOAD_NM
    quantity = p.step(np.zeros(NU), d)
    assert quantity == "qacc (MuJoCo reset the state after a bad acceleration)"
    assert p.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number >= 1
    # MuJoCo's reset: a finite state near the model's qpos0 (all zeros: far from the stance,
    # whose hip pitch is 0.35 rad), which the NaN check alone would take for a state
    assert np.isfinite(p.q).all() and np.isfinite(p.qd).all()
    assert np.abs(p.q - p.robot.mj.qpos0).max() < 0.01
    assert np.abs(p.robot.stance_q() - p.robot.mj.qpos0).max() > 0.3
    assert p.diverged_quantity() == quantity  # and it stays reported


@pytest.mark.core
@pytest.mark.parametrize("field, what", [("qpos", "position"), ("qvel", "velocity")])
def test_a_non_finite_position_or_velocity_is_reported_after_mujocos_reset(field, what):
    p = _plant()
    getattr(p.data, field)[0] = np.nan  # as an integration that blew up would leave it
    quantity = p.step(np.zeros(NU))
    assert quantity == f"{field} (MuJoCo reset the state after a bad {what})"
    assert np.isfinite(p.q).all()  # what MuJoCo left: no NaN to see


@pytest.mark.core
def test_a_quiet_period_is_no_divergence():
    p = _plant()
    assert p.step(np.zeros(NU)) == ""
    p.reset()  # the keyframe reset clears MuJoCo's warnings: a new run starts clean
    assert p.diverged_quantity() == ""


def test_a_diverged_simulator_process_exits_1(ros_context):
    """sim_node as `ros2 run` starts it, answered by a stand-in controller of the test; a
    1e30 N m shock at t = 0.05 s: it stops, says so, and the process ends with exit code 1."""
    env = dict(os.environ)  # the test's own domain id (conftest)
    proc = subprocess.Popen(
        [sys.executable, "-m", "tripod_sim.sim_node", "--ros-args",
         "-p", "graph.discovery_wait_s:=0.0", "-p", "lock_step_timeout_s:=30.0",
         "-p", "scenario.shock_start_s:=0.05", "-p", "scenario.shock_end_s:=0.1",
         "-p", f"scenario.shock_torque_nm:={HUGE_LOAD_NM}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctrl = StandInController(context=ros_context, tau=np.zeros(NU))
    ex = make_executor(ros_context)
    ex.add_node(ctrl)
    try:
        # the deadline is only against a hang (start-up ~3 s, 25 periods, then the exit)
        assert spin_until(ex, lambda: proc.poll() is not None, 120.0), "sim_node still runs"
        out = proc.communicate(timeout=30)[0]
    finally:
        kill_processes([proc])
        ex.remove_node(ctrl)
        ctrl.destroy_node()
    assert proc.returncode == 1, out
    # it was answered up to the shock: 25 periods of 2 ms, not a start-up failure
    assert ctrl.answered >= 25, (ctrl.answered, out)
    assert "plant diverged at t = 0.05" in out and "qacc" in out, out
    assert "Traceback" not in out, out
