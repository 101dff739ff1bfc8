"""EstimatorConfig: every tunable of the UKF, read from ``config/estimator.yaml``.

Standard deviations are given per group of states and become diagonal matrices: Q per control
period (process noise of one prediction) and P0 at initialization, over the stance state of
`tripod_estimator.estimator` (DESIGN.md section 4). The measurement noise R is not written
here: it comes from the sensor specification (`tripod_scenario.SensorSpec`, the same object
the simulator samples its noise from, issue 19); an ``r_*`` value > 0 overrides it on purpose
(a robustness study of a mistuned filter).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from types import MappingProxyType
from typing import ClassVar, Mapping

import numpy as np

from tripod_common.params import load_config
from tripod_scenario import SensorSpec
from tripod_scenario.sensors import REGISTRY

SENSOR_OF = {s.name: s for s in REGISTRY}

NODE_KEY = "estimator_node"
FOOT_HEIGHT_MODES = ("auto", "learned", "held")


@dataclass(frozen=True)
class EstimatorConfig:
    # --- scaled sigma points [VdM]: 2n+1 = 67 points for the n = 33 stance state (73 for
    # the n = 36 of uneven ground, the foot heights learned) ---------------------------
    alpha: float = 0.5         # spread of the sigma points around the mean (0 < alpha <= 1)
    beta: float = 2.0          # prior knowledge of the distribution (2 is optimal for Gaussians)
    kappa: float = 0.0         # secondary scaling
    # --- Q: standard deviation of the process noise per control period ------------------
    q_base_position_m: float = 2.0e-6
    q_base_orientation_rad: float = 2.0e-5
    q_arm_rad: float = 2.0e-5
    q_foot_position_m: float = 2.0e-6        # the feet's slip (they stand, up to a slow creep)
    # a foot height, when learned: a random walk of its rolling on a slope, r ω tan(slope),
    # and its sinking into the soft contact as its load changes (`Estimator`)
    q_foot_height_m: float = 2.0e-6
    q_base_velocity_m_s: float = 1.0e-3
    q_base_rate_rad_s: float = 1.0e-2
    q_arm_velocity_rad_s: float = 2.0e-2
    # the unmodelled acceleration (a random walk per period): the paper's disturbance
    q_base_acceleration_m_s2: float = 0.015
    q_base_angular_acceleration_rad_s2: float = 0.15
    q_arm_acceleration_rad_s2: float = 0.15
    # --- measurement noise R: 0 takes the sensor specification's (config/noise.yaml) ------
    r_encoder_position_rad: float = 0.0
    r_encoder_velocity_rad_s: float = 0.0
    r_imu_orientation_rad: float = 0.0
    r_imu_gyro_rad_s: float = 0.0
    r_base_position_m: float = 0.0
    r_base_orientation_rad: float = 0.0
    use_imu: bool = True
    use_base_pose: bool = True       # motion capture, when the simulator has it enabled
    # --- initial covariance P0 (standard deviations) ------------------------------------
    p0_base_position_m: float = 0.02
    p0_base_orientation_rad: float = 0.05
    p0_arm_rad: float = 5.0e-3
    p0_foot_position_m: float = 2.0e-3
    # the start configuration's foot heights: the leg kinematics of one encoder sample
    # (1e-3 rad on hip pitch and knee: 0.17 mm) and the soft contact's sink (0.45 mm on the
    # nominal model, the plant's load unknown), together 0.5 mm
    p0_foot_height_m: float = 5.0e-4
    p0_base_velocity_m_s: float = 0.05
    p0_base_rate_rad_s: float = 0.1
    p0_arm_velocity_rad_s: float = 0.2
    p0_base_acceleration_m_s2: float = 1.0
    p0_base_angular_acceleration_rad_s2: float = 20.0
    p0_arm_acceleration_rad_s2: float = 20.0
    # --- robustness ---------------------------------------------------------------------
    gate_probability: float = 1.0e-6   # χ² false-rejection probability of the Mahalanobis gate
    gate_max_consecutive: int = 1      # rejections in a row treated as outliers; the next
    gate_max_inflation: float = 1.0e4  # one inflates P by d²/gate (at most this) and accepts
    consistency_window: int = 50       # encoder updates over which the NIS is averaged
    consistency_nis_factor: float = 3.0  # inconsistent: that average above this x its dof
    cholesky_jitter: float = 1.0e-12   # first jitter, relative to mean(diag P), grown ×100
    min_eigenvalue: float = 1.0e-14    # eigenvalue floor of the clipping fallback
    max_lag_s: float = 0.01            # an encoder sample further behind the sim clock is
    #                                    counted as lagging (/diagnostics lagging_samples), and
    #                                    filtered and answered all the same: its effort is the
    #                                    torque of its period (issue 24, tripod_estimator.stream);
    #                                    0: not counted
    predict_ahead: bool = True         # predict each period as soon as its command is known
    #                                    (the node follows /controller/effort_commands), kept
    #                                    when the plant applied that command: the same numbers,
    #                                    only the updates left between a sample and its estimate
    enabled: bool = True               # False: the node passes raw measurements through
    # --- the feet's heights (issue 28; DESIGN.md section 4: on uneven ground the feet become
    # 3-D landmarks) -----------------------------------------------------------------------
    foot_heights: str = "auto"         # learned (3 more states) | held at the start
    #                                    configuration's | auto: learned when the start
    #                                    configuration puts the feet on grounds further apart
    #                                    than foot_height_tolerance_m, else held (flat ground:
    #                                    the 33-state filter, bit for bit)
    foot_height_tolerance_m: float = 1.0e-3

    def __post_init__(self):
        def bad(name, rule):
            raise ValueError(f"{name}: must be {rule}, got {getattr(self, name)!r}")

        if not 0.0 < self.alpha <= 1.0:
            bad("alpha", "in (0, 1]")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            bad("beta", "a finite number >= 0")
        if not (np.isfinite(self.kappa) and 33 + self.kappa > 0):
            bad("kappa", "finite with n + kappa > 0 (n = 33)")
        if self.foot_heights not in FOOT_HEIGHT_MODES:
            bad("foot_heights", f"one of {FOOT_HEIGHT_MODES}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool" and not isinstance(v, bool):
                bad(f.name, "a bool")
            if f.type == "int" and (not isinstance(v, int) or isinstance(v, bool)):
                bad(f.name, "an int")
            if f.type != "float":
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                bad(f.name, "a finite number")
            if f.name.startswith("r_"):
                if v < 0:
                    bad(f.name, ">= 0 (0: the sensor specification's)")
            elif f.name == "max_lag_s":
                if v < 0:
                    bad(f.name, ">= 0 (0: not counted)")
            elif v <= 0 and f.name not in ("beta", "kappa"):
                bad(f.name, "> 0")
        if not 0.0 < self.gate_probability < 1.0:
            bad("gate_probability", "in (0, 1)")
        if not self.consistency_nis_factor > 1.0:
            bad("consistency_nis_factor", "> 1 (1 is the average of a consistent filter)")
        if self.gate_max_consecutive < 1:
            bad("gate_max_consecutive", ">= 1")
        if self.consistency_window < 1:
            bad("consistency_window", ">= 1")

    # --- derived matrices ----------------------------------------------------------------
    def _diag(self, prefix: str, foot_heights: bool) -> np.ndarray:
        g = lambda name: getattr(self, prefix + name)  # noqa: E731
        std = np.concatenate([
            np.full(3, g("base_position_m")), np.full(3, g("base_orientation_rad")),
            np.full(3, g("arm_rad")), np.full(6, g("foot_position_m")),
            np.full(3, g("base_velocity_m_s")), np.full(3, g("base_rate_rad_s")),
            np.full(3, g("arm_velocity_rad_s")),
            np.full(3, g("base_acceleration_m_s2")),
            np.full(3, g("base_angular_acceleration_rad_s2")),
            np.full(3, g("arm_acceleration_rad_s2")),
            np.full(3 if foot_heights else 0, g("foot_height_m"))])
        return np.diag(std ** 2)

    def Q(self, foot_heights: bool = False) -> np.ndarray:
        """[33x33] process noise covariance of one control period (stance state layout);
        [36x36] with the foot heights learned (``foot_heights``, their rows last)."""
        return self._diag("q_", foot_heights)

    def P0(self, foot_heights: bool = False) -> np.ndarray:
        """[33x33] initial covariance ([36x36] with the foot heights)."""
        return self._diag("p0_", foot_heights)

    def noise(self, sensors: SensorSpec) -> "MeasurementNoise":
        """Standard deviations of every measurement the filter models: the sensor
        specification's (`MeasurementNoise.OF`: the registry's sensor and field), or this
        config's override ``r_<name>`` where it is > 0."""
        values = {}
        for name, (sensor, field_name) in MeasurementNoise.OF.items():
            override = getattr(self, "r_" + name)
            values[name] = override if override > 0 else SENSOR_OF[sensor].std(sensors,
                                                                               field_name)
        return MeasurementNoise(**values)

    # --- parameter files -------------------------------------------------------------------
    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorConfig":
        """From the flat parameters; unknown names and broken rules raise ValueError."""
        return load_config(d, NODE_KEY, {"": cls})[""]

    @classmethod
    def from_yaml(cls, path) -> "EstimatorConfig":
        """Read the estimator_node parameters of a ROS 2 parameter file."""
        return load_config(path, NODE_KEY, {"": cls}, ignore_unknown=True)[""]


# What changes while the filter runs (issue 30): Q and the R overrides, taken by
# `Estimator.retune_noise`; the rest shapes the filter (sigma points, gates) or its start.
NOISE_PARAMETERS = frozenset(f.name for f in fields(EstimatorConfig)
                             if f.name.startswith(("q_", "r_")))


def live_noise(enabled: bool) -> tuple[frozenset[str], str]:
    """(the parameters live in estimator_node, what its refusals say is live): Q and R,
    taken at the next sample; none with the filter disabled."""
    if not enabled:
        return frozenset(), "the UKF is disabled: nothing is live"
    return NOISE_PARAMETERS, "live: the noise q_*, r_*"


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations R is built from (one sample of each sensor): those of the fields
    of the registry's sensors that the measurement models read (`OF`; the IMU's
    accelerometer is not: `Estimator.update_imu`), each overridden by ``r_<name>``."""

    encoder_position_rad: float
    encoder_velocity_rad_s: float
    imu_orientation_rad: float
    imu_gyro_rad_s: float
    base_position_m: float
    base_orientation_rad: float

    # each one's (sensor, field) of the registry (tripod_scenario.sensors), in its order
    OF: ClassVar[Mapping[str, tuple[str, str]]] = MappingProxyType({
        "encoder_position_rad": ("encoders", "position"),
        "encoder_velocity_rad_s": ("encoders", "velocity"),
        "imu_orientation_rad": ("imu", "orientation"),
        "imu_gyro_rad_s": ("imu", "angular_velocity"),
        "base_position_m": ("base_pose", "position"),
        "base_orientation_rad": ("base_pose", "orientation")})

    def __post_init__(self):
        for f in fields(self):
            if not getattr(self, f.name) > 0:
                raise ValueError(f"measurement noise {f.name} must be > 0 (a filter cannot "
                                 f"trust a sensor exactly), got {getattr(self, f.name)!r}")

    @staticmethod
    def dof(sensor: str) -> int:
        """The dimension of ``sensor``'s measurement as the filter models it: its modelled
        fields' noise sizes (a rotation: 3), the degrees of freedom of its gate."""
        return sum(SENSOR_OF[s].field(f).noise_size for s, f in MeasurementNoise.OF.values()
                   if s == sensor)

    def std(self, sensor: str) -> np.ndarray:
        """[dof] the standard deviation of each entry of ``sensor``'s modelled measurement,
        field by field (R's diagonal where R does not depend on the state: the encoders)."""
        return np.concatenate([np.full(SENSOR_OF[s].field(f).noise_size, getattr(self, name),
                                       dtype=np.float64)
                               for name, (s, f) in self.OF.items() if s == sensor])
