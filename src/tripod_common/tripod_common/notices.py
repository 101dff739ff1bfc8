"""How loud a core's notices are (STYLE.md convention 12: cores return status, shells log,
throttled, never per tick).

A core collects ``(kind, text)`` notices as its decisions happen (`tripod_sim.runner.Notice`,
`tripod_controller.supervised.Notice`) and gives each kind a `Say`: its severity and its
throttle. The shell logs what `NoticeThrottle.due` lets through
(`tripod_runtime.notices.NoticeLog`). The throttle is kept here, per kind: rclpy throttles per
call site, and one call site logs every kind of a node.
"""
from __future__ import annotations

import enum
import math
from collections import Counter
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass

WARN_THROTTLE_S = 2.0  # at most one warning per kind and node every 2 s


class Severity(enum.Enum):
    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True)
class Say:
    """How a kind of notice is said: at ``severity``, at most once per ``throttle_s`` seconds
    of the shell's steady clock (0: every time)."""

    severity: Severity
    throttle_s: float = 0.0

    def __post_init__(self):
        if not isinstance(self.severity, Severity):
            raise ValueError(f"severity must be a Severity {[s.name for s in Severity]}, got "
                             f"{self.severity!r}")
        if not (math.isfinite(self.throttle_s) and self.throttle_s >= 0):
            raise ValueError(f"throttle_s must be a finite number >= 0, got {self.throttle_s!r}")


class NoticeThrottle:
    """Which notices are said now: each kind at its `Say` of ``sayings`` ({kind: Say}), the
    first of a throttled kind always, then at most one per its ``throttle_s``; a throttled kind
    never holds back another. ``suppressed``: {kind: notices held back}."""

    def __init__(self, sayings: Mapping[Hashable, Say]):
        self.sayings = dict(sayings)
        self._next_s: dict[Hashable, float] = {}  # kind -> when it may be said again
        self.suppressed: Counter = Counter()

    def due(self, notices: Iterable[tuple[Hashable, str]], now_s: float
            ) -> list[tuple[Hashable, Severity, str]]:
        """[(kind, severity, text)] of ``notices`` ([(kind, text)], in order) to say at
        ``now_s``. Raises ValueError for a kind without a `Say`."""
        out = []
        for kind, text in notices:
            say = self.sayings.get(kind)
            if say is None:
                raise ValueError(f"notice {kind!r} has no Say: expected one of "
                                 f"{list(self.sayings)}")
            if say.throttle_s:
                if now_s < self._next_s.get(kind, -math.inf):
                    self.suppressed[kind] += 1
                    continue
                self._next_s[kind] = now_s + say.throttle_s
            out.append((kind, say.severity, text))
        return out
