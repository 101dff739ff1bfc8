"""recorder_node: records the contract's topics into a rosbag2-compatible MCAP (issues 6, 24).

A sink (issue 24): it subscribes with ``raw=True`` (the CDR bytes as they arrived, nothing
deserialized or re-serialized) to every topic of the ``topics`` parameter, each with the
contract's reliability and durability and a deep reader queue (``queue_depth``), and takes
the messages itself: a receive thread waits on the subscriptions (one rcl wait set) and
takes every message that is there in 2 ms batches, handing bytes and message info to a
`RecordingSink`, whose writer thread does the rest (stamp, loss accounting, MCAP chunks,
compression, indexes). The executor the node is spun by never sees these subscriptions
(`_TakenByTheNode`): it runs the node's timers only. Measured (`bench/recorder.py`, the
loop's traffic at 1x): the whole process, middleware threads included, about 46 us of CPU
per message (receive thread 11, writer 15), where the executor's callbacks writing the file
took about 126.

Log time: the middleware's receive time (system clock, ns); publish time: the stamp the
message starts with. Each channel carries its type hash (``topic_type_hash``, as rosbag2
writes it). Gaps in a publisher's sequence numbers are the recorder's own losses
(`SequenceGaps`); with the messages it received but could not write (its writer far behind,
``max_queued_mb``), the end of a stream its publishers counted on /diagnostics but that
never came, and a receive thread that could not run (``stall_s``) they are warned, throttled,
and written at the end with the count received per topic (``tripod_recorder`` metadata
record, read back as `recording.RecorderAccount`), and said on stderr when the node stops. On
SIGINT or SIGTERM it first takes what is still queued for it (until nothing came for
DRAIN_QUIET_S, at most DRAIN_MAX_S), then finishes the file (`destroy_node`, also on
shutdown): every message handed to the writer is written first.

Namespaces (issue 18): it records the run of its own namespace (``-r __ns:=/run1``:
/run1/joint_states, ...) under the contract's names (/joint_states), so that every recording
reads alike wherever its run ran (the analysis, the player, the Foxglove layout, rosbags), and
writes the namespace into the ``tripod_run`` record (``namespace``).
"""
from __future__ import annotations

import sys
import threading
import time

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

from tripod_bringup.recording.mcap_file import RECORDER_METADATA
from tripod_bringup.recording.recorder import (
    ChannelSpec,
    DrainWait,
    McapRecordingWriter,
    ReceiveStalls,
    RecorderConfig,
    RecordingSink,
    name_os_thread,
    parse_run_info,
)
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import SEQUENCE_STAMPED_TYPES
from tripod_msgs_py.mcap_schema import ros2msg_schema
from tripod_runtime.counters import Rejections
from tripod_runtime.parameters import declare_config, node_options
from tripod_runtime.process import run
from tripod_runtime.realtime import realtime_priority_from_env

DRAIN_QUIET_S = 0.3  # on SIGINT/SIGTERM: take what is queued until nothing came for this long
TAKE_WAIT_NS = 50_000_000  # the receive thread looks for new subscriptions and a stop this often
# after the first message of a burst, the receive thread waits this long and then takes every
# topic's messages at once: a wait set and its wake-up per 2 ms, not per message (measured,
# bench/recorder.py: 33 us of the receive thread's CPU per message without, 8 us with); what
# arrives meanwhile waits in the reader queues (queue_depth), the log time is the middleware's
TAKE_BATCH_S = 0.002
WRITE_POLL_S = 0.02  # the writer thread writes what was handed over this often (no wake-ups)


def _recorder_qos(topic: str, depth: int) -> QoSProfile:
    offered = qos.TOPIC_QOS[topic]
    return QoSProfile(history=offered.history, depth=depth,
                      reliability=offered.reliability, durability=offered.durability)


def _writer_priority() -> int:
    """The writer thread's SCHED_FIFO priority: one below the process's ($TRIPOD_RT_PRIORITY,
    tripod-launch's `recorder_priority`), so that it never delays the receive path or the
    middleware's threads, yet no normal process preempts it while it holds the interpreter
    lock the receive thread waits for; 0 (normal scheduling) below 2."""
    try:
        priority = realtime_priority_from_env()
    except ValueError:  # (tripod_runtime.process.run refuses it before the node is built)
        return 0
    return priority - 1 if priority > 1 else 0


class _TakenByTheNode(CallbackGroup):
    """The callback group of the recorder's subscriptions: no executor may execute them
    (rclpy's executors leave an entity out of their wait set when its group says so), the
    node's receive thread takes their messages."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class RecorderNode(Node):
    # the node's own executor runs its timers only; a SingleThreadedExecutor, as for every
    # node that reads message info (tripod_runtime.spinning.make_executor), wherever it is spun
    NEEDS_MESSAGE_INFO = True
    DRAIN_MAX_S = 10.0  # process.run: at most this long taking the queue after a stop

    def __init__(self, **kwargs):
        super().__init__("recorder_node", **node_options(**kwargs))
        self.cfg: RecorderConfig = declare_config(self, {"": RecorderConfig})[""]
        self.rejections = Rejections(self)
        self.drain = DrainWait(DRAIN_QUIET_S, now_s=time.monotonic())  # (`drained`)
        self._taken_group = _TakenByTheNode()
        self._taken: list[tuple[str, object]] = []  # (topic, rclpy Subscription)
        self._publishers_of = {}  # topic -> its subscription (matched publishers)
        truth = topics.GROUND_TRUTH_STATE
        self._gated = truth in self.cfg.topics and bool(self.cfg.matched_first)
        for topic in self.cfg.topics:  # first: the type hash is read from the subscriptions
            if not (self._gated and topic == truth):
                self._subscribe(topic)
        specs = []
        for topic in self.cfg.topics:
            schema = ros2msg_schema(topics.topic_type(topic))
            specs.append(ChannelSpec(topic=topic, schema_name=schema.name,
                                     schema_data=schema.data,
                                     offered_qos_yaml=qos.topic_offered_qos_yaml(topic),
                                     type_hash=self._type_hash(topic)))
        run_info = {**parse_run_info(self.cfg.run_info), "started_wall_ns": str(time.time_ns()),
                    "recorder_topics": " ".join(self.cfg.topics),
                    "namespace": self.get_namespace()}
        writer = McapRecordingWriter(
            self.cfg.output, specs, run_info=run_info, flush_period_s=self.cfg.flush_period_s,
            chunk_size_bytes=self.cfg.chunk_size_bytes, compression=self.cfg.compression)
        self.sink = RecordingSink(
            writer, schema_names={c.topic: c.schema_name for c in specs},
            in_sequence={c.topic: c.schema_name in SEQUENCE_STAMPED_TYPES for c in specs},
            publishers=self._publisher_count,
            max_queued_bytes=int(self.cfg.max_queued_mb * 1024 * 1024),
            on_gap=self._warn_lost, on_reject=self.rejections.reject,
            on_error=self._write_failed, poll_s=WRITE_POLL_S,
            diagnostics_topic=topics.DIAGNOSTICS, writer_priority=_writer_priority())
        self._taking = threading.Event()  # cleared: hold (`hold_receiving`)
        self._taking.set()
        self._receive_held = threading.Event()
        self._stop_taking = threading.Event()
        self._take_error: Exception | None = None
        self.stalls = ReceiveStalls(self.cfg.stall_s, now_s=time.monotonic())
        self._receiver = threading.Thread(target=self._take_loop, name="recorder-receive",
                                          daemon=True)
        self._receiver.start()
        if self._gated:
            self._gate_deadline = time.monotonic() + self.cfg.matched_first_s
            self._gate = self.create_timer(0.02, self._open_gate)
        self.get_logger().info(f"recording {len(self.cfg.topics)} topics to {self.cfg.output}")

    @property
    def writer(self) -> McapRecordingWriter:
        return self.sink.writer

    @property
    def gaps(self):
        return self.sink.gaps

    def _subscribe(self, topic: str) -> None:
        sub = self.create_subscription(
            topics.topic_type(topic), topics.node_topic(topic), lambda *_: None,
            _recorder_qos(topic, self.cfg.queue_depth), raw=True,
            callback_group=self._taken_group)
        self._publishers_of[topic] = sub
        self._taken = self._taken + [(topic, sub)]  # (a new list: the receive thread's copy)

    def _publisher_count(self, topic: str) -> int:
        sub = self._publishers_of.get(topic)
        try:
            return sub.get_publisher_count() if sub is not None else 0
        except Exception:  # noqa: BLE001 (destroyed at shutdown: nothing to judge by)
            return 0

    def _take_loop(self) -> None:
        """The receive path: wait on every subscription, take all that is there, hand it to
        the sink; per message one take and one append."""
        name_os_thread("rec.receive")
        put, stalls = self.sink.put, self.stalls
        taken, wait_set = None, None
        try:
            while not self._stop_taking.is_set():
                now = time.monotonic()
                stalls.turn(now)
                if not self._taking.is_set():
                    self._receive_held.set()
                    self._taking.wait()
                    self._receive_held.clear()
                if taken is not self._taken:
                    taken = self._taken
                    handles = [(t, s.handle, s.msg_type) for t, s in taken]
                    wait_set = _rclpy.WaitSet(len(handles), 0, 0, 0, 0, 0, self.context.handle)
                wait_set.clear_entities()
                for _, handle, _ in handles:
                    wait_set.add_subscription(handle)
                wait_set.wait(TAKE_WAIT_NS)
                if not wait_set.get_ready_entities("subscription"):
                    continue
                time.sleep(TAKE_BATCH_S)
                msg = None
                for topic, handle, msg_type in handles:
                    first = msg
                    while (got := handle.take_message(msg_type, True)) is not None:
                        put(topic, got[0], got[1])
                        msg = got
                    if msg is not first:
                        stalls.fed(topic, now)
                if msg is not None:
                    self.drain.received(time.monotonic(),
                                        int(msg[1].get("received_timestamp") or 0))
        except Exception as exc:  # noqa: BLE001 (a shut-down context: said at the end)
            if not self._stop_taking.is_set() and self.context.ok():
                self._take_error = exc
                self.get_logger().error(f"the recorder stopped receiving: "
                                        f"{type(exc).__name__}: {exc}")

    def _take_rest(self) -> None:
        """What the reader queues still hold when the node is destroyed (in-process: nobody
        asked `drained`), taken by the destroying thread."""
        if self._take_error is not None or not self.context.ok():
            return
        for topic, sub in self._taken:
            try:
                while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                    self.sink.put(topic, got[0], got[1])
            except Exception:  # noqa: BLE001 (a subscription already gone: nothing to take)
                continue

    def hold_receiving(self, timeout_s: float = 10.0) -> bool:
        """Test hook: the receive thread takes nothing until `release_receiving` (a recorder
        starved of CPU: what comes meanwhile waits in the reader queues, ``queue_depth``, and
        the middleware drops the oldest past it); True once it holds."""
        self._taking.clear()
        return self._receive_held.wait(timeout_s)

    def release_receiving(self) -> None:
        self._taking.set()

    def _open_gate(self) -> None:
        """Subscribe to the truth once every ``matched_first`` topic's publisher has matched
        (or the wait is over, said): the simulator starts its run on that subscription."""
        waiting = [topics.node_topic(t) for t in self.cfg.matched_first
                   if self._publisher_count(t) < 1]
        if waiting and time.monotonic() < self._gate_deadline:
            return
        if waiting:
            self.get_logger().warning(f"no publisher matched on {waiting} within "
                                      f"{self.cfg.matched_first_s:g} s: recording without it")
        self._gate.cancel()
        self._subscribe(topics.GROUND_TRUTH_STATE)

    def drained(self) -> bool:
        """What was queued when the stop came is taken (`DrainWait`). process.run asks after
        a stop; tripod-launch stops the recorder after the nodes it records, and a recorder
        that fell behind under load would otherwise lose the end of the run. (The sink writes
        what it holds at close.)"""
        return self.drain.drained(time.monotonic(), time.time_ns())

    def _warn_lost(self, topic: str, lost: int) -> None:
        self.get_logger().warning(
            f"lost messages on {topic}: {lost} so far (publisher sequence numbers skipped, or "
            "the writer's queue full)", throttle_duration_sec=2.0)

    def _write_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"writing {self.cfg.output} failed ({type(exc).__name__}: "
                                f"{exc}); every later message is counted lost")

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
            self._stop_taking.set()
            self._taking.set()
            self._receiver.join()
            self._take_rest()
            error = self._take_error and (f"receiving stopped: {type(self._take_error).__name__}:"
                                          f" {self._take_error}")
            starved = self.stalls.summary()
            if starved:
                self.get_logger().error(starved)
            summary = self.sink.close(RECORDER_METADATA, "; ".join(
                e for e in (error, starved) if e))
            lost = {t: n for t, n in self.gaps.dropped.items() if n}
            text = f"wrote {summary.message_count} messages to {summary.path}" + (
                f"; lost {sum(lost.values())} ({lost})" if lost else "; lost none") + (
                f"; never received {self.gaps.silent} (published after the match, by their "
                "publishers' counts)" if self.gaps.silent else "")
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT/SIGTERM /rosout is gone; the console still is not
                print(f"[recorder_node] {text}", file=sys.stderr, flush=True)
        return super().destroy_node()


def main(args=None):
    raise SystemExit(run(RecorderNode, args))


def cli_main(argv=None):
    """``tripod-record OUT.mcap [--topics T ...] [--run-info k=v ...] [--ros-args ...]`` or
    ``tripod-record --recover CUT.mcap FIXED.mcap`` (node_cli.record_argv)."""
    from tripod_bringup.recording.mcap_file import RecordingError
    from tripod_bringup.recording.recorder import recover
    from tripod_runtime.node_cli import record_argv
    args = record_argv(sys.argv[1:] if argv is None else argv,
                       description=__doc__.split("\n")[0])
    if isinstance(args, tuple):  # --recover CUT FIXED
        try:
            s = recover(*args)
        except RecordingError as exc:
            print(f"tripod-record: {exc}", file=sys.stderr)
            raise SystemExit(1)
        print(f"recovered {s.message_count} messages into {s.path}")
        raise SystemExit(0)
    raise SystemExit(run(RecorderNode, args))


if __name__ == "__main__":
    main()
