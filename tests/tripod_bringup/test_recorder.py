"""recorder_node: rosbag2-compatible MCAP, readable by mcap and rosbags, robust to kills
(issue 6)."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from tripod_bringup.recording.mcap_file import RecordingError, open_recording
from tripod_bringup.recording.recorder import SequenceGaps, recover
from tripod_bringup.recording.recorder_node import RecorderNode
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns
from tripod_msgs_py.mcap_schema import ros2msg_schema
from tripod_runtime.spinning import make_executor

RATE_HZ = 100.0
N_MSGS = 60               # 0.6 s of /joint_states at 100 Hz, stamps k / RATE_HZ
DISCOVERY_TIMEOUT_S = 10.0
RECORD_TIMEOUT_S = 30.0  # a hang, not a pace


@pytest.mark.parametrize("msg", [
    conv.encoders_to_msg(12.345678901, np.ones(12), np.zeros(12), np.zeros(12)),
    conv.clock_to_msg(conv.ns_to_stamp(3_000_000_007)),
    conv.counters_to_msg(0.5, "x", {"a": 1}),
])
def test_leading_stamp_is_read_from_cdr(msg):
    stamp = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    assert cdr_leading_stamp_ns(serialize_message(msg)) == conv.stamp_to_ns(stamp)


def test_sequence_gaps_count_what_one_publisher_sent_and_the_subscriber_missed():
    g = SequenceGaps()
    one = lambda: 1  # noqa: E731  (the topic's publisher count)
    assert [g.seen("/a", s, one) for s in (5, 6, 7, 10, 11)] == [0, 0, 0, 2, 0]  # 8, 9 lost
    two = lambda: 2  # noqa: E731
    # two publishers that nothing in the bytes tells apart: their skips are not judged
    assert [g.seen("/d", s, two) for s in (1, 1, 2, 4, 2, 3)] == [0] * 6
    # two publishers told apart by their source: each one's numbers are followed
    assert [g.seen("/m", s, two, src) for s, src in
            ((1, "truth"), (1, "estimate"), (2, "truth"), (5, "estimate"), (3, "truth"))] \
        == [0, 0, 0, 3, 0]  # estimate's 2, 3, 4 lost
    g.lost("/a", 12, one)  # received, not written: lost, and the numbers go on from it
    assert g.seen("/a", 13, one) == 0
    assert g.dropped == {"/a": 3, "/d": 0, "/m": 3} and g.not_judged == {"/d": 1}
    assert g.received == {"/a": 7, "/d": 6, "/m": 5}
    assert g.as_metadata() == {
        "received /a": "7", "received /d": "6", "received /m": "5", "dropped /a": "3",
        "dropped /d": "0", "dropped /m": "3", "not judged /d": "1",
        "last /a": "13", "last /d": "3"}  # (/m: two sources, no one last number)


def test_the_publishers_counts_close_the_end_of_a_stream():
    # no later number shows the end of a stream lost: the publishers' own counts do
    g = SequenceGaps()
    one = lambda: 1  # noqa: E731
    for seq in (1, 2, 3):
        g.seen("/a", seq, one)
    g.published("tripod_sim", "/a", 2, matched=True)
    g.published("tripod_sim", "/a", 5, matched=True)  # 4 and 5 never arrived
    g.published("tripod_sim", "/b", 4, matched=False)  # before the match: not judged by
    g.published("tripod_sim", "/b", 9, matched=True)   # from here on: 9 .. 12 published,
    g.published("tripod_sim", "/b", 12, matched=True)  # none of /b ever arrived
    g.published("tripod_est", "/c", 7, matched=True)   # 7 counted, 7 arrived
    for seq in range(1, 8):
        g.seen("/c", seq, one)
    g.settle()
    g.settle()  # once
    assert g.dropped == {"/a": 2, "/c": 0} and g.by_counters == {"/a": 2}
    assert g.silent == {"/b": 3}
    assert g.as_metadata() == {"received /a": "3", "received /c": "7", "dropped /a": "2",
                               "dropped /c": "0", "by counters /a": "2", "silent /b": "3",
                               "last /a": "3", "last /c": "7"}
    # what a publisher's count says beyond the last number received (tripod-launch's check
    # with the simulator's counts)
    from tripod_bringup.recording.mcap_file import RecorderAccount
    account = RecorderAccount.from_metadata(g.as_metadata())
    assert account.unaccounted({"/a": 5, "/c": 7, "/b": 12, "/x": 3}) == {}  # (counted)
    assert account.unaccounted({"/a": 6, "/c": 9}) == {"/a": 1, "/c": 2}


def test_diagnostics_published_reads_every_nodes_counts_from_cdr():
    from tripod_bringup.recording.recorder import diagnostics_published
    msg = conv.diagnostics_to_msg(1.5, [
        conv.diagnostic_status("tripod_sim", {"published /clock": 12, "late": 3,
                                              "published /imu": 0}, message="ok"),
        conv.diagnostic_status("tripod_estimator", {"published /estimator/state": 7},
                               hardware_id="x")])
    data = serialize_message(msg)
    assert diagnostics_published(data) == {"tripod_sim": {"/clock": 12, "/imu": 0},
                                           "tripod_estimator": {"/estimator/state": 7}}
    assert diagnostics_published(data[:-3]) == {}  # cut off: nothing


@pytest.mark.parametrize("msg, source", [
    (conv.counters_to_msg(0.5, "tripod_estimator", {"a": 1}), "tripod_estimator"),
    (DiagnosticArray(), ""),
    (MarkerArray(markers=[Marker(ns="estimate/links"), Marker(ns="other")]), "estimate"),
    (MarkerArray(), ""),
])
def test_publisher_source_is_read_from_cdr(msg, source):
    from tripod_bringup.recording.recorder import publisher_source
    name = ros2msg_schema(type(msg)).name
    assert publisher_source(name, serialize_message(msg)) == source
    assert publisher_source(name, serialize_message(msg)[:9]) == ""  # cut off: unknown
    assert publisher_source("sensor_msgs/msg/JointState", serialize_message(msg)) == ""


def _joint_msg(k: int) -> JointState:
    q = np.arange(12) * 0.01 + k
    return conv.encoders_to_msg(k / RATE_HZ, q, -q, 0.5 * q)


def _spin_until(executor, cond, timeout_s):
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return cond()


def _publish_paced(executor, pub, n, *, reader_matched, clock_pub=None):
    """Publish n joint messages at RATE_HZ (wall), after both sides have matched.

    ``reader_matched()``: whether the recorder's subscriptions have matched the publishers.
    The writer side (``get_subscription_count``) matches first; a sample sent before the
    reader side has matched too is dropped by DDS before the recorder sees it."""
    assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, DISCOVERY_TIMEOUT_S)
    if clock_pub is not None:
        assert _spin_until(executor, lambda: clock_pub.get_subscription_count() > 0,
                           DISCOVERY_TIMEOUT_S)
    assert _spin_until(executor, reader_matched, DISCOVERY_TIMEOUT_S)
    sent = []
    t0 = time.monotonic()
    for k in range(n):
        while time.monotonic() < t0 + k / RATE_HZ:
            executor.spin_once(timeout_sec=0.001)
        msg = _joint_msg(k)
        pub.publish(msg)
        if clock_pub is not None:
            clock_pub.publish(conv.clock_to_msg(k / RATE_HZ))
        sent.append(msg)
    return sent


def _subscribed(node, topic):
    """Whether ``node`` (in this process) has a subscription to ``topic`` matched to a
    publisher: the reader side of the match."""
    return lambda: any(s.topic_name == topic and s.get_publisher_count() > 0
                       for s in node.subscriptions)


def _recorded(path: Path, topic: str) -> int:
    """Messages of ``topic`` in the chunks of a recording being written (0 before the first
    chunk is flushed)."""
    try:
        return open_recording(path, allow_truncated=True).counts().get(topic, 0)
    except RecordingError:  # no header yet, or a chunk being written
        return 0


def test_recording_decodes_with_mcap_and_rosbags(ros_context, tmp_path):
    out = tmp_path / "run.mcap"
    from rclpy.parameter import Parameter
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(out)),
        Parameter("topics", value=[topics.JOINT_STATES, topics.CLOCK]),
        Parameter("run_info", value=["controller=dhsmc", "seed=42"])])
    talker = Node("talker", context=ros_context)
    pub = talker.create_publisher(JointState, topics.JOINT_STATES, qos.SENSOR_QOS)
    clock_pub = talker.create_publisher(Clock, topics.CLOCK, qos.CLOCK_QOS)
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(rec)
    ex.add_node(talker)
    wall_start_ns = time.time_ns()
    sent = _publish_paced(ex, pub, N_MSGS, clock_pub=clock_pub,
                          reader_matched=lambda: _subscribed(rec, topics.JOINT_STATES)()
                          and _subscribed(rec, topics.CLOCK)())
    _spin_until(ex, lambda: rec.sink.writer._counts.get(topics.JOINT_STATES, 0) >= N_MSGS,
                RECORD_TIMEOUT_S)
    rec.destroy_node()  # finishes the file
    talker.destroy_node()
    ex.shutdown()

    # --- mcap reader: summary, schema, channel metadata, rosbag2 record -----------------------
    with out.open("rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        stats = summary.statistics
        counts = {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()}
        # reliable, matched before the first message, deep recorder queue: nothing is lost
        assert counts[topics.JOINT_STATES] == N_MSGS
        assert summary.chunk_indexes and all(ci.message_index_offsets
                                             for ci in summary.chunk_indexes)
        js = next(c for c in summary.channels.values() if c.topic == topics.JOINT_STATES)
        schema = summary.schemas[js.schema_id]
        want = ros2msg_schema(JointState)
        assert (schema.name, schema.encoding, schema.data) == (want.name, "ros2msg", want.data)
        assert js.message_encoding == "cdr"
        offered = yaml.safe_load(js.metadata["offered_qos_profiles"])
        assert offered[0]["reliability"] == "reliable" and offered[0]["depth"] == qos.WRITER_DEPTH
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        bag = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
        assert bag["version"] == 9 and bag["storage_identifier"] == "mcap"
        assert bag["message_count"] == stats.message_count
        assert {t["topic_metadata"]["name"]: t["message_count"]
                for t in bag["topics_with_message_count"]} == counts
        assert meta["tripod_run"]["controller"] == "dhsmc" and meta["tripod_run"]["seed"] == "42"
        # the recorder's own account: what it received, and no publisher sequence number missed
        assert meta["tripod_recorder"][f"received {topics.JOINT_STATES}"] == str(N_MSGS)
        assert meta["tripod_recorder"][f"dropped {topics.JOINT_STATES}"] == "0"
        # the type hash rosbag2 writes, against rosbags' own RIHS01 computation from the very
        # definition in the file (and from rosbags' copy of the Jazzy messages)
        for ch in summary.channels.values():
            sch = summary.schemas[ch.schema_id]
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(sch.data.decode(), sch.name))
            want_hash = store.hash_rihs01(sch.name)
            assert ch.metadata["topic_type_hash"] == want_hash, ch.topic
            assert want_hash == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(sch.name)
            assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", want_hash)
        assert {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
                for t in bag["topics_with_message_count"]} == {
            c.topic: c.metadata["topic_type_hash"] for c in summary.channels.values()}
        got = []
        for _, channel, message in reader.iter_messages(topics=[topics.JOINT_STATES]):
            got.append(message)
    # every message decodes to what was published; publish time = stamp; log time = receive
    assert [deserialize_message(m.data, JointState) for m in got] == sent
    assert [m.publish_time for m in got] == [conv.stamp_to_ns(s.header.stamp) for s in sent]
    logs = np.array([m.log_time for m in got])
    assert np.all(np.diff(logs) >= 0) and wall_start_ns <= logs[0]

    # --- rosbags: an independent reader of the bare file --------------------------------------
    with AnyReader([out]) as ar:
        conns = [c for c in ar.connections if c.topic == topics.JOINT_STATES]
        assert conns[0].msgtype == "sensor_msgs/msg/JointState"
        decoded = [ar.deserialize(raw, c.msgtype) for c, _, raw in ar.messages(connections=conns)]
    assert len(decoded) == N_MSGS
    for d, s in zip(decoded, sent):
        assert (d.header.stamp.sec, d.header.stamp.nanosec) == (s.header.stamp.sec,
                                                                s.header.stamp.nanosec)
        assert list(d.name) == list(s.name)
        np.testing.assert_array_equal(d.position, np.array(s.position))  # bit-exact doubles
        np.testing.assert_array_equal(d.effort, np.array(s.effort))


def _start_recorder(out: Path, flush_s: float):
    env = dict(os.environ)
    return subprocess.Popen(
        [sys.executable, "-c",
         "from tripod_bringup.recording.recorder_node import cli_main; cli_main()",
         str(out), "--topics", topics.JOINT_STATES, "--run-info", "controller=id",
         "--ros-args", "-p", f"flush_period_s:={flush_s}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _record_in_subprocess(ros_context, tmp_path, stop_signal):
    out = tmp_path / "proc.mcap"
    proc = _start_recorder(out, flush_s=0.2)
    talker = Node("talker", context=ros_context)
    # the history a node's publisher offers (qos.offered): what a sample dropped before the
    # match waits in, until the reader acknowledges it
    pub = talker.create_publisher(JointState, topics.JOINT_STATES, qos.offered(qos.SENSOR_QOS))
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(talker)
    try:
        # the recorder's side of the match is in its own process: a sample it drops for want
        # of a match is repaired by the reliable writer (a history of WRITER_DEPTH > N_MSGS
        # samples, kept until acknowledged); the acknowledgements say the recorder has them all
        sent = _publish_paced(ex, pub, N_MSGS, reader_matched=lambda: True)
        assert pub.wait_for_all_acked(Duration(seconds=RECORD_TIMEOUT_S))
        # stopped once every message is in a flushed chunk on disk (what a SIGKILL keeps)
        assert _spin_until(ex, lambda: _recorded(out, topics.JOINT_STATES) >= N_MSGS,
                           RECORD_TIMEOUT_S), _recorded(out, topics.JOINT_STATES)
    finally:
        proc.send_signal(stop_signal)
        _, err = proc.communicate(timeout=20)
        talker.destroy_node()
        ex.shutdown()
    return out, sent, proc.returncode, err


def test_sigkill_keeps_the_written_chunks(ros_context, tmp_path):
    out, sent, rc, _ = _record_in_subprocess(ros_context, tmp_path, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    with pytest.raises(RecordingError, match="truncated"):
        open_recording(out)
    rec = open_recording(out, allow_truncated=True)
    assert rec.truncated and rec.run_info["controller"] == "id"
    msgs = list(rec.select([topics.JOINT_STATES]))
    # killed after every message was in a flushed chunk: all of it is kept
    assert [deserialize_message(m.data, JointState) for m in msgs] == sent
    fixed = recover(out, tmp_path / "fixed.mcap")
    assert fixed.counts[topics.JOINT_STATES] == N_MSGS
    with AnyReader([fixed.path]) as ar:
        assert ar.message_count == N_MSGS


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_sigint_or_sigterm_finishes_the_file(ros_context, tmp_path, stop):
    out, sent, rc, err = _record_in_subprocess(ros_context, tmp_path, stop)
    assert rc == 0, err
    rec = open_recording(out)  # strict: footer present
    assert not rec.truncated and "rosbag2" in rec.metadata
    with out.open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == N_MSGS
    with AnyReader([out]) as ar:
        assert ar.message_count == N_MSGS


# --- loss accounting (issue 24): a recorder that cannot keep up says exactly what it lost ----
BEFORE, BURST, AFTER = 10, 50, 5  # messages published before, during and after the hold
HELD = 20                          # what the recorder can hold meanwhile (queue or bytes)


def _lossy_recording(ros_context, tmp_path, extra_params, hold, release, received_burst,
                     queued_in_hold):
    """Publish BEFORE messages, then BURST while ``hold(rec)`` holds the recorder (until the
    sink holds ``queued_in_hold`` of them), then AFTER once the recorder, released
    (``release(rec)``), has taken ``received_burst`` of the burst; returns (the file, every
    message published)."""
    from rclpy.parameter import Parameter
    out = tmp_path / "lossy.mcap"
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=[topics.JOINT_STATES]),
        *extra_params])
    talker = Node("talker", context=ros_context)
    # the writer's history holds the whole burst: only the recorder's side can lose it
    assert qos.WRITER_DEPTH >= BURST
    pub = talker.create_publisher(JointState, topics.JOINT_STATES, qos.offered(qos.SENSOR_QOS))
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(rec)
    ex.add_node(talker)
    received = lambda: rec.sink.gaps.received.get(topics.JOINT_STATES, 0)  # noqa: E731
    try:
        sent = _publish_paced(ex, pub, BEFORE, reader_matched=_subscribed(rec, topics.JOINT_STATES))
        assert _spin_until(ex, lambda: received() == BEFORE, RECORD_TIMEOUT_S), received()
        assert hold(rec)
        for k in range(BEFORE, BEFORE + BURST):
            sent.append(_joint_msg(k))
            pub.publish(sent[-1])
        # every sample reached the recorder's middleware (acknowledged): the loss is its own
        assert pub.wait_for_all_acked(Duration(seconds=RECORD_TIMEOUT_S))
        assert _spin_until(ex, lambda: rec.sink.queued == queued_in_hold, RECORD_TIMEOUT_S)
        release(rec)
        assert _spin_until(ex, lambda: received() == BEFORE + received_burst,
                           RECORD_TIMEOUT_S), received()
        for k in range(BEFORE + BURST, BEFORE + BURST + AFTER):
            sent.append(_joint_msg(k))
            pub.publish(sent[-1])
        assert pub.wait_for_all_acked(Duration(seconds=RECORD_TIMEOUT_S))
        assert _spin_until(ex, lambda: received() == BEFORE + received_burst + AFTER,
                           RECORD_TIMEOUT_S), received()
    finally:
        rec.destroy_node()
        talker.destroy_node()
        ex.shutdown()
    return out, sent


def _kept_and_account(out):
    rec = open_recording(out)
    kept = [deserialize_message(m.data, JointState) for m in rec.select([topics.JOINT_STATES])]
    return kept, rec.recorder_account


def test_a_recorder_starved_of_cpu_counts_exactly_what_its_reader_queue_dropped(
        ros_context, tmp_path):
    # held, the receive thread takes nothing: the reader queue (queue_depth = HELD) keeps the
    # newest HELD of the burst and the middleware drops the older BURST - HELD
    from rclpy.parameter import Parameter
    out, sent = _lossy_recording(
        ros_context, tmp_path, [Parameter("queue_depth", value=HELD)],
        hold=lambda rec: rec.receiver.hold(), release=lambda rec: rec.receiver.release(),
        received_burst=HELD, queued_in_hold=0)
    kept, account = _kept_and_account(out)
    want = sent[:BEFORE] + sent[BEFORE + BURST - HELD:]
    assert kept == want
    assert account.lost == {topics.JOINT_STATES: BURST - HELD}
    assert account.received == {topics.JOINT_STATES: len(want)}
    assert not account.whole and not account.error


def test_a_writer_that_cannot_keep_up_counts_exactly_what_its_queue_could_not_hold(
        ros_context, tmp_path):
    # held, the writer thread writes nothing: the sink holds HELD messages' bytes and counts
    # every later one lost; all of them were received
    from rclpy.parameter import Parameter
    size = len(serialize_message(_joint_msg(0)))  # every message of the test has this size
    assert {len(serialize_message(_joint_msg(k))) for k in range(BEFORE + BURST)} == {size}
    out, sent = _lossy_recording(
        ros_context, tmp_path, [Parameter("max_queued_mb", value=(HELD + 0.5) * size / 2**20)],
        hold=lambda rec: rec.sink.hold_writing(), release=lambda rec: rec.sink.release_writing(),
        received_burst=BURST, queued_in_hold=BURST)
    kept, account = _kept_and_account(out)
    want = sent[:BEFORE + HELD] + sent[BEFORE + BURST:]
    assert kept == want
    assert account.lost == {topics.JOINT_STATES: BURST - HELD}
    assert account.received == {topics.JOINT_STATES: BEFORE + BURST + AFTER}


def test_the_end_of_a_stream_lost_is_found_by_its_publishers_counts(ros_context, tmp_path):
    # a publisher that says on /diagnostics it sent 3 /joint_states more than the recorder
    # got, and 4 /imu of which none arrived: the recorder counts them lost and silent
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu
    out = tmp_path / "counted.mcap"
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(out)),
        Parameter("topics", value=[topics.JOINT_STATES, topics.IMU, topics.DIAGNOSTICS])])
    talker = Node("talker", context=ros_context)
    pub = talker.create_publisher(JointState, topics.JOINT_STATES, qos.offered(qos.SENSOR_QOS))
    imu = talker.create_publisher(Imu, topics.IMU, qos.offered(qos.SENSOR_QOS))
    diag = talker.create_publisher(type(conv.counters_to_msg(0.0, "x", {})), topics.DIAGNOSTICS,
                                   qos.offered(qos.DIAGNOSTICS_QOS))
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(rec)
    ex.add_node(talker)
    got = lambda t: rec.sink.gaps.received.get(t, 0)  # noqa: E731
    try:
        assert _spin_until(ex, lambda: all(_subscribed(rec, t)() for t in (
            topics.IMU, topics.DIAGNOSTICS)) and imu.get_subscription_count() > 0
            and diag.get_subscription_count() > 0, DISCOVERY_TIMEOUT_S)
        _publish_paced(ex, pub, N_MSGS, reader_matched=_subscribed(rec, topics.JOINT_STATES))
        # (topics are not ordered among themselves: every /joint_states first, then the counts)
        assert _spin_until(ex, lambda: got(topics.JOINT_STATES) == N_MSGS, RECORD_TIMEOUT_S)
        for k, counts in enumerate(({"published /joint_states": N_MSGS, "published /imu": 0},
                                    {"published /joint_states": N_MSGS + 3,
                                     "published /imu": 4})):
            diag.publish(conv.counters_to_msg(k, "talker", counts))
            assert _spin_until(ex, lambda: got(topics.DIAGNOSTICS) == k + 1, RECORD_TIMEOUT_S)
    finally:
        rec.destroy_node()
        talker.destroy_node()
        ex.shutdown()
    account = open_recording(out).recorder_account
    assert account.lost == {topics.JOINT_STATES: 3} and account.silent == {topics.IMU: 4}
    assert account.received == {topics.JOINT_STATES: N_MSGS, topics.DIAGNOSTICS: 2}
    assert not account.whole and "never received: /imu (4 published" in account.summary()


def test_a_recorder_that_could_not_run_until_its_publishers_were_gone_says_so(
        ros_context, tmp_path):
    # starved until the end of a run, a recorder cannot count what it never saw: it says
    # that it did not run and took nothing more of the topic after it (stall_s 0: the hold
    # is the stall)
    from rclpy.parameter import Parameter
    out = tmp_path / "starved.mcap"
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=[topics.JOINT_STATES]),
        Parameter("stall_s", value=0.0)])
    talker = Node("talker", context=ros_context)
    pub = talker.create_publisher(JointState, topics.JOINT_STATES, qos.offered(qos.SENSOR_QOS))
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(rec)
    ex.add_node(talker)
    try:
        _publish_paced(ex, pub, BEFORE, reader_matched=_subscribed(rec, topics.JOINT_STATES))
        assert _spin_until(ex, lambda: rec.sink.gaps.received.get(topics.JOINT_STATES) == BEFORE,
                           RECORD_TIMEOUT_S)
        assert rec.receiver.hold()
        ex.remove_node(talker)
        talker.destroy_node()
        assert _spin_until(ex, lambda: rec.receiver.publisher_count(topics.JOINT_STATES) == 0,
                           DISCOVERY_TIMEOUT_S)
        rec.receiver.release()
    finally:
        rec.destroy_node()
        ex.shutdown()
    account = open_recording(out).recorder_account
    assert not account.lost and not account.whole
    assert "could not run" in account.error and topics.JOINT_STATES in account.error


def test_at_1x_chunks_close_by_the_flush_period_not_by_size(tmp_path):
    """Issue 25, memory flat: the MCAP writer keeps every chunk's index in memory until the
    file ends (~1.1 kB a chunk), so a long recording's growth is its chunk count. The loop's
    traffic at 1x (about 3 MB/s uncompressed: 24 joint values and stamps on eleven topics at
    500 Hz) must make a chunk per flush period (0.5 s), not one per 256 kB (twelve a second:
    8 MB over 10 minutes, bench/recording_memory.py)."""
    from tests.tripod_bringup.test_analysis import _specs as channel_specs
    from tripod_bringup.recording.recorder import McapRecordingWriter, RecorderConfig
    q18 = np.linspace(-1.0, 1.0, 18)
    one = serialize_message(conv.coordinates_to_msg(1.0, q18, q18))
    names = ("/ground_truth/state", "/estimator/state", "/controller/reference")
    specs = channel_specs(names)
    cfg = RecorderConfig()
    wall = [0.0]
    w = McapRecordingWriter(tmp_path / "chunks.mcap", specs, clock=lambda: wall[0],
                            flush_period_s=cfg.flush_period_s,
                            chunk_size_bytes=cfg.chunk_size_bytes)
    periods, per_period = 1500, 4  # 3 s at 1x; 12 messages of 636 B a period: 3.8 MB/s
    for k in range(periods):
        t = k * 2_000_000
        wall[0] = t * 1e-9
        for topic in names:
            for _ in range(per_period):
                w.write(topic, one, log_time_ns=t, publish_time_ns=t)
    w.close()
    with open(tmp_path / "chunks.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    size = sum(c.uncompressed_size for c in chunks)
    assert size > 3.0 * 3e6, size  # (at least the loop's 3 MB/s, over the 3 s)
    # 3 s / 0.5 s flush period = 6 chunks, +1 for the one closed at the end
    assert len(chunks) <= 3.0 / cfg.flush_period_s + 1, (len(chunks), size)


def _rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc_trim, /proc")
def test_the_writer_thread_gives_the_freed_heap_back(tmp_path):
    """Issue 25, memory flat: a backlog the writer worked off leaves its memory in glibc's
    heap (the holes between what stays allocated are never trimmed on their own), and the
    resident memory keeps that high-water mark. ``release_free_heap`` (called by the writer
    thread after a flush with nothing queued) returns the free pages: 40 MB freed in 4 kB
    messages between survivors, every 16th kept, must leave less than half resident."""
    import tripod_bringup.recording.recorder as recorder
    if recorder.MALLOC_TRIM is None:
        pytest.skip("no malloc_trim in this C library")
    n, size = 10_000, 4096
    backlog = [bytes(size) for _ in range(n)]  # (above pymalloc's 512 B: glibc's heap)
    kept = backlog[::16]  # noqa: F841 (the survivors that keep the heap from shrinking)
    before = _rss_bytes()
    del backlog
    freed_resident = before - _rss_bytes()
    recorder.release_free_heap()
    released = before - _rss_bytes()
    # 15/16 of 40 MB is 38 MB free; the kernel counts resident pages (4 kB): what glibc has
    # not returned on its own is what the call must return, at least half of the freed
    assert released - freed_resident > 0.5 * (n * size * 15 / 16 - freed_resident), (
        freed_resident, released)


# --- the receive thread's policies (ReceiveStalls, DrainWait), on an injected clock -------
def test_a_stall_names_the_topics_that_were_coming_and_took_nothing_since():
    from tripod_bringup.recording.recorder import ReceiveStalls
    stalls = ReceiveStalls(0.5, now_s=0.0)
    stalls.turn(0.0)
    stalls.fed("/old", 0.0)  # /old stops at 0 s; /imu and /clock keep coming
    t = 0.0
    while t < 5.0:  # turns 0.4 s apart: no stall (limit 0.5 s)
        t += 0.4
        stalls.turn(t)
        stalls.fed("/imu", t)
        stalls.fed("/clock", t)
    assert stalls.summary() == ""
    stalls.turn(t + 2.0)  # 2 s without a turn: a stall
    assert set(stalls.stalled) == {"/imu", "/clock"}  # not /old: it had stopped long before
    stalls.fed("/clock", t + 2.0)  # the clock came again: not missing
    assert "2.0 s" in stalls.summary() and "of /imu:" in stalls.summary()


def test_the_drain_ends_when_quiet_or_on_a_message_received_after_the_stop():
    from tripod_bringup.recording.recorder import DrainWait
    drain = DrainWait(0.3, now_s=10.0)
    drain.received(10.0, received_ns=1_000)
    assert not drain.drained(10.1, now_ns=2_000)  # the stop, at 2000 ns: still receiving
    drain.received(10.2, received_ns=1_500)  # queued before the stop: taken, go on
    assert not drain.drained(10.3, now_ns=3_000)
    assert drain.drained(10.5, now_ns=4_000)  # 0.3 s quiet
    busy = DrainWait(0.3, now_s=0.0)
    assert not busy.drained(0.1, now_ns=5_000)
    busy.received(0.2, received_ns=6_000)  # received after the stop: the queue is taken
    assert busy.drained(0.2, now_ns=7_000)


def test_the_truth_gate_opens_when_every_publisher_matched_or_the_wait_is_over():
    from tripod_bringup.recording.recorder import TruthGate
    gate = TruthGate(("/joint_states", "/imu"), 2.0, now_s=10.0)
    counts = {"/joint_states": 1, "/imu": 0}
    assert gate.check(10.5, counts.get) is None  # /imu not matched yet: wait on
    assert gate.check(12.0, counts.get) == ["/imu"]  # the wait is over: open, said
    counts["/imu"] = 1
    assert TruthGate(("/joint_states", "/imu"), 2.0, now_s=10.0).check(10.1, counts.get) == []


def test_the_stop_line_says_what_was_written_lost_and_never_received():
    from pathlib import Path

    from tripod_bringup.recording.recorder import RecordingSummary, SequenceGaps, stop_summary
    gaps = SequenceGaps()
    summary = RecordingSummary(Path("/tmp/x.mcap"), {"/imu": 3, "/joint_states": 4}, 0, 1)
    assert stop_summary(summary, gaps) == "wrote 7 messages to /tmp/x.mcap; lost none"
    gaps.dropped.update({"/imu": 2, "/clock": 0})
    gaps.silent["/joint_states"] = 5
    text = stop_summary(summary, gaps)
    assert "; lost 2 ({'/imu': 2})" in text and "never received {'/joint_states': 5}" in text


def test_the_channels_and_the_run_record_follow_the_configuration():
    from tripod_bringup.recording.recorder import RecorderConfig, channel_specs, run_record
    from tripod_msgs_py import topics
    specs = channel_specs((topics.IMU, topics.JOINT_STATES), lambda t: f"hash{t}")
    assert [(c.topic, c.schema_name, c.type_hash) for c in specs] == [
        (topics.IMU, "sensor_msgs/msg/Imu", "hash/imu"),
        (topics.JOINT_STATES, "sensor_msgs/msg/JointState", "hash/joint_states")]
    cfg = RecorderConfig(output="x.mcap", topics=(topics.IMU,), run_info=("seed=3",))
    assert run_record(cfg, "/run1", started_wall_ns=5) == {
        "seed": "3", "started_wall_ns": "5", "recorder_topics": "/imu", "namespace": "/run1"}


def test_the_truth_waits_for_the_gate_only_when_recorded_with_topics_to_match_first():
    from tripod_bringup.recording.recorder import RecorderConfig, TruthGate, subscribed_first
    recorded = (topics.JOINT_STATES, topics.GROUND_TRUTH_STATE, topics.IMU)
    gated = RecorderConfig(topics=recorded, matched_first=(topics.JOINT_STATES,),
                           matched_first_s=3.0)
    assert subscribed_first(gated) == [topics.JOINT_STATES, topics.IMU]  # the truth later
    gate = TruthGate.for_config(gated, now_s=10.0)
    assert gate.matched_first == (topics.JOINT_STATES,) and gate.deadline_s == 13.0
    assert gate.missed([topics.JOINT_STATES]) == \
        "no publisher matched on ['joint_states'] within 3 s: recording without it"
    for cfg in (RecorderConfig(topics=recorded),  # nothing to match first
                RecorderConfig(topics=(topics.JOINT_STATES, topics.IMU),  # no truth recorded
                               matched_first=(topics.JOINT_STATES,))):
        assert subscribed_first(cfg) == list(cfg.topics)
        assert TruthGate.for_config(cfg, now_s=10.0) is None


def test_the_type_hash_is_looked_for_on_the_topic_then_on_the_recorded_topics_of_its_type():
    from tripod_bringup.recording.recorder import same_type_first
    recorded = (topics.IMU, topics.ESTIMATOR_STATE, topics.CONTROLLER_REFERENCE)
    assert same_type_first(topics.GROUND_TRUTH_STATE, recorded) == [
        topics.GROUND_TRUTH_STATE, topics.ESTIMATOR_STATE, topics.CONTROLLER_REFERENCE]
    assert same_type_first(topics.IMU, recorded) == [topics.IMU, topics.IMU]


def test_the_sink_follows_its_configuration_and_the_finish_says_why_receiving_stopped(
        tmp_path):
    """`open_sink` and `finish_recording` on a real file: the queue bound in MiB, the
    MarkerArray stamped by its first marker, the compression, the run record; the record's
    error names the receive error and the stall."""
    from tripod_bringup.recording.recorder import (
        ReceiveStalls,
        RecorderConfig,
        channel_specs,
        finish_recording,
        open_sink,
    )
    from tripod_msgs_py.names import ACTUATED_JOINTS
    cfg = RecorderConfig(output=str(tmp_path / "run.mcap"), compression="lz4",
                         topics=(topics.JOINT_STATES, topics.ROBOT_MARKERS),
                         run_info=("seed=3",), max_queued_mb=0.0007)  # 734 bytes
    sink = open_sink(cfg, channel_specs(cfg.topics, lambda t: ""), namespace="/run1",
                     started_wall_ns=5, publishers=lambda t: 1, on_gap=lambda t, n: None,
                     on_reject=lambda t, e: None, on_error=lambda e: None, poll_s=0.01,
                     writer_priority=0)
    marker = Marker()
    marker.header.stamp = conv.s_to_stamp(2.5)
    markers = serialize_message(MarkerArray(markers=[marker]))
    joints = conv.JointStateOut(ACTUATED_JOINTS).cdr(conv.s_to_stamp(1.0),
                                                     position=np.zeros(12))
    assert len(markers) + len(joints) <= 734 < len(markers) + 2 * len(joints)  # (premise)
    assert sink.hold_writing()  # nothing written meanwhile: the queue holds what is put
    for topic, data, seq in ((topics.ROBOT_MARKERS, markers, 1),
                             (topics.JOINT_STATES, joints, 1), (topics.JOINT_STATES, joints, 2)):
        sink.put(topic, data, {"received_timestamp": 7_000_000_000,
                               "publication_sequence_number": seq})
    sink.release_writing()
    stalls = ReceiveStalls(0.5, now_s=0.0)
    stalls.fed(topics.JOINT_STATES, 0.0)
    stalls.turn(3.0)  # 3 s without a turn, after which the encoders took nothing more
    starved, text = finish_recording(sink, stalls, RuntimeError("context gone"))
    assert starved.startswith("the recorder could not run for 3.0 s")
    assert text.startswith(f"wrote 2 messages to {cfg.output}; lost 1")
    rec = open_recording(cfg.output)
    account = rec.recorder_account
    assert account.received == {topics.ROBOT_MARKERS: 1, topics.JOINT_STATES: 2}
    assert account.lost == {topics.JOINT_STATES: 1}  # the second: past 0.0007 MiB queued
    assert account.error == f"receiving stopped: RuntimeError: context gone; {starved}"
    [m] = [m for m in rec.messages if m.topic == topics.ROBOT_MARKERS]
    assert m.publish_time_ns == 2_500_000_000  # its first marker's stamp (in_sequence)
    assert rec.run_info["seed"] == "3" and rec.run_info["namespace"] == "/run1"
    assert rec.run_info["started_wall_ns"] == "5"
    with open(cfg.output, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"lz4"}
