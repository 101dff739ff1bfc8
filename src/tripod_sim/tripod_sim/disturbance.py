"""The paper's disturbance: a shock, then a constant load, on one joint (DESIGN.md section 3).

Shock torque on [shock_start_s, shock_end_s), constant load from load_start_s to the end
(both on the first joint of the front leg, leg1_hip_yaw, by default). They add where they
overlap. The result is the generalized force d [18] of M q̈ + h = Sᵀτ + J_cᵀλ + d, given to
`Plant.step(tau, d)`; controllers never see it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tripod_description import COORDINATES, NQ


@dataclass(frozen=True)
class DisturbanceConfig:
    joint: str = "leg1_hip_yaw"
    shock_start_s: float = 1.0
    shock_end_s: float = 1.25
    shock_torque_nm: float = 3.0
    load_start_s: float = 1.5
    load_end_s: float = math.inf
    load_torque_nm: float = 1.5

    def __post_init__(self):
        if self.joint not in COORDINATES:
            raise ValueError(f"joint must be one of {COORDINATES}, got {self.joint!r}")
        for name in ("shock_start_s", "shock_end_s", "load_start_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite time >= 0, got {v!r}")
        if self.shock_end_s < self.shock_start_s:
            raise ValueError(f"shock_end_s must be >= shock_start_s ({self.shock_start_s}), "
                             f"got {self.shock_end_s}")
        if not self.load_end_s >= self.load_start_s:
            raise ValueError(f"load_end_s must be >= load_start_s ({self.load_start_s}), "
                             f"got {self.load_end_s}")
        for name in ("shock_torque_nm", "load_torque_nm"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")

    @classmethod
    def from_scenario(cls, scenario, *, enabled: bool = True) -> "DisturbanceConfig":
        """From a tripod_controller ScenarioConfig (read by attribute); ``enabled=False``
        gives zero magnitudes with the same timing."""
        k = 1.0 if enabled else 0.0
        return cls(joint=scenario.disturbance_joint, shock_start_s=scenario.shock_start_s,
                   shock_end_s=scenario.shock_end_s,
                   shock_torque_nm=k * scenario.shock_torque_nm,
                   load_start_s=scenario.load_start_s, load_torque_nm=k * scenario.load_torque_nm)


class DisturbanceSchedule:
    """``at(t_s)`` -> d [18], nonzero only at the configured joint."""

    def __init__(self, cfg: DisturbanceConfig = DisturbanceConfig()):
        self.cfg = cfg
        self._index = COORDINATES.index(cfg.joint)

    def torque(self, t_s: float) -> float:
        """The scalar torque (N m) on the joint at t_s."""
        c = self.cfg
        tau = 0.0
        if c.shock_start_s <= t_s < c.shock_end_s:
            tau += c.shock_torque_nm
        if c.load_start_s <= t_s < c.load_end_s:
            tau += c.load_torque_nm
        return tau

    def at(self, t_s: float) -> np.ndarray:
        d = np.zeros(NQ)
        d[self._index] = self.torque(t_s)
        return d
