"""recorder_node: records the contract's topics into a rosbag2-compatible MCAP (issue 6).

Subscribes with ``raw=True`` (the CDR bytes as they arrived, nothing re-serialized) to every
topic of the ``topics`` parameter, each with the contract's reliability and durability and a
deep queue, and hands the bytes to `McapRecordingWriter`. Log time: the middleware's receive
time (system clock, ns); publish time: the stamp the message starts with. Each channel
carries its type hash (``topic_type_hash``, as rosbag2 writes it). Gaps in a publisher's
sequence numbers are the recorder's own drops: warned, and written at the end with the count
received per topic (``tripod_recorder`` metadata record). On SIGINT or SIGTERM it first takes
what is still queued for it (until nothing came for DRAIN_QUIET_S, at most DRAIN_MAX_S), then
finishes the file (`destroy_node`, also on shutdown); a timer keeps the flush policy going when
no messages arrive.

Namespaces (issue 18): it records the run of its own namespace (``-r __ns:=/run1``:
/run1/joint_states, ...) under the contract's names (/joint_states), so that every recording
reads alike wherever its run ran (the analysis, the player, the Foxglove layout, rosbags), and
writes the namespace into the ``tripod_run`` record (``namespace``).
"""
from __future__ import annotations

import sys
import time
from functools import partial

from rclpy.node import Node
from rclpy.qos import QoSProfile

from tripod_bringup.recorder import (
    ChannelSpec, McapRecordingWriter, RecorderConfig, SequenceGaps, parse_run_info)
from tripod_msgs_py.cdr import SEQUENCE_STAMPED_TYPES, cdr_leading_stamp_ns
from tripod_msgs_py import qos, topics
from tripod_msgs_py.mcap_schema import ros2msg_schema
from tripod_msgs_py.ros_runtime import Rejections, declare_config, node_options, run

RECORDER_DEPTH = 1000  # the recorder must not lose a message while it writes a chunk
RECORDER_METADATA = "tripod_recorder"  # received and lost messages per topic, at close
DRAIN_QUIET_S = 0.3  # on SIGINT/SIGTERM: take what is queued until nothing came for this long


def _recorder_qos(topic: str) -> QoSProfile:
    offered = qos.TOPIC_QOS[topic]
    return QoSProfile(history=offered.history, depth=RECORDER_DEPTH,
                      reliability=offered.reliability, durability=offered.durability)


class RecorderNode(Node):
    NEEDS_MESSAGE_INFO = True  # the receive time is the log time (ros_runtime.make_executor)
    DRAIN_MAX_S = 10.0  # ros_runtime.run: at most this long taking the queue after a stop

    def __init__(self, **kwargs):
        super().__init__("recorder_node", **node_options(**kwargs))
        self.cfg: RecorderConfig = declare_config(self, {"": RecorderConfig})[""]
        self.rejections = Rejections(self)
        self.gaps = SequenceGaps()
        self._last_received = time.monotonic()
        self._stop_ns: int | None = None  # system time of the stop (`drained`)
        self._after_stop = False
        truth = topics.GROUND_TRUTH_STATE
        self._gated = truth in self.cfg.topics and bool(self.cfg.matched_first)
        for topic in self.cfg.topics:  # first: the type hash is read from the subscriptions
            if not (self._gated and topic == truth):
                self._subscribe(topic)
        specs = []
        self._in_sequence = {}  # topic -> its stamp is the first sequence element's
        for topic in self.cfg.topics:
            schema = ros2msg_schema(topics.topic_type(topic))
            self._in_sequence[topic] = schema.name in SEQUENCE_STAMPED_TYPES
            specs.append(ChannelSpec(topic=topic, schema_name=schema.name,
                                     schema_data=schema.data,
                                     offered_qos_yaml=qos.topic_offered_qos_yaml(topic),
                                     type_hash=self._type_hash(topic)))
        run_info = {**parse_run_info(self.cfg.run_info), "started_wall_ns": str(time.time_ns()),
                    "recorder_topics": " ".join(self.cfg.topics),
                    "namespace": self.get_namespace()}
        self.writer = McapRecordingWriter(
            self.cfg.output, specs, run_info=run_info, flush_period_s=self.cfg.flush_period_s,
            chunk_size_bytes=self.cfg.chunk_size_bytes, compression=self.cfg.compression)
        self.create_timer(self.cfg.flush_period_s / 2, self.writer.flush_if_due)
        if self._gated:
            self._gate_deadline = time.monotonic() + self.cfg.matched_first_s
            self._gate = self.create_timer(0.02, self._open_gate)
        self.get_logger().info(f"recording {len(self.cfg.topics)} topics to {self.cfg.output}")

    def _subscribe(self, topic: str) -> None:
        self.create_subscription(topics.topic_type(topic), topics.node_topic(topic),
                                 partial(self._on_message, topic), _recorder_qos(topic),
                                 raw=True)

    def _open_gate(self) -> None:
        """Subscribe to the truth once every ``matched_first`` topic's publisher has matched
        (or the wait is over, said): the simulator starts its run on that subscription."""
        names = [topics.node_topic(t) for t in self.cfg.matched_first]
        waiting = [n for n in names if not any(
            s.get_publisher_count() > 0 for s in self.subscriptions
            if s.topic_name == self.resolve_topic_name(n))]
        if waiting and time.monotonic() < self._gate_deadline:
            return
        if waiting:
            self.get_logger().warning(f"no publisher matched on {waiting} within "
                                      f"{self.cfg.matched_first_s:g} s: recording without it")
        self._gate.cancel()
        self._subscribe(topics.GROUND_TRUTH_STATE)

    def drained(self) -> bool:
        """What was queued when the stop came is written: nothing received for
        DRAIN_QUIET_S, or a message the middleware received after the stop was taken (a run
        that goes on does not hold the recorder). ros_runtime.run asks after a stop;
        tripod-launch stops the recorder after the nodes it records, and a recorder that fell
        behind under load would otherwise lose the end of the run."""
        if self._stop_ns is None:
            self._stop_ns = time.time_ns()
        return self._after_stop or time.monotonic() - self._last_received >= DRAIN_QUIET_S

    def _on_message(self, topic: str, data: bytes, info) -> None:
        self._last_received = time.monotonic()
        received_ns = int(info.get("received_timestamp", 0)) or time.time_ns()
        if self._stop_ns is not None and received_ns > self._stop_ns:
            self._after_stop = True
        try:
            stamp_ns = cdr_leading_stamp_ns(data, in_sequence=self._in_sequence[topic])
        except ValueError as exc:  # recorded anyway, stamped with its receive time
            self.rejections.reject(topic, exc)
            stamp_ns = received_ns
        seq = int(info.get("publication_sequence_number") or 0)
        if self.gaps.seen(topic, seq,
                          lambda: self.count_publishers(topics.node_topic(topic)) == 1):
            self.get_logger().warning(
                f"lost messages on {topic}: {self.gaps.dropped[topic]} so far (publisher "
                "sequence numbers skipped)", throttle_duration_sec=2.0)
        self.writer.write(topic, data, log_time_ns=received_ns, publish_time_ns=stamp_ns,
                          sequence=seq & 0xFFFFFFFF)

    def _type_hash(self, topic: str) -> str:
        """RIHS01_<sha256> of the topic's type, as rmw gives it for this node's subscription
        (rosbag2 writes its publishers': the same type, the same hash); for the truth, not
        subscribed yet when gated, that of another topic of its type."""
        kind = topics.topic_type(topic)
        same_type = [t for t in self.cfg.topics if topics.topic_type(t) is kind]
        for name in [topic] + same_type:
            for info in self.get_subscriptions_info_by_topic(topics.node_topic(name)):
                if info.node_name == self.get_name() and \
                        info.node_namespace == self.get_namespace():
                    return str(info.topic_type_hash)
        return ""

    def destroy_node(self):
        if not self.writer.closed:
            self.writer.add_metadata(RECORDER_METADATA, self.gaps.as_metadata())
            summary = self.writer.close()
            lost = sum(self.gaps.dropped.values())
            text = f"wrote {summary.message_count} messages to {summary.path}" + (
                f"; lost {lost} ({self.gaps.dropped})" if lost else "; lost none")
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT/SIGTERM /rosout is gone; the console still is not
                print(f"[recorder_node] {text}", file=sys.stderr, flush=True)
        return super().destroy_node()


def main(args=None):
    raise SystemExit(run(RecorderNode, args))


def cli_main(argv=None):
    """``tripod-record OUT.mcap [--topics T ...] [--run-info k=v ...] [--ros-args ...]`` or
    ``tripod-record --recover CUT.mcap FIXED.mcap``."""
    import argparse
    import sys

    from tripod_bringup.recorder import recover
    from tripod_bringup.recording import RecordingError
    from tripod_bringup.version import add_version_argument
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    own = argv[:len(argv) - len(ros_args)]
    p = argparse.ArgumentParser(prog="tripod-record", description=__doc__.split("\n")[0])
    add_version_argument(p)
    p.add_argument("output", nargs="?", help="MCAP file to write")
    p.add_argument("--topics", nargs="+", help="topics to record (default: all of the contract)")
    p.add_argument("--run-info", nargs="+", default=[], metavar="KEY=VALUE")
    p.add_argument("--recover", nargs=2, metavar=("CUT", "FIXED"),
                   help="rewrite the readable part of a cut-off recording as a complete file")
    a = p.parse_args(own)
    if a.recover:
        try:
            s = recover(*a.recover)
        except RecordingError as exc:
            print(f"tripod-record: {exc}", file=sys.stderr)
            raise SystemExit(1)
        print(f"recovered {s.message_count} messages into {s.path}")
        raise SystemExit(0)
    if not a.output:
        p.error("give the output file (or --recover CUT FIXED)")
    params = [f"output:={a.output}"]
    if a.topics:
        params.append(f"topics:=[{','.join(a.topics)}]")
    if a.run_info:
        params.append("run_info:=[" + ",".join(f"'{x}'" for x in a.run_info) + "]")
    args = ["tripod-record", "--ros-args"] + [x for q in params for x in ("-p", q)]
    raise SystemExit(run(RecorderNode, args + ros_args[1:]))


if __name__ == "__main__":
    main()
