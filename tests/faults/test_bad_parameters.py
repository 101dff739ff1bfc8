"""Issue 7, case 6: each node executable refuses a bad parameter set at start.

Every case runs the executable the way ``ros2 run`` does (``python -m <module> --ros-args ...``)
under ``timeout``; it must exit non-zero (2: refused its parameters) within the timeout,
print no traceback, and print a message naming the parameter and the rule. The processes of
all cases start together (each spends ~2 s importing and loading the model), so the module
costs about as much as its slowest case. Every node, recorder and player included, refuses a
parameter of the wrong type.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import next_domain_id

CONFIG = Path(__file__).resolve().parents[2] / "config"
SIM = "tripod_sim.sim_node"
EST = "tripod_estimator.estimator_node"
CTRL = "tripod_controller.controller_node"
REC = "tripod_bringup.recording.recorder_node"
PLAY = "tripod_bringup.recording.player_node"
DHSMC = ["--params-file", str(CONFIG / "dhsmc.yaml")]
MISSING = "/nonexistent/tripod_params.yaml"
NOWHERE = "/nonexistent/tripod.mcap"  # had a node accepted its parameters, it would fail on this

# id: (module, ROS arguments, texts the message must contain: the parameter, the rule)
CASES = {
    "controller_unknown_name": (CTRL, [*DHSMC, "-p", "controller:=pid"],
                                ["controller", "must be one of", "pid"]),
    "controller_zero_gain": (CTRL, [*DHSMC, "-p", "k1:=0.0"], ["k1", "> 0"]),
    "controller_negative_gain": (CTRL, [*DHSMC, "-p", "k2:=-1.0"], ["k2", "> 0"]),
    "controller_zero_exponent": (CTRL, [*DHSMC, "-p", "q:=0"], ["q must be a positive odd"]),
    "controller_wrong_length": (CTRL, [*DHSMC, "-p", "lambda_:=[25.0, 25.0]"],
                                ["lambda_", "18 values", "(2,)"]),
    "controller_unknown_parameter": (CTRL, [*DHSMC, "-p", "lamda:=25.0"],
                                     ["unknown parameter", "lamda"]),
    "controller_stale_timeout": (CTRL, [*DHSMC, "-p", "stale_timeout_s:=0.0"],
                                 ["stale_timeout_s", "> 0"]),
    "controller_missing_file": (CTRL, ["--params-file", MISSING], [MISSING]),
    "sim_negative_period": (SIM, ["-p", "scenario.control_period_s:=-0.002"],
                            ["control_period_s", "> 0"]),
    "sim_unknown_parameter": (SIM, ["-p", "sead:=3"], ["unknown parameter", "sead"]),
    "sim_wrong_type": (SIM, ["-p", "lock_step:=3"], ["lock_step", "true or false"]),
    "sim_missing_file": (SIM, ["--params-file", MISSING], [MISSING]),
    "estimator_zero_noise": (EST, ["-p", "q_arm_rad:=0.0"], ["q_arm_rad", "> 0"]),
    "estimator_negative_r": (EST, ["-p", "r_encoder_position_rad:=-1.0"],
                             ["r_encoder_position_rad", ">= 0"]),
    "estimator_unknown_parameter": (EST, ["-p", "use_imus:=true"],
                                    ["unknown parameter", "use_imus"]),
    "estimator_missing_file": (EST, ["--params-file", MISSING], [MISSING]),
    # wrong types for every node (issue 17), not only the simulator
    "estimator_wrong_type": (EST, ["-p", "enabled:=3"], ["enabled", "true or false"]),
    "controller_wrong_type": (CTRL, [*DHSMC, "-p", "stale_timeout_s:=fast"],
                              ["stale_timeout_s", "must be a number"]),
    "controller_gain_string": (CTRL, [*DHSMC, "-p", "k1:=fast"], ["k1", "expected a number"]),
    # a boolean is no gain (numpy would take true for 1.0)
    "controller_gain_boolean": (CTRL, [*DHSMC, "-p", "k2:=true"], ["k2", "expected a number"]),
    "recorder_wrong_type": (REC, ["-p", f"output:={NOWHERE}", "-p", "flush_period_s:=fast"],
                            ["flush_period_s", "must be a number"]),
    "player_wrong_type": (PLAY, ["-p", f"file:={NOWHERE}", "-p", "rate:=fast"],
                          ["rate", "must be a number"]),
}
# A refusing node exits in ~2 s; 22 start at once, so on a loaded 2-core machine a minute
# was seen not to be enough: the deadline is only against a node that runs instead.
START_TIMEOUT_S = 600


@pytest.fixture(scope="module")
def outcomes():
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    procs = {
        case: subprocess.Popen(
            ["timeout", "-s", "KILL", str(START_TIMEOUT_S), sys.executable, "-m", module,
             "--ros-args", *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        for case, (module, args, _) in CASES.items()}
    return {case: (p.wait(), p.communicate()[0]) for case, p in procs.items()}


@pytest.mark.parametrize("case", CASES)
def test_node_refuses_to_start_naming_the_parameter_and_rule(outcomes, case):
    code, output = outcomes[case]
    # 137: killed by timeout, i.e. the node started and ran instead of refusing
    assert code == 2, f"exit {code}:\n{output}"
    assert "Traceback" not in output, output
    errors = "\n".join(line for line in output.splitlines() if "ERROR" in line)
    for text in CASES[case][2]:
        assert text in errors, f"{text!r} not in:\n{output}"
