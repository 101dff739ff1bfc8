"""sim_node's handling of commands from the past, and its free-run pacing (issue 17; README:
"stamp from the past | lock-step: counted in late_commands, ignored; free run: a command
older than the held one is rejected", and "Free run paces the simulator at
real_time_factor": its tick schedule).

The simulator runs alone, answered by the stand-in controller of test_stopped_publisher (a fixed
torque TAU per measurement, stamped with it); the test stops the stand-in, sends its own
commands, and waits until the simulator has received every one of them.
"""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tests.faults.test_stopped_publisher import TAU, _sim_with_stand_in
from tests.harness import spin_until
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

PERIOD_S = 0.002
PAST_TAU = np.full(12, 0.7)  # inside every ctrlrange, and unlike TAU: applied, it would show
N_PAST = 5
WAIT_S = 60.0  # only against a hang


def _quiet(ex, node, ctrl):
    """Stop the stand-in and wait until the simulator received each answer it sent."""
    ctrl.answering = False
    assert spin_until(ex, lambda: node.runner.commands_received >= ctrl.answered, WAIT_S)


def _sender(pipe, ros_context):
    helper = pipe.add(Node("past_sender", context=ros_context))
    return helper.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                   qos.COMMAND_QOS)


def test_lock_step_counts_past_commands_as_late_and_ignores_them(ros_context):
    # no re-send and no timeout within the test: every command received is one of ours
    pipe, probe, ctrl = _sim_with_stand_in(ros_context, "lock_step_timeout_s:=30.0",
                                           "lock_step_resend_s:=30.0")
    try:
        ex, node = pipe.executor, pipe.nodes["sim_node"]
        sim, pub = node.sim, _sender(pipe, ros_context)
        assert spin_until(ex, lambda: sim.t_s >= 0.05 and pub.get_subscription_count(), WAIT_S)
        _quiet(ex, node, ctrl)
        assert spin_until(ex, lambda: sim.stepping.waiting, WAIT_S)
        k0, late0, received0 = sim.k, sim.counters.late_commands, node.runner.commands_received
        t = sim.stepping.expected_stamp_s  # the measurement waiting for its answer
        for j in range(1, N_PAST + 1):  # answers to measurements already stepped
            pub.publish(conv.effort_command_to_msg(t - j * PERIOD_S, PAST_TAU))
        assert spin_until(ex, lambda: node.runner.commands_received == received0 + N_PAST, WAIT_S)
        assert sim.counters.late_commands - late0 == N_PAST  # each counted late...
        assert sim.k == k0 and sim.stepping.waiting  # ...none stepped...
        np.testing.assert_array_equal(sim.command, TAU)  # ...none held
        assert node.rejections.total == 0  # late, not malformed
        pub.publish(conv.effort_command_to_msg(t, TAU))  # the awaited answer steps
        assert spin_until(ex, lambda: sim.k == k0 + 1, WAIT_S)
        np.testing.assert_array_equal(sim.plant.applied_torque(), TAU)
    finally:
        pipe.close()


def test_free_run_rejects_a_command_older_than_the_held_one(ros_context):
    pipe, probe, ctrl = _sim_with_stand_in(ros_context,
                                           launcher=("--free-run", "--real-time-factor", "0.5"))
    key = f"{topics.CONTROLLER_EFFORT_COMMANDS}:stamp"
    try:
        ex, node = pipe.executor, pipe.nodes["sim_node"]
        sim, pub = node.sim, _sender(pipe, ros_context)
        assert spin_until(ex, lambda: sim.t_s >= 0.05 and pub.get_subscription_count(), WAIT_S)
        _quiet(ex, node, ctrl)
        held = sim.stepping.held_stamp_s
        received0 = node.runner.commands_received
        for j in range(1, N_PAST + 1):
            pub.publish(conv.effort_command_to_msg(held - j * PERIOD_S, PAST_TAU))
        assert spin_until(ex, lambda: node.runner.commands_received == received0 + N_PAST, WAIT_S)
        assert node.rejections.counts[key] == N_PAST
        assert sim.stepping.held_stamp_s == held
        np.testing.assert_array_equal(sim.command, TAU)  # the zero-order hold is the last
    finally:                                             # valid command still
        pipe.close()


@pytest.mark.parametrize("factor", [0.5, 1.0])
def test_free_run_steps_one_period_per_tick_of_its_real_time_factors_schedule(ros_context,
                                                                            factor):
    """The free run's pace is its tick schedule: `TickPacer` with the control period divided
    by the factor (on an injected clock, tests/tripod_sim/test_simulation.py: a tick every period /
    factor, never ahead, no catch-up burst), and every tick steps one period. Counted here
    over 300 periods after a start-up of 50: the node's ticks and the periods it stepped
    agree to the one period in flight (a period is stepped when its command comes and sent
    at its tick). No wall-clock ratio is asserted (issue 26: it depends on the machine's
    load); the measured real-time factor of a free run is bench/soak.py's calibration
    figure, and /diagnostics report it."""
    pipe, probe, ctrl = _sim_with_stand_in(
        ros_context, launcher=("--free-run", "--real-time-factor", str(factor)))
    ex, node = pipe.executor, pipe.nodes["sim_node"]
    sim = node.sim
    assert node.runner.pacer.period_s == pytest.approx(PERIOD_S / factor, rel=1e-12)
    ticks = [0]
    due = node.runner.pacer.due

    def counted(now_s):
        d = due(now_s)
        ticks[0] += d
        return d
    try:
        assert spin_until(ex, lambda: sim.k >= 50, WAIT_S)
        node.runner.pacer.due = counted
        k0 = sim.k
        assert spin_until(ex, lambda: sim.k >= k0 + 300, WAIT_S)
        stepped = sim.k - k0
    finally:
        pipe.close()
    print(f"factor {factor}: {ticks[0]} ticks, {stepped} periods stepped")
    assert abs(ticks[0] - stepped) <= 1, (ticks[0], stepped)


def test_a_free_run_sends_every_period_up_to_its_end(ros_context):
    """The free run steps a period when its command comes and sends its measurements at the
    tick (issue 10): every period's /joint_states goes out, the run's last one (its end time)
    included, and each carries the stand-in's torque as the effort applied during it (the
    period stepped on the command that answered the one before). A run of 0.2 s: 100
    periods."""
    # (the drives' command watchdog off: on a loaded machine a stand-in late for 5 periods
    # would put the drives in their stance hold, tests/tripod_sim/test_drives.py's subject, not
    # this one's)
    pipe, probe, ctrl = _sim_with_stand_in(
        ros_context, launcher=("--free-run", "--real-time-factor", "0.5", "--duration", "0.2",
                               "--set", "sim_node", "drives.command_timeout_s:=10.0"))
    try:
        ex, sim = pipe.executor, pipe.nodes["sim_node"].sim
        last = lambda: max((conv.stamp_to_s(m.header.stamp)  # noqa: E731
                            for m in probe.messages[topics.JOINT_STATES]), default=-1.0)
        assert spin_until(ex, lambda: last() >= 0.2 - 1e-9, WAIT_S), (last(), sim.t_s)
        assert sim.finished
    finally:
        pipe.close()
    stamps = sorted({round(conv.stamp_to_s(m.header.stamp) / PERIOD_S)
                     for m in probe.messages[topics.JOINT_STATES]})
    assert stamps == list(range(0, 101)), stamps[-5:]  # none missing, the last included
    applied = [conv.encoders_from_msg(m).effort for m in probe.messages[topics.JOINT_STATES]
               if conv.stamp_to_s(m.header.stamp) > PERIOD_S]
    # every period after the first answer ran on TAU (a late period holds it too: late
    # periods are counted by the other free-run tests)
    assert len(applied) >= 99
    for e in applied:
        np.testing.assert_array_equal(e, TAU)


def test_each_period_sends_the_imu_then_the_encoders_then_the_clock(ros_context):
    # /clock last (issue 10): at the tick the estimator's samples go first, the other nodes'
    # clock callbacks after them. What the simulator's own publishers are handed, in order
    # (the order of delivery is the middleware's: one process on a loaded machine saw a
    # period's /clock before its /joint_states now and then)
    from tripod_msgs_py.cdr import cdr_stamp_s
    pipe, probe, ctrl = _sim_with_stand_in(ros_context)
    sent: list[tuple[str, float]] = []
    try:
        pubs = pipe.nodes["sim_node"]._pub
        for key, topic in (("imu", topics.IMU), ("encoders", topics.JOINT_STATES),
                           ("clock", topics.CLOCK)):
            def publish(msg, _topic=topic, _publish=pubs[key].publish):
                sent.append((_topic, cdr_stamp_s(bytes(msg))))
                return _publish(msg)
            pubs[key].publish = publish
        assert spin_until(pipe.executor, lambda: sum(
            t == topics.CLOCK for t, _ in sent) >= 60, WAIT_S)
    finally:
        pipe.close()
    first = {}
    for i, (topic, t) in enumerate(sent):
        first.setdefault((topic, round(t / PERIOD_S)), i)
    periods = sorted({k for topic, k in first if topic == topics.JOINT_STATES} &
                     {k for topic, k in first if topic == topics.CLOCK} - {0})  # (0: re-sent)
    assert len(periods) >= 50
    for k in periods:
        assert first[topics.JOINT_STATES, k] < first[topics.CLOCK, k], k
        if (topics.IMU, k) in first:  # (250 Hz: every other period)
            assert first[topics.IMU, k] < first[topics.JOINT_STATES, k], k
    assert sum(topic == topics.IMU for topic, _ in first) >= 25


def test_the_start_hold_waits_for_the_recorder_not_any_subscriber(ros_context):
    # tripod-launch --record: t = 0 is held until recorder_node subscribes to the truth; the
    # test's probe, which subscribes to it first, does not start the run (a clean-clone run
    # recorded from 0.72 s on when any subscriber ended the hold)
    pipe, probe, ctrl = _sim_with_stand_in(ros_context, "start_wait_s:=30.0",
                                           "start_wait_nodes:=[recorder_node]")
    try:
        ex, node = pipe.executor, pipe.nodes["sim_node"]
        truth = node._pub["truth"]
        assert spin_until(ex, lambda: truth.get_subscription_count() >= 1, WAIT_S)
        for _ in range(100):  # 100 executor turns: an unheld run steps a period in each
            ex.spin_once(timeout_sec=0.01)
        assert node.sim.t_s == 0.0 and ctrl.answered == 0  # held: nothing sent yet
        recorder = pipe.add(Node("recorder_node", context=ros_context))
        recorder.create_subscription(JointState, topics.GROUND_TRUTH_STATE, lambda m: None,
                                     qos.STATE_QOS)
        assert spin_until(ex, lambda: node.sim.t_s >= 0.02, WAIT_S)  # it starts
    finally:
        pipe.close()
