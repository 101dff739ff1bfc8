"""The three nodes over real rclpy (issue 5): in-process lock-step runs, the multi-process
launcher, parameter files that switch or refuse the controller."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from tests.conftest import next_domain_id
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.nodes import build_nodes
from tripod_bringup.launch.planning import plan
from tripod_controller.laws import DhsmcLaw, IdLaw, IsmcLaw
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.spinning import make_executor

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
DURATION_S = 2.0
# The reference moves the base 45 mm diagonally by t = 1 s, the shock comes at 1.0 s and the
# load at 1.5 s. Measured (the in-process run is the ClosedLoop run bit for bit, below; seeds
# 0 and 3): x-y RMSE DHSMC 0.332 / 0.392 mm, ISMC 0.406 / 0.413, ID 1.971 / 1.995; peak DHSMC
# 0.948 / 1.001 mm, ISMC 1.033 / 0.971, ID 5.495 / 5.496. Bounds per law about 2x the larger
# (issue 26; was 5 mm and 12 mm for all): a law that lost its tuning, a fall (base z drops)
# or a diverging filter break them by far.
XY_RMSE_BOUND_M = {"dhsmc": 0.8e-3, "ismc": 0.85e-3, "id": 4.0e-3}
XY_PEAK_BOUND_M = {"dhsmc": 2.0e-3, "ismc": 2.1e-3, "id": 11e-3}
MIN_BASE_Z_M = 0.09  # stance 0.11 m: a fall ends below
# The in-process runs wait this long (wall) for each period's answer before the simulator
# holds the last command (config's 1 s): on a loaded machine (make test's two workers beside
# other work) one executor starved of the CPU for a second made a timeout once, and a held
# command changes the trajectory the bit-for-bit tests compare. A command that never comes
# still times out (counted, asserted zero below), and a run that stalls more than
# run_nodes' 60 s deadline fails; the wait is only against a hang, as every wall limit here.
LOCK_STEP_TIMEOUT = ("--set", "sim_node", "lock_step_timeout_s:=20.0")


class Probe:
    """Collects ground truth and reference by stamp."""

    def __init__(self, node):
        self.truth, self.ref = {}, {}
        node.create_subscription(JointState, topics.node_topic(topics.GROUND_TRUTH_STATE),
                                 self._on_truth, qos.STATE_QOS)
        node.create_subscription(JointState, topics.node_topic(topics.CONTROLLER_REFERENCE),
                                 self._on_ref, qos.STATE_QOS)

    def _on_truth(self, msg):
        a = conv.coordinates_from_msg(msg)
        self.truth[a.t_s] = np.concatenate([a.position, a.velocity])

    def _on_ref(self, msg):
        a = conv.coordinates_from_msg(msg)
        self.ref[a.t_s] = a.position

    def tracking(self):
        common = sorted(set(self.truth) & set(self.ref))
        e = np.array([self.truth[t][:2] - self.ref[t][:2] for t in common])
        z = np.array([self.truth[t][2] for t in common])
        return np.sqrt(np.mean(np.sum(e ** 2, axis=1))), np.max(np.linalg.norm(e, axis=1)), \
            z.min(), len(common)


def launch_args(controller="dhsmc", *extra):
    return parse_args(["--controller", controller, "--duration", str(DURATION_S),
                       "--config-dir", str(CONFIG), *extra])


def in_process_args(controller="dhsmc", *extra):
    """`launch_args` for a lock-step run in this process (LOCK_STEP_TIMEOUT)."""
    return launch_args(controller, *LOCK_STEP_TIMEOUT, *extra)


def run_nodes(ctx, args, inspect):
    """The nodes of launch ``args`` in one process with a `Probe`, spun to the run's end;
    (probe, ``inspect(nodes)`` taken before they are destroyed, the Simulation)."""
    nodes = build_nodes(plan(args).args, context=ctx)
    probe_node = rclpy.create_node("probe", context=ctx)
    probe = Probe(probe_node)
    ex = make_executor(ctx)
    for n in (*nodes.values(), probe_node):
        ex.add_node(n)
    sim = nodes["sim_node"].sim
    try:
        deadline = time.monotonic() + 60.0
        while not sim.finished and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        for _ in range(20):  # deliver the last ground truth and reference messages
            ex.spin_once(timeout_sec=0.01)
        seen = inspect(nodes)
    finally:
        for n in (*nodes.values(), probe_node):
            ex.remove_node(n)
            n.destroy_node()
    assert sim.finished, f"the run stalled at t = {sim.t_s:.3f} s"
    return probe, seen, sim


def run_in_process(ctx, controller="dhsmc", seed=0):
    return run_nodes(ctx, in_process_args(controller, "--seed", str(seed)),
                     lambda nodes: type(nodes["controller_node"].ctrl.law))


@pytest.mark.parametrize("controller, law", [("dhsmc", DhsmcLaw), ("ismc", IsmcLaw),
                                             ("id", IdLaw)])
def test_in_process_lock_step_tracks(ros_context, controller, law):
    probe, used, sim = run_in_process(ros_context, controller)
    assert used is law  # the parameter file chose the law
    rmse, peak, zmin, n = probe.tracking()
    assert n >= DURATION_S * 500 * 0.99  # every period answered (500 Hz)
    assert sim.counters.lock_step_timeouts == 0
    assert rmse < XY_RMSE_BOUND_M[controller] and peak < XY_PEAK_BOUND_M[controller], \
        (rmse, peak)
    assert zmin > MIN_BASE_Z_M


@pytest.fixture(scope="module")
def seed_3_runs():
    """Two in-process DHSMC runs of seed 3, each in a fresh Context on a fresh domain: the true
    state by stamp of each. The two tests below check different properties of the same pair
    (one run made twice is bit-identical; the first is the `ClosedLoop` run), so the pair is
    made once."""
    def run():
        ctx = rclpy.Context()
        domain = next_domain_id()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            probe, _, _ = run_in_process(ctx, "dhsmc", seed=3)
        finally:
            rclpy.try_shutdown(context=ctx)
        return probe.truth

    return run(), run()


def test_lock_step_runs_are_bit_identical(seed_3_runs):
    a, b = seed_3_runs
    assert sorted(a) == sorted(b) and len(a) >= DURATION_S * 500
    for t in a:
        assert np.array_equal(a[t], b[t]), f"ground truth differs at t = {t}"


def test_the_pure_closed_loop_is_the_in_process_ros_run_bit_for_bit(seed_3_runs):
    """Issue 10: `ClosedLoop` runs the nodes' cores in their lock-step order, and every value
    crosses a topic unchanged (float64 arrays, whole-nanosecond stamps): with the same
    parameter files and seed the true trajectory is the same, bit for bit, period by
    period, whatever the start-up re-sends and the executor did in the ROS run."""
    from tripod_estimator.config import EstimatorConfig
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_scenario import SensorSpec, load_scenario
    truth = seed_3_runs[0]  # the in-process ROS run (its repeat is the test above's)
    loop = ClosedLoop(load_scenario(CONFIG / "scenario.yaml"), controller="dhsmc",
                      law_params=CONFIG / "dhsmc.yaml", estimator="ukf",
                      estimator_config=EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"),
                      sensors=SensorSpec.from_yaml(CONFIG / "noise.yaml"), seed=3)
    log = loop.run(DURATION_S)
    assert len(log["t"]) == DURATION_S * 500 and sorted(truth)[:len(log["t"])] == \
        list(log["t"])
    for k, t in enumerate(log["t"]):
        assert np.array_equal(truth[t], np.concatenate([log["q"][k], log["qd"][k]])), \
            f"the trajectories part at t = {t}"


def test_multi_process_launch_tracks_and_exits_cleanly(ros_context, tmp_path):
    # the probe joins the run in its namespace (a run's own one by default, issue 18); no
    # simulator can be there before the run's, so the launcher need not wait to look
    mcap = tmp_path / "run.mcap"
    probe_node = rclpy.create_node("probe", namespace="/tracked", context=ros_context)
    probe = Probe(probe_node)
    ex = make_executor(ros_context)
    ex.add_node(probe_node)
    env = dict(os.environ)  # the launcher inherits this test's domain id
    proc = subprocess.Popen(
        [sys.executable, "-m", "tripod_bringup.launch.main", "--duration", str(DURATION_S),
         "--config-dir", str(CONFIG), "--quiet", "--namespace", "/tracked",
         "--discovery-wait", "0", "--record", str(mcap),
         # t = 0 held for the probe too: the launcher starts every process at once and the
         # start hold waits for the recorder only (under load a run began before the probe
         # was matched, which then saw 354 of 1000 periods)
         "--set", "sim_node", "start_wait_nodes:=[recorder_node, probe]"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 150.0
    while proc.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    if proc.poll() is None:
        proc.kill()
    out, err = proc.communicate(timeout=30)
    probe_node.destroy_node()
    assert proc.returncode == 0, err[-2000:]
    rmse, peak, zmin, n = probe.tracking()
    # The probe joins by discovery while the run starts; it must still see most of it.
    assert n > DURATION_S * 500 * 0.5
    # (the lock-step run is seed 0's; seen from 1.0 s on only, its RMSE is 0.458 mm: within
    # the bound, which is 1.75x that)
    assert rmse < XY_RMSE_BOUND_M["dhsmc"] and peak < XY_PEAK_BOUND_M["dhsmc"], (rmse, peak)
    assert zmin > MIN_BASE_Z_M
    # The recording holds the run from t = 0 (the simulator held it until the recorder had
    # matched the true state) and every period of it (the publishers' deep history), and the
    # recorder saw no gap in any publisher's sequence numbers.
    from tripod_bringup.recording.mcap_file import RECORDER_METADATA, open_recording
    rec = open_recording(mcap)
    truth = sorted({m.publish_time_ns for m in rec.messages
                    if m.topic == topics.GROUND_TRUTH_STATE})
    periods = round(DURATION_S * 500)
    assert truth[0] == 0 and len(truth) == periods + 1, (truth[:3], len(truth))
    drops = {k: v for k, v in rec.metadata[RECORDER_METADATA].items() if k.startswith("dropped")}
    assert drops and all(v == "0" for v in drops.values()), drops


def node_exit(module, *ros_args):
    return subprocess.run([sys.executable, "-m", module, "--ros-args", *ros_args],
                          capture_output=True, text=True, timeout=60)


def test_unknown_controller_name_refuses_to_start(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller_node:\n  ros__parameters:\n    controller: pid\n")
    r = node_exit("tripod_controller.controller_node", "--params-file", str(bad))
    assert r.returncode == 2
    assert "controller must be one of" in r.stderr and "'pid'" in r.stderr


def test_wrong_length_gain_array_refuses_to_start(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller_node:\n  ros__parameters:\n    controller: dhsmc\n"
                   "    k1: [1.0, 2.0, 3.0]\n")
    r = node_exit("tripod_controller.controller_node", "--params-file", str(bad))
    assert r.returncode == 2
    assert "k1" in r.stderr and "18" in r.stderr


def test_switching_the_parameter_file_switches_the_law(ros_context):
    for name, law in (("ismc", IsmcLaw), ("id", IdLaw), ("dhsmc", DhsmcLaw)):
        args = plan(launch_args(name)).args
        node = build_nodes({"controller_node": args["controller_node"]},
                           context=ros_context)["controller_node"]
        try:
            assert type(node.ctrl.law) is law
            assert node.get_parameter("controller").value == name
        finally:
            node.destroy_node()


def test_on_rough_terrain_every_node_starts_where_the_plant_stands_and_the_run_is_closed_loop(
        ros_context, tmp_path):
    """Issue 28: the terrain keys of scenario.yaml reach every node alike. The simulator
    builds the plant's ground from them; the estimator and the controller only the start
    configuration (`start_configuration` on their nominal model: the base where the world
    frame is, the legs as the encoders read them at rest), never the plant's ground. The
    three start configurations are one, bit for bit; the estimator learns the foot heights
    (36 states) from that start; and the in-process run is the `ClosedLoop` run bit for bit
    there too (0.5 s, seed 3: the same comparison as on flat ground above)."""
    import shutil

    import yaml

    from tripod_estimator.config import EstimatorConfig
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_scenario import SensorSpec, load_scenario
    config = tmp_path / "config"
    shutil.copytree(CONFIG, config)
    doc = yaml.safe_load((config / "scenario.yaml").read_text())
    doc["/**"]["ros__parameters"]["scenario"]["terrain_heights_m"] = [0.03, -0.03, 0.0]
    (config / "scenario.yaml").write_text(yaml.safe_dump(doc))
    seconds = 0.5
    args = parse_args(["--controller", "dhsmc", "--duration", str(seconds), "--config-dir",
                       str(config), "--seed", "3", *LOCK_STEP_TIMEOUT])
    probe, (starts, learns), _ = run_nodes(ros_context, args, lambda nodes: (
        {"sim": nodes["sim_node"].sim.q_start, "estimator": nodes["estimator_node"].stream.q0,
         "controller": nodes["controller_node"].ctrl.reference.q0},
        nodes["estimator_node"].ukf.learns_foot_heights))
    scenario = load_scenario(config / "scenario.yaml")
    assert scenario.terrain_heights_m == (0.03, -0.03, 0.0)
    from tripod_description import RobotModel
    keyframe = RobotModel.load().stance_q()  # flat ground's start: the rough one's legs differ
    assert np.abs(starts["sim"][6:15] - keyframe[6:15]).max() > 0.05
    for name, q0 in starts.items():
        assert np.array_equal(q0, starts["sim"]), f"{name} starts elsewhere"
    assert learns
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=config / "dhsmc.yaml",
                      estimator="ukf",
                      estimator_config=EstimatorConfig.from_yaml(config / "estimator.yaml"),
                      sensors=SensorSpec.from_yaml(config / "noise.yaml"), seed=3)
    assert np.array_equal(loop.sim.q_start, starts["sim"])
    log = loop.run(seconds)
    assert len(log["t"]) == seconds * 500 and sorted(probe.truth)[:len(log["t"])] == \
        list(log["t"])
    for k, t in enumerate(log["t"]):
        assert np.array_equal(probe.truth[t], np.concatenate([log["q"][k], log["qd"][k]])), \
            f"the trajectories part at t = {t}"
