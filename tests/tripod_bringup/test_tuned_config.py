"""config/tuned/ (issue 27, item 3): the tuned gains as a whole config set, taken as it is by
every node, by `tripod-launch --config-dir` and by the sweep.

- every file the launcher hands each node from config/tuned passes that node's own
  validation (its config dataclasses through `build_sections`, the law's through
  `load_law_params`), for every law;
- the nodes start on it, in-process with real rclpy: the simulator, the estimator and a
  controller_node per law, whose law runs exactly the file's gains;
- the sweep's base from config/tuned carries the same gains; the other files are the
  shipped ones (links), so a tuned run differs from a hand-tuned one in the gains only;
- the files say what eq. 8 needs and it holds: K1 (DHSMC) and K (ISMC) are kappa x eq. 8's
  epsilon of the legs' disturbance, kappa > 1.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import tripod_bringup.launch.arguments as arguments
import tripod_bringup.launch.planning as planning
from tripod_bringup.sweep.grid import SweepBase
from tripod_common.params import ROS_BUILTIN_PARAMETERS, build_sections, read_params
from tripod_controller.gain_condition import LEG_JOINTS, epsilon, switching_gain, violations
from tripod_controller.laws import CONTROLLERS, load_law_params
from tripod_scenario import ScenarioConfig, load_scenario

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
TUNED = CONFIG / "tuned"
WAIT_S = 60.0  # only against a hang


def _merged(files, node):
    """The parameters a node gets from its --params-file list, later files winning (rcl)."""
    out = {}
    for f in files:
        out.update(read_params(f, node))
    return out


def _files(args):
    return [a for prev, a in zip(args, args[1:]) if prev == "--params-file"]


@pytest.mark.parametrize("law", CONTROLLERS)
def test_every_node_validates_what_the_launcher_gives_it_from_config_tuned(law):
    from tripod_controller.config import node_parameters
    from tripod_estimator.estimator_node import SECTIONS as ESTIMATOR
    from tripod_sim.sim_node import SECTIONS as SIM
    plan = planning.plan(arguments.parse_args(["--quiet", "--config-dir", str(TUNED),
                                          "--controller", law]))
    for node, sections in (("sim_node", SIM), ("estimator_node", ESTIMATOR)):
        given = _merged(_files(plan.args[node]), node)
        given = {k: v for k, v in given.items() if k not in ROS_BUILTIN_PARAMETERS}
        build_sections(node, sections, given)  # raises ParameterError on any bad value
    given = _merged(_files(plan.args["controller_node"]), "controller_node")
    cfg, _, node_law = node_parameters("controller_node", given)  # the node's own split
    assert cfg.controller == law
    _same(node_law.cfg, load_law_params(TUNED / f"{law}.yaml", controller=law))


@pytest.mark.parametrize("law", CONTROLLERS)
def test_the_sweep_takes_config_tuned_and_only_the_gains_differ(law):
    tuned = SweepBase.from_config_dir(TUNED)
    shipped = SweepBase.from_config_dir(CONFIG)
    assert tuned.scenario == shipped.scenario and tuned.sensors == shipped.sensors
    _same(dict(tuned.law_params)[law], load_law_params(TUNED / f"{law}.yaml", controller=law))
    assert load_scenario(TUNED / "scenario.yaml") == load_scenario(CONFIG / "scenario.yaml")


@pytest.mark.parametrize("law", ["dhsmc", "ismc"])
def test_the_switching_gain_is_kappa_times_eq_8s_epsilon_and_kappa_exceeds_1(law):
    cfg = load_law_params(TUNED / f"{law}.yaml", controller=law)
    text = (TUNED / f"{law}.yaml").read_text()
    kappa = float(re.search(r"kappa = ([0-9.]+)", text).group(1))
    eps = epsilon(ScenarioConfig(), LEG_JOINTS).envelope
    _, gain = switching_gain(cfg)
    # the file's arrays are kappa x eps to the last digit; the header prints kappa to 6
    np.testing.assert_allclose(gain / eps, kappa, rtol=1e-5)
    assert kappa > 1.0 and violations(gain, eps) == []
    assert "eq. 8 holds for a disturbance up to" in text


def test_the_nodes_start_on_config_tuned(ros_context):
    """The simulator, the estimator and one controller_node per law, in-process: each takes
    the files tripod-launch gives it from config/tuned and runs the file's gains."""
    from tests.faults_support import Pipeline, node_args
    for law in CONTROLLERS:
        nodes = ("sim_node", "estimator_node", "controller_node") if law == CONTROLLERS[0] \
            else ("controller_node",)
        pipe = Pipeline(ros_context, node_args("--config-dir", str(TUNED), "--controller", law,
                                               nodes=nodes))
        try:
            ctrl = pipe.nodes["controller_node"]
            _same(ctrl.ctrl.law.cfg, load_law_params(TUNED / f"{law}.yaml", controller=law))
        finally:
            pipe.close()


def _same(a, b):
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)),
                                      err_msg=name)
