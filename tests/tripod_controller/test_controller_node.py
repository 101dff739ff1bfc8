"""controller_node alone, fed by the test (issue 17: README claims of the failure table).

A feeder node of the test plays the simulator's clock and the estimator: it publishes /clock
and /estimator/state with chosen stamps and collects /controller/effort_commands. Every step
waits for its effect (a command of a stamp, a counter), never for a fixed time.

- estimates already stale on arrival are ignored (`stale_estimates_ignored`), and do not end
  the safe hold; fresh ones end it only ``resume_after_estimates`` in a row (supervisor.py),
  answered with the hold until then;
- an estimate with its joints in another order gives the very command of the canonical one;
- an estimate stamped just inside the 0.5 s future limit is used, just outside it is refused;
- a /clock just inside the 0.5 s jump limit is taken, just outside it is refused before
  rclpy's TimeSource sees it.
"""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tests.faults_support import Pipeline, Probe, node_args
from tests.harness import spin_until
from tripod_controller.controller_node import STAMP_MAX_FUTURE_S
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.names import COORDINATES

T0_S = 1.0
STALE_TIMEOUT_S = 0.01  # controller_node's default (5 periods)
# "just inside / outside" a limit: 1 ms, half a control period, is far above the float64
# rounding of the stamps (1 ns) and far below the limit itself
EPS_S = 0.001
WAIT_S = 30.0  # only against a hang


class Feeder(Node):
    """Publishes the clock and estimates; keeps every command by its stamp."""

    def __init__(self, *, context):
        super().__init__("feeder", context=context)
        self.clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK_QOS)
        self.estimate = self.create_publisher(JointState, topics.ESTIMATOR_STATE,
                                              qos.STATE_QOS)
        # the raw encoders the stance hold servoes on (without fresh ones it commands
        # nothing: the drives hold)
        self.encoders = self.create_publisher(JointState, topics.JOINT_STATES, qos.SENSOR_QOS)
        self.commands: list[tuple[float, np.ndarray]] = []
        self.sub = self.create_subscription(
            JointState, topics.CONTROLLER_EFFORT_COMMANDS,
            lambda m: self.commands.append(conv.effort_command_from_msg(m)), qos.COMMAND_QOS)

    def matched(self) -> bool:
        return (self.clock.get_subscription_count() >= 1
                and self.estimate.get_subscription_count() >= 1
                and self.encoders.get_subscription_count() >= 1
                and self.sub.get_publisher_count() >= 1)

    def stamps(self) -> list[float]:
        return [t for t, _ in self.commands]

    def answered(self, t_s: float) -> list[np.ndarray]:
        return [tau for t, tau in self.commands if abs(t - t_s) < 1e-9]


def _state():
    """A standing state with some motion: positions off the stance, velocities nonzero (so
    that a permutation of the joints changes the numbers)."""
    rng = np.random.default_rng(5)
    q = RobotModel.load().stance_q() + rng.normal(0.0, 0.01, 18)
    return q, rng.normal(0.0, 0.1, 18)


@pytest.fixture
def controller(ros_context):
    pipe = Pipeline(ros_context, node_args("--duration", "30", nodes=("controller_node",)))
    try:
        feeder = pipe.add(Feeder(context=ros_context))
        probe = pipe.add(Probe(context=ros_context, name="probe"))
        assert spin_until(pipe.executor, feeder.matched, WAIT_S), "feeder did not match"
        yield pipe.executor, pipe.nodes["controller_node"], feeder, probe
    finally:
        pipe.close()


def _clock(ex, ctrl, feeder, t_s):
    """Publish the encoders and /clock of t_s (the robot at its stance) and wait until the
    controller has taken the clock."""
    theta = RobotModel.load().stance_q()[ACTUATED]
    feeder.encoders.publish(conv.encoders_to_msg(conv.s_to_stamp(t_s), theta, 0 * theta,
                                                 0 * theta))
    # taken before the clock (another topic: no order between them on the wire)
    assert spin_until(ex, lambda: (ctrl._read_encoders() or (None,))[0] == t_s, WAIT_S)
    feeder.clock.publish(conv.clock_to_msg(t_s))
    assert spin_until(ex, lambda: ctrl.supervisor.clock_s == t_s, WAIT_S), \
        (t_s, ctrl.supervisor.clock_s)


def _estimate(feeder, t_s, q, qd, order=None):
    m = conv.coordinates_to_msg(t_s, position=q, velocity=qd)
    if order is not None:  # the same values, the joints listed in another order
        m.name = [COORDINATES[i] for i in order]
        m.position = [float(q[i]) for i in order]
        m.velocity = [float(qd[i]) for i in order]
    feeder.estimate.publish(m)


def test_an_estimate_stale_on_arrival_is_ignored_and_the_hold_goes_on(controller):
    ex, ctrl, feeder, probe = controller
    q, qd = _state()
    _clock(ex, ctrl, feeder, T0_S)
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: feeder.answered(T0_S), WAIT_S)
    # the clock moves on without estimates: past the timeout the safe hold is commanded,
    # stamped with the clock
    t_stale = T0_S + 2 * STALE_TIMEOUT_S
    _clock(ex, ctrl, feeder, t_stale)
    assert spin_until(ex, lambda: feeder.answered(t_stale), WAIT_S) and ctrl.supervisor.holding
    # an estimate 1.5 timeouts older than the clock when it arrives: neither used nor
    # resumed on
    late = t_stale - 1.5 * STALE_TIMEOUT_S
    _estimate(feeder, late, q, qd)
    assert spin_until(ex, lambda: ctrl.supervisor.counters.stale_estimates_ignored == 1, WAIT_S)
    # fresh ones (within the timeout of the clock) are answered, with the hold until
    # `resume_after_estimates` of them came in a row; the last of those resumes the law
    n = ctrl.cfg.resume_after_estimates
    fresh = [t_stale - 0.8 * STALE_TIMEOUT_S + k * 1e-4 for k in range(n)]  # newer each
    for k, t in enumerate(fresh):
        _estimate(feeder, t, q, qd)
        assert spin_until(ex, lambda: feeder.answered(t), WAIT_S)
        assert ctrl.supervisor.holding == (k < n - 1), k
    assert not feeder.answered(late)
    # the law's first command starts the blend from the hold's last torque (to rounding:
    # τ_law + (τ_hold − τ_law)), not the law's own, which differs from it by newtons here
    last_held, resumed = feeder.answered(fresh[-2])[0], feeder.answered(fresh[-1])[0]
    np.testing.assert_allclose(resumed, last_held, rtol=0, atol=1e-12)
    law_tau = ctrl.ctrl.compute(fresh[-1], q, qd).tau
    assert np.abs(law_tau - last_held).max() > 0.1
    assert ctrl.supervisor.last_estimate_s == fresh[-1]
    assert ctrl.rejections.total == 0  # ignored is not rejected: the estimate was valid
    probe.diagnostics.clear()  # published each wall second
    assert spin_until(ex, lambda: "tripod_controller" in probe.diagnostics, WAIT_S)
    diag = probe.diagnostics["tripod_controller"]
    assert diag["stale_estimates_ignored"] == 1 and diag["stale"] == "false"
    assert diag["stale_periods"] == 1  # the one clock past the timeout
    assert (diag["hold_entries"], diag["resumes"], diag["estimates_held"]) == (1, 1, n - 1)


def test_reordered_joint_names_give_the_same_command(controller):
    ex, ctrl, feeder, _ = controller
    q, qd = _state()
    order = np.random.default_rng(11).permutation(18)
    _clock(ex, ctrl, feeder, T0_S)
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 1, WAIT_S)
    # DHSMC keeps no state between calls: the same estimate (a stamp may repeat) gives the
    # same torque, bit for bit, whatever order its joints come in
    _estimate(feeder, T0_S, q, qd, order=order)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 2, WAIT_S)
    canonical, reordered = feeder.answered(T0_S)
    np.testing.assert_array_equal(reordered, canonical)
    # the names are read, not only the values: the names shuffled over unpermuted values
    # describe another state, and another torque
    m = conv.coordinates_to_msg(T0_S, position=q, velocity=qd)
    m.name = [COORDINATES[i] for i in order]
    feeder.estimate.publish(m)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 3, WAIT_S)
    assert np.abs(feeder.answered(T0_S)[2] - canonical).max() > 1e-3
    assert ctrl.rejections.total == 0


def test_the_future_limit_of_an_estimate_stamp(controller):
    ex, ctrl, feeder, _ = controller
    q, qd = _state()
    key = f"{topics.ESTIMATOR_STATE}:stamp"
    _clock(ex, ctrl, feeder, T0_S)
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: feeder.answered(T0_S), WAIT_S)
    outside = T0_S + STAMP_MAX_FUTURE_S + EPS_S
    _estimate(feeder, outside, q, qd)
    assert spin_until(ex, lambda: ctrl.rejections.counts[key] == 1, WAIT_S)
    inside = T0_S + STAMP_MAX_FUTURE_S - EPS_S
    _estimate(feeder, inside, q, qd)
    assert spin_until(ex, lambda: feeder.answered(inside), WAIT_S)
    assert not feeder.answered(outside) and ctrl.rejections.counts[key] == 1
    assert STAMP_MAX_FUTURE_S == 0.5  # the README's limit


def test_the_jump_limit_of_the_clock(controller):
    ex, ctrl, feeder, _ = controller
    key = f"{topics.CLOCK}:stamp"
    # The limit is 0.5 s plus what the simulator could have run in the wall time since the
    # last clock (100x: a node held up follows the simulation again; pure test in
    # test_node_features). That allowance is switched off on the node's own guard, so the
    # 0.5 s itself is seen, whatever the wall time between the two clocks.
    ctrl.clock_guard.max_speed = 0.0
    _clock(ex, ctrl, feeder, T0_S)
    outside = T0_S + STAMP_MAX_FUTURE_S + EPS_S
    feeder.clock.publish(conv.clock_to_msg(outside))
    assert spin_until(ex, lambda: ctrl.rejections.counts[key] == 1, WAIT_S)
    assert ctrl.supervisor.clock_s == T0_S
    # refused before rclpy's TimeSource saw it: the node's ROS time did not move there
    assert ctrl.get_clock().now().nanoseconds == round(T0_S * 1e9)
    inside = T0_S + STAMP_MAX_FUTURE_S - EPS_S
    _clock(ex, ctrl, feeder, inside)
    assert ctrl.get_clock().now().nanoseconds == round(inside * 1e9)
    assert ctrl.rejections.counts[key] == 1
