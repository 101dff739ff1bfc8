"""The recorder's receive path: the rclpy side of recorder_node, apart from it for its length.

A receive thread waits on the recorder's subscriptions (one rcl wait set) and takes every
message that is there in TAKE_BATCH_S batches, handing bytes and message info to the sink
(`recorder.RecordingSink`); the executor the node is spun by never sees these subscriptions
(`TakenByTheNode`). What it feeds, and what decides, is pure and tested without ROS
(recorder.py: `ReceiveStalls`, `DrainWait`, the sink). Measured (`bench/recorder.py`, the
loop's traffic at 1x): the whole process about 46 us of CPU per message (receive thread 11,
writer 15), where the executor's callbacks writing the file took about 126.
"""
from __future__ import annotations

import threading
import time

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile

from tripod_bringup.recording.recorder import name_os_thread
from tripod_msgs_py import qos, topics
from tripod_runtime.realtime import realtime_priority_from_env

TAKE_WAIT_NS = 50_000_000  # the receive thread looks for new subscriptions and a stop this often
# after the first message of a burst, the receive thread waits this long and then takes every
# topic's messages at once: a wait set and its wake-up per 2 ms, not per message (measured,
# bench/recorder.py: 33 us of the receive thread's CPU per message without, 8 us with); what
# arrives meanwhile waits in the reader queues (queue_depth), the log time is the middleware's
TAKE_BATCH_S = 0.002


def recorder_qos(topic: str, depth: int) -> QoSProfile:
    """The contract's reliability and durability of ``topic``, a reader queue ``depth`` deep."""
    offered = qos.TOPIC_QOS[topic]
    return QoSProfile(history=offered.history, depth=depth,
                      reliability=offered.reliability, durability=offered.durability)


def writer_priority() -> int:
    """The writer thread's SCHED_FIFO priority: one below the process's ($TRIPOD_RT_PRIORITY,
    tripod-launch's `recorder_priority`), so that it never delays the receive path or the
    middleware's threads, yet no normal process preempts it while it holds the interpreter
    lock the receive thread waits for; 0 (normal scheduling) below 2."""
    try:
        priority = realtime_priority_from_env()
    except ValueError:  # (tripod_runtime.process.run refuses it before the node is built)
        return 0
    return priority - 1 if priority > 1 else 0


class TakenByTheNode(CallbackGroup):
    """The callback group of the recorder's subscriptions: no executor may execute them
    (rclpy's executors leave an entity out of their wait set when its group says so), the
    node's receive thread takes their messages."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class Receiver:
    """The receive thread over the subscriptions ``node`` makes by `subscribe` (or `add`ed);
    ``drain`` (`DrainWait`) hears of every batch; ``on_error(exc)`` is told when receiving
    stopped on an error (kept in ``error``). `start` hands it the sink's ``put`` and the
    `ReceiveStalls`."""

    def __init__(self, node, drain, on_error):
        self._node, self._context = node, node.context
        self.drain, self._on_error = drain, on_error
        self._group = TakenByTheNode()
        self.taken: list[tuple[str, object]] = []  # (topic, rclpy Subscription)
        self._taking = threading.Event()  # cleared: hold (`hold`)
        self._taking.set()
        self._held = threading.Event()
        self._stop = threading.Event()
        self.error: Exception | None = None
        self._thread = threading.Thread(target=self._loop, name="recorder-receive", daemon=True)

    def subscribe(self, topic: str, depth: int) -> None:
        """Subscribe ``node`` to contract topic ``topic`` (under its namespace) as raw bytes,
        with the contract's reliability and durability and a reader queue ``depth`` deep,
        taken by this thread (no executor runs it)."""
        sub = self._node.create_subscription(
            topics.topic_type(topic), topics.node_topic(topic), lambda *_: None,
            recorder_qos(topic, depth), raw=True, callback_group=self._group)
        self.add(topic, sub)

    def add(self, topic: str, sub) -> None:
        self.taken = self.taken + [(topic, sub)]  # (a new list: the receive thread's copy)

    def publisher_count(self, topic: str) -> int:
        """Publishers matched to the subscription of ``topic`` (0: not subscribed, or its
        subscription destroyed at shutdown: nothing to judge by)."""
        for name, sub in self.taken:
            if name == topic:
                try:
                    return sub.get_publisher_count()
                except Exception:  # noqa: BLE001 (destroyed at shutdown)
                    return 0
        return 0

    def start(self, put, stalls) -> None:
        self._put, self.stalls = put, stalls
        self._thread.start()

    def _loop(self) -> None:
        """The receive path: wait on every subscription, take all that is there, hand it to
        the sink; per message one take and one append."""
        name_os_thread("rec.receive")
        put, stalls = self._put, self.stalls
        taken, wait_set = None, None
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                stalls.turn(now)
                if not self._taking.is_set():
                    self._held.set()
                    self._taking.wait()
                    self._held.clear()
                if taken is not self.taken:
                    taken = self.taken
                    handles = [(t, s.handle, s.msg_type) for t, s in taken]
                    wait_set = _rclpy.WaitSet(len(handles), 0, 0, 0, 0, 0, self._context.handle)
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
            if not self._stop.is_set() and self._context.ok():
                self.error = exc
                self._on_error(exc)

    def stop(self) -> None:
        """Stop the thread, then take what the reader queues still hold (in-process: nobody
        asked `drained`) on the calling thread."""
        self._stop.set()
        self._taking.set()
        self._thread.join()
        if self.error is not None or not self._context.ok():
            return
        for topic, sub in self.taken:
            try:
                while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                    self._put(topic, got[0], got[1])
            except Exception:  # noqa: BLE001 (a subscription already gone: nothing to take)
                continue

    def hold(self, timeout_s: float = 10.0) -> bool:
        """Test hook: the thread takes nothing until `release` (a recorder starved of CPU:
        what comes meanwhile waits in the reader queues, ``queue_depth``, and the middleware
        drops the oldest past it); True once it holds."""
        self._taking.clear()
        return self._held.wait(timeout_s)

    def release(self) -> None:
        self._taking.set()
