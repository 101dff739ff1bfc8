"""controller_node: DHSMC, ISMC or ID on the estimate (DESIGN.md sections 3, 5, 6; issue 5).

Each /estimator/state message is answered by one /controller/effort_commands message with the
same stamp, then (while somebody subscribes) /controller/reference and
/controller/sliding_surface. The law compensates the scenario's ``command_delay_periods``
(issue 15). What an estimate or a clock is answered with is the pure `SupervisedControl`'s
(supervised.py: the hold after ``stale_timeout_s`` of sim time without a fresh estimate, the
law back after ``resume_after_estimates`` fresh ones in a row; the default safe action holds
the stance, safe_hold.py). A second publisher of the clock, the estimate or the encoders is
counted and reported on /diagnostics (issue 18).
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tripod_common.errors import MessageError
from tripod_controller.config import live_gains, node_parameters, parameter_defaults
from tripod_controller.supervised import SAYINGS, STAMP_MAX_FUTURE_S, SupervisedControl
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES
from tripod_runtime import clock as rt_clock
from tripod_runtime import counters as rt_counters
from tripod_runtime import graph, parameters, process, spinning
from tripod_runtime.notices import NoticeLog

DIAGNOSTICS_PERIOD_S = 1.0  # wall seconds


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller_node", **parameters.node_options(**kwargs))
        self.cfg, scenario, law = node_parameters(self.get_name(),
                                                  parameters.given_parameters(self))
        cfg = self.cfg
        parameters.declare_defaults(self, parameter_defaults(law))
        self.core = SupervisedControl.build(cfg, scenario, law, encoders=self._read_encoders)
        self.ctrl, self.supervisor = self.core.ctrl, self.core.supervisor
        self.rejections, self._mujoco = rt_counters.Rejections(self), rt_counters.MujocoReport(self)
        self._log = NoticeLog(self, SAYINGS)
        self._encoders = None  # CDR bytes of the newest /joint_states, for stance_hold
        self._cmd_out, self._ref_out, self._s_out = (
            conv.JointStateOut(names) for names in (ACTUATED_JOINTS, COORDINATES, COORDINATES))
        node_topic = topics.node_topic  # relative names: under the node's namespace
        if not self.get_clock().ros_time_is_active:  # no TimeSource /clock: one of our own,
            self.create_subscription(Clock, node_topic(topics.CLOCK), lambda msg: None,
                                     qos.CLOCK_QOS)  # for the guard
        self.clock_guard = rt_clock.guard_sim_clock(
            self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S, on_clock=self._on_clock,
            on_reset=self._restart)
        self.create_subscription(JointState, node_topic(topics.ESTIMATOR_STATE),
                                 self._on_estimate, qos.STATE_QOS, raw=True)
        inputs = [topics.CLOCK, topics.ESTIMATOR_STATE]
        if self.core.reads_encoders:  # raw: kept as bytes, read when needed
            self.create_subscription(JointState, node_topic(topics.JOINT_STATES),
                                     self._on_encoders, qos.SENSOR_QOS, raw=True)
            inputs.append(topics.JOINT_STATES)
        self.sources = graph.SourceCheck(self, inputs)
        self._effort_pub = parameters.contract_publisher(self, topics.CONTROLLER_EFFORT_COMMANDS)
        self._ref_pub = parameters.contract_publisher(self, topics.CONTROLLER_REFERENCE)
        self._s_pub = parameters.contract_publisher(self, topics.CONTROLLER_SLIDING_SURFACE)
        self._diag_pub = parameters.contract_publisher(self, topics.DIAGNOSTICS)
        self.published = rt_counters.PublishCounts(self)  # every publisher is made by now
        spinning.steady_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        gains, live_what = live_gains(cfg.controller)  # live: taken at the next estimate
        self.live = parameters.accept_live_changes(
            self, lambda values: node_parameters(self.get_name(), values)[2].cfg, gains,
            live_what=live_what)
        self.get_logger().info(self.core.summary(cfg.controller, scenario.duration_s))

    def _on_estimate(self, data: bytes) -> None:
        """An estimate's CDR bytes: its stamp is judged first (a stale or early one costs that
        read, issue 11), then the message read and answered."""
        try:
            if not self.core.admits(cdr_stamp_s(data)):  # a late one: counted, not read
                return
            est = conv.coordinates_from_cdr(data)
        except MessageError as exc:
            return self.rejections.reject(topics.ESTIMATOR_STATE, exc)
        stamp = conv.ns_to_stamp(cdr_leading_stamp_ns(data))  # echoed exactly
        answer = self.core.on_estimate(est.t_s, est.position, est.velocity,
                                       take_gains=self.live.take)
        self._publish(stamp, est.t_s, answer)
        self._say()

    def _publish(self, stamp, t_s: float, answer) -> None:
        """The command first, then the analysis topics, as CDR bytes (cheaper than rclpy's
        serializing); nothing NaN goes out (`SupervisedControl.command`)."""
        made = self.core.command(t_s, answer, lambda tau: self._cmd_out.cdr(stamp, effort=tau))
        if made is None:  # nothing to command: a hold without fresh encoders leaves the drives
            return
        cmd, answer = made
        self._effort_pub.publish(cmd)
        if self._ref_pub.get_subscription_count() and \
                (ref := self.core.reference(t_s, answer)) is not None:
            self._ref_pub.publish(self._ref_out.cdr(stamp, position=ref.q, velocity=ref.qd))
        if answer.out is not None and self._s_pub.get_subscription_count():
            self._s_pub.publish(self._s_out.cdr(stamp, position=answer.out.s))

    def _say(self) -> None:
        self._log.say(self.core.take_notices())

    def _on_encoders(self, data: bytes) -> None:
        """Keep the newest raw encoder sample (cheap: read only when it is needed)."""
        self._encoders = data

    def _read_encoders(self):
        """(t_s, [24]) of the newest encoder sample, None if none or unreadable (counted)."""
        if self._encoders is None:
            return None
        try:
            a = conv.encoders_from_cdr(self._encoders)
        except MessageError as exc:
            return self.rejections.reject(topics.JOINT_STATES, exc)
        return a.t_s, np.concatenate([a.position, a.velocity])

    def _on_clock(self, now: float) -> None:
        """Every /clock the guard took: the safe action while the estimate is stale."""
        answer = self.core.on_clock(now)
        if answer is not None:
            self._publish(conv.s_to_stamp(now), now, answer)
        self._say()

    def _restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over."""
        self.get_logger().info("sim time went back (simulation reset): controller reset")
        self.core.restart()

    def _publish_diagnostics(self) -> None:
        second = self.sources.second_source()  # (first: the counters below are its counts)
        values, level, message, stamp = self.core.status(self.cfg.controller, {
            "rejected_messages": self.rejections.total, **self.rejections.as_counters(),
            **self.live.as_counters(), **self._mujoco.counters(),
            **self.published.as_counters(), **self.sources.as_counters()}, second_source=second)
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_controller", values,
                                                    level=level, message=message))


def main(args=None):
    raise SystemExit(process.run(ControllerNode, args))


if __name__ == "__main__":
    main()
