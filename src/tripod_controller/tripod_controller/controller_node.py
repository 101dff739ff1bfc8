"""controller_node: DHSMC, ISMC or ID on the estimate (DESIGN.md sections 3, 5, 6; issue 5).

Each /estimator/state message is answered by one /controller/effort_commands message with the
same stamp, then (while somebody subscribes) /controller/reference and
/controller/sliding_surface. The law compensates the scenario's ``command_delay_periods``
(issue 15). When to hold safely and when to resume is the pure `Supervisor`'s (supervisor.py:
the hold after ``stale_timeout_s`` of sim time without a fresh estimate, the law back after
``resume_after_estimates`` fresh ones in a row); the default safe action holds the stance
(safe_hold.py). A second publisher of the clock, the estimate or the encoders is counted and
reported on /diagnostics (issue 18).
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tripod_controller.config import law_gain_names, node_parameters, parameter_defaults
from tripod_controller.controller import Controller
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.safe_hold import SafeAction
from tripod_controller.supervisor import Command, ResumeBlend, Supervisor
from tripod_description import ACTUATED, NU, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES
from tripod_msgs_py.ros_runtime import (
    MujocoReport,
    PublishCounts,
    Rejections,
    SourceCheck,
    accept_live_changes,
    contract_publisher,
    declare_defaults,
    guard_sim_clock,
    node_options,
    run,
    steady_timer,
)
from tripod_msgs_py.stamps import RESET_MAX_LEAD_S
from tripod_scenario.terrain import start_configuration

STAMP_MAX_FUTURE_S = 0.5  # sim s an estimate or /clock may lead the newest clock or estimate
DIAGNOSTICS_PERIOD_S = 1.0  # wall seconds


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller_node", **node_options(**kwargs))
        self.cfg, scenario, law = node_parameters(self.get_name(), {
            n: p.value for n, p in self.get_parameters_by_prefix("").items()})
        cfg = self.cfg
        declare_defaults(self, parameter_defaults(law))
        robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        q0 = start_configuration(robot, scenario)  # where it stands at start (issue 28)
        self.ctrl = Controller(law, robot, ReferenceTrajectory(robot, scenario, q0=q0),
                               delay_periods=scenario.command_delay_periods,
                               compensate_delay=cfg.compensate_delay,
                               lapse_s=cfg.stale_timeout_s)
        self.safe = SafeAction(cfg.safe_mode, robot, self.ctrl.inverse_dynamics,
                               self.ctrl.plan, kp_nm_rad=cfg.safe_kp_nm_rad,
                               kd_nms_rad=cfg.safe_kd_nms_rad, damping_nms=cfg.safe_damping_nms)
        self.supervisor = Supervisor(stale_timeout_s=cfg.stale_timeout_s,
                                     resume_after_estimates=cfg.resume_after_estimates)
        self.blend = ResumeBlend(cfg.resume_blend_periods)
        self.rejections = Rejections(self)
        self._mujoco = MujocoReport(self)  # MuJoCo's warnings: counted, not printed
        self._after_reset = False  # no estimate taken since the sim clock jumped back
        self._last_q = q0  # q of the last estimate: the plan's re-sync
        self._last_qd = np.zeros(robot.mj.nv)  # q̇ of the last estimate, for the damping hold
        self._encoders = None  # CDR bytes of the newest /joint_states, for stance_hold
        self._infeasible = self._control_failures = 0
        self._cmd_out = conv.JointStateOut(ACTUATED_JOINTS)
        self._ref_out = conv.JointStateOut(COORDINATES)
        self._s_out = conv.JointStateOut(COORDINATES)
        node_topic = topics.node_topic  # relative names: under the node's namespace
        if not self.get_clock().ros_time_is_active:  # no TimeSource /clock: one of our own,
            self.create_subscription(Clock, node_topic(topics.CLOCK), lambda msg: None,
                                     qos.CLOCK_QOS)  # for the guard
        self.clock_guard = guard_sim_clock(self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S,
                                           on_clock=self._on_clock, on_reset=self._restart)
        self.create_subscription(JointState, node_topic(topics.ESTIMATOR_STATE),
                                 self._on_estimate, qos.STATE_QOS, raw=True)
        inputs = [topics.CLOCK, topics.ESTIMATOR_STATE]
        if cfg.safe_mode == "stance_hold":  # raw: kept as bytes, read when needed
            self.create_subscription(JointState, node_topic(topics.JOINT_STATES),
                                     self._on_encoders, qos.SENSOR_QOS, raw=True)
            inputs.append(topics.JOINT_STATES)
        self.sources = SourceCheck(self, inputs)
        self._effort_pub = contract_publisher(self, topics.CONTROLLER_EFFORT_COMMANDS)
        self._ref_pub = contract_publisher(self, topics.CONTROLLER_REFERENCE)
        self._s_pub = contract_publisher(self, topics.CONTROLLER_SLIDING_SURFACE)
        self._diag_pub = contract_publisher(self, topics.DIAGNOSTICS)
        self.published = PublishCounts(self)  # every publisher is made by now
        steady_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        gains = law_gain_names(cfg.controller)  # live: taken at the next estimate
        self.live = accept_live_changes(
            self, lambda values: node_parameters(self.get_name(), values)[2].cfg, gains,
            live_what=f"live: the {cfg.controller} gains {', '.join(sorted(gains))}")
        delay = self.ctrl.delay_periods
        self.get_logger().info(f"{cfg.controller} on {topics.ESTIMATOR_STATE}, scenario of "
                               f"{scenario.duration_s:g} s" + (
                                   f", compensating {delay} periods of command delay"
                                   if delay else ""))

    def _on_estimate(self, data: bytes) -> None:
        """An estimate's CDR bytes: its stamp is judged first (a stale or early one costs that
        read, issue 11), then the message read, then what the supervisor says is done."""
        sup = self.supervisor
        try:
            t_s = cdr_stamp_s(data)
            sup.check_stamp(t_s, max_future_s=RESET_MAX_LEAD_S if self._after_reset
                            else STAMP_MAX_FUTURE_S)
            if sup.is_stale(t_s):  # a late (catching-up) estimate: counted (IGNORE), not read
                sup.on_estimate(t_s)
                return
            est = conv.coordinates_from_cdr(data)
        except MessageError as exc:
            return self.rejections.reject(topics.ESTIMATOR_STATE, exc)
        self._after_reset = False
        stamp = conv.ns_to_stamp(cdr_leading_stamp_ns(data))  # echoed exactly
        command = sup.on_estimate(est.t_s)
        if command is Command.HOLD:  # the stream has not proved itself yet
            self._last_q, self._last_qd = est.position, est.velocity
            return self._publish_safe(stamp, est.t_s)
        if command is Command.RESUME:
            self.ctrl.law.resume()
            self.get_logger().info(f"{self.cfg.resume_after_estimates} fresh estimates in a "
                                   f"row at t = {est.t_s:.3f} s: control resumed")
        gains = self.live.take()  # a parameter change since the last period
        if gains is not None:
            self.ctrl.law.retune(gains)
        resyncs = self.ctrl.plan.resyncs
        try:
            out = self.ctrl.compute(est.t_s, est.position, est.velocity)
        except (ValueError, np.linalg.LinAlgError) as exc:  # a state the model cannot take
            self._control_failures += 1
            self.get_logger().error(f"control law failed at t = {est.t_s:.3f} s ({exc}); "
                                    f"{self.cfg.safe_mode}", throttle_duration_sec=2.0)
            return self._publish_safe(stamp, est.t_s)
        self._say_resync(resyncs, est.t_s)
        self._last_q, self._last_qd = est.position, est.velocity
        self._infeasible += not out.in_friction_cone
        if command is Command.RESUME:
            self.blend.start(out.tau)
        tau = self.blend.apply(out.tau, self.safe.limits)
        try:
            cmd = self._cmd_out.cdr(stamp, effort=tau)
        except MessageError as exc:  # nothing NaN goes out: hold safely instead
            self.get_logger().error(f"control output rejected ({exc}); safe hold",
                                    throttle_duration_sec=2.0)
            return self._publish_safe(stamp, est.t_s)
        self._effort_pub.publish(cmd)  # the command first, then the analysis topics, as CDR
        if self._ref_pub.get_subscription_count():  # bytes: rclpy's serializing costs more
            self._ref_pub.publish(self._ref_out.cdr(stamp, position=out.ref_now.q,
                                                    velocity=out.ref_now.qd))
        if self._s_pub.get_subscription_count():
            self._s_pub.publish(self._s_out.cdr(stamp, position=out.s))

    def _on_encoders(self, data: bytes) -> None:
        """Keep the newest raw encoder sample (cheap: read only when it is needed)."""
        self._encoders = data

    def _on_clock(self, now: float) -> None:
        """Every /clock the guard took: the safe action while the estimate is stale."""
        command = self.supervisor.on_clock(now)
        if command is Command.START_HOLD:
            self.blend.stop()
            self.get_logger().warning(
                f"estimate stale at t = {now:.3f} s (last {self.supervisor.last_estimate_s:.3f}"
                f" s, timeout {self.cfg.stale_timeout_s} s): {self.cfg.safe_mode}")
        if command is Command.HOLD or command is Command.START_HOLD:
            self._publish_safe(conv.s_to_stamp(now), now)

    def _restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over."""
        self.get_logger().info("sim time went back (simulation reset): controller reset")
        self.ctrl.reset()
        self.supervisor.reset()
        self.blend.stop()
        self._after_reset = True

    def _publish_safe(self, stamp, t_s: float) -> None:
        """The safe action at time t_s, stamped ``stamp`` (stance_hold: with the newest raw
        encoders if they are fresh)."""
        enc = None
        if self.safe.stance is not None and self._encoders is not None:
            try:
                a = conv.encoders_from_cdr(self._encoders)
                if not self.supervisor.is_stale(a.t_s):
                    enc = np.concatenate([a.position, a.velocity])
            except MessageError as exc:
                self.rejections.reject(topics.JOINT_STATES, exc)
        plan = self.ctrl.plan
        if plan.lapsed(t_s):  # back from a pause: the plan waits where the robot stands
            resyncs = plan.resyncs
            plan.resync(t_s, self._last_q[ACTUATED] if enc is None else enc[:NU])
            self._say_resync(resyncs, t_s)
        tau = self.blend.held(self.safe.torque(t_s, self._last_qd, enc))
        self._effort_pub.publish(self._cmd_out.cdr(stamp, effort=tau))
        plan.commanded(t_s)
        if self.safe.stance is not None and self._ref_pub.get_subscription_count():
            ref = plan.at(t_s)  # the plan the hold servoes
            self._ref_pub.publish(self._ref_out.cdr(stamp, position=ref.q, velocity=ref.qd))

    def _say_resync(self, resyncs: int, t_s: float) -> None:
        """Log a re-synchronization of the plan that the last command made (`PlanClock`)."""
        if self.ctrl.plan.resyncs > resyncs:
            self.get_logger().warning(
                f"commands lapsed before t = {t_s:.3f} s (paused or restarted): the plan "
                f"re-synchronized to where the robot stands, "
                f"{self.ctrl.plan.offset_periods * self.ctrl.period_s:.3f} s behind the clock",
                throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        sup, holding = self.supervisor, self.supervisor.holding
        values = {"controller": self.cfg.controller, "stale": holding,
                  "safe_mode": self.cfg.safe_mode, **sup.counters.as_counters(),
                  "outside_friction_cone": self._infeasible,
                  "control_failures": self._control_failures,
                  "compensated_delay_periods": self.ctrl.delay_periods,
                  "plan_resyncs": self.ctrl.plan.resyncs,
                  "plan_offset_s": round(self.ctrl.plan.offset_periods * self.ctrl.period_s, 6),
                  "rejected_messages": self.rejections.total, **self.rejections.as_counters(),
                  **self.live.as_counters(), **self._mujoco.counters(),
                  **self.published.as_counters()}
        level = conv.DIAG_WARN if holding else conv.DIAG_OK
        message = f"estimate stale: {self.cfg.safe_mode}" if holding else ""
        if self.sources.check():
            level, message = conv.DIAG_ERROR, self.sources.last
        values.update(self.sources.as_counters())
        stamp = sup.last_estimate_s if math.isfinite(sup.last_estimate_s) else 0.0
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_controller", values,
                                                    level=level, message=message))


def main(args=None):
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
