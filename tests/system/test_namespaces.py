"""Two runs on one machine never mix (issue 18): namespaces, isolation by default, a second
simulator detected. Pure rules first, then nodes in-process over real rclpy, then
tripod-launch processes (two runs at once; two runs forced into one namespace)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

import tripod_bringup.analysis.run_data as an
import tripod_bringup.launch.arguments as launch_arguments
import tripod_bringup.launch.planning as planning
from tests.conftest import next_domain_id
from tests.harness import spin_until
from tests.tripod_bringup.test_analysis import bump, write_run
from tripod_bringup.launch.nodes import build_nodes
from tripod_bringup.recording.mcap_file import RecordingError, open_recording
from tripod_bringup.recording.player import playback
from tripod_bringup.recording.recorder import ChannelSpec, McapRecordingWriter
from tripod_controller.laws import DhsmcLaw
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.graph import EXIT_SECOND_RUN
from tripod_runtime.sources import SecondSimulator, SecondSource, node_fqn, second_sources
from tripod_runtime.spinning import make_executor
from tripod_sim.sim_node import SimNode

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
LAUNCH_TIMEOUT_S = 300.0  # a lock-step run of 1 s sim, two at once on 2 loaded cores




# --- pure: names, the namespace of a run, what a second source looks like --------------------

def test_node_topics_are_relative_except_the_clock():
    assert topics.node_topic(topics.JOINT_STATES) == "joint_states"
    assert topics.node_topic(topics.CONTROLLER_EFFORT_COMMANDS) == "controller/effort_commands"
    assert topics.node_topic(topics.CLOCK) == "/clock"  # rclpy's TimeSource: see topics
    assert topics.in_namespace("/run1", topics.IMU) == "/run1/imu"
    assert topics.in_namespace("/", topics.IMU) == "/imu"


def test_split_namespace_finds_the_contract_topic_under_any_namespace():
    split = topics.split_namespace
    assert split("/joint_states") == ("/", "/joint_states")
    assert split("/run1/joint_states") == ("/run1", "/joint_states")
    assert split("/a/b/ground_truth/state") == ("/a/b", "/ground_truth/state")
    # the longest contract name wins; a name that merely ends alike is not the topic
    assert split("/run1/controller/reference") == ("/run1", "/controller/reference")
    assert split("/run1/my_joint_states") is None
    assert split("/tripod/base_error") is None


def test_run_namespace_option_then_environment_then_a_fresh_one():
    fresh = iter(["/tripod_1_1", "/tripod_1_2"]).__next__
    assert planning.run_namespace("run1", {"TRIPOD_NAMESPACE": "/env"}, fresh) == ("/run1", True)
    assert planning.run_namespace(None, {"TRIPOD_NAMESPACE": "env"}, fresh) == ("/env", True)
    assert planning.run_namespace("/", {}, fresh) == ("/", True)  # the root, on purpose
    assert planning.run_namespace(None, {"TRIPOD_NAMESPACE": ""}, fresh) == ("/tripod_1_1", False)
    assert planning.run_namespace(None, {}, fresh) == ("/tripod_1_2", False)
    for bad in ("1run", "/a-b", "/a/"):
        with pytest.raises(ValueError, match="namespace"):
            planning.run_namespace(bad, {}, fresh)
    a, b = planning.fresh_namespace(), planning.fresh_namespace()
    assert a != b and a.startswith(f"/tripod_{os.getpid()}_")
    planning.namespace_argument(a)  # a valid ROS namespace


def test_second_sources_names_the_topic_the_producer_and_the_nodes():
    observed = {topics.CLOCK: ("/run1/clock", ["/run1/sim_node", "/run1/sim_node"]),
                topics.IMU: ("/run1/imu", ["/run1/sim_node"]),
                topics.ESTIMATOR_STATE: ("/run1/estimator/state", [])}
    found = second_sources(observed)
    assert found == [SecondSource(topics.CLOCK, "/run1/clock",
                                  ("/run1/sim_node", "/run1/sim_node"))]
    assert str(found[0]) == ("a second simulator: 2 publishers on /run1/clock "
                             "(/run1/sim_node, /run1/sim_node)")
    assert "a second controller" in str(second_sources(
        {topics.CONTROLLER_EFFORT_COMMANDS: ("/c", ["/a", "/b"])})[0])
    assert second_sources({t: (t, ["/x"]) for t in topics.PRODUCERS}) == []
    assert node_fqn("sim_node", "/") == "/sim_node"
    assert node_fqn("_NODE_NAME_UNKNOWN_", "_NODE_NAMESPACE_UNKNOWN_") == "a node not yet named"
    text = str(SecondSimulator("/run1/clock", ["/run1/sim_node"]))
    assert "already publishes /run1/clock (/run1/sim_node)" in text and "refuses" in text


def test_plan_puts_every_node_in_the_namespace_and_refuses_bare_node_sections(tmp_path):
    opts = launch_arguments.parse_args(["--config-dir", str(CONFIG),
                                        "--record", str(tmp_path / "r.mcap"),
                                        "--namespace", "run1"])
    for name, args in planning.plan(opts).args.items():
        assert args[:3] == ["--ros-args", "-r", "__ns:=/run1"], name
    assert all("__ns:=" not in " ".join(a) for a in planning.plan(
        launch_arguments.parse_args(["--config-dir", str(CONFIG)])).args.values())
    # rcl gives a bare "controller_node:" section to the root namespace's node only: refused
    cfg = tmp_path / "config"
    cfg.mkdir()
    for f in CONFIG.glob("*.yaml"):
        (cfg / f.name).write_text(f.read_text())
    (cfg / "dhsmc.yaml").write_text("controller_node:\n  ros__parameters:\n    controller: dhsmc\n")
    bare = launch_arguments.parse_args(["--config-dir", str(cfg), "--namespace", "run1"])
    with pytest.raises(ValueError, match=r"'/\*\*/controller_node:'"):
        planning.plan(bare)
    # the root
    planning.plan(launch_arguments.parse_args(["--config-dir", str(cfg), "--namespace", "/"]))


# --- recordings of a namespaced run ----------------------------------------------------------

def _renamed_copy(src: Path, dst: Path, namespace: str) -> Path:
    """``src`` with every channel under ``namespace`` (as rosbag2 would record that run) and
    no namespace in its run information."""
    rec = open_recording(src)
    specs = [ChannelSpec(namespace + c.topic, rec.schemas[c.schema_id].name,
                         bytes(rec.schemas[c.schema_id].data),
                         c.metadata["offered_qos_profiles"]) for c in rec.channels.values()]
    with McapRecordingWriter(dst, specs, run_info=rec.run_info, compression="none") as w:
        for m in rec.messages:
            w.write(namespace + m.topic, m.data, log_time_ns=m.log_time_ns,
                    publish_time_ns=m.publish_time_ns)
    return dst


def test_analysis_and_player_strip_the_run_namespace(tmp_path, robot):
    plain = write_run(tmp_path / "plain.mcap", robot, bump).path
    spaced = _renamed_copy(plain, tmp_path / "spaced.mcap", "/run7")
    rec = open_recording(spaced)
    assert rec.topics.keys() >= {"/run7/ground_truth/state", "/run7/clock"}
    assert rec.namespace == "/run7" and open_recording(plain).namespace == "/"
    a, b = an.load_file(plain, "run"), an.load_file(spaced, "run")
    assert b.run_info["namespace"] == "/run7"
    ma, mb = an.compute_metrics(a, robot), an.compute_metrics(b, robot)
    assert {k: v for k, v in mb.items()} == pytest.approx(ma, nan_ok=True)
    out = playback(rec, topics=[topics.JOINT_STATES], remap={topics.JOINT_STATES: "/x"})
    assert out and {o.topic for o in out} == {"/x"}
    assert {o.topic for o in playback(rec)} == set(open_recording(plain).topics)
    # two runs in one file: which one would be analyzed? refused, naming both
    with McapRecordingWriter(tmp_path / "two.mcap", [
            ChannelSpec(ns + topics.CLOCK, "rosgraph_msgs/msg/Clock", b"", "")
            for ns in ("/a", "/b")], compression="none") as two:
        for ns in ("/a", "/b"):
            two.write(ns + topics.CLOCK, b"\0" * 12, log_time_ns=1, publish_time_ns=1)
    with pytest.raises(RecordingError, match=r"\['/a', '/b'\]"):
        open_recording(tmp_path / "two.mcap").contract_topics()


# --- nodes in-process --------------------------------------------------------------------------

def _endpoints(node: Node) -> set[str]:
    """Topic names of the node's publishers and subscriptions, rclpy's own left out."""
    names = {e.topic_name for e in (*node.publishers, *node.subscriptions)}
    return names - {"/rosout", "/parameter_events"}


def test_plain_ns_remap_puts_every_topic_and_the_clock_under_the_namespace(ros_context):
    # the launcher's arguments without its namespace, plus nothing but -r __ns:=/iso
    args = {n: a + ["-r", "__ns:=/iso"] for n, a in planning.plan(launch_arguments.parse_args(
        ["--config-dir", str(CONFIG), "--duration", "0.1"])).args.items()}
    nodes = build_nodes(args, context=ros_context)
    inside = rclpy.create_node("probe", namespace="/iso", context=ros_context)
    outside = rclpy.create_node("probe", context=ros_context)
    seen = {"inside": 0, "outside": 0}
    for who, n in (("inside", inside), ("outside", outside)):
        n.create_subscription(JointState, topics.node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                              lambda m, who=who: seen.__setitem__(who, seen[who] + 1),
                              qos.COMMAND_QOS)
    ex = make_executor(ros_context)
    for n in (*nodes.values(), inside, outside):
        ex.add_node(n)
    try:
        for name, n in nodes.items():
            assert n.get_namespace() == "/iso"
            assert all(t.startswith("/iso/") for t in _endpoints(n)), (name, _endpoints(n))
        for name in ("estimator_node", "controller_node"):  # rclpy's TimeSource, guarded
            clock = [s for s in nodes[name].subscriptions if s.topic_name == "/iso/clock"]
            assert clock and getattr(clock[0].callback, "tripod_guarded", False), name
            assert nodes[name].get_clock().ros_time_is_active  # use_sim_time from /**/NAME
        assert type(nodes["controller_node"].ctrl.law) is DhsmcLaw
        assert spin_until(ex, lambda: nodes["sim_node"].sim.finished)
        assert nodes["estimator_node"].get_clock().now().nanoseconds >= 90_000_000
        assert seen["inside"] >= 40 and seen["outside"] == 0  # 50 periods in 0.1 s
    finally:
        for n in (*nodes.values(), inside, outside):
            ex.remove_node(n)
            n.destroy_node()


def test_a_nodes_clock_follows_its_namespace_unless_the_user_remaps_it(ros_context):
    from rclpy.parameter import Parameter

    from tripod_runtime.parameters import node_options
    from tripod_runtime.process import _ros_arguments
    sim_time = [Parameter("use_sim_time", value=True)]

    def clock_of(*rules):
        node = Node("n", **node_options(cli_args=["--ros-args", "-r", "__ns:=/a", *rules],
                                        context=ros_context, parameter_overrides=sim_time))
        try:
            return [s.topic_name for s in node.subscriptions if s.topic_name.endswith("clock")]
        finally:
            node.destroy_node()

    assert clock_of() == ["/a/clock"]
    assert clock_of("-r", "/clock:=/b/clock") == ["/b/clock"]  # the user's rule comes first
    # run() hands a process's ROS arguments to its node as the node's own: same order
    assert _ros_arguments(["tripod-sim", "x", "--ros-args", "-r", "/clock:=/b/clock"]) == \
        ["--ros-args", "-r", "/clock:=/b/clock"]
    assert _ros_arguments(["tripod-sim"]) == []


def test_simulator_refuses_to_start_where_another_publishes_the_clock(ros_context):
    other = rclpy.create_node("other_sim", namespace="/busy", context=ros_context)
    other.create_publisher(Clock, topics.in_namespace("/busy", topics.CLOCK), qos.CLOCK_QOS)
    try:
        with pytest.raises(SecondSimulator) as refused:
            SimNode(context=ros_context, cli_args=[
                "--ros-args", "-r", "__ns:=/busy", "-p", "graph.discovery_wait_s:=30.0"])
        assert refused.value.clock == "/busy/clock"
        assert refused.value.publishers == ("/busy/other_sim",)
        # elsewhere it starts, and publishes its clock there
        sim = SimNode(context=ros_context, cli_args=[
            "--ros-args", "-r", "__ns:=/free", "-p", "graph.discovery_wait_s:=0.0"])
        assert "/free/clock" in _endpoints(sim)
        sim.destroy_node()
    finally:
        other.destroy_node()


def test_every_node_reports_a_second_simulator_on_diagnostics(ros_context):
    args = planning.plan(launch_arguments.parse_args(["--config-dir", str(CONFIG),
                                                      "--namespace", "/dup", "--set", "sim_node",
                                                      "diagnostics_period_s:=0.25"]))
    nodes = build_nodes(args.args, context=ros_context)
    # a second simulator's clock appears after the run started (it slipped past the checks)
    impostor = rclpy.create_node("impostor", namespace="/dup", context=ros_context)
    impostor.create_publisher(Clock, topics.in_namespace("/dup", topics.CLOCK), qos.CLOCK_QOS)
    errors = {}  # status name -> its values, from a message at level ERROR

    def on_diagnostics(msg):
        values = conv.counters_from_msg(msg)
        errors.update({s.name: values[s.name] for s in msg.status
                       if s.level == bytes([conv.DIAG_ERROR])})

    impostor.create_subscription(DiagnosticArray, topics.node_topic(topics.DIAGNOSTICS),
                                 on_diagnostics, qos.DIAGNOSTICS_QOS)
    statuses = ("tripod_sim", "tripod_estimator", "tripod_controller")
    ex = make_executor(ros_context)
    for n in (*nodes.values(), impostor):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: all(s in errors for s in statuses)), errors.keys()
    finally:
        for n in (*nodes.values(), impostor):
            ex.remove_node(n)
            n.destroy_node()
    for s in statuses:
        values = errors[s]
        assert values["source_conflicts"] >= 1 and values["publishers /clock"] == 2, values
        assert values["source_conflict"] == ("a second simulator: 2 publishers on /dup/clock "
                                             "(/dup/impostor, /dup/sim_node)")


# --- tripod-launch processes --------------------------------------------------------------------

def _launch(*args: str, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tripod_bringup.launch.main", "--config-dir",
                             str(CONFIG), "--quiet", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=LAUNCH_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return proc.returncode, err


def _own_env() -> dict:
    """The user's environment on a domain of this test's own; no TRIPOD_NAMESPACE."""
    env = {k: v for k, v in os.environ.items() if k != planning.NAMESPACE_ENV}
    return dict(env, ROS_DOMAIN_ID=str(next_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def _diagnostics(path: Path) -> list[dict]:
    rec = open_recording(path)
    return [v for m in rec.select([topics.DIAGNOSTICS])
            for v in conv.counters_from_msg(deserialize_message(m.data, DiagnosticArray)).values()]


RUN_A = ("--controller", "dhsmc", "--seed", "0", "--duration", "1.0")
RUN_B = ("--controller", "id", "--seed", "1", "--duration", "1.0")
OVERLAP_DURATION = "2.0"  # sim s of each of the two runs at once (started together)
# Cross-process reproducibility: across processes an IMU (or base pose) sample can reach the
# estimator after the /joint_states of its period and is then used one period later, so two
# lock-step runs of one seed are mostly bit-identical but now and then differ a little. Solo
# runs of RUN_A measured here: up to 0.028 mm apart in the base x-y, 1.4 mrad in a joint; over
# the same samples their metrics differ by 0.007 mm (base x-y RMSE), 0.001 mm (max error),
# 0.0005 deg (arm RMSE), 0.013 N m (torque RMS: the re-sends at t = 0 count too), 0.08 mm (CoM
# margin). The bounds are ~10 times that. Runs that mix are off by orders of magnitude (the
# issue: 316 mm base RMSE, CoM margin -182 mm, both robots fallen).
SAME_BASE_XY_MM = 0.3
SAME_JOINTS_RAD = 0.02
SAME_METRIC = {"base_xy_rmse_mm": 0.05, "base_xy_max_err_mm": 0.05, "arm_rmse_deg": 0.01,
               "torque_rms_nm": 0.1, "com_margin_min_mm": 0.5}  # absolute, in their units
# The metrics are compared over the samples both recordings hold: under load the recorder may
# miss a few (a reference missed is held from an older one, which alone moved one run's max
# error by 11 mm in a trial); they are printed over every sample as well.


def _key(t_s) -> np.ndarray:
    return np.round(np.asarray(t_s) * 1e6).astype(np.int64)  # stamps are whole microseconds


def _on_stamps(run: an.RunData, stamps: np.ndarray) -> an.RunData:
    """``run`` with every stream cut to the samples stamped in ``stamps``."""
    from dataclasses import replace
    streams = {}
    for topic, st in run.streams.items():
        keep = np.isin(_key(st.t_s), stamps)
        streams[topic] = an.Stream(st.t_s[keep], st.log_ns[keep],
                                   {k: v[keep] for k, v in st.values.items()})
    return replace(run, streams=streams)


def _truth_by_stamp(run: an.RunData) -> dict[int, np.ndarray]:
    st = run.stream(topics.GROUND_TRUTH_STATE)
    out = {}
    for k, q in zip(_key(st.t_s), st.values["q"]):
        out.setdefault(int(k), q)  # a re-sent sample repeats the same state
    return out


def _common_stamps(a: an.RunData, b: an.RunData) -> np.ndarray:
    """Stamps at which both runs recorded the truth and the reference."""
    keys = [set(_key(r.stream(t).t_s)) for r in (a, b)
            for t in (topics.GROUND_TRUTH_STATE, topics.CONTROLLER_REFERENCE)]
    return np.array(sorted(set.intersection(*keys)), dtype=np.int64)


def test_two_runs_at_once_give_the_metrics_of_each_alone(tmp_path, robot, ros_context):
    # one domain for all (the context's): only the namespaces keep the runs apart
    env = {k: v for k, v in os.environ.items() if k != planning.NAMESPACE_ENV}
    files = {}
    for name, run in (("a", RUN_A), ("b", RUN_B)):
        files["solo", name] = tmp_path / f"solo_{name}.mcap"
        code, err = _finish(_launch(*run, "--record", str(files["solo", name]), env=env))
        assert code == 0, err[-3000:]
    # at once: each simulator holds t = 0 until its recorder and a gate node of this test have
    # subscribed (SimConfig.start_wait_nodes); the gates open together once both simulators
    # are up. Started only together, two runs began up to ~5 s apart on 2 idle cores (their
    # 8 processes' start-up shares them) and 1 s runs did not overlap (CI); new endpoints of a
    # participant both simulators know reach them within milliseconds
    ns = {name: f"/two_runs_{os.getpid()}_{name}" for name in ("a", "b")}
    gate = "two_runs_gate"
    procs = {}
    for name, run in (("a", RUN_A), ("b", RUN_B)):
        files["both", name] = tmp_path / f"both_{name}.mcap"
        longer = [OVERLAP_DURATION if prev == "--duration" else a
                  for prev, a in zip(("",) + run[:-1], run)]
        procs[name] = _launch(
            *longer, "--record", str(files["both", name]), "--namespace", ns[name],
            "--discovery-wait", "0", "--set", "sim_node", f"start_wait_s:={LAUNCH_TIMEOUT_S}",
            "--set", "sim_node", f"start_wait_nodes:=[recorder_node, {gate}]", env=env)
    watcher = rclpy.create_node("two_runs_watcher", context=ros_context)
    ex = make_executor(ros_context)
    ex.add_node(watcher)
    gates = []
    try:
        assert spin_until(ex, lambda: all(
            watcher.count_publishers(topics.in_namespace(n, topics.GROUND_TRUTH_STATE))
            for n in ns.values()) or any(p.poll() is not None for p in procs.values()),
            LAUNCH_TIMEOUT_S)
        for n in ns.values():
            g = rclpy.create_node(gate, namespace=n, context=ros_context)
            g.create_subscription(JointState, topics.in_namespace(n, topics.GROUND_TRUTH_STATE),
                                  lambda m: None, qos.STATE_QOS)
            gates.append(g)  # (discovery needs no spinning: the middleware's threads)
        ends = {name: _finish(proc) for name, proc in procs.items()}  # the gates kept open
    finally:
        ex.remove_node(watcher)
        for node in (watcher, *gates):
            node.destroy_node()
    for code, err in ends.values():
        assert code == 0, err[-3000:]
    recs = {name: open_recording(files["both", name]) for name in procs}
    # they did run at once (their log-time spans overlap), apart. How much they overlap is
    # the machine's load, not the code's (issue 26: measured 3.7 s of 7.6 s at load average
    # 11-14, most of the shorter run when idle): only that they overlapped is asserted
    spans = [(r.messages[0].log_time_ns, r.messages[-1].log_time_ns) for r in recs.values()]
    overlap = min(e for _, e in spans) - max(s for s, _ in spans)
    assert overlap > 0, spans
    assert recs["a"].namespace != recs["b"].namespace
    for name in procs:
        solo, both = an.load_file(files["solo", name]), an.load_file(files["both", name])
        stamps = _common_stamps(solo, both)
        assert len(stamps) > 0.9 * 500, len(stamps)  # 1 s at 500 Hz
        # the same motion...
        qs, qb = _truth_by_stamp(solo), _truth_by_stamp(both)
        dq = np.array([qs[int(k)] - qb[int(k)] for k in stamps])
        assert np.abs(dq[:, :2]).max() * 1e3 < SAME_BASE_XY_MM
        assert np.abs(dq[:, 6:]).max() < SAME_JOINTS_RAD
        # ...and so the same metrics, over the same samples
        ms, mb = (an.compute_metrics(_on_stamps(r, stamps), robot) for r in (solo, both))
        fs, fb = (an.compute_metrics(r, robot) for r in (solo, both))
        print(f"run {name} ({' '.join(RUN_A if name == 'a' else RUN_B)}), solo / at once: "
              + ", ".join(f"{k} {ms[k]:.4g} / {mb[k]:.4g}" for k in SAME_METRIC)
              + "; over every recorded sample: "
              + ", ".join(f"{k} {fs[k]:.4g} / {fb[k]:.4g}" for k in SAME_METRIC))
        for key, tolerance in SAME_METRIC.items():
            assert abs(mb[key] - ms[key]) < tolerance, (name, key, ms[key], mb[key])
        assert mb["kept_footing"] and ms["kept_footing"]
        assert not [d for d in _diagnostics(files["both", name]) if d.get("source_conflicts")]


def test_two_runs_forced_into_one_namespace_both_refuse_with_one_line():
    env = _own_env()
    # each launcher sees the other within the discovery wait (discovery: 0.1 to 3.4 s here)
    procs = [_launch(*run, "--namespace", "/shared", "--discovery-wait", "8", env=env)
             for run in (RUN_A, RUN_B)]
    for proc in procs:
        code, err = _finish(proc)
        assert code == EXIT_SECOND_RUN, err[-3000:]
        lines = [line for line in err.splitlines() if line.startswith("[tripod-launch]")]
        assert lines == ["[tripod-launch] conflict: another tripod-launch is starting a run in "
                         "/shared: this one refuses to start; give each run a namespace of its "
                         "own (tripod-launch --namespace NAME, or stop that run)"], err[-3000:]


def _run_probe(ros_context, namespace: str):
    """A node in ``namespace`` that keeps the run's clocks and every node's counters."""
    probe = rclpy.create_node("probe", namespace=namespace, context=ros_context)
    clocks, reports = [], []
    probe.create_subscription(Clock, topics.in_namespace(namespace, topics.CLOCK),
                              clocks.append, qos.CLOCK_QOS)
    probe.create_subscription(DiagnosticArray, topics.node_topic(topics.DIAGNOSTICS),
                              lambda m: reports.extend(conv.counters_from_msg(m).values()),
                              qos.DIAGNOSTICS_QOS)
    return probe, clocks, reports


def test_a_late_second_run_is_refused_and_a_second_clock_stops_the_first(ros_context):
    env = dict(os.environ)  # the domain of ros_context, so that the probe sees the run
    env.pop(planning.NAMESPACE_ENV, None)
    probe, clocks, reports = _run_probe(ros_context, "/shared")
    ex = make_executor(ros_context)
    ex.add_node(probe)
    added = [probe]
    first = _launch("--duration", "60", "--namespace", "/shared", env=env)
    try:
        assert spin_until(ex, lambda: len(clocks) > 10 or first.poll() is not None)
        assert first.poll() is None, first.communicate()[1][-3000:]
        # a second run in the same namespace: it sees the first one's clock and refuses,
        # before it starts a single node
        code, err = _finish(_launch("--duration", "1", "--namespace", "/shared",
                                    "--discovery-wait", "30", env=env))
        assert code == EXIT_SECOND_RUN
        assert err.strip().splitlines()[-1] == (
            "[tripod-launch] conflict: another simulator already publishes /shared/clock "
            "(/shared/sim_node): this one refuses to start; give each run a namespace of its "
            "own (tripod-launch --namespace NAME, or stop that run)"), err[-3000:]
        n = len(reports)
        assert spin_until(ex, lambda: len(reports) >= n + 3)  # the first run's nodes: all well
        assert not [r for r in reports if r.get("source_conflicts")], reports[-3:]
        assert first.poll() is None
        # a second clock that slipped past every start check: the first run stops, loudly
        impostor = rclpy.create_node("impostor", namespace="/shared", context=ros_context)
        impostor.create_publisher(Clock, topics.in_namespace("/shared", topics.CLOCK),
                                  qos.CLOCK_QOS)
        ex.add_node(impostor)
        added.append(impostor)
        assert spin_until(ex, lambda: first.poll() is not None)
        code, err = _finish(first)
        assert code == EXIT_SECOND_RUN, err[-3000:]
        last = err.strip().splitlines()[-1]
        # (the impostor's name: as soon as the graph knows it)
        assert last.startswith("[tripod-launch] conflict: tripod_") and \
            "reports a second simulator: 2 publishers on /shared/clock (" in last and \
            "/shared/sim_node); stopped the run (give each run a namespace of its own)" in last, \
            err[-3000:]
        print(last)
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()
        for n in added:
            ex.remove_node(n)
            n.destroy_node()


def test_second_source_report_lets_a_deliberate_second_publisher_through(ros_context):
    """--second-source report (a fault injection, a test rig): the nodes still count and
    report the second clock publisher, the launcher warns once, and the run goes to its end
    (exit 0) instead of stopping."""
    env = dict(os.environ)
    env.pop(planning.NAMESPACE_ENV, None)
    probe, clocks, reports = _run_probe(ros_context, "/injected")
    ex = make_executor(ros_context)
    ex.add_node(probe)
    # long enough (about 16 s of wall time) that the impostor's discovery (up to 3.4 s here)
    # and the nodes' next report (every wall second) come well before the end
    run = _launch("--duration", "8", "--namespace", "/injected", "--discovery-wait", "0",
                  "--second-source", "report", env=env)
    impostor = None
    try:
        assert spin_until(ex, lambda: len(clocks) > 10 or run.poll() is not None)
        impostor = rclpy.create_node("impostor", namespace="/injected", context=ros_context)
        impostor.create_publisher(Clock, topics.in_namespace("/injected", topics.CLOCK),
                                  qos.CLOCK_QOS)
        ex.add_node(impostor)
        assert spin_until(ex, lambda: any(r.get("source_conflicts") for r in reports)
                          or run.poll() is not None)
        assert any(r.get("source_conflicts") for r in reports), reports[-3:]  # counted
        assert spin_until(ex, lambda: run.poll() is not None)
        code, err = _finish(run)
        assert code == 0, err[-3000:]  # ran to its end
        warnings = [ln for ln in err.splitlines() if "--second-source report" in ln]
        assert len(warnings) == 1 and "a second simulator" in warnings[0], err[-3000:]
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
        for n in (probe, impostor):
            if n is not None:
                ex.remove_node(n)
                n.destroy_node()
