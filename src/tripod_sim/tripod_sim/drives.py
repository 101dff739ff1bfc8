r"""The simulated drives' command watchdog (DESIGN.md sections 5 and 8, issue 25).

The simulator is the robot's hardware, and its drives do what servo drives and ros2_control
hardware interfaces do when their commands stop: after ``command_timeout_s`` of sim time
without a fresh command they hold the stance on their own, in a position-hold mode, until
the next fresh command. A command is fresh while the measurement it answers (its stamp) is at
most ``command_timeout_s`` old; a free run applies the newest command as the zero-order hold
until then. Lock-step needs no watchdog: the simulator waits for the command instead.

The hold is a joint PD around the stance measured when the hold began, with the gravity of the
nominal model compensated:

    τ = τ_g(q*) + K_p (θ* − θ) − K_d θ̇                                   (saturated)

θ, θ̇ [12] the joints (each drive's own encoder, exact here: the noise of /joint_states is
that of the stack's measurement path), q* [18] the state at the start of the hold (θ* its
joints), and τ_g the torques that carry the robot standing still at q*: the support phase of
DESIGN.md section 3 at q̇ = q̈ = 0,

    (1) Sᵀτ + J_cᵀλ = g(q*),        g = h(q*, 0): gravity less the passive forces at rest.
    (2) The six base rows (no motor) fix the foot forces λ [9] up to the three internal
        forces between the feet: J_bᵀλ = g_b; λ = λ₀ + N z with λ₀ the least-norm solution
        and N [9x3] the null space of J_bᵀ.
    (3) z = argmin ‖T λ‖², T the tangential (x, y) rows of λ: the least sideways push on the
        feet, as the controller's inverse dynamics spends its null space (DESIGN.md §3).
    (4) the actuated rows: τ_g = g_a − J_aᵀλ.

These are the torques the controller's constrained inverse dynamics gives for q̈* = 0 at
rest (tests/test_drives.py compares them); the statics are solved here from the foot forces
because the simulator may not import the controller (DESIGN.md section 1). τ_g is computed
once per hold, at its start (a few hundred microseconds): over a hold the stance moves by the
PD's small deflections only. When the hold ends, the first fresh command is applied as it
came: the torque then jumps by what the law commands, nothing of the drives' own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tripod_common.params import finite_positive
from tripod_description import ACTUATED, BASE, NQ, NU, RobotModel

TANGENTIAL_ROWS = np.array([0, 1, 3, 4, 6, 7])  # x, y of each foot in λ [9]
STAMP_EPS_S = 1e-7  # stamps are whole control periods; this absorbs their float rounding


@dataclass(frozen=True)
class DrivesConfig:
    """sim_node ``drives.*`` parameters: the command watchdog of the simulated drives."""

    command_timeout_s: float = 0.01  # sim time a free run holds the last command (5 periods
    #                                  at 500 Hz, the controller's own stale_timeout_s) before
    #                                  the drives hold the stance
    hold_kp_nm_rad: float = 30.0     # hold stiffness about the joints where the hold began
    hold_kd_nms_rad: float = 0.5     # hold damping on the joint rates

    def __post_init__(self):
        for name in ("command_timeout_s", "hold_kp_nm_rad", "hold_kd_nms_rad"):
            finite_positive(name, getattr(self, name))


def stance_gravity_torque(robot: RobotModel, data, q) -> np.ndarray:
    """[12] τ_g: the joint torques holding the robot still at q [18] on its three feet, steps
    (1)-(4) of the module docstring, on ``robot`` (the nominal model) with its scratch data."""
    terms = robot.terms(data, q, np.zeros(NQ), geometry=False)
    g, J = terms.h, terms.J_c                      # (1) at rest: h = g
    Jb_T = J[:, BASE].T                            # (2) J_bᵀ [6x9]
    U, sv, Vt = np.linalg.svd(Jb_T)
    rank = int(np.count_nonzero(sv > 1e-12 * sv[0]))
    lam = Vt[:rank].T @ ((U[:, :rank].T @ g[BASE]) / sv[:rank])  # λ₀, least norm
    N = Vt[rank:].T
    if N.shape[1]:                                 # (3) least tangential force
        Tn = N[TANGENTIAL_ROWS]
        z = np.linalg.lstsq(Tn, -lam[TANGENTIAL_ROWS], rcond=None)[0]
        lam = lam + N @ z
    return g[ACTUATED] - J[:, ACTUATED].T @ lam     # (4)


class CommandWatchdog:
    """The drives' timeout state machine and hold law; one `torque` call per period stepped.

    ``enabled`` False (lock-step) passes every command through. Counts the holds
    (``command_timeouts``, one per episode) and the periods held (``hold_periods``);
    ``holding`` says whether the current period was held, ``hold_started_s`` since when.
    """

    def __init__(self, robot: RobotModel, cfg: DrivesConfig, *, period_s: float,
                 enabled: bool = True):
        self.robot = robot  # the nominal model
        self.cfg = cfg
        self.period_s = float(period_s)
        self.enabled = bool(enabled)
        self.kp, self.kd = cfg.hold_kp_nm_rad, cfg.hold_kd_nms_rad
        self._limits = robot.torque_limits
        self._data = robot.make_data()
        self.reset()

    def reset(self) -> None:
        self.command_timeouts = 0
        self.hold_periods = 0
        self.holding = False
        self.hold_started_s = math.nan
        self._theta_hold = np.zeros(NU)   # θ* of the current hold
        self._tau_g = np.zeros(NU)        # τ_g(q*) of the current hold

    @property
    def hold_s(self) -> float:
        """Sim time spent in the hold, over the run."""
        return self.hold_periods * self.period_s

    def fresh(self, t_s: float, command_stamp_s: float | None) -> bool:
        """Whether the command of ``command_stamp_s`` (None: none came yet) still drives the
        period starting at ``t_s``."""
        return command_stamp_s is not None and \
            t_s - command_stamp_s <= self.cfg.command_timeout_s + STAMP_EPS_S

    def torque(self, t_s: float, command: np.ndarray, command_stamp_s: float | None,
               q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """[12] what the drives apply over the period starting at ``t_s``: ``command`` itself
        (the same array) while it is fresh, else the hold law at the plant's state q, qd
        [18] (the hold's stance q* is the q of its first period)."""
        if not self.enabled or self.fresh(t_s, command_stamp_s):
            self.holding = False
            return command
        if not self.holding:
            self.holding = True
            self.command_timeouts += 1
            self.hold_started_s = t_s
            self._theta_hold = q[ACTUATED].copy()
            self._tau_g = stance_gravity_torque(self.robot, self._data, q)
        self.hold_periods += 1
        tau = self._tau_g + self.kp * (self._theta_hold - q[ACTUATED]) - self.kd * qd[ACTUATED]
        return np.clip(tau, -self._limits, self._limits)
