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
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from tripod_common.errors import MessageError
from tripod_common.notices import WARN_THROTTLE_S, Say, Severity
from tripod_common.stamps import RESET_MAX_LEAD_S
from tripod_controller.config import ControllerNodeConfig
from tripod_controller.controller import Controller, ControlOutput
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.safe_hold import SafeAction
from tripod_controller.supervisor import Command, ResumeBlend, Supervisor
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py.conversions import DIAG_ERROR, DIAG_OK, DIAG_WARN
from tripod_msgs_py.topics import ESTIMATOR_STATE
from tripod_scenario import ScenarioConfig
from tripod_scenario.sensors import ENCODERS
from tripod_scenario.terrain import start_configuration

STAMP_MAX_FUTURE_S = 0.5  # sim s an estimate or /clock may lead the newest clock or estimate


class Notice(enum.Enum):
    """What the shell says, each kind as `SAYINGS` gives it."""

    RESUMED = "resumed"
    STALE = "stale"                    # the hold starts
    CONTROL_FAILED = "control_failed"  # a state the model cannot take
    RESYNC = "resync"                  # the plan re-synchronized
    OUTPUT_REJECTED = "output_rejected"  # the law's torque not publishable


SAYINGS = {Notice.RESUMED: Say(Severity.INFO), Notice.STALE: Say(Severity.WARNING),
           Notice.CONTROL_FAILED: Say(Severity.ERROR, WARN_THROTTLE_S),
           Notice.RESYNC: Say(Severity.WARNING, WARN_THROTTLE_S),
           Notice.OUTPUT_REJECTED: Say(Severity.ERROR, WARN_THROTTLE_S)}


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
        self._after_reset = False  # no estimate taken since the sim clock jumped back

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

    @property
    def reads_encoders(self) -> bool:
        """Whether the safe action servoes on the encoders (``stance_hold``): only then does
        the shell subscribe to them for ``encoders()``."""
        return self.safe_mode == "stance_hold"

    def take_notices(self) -> Sequence[tuple[Notice, str]]:
        if not self.notices:  # (asked every tick: no allocation when there is nothing)
            return ()  # (a constant)
        out, self.notices = self.notices, []
        return out

    def admits(self, t_s: float) -> bool:
        """Whether an estimate stamped t_s is worth decoding (judged on its stamp alone: a
        stale or early one costs only that read, issue 11). Raises MessageError ("stamp") for
        one out of order or too far ahead (after a reset, up to RESET_MAX_LEAD_S ahead: the
        clock may come after the first estimate of the new run); a late, catching-up one is
        counted (the supervisor's IGNORE) and not read: False."""
        sup = self.supervisor
        sup.check_stamp(t_s, max_future_s=RESET_MAX_LEAD_S if self._after_reset
                        else STAMP_MAX_FUTURE_S)
        if sup.is_stale(t_s):
            sup.on_estimate(t_s)
            return False
        return True

    def on_estimate(self, t_s: float, q: np.ndarray, qd: np.ndarray, *,
                    take_gains: Callable[[], object | None] = lambda: None) -> Answer | None:
        """An estimate (its stamp checked, not stale on arrival: `admits`): the law's
        torque, or the hold's while the stream proves itself or the law fails (None: nothing
        to command, `hold`).
        ``take_gains()``: a live change of the law's gains since the last period the law
        ran, or None (asked only when the law runs: a change waits out a hold)."""
        self._after_reset = False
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

    def command(self, t_s: float, answer: Answer | None,
                encode: Callable[[np.ndarray], bytes]) -> tuple[bytes, Answer] | None:
        """(``encode(tau)``, the answer it encodes): a law's torque the contract refuses (not
        finite: nothing NaN is published, DESIGN.md section 8) is replaced by the hold's at
        t_s, said (OUTPUT_REJECTED); None when there is nothing to command (``answer`` None,
        or a hold without fresh encoders: `hold`)."""
        if answer is None:
            return None
        if answer.out is not None:
            try:
                return encode(answer.tau), answer
            except MessageError as exc:
                self.notices.append((Notice.OUTPUT_REJECTED,
                                     f"control output rejected ({exc}); safe hold"))
                answer = self.hold(t_s)
                if answer is None:
                    return None
        return encode(answer.tau), answer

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
            plan.resync(t_s, self._last_q[ACTUATED] if enc is None else ENCODERS.split(enc)[0])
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

    def reference(self, t_s: float, answer: Answer):
        """What /controller/reference says with ``answer`` at t_s: the law's reference, or
        the plan the hold servoes (None: nothing to say)."""
        return answer.out.ref_now if answer.out is not None else self.hold_reference(t_s)

    def restart(self) -> None:
        """The simulation went back to t = 0 (sim_node ~/reset): the law starts over."""
        self._law_last_s = None
        self.ctrl.reset()
        self.supervisor.reset()
        self.blend.stop()
        self._after_reset = True

    def _say_resync(self, resyncs: int, t_s: float) -> None:
        plan = self.ctrl.plan
        if plan.resyncs > resyncs:
            self.notices.append((Notice.RESYNC, (
                f"commands lapsed before t = {t_s:.3f} s (paused or restarted): the plan "
                f"re-synchronized to where the robot stands, "
                f"{plan.offset_periods * self.ctrl.period_s:.3f} s behind the clock")))

    def summary(self, controller: str, duration_s: float) -> str:
        """The start-up line: the law, its input, the scenario, the delay compensated."""
        delay = self.ctrl.delay_periods
        return (f"{controller} on {ESTIMATOR_STATE}, scenario of {duration_s:g} s"
                + (f", compensating {delay} periods of command delay" if delay else ""))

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

    def status(self, controller: str, shell_counters: dict, *, second_source: str = ""
               ) -> tuple[dict, int, str, float]:
        """(values, level, message, stamp_s) of the controller's /diagnostics: the law's and
        the supervisor's counters after the shell's ``shell_counters``; WARN while holding,
        ERROR when ``second_source`` names a second publisher of an input (issue 18); the
        stamp is the last estimate's (0 before any)."""
        sup = self.supervisor
        values = {"controller": controller, **self.counters(), **shell_counters}
        level = DIAG_WARN if sup.holding else DIAG_OK
        message = f"estimate stale: {self.safe_mode}" if sup.holding else ""
        if second_source:
            level, message = DIAG_ERROR, second_source
        stamp = sup.last_estimate_s if math.isfinite(sup.last_estimate_s) else 0.0
        return values, level, message, stamp
