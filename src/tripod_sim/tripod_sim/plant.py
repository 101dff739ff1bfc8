"""The MuJoCo plant: the true robot, stepped at the physics rate under a zero-order-hold torque.

The plant is the ground truth of DESIGN.md section 5. Controllers and estimators never read
it; they see only the sensors (tripod_sim.sensors) and may use a nominal RobotModel with a
different mass scale.
"""
from __future__ import annotations

import mujoco
import numpy as np

from tripod_description import LEGS, NQ, NU, RobotModel
from tripod_sim.kernels import set_inputs, state_ok

# MuJoCo's warnings of a state it found non-finite or huge, and reset (mj_checkPos, mj_checkVel,
# mj_checkAcc)
_BAD_STATE_WARNINGS = (("qpos", mujoco.mjtWarning.mjWARN_BADQPOS),
                       ("qvel", mujoco.mjtWarning.mjWARN_BADQVEL),
                       ("qacc", mujoco.mjtWarning.mjWARN_BADQACC))
_WHAT = {"qpos": "position", "qvel": "velocity", "qacc": "acceleration"}
_NO_DISTURBANCE = np.zeros(0)  # (`set_inputs`: zeros)
_PERIOD_NOT_MULTIPLE = ("control_period_s ({}) must be a positive multiple of the physics "
                        "timestep ({} s)")


class Plant:
    """Steps a `RobotModel` (the plant's own, possibly mass-scaled) under torques and disturbances.

    ``step(tau, disturbance)`` holds the 12 joint torques and the 18 generalized disturbance
    forces constant for one control period (``control_period_s``, a multiple of the MJCF's
    1 ms physics timestep).
    """

    def __init__(self, robot: RobotModel, *, control_period_s: float = 0.002, q0=None):
        self.robot = robot
        dt = float(robot.mj.opt.timestep)
        n = round(control_period_s / dt)
        if n < 1 or abs(n * dt - control_period_s) > 1e-12:
            raise ValueError(_PERIOD_NOT_MULTIPLE.format(control_period_s, dt))
        self.substeps = n
        self.control_period_s = n * dt
        self.data = robot.make_data()
        d = self.data  # its arrays' views, fetched once (each attribute read costs)
        self._views = (robot.mj, d.ctrl, d.qfrc_applied, d.qpos, d.qvel, d.qacc,
                       d.warning.number)
        self._bad_warning_kinds = np.array([int(kind) for _, kind in _BAD_STATE_WARNINGS])
        # (compiled now, where a cache is missing: not in a run's first period)
        set_inputs(d.ctrl, np.zeros(NU), d.qfrc_applied, _NO_DISTURBANCE)
        state_ok(*self._views[3:], self._bad_warning_kinds)
        self._foot_geoms = [robot.mj.geom(f"{leg}_foot").id for leg in LEGS]
        self._floor = robot.mj.geom("floor").id
        self.reset(q0)

    def reset(self, q0=None, qd0=None) -> None:
        mujoco.mj_resetDataKeyframe(self.robot.mj, self.data, self.robot.mj.key("stance").id)
        if q0 is not None:
            self.data.qpos[:] = q0
        if qd0 is not None:
            self.data.qvel[:] = qd0
        mujoco.mj_forward(self.robot.mj, self.data)

    @property
    def t_s(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel.copy()

    @property
    def qdd(self) -> np.ndarray:
        return self.data.qacc.copy()

    def step(self, tau, disturbance=None) -> str:
        """Advance one control period; tau [12] is saturated by the motors' ctrlrange.

        Returns "" while the state stays finite, else the name of the quantity that diverged
        (the caller stops stepping: a diverged MuJoCo state does not recover).
        """
        tau = np.ascontiguousarray(tau, dtype=np.float64)  # (the compiled kernel's layout)
        if tau.shape != (NU,):
            raise ValueError(f"tau: expected shape ({NU},), got {tau.shape}")
        m, ctrl, qfrc_applied = self._views[:3]
        set_inputs(ctrl, tau, qfrc_applied, _NO_DISTURBANCE if disturbance is None else
                   np.ascontiguousarray(disturbance, dtype=np.float64).reshape(NQ))
        d = self.data
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
        return self.diverged_quantity()

    def diverged_quantity(self) -> str:
        """"" if qpos, qvel and qacc are finite and MuJoCo raised none of its bad-state
        warnings. MuJoCo checks qpos and qvel before a step and qacc after it, and on a NaN or
        a value beyond 1e10 resets the data (to the model's qpos0, time 0) and counts the
        warning: the state is finite again, and only the warning tells."""
        if state_ok(*self._views[3:], self._bad_warning_kinds):  # (the same checks, at once)
            return ""
        for name, v in (("qpos", self.data.qpos), ("qvel", self.data.qvel),
                        ("qacc", self.data.qacc)):
            if not np.isfinite(v).all():
                return name
        for name, kind in _BAD_STATE_WARNINGS:
            if self.data.warning[kind].number:
                return f"{name} (MuJoCo reset the state after a bad {_WHAT[name]})"
        return ""

    def feet_in_contact(self) -> tuple[bool, bool, bool]:
        touching = [False, False, False]
        for c in self.data.contact[: self.data.ncon]:
            for i, g in enumerate(self._foot_geoms):
                if {int(c.geom1), int(c.geom2)} == {g, self._floor}:
                    touching[i] = True
        return tuple(touching)

    def applied_torque(self) -> np.ndarray:
        """[12] the torque the motors actually apply (after ctrlrange saturation)."""
        return self.data.actuator_force.copy()
