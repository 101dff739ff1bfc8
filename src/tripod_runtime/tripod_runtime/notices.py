"""A core's notices on its node's log (tripod_common.notices: what each kind is, how loud, how
often): the one place a shell turns them into log lines.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Mapping, Sequence

from rclpy.node import Node

from tripod_common.notices import NoticeThrottle, Say, Severity

_NOTHING: frozenset = frozenset()


class NoticeLog:
    """Logs ``(kind, text)`` notices on ``node``'s logger, each at its `Say` of ``sayings``
    (severity; throttled per kind by `NoticeThrottle` on ``clock``, the steady clock in s)."""

    def __init__(self, node: Node, sayings: Mapping[Hashable, Say], *,
                 clock: Callable[[], float] = time.monotonic):
        self._logger = node.get_logger()
        self.throttle = NoticeThrottle(sayings)
        self._clock = clock

    def say(self, notices: Sequence[tuple[Hashable, str]]) -> frozenset:
        """Log what is due of ``notices``; returns the kinds taken (said or throttled), so
        that a shell can act on one (the simulator's divergence: /diagnostics at once)."""
        if not notices:  # (every tick: nothing to allocate when there is nothing)
            return _NOTHING
        log = self._logger
        for _, severity, text in self.throttle.due(notices, self._clock()):
            # a call site per severity: rclpy refuses a second severity at one call site
            if severity is Severity.ERROR:
                log.error(text)
            elif severity is Severity.WARNING:
                log.warning(text)
            else:
                log.info(text)
        return frozenset(kind for kind, _ in notices)
