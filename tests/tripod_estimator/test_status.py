"""tripod_estimator.status: what estimator_node says on /diagnostics, without ROS."""
from types import SimpleNamespace

import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_estimator.status import EventCounts, estimator_status
from tripod_estimator.stream import SensorStream
from tripod_msgs_py.conversions import DIAG_OK

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def test_the_raw_pass_through_reports_the_streams_counters_only():
    s = SensorStream(None, RobotModel.load().stance_q(), control_period_s=0.002)
    s.take("imu", 0.002, np.r_[1.0, 0, 0, 0, 0, 0, 0, 0, 0, 9.81])
    s.take("imu", 0.002, np.r_[1.0, 0, 0, 0, 0, 0, 0, 0, 0, 9.81])  # a copy
    values, level, message = estimator_status(s, None)
    assert (level, message) == (DIAG_OK, "")
    assert values["enabled"] is False and values["duplicate_samples"] == 1
    assert values["late_imu"] == 0 and "predictions" not in values


def test_a_recovery_is_news_once_each_time_its_count_grows():
    status = SimpleNamespace(covariance_resets=0, reinitializations=0, last_event="")
    ukf = SimpleNamespace(status=status)
    events = EventCounts()
    assert events.news(ukf) == []
    status.covariance_resets, status.last_event = 1, "covariance reset: jitter"
    assert events.news(ukf) == [("reset its covariance", 1, "covariance reset: jitter")]
    assert events.news(ukf) == []  # said: not again until it grows
    status.covariance_resets = status.reinitializations = 2
    assert [n for _, n, _ in events.news(ukf)] == [2, 2]
