"""Parameters of a node shell: config dataclasses built from the node's parameters, the
defaults declared, live changes judged (STYLE.md conventions 5 and 18), and the Node options
of every shell (the namespace's clock, issue 18).
"""
from __future__ import annotations

from rclpy.node import Node

from tripod_common.params import LiveParameters, build_sections, defaults_as_parameters
from tripod_msgs_py import topics
from tripod_runtime.counters import WARN_THROTTLE_S

# remap rule /clock:=clock: rclpy's absolute /clock into the node's namespace (topics docstring)
CLOCK_RULE = f"{topics.CLOCK}:={topics.CLOCK.lstrip('/')}"


def node_options(**kwargs) -> dict:
    """The Node keyword arguments of every node shell: ``kwargs`` (the caller's), under which
    `declare_config` can see every given parameter, and with `CLOCK_RULE` after the
    node's own arguments: rclpy's TimeSource then follows the clock of the node's namespace
    (issue 18), unless a rule of the user's for /clock comes first (rcl applies the first
    matching rule; `run` passes the process's ROS arguments as the node's own)."""
    cli_args = [*(kwargs.pop("cli_args", None) or []), "--ros-args", "-r", CLOCK_RULE]
    return {"automatically_declare_parameters_from_overrides": True, "cli_args": cli_args,
            **kwargs}


def contract_publisher(node: Node, topic: str):
    """The node's publisher of contract topic ``topic``: its message type, under the node's
    namespace (`topics.node_topic`), offering the contract's QoS with a writer's history
    (`qos.offered`)."""
    from tripod_msgs_py import qos
    return node.create_publisher(topics.topic_type(topic), topics.node_topic(topic),
                                 qos.offered(qos.TOPIC_QOS[topic]))


def declare_config(node: Node, sections: dict[str, type]) -> dict:
    """Build the node's config sections from the parameters it was started with, then declare
    the remaining defaults so that ``ros2 param list`` shows every parameter.

    The node must be created with `node_options()`. Raises ParameterError (unknown name,
    wrong type, broken rule).
    """
    built = build_sections(node.get_name(), sections, given_parameters(node))
    declare_defaults(node, defaults_as_parameters(sections))
    return built


def given_parameters(node: Node) -> dict:
    """{name: value} of every parameter the node has (flat, dotted names)."""
    return {name: p.value for name, p in node.get_parameters_by_prefix("").items()}


def declare_defaults(node: Node, defaults: dict) -> None:
    """Declare each parameter of ``defaults`` the node was not given, with its default."""
    for name, default in defaults.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, default)


def accept_live_changes(node: Node, build, live, *, live_what: str) -> LiveParameters:
    """The node's `LiveParameters` over its parameters as they stand, answering every
    parameter change (``ros2 param set``, the SetParameters service, tripod-view's
    Foxglove parameters) with its verdict: refused with the reason (rclpy leaves the
    parameter as it was), or accepted, and built for the node to `LiveParameters.take` at
    its next period. Registered after the node declared its parameters (a declaration is
    no change)."""
    from rcl_interfaces.msg import SetParametersResult
    changes = LiveParameters(node.get_name(), given_parameters(node), build, live,
                             live_what=live_what)

    def on_set(parameters) -> SetParametersResult:
        reason = changes.propose({p.name: p.value for p in parameters})
        names = ", ".join(p.name for p in parameters)
        if reason:
            node.get_logger().warning(f"parameter change refused: {reason}",
                                      throttle_duration_sec=WARN_THROTTLE_S)
        else:
            node.get_logger().info(f"parameter {names} changed: in use from the next period",
                                   throttle_duration_sec=WARN_THROTTLE_S)
        return SetParametersResult(successful=not reason, reason=reason)

    node.add_on_set_parameters_callback(on_set)
    return changes
