"""The ROS graph around a node (issue 18): who publishes an input, a second simulator
refused, a second run in the namespace counted (the pure rules: `tripod_runtime.sources`).
"""
from __future__ import annotations

import time

from rclpy.node import Node

from tripod_msgs_py import topics
from tripod_runtime.counters import WARN_THROTTLE_S
from tripod_runtime.sources import (
    UNKNOWN_NODE,
    SecondSimulator,
    SecondSource,
    node_fqn,
    second_sources,
)

EXIT_SECOND_RUN = 3  # exit code of a simulator (and tripod-launch) meeting another run


DISCOVERY_POLL_S = 0.02  # the middleware's threads update the graph: poll it, no spin needed


NAMING_WAIT_S = 1.0  # an endpoint is discovered before the name of its node


def publisher_names(node: Node, resolved: str) -> list[str]:
    """Fully qualified names of the nodes with a publisher on ``resolved`` (one per endpoint)."""
    return sorted(node_fqn(i.node_name, i.node_namespace)
                  for i in node.get_publishers_info_by_topic(resolved))


def observe_publishers(node: Node, inputs) -> dict[str, tuple[str, list[str]]]:
    """{contract topic: (name as ``node`` resolves it, `publisher_names`)} of ``inputs``."""
    resolved = {t: node.resolve_topic_name(topics.node_topic(t)) for t in inputs}
    return {t: (r, publisher_names(node, r)) for t, r in resolved.items()}


def wait_for_graph(look, timeout_s: float):
    """What ``look()`` (a query of the ROS graph) finds, as soon as it finds something, or its
    empty answer after ``timeout_s`` wall seconds of discovery (asked at least once)."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = look()
        if found or time.monotonic() >= deadline:
            return found
        time.sleep(DISCOVERY_POLL_S)


def wait_for_publishers(node: Node, name: str, timeout_s: float) -> list[str]:
    """`publisher_names` of topic ``name`` (as ``node`` resolves it) as soon as there is one
    (named within NAMING_WAIT_S, if the graph names them by then), or [] after ``timeout_s``
    of discovery without any."""
    resolved = node.resolve_topic_name(name)
    names = wait_for_graph(lambda: publisher_names(node, resolved), timeout_s)
    if UNKNOWN_NODE in names:
        named = wait_for_graph(lambda: [n for n in [publisher_names(node, resolved)]
                                        if UNKNOWN_NODE not in n], NAMING_WAIT_S)
        names = named[0] if named else names
    return names


def refuse_second_simulator(node: Node, wait_s: float) -> None:
    """Raise `SecondSimulator` if another node publishes the clock ``node`` would publish,
    waiting up to ``wait_s`` for discovery. Called before the node creates any endpoint, so
    that a refused simulator never reaches the running one's nodes."""
    clock = node.resolve_topic_name(topics.node_topic(topics.CLOCK))
    names = wait_for_publishers(node, clock, wait_s)
    if names:
        raise SecondSimulator(clock, names)


def subscriber_nodes(node: Node, publisher) -> set[str] | None:
    """Names of the nodes in ``node``'s namespace with a subscription on ``publisher``'s
    topic, None while no subscription has matched ``publisher``."""
    if not publisher.get_subscription_count():
        return None
    return {i.node_name for i in node.get_subscriptions_info_by_topic(publisher.topic_name)
            if i.node_namespace == node.get_namespace()}


def own_type_hash(node: Node, names) -> str:
    """The type hash (``RIHS01_<sha256>``, as rmw gives it) of ``node``'s own subscription on
    the first topic of ``names`` (as the node names them) it subscribes to; "" for none."""
    for name in names:
        for info in node.get_subscriptions_info_by_topic(name):
            if info.node_name == node.get_name() and info.node_namespace == node.get_namespace():
                return str(info.topic_type_hash)
    return ""


class SourceCheck:
    """Each input of a node comes from one source (issue 18): `check` counts the publishers of
    every input on the graph; more than one is a second run in the namespace, counted
    (``source_conflicts``), named (``source_conflict``, the latest) and logged as an error
    (throttled). A node calls it with its /diagnostics; tripod-launch stops the run on it."""

    def __init__(self, node: Node, inputs):
        self._node = node
        self._inputs = tuple(inputs)
        self._counts = {t: 0 for t in self._inputs}
        self.conflicts = 0
        self.last = ""
        self.found: list[SecondSource] = []

    def check(self) -> list[SecondSource]:
        observed = observe_publishers(self._node, self._inputs)
        self._counts = {t: len(names) for t, (_, names) in observed.items()}
        self.found = second_sources(observed)
        if self.found:
            self.conflicts += 1
            self.last = "; ".join(str(f) for f in self.found)
            self._node.get_logger().error(f"{self.last}: two runs share this namespace",
                                          throttle_duration_sec=WARN_THROTTLE_S)
        return self.found

    def second_source(self) -> str:
        """`check`, for /diagnostics: the second source found now, "" for none."""
        return self.last if self.check() else ""

    def as_counters(self) -> dict[str, int | str]:
        return {**{f"publishers {t}": n for t, n in self._counts.items()},
                "source_conflicts": self.conflicts, "source_conflict": self.last}
