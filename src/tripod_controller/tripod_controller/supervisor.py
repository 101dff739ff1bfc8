"""The controller's supervisor: when to hold safely and when to give the law back (issue 24 §3).

Pure, so it is tested without ROS (STYLE.md convention 17): controller_node feeds it the
simulation time of every /clock and the stamp of every estimate and does what it answers.

- The hold starts on the first clock more than ``stale_timeout_s`` after the newest estimate
  (never before the first estimate: the pipeline is starting). Every clock of an outage
  commands the safe action, stamped with the clock.
- An estimate older than ``stale_timeout_s`` when it arrives (a queue catching up) is
  ignored, and counted.
- The law resumes only on a sustained fresh stream: ``resume_after_estimates`` fresh
  estimates in a row, with no clock finding the stream stale and no estimate ignored in
  between (either starts the count again). Until then each fresh estimate is answered with
  the safe action, so the simulator still gets one command per period.
- On resuming, the step from the hold's last torque to the law's is faded out over
  ``resume_blend_periods`` commands (`ResumeBlend`).

An overloaded loop whose estimates lapse past the timeout every few periods therefore stays
in the hold, instead of switching between the law and the hold every few periods as it did.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from tripod_common.stamps import check_stamp_order


class Command(enum.Enum):
    """What the node does with the message it just fed in."""

    NOTHING = "nothing"          # a clock while the estimate is fresh (or none came yet)
    HOLD = "hold"                # command the safe action
    START_HOLD = "start_hold"    # the same, the first of an outage (say so)
    CONTROL = "control"          # compute the law on this estimate
    RESUME = "resume"            # the same, the first after a hold (law.resume(), say so)
    IGNORE = "ignore"            # an estimate stale on arrival: neither used nor resumed on


@dataclass
class SupervisorCounters:
    """The /diagnostics counters: holds entered, law resumed, clock periods commanded in the
    hold, fresh estimates answered with the hold while the stream was proving itself, and
    estimates ignored as stale on arrival."""

    hold_entries: int = 0
    resumes: int = 0
    hold_periods: int = 0
    estimates_held: int = 0
    stale_estimates_ignored: int = 0

    def as_counters(self) -> dict:
        """The diagnostics' names: ``stale_periods`` (the clocks commanded in the hold) as the
        node has always called it."""
        return {"stale_periods": self.hold_periods, "hold_entries": self.hold_entries,
                "resumes": self.resumes, "estimates_held": self.estimates_held,
                "stale_estimates_ignored": self.stale_estimates_ignored}


class Supervisor:
    """Mode CONTROL or HOLD from the clock and the estimates' stamps (sim seconds)."""

    def __init__(self, *, stale_timeout_s: float, resume_after_estimates: int):
        if not (math.isfinite(stale_timeout_s) and stale_timeout_s > 0):
            raise ValueError(f"stale_timeout_s must be a finite number > 0, "
                             f"got {stale_timeout_s!r}")
        if isinstance(resume_after_estimates, bool) or not isinstance(
                resume_after_estimates, (int, np.integer)) or resume_after_estimates < 1:
            raise ValueError(f"resume_after_estimates must be an integer >= 1, "
                             f"got {resume_after_estimates!r}")
        self.stale_timeout_s = float(stale_timeout_s)
        self.resume_after_estimates = int(resume_after_estimates)
        self.counters = SupervisorCounters()
        self.reset()

    def reset(self) -> None:
        """The simulation went back to t = 0: nothing estimated yet, the law in charge (the
        counters go on: they count over the node's life)."""
        self.holding = False
        self.clock_s: float | None = None     # newest clock fed in
        self.last_estimate_s = -math.inf      # newest estimate taken (used or held on)
        self.fresh_in_a_row = 0               # fresh estimates since the hold's last lapse

    @property
    def mode(self) -> str:
        return "hold" if self.holding else "control"

    def on_clock(self, t_s: float) -> Command:
        """A /clock of sim time t_s: HOLD / START_HOLD when the newest estimate is more than
        the timeout old, else NOTHING."""
        self.clock_s = t_s
        if not math.isfinite(self.last_estimate_s) or \
                t_s - self.last_estimate_s <= self.stale_timeout_s:
            return Command.NOTHING
        self.fresh_in_a_row = 0  # the stream lapsed: a resume must start counting again
        self.counters.hold_periods += 1
        if self.holding:
            return Command.HOLD
        self.holding = True
        self.counters.hold_entries += 1
        return Command.START_HOLD

    def check_stamp(self, t_s: float, *, max_future_s: float) -> None:
        """Raise MessageError ("stamp") for an estimate older than the newest taken or more
        than max_future_s ahead of it and of the clock (`tripod_common.stamps`)."""
        last = self.last_estimate_s
        check_stamp_order(t_s, last_s=last - 1e-9 if math.isfinite(last) else None,
                          now_s=self.clock_s, max_future_s=max_future_s)

    def is_stale(self, t_s: float) -> bool:
        """Whether an estimate stamped t_s is already stale on arrival (judged before the
        message is decoded)."""
        return self.clock_s is not None and self.clock_s - t_s > self.stale_timeout_s

    def on_estimate(self, t_s: float) -> Command:
        """An estimate stamped t_s (its stamp order already checked): IGNORE if stale on
        arrival; CONTROL, or RESUME for the ``resume_after_estimates``-th fresh one in a row
        after a hold; HOLD for the fresh ones before it."""
        if self.is_stale(t_s):
            self.counters.stale_estimates_ignored += 1
            self.fresh_in_a_row = 0
            return Command.IGNORE
        self.last_estimate_s = t_s
        if not self.holding:
            return Command.CONTROL
        self.fresh_in_a_row += 1
        if self.fresh_in_a_row < self.resume_after_estimates:
            self.counters.estimates_held += 1
            return Command.HOLD
        self.holding = False
        self.fresh_in_a_row = 0
        self.counters.resumes += 1
        return Command.RESUME


class ResumeBlend:
    """The law's torques after a resume, with the step from the hold's last torque faded out
    linearly over ``periods`` commands: τ_k = τ_law,k + (1 − k/periods) (τ_hold − τ_law,0),
    k = 0 .. periods (k = 0 is the hold's torque itself).

    Why: while the estimate was missing the hold servoed the plan on the raw encoders; the law
    takes over on an estimate that may have been re-initialized and carry an error the law's
    gains (Λ = 25 1/s, switching gains up to 375 rad/s²) turn into a torque step at once,
    which in normal running, where consecutive estimates differ by a period's motion, the law
    never makes. Measured after a 2 s outage (the faults test's scenario): a step of 3.5 N m
    (DHSMC; ISMC 3.0, ID 0.65) where the law's own largest change in a period was 1.4 (1.1,
    0.35). Spread over 10 periods (20 ms, half the law's 40 ms error time constant 1/Λ) the
    largest step of the next 10 periods was 0.38 N m (0.33, 0.11), while the law's own
    feedback acts from the first period on."""

    def __init__(self, periods: int):
        if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or \
                periods < 0:
            raise ValueError(f"resume_blend_periods must be an integer >= 0, got {periods!r}")
        self.periods = int(periods)
        self._offset: np.ndarray | None = None
        self._k = 0
        self.last_hold: np.ndarray | None = None  # the hold's last torque (`held`)

    def held(self, tau_hold: np.ndarray) -> np.ndarray:
        """The hold commanded τ_hold [12] (kept for `start`); returns it."""
        self.last_hold = tau_hold
        return tau_hold

    @property
    def active(self) -> bool:
        return self._offset is not None

    def start(self, tau_law) -> None:
        """The law resumes with τ_law [12] where the hold last commanded `last_hold` (none
        held since the last `stop`: no blend)."""
        if self.periods == 0 or self.last_hold is None:
            self._offset = None
            return
        self._offset = np.asarray(self.last_hold, dtype=np.float64) - np.asarray(tau_law)
        self._k = 0

    def stop(self) -> None:
        """No blend (a new outage or a reset); the hold's torque forgotten."""
        self._offset = self.last_hold = None

    def apply(self, tau_law: np.ndarray, limits: np.ndarray) -> np.ndarray:
        """[12] the torque to command for the law's τ_law (unchanged when no blend runs)."""
        if self._offset is None:
            return tau_law
        tau = np.clip(tau_law + (1.0 - self._k / self.periods) * self._offset, -limits, limits)
        self._k += 1
        if self._k > self.periods:
            self._offset = None
        return tau


class PlanClock:
    """The plan's time: the simulation's, except after the controller stopped commanding the
    robot (issue 25: a paused or restarted controller must not drop the robot).

    While no command comes, the simulated drives hold the stance where it stood (tripod_sim's
    drive watchdog, as servo drives do). The plan meanwhile would run on: a controller back
    after a 0.5 s pause found its reference centimetres ahead of a robot at rest, moving at
    13 cm/s, and every law answered with saturated torques and fell. So after a lapse of the
    command stream (the next command more than ``gap_s`` after the last one, or the first
    command of a controller started mid-run):

    (1) the plan's time goes back to the control period, between the plan's time at the last
        command and now, whose planned joint angles are nearest the measured ones
        (`ReferenceTrajectory.nearest_period`): where the robot stands; unless that is at
        most ``keep_periods`` behind (a short lapse the robot coasted through on the last
        torque, or an estimator outage, during which the stance hold servoed the running
        plan: the law catches that up within its 40 ms error time constant, as it did
        before this existed);
    (2) from there the plan restarts at rest: its time τ advances at a rate r that rises from
        0 to 1 over ``ramp_s`` as the minimum-jerk blend σ(u), u = (t − t₀)/ramp_s, so
        τ = τ₀ + ramp_s Σ(u), Σ(u) = ∫₀ᵘ σ = 5u⁴/2 − 3u⁵ + u⁶ (Σ(1) = 1/2), and the reference
        is the plan's, time-scaled: q = q_p(τ), q̇ = r q̇_p(τ), q̈ = r² q̈_p(τ) + ṙ q̇_p(τ).
        Time scaling keeps the contact constraints of the plan (J_c q̇ = 0 and
        J_c q̈ + J̇_c q̇ = 0 hold for the scaled rates, J̇_c q̇ being quadratic in q̇) and its
        path, feet included.

    After the ramp the plan's time is the simulation's less a whole number of control periods
    (ramp_s / 2 is one), so it stays on the reference's table. In a run without a lapse
    (lock-step, ClosedLoop, a paced free run that keeps up) `at` is the reference's own,
    bit for bit. `at` is what the law, the stance hold and the published reference use.
    """

    def __init__(self, reference, *, gap_s: float, ramp_s: float = 0.5,
                 keep_periods: int = 25):
        if not (math.isfinite(gap_s) and gap_s > 0):
            raise ValueError(f"gap_s must be a finite number > 0, got {gap_s!r}")
        self.reference = reference
        self.period_s = reference.scenario.control_period_s
        half = round(0.5 * ramp_s / self.period_s)
        if not (math.isfinite(ramp_s) and half >= 1 and
                abs(half * self.period_s - 0.5 * ramp_s) < 1e-9):
            raise ValueError(f"ramp_s must be a positive even number of control periods "
                             f"({self.period_s} s), got {ramp_s!r}")
        if isinstance(keep_periods, bool) or not isinstance(keep_periods, int) or \
                keep_periods < 0:
            raise ValueError(f"keep_periods must be an integer >= 0, got {keep_periods!r}")
        self.gap_s = float(gap_s)
        self.ramp_s = float(ramp_s)
        self.keep_periods = keep_periods
        self._half_ramp_periods = half
        self.resyncs = 0
        self.reset()

    def reset(self) -> None:
        """A new run (t = 0): the plan's time is the simulation's."""
        self.offset_periods = 0       # outside a ramp: τ = t − offset periods
        self._ramp: tuple[float, float] | None = None  # (t₀, τ₀) of the ramp under way
        self.last_command_s: float | None = None  # sim time of the last command sent
        self._join: tuple | None = None  # (t₀, Δq, Δq̇) of a bumpless transfer (`join`)

    def _timing(self, t_s: float) -> tuple[float, float, float]:
        """(τ, r, ṙ) at sim time t_s."""
        if self._ramp is not None:
            t0, tau0 = self._ramp
            u = (t_s - t0) / self.ramp_s
            if u < 1.0:
                u = max(u, 0.0)
                sigma = u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
                sigma_dot = 30.0 * u ** 2 * (1.0 - u) ** 2 / self.ramp_s
                return tau0 + self.ramp_s * u ** 4 * (2.5 - 3.0 * u + u ** 2), sigma, sigma_dot
            self._ramp = None  # over: τ = t − offset from now on
        if self.offset_periods:
            return t_s - self.offset_periods * self.period_s, 1.0, 0.0
        return t_s, 1.0, 0.0

    def plan_time(self, t_s: float) -> float:
        """The plan's time τ at sim time t_s."""
        return self._timing(t_s)[0]

    def at(self, t_s: float):
        """The reference (q, q̇, q̈) the controller tracks at sim time t_s: the plan's at τ,
        time-scaled while a ramp is under way (the class docstring, step 2)."""
        tau, r, r_dot = self._timing(t_s)
        ref = self.reference.at(tau)
        if not (r == 1.0 and r_dot == 0.0):
            ref = type(ref)(q=ref.q, qd=r * ref.qd, qdd=r * r * ref.qdd + r_dot * ref.qd)
        if self._join is not None:
            ref = self._joined(t_s, ref)
        return ref

    def join(self, t_s: float, q, qd) -> None:
        """Bumpless transfer (issue 25): from t_s the reference starts at the measured state
        (q, q̇) [18] and joins the plan over ``ramp_s``,

            q_ref = q_p + s(u) Δq + T h(u) Δq̇,   u = (t − t_s)/T, T = ramp_s,

        Δq, Δq̇ the state's offsets from the plan at t_s, s = 1 − σ (σ the minimum-jerk blend)
        and h(u) = u (1 − u)³: at u = 0 the reference is the state (position and rate), at
        u = 1 the plan (h, h', s, s' and s'' vanish there). Why: a law taking over after a
        hold found the robot millimetres off its plan and at rest (the drives had held it),
        and its switching gains answered with saturated torques within a period; joined, its
        error starts at zero. Where the hold kept the robot on the plan, Δ is small and so is
        the change."""
        ref = self.at(t_s)
        self._join = (t_s, np.asarray(q, dtype=np.float64) - ref.q,
                      np.asarray(qd, dtype=np.float64) - ref.qd)

    def _joined(self, t_s: float, ref):
        t0, dq, dqd = self._join
        T = self.ramp_s
        u = (t_s - t0) / T
        if u >= 1.0 - 1e-9:  # (whole periods: a stamp's rounding is no time left)
            self._join = None  # joined: the plan's own from now on
            return ref
        u = max(u, 0.0)
        w = 1.0 - u
        s = 1.0 - u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
        s1 = -30.0 * u ** 2 * w ** 2                     # ds/du
        s2 = -60.0 * u * w * (1.0 - 2.0 * u)             # d²s/du²
        h, h1, h2 = u * w ** 3, w ** 2 * (1.0 - 4.0 * u), -6.0 * w * (1.0 - 2.0 * u)
        return type(ref)(q=ref.q + s * dq + T * h * dqd,
                         qd=ref.qd + (s1 / T) * dq + h1 * dqd,
                         qdd=ref.qdd + (s2 / T ** 2) * dq + (h2 / T) * dqd)

    def lapsed(self, t_s: float) -> bool:
        """Whether a command at t_s follows a lapse of the command stream (or is the first
        one of a controller started after the run's first period)."""
        if self.last_command_s is None:
            return t_s > 0.5 * self.period_s
        return t_s - self.last_command_s > self.gap_s

    def resync(self, t_s: float, joints, *, since_s: float | None = None) -> int:
        """Steps (1) and (2) at sim time t_s (a control period's stamp) on the measured
        actuated joint angles ``joints`` [12], searching the plan from its time at
        ``since_s`` (default: the last command); returns the periods the plan was set back
        (0 when the robot is at most ``keep_periods`` behind it: nothing changes)."""
        ref = self.reference
        now = ref.period_of(self.plan_time(t_s))
        since_s = self.last_command_s if since_s is None else since_s
        first = 0 if since_s is None else ref.period_of(self.plan_time(since_s))
        k = ref.nearest_period(joints, first, now)
        if now - k <= self.keep_periods:
            return 0
        t0_period = round(t_s / self.period_s)
        self._ramp = (t_s, k * self.period_s)
        # after the ramp: τ = τ₀ + ramp/2 + (t − t₀ − ramp), i.e. t less a whole offset
        self.offset_periods = t0_period - k + self._half_ramp_periods
        self.resyncs += 1
        return now - k

    def commanded(self, t_s: float) -> None:
        """A command for sim time t_s went out."""
        self.last_command_s = t_s
