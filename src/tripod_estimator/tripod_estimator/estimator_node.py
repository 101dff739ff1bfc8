"""estimator_node: the UKF on ROS 2 (DESIGN.md sections 4-6, issue 5).

A thin shell around tripod_estimator.stream.SensorStream, which orders and screens the samples
for the filter (its module docstring: /joint_states drives it, copies and late samples are
dropped and counted, a late loop costs answers time, never the filter its consistency, and
the controller's command predicts the coming period ahead, ``predict_ahead``, issue 10).
/estimator/state (and /estimator/odom, while somebody subscribes) go out with the stamp of
the /joint_states they answer; a repeated stamp re-publishes the last estimate. The IMU and
base pose subscriptions are created first, so in one process their samples (published before
/joint_states) are taken at the same step: a lock-step run is reproducible. Every input
arrives as CDR bytes and is judged by its stamp before it is decoded (issue 11). R comes from
the sensor specification (issue 19); a second publisher of the clock or of a measurement is
reported on /diagnostics (issue 18), with the stream's and the filter's counters (status.py).
"""
from __future__ import annotations

from functools import partial

from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from tripod_common.errors import MessageError
from tripod_common.params import build_sections
from tripod_description import RobotModel
from tripod_estimator.config import NOISE_PARAMETERS, EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.odometry import base_odometry
from tripod_estimator.status import EventCounts, estimator_status
from tripod_estimator.stream import STAMP_MAX_FUTURE_S, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py.markers import MarkersConfig, estimate_markers
from tripod_msgs_py.names import COORDINATES
from tripod_runtime.clock import guard_sim_clock
from tripod_runtime.counters import MujocoReport, PublishCounts, Rejections
from tripod_runtime.graph import SourceCheck
from tripod_runtime.parameters import (
    accept_live_changes,
    contract_publisher,
    declare_config,
    node_options,
)
from tripod_runtime.process import run
from tripod_runtime.spinning import steady_timer
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_scenario.terrain import start_configuration

SECTIONS = {"": EstimatorConfig, "scenario": ScenarioConfig, "sensors": SensorSpec,
            "markers": MarkersConfig}
DIAGNOSTICS_PERIOD_S = 1.0  # wall seconds


class EstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("estimator_node", **node_options(**kwargs))
        c = declare_config(self, SECTIONS)
        self.cfg, scenario = c[""], c["scenario"]
        robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        q0 = start_configuration(robot, scenario)  # where it stands at start (issue 28)
        self.ukf = Estimator(robot, self.cfg, c["sensors"],
                             control_period_s=scenario.control_period_s, q0=q0) \
            if self.cfg.enabled else None
        self.stream = SensorStream(self.ukf, q0,
                                   control_period_s=scenario.control_period_s,
                                   max_lag_s=self.cfg.max_lag_s)
        self.rejections = Rejections(self)
        self._mujoco = MujocoReport(self)  # MuJoCo's warnings: counted, not printed
        self._clock_s: float | None = None  # the sim clock the guard last took (None: none)
        self.clock_guard = guard_sim_clock(self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S,
                                           on_clock=self._on_clock, on_reset=self._on_time_reset)
        self.add_post_set_parameters_callback(self._on_parameters)
        self._state_out = conv.JointStateOut(COORDINATES)
        self._last = None  # (t_s, stamp, estimate) of the last published estimate
        self._events = EventCounts()  # the filter's recoveries, said when they grow

        # IMU and base pose first: see the module docstring.
        node_topic = topics.node_topic  # relative names: under the node's namespace
        self.create_subscription(Imu, node_topic(topics.IMU), partial(
            self._on_sample, topics.IMU, "imu", conv.imu_measurement_from_cdr),
            qos.SENSOR_QOS, raw=True)
        self.create_subscription(PoseWithCovarianceStamped, node_topic(topics.BASE_POSE),
                                 partial(self._on_sample, topics.BASE_POSE, "base_pose",
                                         conv.pose_measurement_from_cdr),
                                 qos.SENSOR_QOS, raw=True)
        self.create_subscription(JointState, node_topic(topics.JOINT_STATES), self._on_joints,
                                 qos.SENSOR_QOS, raw=True)
        if self.ukf is not None and self.cfg.predict_ahead:  # the command: predict ahead
            self.create_subscription(JointState, node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                                     self._on_command, qos.COMMAND_QOS, raw=True)
        self.sources = SourceCheck(self, (topics.CLOCK, topics.IMU, topics.BASE_POSE,
                                          topics.JOINT_STATES))
        self._state_pub = contract_publisher(self, topics.ESTIMATOR_STATE)
        self._odom_pub = contract_publisher(self, topics.ESTIMATOR_ODOM)
        self._diag_pub = contract_publisher(self, topics.DIAGNOSTICS)
        steady_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        # a translucent robot at the estimate on /robot/markers (issue 13); rate 0: none
        self._markers = estimate_markers(robot, c["markers"])
        if self._markers is not None:
            self._markers_pub = contract_publisher(self, topics.ROBOT_MARKERS)
        self.published = PublishCounts(self)  # every publisher is made by now
        # live: Q and R, taken at the next sample (none with the filter disabled)
        self.live = accept_live_changes(
            self, lambda values: build_sections(self.get_name(), SECTIONS, values)[""],
            NOISE_PARAMETERS if self.ukf else (),
            live_what="live: the noise q_*, r_*" if self.ukf else
            "the UKF is disabled: nothing is live")
        self.get_logger().info(self.ukf.summary if self.ukf else
                               "UKF disabled: passing raw measurements through")

    def _on_clock(self, t_s: float) -> None:
        self._clock_s = t_s

    def _on_parameters(self, parameters) -> None:
        for p in parameters:
            if p.name == "use_sim_time" and not p.value:
                self._clock_s = None  # (the TimeSource stops taking /clock)

    def _take_changes(self) -> None:
        """A parameter change accepted since the last sample: the filter's new Q and R."""
        cfg = self.live.take()
        if cfg is not None:
            self.cfg = cfg
            self.ukf.retune_noise(cfg)

    # --- inputs: CDR bytes, judged by their stamp before they are decoded (issue 11) ----
    def _screen(self, topic: str, sensor: str, data: bytes, now_s: float | None
                ) -> float | None:
        """The sample's stamp if it is worth decoding; None (counted) otherwise."""
        try:
            t_s = cdr_stamp_s(data)
            return t_s if self.stream.admits(sensor, t_s, now_s=now_s) else None
        except MessageError as exc:
            return self.rejections.reject(topic, exc)

    def _on_sample(self, topic: str, sensor: str, decode, data: bytes) -> None:
        """An IMU or base pose sample: kept for the step of its stamp."""
        now_s = self._clock_s  # the sim clock, kept by the guard (rclpy's: 6 µs a read)
        if self._screen(topic, sensor, data, now_s) is None:
            return
        try:
            t_s, z = decode(data)
            self.stream.take(sensor, t_s, z, now_s=now_s)
        except MessageError as exc:
            return self.rejections.reject(topic, exc)

    def _on_joints(self, data: bytes) -> None:
        now_s = self._clock_s
        if self._screen(topics.JOINT_STATES, "joints", data, now_s) is None:
            return
        self._take_changes()
        try:
            t_s, z, effort = conv.encoder_measurement_from_cdr(data)
            est = self.stream.joints(t_s, z, effort, now_s=now_s)
        except MessageError as exc:
            return self.rejections.reject(topics.JOINT_STATES, exc)
        if est is None:  # re-sent: answer again, filter once
            if self._last is not None:
                self._publish(*self._last)
            return
        if self.ukf is not None:
            self._say_events()
        self._last = (conv.ns_to_stamp(cdr_leading_stamp_ns(data)), est)  # echoed exactly
        self._publish(*self._last)
        if self._markers is not None and self._markers.due(est.t_s) and \
                self._markers_pub.get_subscription_count():
            self._markers_pub.publish(self._markers.to_msg(est.t_s, est.q))
        if self.cfg.predict_ahead:  # while periods come late: the held torque's prediction
            self.stream.predict_held()

    def _on_command(self, data: bytes) -> None:
        """The controller's answer to the last estimate: the coming period predicted now,
        before its /joint_states (judged by its stamp first: any other costs a stamp read)."""
        try:
            t_s = cdr_stamp_s(data)
            if not self.stream.wants_command(t_s):
                return
            self._take_changes()  # (the period predicted ahead is the next one)
            _, tau = conv.effort_command_from_cdr(data)
            self.stream.command(t_s, tau)
        except MessageError as exc:
            self.rejections.reject(topics.CONTROLLER_EFFORT_COMMANDS, exc)

    def _publish(self, stamp, est) -> None:
        try:
            state = self._state_out.cdr(stamp, position=est.q, velocity=est.qd)
            odom = base_odometry(est.t_s, est.q, est.qd, est.pose_cov, est.twist_cov) \
                if self._odom_pub.get_subscription_count() else None
        except MessageError as exc:  # never publish NaN: keep the last good estimate
            self.get_logger().error(f"estimate not published: {exc}", throttle_duration_sec=2.0)
            return
        self._state_pub.publish(state)
        if odom is not None:
            self._odom_pub.publish(odom)

    def _on_time_reset(self) -> None:
        self.stream.restart()
        self._last = None
        self.get_logger().info("sim time went back (simulation reset): estimator re-initialized")

    def _say_events(self) -> None:
        """Warn (throttled) when the filter recovered or re-initialized since last said (the
        last event names the cause)."""
        for what, n, event in self._events.news(self.ukf):
            self.get_logger().warning(f"UKF {what} ({n} so far): {event}",
                                      throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        values, level, message = estimator_status(self.stream, self.ukf)
        values.update(**self.rejections.as_counters(), rejected_messages=self.rejections.total,
                      **self.live.as_counters(), **self._mujoco.counters(),
                      **self.published.as_counters())
        if self.sources.check():
            level, message = conv.DIAG_ERROR, self.sources.last
        values.update(self.sources.as_counters())
        stamp = self.stream.t_s if self.stream.t_s is not None else 0.0
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_estimator", values,
                                                    level=level, message=message))


def main(args=None):
    raise SystemExit(run(EstimatorNode, args))


if __name__ == "__main__":
    main()
