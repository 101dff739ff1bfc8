"""estimator_node alone, fed by the test (issue 17: README claims of the failure table).

A feeder node of the test plays the simulator: /clock, /joint_states and /base_pose with
chosen stamps. Every step waits for its effect (an estimate of a stamp, a counter), never for
a fixed time.

- encoders with their joints in another order give the very estimates of the canonical order
  (two estimators side by side, each in a namespace of its own, fed the same samples);
- an encoder sample stamped just inside the 0.5 s future limit is filtered, just outside it
  is refused; a /clock just inside the 0.5 s jump limit is taken, just outside it refused;
- at most 4 base-pose samples wait for their step (a flood keeps the newest), and the step
  uses exactly those.
"""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tests.faults_support import node_args
from tests.harness import spin_until
from tripod_description import ACTUATED, RobotModel
from tripod_estimator.estimator_node import EstimatorNode
from tripod_estimator.stream import PENDING_MAX, STAMP_MAX_FUTURE_S
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.names import ACTUATED_JOINTS
from tripod_runtime.spinning import make_executor

PERIOD_S = 0.002
T0_S = 1.0
EPS_S = 0.001  # just inside / outside a limit: half a period, far above stamp rounding (1 ns)
WAIT_S = 60.0  # only against a hang (the filter's first step loads its compiled kinematics)
ROBOT = RobotModel.load()


class Feeder(Node):
    """The simulator's side of one estimator (in namespace ``ns``); keeps its estimates."""

    def __init__(self, *, context, ns: str = ""):
        super().__init__("feeder" + ns.replace("/", "_"), context=context)
        self.clock = self.create_publisher(Clock, ns + topics.CLOCK, qos.CLOCK_QOS)
        self.joints = self.create_publisher(JointState, ns + topics.JOINT_STATES,
                                            qos.SENSOR_QOS)
        self.pose = self.create_publisher(PoseWithCovarianceStamped, ns + topics.BASE_POSE,
                                          qos.SENSOR_QOS)
        self.estimates: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.sub = self.create_subscription(JointState, ns + topics.ESTIMATOR_STATE,
                                            self._on_estimate, qos.STATE_QOS)

    def _on_estimate(self, msg) -> None:
        a = conv.coordinates_from_msg(msg)
        self.estimates.setdefault(a.t_s, (a.position, a.velocity))

    def matched(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in (self.clock, self.joints, self.pose)) \
            and self.sub.get_publisher_count() >= 1

    def encoders(self, t_s, q, qd, tau, order=None) -> None:
        m = conv.encoders_to_msg(t_s, q[ACTUATED], qd[ACTUATED], tau)
        if order is not None:  # the same values, the joints listed in another order
            m.name = [ACTUATED_JOINTS[i] for i in order]
            for field, v in (("position", q[ACTUATED]), ("velocity", qd[ACTUATED]),
                             ("effort", tau)):
                setattr(m, field, [float(v[i]) for i in order])
        self.joints.publish(m)


def _estimator(ctx, ns=None) -> EstimatorNode:
    args = node_args("--duration", "30", nodes=("estimator_node",))["estimator_node"]
    return EstimatorNode(cli_args=args + (["-r", f"__ns:={ns}"] if ns else []), context=ctx)


@pytest.fixture
def single(ros_context):
    est = _estimator(ros_context)
    feeder = Feeder(context=ros_context)
    ex = make_executor(ros_context)
    for n in (est, feeder):
        ex.add_node(n)
    try:
        assert spin_until(ex, feeder.matched, WAIT_S)
        yield ex, est, feeder
    finally:
        for n in (est, feeder):
            ex.remove_node(n)
            n.destroy_node()


def _clock(ex, est, feeder, t_s):
    feeder.clock.publish(conv.clock_to_msg(t_s))
    assert spin_until(ex, lambda: est.clock_guard.last_s == t_s, WAIT_S), t_s


def _motion(k):
    """A standing robot with some joint motion at period k (encoders, effort)."""
    rng = np.random.default_rng(k)
    q = ROBOT.stance_q()
    q[ACTUATED] += rng.normal(0.0, 2e-3, 12)
    qd = np.zeros(18)
    qd[ACTUATED] = rng.normal(0.0, 0.05, 12)
    return q, qd, rng.normal(0.0, 0.5, 12)


def test_reordered_joint_names_give_the_same_estimates(ros_context):
    a, b = _estimator(ros_context, "/a"), _estimator(ros_context, "/b")
    fa, fb = Feeder(context=ros_context, ns="/a"), Feeder(context=ros_context, ns="/b")
    ex = make_executor(ros_context)
    nodes = (a, b, fa, fb)
    for n in nodes:
        ex.add_node(n)
    order = np.random.default_rng(2).permutation(12)
    try:
        assert spin_until(ex, lambda: fa.matched() and fb.matched(), WAIT_S)
        for k in range(20):
            t = T0_S + k * PERIOD_S
            q, qd, tau = _motion(k)
            for f in (fa, fb):
                f.clock.publish(conv.clock_to_msg(t))
            assert spin_until(ex, lambda: a.clock_guard.last_s == b.clock_guard.last_s == t,
                              WAIT_S)
            fa.encoders(t, q, qd, tau)
            fb.encoders(t, q, qd, tau, order=order)
            assert spin_until(ex, lambda: t in fa.estimates and t in fb.estimates, WAIT_S), k
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
    assert a.rejections.total == b.rejections.total == 0
    # 20 filter steps, predict and update with position, velocity and effort: every one of
    # them permuted back to the canonical order, or the filters would part at once
    for t, (q, qd) in fa.estimates.items():
        np.testing.assert_array_equal(fb.estimates[t][0], q)
        np.testing.assert_array_equal(fb.estimates[t][1], qd)
    assert len(fa.estimates) == 20


def test_the_future_limit_of_an_encoder_stamp_and_of_the_clock(single):
    ex, est, feeder = single
    q, qd, tau = _motion(0)
    joints_key, clock_key = f"{topics.JOINT_STATES}:stamp", f"{topics.CLOCK}:stamp"
    _clock(ex, est, feeder, T0_S)
    feeder.encoders(T0_S, q, qd, tau)
    assert spin_until(ex, lambda: T0_S in feeder.estimates, WAIT_S)
    outside = T0_S + STAMP_MAX_FUTURE_S + EPS_S
    feeder.encoders(outside, q, qd, tau)
    assert spin_until(ex, lambda: est.rejections.counts[joints_key] == 1, WAIT_S)
    inside = T0_S + STAMP_MAX_FUTURE_S - EPS_S
    feeder.encoders(inside, q, qd, tau)
    assert spin_until(ex, lambda: inside in feeder.estimates, WAIT_S)
    assert outside not in feeder.estimates and est.rejections.counts[joints_key] == 1
    # the clock: 0.5 s plus what a simulator could have run in the wall time since the last
    # one (100x; pure test in test_node_features), that allowance switched off on the node's
    # own guard so that the 0.5 s is seen whatever the wall time between the clocks
    est.clock_guard.max_speed = 0.0
    base = est.clock_guard.last_s
    feeder.clock.publish(conv.clock_to_msg(base + STAMP_MAX_FUTURE_S + EPS_S))
    assert spin_until(ex, lambda: est.rejections.counts[clock_key] == 1, WAIT_S)
    assert est.get_clock().now().nanoseconds == round(base * 1e9)  # TimeSource untouched
    _clock(ex, est, feeder, base + STAMP_MAX_FUTURE_S - EPS_S)
    assert est.rejections.counts[clock_key] == 1
    assert STAMP_MAX_FUTURE_S == 0.5  # the README's limit


def test_at_most_four_pose_samples_wait_and_the_step_uses_them(single):
    ex, est, feeder = single
    q, qd, tau = _motion(0)
    _clock(ex, est, feeder, T0_S)
    feeder.encoders(T0_S, q, qd, tau)
    assert spin_until(ex, lambda: T0_S in feeder.estimates, WAIT_S)
    # 8 base-pose samples (the reader's queue keeps 10: none is lost before the node) at
    # distinct instants before the next encoder step; the true base pose, so none is gated
    n = 8
    stamps = [T0_S + (i + 1) * PERIOD_S / (n + 1) for i in range(n)]
    cov = np.eye(6) * 1e-6
    for t in stamps:
        feeder.pose.publish(conv.pose_to_msg(t, q[:3], [1.0, 0.0, 0.0, 0.0], cov))
    assert spin_until(ex, lambda: any(abs(ts - stamps[-1]) < 1e-9
                                      for ts, _ in est.stream.pending["base_pose"]), WAIT_S)
    pending = [ts for ts, _ in est.stream.pending["base_pose"]]
    assert PENDING_MAX == 4 and len(pending) == PENDING_MAX
    np.testing.assert_allclose(pending, stamps[-PENDING_MAX:], atol=1e-9)  # the newest
    status = est.ukf.status
    used0 = status.updates["base_pose"] + status.gated["base_pose"]
    t1 = T0_S + PERIOD_S
    feeder.encoders(t1, q, qd, tau)
    assert spin_until(ex, lambda: t1 in feeder.estimates, WAIT_S)
    # the step took exactly the 4 that waited, one update each, and nothing waits any more
    assert status.updates["base_pose"] + status.gated["base_pose"] - used0 == PENDING_MAX
    assert est.stream.pending["base_pose"] == []
    assert est.rejections.total == 0
