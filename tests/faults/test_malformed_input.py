"""Issue 7, case 1: malformed messages on every subscribed topic of every node.

The three nodes run the lock-step pipeline in one executor; an adversary node of the test
publishes, on each topic the nodes subscribe to, messages with NaN/Inf, wrong lengths,
unknown/missing/duplicate names, non-unit quaternions and stamps from the past, the far future
or malformed. A probe subscribes to every output topic. Each bad message must be rejected and
counted per topic and reason on /diagnostics, warned about throttled, the pipeline must keep
going, and nothing non-finite may come out.
"""
from __future__ import annotations

import copy
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from tests.faults_support import ADVERSARY_FRAME, Pipeline, Probe, node_args
from tests.harness import spin_until
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES

FAR_FUTURE = Time(sec=1_000_000, nanosec=0)
# The nodes judge a message by its stamp before they read it (issue 11): an old one, or an IMU
# or pose sample like one already waiting, is dropped unread. So the content cases are sent
# with a stamp the node takes: half a millisecond after the simulator's time (an instant at
# which it samples nothing), and a command with the stamp of the measurement it answers.
OFF_GRID_S = 0.0005
PAST = Time(sec=0, nanosec=0)            # the adversary starts after t = 0.1 s
MALFORMED = Time(sec=1, nanosec=2_000_000_000)


def _joint_cases(names, fields) -> list[tuple[str, JointState]]:
    """(expected reason, message) for a JointState topic over ``names``; the content cases
    are stamped when they are sent, with the latest clock (a stamp the node takes, so that
    it reads the content)."""
    n = len(names)

    def msg(stamp, names_=names, **over):
        m = JointState()
        m.header.stamp = stamp if stamp is not None else Time(sec=-1)  # None: when sent
        m.header.frame_id = ADVERSARY_FRAME
        m.name = list(names_)
        for f in fields:
            setattr(m, f, over.get(f, [0.01] * len(names_)))
        return m

    nan = [0.01] * n
    nan[3] = math.nan
    inf = [0.01] * n
    inf[-1] = -math.inf
    first = fields[0]
    return [
        ("nonfinite", msg(None, **{first: nan})),
        ("nonfinite", msg(None, **{fields[-1]: inf})),
        ("length", msg(None, **{first: [0.01] * (n - 1)})),
        ("unknown_name", msg(None, names_=[*names[:-1], "bogus_joint"])),
        ("missing_name", msg(None, names_=list(names[:-1]))),
        ("duplicate_name", msg(None, names_=[*names[:-1], names[0]])),
        ("stamp", msg(FAR_FUTURE)),
        ("stamp", msg(MALFORMED)),
    ]


def _imu(stamp, **over) -> Imu:
    """An IMU sample; stamp None: stamped when it is sent (OFF_GRID_S after the clock)."""
    m = conv.imu_to_msg(0.0, [1, 0, 0, 0], [0, 0, 0], [0, 0, 9.81], orientation_cov=np.eye(3),
                        angular_velocity_cov=np.eye(3), linear_acceleration_cov=np.eye(3))
    m.header.stamp = stamp if stamp is not None else Time(sec=-1)
    m.header.frame_id = ADVERSARY_FRAME
    for path, v in over.items():
        obj = m
        *head, last = path.split(".")
        for h in head:
            obj = getattr(obj, h)
        setattr(obj, last, v)
    return m


def _pose(stamp, **over) -> PoseWithCovarianceStamped:
    """A base pose sample; stamp None as for `_imu`."""
    m = conv.pose_to_msg(0.0, [0, 0, 0.11], [1, 0, 0, 0], np.eye(6) * 1e-6)
    m.header.stamp = stamp if stamp is not None else Time(sec=-1)
    m.header.frame_id = ADVERSARY_FRAME
    for path, v in over.items():
        obj = m
        *head, last = path.split(".")
        for h in head:
            obj = getattr(obj, h)
        setattr(obj, last, v)
    return m


class Adversary(Node):
    """Publishes one bad message per topic in every control period the simulator steps (it
    checks each millisecond), cycling through each topic's cases: the attack is counted in
    periods, whatever the machine's speed."""

    def __init__(self, *, context, probe: Probe, sim):
        super().__init__("adversary", context=context)
        self.cases = {
            topics.JOINT_STATES: _joint_cases(ACTUATED_JOINTS, ("position", "velocity", "effort"))
            + [("stamp", None)],  # past: filled below
            topics.CONTROLLER_EFFORT_COMMANDS: _joint_cases(ACTUATED_JOINTS, ("effort",)),
            topics.ESTIMATOR_STATE: _joint_cases(COORDINATES, ("position", "velocity"))
            + [("stamp", None)],
            topics.IMU: [("nonfinite", _imu(None, **{"orientation.w": math.nan})),
                         ("nonfinite", _imu(None, **{"angular_velocity.y": math.inf})),
                         ("nonfinite", _imu(None, **{"orientation_covariance": [math.nan] * 9})),
                         ("quaternion", _imu(None, **{"orientation.w": 0.5})),
                         ("stamp", _imu(FAR_FUTURE)), ("stamp", _imu(MALFORMED)),
                         ("stamp", _imu(PAST))],
            topics.BASE_POSE: [("nonfinite", _pose(None, **{"pose.pose.position.x": math.nan})),
                               ("quaternion", _pose(None, **{"pose.pose.orientation.w": 0.0})),
                               ("stamp", _pose(FAR_FUTURE)), ("stamp", _pose(MALFORMED)),
                               ("stamp", _pose(PAST))],
            topics.CLOCK: [("stamp", Clock(clock=MALFORMED)), ("stamp", Clock(clock=FAR_FUTURE)),
                           ("stamp", Clock(clock=Time(sec=-5, nanosec=0)))],
        }
        # a message from the past: a valid one stamped t = 0 (the pipeline is beyond it)
        for topic, names, fields in ((topics.JOINT_STATES, ACTUATED_JOINTS,
                                      ("position", "velocity", "effort")),
                                     (topics.ESTIMATOR_STATE, COORDINATES,
                                      ("position", "velocity"))):
            valid = copy.deepcopy(self.cases[topic][0][1])
            valid.header.stamp = Time(sec=PAST.sec, nanosec=PAST.nanosec)
            setattr(valid, fields[0], [0.01] * len(names))
            self.cases[topic][-1] = ("stamp", valid)
        self.pubs = {t: self.create_publisher(topics.TOPIC_TYPES[t], t, qos.TOPIC_QOS[t])
                     for t in self.cases}
        self.sent: dict[str, int] = {t: 0 for t in self.cases}
        self.active = False
        self._sim = sim  # the simulation core, for stamps the nodes take (OFF_GRID_S)
        self._last_k = -1
        self.create_timer(0.001, self._tick)

    def _tick(self) -> None:
        if not self.active or self._sim.k == self._last_k:
            return
        self._last_k = self._sim.k
        for topic, cases in self.cases.items():
            _, msg = cases[self.sent[topic] % len(cases)]
            content_case = getattr(msg, "header", None) is not None and msg.header.stamp.sec == -1
            if content_case:  # stamped when sent (see OFF_GRID_S)
                expected = self._sim.stepping.expected_stamp_s
                t = (expected if expected == expected else self._sim.t_s) \
                    if topic == topics.CONTROLLER_EFFORT_COMMANDS else self._sim.t_s + OFF_GRID_S
                msg.header.stamp = conv.s_to_stamp(t)
            self.pubs[topic].publish(msg)
            if content_case:
                msg.header.stamp = Time(sec=-1)
            self.sent[topic] += 1

    def rounds(self) -> int:
        return min(self.sent[t] // len(c) for t, c in self.cases.items())


# Which node reports which topic's rejections on /diagnostics (status name).
STATUSES = ("tripod_sim", "tripod_estimator", "tripod_controller")
SUBSCRIBERS = {
    topics.JOINT_STATES: ["tripod_estimator"],
    topics.IMU: ["tripod_estimator"],
    topics.BASE_POSE: ["tripod_estimator"],
    topics.CONTROLLER_EFFORT_COMMANDS: ["tripod_sim"],
    topics.ESTIMATOR_STATE: ["tripod_controller"],
    topics.CLOCK: ["tripod_estimator", "tripod_controller"],
}


def test_bad_messages_on_every_subscribed_topic_are_rejected_counted_and_never_propagated(
        ros_context):
    args = node_args("--duration", "30", extra={"sim_node": ["-p", "diagnostics_period_s:=0.25"]})
    pipe = Pipeline(ros_context, args)
    try:
        probe = pipe.add(Probe(context=ros_context))
        adversary = pipe.add(Adversary(context=ros_context, probe=probe,
                                       sim=pipe.nodes["sim_node"].sim))
        ex = pipe.executor
        assert spin_until(ex, lambda: probe.sim_time_s() >= 0.1, 30.0), "pipeline did not start"
        sim = pipe.nodes["sim_node"].sim
        adversary.active = True
        k_start = sim.k
        # three rounds of every case on every topic, one batch per period: the pipeline
        # stepped a period for every batch (lock-step: a node that stopped would stop it,
        # and the attack with it; the wall deadline is only against a hang)
        assert spin_until(ex, lambda: adversary.rounds() >= 3, 120.0)
        adversary.active = False
        k_attack_end = sim.k
        t_attack_end = probe.sim_time_s()
        # the pipeline keeps running (50 periods more), and diagnostics published after the
        # attack carry the counts (every node publishes them every second of wall time)
        probe.diagnostics.clear()
        assert spin_until(ex, lambda: set(probe.diagnostics) >= set(STATUSES) and
                          probe.sim_time_s() >= t_attack_end + 0.1, 120.0), \
            (sorted(probe.diagnostics), probe.sim_time_s(), t_attack_end)
    finally:
        pipe.close()

    batches = 3 * max(len(c) for c in adversary.cases.values())
    assert k_attack_end - k_start >= batches - 1, (k_start, k_attack_end)
    # no period waited for the lock-step timeout: every answer came through the attack
    assert probe.diagnostics["tripod_sim"]["lock_step_timeouts"] == 0
    # nothing non-finite was published by any node, on any topic
    assert probe.non_finite == []
    for topic in (topics.JOINT_STATES, topics.IMU, topics.ESTIMATOR_STATE, topics.ESTIMATOR_ODOM,
                  topics.CONTROLLER_EFFORT_COMMANDS, topics.GROUND_TRUTH_STATE):
        assert probe.counts[topic] > 50, topic

    # every (topic, reason) sent is counted by each subscriber, on /diagnostics (a command
    # that does not answer the measurement the simulator waits for is late, whatever its
    # content: its stamp is read first and it is never decoded; the content cases of the
    # commands race the controller's answer, so they have a test of their own below)
    assert set(probe.diagnostics) >= set(STATUSES), (sorted(probe.diagnostics), dict(probe.counts))
    for topic, cases in adversary.cases.items():
        if topic == topics.CONTROLLER_EFFORT_COMMANDS:
            continue
        for status in SUBSCRIBERS[topic]:
            diag = probe.diagnostics[status]
            for reason in {r for r, _ in cases}:
                key = f"rejected {topic}:{reason}"
                assert diag.get(key, 0) >= 3, (status, key, sorted(diag))
    sim = probe.diagnostics["tripod_sim"]
    assert sim["rejected_messages"] + sim["late_commands"] >= 3 * (len(adversary.cases[
        topics.CONTROLLER_EFFORT_COMMANDS]))
    for status in ("tripod_sim", "tripod_estimator", "tripod_controller"):
        assert probe.diagnostics[status]["rejected_messages"] > 0
    # the plant kept stepping normally
    assert sim["diverged"] == "no"

    # warnings are throttled: one per node per 2 s (WARN_THROTTLE_S), not one per message
    wall_s = probe.clock_wall[-1][0] - probe.clock_wall[0][0]
    for node in ("sim_node", "estimator_node", "controller_node"):
        warned = probe.warnings(node, "rejected a message")
        assert 1 <= len(warned) <= wall_s / 2.0 + 2, (node, len(warned))
    assert sum(adversary.sent.values()) > 10 * len(probe.warnings("estimator_node", "rejected"))


def test_reordered_names_are_taken_in_canonical_order(ros_context):
    """A command with its joints in another order is permuted, not rejected: the sim applies
    the same torque per joint as for the canonical order (seen in /joint_states' effort)."""
    args = node_args("--duration", "30", nodes=("sim_node",))
    pipe = Pipeline(ros_context, args)
    try:
        probe = pipe.add(Probe(context=ros_context))
        probe.keep.add(topics.JOINT_STATES)
        helper = pipe.add(Node("reorderer", context=ros_context))
        pub = helper.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                      qos.COMMAND_QOS)
        tau = np.linspace(-0.5, 0.5, 12)  # well inside every joint's ctrlrange
        order = np.random.default_rng(3).permutation(12)
        ex = pipe.executor
        assert spin_until(ex, lambda: probe.messages[topics.JOINT_STATES], 30.0)
        for _ in range(3):  # answer three measurements with the reordered command
            last = probe.messages[topics.JOINT_STATES][-1]
            n_before = len(probe.messages[topics.JOINT_STATES])
            m = JointState()
            m.header.stamp = last.header.stamp
            m.name = [ACTUATED_JOINTS[i] for i in order]
            m.effort = [float(tau[i]) for i in order]
            pub.publish(m)
            assert spin_until(ex, lambda: len(probe.messages[topics.JOINT_STATES]) > n_before
                              and conv.stamp_to_s(probe.messages[topics.JOINT_STATES][-1]
                                                  .header.stamp) > conv.stamp_to_s(
                                  last.header.stamp), 10.0)
        applied = conv.encoders_from_msg(probe.messages[topics.JOINT_STATES][-1]).effort
    finally:
        pipe.close()
    # motors with gear 1: the applied force is the command (float64 through MuJoCo)
    np.testing.assert_allclose(applied, tau, atol=1e-12)
    assert probe.diagnostics.get("tripod_sim", {}).get("rejected_messages", 0) == 0


def test_malformed_answers_are_rejected_for_their_content_and_the_valid_one_steps(ros_context):
    """The simulator reads a command's stamp first; a command with the stamp of the awaited
    measurement is then decoded and checked: each malformed one is counted for its reason,
    applies nothing, and the valid answer that follows steps the period."""
    pipe = Pipeline(ros_context, node_args("--duration", "30", nodes=("sim_node",)))
    try:
        probe = pipe.add(Probe(context=ros_context))
        helper = pipe.add(Node("answerer", context=ros_context))
        pub = helper.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                      qos.COMMAND_QOS)
        sim, ex = pipe.nodes["sim_node"].sim, pipe.executor
        cases = _joint_cases(ACTUATED_JOINTS, ("effort",))[:6]  # the content cases
        assert spin_until(ex, lambda: sim.stepping.waiting and pub.get_subscription_count(),
                          30.0)
        for _ in range(3):
            t = sim.t_s
            for _, bad in cases:
                bad.header.stamp = conv.s_to_stamp(t)
                pub.publish(bad)
            pub.publish(conv.effort_command_to_msg(t, np.zeros(12)))
            assert spin_until(ex, lambda: sim.t_s > t, 10.0)
        probe.diagnostics.clear()
        assert spin_until(ex, lambda: "tripod_sim" in probe.diagnostics, 10.0)
    finally:
        pipe.close()
    diag = probe.diagnostics["tripod_sim"]
    for reason in {r for r, _ in cases}:
        key = f"rejected {topics.CONTROLLER_EFFORT_COMMANDS}:{reason}"
        assert diag.get(key, 0) >= 3, (key, sorted(diag))
    assert diag["periods"] >= 3 and diag["lock_step_timeouts"] == 0
