"""A late loop costs the estimator answers time, never its consistency (issue 24, section 3).

Reproduced first (10 s free runs at 1x with the UKF, recorded, the estimator's calls traced):
on two loaded cores the estimator fell 10-20 ms behind its clock a few times a second; the
lag check then skipped the /joint_states samples of the backlog (and with them the torques
of their periods: the gap was predicted with a later torque), and the IMU and pose samples of
those periods, handed over after the encoders that skipped them, were rejected as stamps from
the past (52 "rejected a message on /imu (stamp)"). A stall a little longer than 25 periods
re-initialized the filter ("no sample for N periods"), and a gap across the shock put one
innovation of thousands into the consistency window, which re-initialized it as
inconsistent. With all processes on one core the loop fell to a real-time factor of 0.12,
the plant fell, and every re-initialization was followed by another one period later: the
re-initialized filter's first gated sample counted as a rejection "again" and inflated P0 by
1e4, which threw the state out of the plausible.

These tests feed a SensorStream what such a loop delivers, from a closed-loop run on the
true state (so the data depend on no filter): stalls whose samples arrive late in a burst,
behind a clock that ran on, or are lost from a reader queue of 10; IMU and pose samples
handed over after the encoders of their period. They count periods, messages and
re-initializations, and each fails on the stream and estimator before issue 24.
"""
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_estimator.estimator import Estimator
from tripod_estimator.stream import MAX_GAP_PERIODS, SensorStream
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import SensorSpec, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

CONFIG = Path(__file__).resolve().parents[2] / "config"
SCENARIO = load_scenario(CONFIG / "scenario.yaml")
SENSORS = SensorSpec.from_yaml(CONFIG / "noise.yaml")
PERIOD = SCENARIO.control_period_s
QUEUE = 10         # the estimator's reader queues (tripod_msgs_py.qos.SENSOR_DEPTH)
MAX_LAG_S = 0.01   # config/estimator.yaml
PERIODS = 700      # 1.4 s: the shock (1.0 to 1.25 s) and after


@pytest.fixture(scope="module")
def run():
    """Per period: t, encoders, IMU (or None), base pose (or None), applied effort, true q."""
    loop = ClosedLoop(SCENARIO, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="truth", sensors=SENSORS, seed=4)
    out, sim = [], loop.sim
    for _ in range(PERIODS):
        m = sim.sample()
        out.append((m.t_s, m.encoders, m.imu, m.base_pose, sim.plant.applied_torque(),
                    sim.plant.q.copy()))
        sim.step(loop.controller.compute(m.t_s, sim.plant.q, sim.plant.qd).tau)
    return out


class Feed:
    """A SensorStream on the UKF and what it answered: estimates by period, messages it
    refused, the estimate's largest joint error."""

    def __init__(self, run):
        self.run = run
        self.stream = SensorStream(Estimator(RobotModel.load(), sensors=SENSORS,
                                             control_period_s=PERIOD),
                                   RobotModel.load().stance_q(), control_period_s=PERIOD,
                                   max_lag_s=MAX_LAG_S)
        self.answered: dict[int, object] = {}

    def send(self, k, now_s, parts=("imu", "base_pose", "encoders")):
        t, enc, imu, pose, effort, _ = self.run[k]
        for part in parts:
            if part == "encoders":
                if self.stream.admits("encoders", t, now_s=now_s):
                    est = self.stream.joints(t, enc, effort, now_s=now_s)
                    if est is not None:
                        self.answered[k] = est
            else:
                z = imu if part == "imu" else pose
                if z is not None:
                    self.stream.take(part, t, z, now_s=now_s)  # raises on a bad stamp

    def on_time(self, ks):
        for k in ks:
            self.send(k, self.run[k][0])

    def stall(self, k0, periods, *, order="in order", lost=True):
        """The periods k0 .. k0 + periods - 1 arrive after the stall, all at once, behind a
        clock at the last of them; with ``lost`` only the newest QUEUE of each topic (a keep-
        last queue of 10), ``order`` "joints first": each topic's queue handed over in turn."""
        ks = list(range(k0, k0 + periods))
        ks = ks[-QUEUE:] if lost else ks
        now = self.run[k0 + periods - 1][0]
        if order == "in order":
            for k in ks:
                self.send(k, now)
        else:
            for k in ks:
                self.send(k, now, ("encoders",))
            for k in ks:
                self.send(k, now, ("imu", "base_pose"))
        return k0 + periods

    @property
    def status(self):
        return self.stream.ukf.status

    def error(self, k) -> float:
        return float(np.abs(self.answered[k].q[6:] - self.run[k][5][6:]).max())


def test_a_backlog_is_filtered_in_order_and_answered_as_if_on_time(run):
    """8 periods late, in a burst behind a clock 16 ms ahead (beyond max_lag_s): every sample
    is filtered with its own torque and its IMU and pose samples and answered; the filter is
    then the one that was never late, bit for bit. (Before: the samples more than 10 ms
    behind were skipped, unanswered, their torques lost.)"""
    late, on_time = Feed(run), Feed(run)
    late.on_time(range(0, 300))
    k = late.stall(300, 8, lost=False)
    late.on_time(range(k, 320))
    on_time.on_time(range(0, 320))
    assert sorted(late.answered) == list(range(320))  # none missing
    assert late.stream.lagging_samples > 0  # (counted: the clock was ahead)
    a, b = late.stream.ukf, on_time.stream.ukf
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    assert asdict(a.status) == asdict(b.status)
    for kk in range(300, 308):
        np.testing.assert_array_equal(late.answered[kk].q, on_time.answered[kk].q)


def test_imu_and_pose_samples_handed_over_after_their_encoders_are_late_not_bad(run):
    """The reproduction's order: after a stall the encoders' queue first, then the IMU and
    pose queues. The IMU and pose samples older than the filter's last step are dropped and
    counted as late, never rejected (before: a MessageError each, counted and warned as a
    stamp from the past); the filter goes on consistent."""
    feed = Feed(run)
    feed.on_time(range(0, 300))
    k = feed.stall(300, 8, order="joints first", lost=False)
    feed.on_time(range(k, 400))
    late = feed.stream.late_samples
    # of the 8 periods: the IMU samples (every 2nd) but that of the last step, which waits
    # for the next one; the pose samples (every 5th) likewise
    assert late["imu"] >= 3 and late["base_pose"] >= 1, late
    assert sorted(feed.answered) == list(range(400))
    s = feed.status
    assert s.reinitializations == 0 and s.gated["imu"] == feed_gated_imu(run, 400)


def feed_gated_imu(run, n) -> int:
    """The IMU samples the on-time filter gates over the first n periods (the late one must
    gate no more)."""
    f = Feed(run)
    f.on_time(range(n))
    return f.status.gated["imu"]


@pytest.mark.parametrize("stall", [20, 30, 60])
def test_a_stall_longer_than_the_queue_is_predicted_over(run, stall):
    """The estimator held up for 40 to 120 ms: of the periods it missed, the reader queue
    kept the last 10; the others (10 to MAX_GAP_PERIODS) are predicted over with the torque
    of the next one (what the plant's zero-order hold applied, most likely; here the
    torques of the run, which changed meanwhile), never re-initialized for (before: any
    silence beyond 25 periods, 50 ms, started the filter over from the sensors), and the
    estimate is back within twice the on-time filter's error a period after the stall."""
    feed, on_time = Feed(run), Feed(run)
    feed.on_time(range(0, 250))
    k = feed.stall(250, stall)
    feed.on_time(range(k, min(k + 100, PERIODS)))
    on_time.on_time(range(min(k + 100, PERIODS)))
    s = feed.status
    assert s.reinitializations == 0, s.last_event
    assert feed.stream.missing_periods == stall - QUEUE
    assert feed.stream.gap_restarts == 0
    worst_on_time = max(on_time.error(kk) for kk in range(k, min(k + 100, PERIODS)))
    # (a period after the burst: the burst's own answers carry the stall's prediction)
    assert max(feed.error(kk) for kk in range(k + 1, min(k + 100, PERIODS))) \
        < 2 * worst_on_time + 1e-3


def test_only_a_silence_beyond_a_tenth_of_a_second_starts_the_filter_over(run):
    """A silence beyond MAX_GAP_PERIODS (an estimator that was stopped) re-initializes from
    the sensors, counted as a gap apart from the other causes."""
    assert MAX_GAP_PERIODS * PERIOD == pytest.approx(0.1)
    feed = Feed(run)
    feed.on_time(range(0, 50))
    feed.on_time(range(50 + MAX_GAP_PERIODS + 1, 50 + MAX_GAP_PERIODS + 40))
    s = feed.status
    assert s.reinitializations == 1 == s.reinitializations_by_cause["gap"]
    assert feed.stream.gap_restarts == 1


@pytest.mark.parametrize("k0", [500, 610, 620])
def test_a_gap_across_the_shock_is_not_an_inconsistency(run, k0):
    """A stall of 20-30 periods at the shock's onset (1.0 s) or its end (1.25 s): the shock's
    effect over the missing periods makes the first innovation after them thousands, and the
    gate rejects it. That sample is the prediction's error, not the filter's: it is taken at
    once with P inflated (no answer is the bare prediction) and kept out of the consistency
    window. Before, it entered the window and re-initialized the filter as inconsistent."""
    feed = Feed(run)
    feed.on_time(range(0, k0))
    k = feed.stall(k0, 30)
    feed.on_time(range(k, PERIODS))
    s = feed.status
    assert s.reinitializations == 0, s.last_event
    assert not s.inconsistent
    # the first answer after the gap is the encoders' (within 5 mrad), not the prediction's
    assert feed.error(k0 + 30 - QUEUE) < 5e-3


def test_a_gated_outlier_is_not_an_inconsistency(run):
    """One encoder sample 1 rad off on one joint (d² ~ 1e6): gated, and not averaged into
    the consistency window (before: its d² alone put the window's mean far beyond the bound
    and re-initialized the filter)."""
    feed = Feed(run)
    feed.on_time(range(0, 200))
    t, enc, imu, pose, effort, _ = run[200]
    z = enc.copy()
    z[4] += 1.0
    s = feed.stream
    s.take("imu", t, imu) if imu is not None else None
    s.joints(t, z, effort, now_s=t)
    assert feed.status.gated["encoders"] >= 1
    feed.on_time(range(201, 300))
    assert feed.status.reinitializations == 0
    assert feed.status.nis_mean < 48  # (the window's mean: about its 24 dof)


def test_a_reinitialized_filter_starts_its_gate_afresh(run):
    """After a re-initialization the gate's count of rejections in a row starts again: the
    new filter's first outlier is rejected, not swallowed by inflating P0 (before: a gated
    sample just before counted, P0 was inflated 1e4 times and the outlier taken, the storm
    of the one-core run: a state thrown out of the plausible, re-initialized again)."""
    feed = Feed(run)
    feed.on_time(range(0, 200))
    est = feed.stream.ukf

    def outlier(k):
        t, enc, _, _, effort, _ = run[k]
        z = enc.copy()
        z[4] += 1.0
        feed.stream.joints(t, z, effort, now_s=t)

    outlier(200)
    assert est.status.gated["encoders"] == 1 and est._consecutive["encoders"] == 1
    est.reinitialize_from(run[200][1], "test")
    recoveries = est.status.gate_recoveries
    outlier(201)
    assert est.status.gated["encoders"] == 2  # rejected again, as an outlier
    assert est.status.gate_recoveries == recoveries
    feed.on_time(range(202, 300))
    s = est.status
    assert s.reinitializations == 1 == s.reinitializations_by_cause["requested"]


def test_a_filter_started_mid_run_starts_from_the_sensors_not_the_keyframe(run):
    """Issue 25: a respawned estimator's first sample comes from a run under way, the robot
    somewhere along the square. Started on it, the filter takes the base pose its encoders'
    leg angles give on the feet (`reinitialize_from`, counted as ``start``) instead of
    filtering on from the stance keyframe: before, the estimate was 71 mm off and the robot
    fell (a respawn in a lock-step run). That start is counted (``started_mid_run``), not as a
    re-initialization: nothing lost track. A filter whose first sample is t = 0 starts from
    the keyframe as before (a run from its start is unchanged)."""
    robot = RobotModel.load()
    k0 = 650  # 1.3 s: on the square, after the shock, the load on
    s = SensorStream(Estimator(robot), robot.stance_q(), control_period_s=PERIOD)
    for t, z_enc, z_imu, z_pose, effort, _ in run[k0:k0 + 25]:
        for sensor, z in (("imu", z_imu), ("base_pose", z_pose)):
            if z is not None:
                s.take(sensor, t, z)
        est = s.joints(t, z_enc, effort)
    q_true = run[k0 + 24][5]
    assert s.ukf.status.started_mid_run == 1 and s.ukf.status.reinitializations == 0
    # 25 periods on, the base is where the truth is to about the encoders' resolution (1 mrad
    # of leg angle over a 0.3 m leg: 0.3 mm; 1 mm leaves room for the feet's few-mm rolling
    # that the keyframe's feet miss), where the keyframe is 40 mm from it
    assert np.linalg.norm(est.q[:2] - q_true[:2]) < 1e-3
    assert np.linalg.norm(robot.stance_q()[:2] - q_true[:2]) > 0.02
    fresh = SensorStream(Estimator(robot), robot.stance_q(), control_period_s=PERIOD)
    t, z_enc, _, _, effort, _ = run[0]
    fresh.joints(t, z_enc, effort)
    assert fresh.ukf.status.started_mid_run == 0 == fresh.ukf.status.reinitializations


@pytest.mark.parametrize("motion_capture", [True, False])
def test_a_filter_lost_with_its_feet_re_anchors_on_motion_capture(run, motion_capture):
    """A filter whose base and feet drifted together (the feet are landmarks: a loop far too
    late for real time carried both 5 cm off, and each of its 1164 re-initializations kept
    the feet and so the error) starts over on the newest motion-capture pose: the base where
    it says, the feet where the leg angles put them from there. Without motion capture the
    feet are all there is and the error stays (nothing observes it)."""
    feed = Feed(run)
    k = next(k for k in range(200, 220) if run[k][3] is not None)  # a period with a pose
    feed.on_time(range(0, k + 1))
    est = feed.stream.ukf
    if not motion_capture:
        est._last_pose = None  # as if the simulator had no motion capture
    x = est.ukf.x.copy()
    x[[0, 1]] += 0.05  # the base and every foot 5 cm off in x and y: still a standing robot
    x[9:15] += 0.05
    est.ukf.x = x
    est.reinitialize_from(run[k][1], "test")
    err_mm = 1e3 * np.abs(est.ukf.x[0:2] - run[k][5][0:2]).max()
    if motion_capture:
        # the pose sample's noise (config/noise.yaml: 1 mm) and one period's motion
        assert err_mm < 3.0, err_mm
        q = np.concatenate([est.ukf.x[0:6], run[k][1][:12]])
        np.testing.assert_allclose(est.ukf.x[9:15], RobotModel.load().feet_fk(q)[:, :2].ravel(),
                                   atol=1e-12)  # the feet where the legs put them
    else:
        assert 45.0 < err_mm < 55.0, err_mm  # the 5 cm kept
