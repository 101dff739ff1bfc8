"""sim_node: the MuJoCo plant on ROS 2 (DESIGN.md sections 5 and 6, issue 5).

Publishes /clock, the run it simulates (/sim/run: at start and at every ~/reset, the only
way the other nodes take time going back), the noisy sensors, the ground truth and the
disturbance; applies
/controller/effort_commands with a zero-order hold (in a free run, once no fresh command has
come for ``drives.command_timeout_s``, the drives hold the stance instead: drives.py).
Lock-step: one control period is simulated only when the command answering the latest
measurement arrived (a measurement left unanswered is sent again; after the timeout the
period is stepped on the held command, with a warning).
Free run: a wall timer paced by real_time_factor; the period is stepped as soon as the command
answering the last measurement arrives and its measurements are sent at the tick (so only the
sending stands between the tick and the estimator; the physics is that of stepping at the
tick, the command being the period's zero-order hold either way); when the stack cannot keep
that pace (more late periods than ``overrun_late_share``) it warns once and says so on
/diagnostics. Until
the first command arrives the latest measurement is re-sent every 0.1 s, so discovery delays
cost time, not the run. It refuses to start where another simulator already publishes the
clock it would publish, and reports a second clock or command publisher on /diagnostics
(issue 18). The protocol itself is tripod_sim.simulation.Stepping (pure); this
shell converts and publishes. /ground_truth/state and /disturbance serve analysis only and
are built only while somebody subscribes.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.cdr import cdr_stamp_s
from tripod_msgs_py.errors import MessageError
from tripod_msgs_py.markers import MarkersConfig, truth_markers
from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES
from tripod_msgs_py.params import build_sections
from tripod_msgs_py.ros_runtime import (
    MujocoReport,
    PublishCounts,
    Rejections,
    SourceCheck,
    accept_live_changes,
    contract_publisher,
    declare_config,
    node_options,
    refuse_second_simulator,
    run,
    steady_timer,
)
from tripod_msgs_py.sources import GraphConfig
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_sim.drives import DrivesConfig
from tripod_sim.simulation import Action, SimConfig, Simulation, TickPacer

SECTIONS = {"": SimConfig, "sensors": SensorSpec, "scenario": ScenarioConfig,
            "markers": MarkersConfig, "graph": GraphConfig, "drives": DrivesConfig}
RTF_WINDOW_S = 2.0  # wall seconds over which the real-time factor is measured


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("sim_node", **node_options(**kwargs))
        c = declare_config(self, SECTIONS)
        refuse_second_simulator(self, c["graph"].discovery_wait_s)  # before any endpoint
        self.cfg, self.sensors = c[""], c["sensors"]
        self.sim = Simulation(self.cfg, self.sensors, c["scenario"], c["drives"])
        self._drives_holding = False  # the drives' hold as last said (`_say_drives`)
        self.rejections = Rejections(self)
        self._mujoco = MujocoReport(self)  # MuJoCo's warnings: counted, not printed
        self.exit_code = 0
        self._paused = False
        self._commands_received = 0
        self._prepared = False  # free run: the next period stepped, its samples not yet sent
        self._overrun_said = False
        # t = 0 is held for the recorder until then (SimConfig.start_wait_s); None: no hold
        self._start_deadline = time.monotonic() + self.cfg.start_wait_s \
            if self.cfg.start_wait_s > 0 else None
        self._rtf = (time.monotonic(), 0.0, float("nan"))  # wall, sim time, measured RTF
        self._joints_out = conv.JointStateOut(ACTUATED_JOINTS)
        self._truth_out = conv.JointStateOut(COORDINATES)
        self._dist_out = conv.JointStateOut(COORDINATES)
        i, b = self.sensors.imu, self.sensors.base_pose
        self._imu_out = conv.ImuOut(orientation_cov=np.eye(3) * i.orientation_std_rad ** 2,
                                    angular_velocity_cov=np.eye(3) * i.gyro_std_rad_s ** 2,
                                    linear_acceleration_cov=np.eye(3) * i.accel_std_m_s2 ** 2)
        self._pose_out = conv.PoseOut(np.diag([b.position_std_m ** 2] * 3
                                              + [b.orientation_std_rad ** 2] * 3))

        self._pub = {
            "clock": contract_publisher(self, topics.CLOCK),
            "run": contract_publisher(self, topics.SIM_RUN),
            "imu": contract_publisher(self, topics.IMU),
            "pose": contract_publisher(self, topics.BASE_POSE),
            "joints": contract_publisher(self, topics.JOINT_STATES),
            "truth": contract_publisher(self, topics.GROUND_TRUTH_STATE),
            "dist": contract_publisher(self, topics.DISTURBANCE),
            "diag": contract_publisher(self, topics.DIAGNOSTICS),
        }
        # /robot/markers (issue 13): rate 0 makes no publisher and no per-period work
        sq = c["scenario"].square_corners_xy(self.sim.robot.stance_q()[:2])
        self._markers = truth_markers(self.sim.robot, c["markers"], square_xy=sq)
        self._last_markers = None  # (t, MarkerArray) last published
        if self._markers is not None:
            self._pub["markers"] = contract_publisher(self, topics.ROBOT_MARKERS)
        # raw: a command is judged by its stamp before it is decoded (_on_command)
        self.create_subscription(JointState, topics.node_topic(topics.CONTROLLER_EFFORT_COMMANDS),
                                 self._on_command, qos.COMMAND_QOS, raw=True)
        self.sources = SourceCheck(self, (topics.CLOCK, topics.CONTROLLER_EFFORT_COMMANDS))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        period = self.sim.scenario.control_period_s
        # The protocol's clock: a tick every `pacer.period_s` of wall time. The timer gives
        # the ticks when all is quiet; every command also checks whether a tick is due,
        # because the EventsExecutor runs a timer only after the messages queued before it
        # (issue 11: a flood must not stop the free run or the lock-step re-sends).
        rtf = self.cfg.real_time_factor
        self.pacer = TickPacer(
            min(0.01, self.cfg.lock_step_resend_s / 4) if self.cfg.lock_step
            else (period / rtf if rtf > 0 else 0.0), start_s=time.monotonic())
        self.published = PublishCounts(self)  # every publisher is made by now
        self._tick_timer = steady_timer(self, self.pacer.period_s, self._pace)
        # live: a free run's pace, taken at the next tick (a lock-step run has none)
        self.live = accept_live_changes(
            self, lambda values: build_sections(self.get_name(), SECTIONS, values)[""],
            () if self.cfg.lock_step else ("real_time_factor",),
            live_what="a lock-step run is paced by its commands: nothing is live"
            if self.cfg.lock_step else "live: real_time_factor of a free run")
        steady_timer(self, self.cfg.diagnostics_period_s, self._publish_diagnostics)
        mode = ("lock-step" if self.cfg.lock_step else
                f"free run at {self.cfg.real_time_factor:g}x real time")
        self.get_logger().info(f"simulating at {1.0 / period:g} Hz, {mode}, seed {self.cfg.seed}")
        self._announce_run()
        self._publish_measurements()

    # --- stepping ---------------------------------------------------------------------
    def _advance(self, tau, *, send: bool = True) -> None:
        """One period under tau (None: the held command); ``send`` False: its measurements
        wait for `_release` (free run: stepped on the command, sent at the tick)."""
        if self._paused or self.sim.diverged or self.sim.finished:
            return
        if self.sim.step(tau):
            self.get_logger().error(
                f"plant diverged at t = {self.sim.diverged_at_s:.3f} s ({self.sim.diverged}); "
                "stopped stepping, nothing more is published")
            self.exit_code = 1
            self._publish_diagnostics()
            return
        if self.sim.drives.holding != self._drives_holding:
            self._say_drives()
        self._publish_measurements(send=send)

    def _say_drives(self) -> None:
        """The drives' hold began or ended: said once per episode (throttled)."""
        d = self.sim.drives
        self._drives_holding = d.holding
        if d.holding:
            self.get_logger().warning(
                f"no fresh command for {d.cfg.command_timeout_s:g} s at t = "
                f"{d.hold_started_s:.3f} s: the drives hold the stance "
                f"[{d.command_timeouts} command timeouts]", throttle_duration_sec=2.0)
        else:
            self.get_logger().info(
                f"fresh command at t = {self.sim.t_s - self.sim.scenario.control_period_s:.3f}"
                f" s: the drives' hold ended ({d.hold_s:.3f} s held in all)",
                throttle_duration_sec=2.0)

    def _publish_measurements(self, *, send: bool = True) -> None:
        """Sample the sensors due now and publish them (IMU and pose before /joint_states,
        which the estimator steps on; /clock after them: at the tick the estimator's work
        comes first, the other nodes' clock callbacks after), then the truth and the
        disturbance if anybody listens; ``send`` False: only sample them (`_release` sends)."""
        m = self.sim.sample()
        stamp = conv.s_to_stamp(m.t_s)
        out = []  # the messages as CDR bytes, which rclpy publishes as they are (issue 24)
        if m.imu is not None:
            z = m.imu
            out.append(("imu", self._imu_out.cdr(stamp, z[:4], z[4:7], z[7:10])))
        if m.base_pose is not None:
            out.append(("pose", self._pose_out.cdr(stamp, m.base_pose[:3], m.base_pose[3:])))
        if m.encoders is not None:
            out.append(("joints", self._joints_out.cdr(
                stamp, position=m.encoders[:12], velocity=m.encoders[12:],
                effort=self.sim.plant.applied_torque())))
        out.append(("clock", conv.clock_to_cdr(stamp)))
        self._last_out = (m.t_s, stamp, out)
        self._prepared = not send
        if send:
            self._release()

    def _release(self) -> None:
        """Send the last samples: the measurement the next command must answer."""
        self._prepared = False
        if not self._awaiting_recorder():  # (held: sent once the recorder is there)
            self._send()
        self.sim.stepping.sent(self._last_out[0], time.monotonic())

    def _send(self) -> None:
        """The last samples, and the analysis topics for whoever subscribes now (a re-send
        serves one that joined since)."""
        t, stamp, out = self._last_out
        for key, msg in out:
            self._pub[key].publish(msg)
        p = self.sim.plant
        if self._pub["truth"].get_subscription_count():
            self._pub["truth"].publish(self._truth_out.cdr(stamp, position=p.q, velocity=p.qd))
        if self._pub["dist"].get_subscription_count():
            self._pub["dist"].publish(self._dist_out.cdr(stamp,
                                                         effort=self.sim.disturbance_now()))
        if self._markers is not None and self._pub["markers"].get_subscription_count():
            if self._markers.due(t):  # due on the sim time, counted only when sent
                self._last_markers = (t, self._markers.to_msg(t, p.q))
            if self._last_markers is not None and self._last_markers[0] == t:
                self._pub["markers"].publish(self._last_markers[1])  # (again, on a re-send)

    # --- callbacks --------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        """A command's CDR bytes: the stamp first (a stale or early command costs that read),
        then the message read from the bytes and validated."""
        self._commands_received += 1
        try:
            self._take_command(data)
        finally:
            # a tick that is due comes after the command: one arriving in the last quarter of
            # a free-run period (which a tick may take early) is still the answer to this
            # period's measurement, not a late one (at 0.25x, with wake-up latencies of a few
            # ms per hop, every other period was counted late the other way round)
            self._pace()

    def _take_command(self, data: bytes) -> None:
        if self._paused or self._awaiting_recorder():  # (paused: answered again on resume)
            return
        stepping = self.sim.stepping
        try:
            stamp_s = cdr_stamp_s(data)
            if not stepping.admits(stamp_s, sim_t_s=self.sim.t_s):
                return
            stamp_s, tau = conv.effort_command_from_cdr(data)
            action = stepping.command(stamp_s, sim_t_s=self.sim.t_s, wall_s=time.monotonic())
        except MessageError as exc:
            return self.rejections.reject(topics.CONTROLLER_EFFORT_COMMANDS, exc)
        if action is Action.STEP:
            self._advance(tau)
        elif action is Action.PREPARE:  # free run: stepped now, its samples sent at the tick
            self._advance(tau, send=False)
        elif action is Action.HOLD:
            self.sim.command = tau.copy()

    def _awaiting_recorder(self) -> bool:
        """With ``start_wait_s``: True until /ground_truth/state has a matched subscriber, the
        recorder (``start_wait_nodes``), or the wait is over (said once). Until then t = 0 is
        held: nothing is sent (a message nobody records would be missing from the recording)
        and no command steps."""
        if self._start_deadline is None:
            return False
        if not self._start_subscriber():
            if time.monotonic() < self._start_deadline:
                return True
            names = ", ".join(self.cfg.start_wait_nodes)
            self.get_logger().warning(
                f"no subscriber of {topics.GROUND_TRUTH_STATE}"
                f"{' from each of ' + names if names else ''} matched within "
                f"{self.cfg.start_wait_s:g} s: starting without it")
        self._start_deadline = None
        return False

    def _start_subscriber(self) -> bool:
        """Whether the subscribers the start hold waits for are there
        (SimConfig.start_wait_nodes: one of each of those nodes, in this namespace; else
        any)."""
        truth = self._pub["truth"]
        if not truth.get_subscription_count():
            return False
        names = set(self.cfg.start_wait_nodes)
        return names <= {i.node_name for i in self.get_subscriptions_info_by_topic(
            truth.topic_name) if i.node_namespace == self.get_namespace()}

    def _pace(self) -> None:
        """A protocol tick if one is due (the timer's and every command's call, see
        __init__; the schedule is `TickPacer`'s)."""
        if not self.pacer.due(time.monotonic()):
            return
        cfg = self.live.take()  # a parameter change: from this tick on (a flood costs none)
        if cfg is not None:
            self._repace(cfg)
        self._on_tick()

    def _repace(self, cfg) -> None:
        """A free run's new real_time_factor (a live change): ticks at its period from now
        on; the overrun warning may come again, for the new pace."""
        self.cfg = cfg
        rtf, period = cfg.real_time_factor, self.sim.scenario.control_period_s
        tick_s = period / rtf if rtf > 0 else 0.0
        self.pacer = TickPacer(tick_s, start_s=time.monotonic() + tick_s)  # (this tick is now)
        self._tick_timer.timer_period_ns = round(tick_s * 1e9)
        self._overrun_said = False

    def _on_tick(self) -> None:
        # (a period stepped early is still sent at its tick, the last one of a run included)
        if self._paused or self.sim.diverged or (self.sim.finished and not self._prepared):
            return
        stepping = self.sim.stepping
        if self._awaiting_recorder():
            return
        action = stepping.tick(time.monotonic())
        if action is Action.RESEND:
            self._send()  # the same samples again: noise is drawn once
            stepping.resent(time.monotonic())
        elif action is Action.STEP_HELD:
            if self.cfg.lock_step:
                self.get_logger().warning(
                    f"no command answered t = {self.sim.t_s:.3f} s within "
                    f"{self.cfg.lock_step_timeout_s} s; holding the last command "
                    f"[{self.sim.counters.lock_step_timeouts} timeouts]",
                    throttle_duration_sec=2.0)
            elif not self._overrun_said and stepping.overrun(self.cfg.overrun_late_share):
                self._overrun_said = True
                self.get_logger().warning(
                    f"cannot keep real_time_factor {self.cfg.real_time_factor:g}: "
                    f"{100 * stepping.late_share:.0f} % of the last periods stepped before "
                    f"their command arrived (limit {100 * self.cfg.overrun_late_share:.0f} %), "
                    f"measured real-time factor {self.measured_real_time_factor():.2f}; "
                    "commands are applied late (lower --real-time-factor or use lock-step)")
            if self._prepared:  # the period was stepped when its command came
                self._release()
            else:
                self._advance(None)

    def _announce_run(self) -> None:
        """A new run on /sim/run, before its first clock: the other nodes take a clock going
        back as a reset only after this (ros_runtime.guard_sim_clock)."""
        self._pub["run"].publish(conv.run_start_to_msg(time.time_ns(), start=self.sim.t_s))

    def _on_reset(self, request, response):
        self.sim.reset()
        self._drives_holding = False
        self._prepared = False
        self._overrun_said = False
        self._announce_run()
        self._publish_measurements()
        response.success, response.message = True, "simulation reset to the stance at t = 0"
        return response

    def _on_pause(self, request, response):
        self._paused = bool(request.data)
        if not self._paused and self.sim.stepping.waiting and self.cfg.lock_step:
            # the measurement waiting at the pause is still the one to answer (no command is
            # taken while paused): sent again, its re-send and timeout clocks from now
            self._send()
            self.sim.stepping.resumed(time.monotonic())
        response.success = True
        response.message = "paused" if self._paused else "running"
        return response

    # --- diagnostics ------------------------------------------------------------------
    def measured_real_time_factor(self) -> float:
        wall0, sim0, rtf = self._rtf
        wall = time.monotonic()
        if wall - wall0 >= RTF_WINDOW_S:
            rtf = (self.sim.t_s - sim0) / (wall - wall0)
            self._rtf = (wall, self.sim.t_s, rtf)
        return rtf

    def _publish_diagnostics(self) -> None:
        c, stepping = self.sim.counters, self.sim.stepping
        lat = np.array(stepping.latency_s) * 1e3
        rtf = self.measured_real_time_factor()
        overrun = not self.cfg.lock_step and stepping.overrun(self.cfg.overrun_late_share)
        values = {
            "sim_time_s": round(self.sim.t_s, 6), "periods": c.periods, "paused": self._paused,
            "late_commands": c.late_commands, "lock_step_resends": c.lock_step_resends,
            "lock_step_timeouts": c.lock_step_timeouts,
            "periods_after_start": c.periods_after_start, "late_after_start": c.late_after_start,
            "command_timeouts": self.sim.drives.command_timeouts,  # the drives' holds
            "drive_hold": self.sim.drives.holding,
            "drive_hold_s": round(self.sim.drives.hold_s, 6),
            "rejected_commands": self.rejections.total,
            "rejected_messages": self.rejections.total,
            "commands_received": self._commands_received,
            "real_time_factor": round(rtf, 4) if rtf == rtf else -1.0,  # NaN before a window
            "late_share": round(stepping.late_share, 4), "overrun": overrun,
            "latency_p50_ms": round(float(np.percentile(lat, 50)), 4) if lat.size else -1.0,
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 4) if lat.size else -1.0,
            "diverged": self.sim.diverged or "no", **self.rejections.as_counters(),
            **self.live.as_counters(), **self._mujoco.counters(),
            **self.published.as_counters(),
            "diverged_at_s": round(self.sim.diverged_at_s, 6) if self.sim.diverged else -1.0,
        }
        second = self.sources.check()
        values.update(self.sources.as_counters())
        holding = self.sim.drives.holding
        level = conv.DIAG_ERROR if self.sim.diverged or second else \
            conv.DIAG_WARN if overrun or holding else conv.DIAG_OK
        message = ("plant diverged" if self.sim.diverged else self.sources.last if second else
                   "cannot keep the real-time factor" if overrun else
                   "no fresh command: the drives hold the stance" if holding else "")
        self._pub["diag"].publish(conv.counters_to_msg(self.sim.t_s, "tripod_sim", values,
                                                       level=level, message=message))


def main(args=None):
    raise SystemExit(run(SimNode, args))


if __name__ == "__main__":
    main()
