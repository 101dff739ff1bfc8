"""One run, one source for each input (issue 18): what a second simulator looks like.

Pure (no rclpy): the node shells read the ROS graph (tripod_runtime.graph.SourceCheck,
tripod_runtime.graph.wait_for_publishers) and hand the publishers of each input here. In a run every
input of the control loop has one producer (`topics.PRODUCERS`); two runs that share a
namespace show up as two publishers on the clock and on every measurement, estimate and
command topic. The nodes count and report that on /diagnostics, tripod-launch stops the run,
and the simulator refuses to start where another one already publishes the clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from tripod_msgs_py import topics

UNKNOWN_NODE = "a node not yet named"  # the graph knows an endpoint before its node's name


@dataclass(frozen=True)
class GraphConfig:
    """Parameters (section ``graph``) of a node that looks at the ROS graph before it starts."""

    # Wall seconds to wait for discovery before deciding that nobody else publishes the
    # clock: discovery between processes takes 0.1 to 3.4 s on a loaded 2-core machine.
    discovery_wait_s: float = 4.0

    def __post_init__(self):
        if not (math.isfinite(self.discovery_wait_s) and self.discovery_wait_s >= 0):
            raise ValueError(f"discovery_wait_s must be a finite number >= 0 (wall seconds), "
                             f"got {self.discovery_wait_s!r}")


@dataclass(frozen=True)
class SecondSource:
    """More than one publisher on an input: ``topic`` (contract name), ``resolved`` (the name
    on the graph) and the fully qualified names of the publishing nodes."""

    topic: str
    resolved: str
    publishers: tuple[str, ...]

    def __str__(self) -> str:
        producer = topics.PRODUCERS.get(self.topic, "publisher")
        return (f"a second {producer}: {len(self.publishers)} publishers on {self.resolved} "
                f"({', '.join(self.publishers)})")


class SecondSimulator(RuntimeError):
    """Another simulator already publishes the clock this one would publish."""

    def __init__(self, clock: str, publishers: Sequence[str]):
        self.clock, self.publishers = clock, tuple(publishers)
        super().__init__(
            f"another simulator already publishes {clock} ({', '.join(self.publishers)}): "
            f"this one refuses to start; give each run a namespace of its own")


def second_sources(observed: Mapping[str, tuple[str, Sequence[str]]]) -> list[SecondSource]:
    """The inputs with more than one publisher. ``observed``: {contract topic: (resolved
    name, fully qualified names of its publishers)}; a publisher counts once per endpoint, so
    a node that publishes a topic twice counts twice (it would send every sample twice)."""
    return [SecondSource(topic, resolved, tuple(names))
            for topic, (resolved, names) in observed.items() if len(names) > 1]


def node_fqn(name: str, namespace: str) -> str:
    """"/run1/sim_node" from the graph's (node name, namespace); the graph says "_NODE_NAME_
    UNKNOWN_" until the node's own announcement arrives."""
    if name.startswith("_NODE_NAME_UNKNOWN"):
        return UNKNOWN_NODE
    return f"{namespace.rstrip('/')}/{name}"
