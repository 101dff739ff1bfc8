"""estimator_node: the UKF on ROS 2 (DESIGN.md sections 4-6, issue 5).

/joint_states drives the filter: each message predicts over the period that ended at its stamp
with the effort it carries (the torque applied during that period), updates with the encoders,
then with the IMU and base pose samples of the same stamp, and publishes /estimator/state and
/estimator/odom with that stamp. The IMU and base pose subscriptions are created first, so in
one process their samples (published before /joint_states) are always taken at the same step:
a lock-step run is reproducible. A sample arriving after its step is used at the next one.
A repeated /joint_states stamp (the simulator re-sends while the pipeline starts) re-publishes
the last estimate instead of filtering twice.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from tripod_controller.scenario import ScenarioConfig
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.odometry import base_odometry
from tripod_estimator.passthrough import RawStateAssembler
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.ros_runtime import (
    Rejections, declare_config, guard_sim_clock, node_options, run)
from tripod_msgs_py.stamps import check_stamp_order, is_restart

SECTIONS = {"": EstimatorConfig, "scenario": ScenarioConfig}
STAMP_EPS_S = 1e-7
STAMP_MAX_FUTURE_S = 0.5  # sim s a stamp may lead the clock / the last step (250 periods)


class EstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("estimator_node", **node_options(), **kwargs)
        c = declare_config(self, SECTIONS)
        self.cfg = c[""]
        robot = RobotModel.load(mass_scale=c["scenario"].nominal_mass_scale)
        q0 = robot.stance_q()
        self.ukf = Estimator(robot, self.cfg) if self.cfg.enabled else None
        self.raw = RawStateAssembler(q0)
        self.rejections = Rejections(self)
        guard_sim_clock(self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S)
        self._pending = {"imu": [], "base_pose": []}
        self._t_s = None          # stamp of the last processed /joint_states
        self._last_msgs = None
        self._recoveries_said = 0

        # IMU and base pose first: see the module docstring.
        self.create_subscription(Imu, topics.IMU, self._on_imu, qos.SENSOR_QOS)
        self.create_subscription(PoseWithCovarianceStamped, topics.BASE_POSE, self._on_pose,
                                 qos.SENSOR_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joints,
                                 qos.SENSOR_QOS)
        self._state_pub = self.create_publisher(JointState, topics.ESTIMATOR_STATE, qos.STATE_QOS)
        self._odom_pub = self.create_publisher(Odometry, topics.ESTIMATOR_ODOM, qos.STATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info("UKF on x = [q; qd] (36 states)" if self.ukf else
                               "UKF disabled: passing raw measurements through")

    # --- inputs -----------------------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        try:
            s = conv.imu_from_msg(msg)
        except MessageError as exc:
            return self.rejections.reject(topics.IMU, exc)
        z = np.concatenate([s.quat_wxyz, s.angular_velocity, s.linear_acceleration])
        self._take("imu", s.t_s, z, topics.IMU)

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        try:
            s = conv.pose_from_msg(msg)
        except MessageError as exc:
            return self.rejections.reject(topics.BASE_POSE, exc)
        self._take("base_pose", s.t_s, np.concatenate([s.position, s.quat_wxyz]), topics.BASE_POSE)

    def _stamp_ok(self, topic: str, t_s: float) -> bool:
        """Not older than the filter, not far ahead of it or of the sim clock."""
        clock = self.get_clock()
        try:
            check_stamp_order(
                t_s, last_s=None if self._t_s is None else self._t_s - STAMP_EPS_S,
                now_s=clock.now().nanoseconds * 1e-9 if clock.ros_time_is_active else None,
                max_future_s=STAMP_MAX_FUTURE_S)
        except MessageError as exc:
            self.rejections.reject(topic, exc)
            return False
        return True

    def _take(self, sensor: str, t_s: float, z, topic: str) -> None:
        if is_restart(t_s, self._t_s):  # the sim publishes these before /joint_states
            self._restart()
        if not self._stamp_ok(topic, t_s):
            return
        pending = self._pending[sensor]
        pending.append((t_s, z))
        del pending[:-4]  # bounded: a flood keeps only the newest samples

    def _on_joints(self, msg: JointState) -> None:
        try:
            enc = conv.encoders_from_msg(msg)
        except MessageError as exc:
            return self.rejections.reject(topics.JOINT_STATES, exc)
        t = enc.t_s
        if is_restart(t, self._t_s):
            self._restart()
        if not self._stamp_ok(topics.JOINT_STATES, t):
            return
        if self._t_s is not None and abs(t - self._t_s) < STAMP_EPS_S:
            if self._last_msgs is not None:  # re-sent: answer again, filter once
                self._publish(*self._last_msgs)
            return
        self._filter(t, enc)

    def _restart(self) -> None:
        """The simulation went back to t = 0: start over from the stance."""
        self.get_logger().info("simulation restarted at t = 0: estimator re-initialized")
        q0 = self.raw.q0
        if self.ukf is not None:
            self.ukf.initialize(q0, np.zeros_like(q0))
        self.raw = RawStateAssembler(q0)
        self._pending = {k: [] for k in self._pending}
        self._t_s = None
        self._last_msgs = None

    # --- filtering --------------------------------------------------------------------
    def _filter(self, t: float, enc) -> None:
        z_enc = np.concatenate([enc.position, enc.velocity])
        samples = {k: [z for ts, z in v if ts <= t + STAMP_EPS_S] for k, v in self._pending.items()}
        for k in self._pending:
            self._pending[k] = [(ts, z) for ts, z in self._pending[k] if ts > t + STAMP_EPS_S]
        if self.ukf is None:
            self.raw.update_encoders(z_enc)
            for z in samples["imu"][-1:]:
                self.raw.update_imu(z)
            for z in samples["base_pose"][-1:]:
                self.raw.update_base_pose(z)
            q, qd, P = self.raw.q, self.raw.qd, None
        else:
            if self._t_s is not None:
                periods = max(1, round((t - self._t_s) / self.cfg.control_period_s))
                for _ in range(periods):  # missed messages: hold the last torque
                    self.ukf.predict(enc.effort)
            self.ukf.update_encoders(z_enc)
            for z in samples["imu"]:
                self.ukf.update_imu(z)
            for z in samples["base_pose"]:
                self.ukf.update_base_pose(z)
            q, qd, P = self.ukf.q, self.ukf.qd, self.ukf.P
            self._say_recoveries()
        self._t_s = t
        try:
            msgs = (conv.coordinates_to_msg(t, q, qd), base_odometry(t, q, qd, P))
        except MessageError as exc:  # never publish NaN: keep the last good estimate
            self.get_logger().error(f"estimate not published: {exc}", throttle_duration_sec=2.0)
            return
        self._last_msgs = msgs
        self._publish(*msgs)

    def _publish(self, state: JointState, odom: Odometry) -> None:
        self._state_pub.publish(state)
        self._odom_pub.publish(odom)

    def _say_recoveries(self) -> None:
        s = self.ukf.status
        if s.covariance_resets > self._recoveries_said:
            self._recoveries_said = s.covariance_resets
            self.get_logger().warning(f"UKF recovered by resetting its covariance "
                                      f"({s.covariance_resets} so far): {s.last_event}",
                                      throttle_duration_sec=2.0)

    def _publish_diagnostics(self) -> None:
        values = {"enabled": self.ukf is not None, **self.rejections.as_counters(),
                  "rejected_messages": self.rejections.total}
        if self.ukf is not None:
            s = self.ukf.status
            values.update(predictions=s.predictions, covariance_resets=s.covariance_resets,
                          gate_recoveries=s.gate_recoveries, process_failures=s.process_failures,
                          filter_recoveries=s.covariance_resets + s.gate_recoveries,
                          non_finite_measurements=s.non_finite_measurements,
                          cholesky_jitter=s.cholesky_jitter, cholesky_clipped=s.cholesky_clipped,
                          sigma_point_failures=s.sigma_point_failures,
                          **{f"gated_{k}": v for k, v in s.gated.items()},
                          **{f"updates_{k}": v for k, v in s.updates.items()})
        stamp = self._t_s if self._t_s is not None else 0.0
        self._diag_pub.publish(conv.counters_to_msg(stamp, "tripod_estimator", values))

    def destroy_node(self):
        if self.ukf is not None:
            self.ukf.close()
        return super().destroy_node()


def main(args=None):
    raise SystemExit(run(EstimatorNode, args))


if __name__ == "__main__":
    main()
