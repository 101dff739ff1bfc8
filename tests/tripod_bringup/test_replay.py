"""Replaying a recording into the estimator alone reproduces the recorded estimate (issue 6)."""
from collections import defaultdict
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState

from tests.conftest import next_domain_id
from tests.harness import spin_until
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.nodes import build_nodes
from tripod_bringup.launch.planning import plan
from tripod_bringup.recording.mcap_file import open_recording
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.spinning import make_executor

CONFIG = Path(__file__).resolve().parents[2] / "config"
DURATION_S = 0.6  # 300 control periods, the shock-free start of the scenario




def record_run(path: Path) -> None:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        args = plan(parse_args(["--duration", str(DURATION_S), "--config-dir", str(CONFIG),
                                "--record", str(path)])).args
        recorder = build_nodes({"recorder_node": args.pop("recorder_node")}, context=ctx)
        nodes = {**recorder, **build_nodes(args, context=ctx)}
        ex = make_executor(ctx, message_info=True)  # the recorder reads the message info
        for n in nodes.values():
            ex.add_node(n)
        sim = nodes["sim_node"].sim
        assert spin_until(ex, lambda: sim.finished, 60.0)
        for _ in range(20):  # let the recorder take the last messages
            ex.spin_once(timeout_sec=0.01)
        for n in nodes.values():
            ex.remove_node(n)
            n.destroy_node()  # the recorder finishes its file here
    finally:
        rclpy.try_shutdown(context=ctx)


def test_replay_into_the_estimator_reproduces_the_recorded_estimate(ros_context, tmp_path):
    path = tmp_path / "run.mcap"
    record_run(path)
    rec = open_recording(path)
    by_stamp = defaultdict(dict)  # stamp ns -> topic -> first message of that stamp
    for m in rec.messages:
        by_stamp[m.publish_time_ns].setdefault(m.topic, m)
        if m.topic == topics.ESTIMATOR_STATE:  # the estimator's last word on a stamp: at the
            by_stamp[m.publish_time_ns][m.topic] = m  # start, a re-sent first sample may come
            #                     with an IMU sample that matched late (SensorStream.joints)
    stamps = sorted(t for t, d in by_stamp.items()
                    if topics.JOINT_STATES in d and topics.ESTIMATOR_STATE in d)
    assert len(stamps) > 0.9 * DURATION_S * 500

    est_args = plan(parse_args(["--config-dir", str(CONFIG)])).args["estimator_node"]
    estimator = build_nodes({"estimator_node": est_args}, context=ros_context)["estimator_node"]
    feeder = rclpy.create_node("replay", context=ros_context)
    pubs = {topics.IMU: feeder.create_publisher(Imu, topics.IMU, qos.SENSOR_QOS),
            topics.BASE_POSE: feeder.create_publisher(PoseWithCovarianceStamped,
                                                      topics.BASE_POSE, qos.SENSOR_QOS),
            topics.JOINT_STATES: feeder.create_publisher(JointState, topics.JOINT_STATES,
                                                         qos.SENSOR_QOS)}
    replayed = {}
    feeder.create_subscription(
        JointState, topics.ESTIMATOR_STATE,
        lambda msg: replayed.setdefault(conv.stamp_to_ns(msg.header.stamp),
                                        conv.coordinates_from_msg(msg)), qos.STATE_QOS)
    ex = make_executor(ros_context)
    ex.add_node(estimator)
    ex.add_node(feeder)
    # every input matched before the first sample (a VOLATILE sample sent earlier is lost)
    assert spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
                      10.0)
    worst = 0.0
    stream = estimator.stream
    sensor = {topics.IMU: "imu", topics.BASE_POSE: "base_pose"}

    def taken(topic, t):  # the estimator holds this IMU or pose sample for its step
        return any(abs(ts - t * 1e-9) < 1e-9 for ts, _ in stream.pending[sensor[topic]])

    for t in stamps:  # lock-step: the sensors of one stamp, then wait for its estimate
        for topic in (topics.IMU, topics.BASE_POSE):
            if topic in by_stamp[t]:
                pubs[topic].publish(by_stamp[t][topic].data)  # the recorded CDR bytes
                # in the order the simulator published them: a sample whose reader had not
                # yet matched its writer would otherwise arrive after the encoders
                assert spin_until(ex, lambda: taken(topic, t), 5.0), (topic, t)
        pubs[topics.JOINT_STATES].publish(by_stamp[t][topics.JOINT_STATES].data)
        assert spin_until(ex, lambda: t in replayed, 5.0), f"no estimate for stamp {t} ns"
        recorded = conv.coordinates_from_msg(
            deserialize_message(by_stamp[t][topics.ESTIMATOR_STATE].data, JointState))
        worst = max(worst, np.max(np.abs(replayed[t].position - recorded.position)),
                    np.max(np.abs(replayed[t].velocity - recorded.velocity)))
    for n in (estimator, feeder):
        ex.remove_node(n)
        n.destroy_node()
    # The same inputs in the same order through the same deterministic filter (its sigma
    # points go through MuJoCo independently of the thread that takes them): equal to
    # rounding. 1e-12 rad (rad/s) leaves room only for floating-point reassociation.
    assert worst < 1e-12, worst
