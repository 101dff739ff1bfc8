"""EstimatorConfig: every tunable of the UKF, read from ``config/estimator.yaml``.

Standard deviations are given per group of coordinates (base position, base orientation,
actuated joints) and become diagonal matrices: Q per control period (process noise of one
prediction), R per sample (measurement noise), P0 at initialization. DESIGN.md section 4.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from tripod_msgs_py.params import load_config

NODE_KEY = "estimator_node"


@dataclass(frozen=True)
class EstimatorConfig:
    # --- scaled sigma points [VdM]: 2n+1 = 73 points for n = 36 -------------------------
    alpha: float = 0.5         # spread of the sigma points around the mean (0 < alpha <= 1)
    beta: float = 2.0          # prior knowledge of the distribution (2 is optimal for Gaussians)
    kappa: float = 0.0         # secondary scaling
    # --- process model ---------------------------------------------------------------
    control_period_s: float = 0.002   # one prediction = one control period
    prediction_substeps: int = 1      # MuJoCo steps per prediction (1: one 2 ms step)
    prediction_noslip_iterations: int = 0  # the plant uses 2; 0 costs a third less
    prediction_euler: bool = True      # explicit Euler instead of implicitfast
    prediction_threads: int = 2       # MuJoCo rollout threads over the sigma points
    # Q: standard deviation of the process noise per control period
    q_base_position_m: float = 2.0e-6
    q_base_orientation_rad: float = 2.0e-5
    q_joint_rad: float = 2.0e-5
    q_base_velocity_m_s: float = 1.0e-3
    q_base_rate_rad_s: float = 1.0e-2
    q_joint_velocity_rad_s: float = 2.0e-2
    # --- disturbance estimate on the actuated joints: a random walk d (12) estimated from
    # the joint-velocity innovation beside the UKF (two-stage filter; Estimator docstring)
    disturbance_enabled: bool = True
    q_disturbance_nm: float = 0.005   # random-walk std of d per control period
    p0_disturbance_nm: float = 0.1    # initial std of d
    disturbance_max_nm: float = 10.0  # |d̂| bound per joint
    # --- measurement noise R (matches config/noise.yaml) ------------------------------
    r_encoder_position_rad: float = 1.0e-3
    r_encoder_velocity_rad_s: float = 0.1
    r_imu_orientation_rad: float = 0.01
    r_imu_gyro_rad_s: float = 0.005
    r_base_position_m: float = 1.0e-3
    r_base_orientation_rad: float = 5.0e-3
    use_imu: bool = True
    use_base_pose: bool = True
    # --- initial covariance P0 (standard deviations) ----------------------------------
    p0_base_position_m: float = 0.02
    p0_base_orientation_rad: float = 0.05
    p0_joint_rad: float = 5.0e-3
    p0_base_velocity_m_s: float = 0.05
    p0_base_rate_rad_s: float = 0.1
    p0_joint_velocity_rad_s: float = 0.2
    # --- robustness -------------------------------------------------------------------
    gate_probability: float = 1.0e-6   # χ² false-rejection probability of the Mahalanobis gate
    gate_max_consecutive: int = 1      # rejections in a row treated as outliers; the next
    gate_max_inflation: float = 1.0e4  # one inflates P by d²/gate (at most this) and accepts
    cholesky_jitter: float = 1.0e-12   # first jitter, relative to mean(diag P), grown ×100
    min_eigenvalue: float = 1.0e-14    # eigenvalue floor of the clipping fallback
    enabled: bool = True               # False: the node passes raw measurements through

    def __post_init__(self):
        def bad(name, rule):
            raise ValueError(f"{name}: must be {rule}, got {getattr(self, name)!r}")

        if not 0.0 < self.alpha <= 1.0:
            bad("alpha", "in (0, 1]")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            bad("beta", "a finite number >= 0")
        if not (np.isfinite(self.kappa) and 36 + self.kappa > 0):
            bad("kappa", "finite with n + kappa > 0 (n = 36)")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith(("q_", "r_", "p0_")) or f.name in (
                    "control_period_s", "cholesky_jitter", "min_eigenvalue",
                    "gate_max_inflation"):
                if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                    bad(f.name, "a finite number > 0")
            if f.type in ("bool",) and not isinstance(v, bool):
                bad(f.name, "a bool")
            if f.type in ("int",) and (not isinstance(v, int) or isinstance(v, bool)):
                bad(f.name, "an int")
        if self.prediction_substeps < 1:
            bad("prediction_substeps", ">= 1")
        if self.prediction_noslip_iterations < 0:
            bad("prediction_noslip_iterations", ">= 0")
        if self.prediction_threads < 0:
            bad("prediction_threads", ">= 0 (0: the calling thread)")
        if not (np.isfinite(self.disturbance_max_nm) and self.disturbance_max_nm >= 0):
            bad("disturbance_max_nm", "a finite number >= 0")
        if not 0.0 < self.gate_probability < 1.0:
            bad("gate_probability", "in (0, 1)")
        if self.gate_max_consecutive < 1:
            bad("gate_max_consecutive", ">= 1")

    # --- derived matrices ----------------------------------------------------------------
    def _diag36(self, base_pos, base_ang, joint, base_vel, base_rate, joint_vel) -> np.ndarray:
        std = np.concatenate([np.full(3, base_pos), np.full(3, base_ang), np.full(12, joint),
                              np.full(3, base_vel), np.full(3, base_rate), np.full(12, joint_vel)])
        return np.diag(std ** 2)

    def Q(self) -> np.ndarray:
        """[36x36] process noise covariance of one control period."""
        return self._diag36(self.q_base_position_m, self.q_base_orientation_rad, self.q_joint_rad,
                            self.q_base_velocity_m_s, self.q_base_rate_rad_s,
                            self.q_joint_velocity_rad_s)

    def P0(self) -> np.ndarray:
        """[36x36] initial covariance."""
        return self._diag36(self.p0_base_position_m, self.p0_base_orientation_rad,
                            self.p0_joint_rad, self.p0_base_velocity_m_s,
                            self.p0_base_rate_rad_s, self.p0_joint_velocity_rad_s)

    def R_encoders(self) -> np.ndarray:
        """[24x24] encoder noise (positions, then velocities)."""
        return np.diag(np.repeat([self.r_encoder_position_rad, self.r_encoder_velocity_rad_s],
                                 12) ** 2)

    # --- parameter files -------------------------------------------------------------------
    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorConfig":
        """From the flat parameters; unknown names and broken rules raise ValueError."""
        return load_config(d, NODE_KEY, {"": cls})[""]

    @classmethod
    def from_yaml(cls, path) -> "EstimatorConfig":
        """Read the estimator_node parameters (and ``/**``) of a ROS 2 parameter file."""
        return load_config(path, NODE_KEY, {"": cls})[""]
