"""What every node shell shares: parameters into config dataclasses, counted throttled
rejections, and the entry point (STYLE.md conventions 5, 7 and 12)."""
from __future__ import annotations

import contextlib
import sys
from collections import Counter

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.params import ParameterError, build_sections, defaults_as_parameters

WARN_THROTTLE_S = 2.0  # at most one warning per kind and node every 2 s


def node_options() -> dict:
    """Node keyword arguments under which `declare_config` can see every given parameter."""
    return {"automatically_declare_parameters_from_overrides": True}


def declare_config(node: Node, sections: dict[str, type]) -> dict:
    """Build the node's config sections from the parameters it was started with, then declare
    the remaining defaults so that ``ros2 param list`` shows every parameter.

    The node must be created with `node_options()`. Raises ParameterError (unknown name,
    wrong type, broken rule).
    """
    given = {name: p.value for name, p in node.get_parameters_by_prefix("").items()}
    built = build_sections(node.get_name(), sections, given)
    for name, default in defaults_as_parameters(sections).items():
        if not node.has_parameter(name):
            node.declare_parameter(name, default)
    return built


class Rejections:
    """Counts rejected inputs per reason and warns, throttled, naming topic and reason."""

    def __init__(self, node: Node):
        self._node = node
        self.counts: Counter[str] = Counter()

    def reject(self, topic: str, exc: Exception) -> None:
        reason = exc.reason if isinstance(exc, MessageError) else type(exc).__name__
        key = f"{topic}:{reason}"
        self.counts[key] += 1
        self._node.get_logger().warning(
            f"rejected a message on {topic} ({reason}): {exc} [{self.counts[key]} so far]",
            throttle_duration_sec=WARN_THROTTLE_S)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_counters(self) -> dict[str, int]:
        return {f"rejected {k}": v for k, v in sorted(self.counts.items())}


def run(node_class, args=None) -> int:
    """Entry point of every node executable: init, build, spin until Ctrl-C or shutdown.

    Returns 0 on a clean stop, 2 when the node refused its parameters (the message names the
    parameter), 1 when the node failed while running.
    """
    rclpy.init(args=args)
    try:
        node = node_class()
    except ParameterError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    code = 0
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as exc:  # a failing node must exit non-zero, with the cause
            if node.context.ok():
                node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
                code = 1
            # else: a signal shut the context down while the executor waited; a clean stop
    code = max(code, getattr(node, "exit_code", 0))
    node.destroy_node()
    rclpy.try_shutdown()
    return code
