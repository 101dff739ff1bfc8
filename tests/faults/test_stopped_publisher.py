"""Issue 7, cases 3 and 4: a node stops publishing.

Case 3: the estimator stops (it is taken out of the executor): the controller detects the
stale estimate within ``stale_timeout_s`` of sim time, commands its safe behaviour, says so
once, and resumes with the law when the estimator is back.
Case 4: the controller stops: in lock-step the simulator waits ``lock_step_timeout_s``, holds
the last command, warns and moves the clock on; in free run it applies the zero-order hold
for the drives' ``command_timeout_s``, then the drives hold the stance (issue 25), and it
counts every period without an answer as late, and the answered ones on time. A stand-in
controller of the test answers each measurement with a known torque, so the held torque is
checked exactly.
"""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tests.faults_support import Pipeline, Probe, node_args
from tests.harness import spin_until
from tripod_description import ACTUATED_JOINTS, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

PERIOD_S = 0.002
STALE_TIMEOUT_S = 0.01  # controller_node default: 5 periods


def _stamp_s(msg) -> float:
    return conv.stamp_to_s(msg.header.stamp)


@pytest.mark.parametrize("safe_mode", ["damping", "zero_torque"])
def test_stale_estimate_commands_the_safe_hold_once_and_resumes(ros_context, safe_mode):
    # the timeout steps the sim until the controller sees the estimate stale (5 periods):
    # long enough that a loaded machine's slow periods do not time out as well
    args = node_args("--duration", "30", extra={
        "sim_node": ["-p", "lock_step_timeout_s:=0.5"],
        "controller_node": ["-p", f"safe_mode:={safe_mode}", "-p", "safe_damping_nms:=2.0"]})
    pipe = Pipeline(ros_context, args)
    try:
        probe = pipe.add(Probe(context=ros_context))
        probe.keep |= {topics.ESTIMATOR_STATE, topics.CONTROLLER_EFFORT_COMMANDS}
        ex, est = pipe.executor, pipe.nodes["estimator_node"]
        ctrl = pipe.nodes["controller_node"]
        assert spin_until(ex, lambda: probe.sim_time_s() >= 0.3, 60.0)
        ex.remove_node(est)  # the estimator stops publishing
        # what it already sent arrives; the controller sees the estimate go stale
        assert spin_until(ex, lambda: ctrl.supervisor.holding, 60.0)
        t_lost = ctrl.supervisor.last_estimate_s  # the newest estimate the controller used
        assert spin_until(ex, lambda: probe.sim_time_s() >= t_lost + 0.1, 60.0)
        t_back = probe.sim_time_s()
        n_during = len(probe.messages[topics.CONTROLLER_EFFORT_COMMANDS])
        n_back = est.published.counts[topics.ESTIMATOR_STATE]
        ex.add_node(est)  # back: it catches up with the measurements its queue kept
        # 50 periods on, and 25 estimates answered since it came back (while it catches up
        # it may lapse again briefly), the controller follows the estimate again
        assert spin_until(ex, lambda: probe.sim_time_s() >= t_back + 0.1
                          and not ctrl.supervisor.holding
                          and est.published.counts[topics.ESTIMATOR_STATE] >= n_back + 25, 60.0)
        probe.diagnostics.clear()  # the controller's counters, published each wall second
        assert spin_until(ex, lambda: probe.diagnostics.get("tripod_controller", {}).get(
            "stale") == "false", 60.0)
    finally:
        pipe.close()
    last_est = next(e for e in probe.messages[topics.ESTIMATOR_STATE] if _stamp_s(e) == t_lost)

    commands = probe.messages[topics.CONTROLLER_EFFORT_COMMANDS]
    outage = [c for c in commands[:n_during] if _stamp_s(c) > t_lost]
    assert outage, "no command while the estimate was stale"
    # detected within the timeout: the first safe command answers the first clock past it
    # (one period of slack: the watchdog runs on /clock, which moves one period at a time)
    assert _stamp_s(outage[0]) - t_lost <= STALE_TIMEOUT_S + PERIOD_S + 1e-9
    # The documented hold (README, DESIGN.md section 8), written out here: zero torque, or
    # τ = −D q̇ with D = safe_damping_nms = 2.0 on the joint velocities of the last estimate
    # used (read by name from its message), saturated at each motor's ctrlrange of the MJCF
    robot = RobotModel.load()
    qd_by_name = dict(zip(last_est.name, last_est.velocity))
    qd_joints = np.array([qd_by_name[j] for j in ACTUATED_JOINTS])
    limit = np.array([robot.mj.actuator(j).ctrlrange[1] for j in ACTUATED_JOINTS])
    expected = np.zeros(12) if safe_mode == "zero_torque" else \
        np.clip(-2.0 * qd_joints, -limit, limit)
    for c in outage:
        np.testing.assert_array_equal(conv.effort_command_from_msg(c)[1], expected)
    if safe_mode == "damping":
        assert np.abs(expected).max() > 0  # the damping hold is not a zero torque here
    # said once for the outage (a warning), not once per stale period; and said when it
    # resumed. (While the estimator catches up with its queue it may lapse again briefly:
    # each lapse is one more warning and one more "resumed".)
    said = probe.warnings("controller_node", "estimate stale")
    in_outage = [m for m in said if t_lost < float(m.split("t = ")[1].split(" s")[0]) <= t_back]
    assert len(in_outage) == 1, said
    resumed = [m for m in probe.logs if m.name == "controller_node" and "resumed" in m.msg]
    assert 1 <= len(resumed) and len(said) <= len(resumed) + 1 < 5
    # after the estimator is back, commands answer fresh estimates (stamps echo them) again
    estimates = {_stamp_s(e) for e in probe.messages[topics.ESTIMATOR_STATE]
                 if _stamp_s(e) > t_back}
    answers = [c for c in commands if _stamp_s(c) in estimates]
    assert len(answers) > 20
    # the law again (a safe command stamped with the clock may share an estimate's stamp)
    assert any(not np.array_equal(conv.effort_command_from_msg(c)[1], expected)
               for c in answers)
    diag = probe.diagnostics["tripod_controller"]
    assert diag["stale"] == "false"
    # at least the 0.1 s outage less the detection time, one count per clock period
    assert diag["stale_periods"] >= (0.1 - STALE_TIMEOUT_S) / PERIOD_S - 2


class StandInController(Node):
    """Answers each /joint_states with the fixed torque ``tau``, stamped with the measurement's
    stamp, while ``answering``."""

    def __init__(self, *, context, tau):
        super().__init__("stand_in_controller", context=context)
        self.tau = tau
        self.answering = True
        self.answered = 0
        self._pub = self.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                          qos.COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joints,
                                 qos.SENSOR_QOS)

    def _on_joints(self, msg) -> None:
        if self.answering:
            self._pub.publish(conv.effort_command_to_msg(msg.header.stamp, self.tau))
            self.answered += 1


TAU = np.linspace(-0.3, 0.3, 12)  # within every ctrlrange: applied exactly


def _sim_with_stand_in(ros_context, *params, launcher=()):
    extra = []
    for p in params:
        extra += ["-p", p]
    pipe = Pipeline(ros_context, node_args("--duration", "30", *launcher, nodes=("sim_node",),
                                           extra={"sim_node": extra}))
    probe = pipe.add(Probe(context=ros_context))
    probe.keep.add(topics.JOINT_STATES)
    ctrl = pipe.add(StandInController(context=ros_context, tau=TAU))
    return pipe, probe, ctrl


def test_lock_step_without_commands_waits_the_timeout_holds_warns_and_moves_on(ros_context):
    timeout_s = 0.1
    pipe, probe, ctrl = _sim_with_stand_in(
        ros_context, f"lock_step_timeout_s:={timeout_s}", "diagnostics_period_s:=0.2",
        f"lock_step_resend_s:={timeout_s}")  # no re-send within the timeout
    try:
        ex, sim = pipe.executor, pipe.nodes["sim_node"].sim
        assert spin_until(ex, lambda: probe.sim_time_s() >= 0.1, 60.0)
        ctrl.answering = False
        n0 = len(probe.clock_wall)
        # the clock moves on one period per timeout: six of them (the deadline: a hang)
        assert spin_until(ex, lambda: len(probe.clock_wall) >= n0 + 7, 60.0)
        held = probe.clock_wall[n0 + 1:n0 + 7]  # six periods, each stepped after a timeout
        sim_during = held[-1][1]
        ctrl.answering = True  # answers resume the fast pace
        timeouts_back, k_back = sim.counters.lock_step_timeouts, sim.k
        # answered again, it steps without a timeout: 25 periods, as many answers
        assert spin_until(ex, lambda: sim.k >= k_back + 25, 60.0)
        timeouts_after = sim.counters.lock_step_timeouts
        probe.diagnostics.clear()
        assert spin_until(ex, lambda: "tripod_sim" in probe.diagnostics, 60.0)
    finally:
        pipe.close()
    gaps = np.diff([w for w, _ in held])
    assert gaps.min() >= timeout_s * 0.9  # the timer (timeout/4) checks: never early
    np.testing.assert_allclose(np.diff([t for _, t in held]), PERIOD_S, atol=1e-9)
    # every held period applied the last command exactly (gear-1 motors, inside ctrlrange)
    t_held0 = held[0][1]
    during = [m for m in probe.messages[topics.JOINT_STATES]
              if t_held0 <= _stamp_s(m) <= sim_during]
    assert len(during) >= 5
    for m in during:
        np.testing.assert_array_equal(conv.encoders_from_msg(m).effort, TAU)
    assert probe.diagnostics["tripod_sim"]["lock_step_timeouts"] >= len(held)
    assert len(probe.warnings("sim_node", "holding the last command")) >= 1
    # answered again, the one period that was waiting may still time out, none after it
    assert timeouts_after - timeouts_back <= 1


def test_free_run_applies_zero_order_hold_and_counts_late_periods(ros_context):
    pipe, probe, ctrl = _sim_with_stand_in(
        ros_context, "diagnostics_period_s:=0.2",
        launcher=("--free-run", "--real-time-factor", "0.25"))
    try:
        ex, sim = pipe.executor, pipe.nodes["sim_node"].sim
        assert spin_until(ex, lambda: probe.sim_time_s() >= 0.1, 60.0)
        # answered first: 150 periods with the stand-in answering every measurement
        answered0 = (sim.counters.periods, sim.counters.late_commands, ctrl.answered)
        assert spin_until(ex, lambda: sim.counters.periods >= answered0[0] + 150, 60.0)
        answered_periods = sim.counters.periods - answered0[0]
        answered_late = sim.counters.late_commands - answered0[1]
        answers = ctrl.answered - answered0[2]
        ctrl.answering = False
        # the answers in flight arrive (every command the stand-in sent has been received)
        node = pipe.nodes["sim_node"]
        assert spin_until(ex, lambda: node.runner.commands_received >= ctrl.answered, 60.0), \
            (node.runner.commands_received, ctrl.answered)
        last_stamp_s = sim.stepping.held_stamp_s  # the newest command the simulator took
        timeouts0 = sim.drives.command_timeouts  # (a loaded machine may have held before)
        before = (sim.counters.periods, sim.counters.late_commands)
        # free run keeps stepping without answers: 150 periods (0.3 s of sim time)
        assert spin_until(ex, lambda: sim.counters.periods >= before[0] + 150, 60.0)
        periods = sim.counters.periods - before[0]
        late = sim.counters.late_commands - before[1]
        timeouts = sim.drives.command_timeouts - timeouts0
        probe.diagnostics.clear()
        assert spin_until(ex, lambda: "tripod_sim" in probe.diagnostics, 60.0)
        diag = probe.diagnostics["tripod_sim"]
    finally:
        pipe.close()
    print(f"answered: {answered_late} late of {answered_periods} periods ({answers} answers); "
          f"unanswered: {late} late of {periods}")
    # answered, a period counts late only when its answer had not arrived when it stepped:
    # how many do depends on the machine's load (measured 1-6 of 150 at load average 2.8-9.1,
    # up to 68 of 150 at 0.5x), so it is printed, not bounded (issue 26: no wall-time figure
    # in a test); the rule itself, an answered period is not late, is test_simulation's
    # (injected clock), and bench/soak.py measures the late share of free runs.
    assert answers >= answered_periods - 1
    # every period without an answer is late (the first may still be answered in flight)
    assert periods - 1 <= late <= periods, (late, periods)
    # zero-order hold: the last command stays applied while it is fresh, command_timeout_s
    # (5 periods) after its measurement; then the drives hold the stance. A sample's effort is
    # the torque of the period that ended at its stamp, so the periods that started at most
    # the timeout after the command's stamp show it.
    timeout_s = pipe.nodes["sim_node"].sim.drives.cfg.command_timeout_s
    after = [(_stamp_s(m), conv.encoders_from_msg(m).effort)
             for m in probe.messages[topics.JOINT_STATES] if _stamp_s(m) > last_stamp_s]
    # (every sample the probe took is judged: a loaded machine's probe may miss a few)
    zoh = [e for t, e in after if t - PERIOD_S <= last_stamp_s + timeout_s + 1e-7]
    hold = [e for t, e in after if t - PERIOD_S > last_stamp_s + timeout_s + 1e-7]
    assert 1 <= len(zoh) <= round(timeout_s / PERIOD_S) + 1 and len(hold) >= 100
    for e in zoh:
        np.testing.assert_array_equal(e, TAU)
    for e in hold:  # the hold law carries the robot's weight: not the stand-in's small torque
        assert np.abs(e - TAU).max() > 0.5
    assert timeouts == 1 and diag["drive_hold"] == "true", (timeouts, diag)
    assert float(diag["drive_hold_s"]) >= len(hold) * PERIOD_S - 1e-9, diag


OUTAGE_FROM_S, OUTAGE_S, AFTER_S = 1.6, 2.0, 0.8  # mid-run: the load is on, a side is driven


@pytest.mark.parametrize("law", ["dhsmc", "ismc", "id"])
def test_a_two_second_estimator_outage_holds_the_stance_and_tracking_resumes(ros_context, law):
    """Issue 15: the default safe action (stance_hold) keeps a standing robot on its feet. The
    estimator is taken out of the executor for 2 s of sim time, from t = 1.6 s (the load is
    on and the reference drives a side of the square); every law's robot keeps its footing over
    the whole run (CoM inside the true support triangle, no foot slipping 3 mm, the
    definitions of metrics.py), and the law takes over again when estimates return."""
    from tripod_description import support_margin
    from tripod_loop.metrics import com_path, contact_points, foot_slip
    args = node_args("--duration", "30", "--controller", law, extra={
        "sim_node": ["-p", "lock_step_timeout_s:=0.05"]})
    pipe = Pipeline(ros_context, args)
    try:
        probe = pipe.add(Probe(context=ros_context))
        probe.keep |= {topics.GROUND_TRUTH_STATE, topics.ESTIMATOR_STATE,
                       topics.CONTROLLER_EFFORT_COMMANDS}
        ex, est = pipe.executor, pipe.nodes["estimator_node"]
        reference = pipe.nodes["controller_node"].ctrl.reference
        assert spin_until(ex, lambda: probe.sim_time_s() >= OUTAGE_FROM_S, 120.0)
        ex.remove_node(est)
        t_lost = probe.sim_time_s()
        assert spin_until(ex, lambda: probe.sim_time_s() >= t_lost + OUTAGE_S, 120.0)
        t_back = probe.sim_time_s()
        ex.add_node(est)
        assert spin_until(ex, lambda: probe.sim_time_s() >= t_back + AFTER_S, 120.0)
        probe.diagnostics.clear()  # the controller's counters, published each sim second
        assert spin_until(ex, lambda: "tripod_controller" in probe.diagnostics, 60.0)
    finally:
        pipe.close()
    truth = {_stamp_s(m): np.frombuffer(m.position, dtype=np.float64).copy()
             for m in probe.messages[topics.GROUND_TRUTH_STATE]}  # re-sent: same stamp
    t = np.array(sorted(truth))
    q = np.array([truth[s] for s in t])
    q_ref = np.array([reference.at(s).q for s in t])
    robot = RobotModel.load()
    margin = np.array([support_margin(c, p) for c, p in
                       zip(com_path(robot, q), contact_points(robot, q))])
    slip = foot_slip(robot, q)
    assert margin.min() > 0, f"CoM left the support triangle: margin {margin.min() * 1e3:.1f} mm"
    assert slip.max() < 3e-3, f"a foot slipped {slip.max() * 1e3:.2f} mm"
    diag = probe.diagnostics["tripod_controller"]
    assert (diag["safe_mode"], diag["stale"]) == ("stance_hold", "false"), diag
    # the outage was held (a count per clock period, less the detection time)...
    assert int(diag["stale_periods"]) >= (OUTAGE_S - STALE_TIMEOUT_S) / PERIOD_S - 2
    # ...and the law is back: commands answer fresh estimates, and over the last 0.4 s the base
    # tracks the reference within 5 mm (the hold servoes the plan, so the law takes over
    # 2-3 mm off; nominal runs track to < 1 mm with DHSMC and ISMC, ~2 mm with ID under load)
    estimates = {_stamp_s(e) for e in probe.messages[topics.ESTIMATOR_STATE]
                 if _stamp_s(e) > t_back}
    answers = [c for c in probe.messages[topics.CONTROLLER_EFFORT_COMMANDS]
               if _stamp_s(c) in estimates]
    assert len(answers) > 0.5 * AFTER_S / PERIOD_S
    e_xy = np.linalg.norm(q[:, :2] - q_ref[:, :2], axis=1)
    late = t >= t_back + AFTER_S - 0.4
    assert e_xy[late].max() < 5e-3


def test_free_run_that_cannot_keep_its_rate_says_so_once(ros_context):
    """Issue 15: when more than overrun_late_share of a window of OVERRUN_WINDOW periods step
    before their command, the simulator warns once (with the measured real-time factor and
    late share) and /diagnostics say `overrun`."""
    from tripod_sim.simulation import OVERRUN_WINDOW
    pipe, probe, ctrl = _sim_with_stand_in(
        ros_context, "diagnostics_period_s:=0.2",
        launcher=("--free-run", "--real-time-factor", "0.5"))
    try:
        ex = pipe.executor
        assert spin_until(ex, lambda: probe.sim_time_s() >= 0.1, 30.0)
        ctrl.answering = False  # from here every period is late
        t_stop = probe.sim_time_s()
        assert spin_until(ex, lambda: probe.sim_time_s() >= t_stop + 1.5 * OVERRUN_WINDOW
                          * PERIOD_S, 60.0)
        probe.diagnostics.clear()
        assert spin_until(ex, lambda: "tripod_sim" in probe.diagnostics, 10.0)
        during = dict(probe.diagnostics["tripod_sim"])
        said = probe.warnings("sim_node", "cannot keep real_time_factor")
    finally:
        pipe.close()
    assert during["overrun"] == "true" and float(during["late_share"]) > 0.9
    assert len(said) == 1, said
    assert "measured real-time factor" in said[0] and "% of the last periods" in said[0]
