"""sim_node: the MuJoCo plant on ROS 2 (DESIGN.md sections 5 and 6, issue 5).

Publishes /clock, /sim/run (at start and at every ~/reset: the only way the other nodes take
time going back), the noisy sensors, and, while somebody subscribes, the ground truth, the
disturbance and the robot's markers; applies /controller/effort_commands with a zero-order
hold. What a command, a tick, a pause do is `runner.SimRunner`'s (lock-step and free run, the
recorder's start hold), over the pure `simulation.Simulation`; this shell converts, publishes
and logs. It refuses to start where another simulator already publishes the clock, and
reports a second clock or command publisher on /diagnostics (issue 18).
"""
from __future__ import annotations

import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from tripod_common.errors import MessageError
from tripod_common.params import build_sections
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.markers import MarkersConfig, truth_markers
from tripod_runtime import counters as rt_counters
from tripod_runtime import graph as rt_graph
from tripod_runtime import parameters, process, spinning
from tripod_runtime.notices import NoticeLog
from tripod_runtime.sources import GraphConfig
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_sim.drives import DrivesConfig
from tripod_sim.runner import SAYINGS, Notice, SimRunner
from tripod_sim.sim_messages import SimMessages
from tripod_sim.simulation import SimConfig, Simulation

SECTIONS = {"": SimConfig, "sensors": SensorSpec, "scenario": ScenarioConfig,
            "markers": MarkersConfig, "graph": GraphConfig, "drives": DrivesConfig}
PUBLISHED = {"clock": topics.CLOCK, "run": topics.SIM_RUN, **topics.SENSOR_TOPICS,
             "truth": topics.GROUND_TRUTH_STATE, "dist": topics.DISTURBANCE,
             "diag": topics.DIAGNOSTICS}


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("sim_node", **parameters.node_options(**kwargs))
        c = parameters.declare_config(self, SECTIONS)
        rt_graph.refuse_second_simulator(self, c["graph"].discovery_wait_s)  # before any endpoint
        self.sensors = c["sensors"]
        self.sim = Simulation(c[""], self.sensors, c["scenario"], c["drives"])
        self.rejections, self._mujoco = rt_counters.Rejections(self), rt_counters.MujocoReport(self)
        self._log = NoticeLog(self, SAYINGS)
        sq = c["scenario"].square_corners_xy(self.sim.robot.stance_q()[:2])
        self._markers = truth_markers(self.sim.robot, c["markers"], square_xy=sq)  # rate 0: None
        self._out = SimMessages(c["sensors"], self._markers)
        self.runner = SimRunner(  # the start hold's view of the graph: the truth's subscribers
            self.sim, self._out, send=self._send, clock=time.monotonic,
            subscribers=lambda: rt_graph.subscriber_nodes(self, self._pub["truth"]))
        self._pub = {k: parameters.contract_publisher(self, t) for k, t in PUBLISHED.items()}
        if self._markers is not None:
            self._pub["markers"] = parameters.contract_publisher(self, topics.ROBOT_MARKERS)
        # raw: a command is judged by its stamp before it is decoded (SimRunner.command)
        self.create_subscription(JointState, topics.node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                                 self._on_command, qos.COMMAND_QOS, raw=True)
        self.sources = rt_graph.SourceCheck(self, (topics.CLOCK, topics.CONTROLLER_EFFORT_COMMANDS))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.published = rt_counters.PublishCounts(self)  # every publisher is made by now
        # Ticks come from the timer and from every command: the EventsExecutor runs a timer
        # only after the messages queued before it (issue 11: a flood must not stop the run).
        self._tick_timer = spinning.steady_timer(self, self.runner.pacer.period_s, self._pace)
        live, live_what = self.runner.live_parameters  # taken at the next tick
        self.live = parameters.accept_live_changes(
            self, lambda values: build_sections(self.get_name(), SECTIONS, values)[""], live,
            live_what=live_what)
        spinning.steady_timer(self, c[""].diagnostics_period_s, self._publish_diagnostics)
        self.get_logger().info(self.runner.summary)
        self._announce_run()
        self.runner.start()

    @property
    def exit_code(self) -> int:  # 1 after the plant diverged (tripod_runtime.process.run)
        return self.runner.exit_code

    def _send(self, t: float, stamp, out) -> None:
        """The samples, and the analysis topics for whoever subscribes now (a re-send serves
        one that joined since)."""
        pub = self._pub
        for key, msg in out:
            pub[key].publish(msg)
        for key, msg in self._out.analysis(t, stamp, self.sim.plant, self.sim.disturbance_now,
                                           wanted=lambda k: pub[k].get_subscription_count()):
            pub[key].publish(msg)

    def _on_command(self, data: bytes) -> None:
        try:
            self.runner.command(data)
        except MessageError as exc:
            self.rejections.reject(topics.CONTROLLER_EFFORT_COMMANDS, exc)
        finally:  # a due tick after the command: one early in a period still answers it
            self._pace()

    def _pace(self) -> None:
        """A protocol tick if one is due, a live change of the pace first (`SimRunner.pace`)."""
        tick_s = self.runner.pace(self.live.take)
        if tick_s is not None:
            self._tick_timer.timer_period_ns = round(tick_s * 1e9)
        self._say()

    def _say(self) -> None:
        if Notice.DIVERGED in self._log.say(self.runner.take_notices()):
            self._publish_diagnostics()  # at once: the run stops here

    def _announce_run(self) -> None:
        """A new run on /sim/run, before its first clock (tripod_runtime.clock.guard_sim_clock)."""
        self._pub["run"].publish(conv.run_start_to_msg(time.time_ns(), start=self.sim.t_s))

    def _on_reset(self, request, response):
        self.runner.reset()
        self._announce_run()
        self.runner.start()
        self._say()
        response.success, response.message = True, "simulation reset to the stance at t = 0"
        return response

    def _on_pause(self, request, response):
        response.success, response.message = True, self.runner.pause(request.data)
        return response

    def _publish_diagnostics(self) -> None:
        second = self.sources.second_source()  # (first: the counters below are its counts)
        values, level, message = self.runner.status({
            **self.rejections.as_counters(), **self.live.as_counters(), **self._mujoco.counters(),
            **self.published.as_counters(), **self.sources.as_counters()},
            rejected=self.rejections.total, second_source=second)
        self._pub["diag"].publish(conv.counters_to_msg(self.sim.t_s, "tripod_sim", values,
                                                       level=level, message=message))


def main(args=None):
    raise SystemExit(process.run(SimNode, args))


if __name__ == "__main__":
    main()
