"""Shared pieces of the fault tests (issue 7): the launcher's node arguments, a probe that
subscribes to every output topic and checks that nothing non-finite goes out, and spinning."""
from __future__ import annotations

import math
import time
from collections import defaultdict

import numpy as np
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

import tripod_bringup.launch.arguments as launch_arguments
import tripod_bringup.launch.planning as planning
from tripod_bringup.launch.nodes import build_nodes
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.spinning import make_executor

ADVERSARY_FRAME = "adversary"  # frame_id of the test's bad messages: the probe skips them
WARN = 30  # rcl_interfaces/Log level of a warning
ROSOUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def node_args(*launcher_args: str, nodes=("sim_node", "estimator_node", "controller_node"),
              extra: dict[str, list[str]] | None = None) -> dict[str, list[str]]:
    """The ROS arguments tripod-launch gives each node (config/*.yaml), plus ``extra``."""
    p = planning.plan(launch_arguments.parse_args(["--quiet", *launcher_args]))
    out = {}
    for name in nodes:
        out[name] = list(p.args[name]) + list((extra or {}).get(name, []))
    return out


def non_finite_fields(msg, prefix: str = "") -> list[str]:
    """Names of every float field or float array element of ``msg`` that is NaN or Inf
    (recursively), and of DiagnosticStatus values that spell a non-finite number.

    JointState, the 500 Hz bulk of the traffic, has a fast path (its float fields are the
    three arrays; a clock has none): the probe must keep up with the pipeline it checks, or
    on the EventsExecutor its backlog would delay every timer of the test."""
    if isinstance(msg, JointState):
        return [f"{prefix}{f}" for f in ("position", "velocity", "effort")
                if not np.isfinite(np.frombuffer(getattr(msg, f), dtype=np.float64)).all()]
    if isinstance(msg, Clock):
        return []
    bad = []
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        full = f"{prefix}{name}"
        if hasattr(v, "get_fields_and_field_types"):
            bad += non_finite_fields(v, full + ".")
        elif isinstance(v, float):
            if not math.isfinite(v):
                bad.append(full)
        elif isinstance(v, (list, tuple)) and v and hasattr(v[0], "get_fields_and_field_types"):
            for i, item in enumerate(v):
                bad += non_finite_fields(item, f"{full}[{i}].")
        elif hasattr(v, "__len__") and not isinstance(v, (str, bytes, list)):
            a = np.asarray(v)
            if a.dtype.kind == "f" and not np.isfinite(a).all():
                bad.append(full)
        elif name == "value" and isinstance(v, str):  # diagnostic_msgs/KeyValue
            if v.strip().lower() in ("nan", "inf", "-inf", "+inf", "infinity"):
                bad.append(full)
    return bad


class Probe(Node):
    """Subscribes to every topic of the contract and to /rosout; records what came out."""

    def __init__(self, *, context, name: str = "fault_probe", skip=()):
        """``skip``: topics not to listen to (an input under a flood: the probe checks what
        the nodes publish, and its own per-message checks must not be what falls behind)."""
        super().__init__(name, context=context)
        self.counts: dict[str, int] = defaultdict(int)
        self.non_finite: list[tuple[str, list[str]]] = []
        self.diagnostics: dict[str, dict] = {}     # status name -> latest values
        self.logs: list[Log] = []
        self.messages: dict[str, list] = defaultdict(list)
        self.keep = set()                          # topics whose messages are kept
        self.clock_wall: list[tuple[float, float]] = []   # (wall s, sim s)
        for topic, msg_type in topics.TOPIC_TYPES.items():
            if topic in skip:
                continue
            self.create_subscription(msg_type, topic, self._callback(topic),
                                     qos.TOPIC_QOS[topic] if topic != topics.CLOCK else
                                     qos.CLOCK_QOS)
        self.create_subscription(Log, "/rosout", self.logs.append, ROSOUT_QOS)

    def _callback(self, topic: str):
        def on_message(msg) -> None:
            if getattr(getattr(msg, "header", None), "frame_id", "") == ADVERSARY_FRAME:
                return
            if topic == topics.CLOCK:  # the sim's clock only: valid and steady
                try:
                    t_s = conv.clock_from_msg(msg)
                except ValueError:
                    return
                if self.clock_wall and not 0 <= t_s - self.clock_wall[-1][1] < 0.5:
                    return
                self.clock_wall.append((time.monotonic(), t_s))
            self.counts[topic] += 1
            bad = non_finite_fields(msg)
            if bad:
                self.non_finite.append((topic, bad))
            if topic == topics.DIAGNOSTICS:
                self.diagnostics.update(conv.counters_from_msg(msg))
            if topic in self.keep:
                self.messages[topic].append(msg)
        return on_message

    def sim_time_s(self) -> float:
        return self.clock_wall[-1][1] if self.clock_wall else 0.0

    def warnings(self, node: str, text: str) -> list[str]:
        return [m.msg for m in self.logs if m.level >= WARN and m.name == node and text in m.msg]


class Pipeline:
    """The nodes of ``args`` plus extra test nodes in one executor; ``close()`` destroys them."""

    def __init__(self, context, args: dict[str, list[str]]):
        self.context = context
        self.nodes = build_nodes(args, context=context)
        # a recorder needs an executor that passes the message info (ros_runtime)
        info = any(getattr(n, "NEEDS_MESSAGE_INFO", False) for n in self.nodes.values())
        self.executor = make_executor(context, message_info=info)
        for n in self.nodes.values():
            self.executor.add_node(n)
        self.extra: list[Node] = []

    def add(self, node: Node) -> Node:
        self.extra.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        for n in list(self.nodes.values()) + self.extra:
            self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown()
