"""The paper's scenario as one validated config: timing, trajectory, disturbance, model mismatch,
terrain and payload.

The bottom layer of the stack (DESIGN.md section 1): the simulator, the estimator, the
controller, the closed loop and the sweep all read it, and each value has this one owner (the
control period included). Read from the ROS 2 parameter file ``config/scenario.yaml``
(top-level ``/**:`` → ``ros__parameters:`` → ``scenario:``) so that every node shares it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from tripod_common.params import finite_nonnegative, finite_positive, read_params

PROFILES = ("min_jerk", "step")
# Terrain and payload bounds (issue 28). A foot's ground height is a sanity bound here: what
# the legs reach is the stance's to decide (`tripod_scenario.terrain.start_configuration`
# names the foot it cannot place; every foot reaches -0.14 to +0.2 m on level ground, the
# issue's roughness is 3 cm). A slope up to 10 degrees. The payload: arm joint 3 (3 N m)
# holds its own links' 0.56 N m and 1.5 kg 0.14 m out with the arm at 90 degrees (2.6 N m).
MAX_TERRAIN_HEIGHT_M = 0.2
MAX_SLOPE_DEG = 10.0
MAX_PAYLOAD_KG = 1.5
MJCF_FRICTION = 1.0  # the feet's and the floor's sliding friction in tripod.xml
SECTION = "scenario"  # parameter namespace: every node reads scenario.* from config/scenario.yaml


@dataclass(frozen=True)
class ScenarioConfig:
    """Timing of the 9 cm square and the arm motion, disturbance magnitudes, mass scales.

    The base starts at rest at the stance keyframe; the square is centred on the stance point.
    The base goes centre → corner 1 (+x, +y) → corner 2 (−x, +y) → corner 3 (−x, −y) →
    corner 4 (+x, −y) → corner 1 (``laps`` times around) → centre, one minimum-jerk segment
    per leg of the path.
    Base z, roll, pitch and yaw are held at the stance. Arm joints 1 and 3 go from 0 to
    ``arm_target_rad`` in one minimum-jerk segment.
    """

    control_period_s: float = 0.002    # control and encoder period; physics runs at 1 kHz
    profile: str = "min_jerk"          # "min_jerk" (smooth) or "step" (jumps at segment ends)
    square_side_m: float = 0.09        # the paper's 9 cm square
    start_hold_s: float = 0.2          # rest at the stance before moving
    to_corner_s: float = 0.8           # centre → first corner
    side_s: float = 1.25               # each of the four sides
    back_s: float = 0.8                # first corner → centre
    laps: int = 1                      # times around the square (a long run repeats it)
    end_hold_s: float = 0.5            # rest at the centre at the end
    arm_start_s: float = 0.5
    arm_duration_s: float = 2.5
    arm_target_rad: float = math.pi / 2
    # disturbance of the paper on the first joint of the front leg (tripod_scenario.disturbance)
    disturbance_joint: str = "leg1_hip_yaw"
    shock_start_s: float = 1.0
    shock_end_s: float = 1.25
    shock_torque_nm: float = 3.0
    load_start_s: float = 1.5
    load_torque_nm: float = 1.5
    # model mismatch (DESIGN.md section 3): the controller's RobotModel vs the plant's
    nominal_mass_scale: float = 1.0
    plant_mass_scale: float = 1.0
    # lock-step transport delay (issue 15): the simulator applies the command answering the
    # measurement of period k during period k + command_delay_periods
    command_delay_periods: int = 0
    # terrain, in the plant only (issue 28; tripod_scenario.terrain): the ground under each
    # foot (legs 1-3) raised by terrain_heights_m above a plane through the origin tilted by
    # slope_deg about the horizontal axis at slope_axis_deg from the world x axis; the
    # sliding friction of each foot. The defaults are tripod.xml's flat floor, unchanged.
    terrain_heights_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    slope_deg: float = 0.0
    slope_axis_deg: float = 0.0
    foot_friction: tuple[float, ...] = (MJCF_FRICTION,) * 3
    # a payload the gripper takes at payload_attach_s and, unless payload_release_s is 0,
    # lets go of at payload_release_s (plant only: no model is told)
    payload_mass_kg: float = 0.0
    payload_attach_s: float = 0.0
    payload_release_s: float = 0.0

    def __post_init__(self):
        for name in ("terrain_heights_m", "foot_friction"):
            v = getattr(self, name)
            try:
                v = tuple(float(x) for x in v) if not isinstance(v, (str, bytes)) else None
            except (TypeError, ValueError):
                v = None
            if v is None or len(v) != 3:
                raise ValueError(f"{name} must be 3 numbers (legs 1, 2, 3), got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, v)  # (a YAML list: a tuple, so configs compare)
        for leg, h in enumerate(self.terrain_heights_m, 1):
            if not (math.isfinite(h) and abs(h) <= MAX_TERRAIN_HEIGHT_M):
                raise ValueError(f"terrain_heights_m of leg{leg} must be within "
                                 f"±{MAX_TERRAIN_HEIGHT_M} m, got {h!r}")
        for leg, mu in enumerate(self.foot_friction, 1):
            if not (math.isfinite(mu) and mu > 0):
                raise ValueError(f"foot_friction of leg{leg} must be a finite number > 0, "
                                 f"got {mu!r}")
        if isinstance(self.slope_deg, bool) or not isinstance(self.slope_deg, (int, float)) \
                or not 0.0 <= self.slope_deg <= MAX_SLOPE_DEG:
            raise ValueError(f"slope_deg must be in [0, {MAX_SLOPE_DEG}] degrees, got "
                             f"{self.slope_deg!r}")
        if isinstance(self.slope_axis_deg, bool) or \
                not isinstance(self.slope_axis_deg, (int, float)) or \
                not math.isfinite(self.slope_axis_deg):
            raise ValueError(f"slope_axis_deg must be a finite angle in degrees, got "
                             f"{self.slope_axis_deg!r}")
        if isinstance(self.payload_mass_kg, bool) or \
                not isinstance(self.payload_mass_kg, (int, float)) or \
                not 0.0 <= self.payload_mass_kg <= MAX_PAYLOAD_KG:
            raise ValueError(f"payload_mass_kg must be in [0, {MAX_PAYLOAD_KG}] kg (arm joint "
                             f"3's torque limit), got {self.payload_mass_kg!r}")
        finite_nonnegative("payload_attach_s", self.payload_attach_s)
        finite_nonnegative("payload_release_s", self.payload_release_s)
        if self.payload_release_s != 0 and self.payload_release_s <= self.payload_attach_s:
            raise ValueError(f"payload_release_s must be 0 (held to the end) or > "
                             f"payload_attach_s ({self.payload_attach_s}), got "
                             f"{self.payload_release_s}")
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        for name in ("control_period_s", "square_side_m", "to_corner_s", "side_s", "back_s",
                     "arm_duration_s", "nominal_mass_scale", "plant_mass_scale"):
            finite_positive(name, getattr(self, name))
        for name in ("start_hold_s", "end_hold_s", "arm_start_s", "shock_start_s",
                     "load_start_s"):
            finite_nonnegative(name, getattr(self, name))
        for name in ("arm_target_rad", "shock_torque_nm", "load_torque_nm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        if self.shock_end_s <= self.shock_start_s:
            raise ValueError(f"shock_end_s must be > shock_start_s ({self.shock_start_s}), "
                             f"got {self.shock_end_s}")
        if isinstance(self.laps, bool) or not isinstance(self.laps, int) or self.laps < 1:
            raise ValueError(f"laps must be an integer >= 1, got {self.laps!r}")
        if isinstance(self.command_delay_periods, bool) or \
                not isinstance(self.command_delay_periods, int) or self.command_delay_periods < 0:
            raise ValueError(f"command_delay_periods must be an integer >= 0, got "
                             f"{self.command_delay_periods!r}")
        if not isinstance(self.disturbance_joint, str) or not self.disturbance_joint:
            raise ValueError(f"disturbance_joint must be a joint name, got "
                             f"{self.disturbance_joint!r}")

    @property
    def segment_durations_s(self) -> tuple[float, ...]:
        """Durations of the base segments: to the first corner, four sides per lap, back to
        the centre."""
        return (self.to_corner_s,) + (self.side_s,) * (4 * self.laps) + (self.back_s,)

    def square_corners_xy(self, center_xy) -> np.ndarray:
        """[4 x 2] the square's corners in the order the base visits them (+x+y, −x+y, −x−y,
        +x−y), around ``center_xy`` [2] (the stance point)."""
        signs = np.array([(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)])
        return np.asarray(center_xy, dtype=np.float64)[:2] + 0.5 * self.square_side_m * signs

    @property
    def duration_s(self) -> float:
        """Whole scenario: start hold, the segments, end hold."""
        return self.start_hold_s + sum(self.segment_durations_s) + self.end_hold_s

    @property
    def n_steps(self) -> int:
        """Control steps covering ``duration_s``."""
        return int(round(self.duration_s / self.control_period_s))

    @property
    def control_period_ns(self) -> int:
        """The control period in integer nanoseconds: stamps are whole multiples of it."""
        return int(round(self.control_period_s * 1e9))

    @property
    def flat(self) -> bool:
        """tripod.xml's own ground: level, every foot at z = 0, the MJCF's friction."""
        return self.slope_deg == 0 and not any(self.terrain_heights_m) and \
            all(mu == MJCF_FRICTION for mu in self.foot_friction)

    def with_disturbance_scale(self, k: float) -> "ScenarioConfig":
        """The same scenario with the shock and the load scaled by ``k`` (the sweep's axis)."""
        return replace(self, shock_torque_nm=k * self.shock_torque_nm,
                       load_torque_nm=k * self.load_torque_nm)


_FIELD_NAMES = tuple(f.name for f in fields(ScenarioConfig))


def load_scenario(source="config/scenario.yaml", *, ignore_unknown: bool = False
                  ) -> ScenarioConfig:
    """ScenarioConfig from a ROS 2 params file (path) or its dict.

    Unknown keys raise ValueError (a typo must not silently fall back to a default) unless
    ``ignore_unknown`` (a node that shares ``/**`` with parameters of its own).
    """
    flat = read_params(source, "/**")
    prefix = SECTION + "."
    params = {k[len(prefix):] if k.startswith(prefix) else k: v for k, v in flat.items()}
    unknown = sorted(set(params) - set(_FIELD_NAMES))
    if ignore_unknown:
        params = {k: v for k, v in params.items() if k in _FIELD_NAMES}
    elif unknown:
        raise ValueError(f"scenario: unknown parameter(s) {unknown}; known: {list(_FIELD_NAMES)}")
    return ScenarioConfig(**params)
