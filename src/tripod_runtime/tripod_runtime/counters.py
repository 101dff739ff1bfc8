"""What a node counts for its /diagnostics, with throttled warnings (STYLE.md convention
12): rejected inputs per reason, messages published per topic, MuJoCo's own warnings.
"""
from __future__ import annotations

import time
from collections import Counter

from rclpy.node import Node

from tripod_common.errors import MessageError
from tripod_common.notices import WARN_THROTTLE_S


class Rejections:
    """Counts rejected inputs per reason and warns, throttled, naming topic and reason.

    The warning text is only formatted when the throttle lets a warning out: a flood of bad
    messages costs a counter increment each, not a formatted log line (issue 11)."""

    def __init__(self, node: Node):
        self._node = node
        self.counts: Counter[str] = Counter()
        self._next_warning_s = 0.0

    def reject(self, topic: str, exc: Exception) -> None:
        reason = exc.reason if isinstance(exc, MessageError) else type(exc).__name__
        key = f"{topic}:{reason}"
        self.counts[key] += 1
        now = time.monotonic()
        if now >= self._next_warning_s:
            self._next_warning_s = now + WARN_THROTTLE_S
            self._node.get_logger().warning(
                f"rejected a message on {topic} ({reason}): {exc} [{self.counts[key]} so "
                f"far, {self.total} in all]")

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_counters(self) -> dict[str, int]:
        return {f"rejected {k}": v for k, v in sorted(self.counts.items())}


class PublishCounts:
    """Messages published per topic by every publisher a node has made when this is built
    (its /rosout excepted), for /diagnostics (``published <topic>``, by the contract's name
    whatever the node's namespace, as a recording names it: bench/soak.py compares them). A
    count is one dict increment per message."""

    def __init__(self, node: Node):
        self.counts: Counter[str] = Counter()
        ns = node.get_namespace().rstrip("/")
        for pub in node.publishers:
            if pub.topic_name != "/rosout":
                name = pub.topic_name
                if ns and name.startswith(ns + "/"):
                    name = name[len(ns):]
                pub.publish = self._counted(pub.publish, name)

    def _counted(self, publish, topic: str):
        counts = self.counts

        def counted(msg) -> None:
            publish(msg)
            counts[topic] += 1
        return counted

    def as_counters(self) -> dict[str, int]:
        return {f"published {t}": n for t, n in sorted(self.counts.items())}


class MujocoReport:
    """MuJoCo's own warnings (tripod_description.mujoco_warnings: counted, never printed) for
    a node's /diagnostics, with a warning at most every WARN_THROTTLE_S when new ones came."""

    def __init__(self, node: Node):
        from tripod_description.mujoco_warnings import capture
        self._node = node
        self._warnings = capture()
        self._said = self._warnings.total
        self._next_warning_s = 0.0

    def counters(self) -> dict[str, int]:
        w, now = self._warnings, time.monotonic()
        if w.total > self._said and now >= self._next_warning_s:
            self._next_warning_s = now + WARN_THROTTLE_S
            self._node.get_logger().warning(
                f"MuJoCo warned {w.total - self._said} more times ({w.total} in all), last: "
                f"{w.last}")
            self._said = w.total
        return {"mujoco_warnings": w.total,
                **{f"mujoco_warnings {k}": v for k, v in sorted(w.counts.items())}}
