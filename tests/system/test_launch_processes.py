"""tripod-launch keeps its promises with real processes (issue 25): its exit codes, respawn,
and the drives' hold when the controller process stops.

Exit codes (README): 0 a run that ended cleanly (the respawn and the stopped-controller runs
below), 1 a node that failed (killed without --respawn; the simulator killed with it), 2 a
bad parameter file (tests/tripod_bringup/test_launch.py), 3 a second run in the namespace
(tests/system/test_namespaces.py), 130 interrupted (below). Every test follows its run through the
run's /clock and /diagnostics and acts on what they say (sim time, counters), never on wall
time; a wall deadline only guards against a hang, and every process is killed in `finally`.
Runs are short (under 1 s of sim time).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

import tripod_bringup.analysis.run_data as an
from tests.harness import spin_until
from tripod_bringup.recording.mcap_file import open_recording
from tripod_description import RobotModel, support_margin
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.spinning import make_executor

CONFIG = Path(__file__).resolve().parents[2] / "config"
DEADLINE_S = 300.0  # wall seconds, against a hang only (a loaded 2-core machine)
NODE_MODULES = {"sim_node", "estimator_node", "controller_node", "recorder_node"}
_runs = iter(range(1_000_000))


class LaunchRun:
    """A tripod-launch process in a namespace of its own, followed by a node of the test:
    ``t_s`` the run's newest /clock, ``diagnostics`` the newest /diagnostics per status.

    The simulator holds t = 0 until the follower (and the recorder, with --record) subscribed
    to the truth (SimConfig.start_wait_nodes): a lock-step run of 0.5 s is over in about a
    second, less than discovery can take (up to 3.4 s), and a CI run's follower saw none of
    it."""

    FOLLOWER = "launch_test_follower"

    def __init__(self, ros_context, *args: str):
        import rclpy
        self.namespace = f"/launch_test_{os.getpid()}_{next(_runs)}"
        self.node = rclpy.create_node(self.FOLLOWER, namespace=self.namespace,
                                      context=ros_context)
        self.t_s = 0.0
        self.diagnostics: dict[str, dict] = {}
        self.node.create_subscription(Clock, topics.in_namespace(self.namespace, topics.CLOCK),
                                      self._on_clock, qos.CLOCK_QOS)
        self.node.create_subscription(
            DiagnosticArray, topics.in_namespace(self.namespace, topics.DIAGNOSTICS),
            lambda m: self.diagnostics.update(conv.counters_from_msg(m)), qos.DIAGNOSTICS_QOS)
        self.node.create_subscription(
            JointState, topics.in_namespace(self.namespace, topics.GROUND_TRUTH_STATE),
            lambda m: None, qos.STATE_QOS)
        self.executor = make_executor(ros_context)
        self.executor.add_node(self.node)
        waited = [*(["recorder_node"] if "--record" in args else []), self.FOLLOWER]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tripod_bringup.launch.main", "--config-dir", str(CONFIG),
             "--quiet", "--namespace", self.namespace, "--discovery-wait", "0",
             "--set", "sim_node", f"start_wait_s:={DEADLINE_S}",
             "--set", "sim_node", f"start_wait_nodes:=[{', '.join(waited)}]", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.pids: dict[str, int] = {}

    def _on_clock(self, msg) -> None:
        self.t_s = conv.clock_from_msg(msg)

    def until(self, done) -> bool:
        return spin_until(self.executor, lambda: done() or self.proc.poll() is not None,
                          DEADLINE_S) and done()

    def node_pids(self) -> dict[str, int]:
        """The launcher's node processes by node name (their command lines name them)."""
        out = {}
        me = self.proc.pid
        for k in Path(f"/proc/{me}/task/{me}/children").read_text().split():
            try:
                cmd = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            names = {a.decode().rsplit(".", 1)[-1] for a in cmd} & NODE_MODULES
            if names:
                out[names.pop()] = int(k)
        self.pids.update(out)
        return out

    def finish(self) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=DEADLINE_S)
        return self.proc.returncode, out, err

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        for pid in self.pids.values():  # (the nodes stop with their launcher: PDEATHSIG)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def test_an_interrupted_run_exits_130_and_stops_every_node(ros_context):
    run = LaunchRun(ros_context, "--duration", "60")
    try:
        assert run.until(lambda: run.t_s >= 0.02), run.proc.poll()
        pids = run.node_pids()
        assert set(pids) == {"sim_node", "estimator_node", "controller_node"}
        run.proc.send_signal(signal.SIGINT)
        code, _, err = run.finish()
    finally:
        run.close()
    assert code == 130, err[-3000:]
    assert not [n for n, p in pids.items() if _alive(p)]  # every node stopped with it
    assert "failed" not in err, err[-3000:]  # they stopped cleanly (exit 0 each)


@pytest.mark.parametrize("killed, respawn", [("controller_node", False), ("sim_node", True)])
def test_a_node_that_dies_stops_the_run_with_exit_1_naming_it(ros_context, killed, respawn):
    """Without --respawn any node's end stops the run; with it, the simulator's (and the
    recorder's) still does: a new simulator would be a new run."""
    run = LaunchRun(ros_context, "--duration", "60", *(["--respawn"] if respawn else []))
    try:
        assert run.until(lambda: run.t_s >= 0.02), run.proc.poll()
        os.kill(run.node_pids()[killed], signal.SIGKILL)
        code, out, err = run.finish()
    finally:
        run.close()
    assert code == 1, err[-3000:]
    why = f"[tripod-launch] stopped early: {killed} exited with -9"
    if respawn:
        why += " (the simulator and the recorder are never restarted)"
        assert "[tripod-launch] restarts: controller_node 0, estimator_node 0" in out, out
    assert why in err, err[-3000:]


def _sim_diagnostics(path: Path) -> list[dict]:
    rec = open_recording(path)
    return [s["tripod_sim"] for m in rec.select([topics.DIAGNOSTICS])
            if "tripod_sim" in (s := conv.counters_from_msg(
                deserialize_message(m.data, DiagnosticArray)))]


def _footing(path: Path) -> tuple[float, float]:
    """(CoM margin min, foot slip max) in metres over the recorded true state (the analysis'
    own definitions)."""
    robot = RobotModel.load()
    a = an.run_arrays(an.load_file(path))
    margin = [support_margin(c, p) for c, p in zip(an.com_path(robot, a.q),
                                                   an.contact_points(robot, a.q))]
    return min(margin), float(an.foot_slip(robot, a.q).max())


def test_respawn_restarts_a_killed_estimator_and_controller_and_the_run_completes(
        ros_context, tmp_path):
    """Lock-step with --respawn: the estimator killed (SIGKILL) at 0.06 s, the controller once
    the estimator is back and the run has gone 0.1 s further; each is restarted, counted, the
    run reaches its end (exit 0) with the robot on its feet. The estimator is killed while
    the robot stands at its start stance (the plan moves from 0.2 s): a new estimator process
    starts from that stance (README, failure behaviour)."""
    record = tmp_path / "respawn.mcap"
    run = LaunchRun(ros_context, "--duration", "0.5", "--respawn", "--record", str(record))
    try:
        assert run.until(lambda: run.t_s >= 0.06), run.proc.poll()
        first = run.node_pids()
        os.kill(first["estimator_node"], signal.SIGKILL)
        # restarted: a new process, whose estimates make the run go on
        assert run.until(lambda: run.node_pids().get("estimator_node", first["estimator_node"])
                         != first["estimator_node"])
        t_back = run.t_s
        assert run.until(lambda: run.t_s >= t_back + 0.1)
        os.kill(run.node_pids()["controller_node"], signal.SIGKILL)
        code, out, err = run.finish()
    finally:
        run.close()
    assert code == 0, err[-3000:]
    assert "[tripod-launch] restarts: controller_node 1, estimator_node 1" in out, out
    assert "estimator_node exited with -9" in err and "controller_node exited with -9" in err
    margin, slip = _footing(record)
    assert margin > 0.05 and slip < 3e-3, (margin, slip)  # README's footing: 50 mm, 3 mm
    sim = _sim_diagnostics(record)[-1]
    assert sim["sim_time_s"] >= 0.5 - 1e-9 and sim["command_timeouts"] == 0  # (lock-step)


def test_a_stopped_controller_is_a_counted_hold_of_the_drives(ros_context, tmp_path):
    """A free run at 0.25x whose controller process is stopped (SIGSTOP) until the simulator
    reports a command timeout, then continued: the drives held the stance (counted on the
    recorded /diagnostics, with the time held), the robot kept its footing through the hold
    and after it, and the run ends cleanly. (The controller is stopped while the plan stands
    still, before 0.2 s: a law resumed after a hold mid-motion meets a reference that went
    on without the robot, the controller's matter; README, failure behaviour.)"""
    record = tmp_path / "stopped.mcap"
    run = LaunchRun(ros_context, "--duration", "0.4", "--free-run", "--real-time-factor",
                    "0.25", "--record", str(record),
                    "--set", "sim_node", "diagnostics_period_s:=0.05")
    controller = None
    try:
        assert run.until(lambda: run.t_s >= 0.04), run.proc.poll()
        controller = run.node_pids()["controller_node"]
        os.kill(controller, signal.SIGSTOP)
        try:
            assert run.until(lambda: run.diagnostics.get("tripod_sim", {}).get(
                "command_timeouts", 0) >= 1)
            held = dict(run.diagnostics["tripod_sim"])
        finally:
            os.kill(controller, signal.SIGCONT)
        code, out, err = run.finish()
    finally:
        run.close()
    assert code == 0, err[-3000:]
    assert held["drive_hold"] == "true"
    last = _sim_diagnostics(record)[-1]
    assert last["command_timeouts"] >= 1 and last["drive_hold"] == "false", last
    # at least the periods between the first report of the hold and the continue
    assert float(last["drive_hold_s"]) >= float(held["drive_hold_s"]) > 0, (held, last)
    margin, slip = _footing(record)
    assert margin > 0.05 and slip < 3e-3, (margin, slip)
    assert "the drives hold the stance" in err and "the drives' hold ended" in err
