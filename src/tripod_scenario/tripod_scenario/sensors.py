"""The sensor specification: rates and noise of the encoders, the IMU and the base pose sensor.

One source of truth (issue 19): the simulator samples its noise from it (tripod_sim.sensors)
and the estimator takes its measurement noise R from it, so changing a sensor cannot leave the
filter mistuned. A deliberate mismatch stays possible as an explicit estimator override.

Read from ``config/noise.yaml`` (``/**: ros__parameters: sensors: ...``), which every node
gets. Each sensor adds Gaussian white noise of the given standard deviation at each sample,
plus a constant bias drawn once per axis from N(0, bias_std²) with the run's seed.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from tripod_common.params import finite_nonnegative, finite_positive, load_config

SECTION = "sensors"  # /**: ros__parameters: sensors: {...}


@dataclass(frozen=True)
class EncoderNoise:
    """Joint encoders of the 12 actuated joints (position and velocity)."""

    rate_hz: float = 500.0
    position_std_rad: float = 1.0e-3
    velocity_std_rad_s: float = 0.1
    position_bias_std_rad: float = 0.0  # constant per-joint offset, drawn once
    velocity_bias_std_rad_s: float = 0.0

    def __post_init__(self):
        finite_positive("encoders.rate_hz", self.rate_hz)
        for f in fields(self)[1:]:
            finite_nonnegative(f"encoders.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class ImuNoise:
    """IMU on the base (site ``imu``): orientation, angular velocity, specific force."""

    rate_hz: float = 250.0
    orientation_std_rad: float = 0.01
    gyro_std_rad_s: float = 0.005
    accel_std_m_s2: float = 0.05
    orientation_bias_std_rad: float = 0.0
    gyro_bias_std_rad_s: float = 0.0
    accel_bias_std_m_s2: float = 0.0

    def __post_init__(self):
        finite_positive("imu.rate_hz", self.rate_hz)
        for f in fields(self)[1:]:
            finite_nonnegative(f"imu.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class BasePoseNoise:
    """Optional base pose sensor (motion capture): position and orientation of the base."""

    enabled: bool = True
    rate_hz: float = 100.0
    position_std_m: float = 1.0e-3
    orientation_std_rad: float = 5.0e-3
    position_bias_std_m: float = 0.0
    orientation_bias_std_rad: float = 0.0

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ValueError(f"base_pose.enabled: must be a bool, got {self.enabled!r}")
        finite_positive("base_pose.rate_hz", self.rate_hz)
        for f in fields(self)[2:]:
            finite_nonnegative(f"base_pose.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class SensorSpec:
    """All sensors of the robot (the seed of the noise generator is the simulator's)."""

    encoders: EncoderNoise = field(default_factory=EncoderNoise)
    imu: ImuNoise = field(default_factory=ImuNoise)
    base_pose: BasePoseNoise = field(default_factory=BasePoseNoise)

    @classmethod
    def from_dict(cls, d: dict) -> "SensorSpec":
        """From the ``sensors`` mapping of a parameter file; unknown keys raise ValueError."""
        return load_config({SECTION: d}, "/**", {SECTION: cls})[SECTION]

    @classmethod
    def from_yaml(cls, path) -> "SensorSpec":
        """Read the shared ``sensors.*`` parameters of a ROS 2 parameter file."""
        return load_config(path, "/**", {SECTION: cls}, ignore_unknown=True)[SECTION]

    def with_encoder_noise_scale(self, k: float) -> "SensorSpec":
        """The same sensors with the encoders' white noise k times larger (issue 19)."""
        finite_positive("encoder noise scale", k)
        e = self.encoders
        return replace(self, encoders=replace(e, position_std_rad=k * e.position_std_rad,
                                              velocity_std_rad_s=k * e.velocity_std_rad_s))

    def without_base_pose(self) -> "SensorSpec":
        """Encoders and IMU only: the robot's own sensors (issue 14)."""
        return replace(self, base_pose=replace(self.base_pose, enabled=False))
