"""The sensor specification: rates and noise of the encoders, the IMU and the base pose sensor.

One source of truth (issue 19): the simulator samples its noise from it (tripod_sim.sensors)
and the estimator takes its measurement noise R from it, so changing a sensor cannot leave the
filter mistuned. A deliberate mismatch stays possible as an explicit estimator override.

Read from ``config/noise.yaml`` (``/**: ros__parameters: sensors: ...``), which every node
gets. Each sensor adds Gaussian white noise of the given standard deviation at each sample,
plus a constant bias drawn once per axis from N(0, bias_std²) with the run's seed.
"""
from __future__ import annotations

import operator
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

from tripod_common.params import finite_nonnegative, finite_positive, load_config

SECTION = "sensors"  # /**: ros__parameters: sensors: {...}


# --- the sensor registry (issue 30, STYLE.md 16): each sensor's sample layout, defined once ---
@dataclass(frozen=True)
class Field:
    """One field of a sample: ``size`` float64 entries in ``unit``."""

    name: str
    size: int
    unit: str


@dataclass(frozen=True)
class SensorDef:
    """A sensor: its name (the key of its noise in `SensorSpec`, of its sample in the
    simulator's `Measurements` and in the estimator's stream) and the layout of its sample
    vector, its fields in order. ``steps``: its sample steps the estimator (the last one a
    period takes); the others wait in the stream for it."""

    name: str
    fields: tuple[Field, ...]
    steps: bool = False

    @cached_property
    def size(self) -> int:
        """Entries of the sample vector: the fields' sizes summed."""
        return sum(f.size for f in self.fields)

    @cached_property
    def slices(self) -> tuple[slice, ...]:
        """Where each field lies in the sample vector, in order."""
        out, start = [], 0
        for f in self.fields:
            out.append(slice(start, start + f.size))
            start += f.size
        return tuple(out)

    def slice(self, field_name: str) -> slice:
        """Where field ``field_name`` lies in the sample vector."""
        for f, s in zip(self.fields, self.slices):
            if f.name == field_name:
                return s
        raise ValueError(f"{self.name}: no field {field_name!r}, "
                         f"expected one of {[f.name for f in self.fields]}")

    @cached_property
    def _fields_of(self):
        return operator.itemgetter(*self.slices)  # (one C call on the hot path)

    def split(self, z) -> tuple:
        """The fields of sample ``z`` [size], in order (views of it)."""
        if len(z) != self.size:
            raise ValueError(f"{self.name}: expected a sample of {self.size}, got {len(z)}")
        fields_of = self._fields_of(z)
        return fields_of if len(self.slices) > 1 else (fields_of,)


ENCODERS = SensorDef("encoders", (Field("position", 12, "rad"),        # ACTUATED_JOINTS
                                  Field("velocity", 12, "rad/s")), steps=True)
IMU = SensorDef("imu", (Field("orientation", 4, "quaternion w x y z, base in world"),
                        Field("angular_velocity", 3, "rad/s, base frame"),
                        Field("linear_acceleration", 3, "m/s², base frame")))
BASE_POSE = SensorDef("base_pose", (Field("position", 3, "m, world"),
                                    Field("orientation", 4, "quaternion w x y z")))
# The order of a period's samples, coded once: the simulator publishes them in it, the
# estimator subscribes in it and ClosedLoop hands them over in it; the IMU and the base pose
# before the encoders, whose sample steps the filter (so in one process the IMU and pose
# samples of a period are taken at its step: a lock-step run is reproducible).
SENSORS: tuple[SensorDef, ...] = (IMU, BASE_POSE, ENCODERS)
SENSOR_NAMES = tuple(s.name for s in SENSORS)
WAITING = tuple(s.name for s in SENSORS if not s.steps)  # kept for the step of their stamp
# the order the filter updates on at a step: the stepping sensor's sample, then those that
# waited for it, in SENSORS' order (encoders, IMU, base pose)
UPDATE_ORDER = tuple(s.name for s in SENSORS if s.steps) + WAITING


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
