"""Closed-loop run of a Controller on a plant with the true state, and the comparison metrics.

Pure: the plant is any object with the `tripod_sim.plant.Plant` interface (``t_s``, ``q``,
``qd``, ``step(tau, d)``, ``feet_in_contact()``, ``robot``, ``data``); nothing here imports
tripod_sim. Used by tests/test_control_closed_loop.py and bench/compare_controllers.py.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tripod_description import ARM, support_margin

FALL_DROP_M = 0.03  # the base more than 3 cm below its reference height counts as a fall


@dataclass(frozen=True)
class RunMetrics:
    """Figures of one run (lengths in m, angles in rad, torques in N m)."""

    completed: bool            # ran to the end: no divergence, no fall, feet kept contact
    failure: str               # "" or why the run stopped
    steps: int
    base_xy_rmse_m: float
    shock_peak_error_m: float  # max base x-y error from the shock's start to the load's start
    load_mean_error_m: float   # mean base x-y error under the constant load
    arm_rmse_rad: float        # over the three arm joints and the run
    torque_tv_per_s: float     # Σ_k Σ_j |τ_j(k) − τ_j(k−1)| / duration (N m / s)
    foot_slip_max_m: float     # contact-point x-y displacement beyond the planned rolling
    com_margin_min_m: float    # support_margin of the plant's CoM, minimum over the run
    friction_ratio_max: float  # largest tangential/normal ratio the ID map implied
    saturated_fraction: float  # fraction of steps with a clipped torque
    finite: bool               # every torque and state was finite


@dataclass
class RunLog:
    t_s: list = field(default_factory=list)
    base_xy_error_m: list = field(default_factory=list)
    tau: list = field(default_factory=list)
    e: list = field(default_factory=list)
    s: list = field(default_factory=list)
    qdd_c: list = field(default_factory=list)
    qdd: list = field(default_factory=list)   # plant acceleration over the following period
    q: list = field(default_factory=list)
    qd: list = field(default_factory=list)

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


def _contact_points(robot, q) -> np.ndarray:
    return robot.feet_fk(q) - np.array([0.0, 0.0, robot.foot_radius])


def run_closed_loop(controller, plant, *, disturbance=None, duration_s: float | None = None,
                    shock_window_s=(1.0, 1.5), load_start_s: float = 1.5):
    """Run ``controller`` on ``plant`` with the true state -> (RunMetrics, RunLog arrays).

    disturbance: an object with ``at(t_s) -> d [18]`` or None. The plant is stepped once per
    `controller.compute`; the run stops early on divergence, a fall or a lost foot contact.
    """
    ref_traj = controller.reference
    duration_s = ref_traj.duration_s if duration_s is None else duration_s
    dt = plant.control_period_s
    n = int(round(duration_s / dt))
    robot = plant.robot
    log = RunLog()
    p0 = _contact_points(robot, plant.q)
    planned0 = _contact_points(robot, ref_traj.at(plant.t_s).q)
    slip_max, margin_min, ratio_max, n_sat = 0.0, np.inf, 0.0, 0
    failure, finite = "", True
    tau_prev, tv = None, 0.0
    for _ in range(n):
        t, q, qd = plant.t_s, plant.q, plant.qd
        out = controller.compute(t, q, qd)
        if not np.all(np.isfinite(out.tau)):
            failure, finite = f"non-finite torque at t={t:.3f} s", False
            break
        slip = (_contact_points(robot, q) - p0) - (_contact_points(robot, out.ref.q) - planned0)
        slip_max = max(slip_max, float(np.linalg.norm(slip[:, :2], axis=1).max()))
        margin_min = min(margin_min, support_margin(robot.com(plant.data),
                                                    _contact_points(robot, q)))
        ratio_max = max(ratio_max, out.friction_ratio_max)
        n_sat += out.saturated
        if tau_prev is not None:
            tv += float(np.abs(out.tau - tau_prev).sum())
        tau_prev = out.tau
        d = None if disturbance is None else disturbance.at(t)
        bad = plant.step(out.tau, d)
        log.t_s.append(t)
        log.base_xy_error_m.append(float(np.linalg.norm(out.e[0:2])))
        log.tau.append(out.tau)
        log.e.append(out.e)
        log.s.append(out.s)
        log.qdd_c.append(out.qdd_c)
        log.q.append(q)
        log.qd.append(qd)
        log.qdd.append((plant.qd - qd) / dt)
        if bad:
            failure, finite = f"plant diverged ({bad}) at t={t:.3f} s", False
            break
        if plant.q[2] < out.ref.q[2] - FALL_DROP_M:
            failure = f"fell: base z {plant.q[2]:.3f} m at t={t:.3f} s"
            break
        if not all(plant.feet_in_contact()):
            failure = f"lost foot contact {plant.feet_in_contact()} at t={t:.3f} s"
            break
    a = log.arrays()
    t_arr, err = a["t_s"], a["base_xy_error_m"]
    e = a["e"]
    shock = (t_arr >= shock_window_s[0]) & (t_arr < shock_window_s[1])
    load = t_arr >= load_start_s
    steps = len(t_arr)
    metrics = RunMetrics(
        completed=failure == "" and steps == n, failure=failure, steps=steps,
        base_xy_rmse_m=float(np.sqrt(np.mean(err ** 2))) if steps else np.nan,
        shock_peak_error_m=float(err[shock].max()) if shock.any() else np.nan,
        load_mean_error_m=float(err[load].mean()) if load.any() else np.nan,
        arm_rmse_rad=float(np.sqrt(np.mean(e[:, ARM] ** 2))) if steps else np.nan,
        torque_tv_per_s=tv / max(steps * dt, dt),
        foot_slip_max_m=slip_max, com_margin_min_m=float(margin_min),
        friction_ratio_max=ratio_max, saturated_fraction=n_sat / max(steps, 1),
        finite=finite and bool(np.all(np.isfinite(a["q"]))))
    return metrics, a
