"""Analytic leg kinematics and base orientation, with dimensions read from the compiled MJCF."""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

LIMIT_TOLERANCE_RAD = 1e-9  # IK solutions this close to a limit count as inside


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(rpy) -> np.ndarray:
    """Base rotation R = Rx(roll) Ry(pitch) Rz(yaw): MuJoCo composes the base hinges in order."""
    r, p, y = rpy
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return Rx @ Ry @ rot_z(y)


class UnreachableError(ValueError):
    """A foot target that the leg cannot reach within its joint limits."""


@dataclass(frozen=True)
class LegGeometry:
    """One leg: hip yaw axis at ``hip`` (base frame) rotated by ``yaw0`` about z; the pitch
    axis ``l0`` further out; thigh ``l1``; shank to the foot centre ``l2``.

    Joint angles [hip_yaw, hip_pitch, knee]; hip pitch positive lifts the thigh, knee positive
    bends the shank down, so in the leg plane the foot centre is at
    (l0 + l1 cos β + l2 cos(β − γ), l1 sin β + l2 sin(β − γ)).
    """

    name: str
    hip: np.ndarray
    yaw0: float
    l0: float
    l1: float
    l2: float
    limits: np.ndarray  # [3x2]

    @classmethod
    def from_mjmodel(cls, mj: mujoco.MjModel, leg: str) -> "LegGeometry":
        hip = mj.body(f"{leg}_hip")
        w, x, y, z = hip.quat
        yaw0 = 2.0 * np.arctan2(z, w)
        if abs(x) > 1e-12 or abs(y) > 1e-12:
            raise RuntimeError(f"{leg}: the hip frame must only be yawed, got quat {hip.quat}")
        limits = np.array([mj.joint(f"{leg}_{j}").range for j in ("hip_yaw", "hip_pitch", "knee")])
        return cls(name=leg, hip=hip.pos.copy(), yaw0=float(yaw0),
                   l0=float(mj.body(f"{leg}_thigh").pos[0]),
                   l1=float(mj.body(f"{leg}_shank").pos[0]),
                   l2=float(mj.site(f"{leg}_foot").pos[0]), limits=limits)

    @property
    def reach(self) -> float:
        """Largest distance from the pitch axis to the foot centre (knee straight)."""
        return self.l1 + self.l2

    def fk(self, angles) -> np.ndarray:
        """[3] foot centre in the base frame for [hip_yaw, hip_pitch, knee]."""
        t1, b, g = angles
        rho = self.l0 + self.l1 * np.cos(b) + self.l2 * np.cos(b - g)
        z = self.l1 * np.sin(b) + self.l2 * np.sin(b - g)
        return self.hip + rot_z(self.yaw0 + t1) @ np.array([rho, 0.0, z])

    def ik(self, p_base) -> np.ndarray:
        """[3] joint angles putting the foot centre at ``p_base`` (base frame), knee up.

        Raises UnreachableError when the target is beyond reach or needs a joint outside its
        limits.
        """
        p = rot_z(self.yaw0).T @ (np.asarray(p_base, dtype=np.float64) - self.hip)
        t1 = np.arctan2(p[1], p[0])
        rho = np.hypot(p[0], p[1]) - self.l0
        d2 = rho * rho + p[2] * p[2]
        c = (d2 - self.l1 ** 2 - self.l2 ** 2) / (2.0 * self.l1 * self.l2)
        if not -1.0 <= c <= 1.0:
            raise UnreachableError(
                f"{self.name}: foot target {np.round(p_base, 4).tolist()} m is "
                f"{np.sqrt(d2):.4f} m from the hip pitch axis; reach is "
                f"[{abs(self.l1 - self.l2):.3f}, {self.reach:.3f}] m")
        g = np.arccos(c)
        b = np.arctan2(p[2], rho) + np.arctan2(self.l2 * np.sin(g), self.l1 + self.l2 * np.cos(g))
        angles = np.array([t1, b, g])
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        bad = (angles < lo - LIMIT_TOLERANCE_RAD) | (angles > hi + LIMIT_TOLERANCE_RAD)
        if bad.any():
            j = ("hip_yaw", "hip_pitch", "knee")[int(np.argmax(bad))]
            k = int(np.argmax(bad))
            raise UnreachableError(
                f"{self.name}_{j}: foot target {np.round(p_base, 4).tolist()} m needs "
                f"{angles[k]:.4f} rad, outside the limits [{lo[k]:.4f}, {hi[k]:.4f}]")
        return angles
