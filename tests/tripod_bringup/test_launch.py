"""tripod-launch checks every parameter file before it starts a process (issue 25).

A broken YAML, an unknown key and a bad value in each shipped parameter file: exit 2, one
line naming the file, the line (or the key) and the rule, and no node started. The rules are
the nodes' own (their config dataclasses through `build_sections`, the controller's law
through `make_law`): each expected rule text below is what the node itself says. Then the
launcher's own small rules, without processes: which node --respawn restarts, and the exit
code of a run's end.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import tripod_bringup.launch.arguments as arguments
import tripod_bringup.launch.main as launch_main
import tripod_bringup.launch.param_files as param_files
import tripod_bringup.launch.planning as planning
import tripod_bringup.launch.processes as launch_processes
import tripod_bringup.launch.restarts as launch_restarts
from tests.conftest import next_domain_id

CONFIG = Path(__file__).resolve().parents[2] / "config"
# file -> (the controller a run with it uses, the bad value: (old text, new text, the key,
# the rule the node states))
BAD_VALUES = {
    "scenario.yaml": ("dhsmc", ("control_period_s: 0.002", "control_period_s: -0.002",
                                "scenario.control_period_s", "must be a finite number > 0")),
    "noise.yaml": ("dhsmc", ("position_std_rad: 1.0e-3", "position_std_rad: -1.0e-3",
                             "sensors.encoders.position_std_rad", "-0.001")),
    "estimator.yaml": ("dhsmc", ("alpha: 0.5", "alpha: 1.5", "alpha", "must be in (0, 1]")),
    "dhsmc.yaml": ("dhsmc", ("k1: [3.0,", "k1: [0.0,", "k1", "every value must be > 0")),
    "ismc.yaml": ("ismc", ("phi: [0.03,", "phi: [-0.03,", "phi", "every value must be > 0")),
    "id.yaml": ("id", ("kp: [625.0,", "kp: [625.0, 625.0,", "kp", "18 values")),
}
FAULTS = ("broken_yaml", "unknown_key", "bad_value")
UNKNOWN = "no_such_parameter"


def _broken(tmp_path: Path, name: str, fault: str) -> tuple[Path, int | None, str, str]:
    """A copy of config/ with one fault in ``name``: (its path, the line the message must
    name or None, the key it must name or "", a text of the rule)."""
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    path = cfg / name
    lines = path.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.strip() == "ros__parameters:")
    if fault == "broken_yaml":  # an unclosed flow sequence: the parser fails further down
        lines[at] = lines[at] + " [1.0,"
        expected = (None, "", "not valid YAML")
    elif fault == "unknown_key":
        lines.insert(at + 1, f"    {UNKNOWN}: 1.0")
        expected = (at + 2, UNKNOWN, "unknown parameter")
    else:
        old, new, key, rule = BAD_VALUES[name][1]
        i = next(i for i, ln in enumerate(lines) if old in ln)
        lines[i] = lines[i].replace(old, new, 1)
        expected = (i + 1, key, rule)
    path.write_text("\n".join(lines) + "\n")
    return (path, *expected)


def _children() -> set[str]:
    me = os.getpid()
    return {c for t in os.listdir(f"/proc/{me}/task")
            for c in Path(f"/proc/{me}/task/{t}/children").read_text().split()}


@pytest.mark.core  # no ROS node, no process
@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("name", sorted(BAD_VALUES))
def test_a_bad_parameter_file_stops_the_launcher_with_one_line_and_exit_2(
        tmp_path, capsys, name, fault):
    import rclpy
    path, line, key, rule = _broken(tmp_path, name, fault)
    before = _children()
    code = launch_main.main(["--config-dir", str(path.parent), "--controller", BAD_VALUES[name][0],
                        "--quiet"])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == "" and err.count("\n") == 1, err  # one line, nothing else
    assert err.startswith(f"tripod-launch: {path}:"), err  # the file, then where in it
    if line is not None:
        assert err.startswith(f"tripod-launch: {path}:{line}"), err
    else:  # a syntax error: line and column of the parser
        assert re.match(rf"tripod-launch: {re.escape(str(path))}:\d+:\d+: ", err), err
    if key:
        assert f"(key '{key}')" in err, err
    assert rule in err, err
    # no node started: no process, and not even the launcher's own ROS context
    assert _children() == before and not rclpy.ok()


@pytest.mark.core
def test_a_value_set_on_the_command_line_is_named_as_such(capsys):
    code = launch_main.main(["--config-dir", str(CONFIG), "--quiet",
                        "--set", "sim_node", "drives.command_timeout_s:=-1.0"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("tripod-launch: tripod-launch's own values for sim_node "
                          "(its options and --set) (key 'drives.command_timeout_s'): "
                          "sim_node: command_timeout_s must be a finite number > 0"), err


@pytest.mark.core
def test_a_terrain_set_for_the_simulator_is_the_start_of_every_loop_node():
    """Issue 28: the estimator and the controller start where the simulator puts the robot
    (`start_configuration` of the same terrain keys): a --set of one for one node reaches
    the three (a terrain given the plant alone started the filter on flat ground's legs);
    two different values for two nodes are refused, naming the key."""
    opts = arguments.parse_args(["--config-dir", str(CONFIG), "--set", "sim_node",
                              "scenario.terrain_heights_m:=[0.03, -0.03, 0.0]"])
    for node in ("sim_node", "estimator_node", "controller_node"):
        assert opts.set[node]["scenario.terrain_heights_m"] == [0.03, -0.03, 0.0], node
    assert "recorder_node" not in opts.set
    opts = arguments.parse_args(["--config-dir", str(CONFIG), "--set", "sim_node",
                              "drives.command_timeout_s:=0.02"])
    assert set(opts.set) == {"sim_node"}  # other keys stay the node's own
    with pytest.raises(SystemExit) as exc:
        arguments.parse_args(["--set", "sim_node", "scenario.slope_deg:=5.0",
                           "--set", "controller_node", "scenario.slope_deg:=0.0"])
    assert exc.value.code == 2


@pytest.mark.core
def test_numbers_are_read_as_rcl_reads_them(tmp_path):
    """1e-3 is a float to rcl (a node takes it) and a string to YAML 1.1: the launcher must
    not refuse a file its node accepts."""
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    noise = cfg / "noise.yaml"
    noise.write_text(noise.read_text().replace("position_std_rad: 1.0e-3",
                                               "position_std_rad: 1e-3"))
    p = planning.plan(arguments.parse_args(["--config-dir", str(cfg), "--quiet"]))
    param_files.check_parameter_files(p)  # no error
    assert planning.yaml.load("a: 1e-3", Loader=param_files._ParamsLoader) == {"a": 0.001}


def test_the_command_line_says_one_line_and_starts_no_node(tmp_path):
    """The executable as a user runs it: exit 2 at once, one line on stderr (a node that
    started would print its own lines there), nothing on stdout."""
    path, *_ = _broken(tmp_path, "dhsmc.yaml", "broken_yaml")
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, "-m", "tripod_bringup.launch.main", "--config-dir",
                           str(path.parent), "--quiet"], capture_output=True, text=True,
                          env=env, timeout=300)  # (a deadline against a hang only)
    assert done.returncode == 2, done.stderr
    assert done.stdout == "" and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith(f"tripod-launch: {path}:") and "not valid YAML" in done.stderr


@pytest.mark.core
def test_respawn_restarts_only_the_estimator_and_the_controller_and_at_most_the_limit():
    r = launch_restarts.Restarts(launch_restarts.RESPAWNABLE, limit=2)
    assert r.stop_reason("estimator_node", -9, wall_s=0.0) == ""  # restarted, counted
    assert r.stop_reason("estimator_node", -9, wall_s=1.0) == ""
    assert r.stop_reason("estimator_node", -9, wall_s=2.0) == \
        "estimator_node exited with -9 after 2 restarts"  # one that keeps dying stops the run
    assert r.stop_reason("sim_node", -9, wall_s=2.0) == \
        "sim_node exited with -9 (the simulator and the recorder are never restarted)"
    assert r.stop_reason("recorder_node", 1, wall_s=2.0).endswith("never restarted)")
    assert r.counts == {"estimator_node": 2}
    # the killed process may stay on the graph for the middleware's lease (20 s)
    assert r.recent(1.0 + launch_restarts.GHOST_S - 0.1) == {"estimator_node"}
    assert r.recent(1.0 + launch_restarts.GHOST_S + 0.1) == set()
    assert r.summary() == "[tripod-launch] restarts: controller_node 0, estimator_node 2"
    only = launch_restarts.Restarts(("controller_node",))  # --respawn controller_node
    assert only.stop_reason("estimator_node", -9, wall_s=0.0) == "estimator_node exited with -9"
    none = launch_restarts.Restarts()  # no --respawn: as before, any end stops the run
    assert none.stop_reason("sim_node", 1, wall_s=0.0) == "sim_node exited with 1"


@pytest.mark.core
@pytest.mark.parametrize("bad, failed, code", [
    ({}, "", 0), ({}, "interrupted", 130), ({"controller_node": -9}, "controller_node exited "
                                             "with -9", 1),
    ({"estimator_node": -15, "controller_node": 2}, "controller_node exited with 2", 2),
    ({"sim_node": 1}, "", 1)])
def test_exit_codes_as_the_readme_promises(bad, failed, code):
    # the case: a node refusing its parameters (2) while the others were stopped
    assert launch_processes.exit_code(bad, failed) == code


@pytest.mark.core
@pytest.mark.parametrize("argv, says", [
    (["--respawn", "sim_node"], "sim_node cannot be restarted"),
    (["--respawn", "--in-process"], "needs separate processes")])
def test_respawn_refuses_what_it_cannot_do(capsys, argv, says):
    with pytest.raises(SystemExit) as exc:
        arguments.parse_args(argv)
    assert exc.value.code == 2 and says in capsys.readouterr().err


@pytest.mark.core
def test_respawn_without_names_is_the_estimator_and_the_controller():
    assert arguments.parse_args(["--respawn"]).respawn == launch_restarts.RESPAWNABLE
    assert arguments.parse_args(["--respawn", "controller_node"]).respawn == ("controller_node",)
    assert arguments.parse_args([]).respawn == ()


@pytest.mark.core
def test_a_node_still_starting_when_the_run_stops_is_stopped_not_failed():
    """A process that dies of the launcher's own SIGTERM before its handler is installed (a
    node restarted near the end, a run stopped at once) stopped as asked: 0, not a failure
    (it made a run with --respawn exit 1: 'failed: estimator_node (exit -15)')."""
    starting = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    done = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    done.wait(timeout=60)
    assert launch_processes.stop({"estimator_node": starting, "controller_node": done}) == \
        {"estimator_node": 0, "controller_node": 3}  # (one that had ended keeps its code)
