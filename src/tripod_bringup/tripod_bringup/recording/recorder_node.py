"""recorder_node: records the contract's topics into a rosbag2-compatible MCAP (issues 6, 24).

A sink (issue 24): it subscribes with ``raw=True`` (the CDR bytes as they arrived, nothing
deserialized or re-serialized) to every topic of the ``topics`` parameter, each with the
contract's reliability and durability and a deep reader queue (``queue_depth``), and takes
the messages itself (`recorder_receive.Receiver`: a thread on one rcl wait set, 2 ms batches;
the executor runs the node's timers only), handing them to a `RecordingSink`, whose writer
thread does the rest (stamp, loss accounting, MCAP chunks, compression, indexes).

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
import time

from rclpy.node import Node

from tripod_bringup.recording.recorder import (
    DrainWait,
    ReceiveStalls,
    RecorderConfig,
    TruthGate,
    channel_specs,
    finish_recording,
    open_sink,
    recover_command,
    same_type_first,
    subscribed_first,
)
from tripod_bringup.recording.recorder_receive import Receiver, writer_priority
from tripod_msgs_py import topics
from tripod_runtime import counters, graph, parameters, process

DRAIN_QUIET_S = 0.3  # on SIGINT/SIGTERM: take what is queued until nothing came for this long
WRITE_POLL_S = 0.02  # the writer thread writes what was handed over this often (no wake-ups)


class RecorderNode(Node):
    # the node's own executor runs its timers only; a SingleThreadedExecutor, as for every
    # node that reads message info (tripod_runtime.spinning.make_executor), wherever it is spun
    NEEDS_MESSAGE_INFO = True
    DRAIN_MAX_S = 10.0  # tripod_runtime.process.run: at most this long taking the queue
    #                     after a stop

    def __init__(self, **kwargs):
        super().__init__("recorder_node", **parameters.node_options(**kwargs))
        self.cfg: RecorderConfig = parameters.declare_config(self, {"": RecorderConfig})[""]
        self.rejections = counters.Rejections(self)
        self.drain = DrainWait(DRAIN_QUIET_S, now_s=time.monotonic())  # (`drained`)
        self.receiver = Receiver(self, self.drain, on_error=self._receive_failed)
        for topic in subscribed_first(self.cfg):  # first: the type hash is read from them
            self.receiver.subscribe(topic, self.cfg.queue_depth)
        self.sink = open_sink(
            self.cfg, channel_specs(self.cfg.topics, self._type_hash),
            namespace=self.get_namespace(), started_wall_ns=time.time_ns(),
            publishers=self.receiver.publisher_count, on_gap=self._warn_lost,
            on_reject=self.rejections.reject, on_error=self._write_failed, poll_s=WRITE_POLL_S,
            writer_priority=writer_priority())
        self.stalls = ReceiveStalls(self.cfg.stall_s, now_s=time.monotonic())
        self.receiver.start(self.sink.put, self.stalls)
        self.gate = TruthGate.for_config(self.cfg, now_s=time.monotonic())  # None: not gated
        if self.gate is not None:
            self._gate = self.create_timer(0.02, self._open_gate)
        self.get_logger().info(f"recording {len(self.cfg.topics)} topics to {self.cfg.output}")

    def _open_gate(self) -> None:
        """Subscribe to the truth once every ``matched_first`` topic's publisher has matched
        (or the wait is over, said): the simulator starts its run on that subscription."""
        waiting = self.gate.check(time.monotonic(), self.receiver.publisher_count)
        if waiting is None:
            return
        if waiting:
            self.get_logger().warning(self.gate.missed(waiting))
        self._gate.cancel()
        self.receiver.subscribe(topics.GROUND_TRUTH_STATE, self.cfg.queue_depth)

    def drained(self) -> bool:
        """What was queued when the stop came is taken (`DrainWait`).
        tripod_runtime.process.run asks after a stop; tripod-launch stops the recorder after
        the nodes it records, and a recorder that fell behind under load would otherwise lose
        the end of the run. (The sink writes what it holds at close.)"""
        return self.drain.drained(time.monotonic(), time.time_ns())

    def _warn_lost(self, topic: str, lost: int) -> None:
        self.get_logger().warning(
            f"lost messages on {topic}: {lost} so far (publisher sequence numbers skipped, or "
            "the writer's queue full)", throttle_duration_sec=2.0)

    def _receive_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"the recorder stopped receiving: {type(exc).__name__}: {exc}")

    def _write_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"writing {self.cfg.output} failed ({type(exc).__name__}: "
                                f"{exc}); every later message is counted lost")

    def _type_hash(self, topic: str) -> str:
        """RIHS01_<sha256> of the topic's type, as rmw gives it for this node's subscription
        (rosbag2 writes its publishers': the same type, the same hash); for the truth, not
        subscribed yet when gated, that of another topic of its type."""
        return graph.own_type_hash(self, [topics.node_topic(t) for t in
                                          same_type_first(topic, self.cfg.topics)])

    def destroy_node(self):
        if not self.sink.writer.closed:
            self.receiver.stop()
            starved, text = finish_recording(self.sink, self.stalls, self.receiver.error)
            if starved:
                self.get_logger().error(starved)
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT/SIGTERM /rosout is gone; the console still is not
                print(f"[recorder_node] {text}", file=sys.stderr, flush=True)
        return super().destroy_node()


def main(args=None):
    raise SystemExit(process.run(RecorderNode, args))


def cli_main(argv=None):
    """``tripod-record OUT.mcap [--topics T ...] [--run-info k=v ...] [--ros-args ...]`` or
    ``tripod-record --recover CUT.mcap FIXED.mcap`` (node_cli.record_argv)."""
    from tripod_runtime.node_cli import record_argv
    args = record_argv(sys.argv[1:] if argv is None else argv,
                       description=__doc__.split("\n")[0])
    raise SystemExit(recover_command(*args) if isinstance(args, tuple)  # --recover CUT FIXED
                     else process.run(RecorderNode, args))


if __name__ == "__main__":
    main()
