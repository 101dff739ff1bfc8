"""The tripod's state estimator: a UKF on x = [q; q̇] (36) with the contact dynamics as model.

``Estimator(robot_nominal, config)`` owns a `BatchedUKF`; each control period call
``predict(tau)`` with the torque that was applied, then the update of every sensor that has a
new sample (``update_encoders``, ``update_imu``, ``update_base_pose``; different rates are
fine). DESIGN.md section 4, issue 4.

Nothing here raises on bad numbers or logs: a non-finite measurement, a gated innovation, a
covariance that lost definiteness or a diverged sigma point are counted in ``status`` and
described in the returned info; x and P stay finite (on failure P is reset to P0).
Wrong shapes raise ValueError (a programming error, not a bad sample).

The paper's disturbance (a shock, then a constant load on a hip joint) is not in the nominal
model and moves a joint by up to 0.3 rad/s per period, three times the encoder velocity noise;
so beside the UKF a second stage estimates a joint-force disturbance d (random walk) from the
velocity innovations, and the process model applies d̂. The UKF state stays x = [q; q̇].

References
----------
.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
.. [FRI] B. Friedland, Treatment of bias in recursive filtering, IEEE TAC 14(4), 1969.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from scipy.stats import chi2

from tripod_description import NQ, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.process_model import ContactDynamicsModel
from tripod_estimator.robust import CholeskyPath, symmetrize
from tripod_estimator.rotations import body_rates, orientation_noise_in_rpy, rpy_from_quat
from tripod_estimator.ukf import BatchedUKF, CovarianceFailure, RobustSigmaPoints

NX = 2 * NQ  # 36


class Sx(IntEnum):
    """Estimator state layout: x = [q (18); q̇ (18)], q as DESIGN.md section 2."""
    BASE_X = 0
    BASE_ROLL = 3
    JOINTS = 6
    BASE_VX = 18
    BASE_ROLL_RATE = 21
    JOINT_RATES = 24


ENCODER_IDX = np.r_[Sx.JOINTS:NQ, Sx.JOINT_RATES:NX]  # z_enc = x[ENCODER_IDX] + v
BASE_POSE_IDX = np.arange(0, 6)
_POSE_WRAP = np.r_[np.zeros(3, bool), np.ones(3, bool)]
_IMU_WRAP = np.r_[np.ones(3, bool), np.zeros(3, bool)]
SENSORS = ("encoders", "imu", "base_pose")


@dataclass(frozen=True)
class UpdateInfo:
    """What one measurement update did. d2 = yᵀS⁻¹y (NaN if not computed)."""
    sensor: str
    accepted: bool
    gated: bool
    d2: float
    gate_d2: float
    reason: str = ""              # "", "gated", "non-finite measurement", "disabled", ...
    covariance_reset: bool = False


@dataclass(frozen=True)
class PredictInfo:
    ok: bool
    failed_sigma_points: int = 0
    cholesky: CholeskyPath = CholeskyPath.PLAIN
    covariance_reset: bool = False


@dataclass
class EstimatorStatus:
    """Running counters (the core reports, the node logs)."""
    predictions: int = 0
    updates: dict = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    gated: dict = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    non_finite_measurements: int = 0
    cholesky_jitter: int = 0
    cholesky_clipped: int = 0
    sigma_point_failures: int = 0
    process_failures: int = 0
    covariance_resets: int = 0
    gate_recoveries: int = 0
    last_event: str = ""


def _check(name: str, a, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


class Estimator:
    """UKF of issue 4 on the nominal robot. ``close()`` (or ``with``) stops its threads."""

    def __init__(self, robot_nominal: RobotModel, config: EstimatorConfig | None = None, *,
                 q0=None, qd0=None):
        self.config = cfg = config if config is not None else EstimatorConfig()
        self.robot = robot_nominal
        self.model = ContactDynamicsModel(
            robot_nominal, period_s=cfg.control_period_s, substeps=cfg.prediction_substeps,
            noslip_iterations=cfg.prediction_noslip_iterations,
            euler=cfg.prediction_euler, threads=cfg.prediction_threads)
        points = RobustSigmaPoints(NX, cfg.alpha, cfg.beta, cfg.kappa,
                                   jitter=cfg.cholesky_jitter, min_eigenvalue=cfg.min_eigenvalue)
        self.ukf = BatchedUKF(NX, cfg.control_period_s, points, self.model.propagate)
        self.ukf.Q = cfg.Q()
        self._P0 = cfg.P0()
        self._R_enc = cfg.R_encoders()
        self._gate = {"encoders": chi2.isf(cfg.gate_probability, 24),
                      "imu": chi2.isf(cfg.gate_probability, 6),
                      "base_pose": chi2.isf(cfg.gate_probability, 6)}
        self._consecutive = dict.fromkeys(SENSORS, 0)
        self._tau = np.zeros(12)
        self.status = EstimatorStatus()
        q0 = robot_nominal.stance_q() if q0 is None else q0
        self.initialize(q0, np.zeros(NQ) if qd0 is None else qd0)

    # --- state ---------------------------------------------------------------------------
    def initialize(self, q, qd, P0=None) -> None:
        """Set x = [q; q̇] and P = P0 (default: the config's)."""
        self.ukf.x = np.concatenate([_check("q", q, NQ), _check("qd", qd, NQ)])
        P0 = self._P0 if P0 is None else np.asarray(P0, dtype=np.float64)
        if P0.shape != (NX, NX):
            raise ValueError(f"P0: expected shape ({NX}, {NX}), got {P0.shape}")
        self.ukf.P = symmetrize(P0)
        self._x_good = self.ukf.x.copy()
        self._consecutive = dict.fromkeys(SENSORS, 0)
        self.d_hat = np.zeros(NQ)
        self.P_d = np.eye(12) * self.config.p0_disturbance_nm ** 2
        # how the joint velocities respond to a joint force over one period, at the initial
        # state: Δq̇ ≈ A d T (its 3 near-zero modes are the feet's internal forces)
        self._H_d = self.model.force_response(self.ukf.x, np.zeros(12)) * \
            self.config.control_period_s

    @property
    def x(self) -> np.ndarray:
        return self.ukf.x.copy()

    @property
    def P(self) -> np.ndarray:
        return self.ukf.P.copy()

    @P.setter
    def P(self, P) -> None:
        P = np.asarray(P, dtype=np.float64)
        if P.shape != (NX, NX):
            raise ValueError(f"P: expected shape ({NX}, {NX}), got {P.shape}")
        self.ukf.P = P.copy()

    @property
    def q(self) -> np.ndarray:
        return self.ukf.x[:NQ].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.ukf.x[NQ:].copy()

    @property
    def disturbance(self) -> np.ndarray:
        """[18] the estimated generalized disturbance force d̂ (nonzero on the 12 joints)."""
        return self.d_hat.copy()

    @property
    def std(self) -> np.ndarray:
        """[36] square roots of the diagonal of P."""
        return np.sqrt(np.maximum(np.diag(self.ukf.P), 0.0))

    def close(self) -> None:
        self.model.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- failure handling ----------------------------------------------------------------
    def _reset_covariance(self, why: str) -> None:
        if not np.isfinite(self.ukf.x).all():
            self.ukf.x = self._x_good.copy()
        self.ukf.P = self._P0.copy()
        self.status.covariance_resets += 1
        self.status.last_event = f"covariance reset: {why}"

    def _healthy(self) -> bool:
        x, P = self.ukf.x, self.ukf.P
        return bool(np.isfinite(x).all() and np.isfinite(P).all() and (np.diag(P) > 0).all())

    def _count_path(self) -> CholeskyPath:
        path = self.ukf.points_fn.last_path
        if path == CholeskyPath.JITTER:
            self.status.cholesky_jitter += 1
        elif path == CholeskyPath.CLIPPED:
            self.status.cholesky_clipped += 1
        return path

    # --- prediction ----------------------------------------------------------------------
    def predict(self, tau) -> PredictInfo:
        """One control period under the applied torque τ [12] (ZOH) and the estimated
        disturbance d̂, eq. (1) [GEA] with the foot contacts."""
        tau = _check("tau", tau, 12)
        self.status.predictions += 1
        reset = False
        x_before, P_before = self.ukf.x.copy(), self.ukf.P.copy()
        n_bad = 0

        def fx_batch(sig):
            nonlocal n_bad
            Y = self.model.propagate(sig, tau, self.d_hat)
            bad = ~np.isfinite(Y).all(axis=1)
            n_bad = int(bad.sum())
            if n_bad and not bad[0]:
                # a diverged point follows the mean's motion (first-order: ∂f/∂x ≈ I)
                Y[bad] = Y[0] + (sig[bad] - sig[0])
            return Y

        self.ukf.fx_batch = fx_batch
        if self.config.disturbance_enabled:
            self.P_d = self.P_d + np.eye(12) * self.config.q_disturbance_nm ** 2
        try:
            self.ukf.predict()
        except CovarianceFailure:
            self._reset_covariance("non-finite covariance in predict")
            self.ukf.x, reset = x_before, True
        path = self._count_path()
        if n_bad:
            self.status.sigma_point_failures += n_bad
            self.status.last_event = f"{n_bad} sigma points diverged"
        if not self._healthy() or (n_bad and n_bad == len(self.ukf.Wm)):
            # no usable prediction: keep the state, grow the covariance by Q
            self.status.process_failures += 1
            self.ukf.x, self.ukf.P = x_before, symmetrize(P_before + self.ukf.Q)
            if not self._healthy():
                self._reset_covariance("process model failure")
                reset = True
            return PredictInfo(ok=False, failed_sigma_points=n_bad, cholesky=path,
                               covariance_reset=reset)
        self._x_good = self.ukf.x.copy()
        return PredictInfo(ok=True, failed_sigma_points=n_bad, cholesky=path,
                           covariance_reset=reset)

    # --- updates ---------------------------------------------------------------------------
    def _update(self, sensor: str, z: np.ndarray, apply) -> UpdateInfo:
        gate = float(self._gate[sensor])
        if not np.isfinite(z).all():
            self.status.non_finite_measurements += 1
            return UpdateInfo(sensor, False, False, float("nan"), gate, "non-finite measurement")
        x_before, P_before = self.ukf.x.copy(), self.ukf.P.copy()
        reset = False
        try:
            applied, d2 = apply(gate)
            self._count_path()
            if not applied and self._consecutive[sensor] + 1 > self.config.gate_max_consecutive:
                # Rejected again: not an outlier but a model that lost track (an unmodelled
                # disturbance). Fading memory: scale P by d²/gate so that this innovation sits
                # on the gate, then accept it (bounded by the reset to P0).
                self.ukf.P = self.ukf.P * min(d2 / gate, self.config.gate_max_inflation)
                self.status.gate_recoveries += 1
                self.status.last_event = f"{sensor}: covariance inflated, d2={d2:.1f}"
                reset = True
                applied, _ = apply(np.inf)
        except CovarianceFailure:
            self._reset_covariance(f"non-finite covariance in {sensor} update")
            self.ukf.x = x_before
            return UpdateInfo(sensor, False, False, float("nan"), gate, "covariance failure", True)
        if not self._healthy():
            self.ukf.x, self.ukf.P = x_before, P_before
            self._reset_covariance(f"{sensor} update produced a non-finite state")
            return UpdateInfo(sensor, False, False, d2, gate, "numerical failure", True)
        if applied:
            self._consecutive[sensor] = 0
            self.status.updates[sensor] += 1
            self._x_good = self.ukf.x.copy()
            return UpdateInfo(sensor, True, False, d2, gate, "", reset)
        self._consecutive[sensor] += 1
        self.status.gated[sensor] += 1
        self.status.last_event = f"{sensor} gated: d2={d2:.1f} > {gate:.1f}"
        return UpdateInfo(sensor, False, True, d2, gate, "gated", reset)

    def update_encoders(self, z) -> UpdateInfo:
        """z [24] = [q_act (12), q̇_act (12)]: linear in x, so the exact Kalman update.

        Then the disturbance observer: the correction Δq̇ of the joint velocities is what the
        model missed over one period, Δq̇ ≈ A d T with A the joints' force response; so
        d̂ += γ A⁺ Δq̇ / T (an integral action: d̂ settles where the mean correction is zero).
        """
        z = _check("encoders z", z, 24)
        cfg = self.config
        nu = z[12:] - self.ukf.x[Sx.JOINT_RATES:]  # velocity innovation before the update
        S_vv = self.ukf.P[Sx.JOINT_RATES:, Sx.JOINT_RATES:] + self._R_enc[12:, 12:]
        info = self._update("encoders", z, lambda gate: self.ukf.update_linear(
            z, ENCODER_IDX, self._R_enc, gate_d2=gate))
        if cfg.disturbance_enabled and info.accepted:
            self._update_disturbance(nu, S_vv, inflate=info.covariance_reset)
        return info

    def _update_disturbance(self, nu, S_vv, *, inflate: bool) -> None:
        """Kalman update of d̂ from ν = q̇_meas − q̇⁻ ≈ H_d (d − d̂) + noise, H_d = A T.

        The second stage of a two-stage (bias) filter [FRI]: d is a random walk that the
        process model takes as a generalized force; ν's covariance is the UKF's S_vv.
        After a gated run (``inflate``) P_d is reset to P0_d so that d̂ follows a step.
        """
        cfg = self.config
        if inflate:
            self.P_d = np.eye(12) * cfg.p0_disturbance_nm ** 2
        H = self._H_d
        PHt = self.P_d @ H.T
        S = symmetrize(H @ PHt + S_vv)
        try:
            K = np.linalg.solve(S, PHt.T).T
        except np.linalg.LinAlgError:
            return
        d = self.d_hat[Sx.JOINTS:] + K @ nu
        P_d = symmetrize((np.eye(12) - K @ H) @ self.P_d)
        if np.isfinite(d).all() and np.isfinite(P_d).all():
            lim = cfg.disturbance_max_nm
            self.d_hat[Sx.JOINTS:] = np.clip(d, -lim, lim)
            self.P_d = P_d

    def update_imu(self, z) -> UpdateInfo:
        """z [10] = [quaternion w,x,y,z, gyro (3, base frame), accelerometer (3)].

        Uses orientation (as roll, pitch, yaw) and angular velocity ω_b = E_b(rpy)·(d rpy/dt),
        an unscented update. The accelerometer is not used: it depends on q̈, which is not in
        the state, and the tilt it would tell is measured directly by the orientation.
        """
        z = _check("imu z", z, 10)
        cfg = self.config
        if not cfg.use_imu:
            return UpdateInfo("imu", False, False, float("nan"), float(self._gate["imu"]),
                              "disabled")
        zr = np.concatenate([rpy_from_quat(z[:4]), z[4:7]])
        R = np.zeros((6, 6))
        R[:3, :3] = orientation_noise_in_rpy(self.ukf.x[3:6], cfg.r_imu_orientation_rad)
        R[3:, 3:] = np.eye(3) * cfg.r_imu_gyro_rad_s ** 2

        def hx(sig):
            rpy = sig[:, Sx.BASE_ROLL:Sx.BASE_ROLL + 3]
            w = body_rates(rpy, sig[:, Sx.BASE_ROLL_RATE:Sx.BASE_ROLL_RATE + 3])
            return np.hstack([rpy, w])

        return self._update("imu", zr, lambda gate: self.ukf.update_sigma(
            zr, hx, R, gate_d2=gate, wrap=_IMU_WRAP))

    def update_base_pose(self, z) -> UpdateInfo:
        """z [7] = [position (3), quaternion w,x,y,z]: linear in x after quaternion -> rpy."""
        z = _check("base_pose z", z, 7)
        cfg = self.config
        if not cfg.use_base_pose:
            return UpdateInfo("base_pose", False, False, float("nan"),
                              float(self._gate["base_pose"]), "disabled")
        zr = np.concatenate([z[:3], rpy_from_quat(z[3:7])])
        R = np.zeros((6, 6))
        R[:3, :3] = np.eye(3) * cfg.r_base_position_m ** 2
        R[3:, 3:] = orientation_noise_in_rpy(self.ukf.x[3:6], cfg.r_base_orientation_rad)
        return self._update("base_pose", zr, lambda gate: self.ukf.update_linear(
            zr, BASE_POSE_IDX, R, gate_d2=gate, wrap=_POSE_WRAP))

    def step(self, tau, measurements) -> list[UpdateInfo]:
        """predict(tau), then every sensor present in ``measurements`` (fields may be None)."""
        self.predict(tau)
        infos = []
        for name, fn in (("encoders", self.update_encoders), ("imu", self.update_imu),
                         ("base_pose", self.update_base_pose)):
            z = getattr(measurements, name, None)
            if z is not None:
                infos.append(fn(z))
        return infos
