"""The law under its supervisor, as controller_node runs it: estimate in, torque out.

Pure (no rclpy), so what the node answers is tested without ROS (STYLE.md 17): the shell
decodes, feeds `SupervisedControl` the estimates and clocks, publishes the `Answer`s and logs
the `Notice`s. When to hold and when to resume is `Supervisor`'s (supervisor.py); the hold's
torque `SafeAction`'s (safe_hold.py); the fade back to the law `ResumeBlend`'s. While the
plan lapsed (no command for the supervisor's timeout: paused, restarted) the hold re-syncs it
to where the robot stands (`PlanClock`).
"""
from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from tripod_controller.config import ControllerNodeConfig
from tripod_controller.controller import Controller, ControlOutput
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.safe_hold import SafeAction
from tripod_controller.supervisor import Command, ResumeBlend, Supervisor
from tripod_description import ACTUATED, NU, RobotModel
from tripod_scenario import ScenarioConfig
from tripod_scenario.terrain import start_configuration


class Notice(enum.Enum):
    """What the shell says (each at a log call of its own: rclpy throttles per call site)."""

    RESUMED = "resumed"                # info
    STALE = "stale"                    # warning: the hold starts
    CONTROL_FAILED = "control_failed"  # error, throttled: a state the model cannot take
    RESYNC = "resync"                  # warning, throttled: the plan re-synchronized


@dataclass
class Answer:
    """A command to publish: ``tau`` [12]; ``out`` the law's output (None: the safe action,
    whose plan reference `SupervisedControl.hold_reference` gives)."""

    tau: np.ndarray
    out: ControlOutput | None = None


class SupervisedControl:
    """``ctrl`` under ``supervisor``, ``safe`` holding while it says so, ``blend`` fading
    back. ``encoders()`` gives the newest raw encoder sample as (t_s, [24]) or None, read only
    when the stance hold needs it; ``notices`` [(Notice, text)] until `take_notices`."""

    def __init__(self, ctrl: Controller, safe: SafeAction, supervisor: Supervisor,
                 blend: ResumeBlend, *, q0: np.ndarray, safe_mode: str,
                 encoders: Callable[[], tuple[float, np.ndarray] | None] = lambda: None):
        self.ctrl, self.safe, self.supervisor, self.blend = ctrl, safe, supervisor, blend
        self.safe_mode, self._encoders = safe_mode, encoders
        self._last_q = q0  # q of the last estimate: the plan's re-sync
        self._last_qd = np.zeros(ctrl.robot.mj.nv)  # q̇ of the last estimate: the damping hold
        self.infeasible = self.control_failures = 0
        self.left_to_drives = 0  # hold periods without fresh encoders: nothing commanded
        self._law_last_s: float | None = None  # sim time of the law's last command
        self.notices: list[tuple[Notice, str]] = []

    @classmethod
    def build(cls, cfg: ControllerNodeConfig, scenario: ScenarioConfig, law, *,
              encoders: Callable[[], tuple[float, np.ndarray] | None] = lambda: None
              ) -> SupervisedControl:
        """The node's: ``law`` on the scenario's nominal model from where it stands at start
        (issue 28), compensating its command delay, supervised and held as ``cfg`` says."""
        robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        q0 = start_configuration(robot, scenario)
        ctrl = Controller(law, robot, ReferenceTrajectory(robot, scenario, q0=q0),
                          delay_periods=scenario.command_delay_periods,
                          compensate_delay=cfg.compensate_delay, lapse_s=cfg.stale_timeout_s)
        safe = SafeAction(cfg.safe_mode, robot, ctrl.inverse_dynamics, ctrl.plan,
                          kp_nm_rad=cfg.safe_kp_nm_rad, kd_nms_rad=cfg.safe_kd_nms_rad,
                          damping_nms=cfg.safe_damping_nms)
        supervisor = Supervisor(stale_timeout_s=cfg.stale_timeout_s,
                                resume_after_estimates=cfg.resume_after_estimates)
        return cls(ctrl, safe, supervisor, ResumeBlend(cfg.resume_blend_periods), q0=q0,
                   safe_mode=cfg.safe_mode, encoders=encoders)

    def take_notices(self) -> Sequence[tuple[Notice, str]]:
        if not self.notices:  # (asked every tick: no allocation when there is nothing)
            return ()  # (a constant)
        out, self.notices = self.notices, []
        return out

    def on_estimate(self, t_s: float, q: np.ndarray, qd: np.ndarray, *,
                    take_gains: Callable[[], object | None] = lambda: None) -> Answer | None:
        """An estimate (its stamp checked, not stale on arrival: `Supervisor`): the law's
        torque, or the hold's while the stream proves itself or the law fails (None: nothing
        to command, `hold`).
        ``take_gains()``: a live change of the law's gains since the last period the law
        ran, or None (asked only when the law runs: a change waits out a hold)."""
        command = self.supervisor.on_estimate(t_s)
        if command is Command.HOLD:  # the stream has not proved itself yet
            self._last_q, self._last_qd = q, qd
            return self.hold(t_s)
        resyncs = self.ctrl.plan.resyncs
        if command is Command.RESUME:
            self.ctrl.law.resume()
            self.notices.append((Notice.RESUMED, (
                f"{self.supervisor.resume_after_estimates} fresh estimates in a row at "
                f"t = {t_s:.3f} s: control resumed")))
            self._resync_on_resume(t_s, q)
            self.ctrl.plan.join(t_s, q, qd)  # bumpless: the law's error starts at zero
        gains = take_gains()
        if gains is not None:
            self.ctrl.law.retune(gains)
        try:
            out = self.ctrl.compute(t_s, q, qd)
        except (ValueError, np.linalg.LinAlgError) as exc:  # a state the model cannot take
            self.control_failures += 1
            self.notices.append((Notice.CONTROL_FAILED,
                                 f"control law failed at t = {t_s:.3f} s ({exc}); "
                                 f"{self.safe_mode}"))
            return self.hold(t_s)
        self._say_resync(resyncs, t_s)
        self._last_q, self._last_qd = q, qd
        self._law_last_s = t_s
        self.infeasible += not out.in_friction_cone
        if command is Command.RESUME:
            self.blend.start(out.tau)
        return Answer(self.blend.apply(out.tau, self.safe.limits), out)

    def on_clock(self, now_s: float) -> Answer | None:
        """A /clock: the hold's torque while the estimate is stale (`hold`), else None."""
        command = self.supervisor.on_clock(now_s)
        if command is Command.START_HOLD:
            self.blend.stop()
            self.notices.append((Notice.STALE, (
                f"estimate stale at t = {now_s:.3f} s (last "
                f"{self.supervisor.last_estimate_s:.3f} s, timeout "
                f"{self.supervisor.stale_timeout_s} s): {self.safe_mode}")))
        if command is Command.HOLD or command is Command.START_HOLD:
            return self.hold(now_s)
        return None

    def hold(self, t_s: float) -> Answer | None:
        """The safe action at t_s, or None: nothing to command. stance_hold servoes on the
        newest raw encoders, and without a fresh sample it leaves the robot to the drives: the
        simulated drives hold the stance on the plant's own encoders once no command has come
        for their command_timeout_s (tripod_sim.drives), where a hold on the plan's
        feedforward alone let the robot slide (bench/stall.py pause at 1x: a controller
        behind its encoder queue held blind for 0.4 s, the base 80 mm off and a foot 38 mm
        slipped before the law took over). A lapsed plan first waits where the robot stands."""
        enc = None
        if self.safe.stance is not None:
            sample = self._encoders()
            if sample is not None and not self.supervisor.is_stale(sample[0]):
                enc = sample[1]
            else:
                self.left_to_drives += 1
                return None
        plan = self.ctrl.plan
        if plan.lapsed(t_s):  # back from a pause: the plan waits where the robot stands
            resyncs = plan.resyncs
            plan.resync(t_s, self._last_q[ACTUATED] if enc is None else enc[:NU])
            self._say_resync(resyncs, t_s)
        tau = self.blend.held(self.safe.torque(t_s, self._last_qd, enc))
        plan.commanded(t_s)
        return Answer(tau)

    def _resync_on_resume(self, t_s: float, q: np.ndarray) -> None:
        """The law takes over after a hold: the plan waits where the robot stands if the robot
        fell behind it since the law last commanded (`PlanClock.resync`, searched from
        then). Whether the hold's commands moved the robot along the plan the controller
        cannot see: the drives may have held the stance instead (no fresh encoders here, or
        commands the drives took for stale). After a 0.5 s pause at 1x the plan had run 0.2 s
        ahead of a robot at rest, and DHSMC answered with saturated torques and fell; where
        the hold did carry the robot along, the nearest period is now and nothing changes.
        A lapsed command stream is dealt with here too (searched from the law's last command,
        not the hold's), so that the join that follows is made on the plan the law will use."""
        plan = self.ctrl.plan
        if self._law_last_s is None:  # never in control: `Controller.compute` starts the plan
            return
        lapsed = plan.lapsed(t_s)
        if plan.resync(t_s, q[ACTUATED], since_s=self._law_last_s) or lapsed:
            self.ctrl.predictor.reset()  # what was in flight is long applied
        plan.commanded(t_s)  # (this period's command goes out: compute finds no lapse)

    def hold_reference(self, t_s: float):
        """The plan the stance hold servoes at t_s (None for the other safe modes)."""
        return self.ctrl.plan.at(t_s) if self.safe.stance is not None else None

    def restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over."""
        self._law_last_s = None
        self.ctrl.reset()
        self.supervisor.reset()
        self.blend.stop()

    def _say_resync(self, resyncs: int, t_s: float) -> None:
        plan = self.ctrl.plan
        if plan.resyncs > resyncs:
            self.notices.append((Notice.RESYNC, (
                f"commands lapsed before t = {t_s:.3f} s (paused or restarted): the plan "
                f"re-synchronized to where the robot stands, "
                f"{plan.offset_periods * self.ctrl.period_s:.3f} s behind the clock")))

    def counters(self) -> dict:
        """The /diagnostics values of the law and its supervisor."""
        sup, plan = self.supervisor, self.ctrl.plan
        return {"stale": sup.holding, "safe_mode": self.safe_mode, **sup.counters.as_counters(),
                "outside_friction_cone": self.infeasible,
                "control_failures": self.control_failures,
                "hold_left_to_drives": self.left_to_drives,
                "compensated_delay_periods": self.ctrl.delay_periods,
                "plan_resyncs": plan.resyncs,
                "plan_offset_s": round(plan.offset_periods * self.ctrl.period_s, 6)}
