"""The figures of one run, arrays in and figures out (issue 12: one metrics module).

Pure (no rclpy, no file): `tripod-analyze` builds a `RunArrays` from a recording
(analysis.py), the sweep and the tests from a `ClosedLoop` log (`from_loop`), and both get the
same numbers from `compute_metrics` (tests/test_metrics.py shows it on one run). Units: the
keys say them (``_mm``, ``_deg``, ``_s``, ``_nm``); lengths in the arrays are metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import mujoco
import numpy as np

from tripod_description import ACTUATED, ARM, RobotModel, support_margin
from tripod_scenario.sensors import ENCODERS

SLIP_FOOTING_M = 3e-3  # kept its footing: CoM inside the triangle and no foot slipped 3 mm

METRIC_DEFINITIONS: Mapping[str, str] = {
    "controller": "the law of the run (dhsmc, ismc, id)",
    "estimator": "what the controller acted on: ukf, raw (the sensors passed through), truth",
    "duration_s": "sim-time span of the true state (last − first sample), s",
    "base_xy_rmse_mm": "RMS over the run of e_xy = ‖(x_b, y_b)_true − (x_b, y_b)_d‖ (truth vs "
                       "the reference), mm",
    "base_xy_max_err_mm": "max of e_xy over the run, mm",
    "shock_peak_err_mm": "max of e_xy from shock_start_s to load_start_s (to shock_end_s if the "
                         "load starts first), mm",
    "load_mean_err_mm": "mean of e_xy from load_start_s to the end, mm",
    "arm_rmse_deg": "RMS of q_true − q_d over the three arm joints and the run, degrees",
    "settling_time_s": "time from shock_start_s until e_xy enters the band settle_band_mm "
                       "(default 1 mm) for good; 0 if it never leaves it, null if it is outside "
                       "at the end",
    "torque_tv_per_s": "total variation of the commanded torques, Σ_k Σ_j |τ_j(k) − τ_j(k−1)| "
                       "divided by their time span, N m/s",
    "torque_hf_power_nm2": "chattering as the power of the commanded torque above the cutoff "
                           "hf_cutoff_hz (default 50 Hz): Σ_j (1/T)∫ τ_hp,j(t)² dt, τ_hp,j the "
                           "part of joint j's torque above the cutoff (its Fourier components "
                           "over the run, after removing the line through its end points), "
                           "i.e. the high-pass energy per second, the averaged power of "
                           "Pérez-Ventura and Fridman (arXiv:1705.09711) of the torque's "
                           "high-frequency part; summed over the 12 joints, (N m)²",
    "torque_rms_nm": "RMS of the commanded torques over the 12 joints and the run, N m",
    "com_margin_min_mm": "min over the run of the signed distance of the true CoM's ground "
                         "projection to the nearest edge of the triangle of the true contact "
                         "points (RobotModel, support_margin; < 0: outside), mm",
    "foot_slip_max_mm": "max over feet and run of the horizontal distance the foot slid on the "
                        "ground, ‖Σ_k J_c(q̄_k)(q_true(k+1) − q_true(k))‖_xy (J_c the rolling "
                        "contact Jacobian of RobotModel, q̄_k the midpoint): the motion of the "
                        "foot's material point at the contact. Rolling, planned or not, moves no "
                        "such point: only sliding counts, whatever the base does, mm",
    "kept_footing": "true if the run reached its end without a divergence, with the CoM "
                    "margin > 0 and the foot slip < 3 mm throughout",
    "est_q_rmse": "RMS of q_est − q_true over the 12 actuated joints (the state the controller "
                  "acted on vs the truth, same stamps), rad; null without an estimator",
    "raw_q_rmse": "RMS of the encoder position − q_true, 12 joints, rad",
    "est_qd_rmse": "as est_q_rmse for the velocities, rad/s",
    "raw_qd_rmse": "as raw_q_rmse for the velocities, rad/s",
    "est_raw_q_ratio": "est_q_rmse / raw_q_rmse (< 1: the filter removes encoder noise)",
    "est_raw_qd_ratio": "est_qd_rmse / raw_qd_rmse",
    "est_base_xy_rmse_mm": "RMS of ‖(x_b, y_b)_est − (x_b, y_b)_true‖ over the run, mm (issue "
                           "14: without motion capture only the feet tell where the base is)",
    "latency_p50_ms": "median over commands of the log time of the command − the log time of "
                      "the encoder sample with the same stamp, ms (recordings only)",
    "latency_p99_ms": "99th percentile of the same latency, ms",
    "real_time_factor": "sim-time span / wall-time span of the run",
}


@dataclass(frozen=True)
class AnalysisConfig:
    settle_band_mm: float = 1.0   # band of the settling time
    # cutoff of the chattering power: 3 times the boundary layer's 100 1/s (16 Hz), so the
    # closed loop's own response (Λ = 25 rad/s, 4 Hz) and the square's minimum-jerk segments
    # (under 5 Hz) stay below it, and well under the 250 Hz Nyquist rate of the 2 ms commands,
    # where a discrete sliding mode chatters
    hf_cutoff_hz: float = 50.0

    def __post_init__(self):
        for name in ("settle_band_mm", "hf_cutoff_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                    not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class RunArrays:
    """One run as arrays, n true-state samples (stamps t [n]).

    q, qd [n, 18] true state; q_ref [n, 18] the reference at each sample (zero-order hold);
    tau_t [m], tau [m, 12] the commands; q_est, qd_est [n, 18] what the controller acted on
    (NaN rows where none, None without an estimator); enc_q, enc_qd [n, 12] the encoder
    samples (NaN where none, or None); latency_ms [k] or None; real_time_factor (NaN if
    unknown); scenario: shock_start_s, shock_end_s, load_start_s; diverged: "" or why.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    tau_t: np.ndarray
    tau: np.ndarray
    scenario: Mapping[str, float]
    controller: str = "unknown"
    estimator: str = "unknown"
    q_est: np.ndarray | None = None
    qd_est: np.ndarray | None = None
    enc_q: np.ndarray | None = None
    enc_qd: np.ndarray | None = None
    latency_ms: np.ndarray | None = None
    real_time_factor: float = math.nan
    diverged: str = ""
    extra: Mapping[str, object] = field(default_factory=dict)


def from_loop(log: Mapping[str, np.ndarray], scenario, *, controller: str, estimator: str,
              wall_s: float = math.nan, diverged: str = "") -> RunArrays:
    """A `ClosedLoop` log (its ``run()`` arrays) as RunArrays."""
    t = log["t"]
    has_est = estimator != "truth"
    z = log["z_enc"]
    return RunArrays(
        t=t, q=log["q"], qd=log["qd"], q_ref=log["q_ref"], tau_t=t, tau=log["tau"],
        scenario={k: float(getattr(scenario, k)) for k in
                  ("shock_start_s", "shock_end_s", "load_start_s")},
        controller=controller, estimator=estimator,
        q_est=log["q_est"] if has_est else None, qd_est=log["qd_est"] if has_est else None,
        enc_q=z[:, ENCODERS.slice("position")], enc_qd=z[:, ENCODERS.slice("velocity")],
        real_time_factor=(t[-1] - t[0]) / wall_s if len(t) > 1 and wall_s > 0 else math.nan,
        diverged=diverged)


def _rms(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)] if x.ndim == 1 else x[np.isfinite(x).all(axis=-1)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else math.nan


def settling_time(t: np.ndarray, err: np.ndarray, t_from: float, band: float) -> float:
    """Time from ``t_from`` until ``err`` is ≤ ``band`` for good (0: never outside after
    t_from; nan: outside at the end)."""
    after = t >= t_from
    t, err = t[after], err[after]
    if not t.size:
        return math.nan
    outside = np.flatnonzero(err > band)
    if not outside.size:
        return 0.0
    last = outside[-1]
    if last == len(t) - 1:
        return math.nan
    return float(t[last + 1] - t_from)


def high_frequency_power(t: np.ndarray, x: np.ndarray, cutoff_hz: float) -> float:
    r"""Power of ``x`` above ``cutoff_hz``, summed over its columns: Σ_j (1/T)∫ x_hp,j² dt.

    t [n] sample times (uniform: the command stamps of a lock-step run; irregular ones are
    first held on a uniform grid at their median spacing, as the drives hold a command); x
    [n] or [n, m]. Per column, the line through the first and last samples is removed, so
    that the periodic extension the discrete Fourier transform assumes has no jump (a jump
    would leak power ~1/f² into every band), then by Parseval

    .. math:: P = \frac{1}{N^2} \sum_{k:\,f_k > f_c} w_k |X_k|^2

    with the one-sided weights w_k = 2 (1 at the Nyquist bin): the mean square of the part of
    the signal above f_c, i.e. the high-pass energy per second, the averaged power of
    [PVF] restricted to the high frequencies. A sine of amplitude A above the cutoff gives
    A²/2, one below it 0; white noise of variance σ² sampled at f_s gives σ²(1 − 2f_c/f_s).
    Returns nan for fewer than 4 samples or a span of 0; 0 when the cutoff is at or above
    the Nyquist frequency.

    .. [PVF] Pérez-Ventura, Fridman: Is it reasonable to substitute discontinuous SMC by
       continuous HOSMC? arXiv:1705.09711.
    """
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] != t.shape[0]:
        raise ValueError(f"high_frequency_power: x must be [n] or [n, m] with n = len(t) = "
                         f"{t.shape[0]}, got shape {x.shape}")
    if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ValueError(f"cutoff_hz must be a finite number > 0, got {cutoff_hz!r}")
    keep = np.isfinite(t) & np.isfinite(x).all(axis=1)
    t, x = t[keep], x[keep]
    if t.size < 4 or not t[-1] > t[0]:
        return math.nan
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not np.allclose(steps, dt, rtol=1e-3, atol=0.0):  # hold on a uniform grid
        grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
        x = x[np.searchsorted(t, grid, side="right") - 1]
    n = x.shape[0]
    ramp = np.linspace(0.0, 1.0, n)[:, None]
    x = x - (x[0] + ramp * (x[-1] - x[0]))
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(n, d=dt)
    w = np.full(f.shape, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0  # the Nyquist bin has no mirror
    above = f > cutoff_hz
    return float((w[above, None] * np.abs(X[above]) ** 2).sum() / n ** 2)


def contact_points(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """[n, 3, 3] contact points of the rolling sphere feet at each q [n, 18]."""
    return np.array([robot.contact_points_fk(qi) for qi in np.atleast_2d(q)])


def com_path(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """[n, 3] whole-body CoM at each q [n, 18] (kinematics only)."""
    data = robot.make_data()
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        data.qpos[:] = qi
        mujoco.mj_kinematics(robot.mj, data)
        mujoco.mj_comPos(robot.mj, data)
        out[i] = robot.com(data)
    return out


def foot_slip(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """[n, 3] horizontal distance each foot slid since the first sample of the path q [n, 18].

    The contact material point moves by J_c q̇ dt (RobotModel.contact_jacobian: zero for a
    foot that rolls), so between two samples it moves J_c(q̄) Δq to second order; the sum
    is the sliding displacement. Positions only, so recordings and logs give the same."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    data = robot.make_data()
    moved = np.zeros((len(q), 3, 2))
    for k in range(1, len(q)):
        data.qpos[:] = 0.5 * (q[k - 1] + q[k])
        mujoco.mj_kinematics(robot.mj, data)
        mujoco.mj_comPos(robot.mj, data)
        step = robot.contact_jacobian(data) @ (q[k] - q[k - 1])
        moved[k] = moved[k - 1] + step.reshape(3, 3)[:, 0:2]
    return np.linalg.norm(moved, axis=2)


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and math.isfinite(a) and math.isfinite(b) else math.nan


def compute_metrics(run: RunArrays, robot: RobotModel, cfg: AnalysisConfig = AnalysisConfig()
                    ) -> dict:
    """The figures of `METRIC_DEFINITIONS` for one run (nan where undefined)."""
    sc = run.scenario
    t = run.t
    if not t.size:
        raise ValueError("no true-state sample in the run")
    e = np.linalg.norm(run.q[:, 0:2] - run.q_ref[:, 0:2], axis=1)
    shock_to = sc["load_start_s"] if sc["load_start_s"] > sc["shock_start_s"] else sc["shock_end_s"]
    shock = (t >= sc["shock_start_s"]) & (t < shock_to)
    load = t >= sc["load_start_s"]
    tau, span = run.tau, run.tau_t[-1] - run.tau_t[0] if len(run.tau_t) else 0.0
    c_true = contact_points(robot, run.q)
    margin = np.array([support_margin(c, p) for c, p in zip(com_path(robot, run.q), c_true)])
    slip = foot_slip(robot, run.q)
    est = {"est_q_rmse": math.nan, "est_qd_rmse": math.nan, "est_base_xy_rmse_mm": math.nan}
    if run.q_est is not None:
        est["est_q_rmse"] = _rms((run.q_est[:, ACTUATED] - run.q[:, ACTUATED]).ravel())
        est["est_qd_rmse"] = _rms((run.qd_est[:, ACTUATED] - run.qd[:, ACTUATED]).ravel())
        est["est_base_xy_rmse_mm"] = _rms(np.linalg.norm(
            run.q_est[:, 0:2] - run.q[:, 0:2], axis=1)) * 1e3
    raw = {"raw_q_rmse": math.nan, "raw_qd_rmse": math.nan}
    if run.enc_q is not None:
        raw["raw_q_rmse"] = _rms((run.enc_q - run.q[:, ACTUATED]).ravel())
        raw["raw_qd_rmse"] = _rms((run.enc_qd - run.qd[:, ACTUATED]).ravel())
    lat = run.latency_ms if run.latency_ms is not None else np.zeros(0)
    margin_min, slip_max = float(margin.min()), float(slip.max())
    m = {
        "controller": run.controller,
        "estimator": run.estimator,
        "duration_s": float(t[-1] - t[0]),
        "base_xy_rmse_mm": _rms(e) * 1e3,
        "base_xy_max_err_mm": float(e.max()) * 1e3,
        "shock_peak_err_mm": float(e[shock].max()) * 1e3 if shock.any() else math.nan,
        "load_mean_err_mm": float(e[load].mean()) * 1e3 if load.any() else math.nan,
        "arm_rmse_deg": math.degrees(_rms((run.q[:, ARM] - run.q_ref[:, ARM]).ravel())),
        "settling_time_s": settling_time(t, e, sc["shock_start_s"], cfg.settle_band_mm * 1e-3),
        "torque_tv_per_s": float(np.abs(np.diff(tau, axis=0)).sum() / span) if span > 0
        else math.nan,
        "torque_hf_power_nm2": high_frequency_power(run.tau_t, tau, cfg.hf_cutoff_hz)
        if len(run.tau_t) else math.nan,
        "torque_rms_nm": _rms(tau.ravel()),
        "com_margin_min_mm": margin_min * 1e3,
        "foot_slip_max_mm": slip_max * 1e3,
        "kept_footing": bool(not run.diverged and margin_min > 0 and slip_max < SLIP_FOOTING_M),
        **est, **raw,
        "est_raw_q_ratio": _ratio(est["est_q_rmse"], raw["raw_q_rmse"]),
        "est_raw_qd_ratio": _ratio(est["est_qd_rmse"], raw["raw_qd_rmse"]),
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else math.nan,
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else math.nan,
        "real_time_factor": float(run.real_time_factor),
    }
    return {**m, "samples": int(t.size), "diverged": run.diverged or "no", **run.extra}


def json_safe(metrics: dict) -> dict:
    """nan/inf -> None so that metrics.json is strict JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in metrics.items()}
