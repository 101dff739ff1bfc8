"""view_node (``tripod-view``): the running stack, live in the Foxglove app, without ROS installed.

Subscribes with ``raw=True`` to the contract's topics (the CDR bytes as they arrived) and hands
them to `FoxgloveRelay`, a WebSocket server of Foxglove's SDK. BEST_EFFORT subscriptions: a
viewer must never make the stack's publishers wait or resend for it (they offer RELIABLE,
which serves a BEST_EFFORT reader too). It serves the run of its own namespace
(``--ros-args -r __ns:=/run1``) under the contract's names, so the Foxglove layout fits every
run (issue 18). The run's nodes' parameters reach the app through `RunParameters` (issue 29):
clients of each node's own ListParameters, GetParameters and SetParameters services.
"""
from __future__ import annotations

import sys
import time
from functools import partial

from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_parameter_events

from tripod_bringup.view.foxglove_relay import (
    FoxgloveRelay,
    ViewConfig,
    app_hint,
    like,
    parameter_name,
    split_parameter_name,
)
from tripod_msgs_py import qos, topics
from tripod_runtime.parameters import declare_config, node_options
from tripod_runtime.process import run

VIEW_DEPTH = 10


def _view_qos(topic: str) -> QoSProfile:
    offered = qos.TOPIC_QOS[topic]
    return QoSProfile(history=offered.history, depth=VIEW_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=offered.durability)


class RunParameters:
    """The parameters of the run's nodes ``nodes`` (in ``node``'s namespace), over their own
    services, for `FoxgloveRelay` (its `ParameterBackend`).

    Called from the Foxglove server's thread: each call sends its requests at once and waits
    for the answers, which ``node``'s executor takes, at most ``timeout_s`` (a node that does
    not answer in time is left out of a listing and its change reported unanswered). A node's
    parameter names are listed once, then its values asked for at each request."""

    POLL_S = 0.005  # how often a waiting call looks at its answers

    def __init__(self, node: Node, nodes, timeout_s: float):
        self._timeout_s = timeout_s
        self._clients = {n: (node.create_client(ListParameters, f"{n}/list_parameters"),
                             node.create_client(GetParameters, f"{n}/get_parameters"),
                             node.create_client(SetParameters, f"{n}/set_parameters"))
                         for n in nodes}
        self._names: dict[str, list[str]] = {}  # by node, once listed

    def _call(self, calls):
        """[(client, request)] -> their responses in order (None: no service, no answer)."""
        futures = [client.call_async(request) if client.service_is_ready() else None
                   for client, request in calls]
        deadline = time.monotonic() + self._timeout_s
        while any(f is not None and not f.done() for f in futures) and \
                time.monotonic() < deadline:
            time.sleep(self.POLL_S)
        out = []
        for (client, _), f in zip(calls, futures):
            if f is not None and not f.done():
                client.remove_pending_request(f)  # a late answer is dropped
            out.append(f.result() if f is not None and f.done() else None)
        return out

    def _listed(self) -> dict[str, list[str]]:
        todo = [n for n in self._clients if n not in self._names]
        answers = self._call([(self._clients[n][0], ListParameters.Request()) for n in todo])
        for n, answer in zip(todo, answers):
            if answer is not None:
                self._names[n] = sorted(answer.result.names)
        return self._names

    def get(self, names):
        if names is None:
            wanted = {n: list(p) for n, p in self._listed().items()}
        else:
            wanted = {}
            for full in names:
                try:
                    node, name = split_parameter_name(full)
                except ValueError:
                    continue
                if node in self._clients:
                    wanted.setdefault(node, []).append(name)
        nodes = list(wanted)
        answers = self._call([(self._clients[n][1], GetParameters.Request(names=wanted[n]))
                              for n in nodes])
        out = {}
        for n, answer in zip(nodes, answers):
            for name, value in zip(wanted[n], answer.values if answer else ()):
                v = parameter_value_to_python(value)
                if v is not None:  # (not set: no such parameter)
                    out[parameter_name(n, name)] = list(v) if isinstance(v, tuple) else v
        return out

    def set(self, values):
        reasons, by_node = {}, {}
        current = self.get(list(values))
        for full, value in values.items():
            try:
                node, name = split_parameter_name(full)
            except ValueError as exc:
                reasons[full] = str(exc)
                continue
            if full not in current:
                reasons[full] = f"{node} has no parameter {name} (or did not answer)"
                continue
            try:
                msg = Parameter(name, value=like(current[full], value)).to_parameter_msg()
            except (TypeError, ValueError) as exc:  # a value no ROS parameter can hold
                reasons[full] = f"{type(exc).__name__}: {exc}"
                continue
            by_node.setdefault(node, []).append((full, msg))
        nodes = list(by_node)
        answers = self._call([(self._clients[n][2], SetParameters.Request(
            parameters=[m for _, m in by_node[n]])) for n in nodes])
        for n, answer in zip(nodes, answers):
            for k, (full, _) in enumerate(by_node[n]):
                result = answer.results[k] if answer else None
                reasons[full] = (f"{n} did not answer within {self._timeout_s:g} s"
                                 if result is None else
                                 "" if result.successful else result.reason)
        return reasons


class ViewNode(Node):
    NEEDS_MESSAGE_INFO = True  # the receive time (tripod_runtime.spinning.make_executor)

    def __init__(self, **kwargs):
        super().__init__("view_node", **node_options(**kwargs))
        self.cfg: ViewConfig = declare_config(self, {"": ViewConfig})[""]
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
    raise SystemExit(run(ViewNode, args))


def cli_main(argv=None):
    """``tripod-view [--host H] [--port P] [--topics T ...] [--ros-args ...]``."""
    from tripod_runtime.node_cli import view_argv
    args = view_argv(sys.argv[1:] if argv is None else argv, host=ViewConfig.host,
                     port=ViewConfig.port, description=__doc__.split("\n")[0])
    raise SystemExit(run(ViewNode, args))


if __name__ == "__main__":
    main()
