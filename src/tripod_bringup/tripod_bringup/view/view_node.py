"""view_node (``tripod-view``): the running stack, live in the Foxglove app, without ROS installed.

Subscribes with ``raw=True`` to the contract's topics (the CDR bytes as they arrived) and hands
them to `FoxgloveRelay`, a WebSocket server of Foxglove's SDK. BEST_EFFORT subscriptions: a
viewer must never make the stack's publishers wait or resend for it (they offer RELIABLE,
which serves a BEST_EFFORT reader too). It serves the run of its own namespace
(``--ros-args -r __ns:=/run1``) under the contract's names, so the Foxglove layout fits every
run (issue 18). The run's nodes' parameters reach the app through `RunParameters` (issue 29,
run_parameters.py).
"""
from __future__ import annotations

import sys
import time
from functools import partial

from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_parameter_events

from tripod_bringup.view.foxglove_relay import FoxgloveRelay, ViewConfig, app_hint, parameter_name
from tripod_bringup.view.run_parameters import RunParameters
from tripod_msgs_py import qos, topics
from tripod_runtime import parameters as rt_parameters
from tripod_runtime import process

VIEW_DEPTH = 10


def _view_qos(topic: str) -> QoSProfile:
    offered = qos.TOPIC_QOS[topic]
    return QoSProfile(history=offered.history, depth=VIEW_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=offered.durability)


class ViewNode(Node):
    NEEDS_MESSAGE_INFO = True  # the receive time (tripod_runtime.spinning.make_executor)

    def __init__(self, **kwargs):
        super().__init__("view_node", **rt_parameters.node_options(**kwargs))
        self.cfg: ViewConfig = rt_parameters.declare_config(self, {"": ViewConfig})[""]
        self.relay = FoxgloveRelay(self.cfg, RunParameters(
            self, self.cfg.parameter_nodes, self.cfg.parameter_timeout_s))
        ns = self.get_namespace().rstrip("/")
        self._watched = {f"{ns}/{n}": n for n in self.cfg.parameter_nodes}  # full name: name
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event,
                                 qos_profile_parameter_events)  # (rclpy's: not namespaced)
        for topic in self.cfg.topics:
            self.create_subscription(topics.topic_type(topic), topics.node_topic(topic),
                                     partial(self._on_message, topic), _view_qos(topic),
                                     raw=True)
        # stdout, not the log: a user (and the test) reads the address from it
        print(f"tripod-view: serving {len(self.cfg.topics)} topics of namespace "
              f"{self.get_namespace()} on {self.relay.url}\n"
              f"tripod-view: parameters of {', '.join(self.cfg.parameter_nodes)}\n"
              f"tripod-view: {app_hint(self.relay.url)}", flush=True)

    def _on_message(self, topic: str, data: bytes, info) -> None:
        received_ns = int(info.get("received_timestamp", 0)) or time.time_ns()
        self.relay.forward(topic, data, received_ns=received_ns)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        node = self._watched.get(event.node)
        if node is None:
            return
        changed = {parameter_name(node, p.name): parameter_value_to_python(p.value)
                   for p in (*event.new_parameters, *event.changed_parameters)}
        if changed:
            self.relay.parameters_changed(changed)

    def destroy_node(self):
        self.relay.close()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(process.run(ViewNode, args))


def cli_main(argv=None):
    """``tripod-view [--host H] [--port P] [--topics T ...] [--ros-args ...]``."""
    from tripod_runtime.node_cli import view_argv
    args = view_argv(sys.argv[1:] if argv is None else argv, host=ViewConfig.host,
                     port=ViewConfig.port, description=__doc__.split("\n")[0])
    raise SystemExit(process.run(ViewNode, args))


if __name__ == "__main__":
    main()
