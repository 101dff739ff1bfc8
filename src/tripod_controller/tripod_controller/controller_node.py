"""controller_node: DHSMC, ISMC or ID on the estimate (DESIGN.md sections 3, 5, 6; issue 5).

Each /estimator/state message is answered by one /controller/effort_commands message with the
same stamp (and /controller/reference, /controller/sliding_surface while somebody subscribes).
The law compensates the scenario's ``command_delay_periods`` (issue 15). A watchdog on
/clock: when the newest estimate is older than ``stale_timeout_s`` of simulation time, the node
commands its safe action stamped with the clock, says so once, and resumes with the law when
estimates return. The default safe action holds the stance (gravity-compensated joint PD on
the raw encoders, which keep coming when only the estimate is missing; safe_hold.py). A second
publisher of the clock, the estimate or the encoders (a second run in the namespace) is counted
and reported on /diagnostics (issue 18).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tripod_controller.controller import Controller
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.laws import CONTROLLERS, make_law
from tripod_controller.safe_hold import SAFE_MODES, StanceHold, safe_torque
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py import qos, topics
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES
from tripod_msgs_py.params import (
    ROS_BUILTIN_PARAMETERS, ParameterError, build_sections, finite_positive)
from tripod_msgs_py.ros_runtime import (
    MujocoReport, PublishCounts, Rejections, SourceCheck, contract_publisher, guard_sim_clock,
    node_options, run, steady_timer)
from tripod_msgs_py.stamps import RESET_MAX_LEAD_S, check_stamp_order
from tripod_scenario import ScenarioConfig

STAMP_MAX_FUTURE_S = 0.5  # sim s an estimate or /clock may lead the newest clock or estimate
DIAGNOSTICS_PERIOD_S = 1.0  # wall seconds


@dataclass(frozen=True)
class ControllerNodeConfig:
    """controller_node parameters besides the law's gains (which depend on ``controller``)."""

    controller: str = "dhsmc"           # dhsmc | ismc | id
    stale_timeout_s: float = 0.01       # sim time without a fresh estimate: 5 periods at 500 Hz
    safe_mode: str = "stance_hold"      # stance_hold | damping (τ = -D q̇) | zero_torque
    safe_kp_nm_rad: float = 30.0        # stance_hold: joint stiffness about the held angles
    safe_kd_nms_rad: float = 0.5        # stance_hold: joint damping
    safe_damping_nms: float = 1.0       # D of the damping hold (N m s/rad)
    compensate_delay: bool = True       # predict over the scenario's command delay

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f"safe_mode must be one of {SAFE_MODES}, got {self.safe_mode!r}")
        for name in ("stale_timeout_s", "safe_damping_nms", "safe_kp_nm_rad", "safe_kd_nms_rad"):
            finite_positive(name, getattr(self, name))


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller_node", **node_options(**kwargs))
        given = {n: p.value for n, p in self.get_parameters_by_prefix("").items()}
        own = {k: v for k, v in given.items()
               if k.startswith("scenario.") or k in ControllerNodeConfig.__dataclass_fields__
               or k in ROS_BUILTIN_PARAMETERS}
        c = build_sections(self.get_name(), {"": ControllerNodeConfig, "scenario": ScenarioConfig},
                           own)
        self.cfg, scenario = c[""], c["scenario"]
        gains = {k: v for k, v in given.items() if k not in own}
        try:
            law = make_law(self.cfg.controller, gains or None)
        except ValueError as exc:
            raise ParameterError(f"{self.get_name()}: {exc}") from exc
        robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        self.ctrl = Controller(law, robot, ReferenceTrajectory(robot, scenario),
                               delay_periods=scenario.command_delay_periods,
                               compensate_delay=self.cfg.compensate_delay)
        self.hold = StanceHold(robot, self.ctrl.inverse_dynamics, self.ctrl.reference,
                               kp_nm_rad=self.cfg.safe_kp_nm_rad,
                               kd_nms_rad=self.cfg.safe_kd_nms_rad)
        self.rejections = Rejections(self)
        self._mujoco = MujocoReport(self)  # MuJoCo's warnings: counted, not printed
        self._clock_s: float | None = None  # newest accepted /clock (sim s)
        self._after_reset = False  # no estimate taken since the sim clock jumped back
        self._last_estimate_s = -math.inf
        self._last_good = robot.stance_q(), np.zeros(robot.mj.nv)  # q, q̇ of the last estimate
        self._encoders = None  # CDR bytes of the newest /joint_states, for stance_hold
        self._stale = False
        self._stale_periods = 0
        self._stale_estimates = 0
        self._infeasible = 0
        self._control_failures = 0
        self._cmd_out = conv.JointStateOut(ACTUATED_JOINTS)
        self._ref_out = conv.JointStateOut(COORDINATES)
        self._s_out = conv.JointStateOut(COORDINATES)

        node_topic = topics.node_topic  # relative names: under the node's namespace
        if not self.get_clock().ros_time_is_active:  # no TimeSource /clock: one of our own,
            self.create_subscription(Clock, node_topic(topics.CLOCK), lambda msg: None,
                                     qos.CLOCK_QOS)  # for the guard
        self.clock_guard = guard_sim_clock(self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S,
                                           on_clock=self._watchdog, on_reset=self._restart)
        self.create_subscription(JointState, node_topic(topics.ESTIMATOR_STATE),
                                 self._on_estimate, qos.STATE_QOS, raw=True)
        inputs = [topics.CLOCK, topics.ESTIMATOR_STATE]
        if self.cfg.safe_mode == "stance_hold":  # raw: kept as bytes, read when needed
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
        delay = self.ctrl.delay_periods
        self.get_logger().info(
            f"{self.cfg.controller} on {topics.ESTIMATOR_STATE}, scenario of "
            f"{scenario.duration_s:g} s" + (f", compensating {delay} periods of command delay"
                                            if delay else ""))

    def _on_estimate(self, data: bytes) -> None:
        """An estimate's CDR bytes: its stamp is judged first (a stale or early one costs that
        read, issue 11), then the message read from the bytes."""
        try:
            t_s = cdr_stamp_s(data)
            last = self._last_estimate_s
            check_stamp_order(t_s, last_s=last - 1e-9 if math.isfinite(last) else None,
                              now_s=self._clock_s,
                              max_future_s=RESET_MAX_LEAD_S if self._after_reset
                              else STAMP_MAX_FUTURE_S)
            if self._clock_s is not None and self._clock_s - t_s > self.cfg.stale_timeout_s:
                self._stale_estimates += 1  # a late (catching-up) estimate: neither used nor
                return                      # resumed on
            est = conv.coordinates_from_cdr(data)
        except MessageError as exc:
            return self.rejections.reject(topics.ESTIMATOR_STATE, exc)
        self._last_estimate_s = est.t_s
        self._after_reset = False
        stamp = conv.ns_to_stamp(cdr_leading_stamp_ns(data))  # echoed exactly
        if self._stale:
            self._stale = False
            self.ctrl.law.resume()
            self.get_logger().info(f"fresh estimate at t = {est.t_s:.3f} s: control resumed")
        try:
            out = self.ctrl.compute(est.t_s, est.position, est.velocity)
        except (ValueError, np.linalg.LinAlgError) as exc:  # a state the model cannot take
            self._control_failures += 1
            self.get_logger().error(f"control law failed at t = {est.t_s:.3f} s ({exc}); "
                                    f"{self.cfg.safe_mode}", throttle_duration_sec=2.0)
            return self._publish_safe(stamp, est.t_s)
        self._last_good = est.position, est.velocity
        if not out.in_friction_cone:
            self._infeasible += 1
        try:
            cmd = self._cmd_out.cdr(stamp, effort=out.tau)
        except MessageError as exc:  # nothing NaN goes out: hold safely instead
            self.get_logger().error(f"control output rejected ({exc}); safe hold",
                                    throttle_duration_sec=2.0)
            return self._publish_safe(stamp, est.t_s)
        self._effort_pub.publish(cmd)
        if self._ref_pub.get_subscription_count():
            self._ref_pub.publish(self._ref_out.fill(stamp, position=out.ref_now.q,
                                                     velocity=out.ref_now.qd))
        if self._s_pub.get_subscription_count():
            self._s_pub.publish(self._s_out.fill(stamp, position=out.s))

    def _on_encoders(self, data: bytes) -> None:
        """Keep the newest raw encoder sample (cheap: read only when it is needed)."""
        self._encoders = data

    def _watchdog(self, now: float) -> None:
        """On every /clock the guard took: command the safe action while the estimate is
        stale."""
        self._clock_s = now
        if now - self._last_estimate_s <= self.cfg.stale_timeout_s:
            return
        if not math.isfinite(self._last_estimate_s):
            return  # nothing estimated yet: the pipeline is starting, the sim re-sends
        if not self._stale:
            self._stale = True
            self.get_logger().warning(
                f"estimate stale at t = {now:.3f} s (last {self._last_estimate_s:.3f} s, "
                f"timeout {self.cfg.stale_timeout_s} s): {self.cfg.safe_mode}")
        self._stale_periods += 1
        self._publish_safe(conv.s_to_stamp(now), now)

    def _restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over (the
        watchdog takes the new clock right after)."""
        self.get_logger().info("sim time went back (simulation reset): controller reset")
        self.ctrl.reset()
        self._last_estimate_s = -math.inf
        self._stale = False
        self._after_reset = True

    def _safe_torque(self, t_s: float) -> np.ndarray:
        mode = self.cfg.safe_mode
        if mode != "stance_hold":
            return safe_torque(mode, self._last_good[1][ACTUATED], self.cfg.safe_damping_nms,
                               self.ctrl.robot.torque_limits)
        enc = None
        if self._encoders is not None:
            try:
                a = conv.encoders_from_cdr(self._encoders)
                if self._clock_s is None or self._clock_s - a.t_s <= self.cfg.stale_timeout_s:
                    enc = np.concatenate([a.position, a.velocity])
            except MessageError as exc:
                self.rejections.reject(topics.JOINT_STATES, exc)
        return self.hold.torque(t_s, enc)

    def _publish_safe(self, stamp, t_s: float) -> None:
        """The safe action at time t_s, stamped ``stamp``."""
        self._effort_pub.publish(self._cmd_out.cdr(stamp, effort=self._safe_torque(t_s)))
        if self.cfg.safe_mode == "stance_hold" and self._ref_pub.get_subscription_count():
            ref = self.ctrl.reference.at(t_s)  # the plan the hold servoes
            self._ref_pub.publish(self._ref_out.fill(stamp, position=ref.q, velocity=ref.qd))

    def _publish_diagnostics(self) -> None:
        values = {"controller": self.cfg.controller, "stale": self._stale,
                  "safe_mode": self.cfg.safe_mode, "stale_periods": self._stale_periods,
                  "stale_estimates_ignored": self._stale_estimates,
                  "outside_friction_cone": self._infeasible,
                  "control_failures": self._control_failures,
                  "compensated_delay_periods": self.ctrl.delay_periods,
                  "rejected_messages": self.rejections.total, **self.rejections.as_counters(),
                  **self._mujoco.counters(), **self.published.as_counters()}
        stamp = self._last_estimate_s if math.isfinite(self._last_estimate_s) else 0.0
        level = conv.DIAG_WARN if self._stale else conv.DIAG_OK
        message = f"estimate stale: {self.cfg.safe_mode}" if self._stale else ""
        if self.sources.check():
            level, message = conv.DIAG_ERROR, self.sources.last
        values.update(self.sources.as_counters())
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_controller", values,
                                                    level=level, message=message))


def main(args=None):
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
