"""How loud a core's notices are: `Say` and `NoticeThrottle` (tripod_common.notices).

The throttle's clock is a number the test moves: every expectation counts notices.
"""
from __future__ import annotations

import enum

import pytest

from tripod_common.notices import NoticeThrottle, Say, Severity

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


class Kind(enum.Enum):
    LOUD = "loud"
    QUIET = "quiet"
    ALSO_QUIET = "also_quiet"


SAYINGS = {Kind.LOUD: Say(Severity.ERROR), Kind.QUIET: Say(Severity.WARNING, 2.0),
           Kind.ALSO_QUIET: Say(Severity.INFO, 2.0)}


def said(throttle: NoticeThrottle, notices, now_s: float) -> list:
    return [(kind, severity) for kind, severity, _ in throttle.due(notices, now_s)]


def test_an_unthrottled_kind_is_said_every_time_at_its_severity():
    throttle = NoticeThrottle(SAYINGS)
    assert said(throttle, [(Kind.LOUD, "a"), (Kind.LOUD, "b")], 0.0) == \
        [(Kind.LOUD, Severity.ERROR)] * 2
    assert [text for *_, text in throttle.due([(Kind.LOUD, "c")], 0.0)] == ["c"]
    assert not throttle.suppressed


def test_a_throttled_kind_is_said_first_then_once_per_throttle_and_counts_what_it_held_back():
    throttle = NoticeThrottle(SAYINGS)
    # at 100 s, 101 s, 101.999 s, 102 s, 103 s: said at 100 (the first) and at 102 (2 s on,
    # as rclpy's throttle: due again at last + throttle), 3 held back
    times = [100.0, 101.0, 101.999, 102.0, 103.0]
    out = [said(throttle, [(Kind.QUIET, "q")], t) for t in times]
    assert [bool(o) for o in out] == [True, False, False, True, False]
    assert throttle.suppressed[Kind.QUIET] == 3


def test_one_throttled_kind_never_holds_back_another():
    # two kinds at one call site: rclpy's per-call-site throttle would silence the second
    throttle = NoticeThrottle(SAYINGS)
    assert said(throttle, [(Kind.QUIET, "q"), (Kind.ALSO_QUIET, "a")], 0.0) == \
        [(Kind.QUIET, Severity.WARNING), (Kind.ALSO_QUIET, Severity.INFO)]
    assert said(throttle, [(Kind.QUIET, "q"), (Kind.LOUD, "l"), (Kind.ALSO_QUIET, "a")],
                1.0) == [(Kind.LOUD, Severity.ERROR)]


def test_a_kind_without_a_say_and_a_bad_say_are_refused():
    with pytest.raises(ValueError, match="has no Say"):
        NoticeThrottle({Kind.LOUD: Say(Severity.ERROR)}).due([(Kind.QUIET, "q")], 0.0)
    with pytest.raises(ValueError, match="severity must be a Severity"):
        Say("warning")
    with pytest.raises(ValueError, match="throttle_s must be a finite number >= 0"):
        Say(Severity.INFO, -1.0)
    with pytest.raises(ValueError, match="throttle_s"):
        Say(Severity.INFO, float("nan"))

