"""/robot/markers in a real recording (issue 13), read back by an independent reader (rosbags):
the foot markers sit at the contact points and the CoM marker at the CoM that RobotModel
computes from the recorded true state of the same stamp."""
import os
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from mcap.reader import make_reader
from rclpy.executors import SingleThreadedExecutor
from rosbags.highlevel import AnyReader

from tests.conftest import next_domain_id
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.nodes import build_nodes
from tripod_bringup.launch.planning import plan
from tripod_msgs_py import topics
from tripod_msgs_py.markers import ESTIMATE_ALPHA
from tripod_msgs_py.mcap_schema import ros2msg_schema

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 0.4          # 12 marker periods at 30 Hz; the run is lock-step, so exact
RATE_HZ = 30.0
# The markers are computed from the plant's q with the same RobotModel calls the test makes
# on the recorded q (float64, bit-exact through CDR): only a different evaluation order could
# differ, far below 1e-9 m.
POSITION_TOL_M = 1e-9
WALL_DEADLINE_S = 120.0   # against a hang only


def _run(ctx, out: Path, *extra):
    args = plan(parse_args(["--no-ukf", "--duration", str(DURATION_S), "--record", str(out),
                            "--config-dir", str(ROOT / "config"), *extra])).args
    nodes = build_nodes(args, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes.values():
        ex.add_node(n)
    rec = nodes["recorder_node"]
    sim = nodes["sim_node"].sim
    deadline = time.monotonic() + WALL_DEADLINE_S
    while not sim.finished and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.1)
    assert sim.finished, f"the run did not finish within {WALL_DEADLINE_S} s"
    n_truth = sim.counters.periods + 1  # one truth message per period and the initial one
    # let the recorder take the last messages (counted, not timed)
    while rec.sink.writer._counts.get(topics.GROUND_TRUTH_STATE, 0) < n_truth - 5 and \
            time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    for n in nodes.values():
        ex.remove_node(n)
        n.destroy_node()
    return nodes


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    ctx = rclpy.Context()
    domain = next_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    rclpy.init(context=ctx, domain_id=domain)
    out = tmp_path_factory.mktemp("markers") / "run.mcap"
    try:
        _run(ctx, out)
    finally:
        rclpy.try_shutdown(context=ctx)
    return out


def _xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


def _stamp_s(h) -> float:
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def test_markers_sit_at_the_recorded_truth(recording, robot):
    truth, arrays = {}, []
    with AnyReader([recording]) as reader:
        conns = [c for c in reader.connections
                 if c.topic in (topics.GROUND_TRUTH_STATE, topics.ROBOT_MARKERS)]
        assert {c.topic: c.msgtype for c in conns}[topics.ROBOT_MARKERS] == \
            "visualization_msgs/msg/MarkerArray"
        for c, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, c.msgtype)
            if c.topic == topics.GROUND_TRUTH_STATE:
                names = list(msg.name)
                assert names == list(robot.coordinate_names)
                truth[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = np.array(msg.position)
            else:
                arrays.append(msg)
    truth_arrays = [a for a in arrays if a.markers[0].ns.startswith("truth/")]
    estimate_arrays = [a for a in arrays if a.markers[0].ns.startswith("estimate/")]
    data = robot.make_data()
    checked = []
    for a in truth_arrays:
        by_ns = {}
        for m in a.markers:
            by_ns.setdefault(m.ns, []).append(m)
            assert m.header.frame_id == "world"
        stamp = (a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec)
        assert all((m.header.stamp.sec, m.header.stamp.nanosec) == stamp for m in a.markers)
        q = truth[stamp]  # the true state of the same stamp was recorded too
        robot.set_state(data, q, np.zeros(18))
        feet = np.array([_xyz(m.pose.position) for m in by_ns["truth/feet"]])
        np.testing.assert_allclose(feet, robot.contact_points(data), rtol=0, atol=POSITION_TOL_M)
        com = robot.com(data)
        np.testing.assert_allclose(_xyz(by_ns["truth/com"][0].pose.position), com, rtol=0,
                                   atol=POSITION_TOL_M)
        np.testing.assert_allclose(_xyz(by_ns["truth/com_projection"][0].pose.position),
                                   [com[0], com[1], 0.0], rtol=0, atol=POSITION_TOL_M)
        assert len(by_ns["truth/links"]) == 17 + 8  # 17 geoms, 8 capsules have end caps
        checked.append(stamp[0] + 1e-9 * stamp[1])
    # 30 Hz of sim time: the first period stamp at or after each k/30 s, none skipped, even
    # though the sim re-sends its first samples while the pipeline starts
    t = np.unique(checked)
    k = np.arange(len(t)) + round(t[0] * RATE_HZ)
    np.testing.assert_allclose(t, np.ceil(k / RATE_HZ / 0.002 - 1e-6) * 0.002, atol=1e-9)
    assert len(t) >= DURATION_S * RATE_HZ - 1  # at most the t = 0 frame before the recorder
    assert t[-1] >= DURATION_S - 1 / RATE_HZ
    # the estimator's translucent copy, at the estimate's stamps
    assert len(estimate_arrays) >= len(t) - 2
    assert all(m.color.a == pytest.approx(ESTIMATE_ALPHA) for m in estimate_arrays[0].markers)


def test_markers_channel_in_the_mcap(recording):
    with recording.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        ch = next(c for c in summary.channels.values() if c.topic == topics.ROBOT_MARKERS)
        schema = summary.schemas[ch.schema_id]
        want = ros2msg_schema("visualization_msgs/msg/MarkerArray")
        assert (schema.name, schema.encoding, schema.data) == (want.name, "ros2msg", want.data)
        assert ch.message_encoding == "cdr" and "reliable" in ch.metadata["offered_qos_profiles"]
        for _, _, message in reader.iter_messages(topics=[topics.ROBOT_MARKERS]):
            # publish time = the stamp of the first marker, not the array's length (issue 13)
            data = message.data
            sec, nanosec = np.frombuffer(data[8:16], dtype="<u4")
            assert message.publish_time == int(sec) * 1_000_000_000 + int(nanosec)


def test_markers_off_means_no_publisher(ros_context):
    args = plan(parse_args(["--no-ukf", "--config-dir", str(ROOT / "config"),
                            "--set", "sim_node", "markers.rate_hz:=0",
                            "--set", "estimator_node", "markers.rate_hz:=0.0"])).args
    nodes = build_nodes(args, context=ros_context)
    try:
        for name in ("sim_node", "estimator_node"):
            assert nodes[name]._out.markers is None  # (their outgoing messages')
            published = {p.topic_name for p in nodes[name].publishers}
            assert topics.ROBOT_MARKERS not in published, name
        assert topics.JOINT_STATES in {p.topic_name for p in nodes["sim_node"].publishers}
    finally:
        for n in nodes.values():
            n.destroy_node()


def _synthetic_run(t, q_d, q):
    import tripod_bringup.analysis.run_data as an
    log = (t * 1e9).astype(np.int64)
    streams = {topics.GROUND_TRUTH_STATE: an.Stream(t, log, {"q": q, "qd": np.zeros_like(q)}),
               topics.CONTROLLER_REFERENCE: an.Stream(t, log, {"q": q_d,
                                                               "qd": np.zeros_like(q)})}
    return an.RunData(name="synthetic", run_info={}, scenario={"square_side_m": 0.09},
                      scenario_source="test", streams=streams, truncated=False)


def test_snapshots_are_at_the_start_the_corners_and_the_end(robot):
    from tripod_bringup.analysis.robot_figures import snapshot_indices
    t = np.arange(0, 601) * 0.01  # the reference visits the corners at 1, 2, 3 and 4 s
    corners = [(0.045, 0.045), (-0.045, 0.045), (-0.045, -0.045), (0.045, -0.045)]
    path = np.interp(t, [0, 1, 2, 3, 4, 5, 6], [0, 1, 2, 3, 4, 1, 0])
    way = np.array([(0.0, 0.0), *corners, corners[0], (0.0, 0.0)])
    xy = np.array([way[int(s)] + (s - int(s)) * (way[min(int(s) + 1, 6)] - way[int(s)])
                   for s in path])
    q_d = np.tile(robot.stance_q(), (len(t), 1))
    q_d[:, 0:2] = xy
    got = snapshot_indices(_synthetic_run(t, q_d, q_d.copy()))
    assert [label for label, _ in got] == ["start", "corner 1", "corner 2", "corner 3",
                                           "corner 4", "end"]
    # corner 1 is reached twice (1 s and 5 s): the first visit is the snapshot
    assert [round(t[i], 2) for _, i in got] == [0.0, 1.0, 2.0, 3.0, 4.0, 6.0]


def test_robot_pictures_from_the_recording(recording, robot, tmp_path):
    from matplotlib.colors import to_rgb
    from PIL import Image

    import tripod_bringup.analysis.run_data as an
    from tripod_bringup.analysis.robot_figures import (
        COM_COLOR,
        GIF_FPS,
        frame_indices,
        robot_figures,
    )
    run = an.load_file(recording)
    png, gif = robot_figures([run], robot, tmp_path)
    assert (png.name, gif.name) == ("robot_run.png", "robot_run.gif")
    orange = tuple(round(255 * c) for c in to_rgb(COM_COLOR))
    snap = np.asarray(Image.open(png).convert("RGB"))
    assert snap.shape[0] > 400 and snap.shape[1] > 700
    # six panels, each with the CoM projection drawn (orange; exact colour, no antialiasing
    # at the dot's centre)
    assert (np.abs(snap.astype(int) - orange).sum(axis=2) < 30).sum() > 6 * 10
    im = Image.open(gif)
    t = an.tracking(run)["t"]
    assert im.n_frames == len(frame_indices(t, GIF_FPS)) == int(DURATION_S * GIF_FPS) + 1
    for k in range(im.n_frames):
        im.seek(k)
        frame = np.asarray(im.convert("RGB"))
        assert (np.abs(frame.astype(int) - orange).sum(axis=2) < 30).sum() > 10, k
    assert gif.stat().st_size < 100_000  # 3 frames; the 7.3 s demo run is ~44 frames
