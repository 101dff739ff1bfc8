"""The run's nodes' parameters for tripod-view (issue 29), over each node's own services.

The rclpy side of view_node, apart from it for its length (STYLE.md 6: the shell holds its
subscriptions and the relay): clients of ListParameters, GetParameters and SetParameters.
"""
from __future__ import annotations

import time

from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python

from tripod_bringup.view.foxglove_relay import like, parameter_name, split_parameter_name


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
