"""estimator_node: the UKF on ROS 2 (DESIGN.md sections 4-6, issue 5).

A thin shell around tripod_estimator.stream.SensorStream, which orders and screens the samples
for the filter (its module docstring), fed by `inputs.EstimatorInputs` with the CDR bytes of
each subscription, created in the sensor registry's order (inputs.py: why); what goes out,
and the answer to a re-sent sample, is `EstimateMessages`' (estimate_messages.py). A second
publisher of the clock or of a measurement is reported on /diagnostics (issue 18), with the
stream's and the filter's counters (status.py).
"""
from __future__ import annotations

from functools import partial

from rclpy.node import Node
from sensor_msgs.msg import JointState

from tripod_common.errors import MessageError
from tripod_common.params import build_sections
from tripod_estimator.config import EstimatorConfig, live_noise
from tripod_estimator.estimate_messages import EstimateMessages
from tripod_estimator.inputs import SENSOR_INPUTS, SOURCES, EstimatorInputs, SensorInput
from tripod_estimator.status import node_status
from tripod_estimator.stream import STAMP_MAX_FUTURE_S, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.markers import MarkersConfig
from tripod_runtime import clock as rt_clock
from tripod_runtime import counters as rt_counters
from tripod_runtime import graph, spinning
from tripod_runtime import parameters as rt_parameters
from tripod_runtime import process as rt_process
from tripod_scenario import ScenarioConfig, SensorSpec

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
        self.inputs = EstimatorInputs(self.stream, predict_ahead=self.cfg.predict_ahead)
        self.clock_guard = rt_clock.guard_sim_clock(
            self, self.rejections, max_jump_s=STAMP_MAX_FUTURE_S, on_clock=self.inputs.clock,
            on_reset=self._on_time_reset)
        self.add_post_set_parameters_callback(self.inputs.parameters_set)
        self._out = EstimateMessages(robot, c["markers"])
        node_topic = topics.node_topic  # relative names: under the node's namespace
        for s in SENSOR_INPUTS:  # the registry's order (inputs.py: why)
            take = self._on_joints if s.steps else partial(self._on_sample, s)
            self.create_subscription(topics.topic_type(s.topic), node_topic(s.topic), take,
                                     qos.TOPIC_QOS[s.topic], raw=True)
        if self.ukf is not None and self.cfg.predict_ahead:  # the command: predict ahead
            self.create_subscription(JointState, node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                                     self._on_command, qos.COMMAND_QOS, raw=True)
        self.sources = graph.SourceCheck(self, SOURCES)
        self._pub = {k: rt_parameters.contract_publisher(self, t) for k, t in (
            ("state", topics.ESTIMATOR_STATE), ("odom", topics.ESTIMATOR_ODOM),
            ("diag", topics.DIAGNOSTICS))}
        spinning.steady_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        if self._out.markers is not None:  # a translucent robot at the estimate (issue 13)
            self._pub["markers"] = rt_parameters.contract_publisher(self, topics.ROBOT_MARKERS)
        self.published = rt_counters.PublishCounts(self)  # every publisher is made by now
        live, live_what = live_noise(self.ukf is not None)  # taken at the next sample
        self.live = rt_parameters.accept_live_changes(
            self, lambda values: build_sections(self.get_name(), SECTIONS, values)[""], live,
            live_what=live_what)
        self.get_logger().info(self.ukf.summary if self.ukf else
                               "UKF disabled: passing raw measurements through")

    def _take_changes(self) -> None:
        """A parameter change accepted since the last sample: the filter's new Q and R."""
        cfg = self.live.take()
        if cfg is not None:
            self.cfg = cfg
            self.ukf.retune_noise(cfg)

    def _on_sample(self, sensor: SensorInput, data: bytes) -> None:
        """An IMU or base pose sample: kept for the step of its stamp."""
        try:
            self.inputs.sample(sensor.sensor, data)
        except MessageError as exc:
            self.rejections.reject(sensor.topic, exc)

    def _on_joints(self, data: bytes) -> None:
        try:
            step = self.inputs.joints(data, before=self._take_changes)
        except MessageError as exc:
            return self.rejections.reject(topics.JOINT_STATES, exc)
        if step is None:  # not taken (counted by the stream)
            return
        if step.estimate is None:  # re-sent: answer again, filter once
            return self._publish()
        for text in step.warnings:  # the filter's recoveries
            self.get_logger().warning(text, throttle_duration_sec=2.0)
        self._out.answer(step.stamp_ns, step.estimate)  # the stamp echoed exactly
        self._publish()
        markers = self._out.markers_due(
            step.estimate, wanted=lambda: self._pub["markers"].get_subscription_count())
        if markers is not None:
            self._pub["markers"].publish(markers)
        self.inputs.answered()  # (the held torque's prediction, after the answer)

    def _on_command(self, data: bytes) -> None:
        """The controller's answer to the last estimate: the coming period predicted now."""
        try:
            self.inputs.command(data, before=self._take_changes)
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
