"""Player: selection, remapping, pacing in recorded time, and the rclpy node (issue 6)."""
import contextlib
import time

import numpy as np
import pytest
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tests.harness import kill_processes
from tripod_bringup.recording.mcap_file import open_recording
from tripod_bringup.recording.player import Outgoing, PlayerConfig, due, play, playback
from tripod_bringup.recording.player_node import PlayerNode
from tripod_bringup.recording.recorder import ChannelSpec, McapRecordingWriter
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.mcap_schema import ros2msg_schema
from tripod_runtime.spinning import make_executor

N = 20
# The contract's /clock reader keeps only the newest clock (depth 1): a listener that counts
# every replayed clock keeps them all (its own history; reliability as offered)
DEEP_CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                            reliability=ReliabilityPolicy.RELIABLE)
SPACING_NS = 20_000_000  # recorded 20 ms apart (log time)


def _spec(topic):
    s = ros2msg_schema(topics.topic_type(topic))
    return ChannelSpec(topic, s.name, s.data, qos.topic_offered_qos_yaml(topic))


def _write_recording(path, n: int, spacing_ns: int, *, imu: bool = False) -> None:
    """n periods of 2 ms of sim time recorded spacing_ns apart: /clock, /joint_states
    (positions k) and, with ``imu``, /imu, in that order within a period."""
    w = McapRecordingWriter(path, [_spec(topics.JOINT_STATES), _spec(topics.CLOCK)]
                            + ([_spec(topics.IMU)] if imu else []))
    for k in range(n):
        t = 0.002 * k
        log = 10 ** 18 + k * spacing_ns
        w.write(topics.CLOCK, serialize_message(conv.clock_to_msg(t)), log_time_ns=log,
                publish_time_ns=int(t * 1e9))
        js = conv.encoders_to_msg(t, np.full(12, k), np.zeros(12), np.zeros(12))
        w.write(topics.JOINT_STATES, serialize_message(js), log_time_ns=log + 1,
                publish_time_ns=int(t * 1e9))
        if imu:
            m = conv.imu_to_msg(t, [1, 0, 0, 0], [0, 0, 0], [0, 0, 9.81],
                                orientation_cov=np.eye(3), angular_velocity_cov=np.eye(3),
                                linear_acceleration_cov=np.eye(3))
            w.write(topics.IMU, serialize_message(m), log_time_ns=log + 2,
                    publish_time_ns=int(t * 1e9))
    w.close()


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / "rec.mcap"
    _write_recording(path, N, SPACING_NS)
    return open_recording(path)


def test_playback_selects_remaps_and_offsets(recording):
    out = playback(recording, topics=[topics.JOINT_STATES], remap={topics.JOINT_STATES: "/x"})
    assert [o.topic for o in out] == ["/x"] * N
    np.testing.assert_allclose([o.offset_s for o in out], np.arange(N) * SPACING_NS / 1e9)
    everything = playback(recording)
    assert len(everything) == 2 * N and everything[0].topic == topics.CLOCK
    assert all(o.topic != topics.CLOCK for o in playback(recording, clock=False))
    with pytest.raises(ValueError, match="/imu"):
        playback(recording, topics=[topics.IMU])


def test_play_keeps_recorded_time_divided_by_rate(recording):
    out = playback(recording, topics=[topics.JOINT_STATES])
    clock = [0.0]
    sent = []

    def sleep(s):
        clock[0] += s

    play(out, lambda topic, data: sent.append((clock[0], topic, data)), rate=4.0,
         sleep=sleep, now=lambda: clock[0])
    # with an ideal clock each message leaves exactly at offset / rate
    np.testing.assert_allclose([s[0] for s in sent], [o.offset_s / 4.0 for o in out], atol=1e-12)
    assert [s[2] for s in sent] == [o.message.data for o in out]
    t = [0.0]
    play(out, lambda *_: None, rate=0.0, sleep=lambda s: pytest.fail("rate 0 must not sleep"),
         now=lambda: t[0])


def test_due_and_config_rules():
    out = [Outgoing("/a", None, x) for x in (0.0, 0.1, 0.2)]
    assert due(out, 0, 0.05, 1.0) == 1 and due(out, 1, 0.1, 2.0) == 3 and due(out, 0, 0, 0) == 3
    with pytest.raises(ValueError, match="rate"):
        PlayerConfig(file="x.mcap", rate=-1.0)
    with pytest.raises(ValueError, match="remap"):
        PlayerConfig(file="x.mcap", remap=("joint_states:=/x",))


FAKE_TICK_S = 2.0 ** -8  # the injected clock advances ~3.9 ms (exact in binary: the tick
#                          times are exact) at each of the player's readings


def test_player_node_republishes_then_ends(ros_context, recording):
    """The node on an injected clock (FAKE_TICK_S per reading: one a tick): every message leaves at
    the first tick at which its offset / rate has passed, none before (the pacing in counted
    ticks, not in wall time, issue 26); every message arrives, in order."""
    fake = {"t": 1024.0, "calls": [], "player": None}

    def now():
        p = fake["player"]
        fake["calls"].append((fake["t"], None if p is None else p.sent))
        fake["t"] += FAKE_TICK_S
        return fake["calls"][-1][0]
    got = []
    listener = Node("listener", context=ros_context)
    subs = [listener.create_subscription(JointState, "/replayed", lambda m: got.append(
        (time.monotonic(), m)), qos.SENSOR_QOS)]
    clocks = []
    subs.append(listener.create_subscription(Clock, topics.CLOCK, clocks.append, DEEP_CLOCK_QOS))
    player = PlayerNode(context=ros_context, now=now, parameter_overrides=[
        Parameter("file", value=str(recording.path)), Parameter("rate", value=2.0),
        Parameter("remap", value=[f"{topics.JOINT_STATES}:=/replayed"]),
        Parameter("start_delay_s", value=0.0)])
    fake["player"] = player
    ex = make_executor(ros_context)
    ex.add_node(listener)
    # the player's timer runs only in an executor: it starts once both sides of both topics
    # have matched (discovery goes on in the middleware meanwhile), instead of after a delay
    pubs = [p for p in player.publishers if p.topic_name in ("/replayed", topics.CLOCK)]
    assert len(pubs) == 2
    end = time.monotonic() + 15.0
    while not (all(p.get_subscription_count() > 0 for p in pubs)
               and all(s.get_publisher_count() > 0 for s in subs)):
        assert time.monotonic() < end, "player and listener did not match"
        ex.spin_once(timeout_sec=0.01)
    ex.add_node(player)
    end = time.monotonic() + 15.0
    with contextlib.suppress(ExternalShutdownException):  # the player ends its context
        while ros_context.ok() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    assert not ros_context.ok(), "the player shuts its context down at the end"
    assert player.sent == 2 * N
    assert [int(m.position[0]) for _, m in got] == list(range(N))
    assert len(clocks) == N  # the recorded /clock is replayed by default
    # the pacing on the injected clock: tick i read T_i with S_i messages sent before it
    ticks = fake["calls"][1:]  # (the first reading is the node's creation)
    T = np.array([t for t, _ in ticks]) - ticks[0][0]  # from the start (no start delay)
    S = [n for _, n in ticks] + [player.sent]
    rate = 2.0
    for i in range(len(ticks)):
        for j in range(S[i], S[i + 1]):  # the messages tick i sent
            due_s = player.outgoing[j].offset_s / rate
            assert T[i] * rate >= player.outgoing[j].offset_s, (j, T[i], due_s)  # not early
            assert i == 0 or T[i - 1] * rate < player.outgoing[j].offset_s, (j, i)  # nor late
    # recorded 19 x 20 ms at rate 2: the last left at the first tick at or after 0.19 s
    assert T[S.index(2 * N) - 1] == pytest.approx(0.19, abs=FAKE_TICK_S)


CLI_N = 20
CLI_SPACING_NS = 100_000_000  # 100 ms apart: 1.9 s of recorded time
CLI_RATE = 4.0


def test_tripod_play_command_line_rate_topics_and_remap(ros_context, tmp_path):
    """`tripod-play FILE --rate 4 --topics /joint_states /clock --remap /joint_states:=/replayed`
    as a process (the console script's function), heard by a subscriber of the test: only the
    selected topics come, /joint_states under its new name, every message in order and intact,
    at four times the recorded pace; then the player exits 0."""
    import os
    import subprocess
    import sys

    from sensor_msgs.msg import Imu
    path = tmp_path / "cli.mcap"
    _write_recording(path, CLI_N, CLI_SPACING_NS, imu=True)

    listener = Node("cli_listener", context=ros_context)
    got = {"/replayed": [], topics.JOINT_STATES: [], topics.IMU: [], topics.CLOCK: []}

    def keep(topic):
        return lambda m: got[topic].append((time.monotonic(), m))
    subs = [listener.create_subscription(JointState, "/replayed", keep("/replayed"),
                                         qos.SENSOR_QOS),
            listener.create_subscription(JointState, topics.JOINT_STATES,
                                         keep(topics.JOINT_STATES), qos.SENSOR_QOS),
            listener.create_subscription(Imu, topics.IMU, keep(topics.IMU), qos.SENSOR_QOS),
            listener.create_subscription(Clock, topics.CLOCK, keep(topics.CLOCK),
                                         DEEP_CLOCK_QOS)]
    ex = make_executor(ros_context)
    ex.add_node(listener)
    # the player starts sending after --start-delay (wall s): long enough for discovery on a
    # loaded machine (up to ~3.4 s, README); checked below: both topics matched before that
    start_delay_s = 5.0
    proc = subprocess.Popen(
        [sys.executable, "-c",
         "from tripod_bringup.recording.player_node import cli_main; cli_main()",
         str(path), "--rate", str(CLI_RATE), "--topics", topics.JOINT_STATES, topics.CLOCK,
         "--remap", f"{topics.JOINT_STATES}:=/replayed", "--start-delay", str(start_delay_s)],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60.0  # only against a hang
        matched_before_first, imu_offered = None, False
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
            imu_offered = imu_offered or subs[2].get_publisher_count() > 0
            if matched_before_first is None and (got["/replayed"] or got[topics.CLOCK]):
                matched_before_first = False
            if matched_before_first is None and subs[0].get_publisher_count() and \
                    subs[3].get_publisher_count():
                matched_before_first = True
        for _ in range(20):  # what is still in flight
            ex.spin_once(timeout_sec=0.01)
        out = proc.communicate(timeout=30)[0]
    finally:
        kill_processes([proc])
        ex.remove_node(listener)
        listener.destroy_node()
    assert proc.returncode == 0, out
    assert matched_before_first, "the listener matched only after the player began"
    # selection and remapping: nothing on the unselected /imu nor under the old name
    assert got[topics.IMU] == [] and got[topics.JOINT_STATES] == []
    assert not imu_offered  # the player did not even offer /imu
    assert [int(m.position[0]) for _, m in got["/replayed"]] == list(range(CLI_N))
    assert [conv.stamp_to_ns(m.clock) for _, m in got[topics.CLOCK]] == \
        [round(0.002 * k * 1e9) for k in range(CLI_N)]
    # rate: --rate reaches the node (its start line says so); how the node paces at a rate is
    # test_player_node_republishes_then_ends's, on an injected clock (no wall-time span here,
    # issue 26: a loaded machine stretches it)
    assert f"at rate {CLI_RATE:g} on" in out, out
