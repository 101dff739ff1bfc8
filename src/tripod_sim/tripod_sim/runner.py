"""The simulator's run as sim_node drives it: commands, ticks, the start hold, pause, reset.

Pure (no rclpy), so the decisions are tested without ROS and without a wall clock (STYLE.md
17): `SimRunner` takes a command's CDR bytes, the protocol ticks (`TickPacer`, pacing.py), a
pause and a reset, steps the `Simulation` through its protocol (`Stepping`, DESIGN.md section
5) and hands what is to go out to ``send``. The shell injects its steady clock, the truth's
matched subscribers from the ROS graph, and ``send`` (the publishers); it logs the `Notice`s
the runner collects.

Lock-step: one control period is simulated only when the command answering the latest
measurement arrived (a measurement left unanswered is sent again; after the timeout the
period is stepped on the held command, said). Free run: ticks paced by real_time_factor; the
period is stepped as soon as the command answering the last measurement arrives and its
measurements are sent at the tick (so only the sending stands between the tick and the
estimator; the physics is that of stepping at the tick, the command being the period's
zero-order hold either way); when the stack cannot keep that pace (more late periods than
``overrun_late_share``) it is said once per pace. Until the first command arrives the latest
measurement is re-sent every 0.1 s, so discovery delays cost time, not the run. With
``start_wait_s`` t = 0 is held for the recorder (`StartHold`): nothing is sent and no command
steps until it subscribes.
"""
from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Sequence

from tripod_common.notices import WARN_THROTTLE_S, Say, Severity
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_msgs_py.cdr import cdr_stamp_s
from tripod_sim.pacing import (
    Hold,
    RealTimeFactorMeter,
    StartHold,
    TickPacer,
    sim_status,
    tick_period_s,
)
from tripod_sim.sim_messages import SimMessages
from tripod_sim.simulation import Action, SimConfig, Simulation


class Notice(enum.Enum):
    """What the shell says, each kind as `SAYINGS` gives it."""

    DIVERGED = "diverged"                    # then /diagnostics at once; exit code 1
    DRIVES_HOLD = "drives_hold"
    DRIVES_RELEASED = "drives_released"
    LOCK_STEP_TIMEOUT = "lock_step_timeout"
    OVERRUN = "overrun"                      # once per pace (`repace`)
    NO_RECORDER = "no_recorder"              # once: the start hold expired


SAYINGS = {Notice.DIVERGED: Say(Severity.ERROR),
           Notice.DRIVES_HOLD: Say(Severity.WARNING, WARN_THROTTLE_S),
           Notice.DRIVES_RELEASED: Say(Severity.INFO, WARN_THROTTLE_S),
           Notice.LOCK_STEP_TIMEOUT: Say(Severity.WARNING, WARN_THROTTLE_S),
           Notice.OVERRUN: Say(Severity.WARNING),
           Notice.NO_RECORDER: Say(Severity.WARNING)}


class SimRunner:
    """sim_node's policy over ``sim``. ``send(t_s, stamp, out)`` publishes the last samples
    (``out``: [(key, CDR)], `SimMessages.measurements`) and the analysis topics;
    ``subscribers()`` gives the node names of the truth's matched subscribers in the
    simulator's namespace (None: none matched); ``clock()`` the steady wall clock in s.
    ``notices``: [(Notice, text)] since the shell last took them (`take_notices`)."""

    def __init__(self, sim: Simulation, messages: SimMessages, *,
                 send: Callable[[float, object, list], None],
                 subscribers: Callable[[], Iterable[str] | None],
                 clock: Callable[[], float]):
        self.sim, self.cfg, self._out = sim, sim.cfg, messages
        self._send_out, self._subscribers, self._clock = send, subscribers, clock
        now = clock()
        self.start_hold = StartHold(self.cfg.start_wait_s, self.cfg.start_wait_nodes, now_s=now)
        self.rtf = RealTimeFactorMeter(now)
        self.pacer = TickPacer(self._tick_period_s(self.cfg), start_s=now)
        self.paused = self.prepared = False  # prepared: stepped, its samples not yet sent
        self.commands_received = self.exit_code = 0
        self._drives_holding = self._overrun_said = False  # as last said
        self.notices: list[tuple[Notice, str]] = []
        self.last = None  # (t_s, stamp, out) of the last samples

    def _tick_period_s(self, cfg: SimConfig) -> float:
        return tick_period_s(lock_step=cfg.lock_step, lock_step_resend_s=cfg.lock_step_resend_s,
                             real_time_factor=cfg.real_time_factor,
                             control_period_s=self.sim.scenario.control_period_s)

    def take_notices(self) -> Sequence[tuple[Notice, str]]:
        if not self.notices:  # (asked every tick: no allocation when there is nothing)
            return ()  # (a constant)
        out, self.notices = self.notices, []
        return out

    # --- stepping ---------------------------------------------------------------------
    def start(self) -> None:
        """The first samples (at construction and after a reset): sent, awaiting a command."""
        self.publish_measurements()

    def advance(self, tau, *, send: bool = True) -> None:
        """One period under tau (None: the held command); ``send`` False: its measurements
        wait for `release` (free run: stepped on the command, sent at the tick)."""
        sim = self.sim
        if self.paused or sim.diverged or sim.finished:
            return
        if sim.step(tau):
            self.exit_code = 1
            self.notices.append((Notice.DIVERGED, (
                f"plant diverged at t = {sim.diverged_at_s:.3f} s ({sim.diverged}); stopped "
                "stepping, nothing more is published")))
            return
        d = sim.drives
        if d.holding != self._drives_holding:  # the drives' hold began or ended
            self._drives_holding = d.holding
            self.notices.append((Notice.DRIVES_HOLD, (
                f"no fresh command for {d.cfg.command_timeout_s:g} s at t = "
                f"{d.hold_started_s:.3f} s: the drives hold the stance "
                f"[{d.command_timeouts} command timeouts]")) if d.holding else
                (Notice.DRIVES_RELEASED, (
                    f"fresh command at t = {sim.t_s - sim.scenario.control_period_s:.3f} s: "
                    f"the drives' hold ended ({d.hold_s:.3f} s held in all)")))
        self.publish_measurements(send=send)

    def publish_measurements(self, *, send: bool = True) -> None:
        """Sample the sensors due now; ``send`` False: only sample them (`release` sends)."""
        m = self.sim.sample()
        self.last = (m.t_s, *self._out.measurements(m, self.sim.plant.applied_torque()))
        self.prepared = not send
        if send:
            self.release()

    def release(self) -> None:
        """Send the last samples: the measurement the next command must answer."""
        self.prepared = False
        if not self.awaiting_recorder():  # (held: sent once the recorder is there)
            self._send_out(*self.last)
        self.sim.stepping.sent(self.last[0], self._clock())

    def awaiting_recorder(self) -> bool:
        """True while the start hold keeps t = 0 (`StartHold`)."""
        if not self.start_hold.active:
            return False
        hold = self.start_hold.check(self._clock(), self._subscribers())
        if hold is Hold.EXPIRED:
            names = ", ".join(self.cfg.start_wait_nodes)
            self.notices.append((Notice.NO_RECORDER, (
                f"no subscriber of {topics.GROUND_TRUTH_STATE}"
                f"{' from each of ' + names if names else ''} matched within "
                f"{self.cfg.start_wait_s:g} s: starting without it")))
        return hold is Hold.WAIT

    # --- inputs -----------------------------------------------------------------------
    def command(self, data: bytes) -> None:
        """A command's CDR bytes: the stamp first (a stale or early command costs that read),
        then the message read and validated; raises MessageError for a bad one. Paused or
        held for the recorder: ignored (answered again on resume)."""
        self.commands_received += 1
        if self.paused or self.awaiting_recorder():
            return
        stepping, sim_t_s = self.sim.stepping, self.sim.t_s
        if not stepping.admits(cdr_stamp_s(data), sim_t_s=sim_t_s):
            return
        stamp_s, tau = conv.effort_command_from_cdr(data)
        action = stepping.command(stamp_s, sim_t_s=sim_t_s, wall_s=self._clock())
        if action is Action.STEP:
            self.advance(tau)
        elif action is Action.PREPARE:  # free run: stepped now, its samples sent at the tick
            self.advance(tau, send=False)
        elif action is Action.HOLD:
            self.sim.command = tau.copy()

    def pace(self, take_cfg: Callable[[], SimConfig | None]) -> float | None:
        """The shell's timer or a command came: a protocol tick if one is due, with a live
        change of the pace (``take_cfg()``: the new config or None, asked only at a due
        tick) from this tick on. Returns the new tick period in s when the pace changed (the
        shell's timer follows), else None."""
        if not self.pacer.due(self._clock()):
            return None
        cfg = take_cfg()
        tick_s = None if cfg is None else self.repace(cfg)
        self.tick()
        return tick_s

    def repace(self, cfg: SimConfig) -> float:
        """A free run's new real_time_factor (a live change, at a tick): ticks at its period
        from now on; the overrun may be said again, for the new pace. Returns the period."""
        self.cfg, tick_s = cfg, self._tick_period_s(cfg)
        self.pacer = TickPacer(tick_s, start_s=self._clock() + tick_s)  # (this tick is now)
        self._overrun_said = False
        return tick_s

    def tick(self) -> None:
        """A protocol tick (`TickPacer` said it is due): a re-send, a timeout, a free-run
        period. A period stepped early is still sent at its tick, the run's last included."""
        sim, stepping, cfg = self.sim, self.sim.stepping, self.cfg
        if self.paused or sim.diverged or (sim.finished and not self.prepared):
            return
        if self.awaiting_recorder():
            return
        action = stepping.tick(self._clock())
        if action is Action.RESEND:
            self._send_out(*self.last)  # the same samples again: noise is drawn once
            stepping.resent(self._clock())
        elif action is Action.STEP_HELD:
            if cfg.lock_step:
                self.notices.append((Notice.LOCK_STEP_TIMEOUT, (
                    f"no command answered t = {sim.t_s:.3f} s within "
                    f"{cfg.lock_step_timeout_s} s; holding the last command "
                    f"[{sim.counters.lock_step_timeouts} timeouts]")))
            elif not self._overrun_said and stepping.overrun(cfg.overrun_late_share):
                self._overrun_said = True
                self.notices.append((Notice.OVERRUN, (
                    f"cannot keep real_time_factor {cfg.real_time_factor:g}: "
                    f"{100 * stepping.late_share:.0f} % of the last periods stepped before "
                    f"their command arrived (limit {100 * cfg.overrun_late_share:.0f} %), "
                    f"measured real-time factor {self.measured_real_time_factor():.2f}; "
                    "commands are applied late (lower --real-time-factor or use lock-step)")))
            if self.prepared:  # the period was stepped when its command came
                self.release()
            else:
                self.advance(None)

    def reset(self) -> None:
        """Back to the stance at t = 0 (the shell announces the new run, then `start`)."""
        self.sim.reset()
        self._drives_holding = self.prepared = self._overrun_said = False

    def pause(self, paused: bool) -> str:
        """Pause or resume; returns what the run is now ("paused" or "running")."""
        self.paused = bool(paused)
        if not self.paused and self.sim.stepping.waiting and self.cfg.lock_step:
            # the measurement waiting at the pause is still the one to answer (no command is
            # taken while paused): sent again, its re-send and timeout clocks from now
            self._send_out(*self.last)
            self.sim.stepping.resumed(self._clock())
        return "paused" if self.paused else "running"

    def measured_real_time_factor(self) -> float:
        return self.rtf.measure(self._clock(), self.sim.t_s)

    def status(self, shell_counters: dict, *, rejected: int, second_source: str = ""
               ) -> tuple[dict, int, str]:
        """(values, level, message) of sim_node's /diagnostics: `sim_status` of the run (its
        pause, measured real-time factor, commands) with the shell's ``shell_counters``
        after it; ``rejected`` the commands the shell rejected."""
        values, level, message = sim_status(
            self.sim, paused=self.paused, real_time_factor=self.measured_real_time_factor(),
            commands_received=self.commands_received, rejected=rejected,
            second_source=second_source)
        values.update(shell_counters)
        return values, level, message

    @property
    def live_parameters(self) -> tuple[tuple[str, ...], str]:
        """(the parameters live in sim_node, what its refusals say is live): a free run's
        real_time_factor, taken at the next tick; nothing in lock-step."""
        if self.cfg.lock_step:
            return (), "a lock-step run is paced by its commands: nothing is live"
        return ("real_time_factor",), "live: real_time_factor of a free run"

    @property
    def summary(self) -> str:
        """The start-up line: the control rate, the protocol, the seed."""
        cfg = self.cfg
        mode = "lock-step" if cfg.lock_step else f"free run at {cfg.real_time_factor:g}x real time"
        return (f"simulating at {1.0 / self.sim.scenario.control_period_s:g} Hz, {mode}, "
                f"seed {cfg.seed}")
