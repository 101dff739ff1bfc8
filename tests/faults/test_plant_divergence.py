"""Issue 7, case 5: the plant diverges.

A shock of 1e30 N m (scenario parameters; commands cannot do it, the motors' ctrlrange
saturates them) blows MuJoCo's state up. The simulator must stop stepping, report which
quantity diverged and when (log and /diagnostics), publish nothing non-finite, and the
recorder, running beside it, must still close a readable MCAP file.

The plant's divergence paths (README, failure table: "plant diverges (non-finite
qpos/qvel/qacc, MuJoCo bad-qacc) ... exits 1"), issue 17.

MuJoCo never lets a step leave NaN behind: it checks qpos and qvel before a step and qacc
after it, and on a NaN or a value beyond 1e10 resets the data (qpos0, time 0) and counts a
warning. So the state a divergence leaves is finite, and only MuJoCo's warning tells: each of
the three paths must be reported, not taken for a fresh start. (Before issue 17 only the
bad-qacc warning was read: a bad qpos or qvel restarted the robot from qpos0 silently.)
The last test runs sim_node as the executable and checks its exit code 1.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from tests.faults.test_stopped_publisher import StandInController
from tests.faults_support import Pipeline, Probe
from tests.harness import kill_processes, spin_until
from tripod_description import NQ, NU, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_runtime.spinning import make_executor
from tripod_sim.plant import Plant

SHOCK_START_S = 0.05


def test_divergence_stops_the_sim_reports_it_and_the_recording_stays_readable(
        ros_context, tmp_path):
    out = tmp_path / "diverged.mcap"
    args = {
        "sim_node": ["--ros-args", "-p", "diagnostics_period_s:=0.1",
                     "-p", f"scenario.shock_start_s:={SHOCK_START_S}",
                     "-p", f"scenario.shock_end_s:={SHOCK_START_S + 0.05}",
                     "-p", "scenario.shock_torque_nm:=1.0e30"],
        "recorder_node": ["--ros-args", "-p", f"output:={out}"],
    }
    pipe = Pipeline(ros_context, args)
    closed = False
    try:
        probe = pipe.add(Probe(context=ros_context))
        pipe.add(StandInController(context=ros_context, tau=np.zeros(12)))
        ex, sim = pipe.executor, pipe.nodes["sim_node"]
        assert spin_until(ex, lambda: sim.sim.diverged != "", 30.0), "the plant did not diverge"
        t_div, t_after = sim.sim.diverged_at_s, sim.sim.t_s
        n_clock = probe.counts[topics.CLOCK]
        # it stays stopped: nothing more is stepped or published but diagnostics
        assert spin_until(ex, lambda: probe.diagnostics.get("tripod_sim", {}).get(
            "diverged", "no") != "no", 5.0)
        spin_until(ex, lambda: False, 0.5)
        assert sim.sim.t_s == t_after and probe.counts[topics.CLOCK] == n_clock
        assert sim.exit_code == 1  # the executable exits non-zero
        pipe.close()
        closed = True
    finally:
        if not closed:
            pipe.close()

    # it happened during the shock, and the report names the quantity and the time
    assert SHOCK_START_S - 0.002 <= t_div <= SHOCK_START_S + 0.05
    diag = probe.diagnostics["tripod_sim"]
    assert diag["diverged_at_s"] == round(t_div, 6)
    assert diag["diverged"] in ("qpos", "qvel", "qacc") or diag["diverged"].startswith("qacc")
    # MuJoCo's own "Nan, Inf or huge value" warning is counted there, not printed (issue 11)
    assert diag["mujoco_warnings"] >= 1
    assert any(k.startswith("mujoco_warnings Nan, Inf or huge value") for k in diag), diag
    errors = [m.msg for m in probe.logs if m.name == "sim_node" and m.level >= 40]
    assert any("diverged" in e and f"t = {t_div:.3f} s" in e and diag["diverged"] in e
               for e in errors), errors
    assert probe.non_finite == []

    # the recorder closed a readable file holding the run up to the divergence and the report
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None  # a footer and summary: the file was closed properly
        seen, last_diag = {}, None
        for _, channel, _, msg in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == topics.DIAGNOSTICS:
                values = conv.counters_from_msg(msg).get("tripod_sim")
                last_diag = values or last_diag
            if channel.topic == topics.JOINT_STATES:
                assert all(math.isfinite(v) for v in [*msg.position, *msg.velocity, *msg.effort])
    assert seen.get(topics.JOINT_STATES, 0) >= 10
    assert last_diag is not None and last_diag["diverged"] == diag["diverged"]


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
