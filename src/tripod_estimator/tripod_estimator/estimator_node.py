"""estimator_node: the UKF on ROS 2 (DESIGN.md sections 4-6, issue 5).

A thin shell around tripod_estimator.stream.SensorStream, which orders and screens the samples
for the filter (its module docstring: /joint_states drives it, copies and late samples are
dropped and counted, the controller's command predicts the coming period ahead,
``predict_ahead``, issue 10); what goes out, and the answer to a re-sent sample, is
`EstimateMessages`' (estimate_messages.py). The IMU and base pose subscriptions are created
first (the sensor registry's order, SENSORS), so in one process their samples (published
before /joint_states) are taken at the same step: a lock-step run is reproducible. Every
input arrives as CDR bytes and is judged by its stamp before it is decoded (issue 11). A
second publisher of the clock or of a measurement is reported on /diagnostics (issue 18),
with the stream's and the filter's counters (status.py).
"""
from __future__ import annotations

from functools import partial

from rclpy.node import Node
from sensor_msgs.msg import JointState

from tripod_common.errors import MessageError
from tripod_common.params import build_sections
from tripod_estimator.config import EstimatorConfig, live_noise
from tripod_estimator.estimate_messages import EstimateMessages
from tripod_estimator.status import EventCounts, node_status
from tripod_estimator.stream import STAMP_MAX_FUTURE_S, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_msgs_py.markers import MarkersConfig
from tripod_runtime import clock as rt_clock
from tripod_runtime import counters as rt_counters
from tripod_runtime import graph, spinning
from tripod_runtime import parameters as rt_parameters
from tripod_runtime import process as rt_process
from tripod_scenario import SENSORS, ScenarioConfig, SensorSpec

SECTIONS = {"": EstimatorConfig, "scenario": ScenarioConfig, "sensors": SensorSpec,
            "markers": MarkersConfig}
DIAGNOSTICS_PERIOD_S = 1.0  # wall seconds


class EstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("estimator_node", **rt_parameters.node_options(**kwargs))
        c = rt_parameters.declare_config(self, SECTIONS)
        self.cfg = c[""]
        self.stream, robot = SensorStream.for_node(self.cfg, c["scenario"], c["sensors"])
        self.ukf = self.stream.ukf
        self.rejections = rt_counters.Rejections(self)
        self._mujoco = rt_counters.MujocoReport(self)  # MuJoCo's warnings: counted, not printed
        self._clock_s: float | None = None  # the sim clock the guard last took (None: none)
        self.clock_guard = rt_clock.guard_sim_clock(
            self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S, on_clock=self._on_clock,
            on_reset=self._on_time_reset)
        self.add_post_set_parameters_callback(self._on_parameters)
        self._out = EstimateMessages(robot, c["markers"])
        self._events = EventCounts()  # the filter's recoveries, said when they grow
        node_topic = topics.node_topic  # relative names: under the node's namespace
        for sensor in SENSORS:  # the registry's order: see the module docstring
            topic = topics.SENSOR_TOPICS[sensor.name]
            take = self._on_joints if sensor.steps else partial(
                self._on_sample, topic, sensor.name, conv.SAMPLE_FROM_CDR[sensor.name])
            self.create_subscription(topics.topic_type(topic), node_topic(topic), take,
                                     qos.TOPIC_QOS[topic], raw=True)
        if self.ukf is not None and self.cfg.predict_ahead:  # the command: predict ahead
            self.create_subscription(JointState, node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                                     self._on_command, qos.COMMAND_QOS, raw=True)
        self.sources = graph.SourceCheck(self, (topics.CLOCK, *(
            topics.SENSOR_TOPICS[s.name] for s in SENSORS)))
        self._pub = {k: rt_parameters.contract_publisher(self, t) for k, t in (
            ("state", topics.ESTIMATOR_STATE), ("odom", topics.ESTIMATOR_ODOM),
            ("diag", topics.DIAGNOSTICS))}
        spinning.steady_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self._markers = self._out.markers  # a translucent robot at the estimate (issue 13)
        if self._markers is not None:
            self._pub["markers"] = rt_parameters.contract_publisher(self, topics.ROBOT_MARKERS)
        self.published = rt_counters.PublishCounts(self)  # every publisher is made by now
        live, live_what = live_noise(self.ukf is not None)  # taken at the next sample
        self.live = rt_parameters.accept_live_changes(
            self, lambda values: build_sections(self.get_name(), SECTIONS, values)[""], live,
            live_what=live_what)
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

    def _on_sample(self, topic: str, sensor: str, decode, data: bytes) -> None:
        """An IMU or base pose sample: kept for the step of its stamp."""
        now_s = self._clock_s  # the sim clock, kept by the guard (rclpy's: 6 µs a read)
        try:
            if self.stream.admits(sensor, cdr_stamp_s(data), now_s=now_s):
                t_s, z = decode(data)
                self.stream.take(sensor, t_s, z, now_s=now_s)
        except MessageError as exc:
            self.rejections.reject(topic, exc)

    def _on_joints(self, data: bytes) -> None:
        now_s = self._clock_s
        try:
            if not self.stream.admits("joints", cdr_stamp_s(data), now_s=now_s):
                return
            self._take_changes()
            t_s, z, effort = conv.encoder_measurement_from_cdr(data)
            est = self.stream.joints(t_s, z, effort, now_s=now_s)
        except MessageError as exc:
            return self.rejections.reject(topics.JOINT_STATES, exc)
        if est is None:  # re-sent: answer again, filter once
            return self._publish()
        if self.ukf is not None:
            for what, n, event in self._events.news(self.ukf):  # recoveries, said throttled
                self.get_logger().warning(f"UKF {what} ({n} so far): {event}",
                                          throttle_duration_sec=2.0)
        self._out.answer(cdr_leading_stamp_ns(data), est)  # the stamp echoed exactly
        self._publish()
        markers = self._out.markers_due(
            est, wanted=lambda: self._pub["markers"].get_subscription_count())
        if markers is not None:
            self._pub["markers"].publish(markers)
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

    def _publish(self) -> None:
        try:  # never publish NaN: keep the last good estimate; the state first (the loop's)
            state = self._out.state()
            if state is not None:
                self._pub["state"].publish(state)
                if self._pub["odom"].get_subscription_count():
                    self._pub["odom"].publish(self._out.odometry())
        except MessageError as exc:
            self.get_logger().error(f"estimate not published: {exc}", throttle_duration_sec=2.0)

    def _on_time_reset(self) -> None:
        self.stream.restart()
        self._out.forget()
        self.get_logger().info("sim time went back (simulation reset): estimator re-initialized")

    def _publish_diagnostics(self) -> None:
        second = self.sources.last if self.sources.check() else ""
        values, level, message, stamp = node_status(self.stream, self.ukf, {
            **self.rejections.as_counters(), "rejected_messages": self.rejections.total,
            **self.live.as_counters(), **self._mujoco.counters(),
            **self.published.as_counters(), **self.sources.as_counters()},
            second_source=second)
        self._pub["diag"].publish(conv.counters_to_msg(stamp, "tripod_estimator", values,
                                                       level=level, message=message))


def main(args=None):
    raise SystemExit(rt_process.run(EstimatorNode, args))


if __name__ == "__main__":
    main()
