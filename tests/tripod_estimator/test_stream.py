"""SensorStream: the order in which samples reach the filter (pure, raw pass-through)."""
import numpy as np
import pytest

from tripod_common.errors import MessageError
from tripod_description import ACTUATED, RobotModel
from tripod_estimator.odometry import quat_from_rpy
from tripod_estimator.stream import SensorStream

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROBOT = RobotModel.load()
PERIOD = 0.002


def enc(q, qd=None):
    return np.concatenate([q[ACTUATED], np.zeros(12) if qd is None else qd[ACTUATED]])


def imu(rpy, rates=(0.0, 0.0, 0.0)):
    return np.concatenate([quat_from_rpy(rpy), rates, [0.0, 0.0, 9.81]])


def stream():
    return SensorStream(None, ROBOT.stance_q(), control_period_s=PERIOD)


def test_samples_wait_for_the_step_of_their_stamp():
    s, q = stream(), ROBOT.stance_q()
    s.take("imu", PERIOD, imu([0.01, 0.0, 0.0]))
    s.take("imu", 2 * PERIOD, imu([0.02, 0.0, 0.0]))  # for the next step: must wait
    est = s.joints(PERIOD, enc(q), np.zeros(12))
    assert est.q[3] == pytest.approx(0.01, abs=1e-12)
    est = s.joints(2 * PERIOD, enc(q), np.zeros(12))
    assert est.q[3] == pytest.approx(0.02, abs=1e-12)


def test_a_re_sent_stamp_filters_nothing_and_an_older_one_is_rejected():
    s, q = stream(), ROBOT.stance_q()
    assert s.joints(0.0, enc(q), np.zeros(12)) is not None
    assert s.joints(0.0, enc(q), np.zeros(12)) is None
    s.joints(PERIOD, enc(q), np.zeros(12))
    with pytest.raises(MessageError, match="older"):
        s.joints(0.0, enc(q), np.zeros(12))
    with pytest.raises(MessageError, match="ahead"):
        s.joints(10.0, enc(q), np.zeros(12), now_s=PERIOD)


def test_after_a_restart_samples_of_the_old_run_are_dropped():
    s, q = stream(), ROBOT.stance_q()
    for k in range(100):
        s.joints(k * PERIOD, enc(q), np.zeros(12), now_s=k * PERIOD)
    s.restart()
    assert s.t_s is None and s.restarts == 1
    with pytest.raises(MessageError, match="ahead"):  # in flight from before the reset
        s.joints(99 * PERIOD, enc(q), np.zeros(12), now_s=0.0)
    assert s.joints(0.0, enc(q), np.zeros(12), now_s=0.0) is not None
    # from then on, the normal rule: a stamp may lead the clock by up to 0.5 s
    assert s.joints(0.1, enc(q), np.zeros(12), now_s=0.0) is not None


def test_pending_samples_are_bounded():
    s = stream()
    for k in range(1000):
        s.take("imu", 1.0 + k * 1e-4, imu([0.0, 0.0, 0.0]))
    assert len(s.pending["imu"]) <= 4


def test_encoder_samples_far_behind_the_clock_are_used_and_counted():
    """A filter back from a stall works through its backlog (robot_localization's rule:
    predict over what is missing, process what arrives): every encoder sample is used,
    however far behind the clock, and answered; one more than max_lag_s behind is counted
    (issue 24: skipping them lost the torques of their periods, and their answers)."""
    s = SensorStream(None, ROBOT.stance_q(), control_period_s=PERIOD, max_lag_s=5 * PERIOD)
    q, now = ROBOT.stance_q(), 2.0
    for k, (t, lagging) in enumerate(((now - 7 * PERIOD, 1), (now - 6 * PERIOD, 2),
                                      (now - 5 * PERIOD, 2))):  # within the lag: not counted
        assert s.admits("encoders", t, now_s=now)
        assert s.joints(t, enc(q), np.zeros(12), now_s=now) is not None
        assert s.lagging_samples == lagging, k
    assert s.joints(now - 4 * PERIOD, enc(q), np.zeros(12)) is not None  # no clock: no lag
    assert s.lagging_samples == 2
    quiet = SensorStream(None, ROBOT.stance_q(), control_period_s=PERIOD)  # max_lag_s 0
    quiet.joints(0.0, enc(q), np.zeros(12), now_s=now)
    assert quiet.lagging_samples == 0


def test_imu_and_pose_samples_older_than_the_last_step_are_late_not_rejected():
    """Handed over after a newer encoder sample was filtered (a node's queues emptied in
    turn after a stall): dropped and counted as late, up to LATE_MAX_S behind the last step;
    older, a stamp from the past as before (rejected)."""
    from tripod_estimator.stream import LATE_MAX_S
    s, q = stream(), ROBOT.stance_q()
    for k in range(60):
        s.joints(k * PERIOD, enc(q), np.zeros(12), now_s=k * PERIOD)
    last = 59 * PERIOD
    assert not s.take("imu", last - 3 * PERIOD, imu([0.0, 0.0, 0.0]), now_s=last)
    assert not s.admits("base_pose", last - PERIOD, now_s=last)
    assert s.late_samples == {"imu": 1, "base_pose": 1}
    assert s.take("imu", last, imu([0.0, 0.0, 0.0]), now_s=last)  # its step's: used next
    with pytest.raises(MessageError, match="older"):
        s.take("imu", last - LATE_MAX_S - PERIOD, imu([0.0, 0.0, 0.0]), now_s=last)
    assert s.late_samples == {"imu": 1, "base_pose": 1}


def test_where_the_filter_starts_does_not_depend_on_which_subscription_matched_first():
    """The simulator re-sends its first samples until the pipeline answers: an IMU or pose
    sample of the first stamp that arrives after the first encoder sample (its subscription
    matched later) redoes the first step, so the filter starts where it would have started had
    everything arrived in order (replaying a recording then reproduces the run)."""
    from tripod_estimator.estimator import Estimator
    q = ROBOT.stance_q()
    z_imu, z_pose = imu([0.004, -0.003, 0.002]), np.array([0.001, -0.002, 0.0, 1, 0, 0, 0.0])
    z_pose[2] = q[2]

    def run(order):
        s = SensorStream(Estimator(ROBOT), q, control_period_s=PERIOD)
        out = []
        for what in order:
            if what == "encoders":
                out.append(s.joints(0.0, enc(q), np.zeros(12)))
            else:
                s.take(what, 0.0, z_imu if what == "imu" else z_pose)
        final = [e for e in out if e is not None][-1]
        nxt = s.joints(PERIOD, enc(q), np.zeros(12))
        s.ukf.close()
        return final, nxt, out

    in_order, nxt_in_order, _ = run(["imu", "base_pose", "encoders"])
    late, nxt_late, answers = run(["encoders", "imu", "encoders", "encoders", "base_pose",
                                   "encoders"])
    assert [a is None for a in answers] == [False, False, True, False]  # redone per late sample
    assert np.abs(in_order.q - answers[0].q).max() > 1e-4  # the late samples do matter
    # the same computation in the same order: equal to the last bit
    np.testing.assert_array_equal(late.q, in_order.q)
    np.testing.assert_array_equal(nxt_late.q, nxt_in_order.q)
    np.testing.assert_array_equal(nxt_late.qd, nxt_in_order.qd)


def test_copies_of_a_waiting_or_used_sample_are_counted_apart_from_late_ones():
    # (estimator_node's duplicate_samples on /diagnostics: a re-sent measurement, issue 11)
    s, q = stream(), ROBOT.stance_q()
    assert s.take("imu", PERIOD, imu([0.01, 0.0, 0.0]))
    assert not s.take("imu", PERIOD, imu([0.01, 0.0, 0.0]))  # a copy of one waiting
    assert s.duplicate_samples == 1
    s.joints(PERIOD, enc(q), np.zeros(12))
    assert not s.admits("imu", PERIOD)  # a copy of one used (a re-send)
    s.joints(2 * PERIOD, enc(q), np.zeros(12))
    assert not s.admits("imu", PERIOD)  # used and now behind the step: still a copy
    assert s.duplicate_samples == 3 and s.late_samples["imu"] == 0
    assert not s.admits("imu", 1.5 * PERIOD)  # never seen, behind the step: late, no copy
    assert s.duplicate_samples == 3 and s.late_samples["imu"] == 1
    s.restart()
    assert s.duplicate_samples == 3  # counted over the node's life, as late_samples
