"""Restarts of a run's nodes with ``--respawn``: which nodes may restart and how often, and
the endpoints a killed process leaves on the graph for a while (ghosts), not a second run.
"""
from __future__ import annotations

import time
from collections import Counter

from tripod_runtime.graph import observe_publishers
from tripod_runtime.sources import UNKNOWN_NODE, node_fqn, second_sources

RESPAWNABLE = ("estimator_node", "controller_node")  # never the simulator or the recorder


RESPAWN_LIMIT = 10  # restarts of one node in a run; a node that keeps dying stops the run


# after a restart, the graph may show the killed process's endpoints beside the new ones until
# the middleware's lease on the dead participant runs out (Fast DDS: 20 s)
GHOST_S = 30.0


def second_sources_but_ghosts(node, inputs, restarts: "Restarts") -> list:
    """The second sources the launcher's own view of the graph shows on ``inputs``, but for
    the killed processes of nodes restarted within GHOST_S (--respawn): their endpoints stay
    on the graph, under the same node name, until the middleware's lease on the dead
    participant runs out (measured here: 20 s), beside the new process's (which the graph may
    know for a moment before its node's name: `UNKNOWN_NODE`)."""
    recent = restarts.recent(time.monotonic())
    ghosts = {node_fqn(n, node.get_namespace()) for n in recent} | {UNKNOWN_NODE}
    return [f for f in second_sources(observe_publishers(node, inputs))
            if not (recent and set(f.publishers) <= ghosts)]


class Restarts:
    """--respawn (issue 25): whether a node process that ended is started again, and the
    restarts counted per node. Only the nodes asked for (the estimator and the controller at
    most) are restarted, each at most ``limit`` times in a run; anything else that ends stops
    the run (`stop_reason`), the simulator and the recorder always."""

    def __init__(self, nodes=(), *, limit: int = RESPAWN_LIMIT):
        self.nodes = frozenset(nodes)
        self.limit = limit
        self.counts: Counter[str] = Counter()
        self.wall_s: dict[str, float] = {}  # each node's last restart (steady clock)

    def stop_reason(self, name: str, code: int, *, wall_s: float) -> str:
        """"" and counted: restart it; else why the run stops."""
        if name not in self.nodes:
            never = self.nodes and name not in RESPAWNABLE
            return f"{name} exited with {code}" + (
                " (the simulator and the recorder are never restarted)" if never else "")
        if self.counts[name] >= self.limit:
            return f"{name} exited with {code} after {self.limit} restarts"
        self.counts[name] += 1
        self.wall_s[name] = wall_s
        return ""

    def recent(self, wall_s: float) -> set[str]:
        """The nodes restarted within GHOST_S: the graph may still show their old process."""
        return {n for n, w in self.wall_s.items() if wall_s - w < GHOST_S}

    def summary(self) -> str:
        return "[tripod-launch] restarts: " + ", ".join(
            f"{n} {self.counts[n]}" for n in sorted(self.nodes))
