"""estimator_node: the UKF on ROS 2 (DESIGN.md sections 4-6, issue 5).

A thin shell around tripod_estimator.stream.SensorStream, which orders the samples for the
filter: /joint_states drives it, and /estimator/state (and /estimator/odom, while somebody
subscribes) go out with its stamp. The controller's command answering an estimate is followed
too: the coming period is predicted with it before its /joint_states arrives (``predict_ahead``,
issue 10), and, while periods come late, with the torque the plant holds when the command misses
its period (`SensorStream.predict_held`). The IMU and base pose subscriptions are created first,
so in one process their samples (published before /joint_states) are taken at the same step: a
lock-step run is reproducible. A repeated /joint_states stamp re-publishes the last estimate.
Every input arrives as CDR bytes and is judged by its stamp before it is decoded, so a flood of
stale or repeated messages costs a stamp read each, and the rest is read from the bytes without
rclpy's deserialization (issue 11). R comes from the sensor specification (``sensors.*`` of
config/noise.yaml, issue 19). A second publisher of the clock or of a measurement (a second run
in the namespace) is counted and reported on /diagnostics (issue 18). A late loop (issue 24)
costs answers time, never the filter its consistency: every /joint_states is filtered and
answered, however far behind the clock (`SensorStream`); late IMU and pose samples are dropped
and counted, not rejected; re-initializations are counted by cause
(``reinitializations_inconsistent``, ``_gap``, ``_implausible``, ``_requested``), apart from
gating (``gated_*``, ``gate_recoveries``).
"""
from __future__ import annotations

from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from tripod_description import RobotModel
from tripod_estimator.config import NOISE_PARAMETERS, EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.odometry import base_odometry
from tripod_estimator.stream import STAMP_MAX_FUTURE_S, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.markers import MarkersConfig, estimate_markers
from tripod_msgs_py.names import COORDINATES
from tripod_msgs_py.params import build_sections
from tripod_msgs_py.ros_runtime import (
    MujocoReport,
    PublishCounts,
    Rejections,
    SourceCheck,
    accept_live_changes,
    contract_publisher,
    declare_config,
    guard_sim_clock,
    node_options,
    run,
    steady_timer,
)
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
        self._said = {"covariance_resets": 0, "reinitializations": 0}
        self._duplicates = 0  # IMU / pose samples dropped as copies of a waiting one

        # IMU and base pose first: see the module docstring.
        node_topic = topics.node_topic  # relative names: under the node's namespace
        self.create_subscription(Imu, node_topic(topics.IMU), self._on_imu, qos.SENSOR_QOS,
                                 raw=True)
        self.create_subscription(PoseWithCovarianceStamped, node_topic(topics.BASE_POSE),
                                 self._on_pose, qos.SENSOR_QOS, raw=True)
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
        self.get_logger().info(
            f"UKF on the stance state ({self.ukf.nx} states, the feet as landmarks"
            f"{', their heights learned' if self.ukf.learns_foot_heights else ''})"
            if self.ukf else "UKF disabled: passing raw measurements through")

    def _now_s(self) -> float | None:
        """The node's sim time: the last /clock its TimeSource took (kept by the clock guard:
        reading rclpy's clock cost 6 µs a message), None without sim time."""
        return self._clock_s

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
            late = self.stream.late_samples.get(sensor)
            if self.stream.admits(sensor, t_s, now_s=now_s):
                return t_s
            if late == self.stream.late_samples.get(sensor):  # (not late: a copy)
                self._duplicates += 1
        except MessageError as exc:
            self.rejections.reject(topic, exc)
        return None

    def _on_imu(self, data: bytes) -> None:
        now_s = self._now_s()  # one clock reading per message
        if self._screen(topics.IMU, "imu", data, now_s) is None:
            return
        try:
            t_s, z = conv.imu_measurement_from_cdr(data)
            self.stream.take("imu", t_s, z, now_s=now_s)
        except MessageError as exc:
            return self.rejections.reject(topics.IMU, exc)

    def _on_pose(self, data: bytes) -> None:
        now_s = self._now_s()
        if self._screen(topics.BASE_POSE, "base_pose", data, now_s) is None:
            return
        try:
            t_s, z = conv.pose_measurement_from_cdr(data)
            self.stream.take("base_pose", t_s, z, now_s=now_s)
        except MessageError as exc:
            return self.rejections.reject(topics.BASE_POSE, exc)

    def _on_joints(self, data: bytes) -> None:
        now_s = self._now_s()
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
        s = self.ukf.status
        for key, what in (("covariance_resets", "reset its covariance"),
                          ("reinitializations", "re-initialized from the sensors")):
            n = getattr(s, key)
            if n > self._said[key]:
                self._said[key] = n
                self.get_logger().warning(f"UKF {what} ({n} so far): {s.last_event}",
                                          throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        st = self.stream
        values = {"enabled": self.ukf is not None, **self.rejections.as_counters(),
                  "rejected_messages": self.rejections.total,
                  "duplicate_samples": self._duplicates, "gap_restarts": st.gap_restarts,
                  "lagging_samples": st.lagging_samples, "missing_periods": st.missing_periods,
                  **{f"late_{k}": v for k, v in st.late_samples.items()},
                  **self.live.as_counters(), **self._mujoco.counters(),
                  **self.published.as_counters()}
        level, message = conv.DIAG_OK, ""
        if self.ukf is not None:
            s = self.ukf.status
            values.update(predictions=s.predictions, covariance_resets=s.covariance_resets,
                          gate_recoveries=s.gate_recoveries, process_failures=s.process_failures,
                          reinitializations=s.reinitializations, started_mid_run=s.started_mid_run,
                          inconsistent=s.inconsistent,
                          **{f"reinitializations_{k}": v
                             for k, v in s.reinitializations_by_cause.items()},
                          implausible_states=s.implausible_states,
                          nis_mean=s.nis_mean if s.nis_mean == s.nis_mean else -1.0,
                          non_finite_measurements=s.non_finite_measurements,
                          cholesky_jitter=s.cholesky_jitter, cholesky_clipped=s.cholesky_clipped,
                          predictions_ahead=s.predictions_ahead,
                          predictions_ahead_missed=s.predictions_ahead_missed,
                          predictions_ahead_unused=s.predictions_ahead_unused,
                          late_periods=self.stream.late_periods,
                          **{f"gated_{k}": v for k, v in s.gated.items()},
                          **{f"updates_{k}": v for k, v in s.updates.items()})
            if s.inconsistent:
                level, message = conv.DIAG_WARN, f"estimate inconsistent: {s.last_event}"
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
