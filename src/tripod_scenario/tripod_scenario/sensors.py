"""The sensors: their registry (each sensor's sample layout, noise layout and place in a
period's order) and their specification (rates and noise of the encoders, the IMU and the
base pose sensor).

One source of truth (issues 19, 30): the simulator samples its noise from it
(tripod_sim.sensors) and the estimator takes its measurement noise R from it, so changing a
sensor cannot leave the filter mistuned; the contract names each sensor's topic by its name
here (tripod_msgs_py.topics.SENSOR_TOPICS). A deliberate mismatch stays possible as an
explicit estimator override.

A new sensor: its `SensorDef` appended to `REGISTRY` and its noise section in `SensorSpec`
(here), what the simulator measures for it (tripod_sim.sensors, tripod_sim.kernels), its
measurement model (the estimator's ``update_<name>`` and its R in
tripod_estimator.config.MeasurementNoise), its topic and conversion (tripod_msgs_py) and its
YAML (config/noise.yaml).

Read from ``config/noise.yaml`` (``/**: ros__parameters: sensors: ...``), which every node
gets. Each sensor adds Gaussian white noise of the given standard deviation at each sample,
plus a constant bias drawn once per axis from N(0, bias_std²) with the run's seed.
"""
from __future__ import annotations

import operator
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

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


# --- the sensor registry (issue 30, STYLE.md 16): each sensor defined once ---------------------
@dataclass(frozen=True)
class Field:
    """One field of a sample: ``size`` float64 entries in ``unit``, with Gaussian white noise
    of standard deviation ``noise`` and a constant bias of standard deviation ``bias`` (the
    names of those attributes in the sensor's noise section of `SensorSpec`). ``rotation``:
    a unit quaternion [4], whose noise is a rotation vector δθ [3] applied in its frame,
    q ⊗ exp(δθ / 2) (DESIGN.md section 4)."""

    name: str
    size: int
    unit: str
    noise: str
    bias: str
    rotation: bool = False

    @property
    def noise_size(self) -> int:
        """Entries of its noise (and bias): 3 for a rotation, else ``size``."""
        return 3 if self.rotation else self.size


@dataclass(frozen=True)
class SensorDef:
    """A sensor: its name (the key of its noise section in `SensorSpec`, of its sample in
    the simulator's `Measurements`, of its topic in the contract and of its measurement
    model ``update_<name>`` in the estimator), the layout of its sample vector (its fields
    in order) and of its noise. ``steps``: its sample steps the estimator (the last one a
    period takes); the others wait in the stream for it. Its rate, whether it is enabled
    and its noise are the values of its section of a `SensorSpec`."""

    name: str
    fields: tuple[Field, ...]
    steps: bool = False

    @cached_property
    def size(self) -> int:
        """Entries of the sample vector: the fields' sizes summed."""
        return sum(f.size for f in self.fields)

    @cached_property
    def noise_size(self) -> int:
        """Entries of its noise vector (and of its bias): the fields' noise sizes summed."""
        return sum(f.noise_size for f in self.fields)

    @cached_property
    def slices(self) -> tuple[slice, ...]:
        """Where each field lies in the sample vector, in order."""
        return _consecutive([f.size for f in self.fields])

    @cached_property
    def noise_slices(self) -> tuple[slice, ...]:
        """Where each field's noise (and bias) lies in the sensor's noise vector, in order."""
        return _consecutive([f.noise_size for f in self.fields])

    @cached_property
    def _index(self) -> dict[str, int]:
        return {f.name: i for i, f in enumerate(self.fields)}

    def _at(self, field_name: str) -> int:
        try:
            return self._index[field_name]
        except KeyError:
            raise ValueError(f"{self.name}: no field {field_name!r}, "
                             f"expected one of {[f.name for f in self.fields]}") from None

    def field(self, field_name: str) -> Field:
        """The field ``field_name``."""
        return self.fields[self._at(field_name)]

    def slice(self, field_name: str) -> slice:
        """Where field ``field_name`` lies in the sample vector."""
        return self.slices[self._at(field_name)]

    def noise_slice(self, field_name: str) -> slice:
        """Where field ``field_name``'s noise lies in the sensor's noise vector."""
        return self.noise_slices[self._at(field_name)]

    @cached_property
    def _fields_of(self):
        return operator.itemgetter(*self.slices)  # (one C call on the hot path)

    def split(self, z) -> tuple:
        """The fields of sample ``z`` [size], in order (views of it)."""
        if len(z) != self.size:
            raise ValueError(f"{self.name}: expected a sample of {self.size}, got {len(z)}")
        fields_of = self._fields_of(z)
        return fields_of if len(self.slices) > 1 else (fields_of,)

    # --- its values in a specification ---------------------------------------------------
    def section(self, spec: "SensorSpec"):
        """Its noise section of ``spec`` (`EncoderNoise`, `ImuNoise`, ...)."""
        return getattr(spec, self.name)

    def rate_hz(self, spec: "SensorSpec") -> float:
        return self.section(spec).rate_hz

    def enabled(self, spec: "SensorSpec") -> bool:
        """False where its section says so (``enabled``: the optional base pose sensor)."""
        return getattr(self.section(spec), "enabled", True)

    def std(self, spec: "SensorSpec", field_name: str) -> float:
        """The white noise's standard deviation of field ``field_name`` in ``spec``."""
        return getattr(self.section(spec), self.field(field_name).noise)

    def noise_std(self, spec: "SensorSpec") -> np.ndarray:
        """[noise_size] the white noise's standard deviation of each entry, field by field."""
        return self._per_entry(spec, "noise")

    def bias_std(self, spec: "SensorSpec") -> np.ndarray:
        """[noise_size] the constant bias's standard deviation of each entry."""
        return self._per_entry(spec, "bias")

    def _per_entry(self, spec, kind: str) -> np.ndarray:
        section = self.section(spec)
        return np.concatenate([np.full(f.noise_size, getattr(section, getattr(f, kind)),
                                       dtype=np.float64) for f in self.fields])


def _consecutive(sizes) -> tuple[slice, ...]:
    out, start = [], 0
    for n in sizes:
        out.append(slice(start, start + n))
        start += n
    return tuple(out)


ENCODERS = SensorDef("encoders", (
    Field("position", 12, "rad", "position_std_rad", "position_bias_std_rad"),  # ACTUATED_JOINTS
    Field("velocity", 12, "rad/s", "velocity_std_rad_s", "velocity_bias_std_rad_s")),
    steps=True)
IMU = SensorDef("imu", (
    Field("orientation", 4, "quaternion w x y z, base in world", "orientation_std_rad",
          "orientation_bias_std_rad", rotation=True),
    Field("angular_velocity", 3, "rad/s, base frame", "gyro_std_rad_s", "gyro_bias_std_rad_s"),
    Field("linear_acceleration", 3, "m/s², base frame", "accel_std_m_s2",
          "accel_bias_std_m_s2")))
BASE_POSE = SensorDef("base_pose", (
    Field("position", 3, "m, world", "position_std_m", "position_bias_std_m"),
    Field("orientation", 4, "quaternion w x y z", "orientation_std_rad",
          "orientation_bias_std_rad", rotation=True)))
# Every sensor once, in the order of its noise: the simulator draws the biases and, at each
# sample, the white noise of the sensors due in it (a seed's samples depend on it).
REGISTRY: tuple[SensorDef, ...] = (ENCODERS, IMU, BASE_POSE)


def publish_order(registry: tuple[SensorDef, ...] = REGISTRY) -> tuple[SensorDef, ...]:
    """The order of a period's samples, coded once: the sensors that wait before the one
    that steps the filter, each group in the registry's order. The simulator publishes them
    in it, the estimator subscribes in it and ClosedLoop hands them over in it (so in one
    process the waiting samples of a period are taken at its step: a lock-step run is
    reproducible). Raises ValueError unless exactly one sensor steps."""
    stepping = [s.name for s in registry if s.steps]
    if len(stepping) != 1:
        raise ValueError(f"sensor registry: expected exactly one sensor that steps the "
                         f"estimator, got {stepping}")
    return tuple(s for s in registry if not s.steps) + tuple(s for s in registry if s.steps)


def update_order(registry: tuple[SensorDef, ...] = REGISTRY) -> tuple[str, ...]:
    """The names of the order the filter updates on at a step: the stepping sensor's sample,
    then those that waited for it, in the publish order."""
    order = publish_order(registry)
    return (order[-1].name,) + tuple(s.name for s in order[:-1])


def noise_offsets(registry: tuple[SensorDef, ...] = REGISTRY) -> dict[tuple[str, str], int]:
    """{(sensor, field): where its noise starts} in the noise of all the registry's sensors
    (the simulator's bias vector, `tripod_sim.kernels`' layout)."""
    out, start = {}, 0
    for sensor in registry:
        for f, s in zip(sensor.fields, sensor.noise_slices):
            out[sensor.name, f.name] = start + s.start
        start += sensor.noise_size
    return out


SENSORS: tuple[SensorDef, ...] = publish_order()  # IMU, base pose, then the encoders
SENSOR_NAMES = tuple(s.name for s in SENSORS)
WAITING = tuple(s.name for s in SENSORS if not s.steps)  # kept for the step of their stamp
UPDATE_ORDER = update_order()  # encoders, IMU, base pose


@dataclass(frozen=True)
class SensorSpec:
    """All sensors of the robot (the seed of the noise generator is the simulator's): one
    noise section per sensor of the registry, named as it (`REGISTRY`'s order)."""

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
