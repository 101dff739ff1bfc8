"""sim_node's run policy without ROS: `SimRunner`, `StartHold`, `RealTimeFactorMeter`,
the tick period and the diagnostics status (tripod_sim.runner, tripod_sim.pacing).

The runner drives a real `Simulation` (MuJoCo) as sim_node does; the shell's publishers are a
list of what was sent, its steady clock a number the test moves, its ROS graph a set of node
names. Every expectation counts periods, sends and notices; no wall time.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tripod_common.errors import MessageError
from tripod_msgs_py import conversions as conv
from tripod_msgs_py.names import ACTUATED_JOINTS
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_sim.pacing import (
    Hold,
    RealTimeFactorMeter,
    StartHold,
    latency_percentiles_ms,
    sim_status,
    tick_period_s,
)
from tripod_sim.runner import Notice, SimRunner
from tripod_sim.sim_messages import SimMessages
from tripod_sim.simulation import STARTUP_RESEND_S, SimConfig, Simulation

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

PERIOD_S = 0.002
TAU = np.full(12, 0.3)
_COMMAND = conv.JointStateOut(ACTUATED_JOINTS)


def command(t_s: float, tau=TAU) -> bytes:
    """The controller's answer to the measurement stamped t_s, as CDR bytes."""
    return _COMMAND.cdr(conv.s_to_stamp(t_s), effort=tau)


class Shell:
    """What sim_node gives the runner: a clock, the graph, the publishers (a list)."""

    def __init__(self, subscribers=None, scenario=ScenarioConfig(), **cfg):
        self.now_s = 100.0
        self.subscribers = subscribers
        self.sent: list[tuple[float, list]] = []  # (t_s, [(key, CDR)]) per send
        sensors = SensorSpec()
        self.sim = Simulation(SimConfig(**cfg), sensors, scenario)
        self.runner = SimRunner(self.sim, SimMessages(sensors), send=self.send,
                                subscribers=lambda: self.subscribers, clock=lambda: self.now_s)

    def send(self, t_s, stamp, out) -> None:
        self.sent.append((t_s, out))

    def tick(self, after_s: float) -> None:
        """The clock moves on ``after_s`` and the protocol ticks."""
        self.now_s += after_s
        self.runner.tick()

    def notices(self) -> list[Notice]:
        return [n for n, _ in self.runner.take_notices()]


# --- the pure pieces ------------------------------------------------------------------
def test_tick_period_lock_step_is_a_quarter_of_the_resend_and_free_run_the_paced_period():
    # lock-step: often enough that a re-send is late by at most a quarter of its interval
    assert tick_period_s(lock_step=True, lock_step_resend_s=0.02, real_time_factor=1.0,
                         control_period_s=PERIOD_S) == 0.005
    assert tick_period_s(lock_step=True, lock_step_resend_s=1.0, real_time_factor=1.0,
                         control_period_s=PERIOD_S) == 0.01
    assert tick_period_s(lock_step=False, lock_step_resend_s=0.05, real_time_factor=0.5,
                         control_period_s=PERIOD_S) == PERIOD_S / 0.5
    assert tick_period_s(lock_step=False, lock_step_resend_s=0.05, real_time_factor=0.0,
                         control_period_s=PERIOD_S) == 0.0  # as fast as possible


def test_the_start_hold_waits_for_each_named_node_then_never_holds_again():
    hold = StartHold(30.0, ("recorder_node", "follower"), now_s=0.0)
    assert hold.check(1.0, None) is Hold.WAIT  # nobody subscribes yet
    assert hold.check(2.0, {"viewer", "recorder_node"}) is Hold.WAIT  # not each named one
    assert hold.check(3.0, {"viewer", "recorder_node", "follower"}) is Hold.START
    assert not hold.active and hold.check(4.0, None) is Hold.START  # started: for good


def test_the_start_hold_expires_once_and_any_subscriber_ends_an_unnamed_hold():
    hold = StartHold(5.0, (), now_s=10.0)
    assert hold.check(14.9, None) is Hold.WAIT
    assert hold.check(15.0, None) is Hold.EXPIRED  # said once...
    assert hold.check(15.1, None) is Hold.START  # ...then the run goes on
    assert StartHold(5.0, now_s=0.0).check(1.0, {"anyone"}) is Hold.START
    assert not StartHold(0.0, ("recorder_node",), now_s=0.0).active  # 0: no hold


def test_the_real_time_factor_is_measured_per_window_and_kept_between():
    meter = RealTimeFactorMeter(0.0, window_s=2.0)
    assert math.isnan(meter.measure(1.9, 1.0))  # no full window yet
    assert meter.measure(2.0, 1.0) == 0.5  # 1 sim s in 2 wall s
    assert meter.measure(3.0, 5.0) == 0.5  # mid-window: the last full window's value
    assert meter.measure(4.0, 5.0) == 2.0  # (5 - 1) sim s in 2 wall s


def test_latency_percentiles_are_in_ms_and_minus_one_without_any():
    assert latency_percentiles_ms([]) == (-1.0, -1.0)
    p50, p99 = latency_percentiles_ms([0.001] * 99 + [0.101])
    assert p50 == 1.0 and 1.0 < p99 < 101.0


def test_the_status_says_divergence_and_second_sources_as_errors_and_a_hold_as_a_warning():
    s = Shell(lock_step=False)
    values, level, message = sim_status(s.sim, paused=False, commands_received=3, rejected=2,
                                        real_time_factor=math.nan)
    assert level == conv.DIAG_OK and message == ""
    assert values["real_time_factor"] == -1.0 and values["rejected_commands"] == 2
    assert values["commands_received"] == 3 and values["diverged_at_s"] == -1.0
    _, level, message = sim_status(s.sim, paused=False, commands_received=3, rejected=0,
                                   real_time_factor=1.0, second_source="two clocks")
    assert (level, message) == (conv.DIAG_ERROR, "two clocks")
    for _ in range(10):  # no command for 10 periods: the drives hold the stance (5)
        s.sim.step(None)
    assert s.sim.drives.holding
    _, level, message = sim_status(s.sim, paused=False, commands_received=0, rejected=0,
                                   real_time_factor=1.0)
    assert level == conv.DIAG_WARN and "drives hold" in message


# --- the runner: lock-step ------------------------------------------------------------
def test_lock_step_steps_one_period_per_answer_and_ignores_an_old_one():
    s = Shell()
    s.runner.start()
    assert [t for t, _ in s.sent] == [0.0]
    keys = [k for k, _ in s.sent[0][1]]
    assert keys.index("imu") < keys.index("encoders") < keys.index("clock")  # IMU, encoders, clock
    for k in range(3):
        s.runner.command(command(s.sim.t_s))
    assert s.sim.k == 3 and [t for t, _ in s.sent] == pytest.approx([0.0, 0.002, 0.004, 0.006])
    s.runner.command(command(0.002))  # answers an old measurement: late, nothing stepped
    assert s.sim.k == 3 and s.sim.counters.late_commands == 1
    np.testing.assert_array_equal(s.sim.command, TAU)
    assert s.runner.commands_received == 4


def test_lock_step_re_sends_the_same_samples_then_steps_on_the_held_command_after_the_timeout():
    s = Shell(lock_step_resend_s=0.05, lock_step_timeout_s=0.2)
    s.runner.start()
    s.runner.command(command(0.0))  # the pipeline answered once: no more start-up re-sends
    assert len(s.sent) == 2
    s.tick(0.04)  # before the re-send interval: nothing
    assert len(s.sent) == 2
    s.tick(0.02)  # 0.06 s unanswered: the same bytes again (the noise is drawn once)
    assert len(s.sent) == 3 and s.sent[2][1] is s.sent[1][1]
    assert s.sim.counters.lock_step_resends == 1 and s.sim.k == 1
    s.tick(0.15)  # 0.21 s: the period is stepped on the held command, and said
    assert s.sim.k == 2 and s.sim.counters.lock_step_timeouts == 1
    assert s.notices() == [Notice.LOCK_STEP_TIMEOUT]


def test_a_malformed_command_raises_for_the_shell_to_count_and_steps_nothing():
    s = Shell()
    s.runner.start()
    short = conv.JointStateOut(ACTUATED_JOINTS[:6]).cdr(conv.s_to_stamp(0.0),
                                                       effort=np.zeros(6))
    with pytest.raises(MessageError):
        s.runner.command(short)
    assert s.sim.k == 0 and s.runner.commands_received == 1


def test_a_pause_takes_no_command_and_its_resume_re_sends_the_waiting_measurement():
    s = Shell()
    s.runner.start()
    assert s.runner.pause(True) == "paused"  # (the service's answer)
    s.runner.command(command(0.0))
    assert s.sim.k == 0 and s.runner.commands_received == 1  # counted, not taken
    s.tick(5.0)  # paused: no re-send, no timeout
    assert len(s.sent) == 1 and s.sim.counters.lock_step_timeouts == 0
    assert s.runner.pause(False) == "running"
    assert len(s.sent) == 2 and s.sent[1][1] is s.sent[0][1]  # sent again on resume
    s.runner.command(command(0.0))
    assert s.sim.k == 1


# --- the runner: the recorder's start hold --------------------------------------------
def test_the_start_hold_sends_nothing_and_steps_on_no_command_until_the_recorder_subscribes():
    s = Shell(start_wait_s=30.0, start_wait_nodes=("recorder_node",))
    s.subscribers = {"viewer"}  # somebody, not the recorder
    s.runner.start()
    s.runner.command(command(0.0))
    for _ in range(20):
        s.tick(0.2)
    assert s.sent == [] and s.sim.k == 0  # t = 0 held: 4 s, nothing out
    s.subscribers = {"viewer", "recorder_node"}
    s.tick(STARTUP_RESEND_S + 0.01)  # the held measurement goes out at the next re-send
    assert [t for t, _ in s.sent] == [0.0]
    s.runner.command(command(0.0))
    assert s.sim.k == 1 and s.notices() == []


def test_an_expired_start_hold_is_said_once_and_the_run_goes_on():
    s = Shell(start_wait_s=1.0)
    s.runner.start()
    s.tick(0.5)
    assert s.sent == []
    s.tick(0.6)  # past the wait: starts without the recorder (re-sent: 1.1 s since sampled)
    assert s.notices() == [Notice.NO_RECORDER] and len(s.sent) == 1
    s.runner.command(command(0.0))
    s.tick(1.0)
    assert s.sim.k == 1 and s.notices() == []


# --- the runner: free run -------------------------------------------------------------
def test_free_run_steps_on_the_answer_and_sends_at_the_tick_and_counts_a_missed_period():
    s = Shell(lock_step=False, real_time_factor=1.0)
    s.runner.start()
    s.runner.command(command(0.0))  # the answer: stepped now...
    assert s.sim.k == 1 and len(s.sent) == 1 and s.runner.prepared
    s.tick(PERIOD_S)  # ...its samples sent at the tick
    assert s.sim.k == 1 and [t for t, _ in s.sent] == pytest.approx([0.0, 0.002])
    assert s.sim.counters.late_commands == 0
    s.tick(PERIOD_S)  # no answer this period: stepped on the held command, counted late
    assert s.sim.k == 2 and s.sim.counters.late_commands == 1 and len(s.sent) == 3
    np.testing.assert_array_equal(s.sim.command, TAU)


def test_free_run_says_an_overrun_once_per_pace_and_again_after_a_new_pace():
    from tripod_sim.simulation import OVERRUN_WINDOW
    s = Shell(lock_step=False, real_time_factor=1.0)
    s.runner.start()
    s.runner.command(command(0.0))  # commanded once, then never answered again
    said = []
    for _ in range(OVERRUN_WINDOW + 50):
        s.tick(PERIOD_S)
        said += s.notices()
    assert said.count(Notice.OVERRUN) == 1  # a full window of late periods: said once
    cfg = s.sim.cfg.__class__(lock_step=False, real_time_factor=0.5)
    assert s.runner.repace(cfg) == PERIOD_S / 0.5
    assert s.runner.pacer.period_s == PERIOD_S / 0.5
    assert not s.runner.pacer.due(s.now_s) and s.runner.pacer.due(s.now_s + PERIOD_S / 0.5)
    s.tick(PERIOD_S / 0.5)
    assert s.notices() == [Notice.OVERRUN]  # the new pace is judged again


def test_pace_ticks_only_when_due_and_takes_a_live_change_of_the_pace_only_at_a_due_tick():
    s = Shell(lock_step=False, real_time_factor=1.0)
    s.runner.start()
    s.runner.command(command(0.0))  # stepped; its samples wait for the tick
    asked = []

    def take(cfg=None):
        asked.append(s.now_s)
        return cfg
    # the pacer starts at the runner's construction (now): the first call is due
    assert s.runner.pace(take) is None and len(s.sent) == 2 and asked == [100.0]
    assert s.runner.pace(take) is None and len(s.sent) == 2  # not due: no tick...
    assert asked == [100.0]  # ...and no change taken (it waits for the next due tick)
    slower = s.sim.cfg.__class__(lock_step=False, real_time_factor=0.5)
    s.now_s += PERIOD_S
    assert s.runner.pace(lambda: take(slower)) == PERIOD_S / 0.5  # the shell's new period
    assert s.runner.cfg is slower and s.runner.pacer.period_s == PERIOD_S / 0.5
    assert len(s.sent) == 3 and s.sim.k == 2  # this tick still ticked: on the held command
    s.now_s += PERIOD_S  # the old period: not due at the new pace
    assert s.runner.pace(take) is None and len(s.sent) == 3
    s.now_s += PERIOD_S
    assert s.runner.pace(take) is None and len(s.sent) == 4  # due: a tick, no new pace


def test_a_divergence_is_said_with_exit_code_one_and_nothing_more_is_sent():
    # a shock of 1e30 N m blows MuJoCo's state up (commands cannot: ctrlrange saturates them)
    s = Shell(scenario=ScenarioConfig(shock_start_s=0.01, shock_end_s=0.05,
                                      shock_torque_nm=1.0e30))
    s.runner.start()
    for _ in range(50):
        if s.sim.diverged:
            break
        s.runner.command(command(s.sim.t_s))
    assert s.sim.diverged and s.runner.exit_code == 1
    assert Notice.DIVERGED in s.notices()
    n = len(s.sent)
    s.tick(10.0)
    s.runner.command(command(s.sim.t_s))
    assert len(s.sent) == n


def test_the_analysis_topics_go_to_whoever_subscribes_and_markers_once_per_due_time():
    """`SimMessages.analysis`: truth and disturbance only when wanted; the markers when due on
    the sim time, and the same message again on a re-send of that time (a viewer that
    joined since gets it), never a new one between due times."""
    from tripod_msgs_py.markers import MarkersConfig, truth_markers
    sim = Simulation(SimConfig(), SensorSpec(), ScenarioConfig())
    markers = truth_markers(sim.robot, MarkersConfig(rate_hz=100.0), square_xy=np.zeros((4, 2)))
    out = SimMessages(SensorSpec(), markers)
    stamp = conv.s_to_stamp(0.0)
    wanted = {"truth"}
    sent = out.analysis(0.0, stamp, sim.plant, sim.disturbance_now, wanted=wanted.__contains__)
    assert [k for k, _ in sent] == ["truth"]
    np.testing.assert_array_equal(conv.coordinates_from_cdr(sent[0][1]).position, sim.plant.q)
    wanted = {"dist", "markers"}
    first = out.analysis(0.0, stamp, sim.plant, sim.disturbance_now, wanted=wanted.__contains__)
    assert [k for k, _ in first] == ["dist", "markers"]
    again = out.analysis(0.0, stamp, sim.plant, sim.disturbance_now, wanted=wanted.__contains__)
    assert again[1][1] is first[1][1]  # a re-send of t = 0: the same markers
    # 100 Hz markers at 500 Hz samples: the next at 0.01 s, none at 0.002 s
    assert [k for k, _ in out.analysis(0.002, stamp, sim.plant, sim.disturbance_now,
                                       wanted=wanted.__contains__)] == ["dist"]
    assert SimMessages(SensorSpec()).analysis(
        0.0, stamp, sim.plant, sim.disturbance_now, wanted=lambda k: True)[-1][0] == "dist"


def test_the_runner_says_what_is_live_its_start_line_and_its_status():
    free = Shell(lock_step=False, real_time_factor=2.0).runner
    assert free.live_parameters[0] == ("real_time_factor",)
    assert "free run at 2x real time" in free.summary and "500 Hz" in free.summary
    lock = Shell().runner
    assert lock.live_parameters[0] == () and "nothing is live" in lock.live_parameters[1]
    values, level, message = lock.status({"published_imu": 3}, rejected=2,
                                         second_source="/clock: 2 publishers")
    assert values["rejected_commands"] == 2 and values["published_imu"] == 3
    assert (level, message) == (conv.DIAG_ERROR, "/clock: 2 publishers")


def test_every_notice_has_the_severity_and_throttle_the_shell_said_it_with():
    """`SAYINGS` (the shell logs by it): the divergence an error at once, the drives' hold and
    the lock-step timeouts warnings throttled per kind, what the runner says once unthrottled."""
    from tripod_common.notices import WARN_THROTTLE_S, Say, Severity
    from tripod_sim.runner import SAYINGS
    assert set(SAYINGS) == set(Notice)
    assert SAYINGS[Notice.DIVERGED] == Say(Severity.ERROR)
    assert SAYINGS[Notice.DRIVES_HOLD] == SAYINGS[Notice.LOCK_STEP_TIMEOUT] == \
        Say(Severity.WARNING, WARN_THROTTLE_S)
    assert SAYINGS[Notice.DRIVES_RELEASED] == Say(Severity.INFO, WARN_THROTTLE_S)
    assert SAYINGS[Notice.OVERRUN] == SAYINGS[Notice.NO_RECORDER] == Say(Severity.WARNING)
