"""controller_node: DHSMC, ISMC or ID on the estimate (DESIGN.md sections 3, 5, 6; issue 5).

Each /estimator/state message is answered by one /controller/effort_commands message with the
same stamp, plus /controller/reference and /controller/sliding_surface. A watchdog on /clock:
when the newest estimate is older than ``stale_timeout_s`` of simulation time, the node
commands the safe behaviour (joint damping or zero torque) stamped with the clock, says so
once, and resumes with the law when estimates return.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from tripod_controller.controller import Controller
from tripod_controller.laws import CONTROLLERS, make_law
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.safe_hold import SAFE_MODES, safe_torque
from tripod_controller.scenario import ScenarioConfig
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.params import (
    ROS_BUILTIN_PARAMETERS, ParameterError, build_sections, finite_positive)
from tripod_msgs_py.ros_runtime import (
    Rejections, guard_sim_clock, node_options, on_time_reset, run)
from tripod_msgs_py.stamps import RESET_MAX_LEAD_S, check_stamp_order

STAMP_MAX_FUTURE_S = 0.5  # sim s an estimate or /clock may lead the newest clock or estimate


@dataclass(frozen=True)
class ControllerNodeConfig:
    """controller_node parameters besides the law's gains (which depend on ``controller``)."""

    controller: str = "dhsmc"           # dhsmc | ismc | id
    stale_timeout_s: float = 0.01       # sim time without a fresh estimate: 5 periods at 500 Hz
    safe_mode: str = "damping"          # damping (τ = -D q̇) | zero_torque
    safe_damping_nms: float = 1.0       # D of the damping hold (N m s/rad)

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f"safe_mode must be one of {SAFE_MODES}, got {self.safe_mode!r}")
        for name in ("stale_timeout_s", "safe_damping_nms"):
            finite_positive(name, getattr(self, name))


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller_node", **node_options(), **kwargs)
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
        self.ctrl = Controller(law, robot, ReferenceTrajectory(robot, scenario))
        self.rejections = Rejections(self)
        guard_sim_clock(self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S)
        on_time_reset(self, self._restart)
        self._clock_s: float | None = None  # newest accepted /clock (sim s)
        self._after_reset = False  # no estimate taken since the sim clock jumped back
        self._last_estimate_s = -math.inf
        self._last_qd = np.zeros(robot.mj.nv)
        self._stale = False
        self._stale_periods = 0
        self._stale_estimates = 0
        self._infeasible = 0

        self.create_subscription(JointState, topics.ESTIMATOR_STATE, self._on_estimate,
                                 qos.STATE_QOS)
        self.create_subscription(Clock, topics.CLOCK, self._on_clock, qos.CLOCK_QOS)
        self._effort_pub = self.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                                 qos.COMMAND_QOS)
        self._ref_pub = self.create_publisher(JointState, topics.CONTROLLER_REFERENCE,
                                              qos.STATE_QOS)
        self._s_pub = self.create_publisher(JointState, topics.CONTROLLER_SLIDING_SURFACE,
                                            qos.STATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f"{self.cfg.controller} on {topics.ESTIMATOR_STATE}, "
                               f"scenario of {scenario.duration_s:g} s")

    def _on_estimate(self, msg: JointState) -> None:
        try:
            est = conv.coordinates_from_msg(msg)
        except MessageError as exc:
            return self.rejections.reject(topics.ESTIMATOR_STATE, exc)
        try:
            last = self._last_estimate_s
            check_stamp_order(est.t_s, last_s=last - 1e-9 if math.isfinite(last) else None,
                              now_s=self._clock_s,
                              max_future_s=RESET_MAX_LEAD_S if self._after_reset
                              else STAMP_MAX_FUTURE_S)
        except MessageError as exc:
            return self.rejections.reject(topics.ESTIMATOR_STATE, exc)
        if self._clock_s is not None and self._clock_s - est.t_s > self.cfg.stale_timeout_s:
            self._stale_estimates += 1  # a late (catching-up) estimate: neither used nor resumed on
            return
        self._last_estimate_s = est.t_s
        self._after_reset = False
        self._last_qd = est.velocity
        if self._stale:
            self._stale = False
            self.get_logger().info(f"fresh estimate at t = {est.t_s:.3f} s: control resumed")
        out = self.ctrl.compute(est.t_s, est.position, est.velocity)
        if not out.in_friction_cone:
            self._infeasible += 1
        try:
            cmd = conv.effort_command_to_msg(msg.header.stamp, out.tau)
            ref = conv.coordinates_to_msg(msg.header.stamp, out.ref.q, out.ref.qd)
            s = conv.coordinates_to_msg(msg.header.stamp, out.s)
        except MessageError as exc:  # nothing NaN goes out: hold safely instead
            self.get_logger().error(f"control output rejected ({exc}); safe hold",
                                    throttle_duration_sec=2.0)
            return self._publish_safe(msg.header.stamp)
        self._effort_pub.publish(cmd)
        self._ref_pub.publish(ref)
        self._s_pub.publish(s)

    def _on_clock(self, msg: Clock) -> None:
        try:
            now = conv.clock_from_msg(msg)
            check_stamp_order(now, last_s=self._clock_s, now_s=None,
                              max_future_s=STAMP_MAX_FUTURE_S)
        except MessageError as exc:
            return self.rejections.reject(topics.CLOCK, exc)
        self._clock_s = now
        if now - self._last_estimate_s <= self.cfg.stale_timeout_s:
            return
        if not math.isfinite(self._last_estimate_s):
            return  # nothing estimated yet: the pipeline is starting, the sim re-sends
        if not self._stale:
            self._stale = True
            self.get_logger().warning(
                f"estimate stale at t = {now:.3f} s (last {self._last_estimate_s:.3f} s, "
                f"timeout {self.cfg.stale_timeout_s} s): {self.cfg.safe_mode} hold")
        self._stale_periods += 1
        self._publish_safe(msg.clock)

    def _restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over."""
        self.get_logger().info("sim time went back (simulation reset): controller reset")
        self.ctrl.reset()
        self._last_estimate_s = -math.inf
        self._clock_s = self.get_clock().now().nanoseconds * 1e-9  # the clock after the jump
        self._stale = False
        self._after_reset = True

    def _publish_safe(self, stamp) -> None:
        tau = safe_torque(self.cfg.safe_mode, self._last_qd[ACTUATED], self.cfg.safe_damping_nms,
                          self.ctrl.robot.torque_limits)
        self._effort_pub.publish(conv.effort_command_to_msg(stamp, tau))

    def _publish_diagnostics(self) -> None:
        values = {"controller": self.cfg.controller, "stale": self._stale,
                  "stale_periods": self._stale_periods,
                  "stale_estimates_ignored": self._stale_estimates, "outside_friction_cone": self._infeasible,
                  "rejected_messages": self.rejections.total, **self.rejections.as_counters()}
        stamp = self._last_estimate_s if math.isfinite(self._last_estimate_s) else 0.0
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_controller", values))


def main(args=None):
    raise SystemExit(run(ControllerNode, args))


if __name__ == "__main__":
    main()
