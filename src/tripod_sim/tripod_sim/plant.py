"""The MuJoCo plant: the true robot, stepped at the physics rate under a zero-order-hold torque.

The plant is the ground truth of DESIGN.md section 5. Controllers and estimators never read
it; they see only the sensors (tripod_sim.sensors) and may use a nominal RobotModel with a
different mass scale.
"""
from __future__ import annotations

import mujoco
import numpy as np

from tripod_common.shapes import as_shape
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

    def __init__(self, robot: RobotModel, *, control_period_s: float = 0.002, q0=None,
                 payload_mass_kg: float = 0.0):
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
        # the ground: the floor and, on uneven terrain, the pads under the feet
        # (tripod_scenario.terrain)
        m = robot.mj
        self._ground = frozenset(
            g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 and
            (m.geom(g).name == "floor" or m.geom(g).name.startswith("ground_")))
        # the payload body (tripod_scenario.terrain.plant_mjcf): its mass and inertia when held
        self._payload = None
        if payload_mass_kg > 0:
            body = m.body("payload").id
            scale = payload_mass_kg / float(m.body_mass[body])  # (the MJCF's, mass-scaled)
            self._payload = (body, float(payload_mass_kg), m.body_inertia[body] * scale)
        self.payload_held = False
        self._q_start = None if q0 is None else np.array(q0, dtype=np.float64)
        self.reset()

    def set_payload(self, held: bool) -> None:
        """The gripper holds its payload (its mass and inertia on the plant's last arm link)
        or lets go of it (massless). MuJoCo's constants that depend on the masses (subtree
        masses, the constraint solver's inverse weights) are computed again, as
        `RobotModel.load` does for a mass scale. Only this plant's model changes."""
        if self._payload is None:
            raise ValueError("set_payload: this plant has no payload (payload_mass_kg 0)")
        body, mass, inertia = self._payload
        m = self.robot.mj
        m.body_mass[body] = mass if held else 0.0
        m.body_inertia[body] = inertia if held else 0.0
        mujoco.mj_setConst(m, mujoco.MjData(m))
        self.payload_held = bool(held)

    def reset(self, q0=None, qd0=None) -> None:
        """To the start: the stance keyframe, or the plant's own start configuration ``q0``
        (of the constructor), or ``q0`` given here; the payload not held."""
        mujoco.mj_resetDataKeyframe(self.robot.mj, self.data, self.robot.mj.key("stance").id)
        if self._payload is not None:
            self.set_payload(False)
        q0 = self._q_start if q0 is None else q0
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
        tau = as_shape("tau", tau, (NU,))  # (the compiled kernel's layout)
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
                if {int(c.geom1), int(c.geom2)} - {g} <= self._ground and \
                        g in (int(c.geom1), int(c.geom2)):
                    touching[i] = True
        return tuple(touching)

    def applied_torque(self) -> np.ndarray:
        """[12] the torque the motors actually apply (after ctrlrange saturation)."""
        return self.data.actuator_force.copy()
