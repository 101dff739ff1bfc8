"""`NoticeLog` (tripod_runtime.notices) on a real rclpy node's logger: what reaches the console
(rcutils writes it to stderr), at which severity, throttled per kind on the test's clock.
"""
from __future__ import annotations

import enum

import pytest
from rclpy.node import Node

from tripod_common.notices import Say, Severity
from tripod_runtime.notices import NoticeLog


class Kind(enum.Enum):
    FAILED = "failed"
    HOLD = "hold"
    TIMEOUT = "timeout"
    BACK = "back"


SAYINGS = {Kind.FAILED: Say(Severity.ERROR), Kind.HOLD: Say(Severity.WARNING, 2.0),
           Kind.TIMEOUT: Say(Severity.WARNING, 2.0), Kind.BACK: Say(Severity.INFO)}


@pytest.fixture
def node(ros_context):
    n = Node("notice_log_test", context=ros_context)
    yield n
    n.destroy_node()


def lines(capfd) -> list[str]:
    return [line for line in capfd.readouterr().err.splitlines() if "notice_log_test" in line]


def test_each_notice_is_logged_at_its_severity_and_the_kinds_taken_are_returned(node, capfd):
    now = [0.0]
    log = NoticeLog(node, SAYINGS, clock=lambda: now[0])
    capfd.readouterr()
    # three severities from the one helper: rclpy refuses a second severity at a call site
    taken = log.say([(Kind.FAILED, "plant diverged"), (Kind.HOLD, "drives hold"),
                     (Kind.BACK, "drives released")])
    assert taken == {Kind.FAILED, Kind.HOLD, Kind.BACK}
    out = lines(capfd)
    assert len(out) == 3
    assert "[ERROR]" in out[0] and "plant diverged" in out[0]
    assert "[WARN]" in out[1] and "drives hold" in out[1]
    assert "[INFO]" in out[2] and "drives released" in out[2]
    assert log.say(()) == frozenset()


def test_a_throttled_kind_is_held_back_alone_and_still_reported_taken(node, capfd):
    now = [10.0]
    log = NoticeLog(node, SAYINGS, clock=lambda: now[0])
    log.say([(Kind.HOLD, "hold 1")])
    capfd.readouterr()
    now[0] = 11.0  # within HOLD's 2 s: held back; TIMEOUT, the same severity, is its own kind
    assert log.say([(Kind.HOLD, "hold 2"), (Kind.TIMEOUT, "timeout 1")]) == \
        {Kind.HOLD, Kind.TIMEOUT}
    out = lines(capfd)
    assert len(out) == 1 and "timeout 1" in out[0]
    now[0] = 12.0  # 2 s after the first: said again
    log.say([(Kind.HOLD, "hold 3")])
    out = lines(capfd)
    assert len(out) == 1 and "hold 3" in out[0]
    assert log.throttle.suppressed[Kind.HOLD] == 1
