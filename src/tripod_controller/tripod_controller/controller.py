"""A control law, the reference and the constrained inverse dynamics wired together.

``Controller.compute(t_s, q, q̇)`` is one control step on any state (true or estimated):
reference at t_s -> law's q̈* -> ConstrainedInverseDynamics on the nominal model -> τ.

Delay-aware (issue 15): when the command computed from the state at t_k is applied only
during period k + d (``delay_periods``: the scenario's ``command_delay_periods``, the
transport delay of a run), the controller first predicts the state to t_{k+d} with the
nominal contact dynamics the estimator uses (`StanceDynamics`) under the torques it has
commanded and that are still in flight, then acts on that prediction, for the reference at
t_{k+d}. Without a delay (the default) it acts on the state it is given.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from tripod_common.shapes import as_shape
from tripod_controller.inverse_dynamics import ConstrainedInverseDynamics
from tripod_controller.laws import DISTURBANCE_BOUND, make_law
from tripod_controller.reference import Reference, ReferenceTrajectory
from tripod_controller.supervisor import PlanClock
from tripod_description import ACTUATED, NQ, NU, RobotModel
from tripod_description.stance import NV, StanceKinematics
from tripod_description.stance_dynamics import A, StanceDynamics, V
from tripod_scenario import ScenarioConfig

# A command stream that lapsed this long (5 periods at 500 Hz: the simulated drives' command
# timeout, after which they hold the stance) re-synchronizes the plan (`PlanClock`).
DEFAULT_LAPSE_S = 0.01


@dataclass(frozen=True)
class ControlOutput:
    """tau [12] saturated torques (ACTUATED_JOINTS order); qdd_des [18] the law's q̈*;
    qdd_c [18] its constraint-consistent part; e, s [18]; ref the Reference the law tracked
    (at t_applied_s = t_s + the compensated delay); ref_now the reference at t_s itself (what
    the state at t_s is measured against); foot_forces [3x3] implied ground forces (world);
    in_friction_cone; saturated."""

    tau: np.ndarray
    qdd_des: np.ndarray
    qdd_c: np.ndarray
    e: np.ndarray
    s: np.ndarray
    ref: Reference
    foot_forces: np.ndarray
    in_friction_cone: bool
    friction_ratio_max: float
    saturated: bool
    t_applied_s: float
    ref_now: Reference


def _state(name, a) -> np.ndarray:
    a = as_shape(name, a, (NQ,))
    if not _all_finite(a):
        raise ValueError(f"{name}: contains NaN or Inf")
    return a


@njit(cache=True, nogil=True)
def _all_finite(a) -> bool:  # pragma: no cover - compiled
    """np.isfinite(a).all() without its temporary (a fifth of the cost on 18 values)."""
    for x in a:
        if not math.isfinite(x):
            return False
    return True


class DelayPredictor:
    """The state d periods ahead under the torques in flight (the last d commanded), with the
    disturbance the model does not know.

    The paper's shock and load are forces the nominal model lacks; a prediction without them
    drifts by ½ a (dT)² and lags the law's answer to them. An integrating observer estimates
    them as the unmodelled acceleration a of the stance state (StanceDynamics, the estimator's
    own a): every estimate is compared with the one-period prediction of the previous one
    under the torque applied in between, and ``a += gain (v − v̂) / T``. With the UKF's
    velocity noise (~1e-2 rad/s) and gain 0.05 its noise is ~1.6 rad/s², ~3e-5 rad of
    position over three periods: negligible beside the drift it removes. It never believes
    more than the disturbance bound ε the gains were designed for (eq. 8, laws.py): the
    start-up transient of an estimate is no disturbance to carry into every prediction.
    """

    OBSERVER_GAIN = 0.05  # per period: a time constant of 20 periods (40 ms at 500 Hz)
    # ε of the stance velocities' coordinates (base 6, arm 3)
    BOUND = np.array(DISTURBANCE_BOUND[0:6] + DISTURBANCE_BOUND[15:18])

    def __init__(self, robot: RobotModel, *, delay_periods: int, period_s: float):
        self.delay_periods = int(delay_periods)
        self.period_s = float(period_s)
        self.dynamics = StanceDynamics(robot, period_s=period_s)
        # the last d + 1 commands: d in flight, and the one applied during the last period
        self._sent: deque[np.ndarray] = deque(maxlen=self.delay_periods + 1)
        self.reset()

    def reset(self) -> None:
        self._sent.clear()
        self._last_t_s = None
        self._previous = None            # (t_s, stance state) of the last estimate
        self.disturbance = np.zeros(NV)  # a [9], rad/s² and m/s² on the stance velocities

    def commanded(self, t_s: float, tau: np.ndarray) -> None:
        """The command for the measurement of t_s went out: it is in flight for the next d
        periods (a second one for the same t_s, answering a re-sent estimate, replaces it)."""
        tau = np.array(tau, dtype=np.float64)
        if self._sent and self._last_t_s == t_s:
            self._sent[-1] = tau
        else:
            self._sent.append(tau)
        self._last_t_s = t_s

    def _applied(self, k: int) -> np.ndarray:
        """The torque applied k periods after the last estimate (k = 0: during the period
        that ended at it): the command sent d − k periods before; before that many commands
        went out, the first one (the simulator holds it the same way)."""
        sent = list(self._sent)
        if not sent:
            return np.zeros(NU)
        i = len(sent) - 1 - self.delay_periods + k  # sent[-1] is the newest
        return sent[max(i, 0)]

    def predict(self, t_s: float, q: np.ndarray, qd: np.ndarray):
        """(q, q̇) [18] of the estimate at t_s, d periods on (unchanged for the first command:
        nothing is in flight yet, and the simulator will hold that very command)."""
        if self.delay_periods == 0 or not self._sent:
            return q, qd
        # the feet where the state has them (an estimate's own foot heights)
        self.dynamics.kinematics = self.dynamics.kinematics.with_foot_heights(
            self.dynamics.robot.feet_fk(q)[:, 2])
        c, v = self.dynamics.kinematics.stance_of(q, qd)
        x = np.concatenate([c[0], v[0], np.zeros(NV)])
        self._observe(t_s, x)
        x[A] = self.disturbance
        for k in range(1, self.delay_periods + 1):
            x = self.dynamics.step(x, self._applied(k))
        return self.dynamics.generalized(x)

    def _observe(self, t_s: float, x: np.ndarray) -> None:
        prev, self._previous = self._previous, (t_s, x.copy())
        if prev is None or abs(t_s - prev[0] - self.period_s) > 1e-7:
            return  # the first estimate, or not one period on (a re-send, a gap)
        x_prev = prev[1].copy()
        x_prev[A] = self.disturbance
        # the torque applied during the period just ended was sent d periods before it
        # (the newest command, answering prev, is not yet applied: k = 0 for x's period)
        v_hat = self.dynamics.step(x_prev, self._applied(0))[V]
        if np.isfinite(v_hat).all():
            a = self.disturbance + self.OBSERVER_GAIN * (x[V] - v_hat) / self.period_s
            self.disturbance = np.clip(a, -self.BOUND, self.BOUND)


class Controller:
    """One law on the nominal ``robot`` tracking ``reference``; ``delay_periods`` > 0 with
    ``compensate_delay`` predicts the state to the time the command takes effect."""

    def __init__(self, law, robot: RobotModel, reference: ReferenceTrajectory, *,
                 inverse_dynamics: ConstrainedInverseDynamics | None = None,
                 delay_periods: int = 0, compensate_delay: bool = True,
                 lapse_s: float = DEFAULT_LAPSE_S):
        self.law = law
        self.name = law.name
        self.robot = robot
        self.reference = reference
        # the reference it tracks: the plan, re-synchronized after a lapse of the commands
        self.plan = PlanClock(reference, gap_s=lapse_s)
        self.inverse_dynamics = inverse_dynamics or ConstrainedInverseDynamics(robot)
        self.period_s = reference.scenario.control_period_s
        self.delay_periods = int(delay_periods) if compensate_delay else 0
        self.predictor = DelayPredictor(robot, delay_periods=self.delay_periods,
                                        period_s=self.period_s)
        # the ground under the feet where the plan starts (issue 28: the feet roll on it)
        self.predictor.dynamics.kinematics = StanceKinematics(
            robot, ground_heights=reference.kinematics.ground_heights)
        self._data = robot.make_data()

    def reset(self) -> None:
        """Clear the law's memory (the ISMC integral), the commands in flight and the plan's
        offset (a new run)."""
        self.law.reset()
        self.predictor.reset()
        self.plan.reset()

    def compute(self, t_s: float, q, qd) -> ControlOutput:
        """One control step on the state (q, q̇) [18] at sim time t_s: the command for it
        (counted as sent, `PlanClock.commanded`)."""
        q, qd = _state("q", q), _state("qd", qd)
        if self.plan.lapsed(t_s):  # after a pause or a restart: the plan waits for the robot
            self.plan.resync(t_s, q[ACTUATED])
            self.predictor.reset()  # what was in flight is long applied
        t_act = t_s
        if self.delay_periods:
            q, qd = self.predictor.predict(t_s, q, qd)
            t_act = t_s + self.delay_periods * self.period_s
        ref = self.plan.at(t_act)
        law_out = self.law.compute(t_act, q, qd, ref)
        terms = self.robot.terms(self._data, q, qd, geometry=False)
        r = self.inverse_dynamics.compute(terms, law_out.qdd_star)
        if self.delay_periods:
            self.predictor.commanded(t_s, r.tau)
        self.plan.commanded(t_s)
        return ControlOutput(tau=r.tau, qdd_des=law_out.qdd_star, qdd_c=r.qdd_c, e=law_out.e,
                             s=law_out.s, ref=ref, foot_forces=r.foot_forces,
                             in_friction_cone=r.in_friction_cone,
                             friction_ratio_max=r.friction_ratio_max, saturated=r.saturated,
                             t_applied_s=t_act,
                             ref_now=self.plan.at(t_s) if t_act != t_s else ref)


def make_controller(name: str, robot: RobotModel, scenario: ScenarioConfig, params=None, *,
                    reference: ReferenceTrajectory | None = None, q0=None,
                    compensate_delay: bool = True) -> Controller:
    """Controller for law ``name`` ("dhsmc", "ismc", "id"); params: config, dict, params-file
    path or None (the law's defaults). ``reference`` may be shared between controllers (it is
    immutable after construction); otherwise one is built from ``scenario`` and ``q0``. The
    delay it compensates is the scenario's ``command_delay_periods``."""
    law = make_law(name, params)
    if reference is None:
        reference = ReferenceTrajectory(robot, scenario, q0=q0)
    return Controller(law, robot, reference, delay_periods=scenario.command_delay_periods,
                      compensate_delay=compensate_delay)
