"""The tripod's kinematics and rigid-body dynamics, shared by simulator, estimator and controller.

`RobotModel` is immutable and holds only the compiled `mujoco.MjModel`; every caller owns its
scratch `mujoco.MjData` (``robot.make_data()``), as Pinocchio separates model and data.

Conventions (DESIGN.md section 2): q is the paper's 18 generalized coordinates, base first;
angles in radians, lengths in metres, the world z axis up, the ground the plane z = 0.

References
----------
.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
.. [MR] Mistry, Righetti: Operational space control of constrained and underactuated systems
   (RSS 2011), the contact-consistent projection used by the controllers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources

import mujoco
import numpy as np
from numba import njit
from scipy.linalg.lapack import dgesv

from tripod_description.geometry import LegGeometry, rpy_matrix

MJCF_FILE = "tripod.xml"

BASE_COORDINATES = ("base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw")
LEGS = ("leg1", "leg2", "leg3")
LEG_JOINT_SUFFIXES = ("hip_yaw", "hip_pitch", "knee")
LEG_JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in LEG_JOINT_SUFFIXES)
ARM_JOINTS = ("arm_joint1", "arm_joint2", "arm_joint3")
ACTUATED_JOINTS = LEG_JOINTS + ARM_JOINTS
COORDINATES = BASE_COORDINATES + ACTUATED_JOINTS
NQ = len(COORDINATES)  # 18
NU = len(ACTUATED_JOINTS)  # 12
N_CONTACT = 3 * len(LEGS)  # 9 foot-force components

# Index ranges in q (DESIGN.md section 2); slices, so q[BASE] is a view.
BASE = slice(0, 6)
LEG_SLICES = tuple(slice(6 + 3 * i, 9 + 3 * i) for i in range(3))
ARM = slice(15, 18)
ACTUATED = slice(6, 18)

STANCE_KEY = "stance"
# The simple shapes the robot's geoms may have (a viewer or a plot draws each one); MuJoCo's
# size: sphere (r), capsule and cylinder (r, half-length along the geom's z axis), box (half
# extents).
GEOM_KINDS = {int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
              int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
              int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
              int(mujoco.mjtGeom.mjGEOM_BOX): "box"}
_HINGE_OR_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_MASS_SCALE_MUST_BE_POSITIVE = "mass_scale must be a finite number > 0, got {!r}"


def mjcf_text() -> str:
    """The robot's MJCF, tripod.xml, as text."""
    return resources.files("tripod_description").joinpath(MJCF_FILE).read_text()


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _check_vector(name: str, a, n: int) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


@njit(cache=True, nogil=True)
def _zero(a):  # pragma: no cover - compiled
    for i in range(a.shape[0]):
        a[i] = 0.0


@njit(cache=True, nogil=True)
def _foot_jacobians(cdof, cdof_dot, cvel, subtree_com, site_xpos, chains, sites, bodies, roots,
                    jac):  # pragma: no cover - compiled
    """MuJoCo's mj_jac (and, if jac has four layers, mj_jacDot) of the foot centres, by their
    definition: jac [2 or 4 x 9 x 18] = J_p, J_r (, J̇_p, J̇_r), rows 3f..3f+2 foot f.

    A point p attached to a body moves with v = v_c + ω × (p − c) in MuJoCo's com-based
    frame (origin c = subtree_com of the root body), and a dof i of the body's chain
    contributes its motion axis cdof[i] = (ω, v_c) per unit rate: J_r column i = ω_i, J_p
    column i = v_c,i + ω_i × (p − c). Differentiated with the frame's origin fixed (as
    MuJoCo's cdof_dot = cvel × cdof is): J̇_r column i = ω̇_i, J̇_p column i = v̇_c,i +
    ω̇_i × (p − c) + ω_i × v_p, v_p = v_c + ω × (p − c) of the body's cvel. Valid for hinge
    and slide joints (`RobotModel` checks that the chains have no other); the products are
    written in MuJoCo's order, so the numbers are mj_jac's and mj_jacDot's (a test compares
    them bit for bit). One call for six bindings' calls, whose Python cost 10 us (issue 24).
    """
    _zero(jac.reshape(-1))
    with_dot = jac.shape[0] == 4
    for f in range(sites.shape[0]):
        p, c = site_xpos[sites[f]], subtree_com[roots[f]]
        o0, o1, o2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
        if with_dot:
            w = cvel[bodies[f]]
            v0 = w[3] - (o1 * w[2] - o2 * w[1])
            v1 = w[4] - (o2 * w[0] - o0 * w[2])
            v2 = w[5] - (o0 * w[1] - o1 * w[0])
        r = 3 * f
        for i in chains[f]:
            if i < 0:
                break
            a = cdof[i]
            jac[1, r, i], jac[1, r + 1, i], jac[1, r + 2, i] = a[0], a[1], a[2]
            jac[0, r, i] = a[3] + (a[1] * o2 - a[2] * o1)
            jac[0, r + 1, i] = a[4] + (a[2] * o0 - a[0] * o2)
            jac[0, r + 2, i] = a[5] + (a[0] * o1 - a[1] * o0)
            if with_dot:
                b = cdof_dot[i]
                jac[3, r, i], jac[3, r + 1, i], jac[3, r + 2, i] = b[0], b[1], b[2]
                jac[2, r, i] = b[3] + (b[1] * o2 - b[2] * o1) + (a[1] * v2 - a[2] * v1)
                jac[2, r + 1, i] = b[4] + (b[2] * o0 - b[0] * o2) + (a[2] * v0 - a[0] * v2)
                jac[2, r + 2, i] = b[5] + (b[0] * o1 - b[1] * o0) + (a[0] * v1 - a[1] * v0)


@njit(cache=True, nogil=True)
def _contact_jacobian_into(jac, r, J):  # pragma: no cover - compiled
    """J [9x18] ← J_p + r [ẑ]× J_r of jac = J_p, J_r, ... (`RobotModel.contact_jacobian`):
    the x rows take −r J_r,y, the y rows +r J_r,x."""
    for i in range(J.shape[0]):  # loops, not J[:] = jac[0]: numba compiles those 10x faster
        for j in range(J.shape[1]):
            J[i, j] = jac[0, i, j]
    for f in range(0, J.shape[0], 3):
        for j in range(J.shape[1]):
            J[f, j] -= r * jac[1, f + 1, j]
            J[f + 1, j] += r * jac[1, f, j]


@njit(cache=True, nogil=True)
def _contact_terms_into(cdof, cdof_dot, cvel, subtree_com, site_xpos, qvel, chains, sites,
                        bodies, roots, r, J, Jd_qd):  # pragma: no cover - compiled
    """J_c [9x18] and J̇_c q̇ [9] = J̇_p q̇ + r ẑ × J̇_r q̇ into J, Jd_qd (np.dot is the BLAS
    product numpy's ``@`` makes, so the numbers are those of the numpy formulas)."""
    jac = np.empty((4, J.shape[0], J.shape[1]))
    _foot_jacobians(cdof, cdof_dot, cvel, subtree_com, site_xpos, chains, sites, bodies, roots,
                    jac)
    _contact_jacobian_into(jac, r, J)
    Jp_qd = np.dot(jac[2], qvel)      # J̇_p q̇
    Jr_qd = np.dot(jac[3], qvel)      # J̇_r q̇
    for i in range(Jd_qd.shape[0]):
        Jd_qd[i] = Jp_qd[i]
    for f in range(0, Jd_qd.shape[0], 3):
        Jd_qd[f] -= r * Jr_qd[f + 1]
        Jd_qd[f + 1] += r * Jr_qd[f]


@njit(cache=True, nogil=True)
def _matrix3(a00, a01, a02, a10, a11, a12, a20, a21, a22):  # pragma: no cover - compiled
    """A 3x3 matrix from its rows (a nested np.array literal costs numba seconds to compile)."""
    m = np.empty((3, 3))
    m[0, 0], m[0, 1], m[0, 2] = a00, a01, a02
    m[1, 0], m[1, 1], m[1, 2] = a10, a11, a12
    m[2, 0], m[2, 1], m[2, 2] = a20, a21, a22
    return m


@njit(cache=True, nogil=True)
def _rot_z(a):  # pragma: no cover - compiled
    c, s = math.cos(a), math.sin(a)
    return _matrix3(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@njit(cache=True, nogil=True)
def _feet_fk(q, legs, out):  # pragma: no cover - compiled
    """out [3x3] ← the foot centres at q [18]: p_b + R(rpy) (hip + R_z(yaw0 + θ₁) [ρ, 0, z]),
    ρ = l0 + l1 cos β + l2 cos(β − γ), z = l1 sin β + l2 sin(β − γ); legs [3 x 7] = hip (3),
    yaw0, l0, l1, l2 of each leg. `geometry.rpy_matrix` and `LegGeometry.fk` step by step
    (np.dot is numpy's BLAS product, cos and sin libm's), so the very numbers of the numpy
    composition at a sixteenth of its cost (issue 24; a test compares them bit for bit)."""
    cr, sr, cp, sp = math.cos(q[3]), math.sin(q[3]), math.cos(q[4]), math.sin(q[4])
    Rx = _matrix3(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr)
    Ry = _matrix3(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp)
    R = np.dot(np.dot(Rx, Ry), _rot_z(q[5]))
    v = np.empty(3)
    for f in range(3):
        yaw, b, g = q[6 + 3 * f], q[7 + 3 * f], q[8 + 3 * f]
        leg = legs[f]
        rho = leg[4] + leg[5] * math.cos(b) + leg[6] * math.cos(b - g)
        z = leg[5] * math.sin(b) + leg[6] * math.sin(b - g)
        v[0], v[1], v[2] = rho, 0.0, z
        in_leg = np.dot(_rot_z(leg[3] + yaw), v)
        for i in range(3):
            in_leg[i] = leg[i] + in_leg[i]  # hip + R_z [ρ, 0, z]
        world = np.dot(R, in_leg)
        for i in range(3):
            out[f, i] = q[i] + world[i]


@dataclass(frozen=True)
class RigidBodyTerms:
    """Dynamics terms at one state (q, q̇); shapes in brackets.

    M [18x18] inertia matrix; h [18] = C(q, q̇) q̇ + G(q) minus passive joint forces, so that
    M q̈ + h is the generalized force that produces q̈ (eq. 1 of [GEA] without contacts);
    J_c [9x18] stacked Jacobian of the three foot contact points; Jdot_qdot [9] = J̇_c q̇;
    contact_points [3x3] (one row a foot); com [3] centre of mass (both None when not
    asked for).
    """

    M: np.ndarray
    h: np.ndarray
    J_c: np.ndarray
    Jdot_qdot: np.ndarray
    contact_points: np.ndarray | None
    com: np.ndarray | None


@dataclass(frozen=True)
class GeomShapes:
    """Every geom of the robot (the MJCF's, the floor excluded) placed at one state; n rows.

    names [n] (the geom's name, or ``<body>/<k>`` for the k-th unnamed geom of a body); kinds
    [n] in `GEOM_KINDS`; size [n x 3] MuJoCo's size (sphere r; capsule, cylinder r and the
    half-length along the geom's z axis; box half extents; unused entries 0); pos [n x 3] world
    centres; quat_wxyz [n x 4] world orientations; rgba [n x 4] the MJCF colours.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    size: np.ndarray
    pos: np.ndarray
    quat_wxyz: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class RobotModel:
    """The compiled MJCF plus analytic leg kinematics read from it.

    Build with `RobotModel.load()`; ``mass_scale`` scales every body's mass and inertia, which
    gives the nominal-versus-plant mismatch of DESIGN.md section 3.
    """

    mj: mujoco.MjModel
    legs: tuple[LegGeometry, LegGeometry, LegGeometry]
    mass_scale: float = 1.0
    foot_radius: float = 0.0   # m, of the sphere feet (read from the MJCF by `load`)
    # (site id, body id) of each foot centre, looked up once: name lookups cost microseconds
    feet: tuple[tuple[int, int], ...] = ()

    @classmethod
    def load(cls, *, mass_scale: float = 1.0, xml: str | None = None) -> "RobotModel":
        """The robot of tripod.xml, or of ``xml`` (the same robot in another world: the
        plant's terrain and payload, `tripod_scenario.terrain`)."""
        if not (np.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(_MASS_SCALE_MUST_BE_POSITIVE.format(mass_scale))
        if xml is None:
            xml = mjcf_text()
        mj = mujoco.MjModel.from_xml_string(xml)
        if mass_scale != 1.0:
            mj.body_mass[:] *= mass_scale
            mj.body_inertia[:] *= mass_scale
            # recompute the compile-time constants that depend on the masses (subtree masses,
            # used by the centre of mass, and the inverse weights of the constraint solver)
            mujoco.mj_setConst(mj, mujoco.MjData(mj))
        names = tuple(mj.joint(j).name for j in range(mj.njnt))
        if names != COORDINATES:
            raise RuntimeError(f"{MJCF_FILE}: joints {names} differ from {COORDINATES}")
        legs = tuple(LegGeometry.from_mjmodel(mj, leg) for leg in LEGS)
        feet = tuple((mj.site(f"{leg}_foot").id, int(mj.site(f"{leg}_foot").bodyid[0]))
                     for leg in LEGS)
        return cls(mj=mj, legs=legs, mass_scale=float(mass_scale),
                   foot_radius=float(mj.geom("leg1_foot").size[0]), feet=feet)

    # --- names and limits -------------------------------------------------------------
    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return COORDINATES

    @property
    def actuated_names(self) -> tuple[str, ...]:
        return ACTUATED_JOINTS

    @property
    def torque_limits(self) -> np.ndarray:
        """[12] symmetric motor limits (N m), in ACTUATED_JOINTS order."""
        return self.mj.actuator_ctrlrange[:, 1].copy()

    @property
    def joint_ranges(self) -> np.ndarray:
        """[18x2] lower and upper limits; base coordinates are unlimited (±inf)."""
        r = self.mj.jnt_range.copy()
        r[~self.mj.jnt_limited.astype(bool)] = (-np.inf, np.inf)
        return r

    @property
    def total_mass(self) -> float:
        return float(self.mj.body_mass.sum())

    def stance_q(self) -> np.ndarray:
        """[18] the stance keyframe: base at 0.11 m, feet on a 0.30 m circle."""
        return self.mj.key(STANCE_KEY).qpos.copy()

    def make_data(self) -> mujoco.MjData:
        return mujoco.MjData(self.mj)

    # --- dynamics ---------------------------------------------------------------------
    def set_state(self, data: mujoco.MjData, q, qd) -> None:
        """Write (q, q̇) into ``data`` and run the position and velocity stages."""
        data.qpos[:] = _check_vector("q", q, NQ)
        data.qvel[:] = _check_vector("qd", qd, NQ)
        mujoco.mj_fwdPosition(self.mj, data)
        mujoco.mj_fwdVelocity(self.mj, data)

    def terms(self, data: mujoco.MjData, q, qd, *, geometry: bool = True) -> RigidBodyTerms:
        """M, h, J_c, J̇_c q̇ (and, with ``geometry``, contact points and centre of mass) at
        (q, q̇).

        Only the MuJoCo stages these need run (kinematics, composite inertia, velocities,
        bias and passive forces): no collision detection or constraint assembly, which a
        full forward pass would add for nothing here. Without ``geometry`` the two geometric
        fields are None (a controller reads neither).
        """
        m = self.mj
        data.qpos[:] = _check_vector("q", q, NQ)
        data.qvel[:] = _check_vector("qd", qd, NQ)
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_crb(m, data)
        M = np.empty((NQ, NQ))
        mujoco.mj_fullM(m, data, M)
        mujoco.mj_comVel(m, data)
        bias = np.empty(NQ)
        mujoco.mj_rne(m, data, 0, bias)
        mujoco.mj_passive(m, data)
        J_c, Jdot_qdot = np.empty((N_CONTACT, NQ)), np.empty(N_CONTACT)
        _contact_terms_into(data.cdof, data.cdof_dot, data.cvel, data.subtree_com,
                            data.site_xpos, data.qvel, *self._foot_chains, self.foot_radius,
                            J_c, Jdot_qdot)
        return RigidBodyTerms(M=M, h=bias - data.qfrc_passive, J_c=J_c, Jdot_qdot=Jdot_qdot,
                              contact_points=self.contact_points(data) if geometry else None,
                              com=self.com(data) if geometry else None)

    @cached_property
    def _foot_chains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(chains [3 x 18]: the dofs moving each foot, from its own back to the base, −1
        after; sites [3], bodies [3], root bodies [3]) for `_foot_jacobians`, read once."""
        m = self.mj
        chains = np.full((len(self.feet), NQ), -1, dtype=np.intp)
        for f, (_, body) in enumerate(self.feet):
            while body and not m.body_dofnum[body]:  # a fixed body moves with its parent
                body = m.body_parentid[body]
            i, k = (m.body_dofadr[body] + m.body_dofnum[body] - 1 if body else -1), 0
            while i >= 0:
                if m.jnt_type[m.dof_jntid[i]] not in _HINGE_OR_SLIDE:
                    raise RuntimeError(f"{MJCF_FILE}: dof {i} moving a foot is of joint type "
                                       f"{int(m.jnt_type[m.dof_jntid[i]])}; the contact "
                                       f"Jacobian's kernel takes hinge and slide joints")
                chains[f, k], i, k = i, m.dof_parentid[i], k + 1
        sites = np.array([site for site, _ in self.feet], dtype=np.intp)
        bodies = np.array([body for _, body in self.feet], dtype=np.intp)
        return chains, sites, bodies, m.body_rootid[bodies].astype(np.intp)

    def contact_jacobian(self, data: mujoco.MjData, *, with_dot: bool = False):
        r"""[9x18] Jacobian of the rolling feet's contact points (and J̇_c q̇ [9]).

        The contact point of a sphere of radius r touching the ground below its centre moves,
        as a material point of the shank, with :math:`v = v_c + \omega \times (-r\hat z)
        = v_c + r\,\hat z \times \omega`, so :math:`J_c = J_p + r [\hat z]_\times J_r`
        (issue 2); [ẑ]× J_r has the rows (−J_r,y, J_r,x, 0). With ẑ fixed in the world,
        :math:`\dot J_c \dot q = \dot J_p \dot q + r\,\hat z \times \dot J_r \dot q`.
        Needs the kinematics (and, with ``with_dot``, the velocities) of ``data``; J_p, J_r
        and their derivatives are MuJoCo's mj_jac and mj_jacDot of the foot centres
        (`_foot_jacobians`).
        """
        J = np.empty((N_CONTACT, NQ))
        if with_dot:
            Jd_qd = np.empty(N_CONTACT)
            _contact_terms_into(data.cdof, data.cdof_dot, data.cvel, data.subtree_com,
                                data.site_xpos, data.qvel, *self._foot_chains,
                                self.foot_radius, J, Jd_qd)
            return J, Jd_qd
        jac = np.empty((2, N_CONTACT, NQ))
        _foot_jacobians(data.cdof, data.cdof, data.cvel, data.subtree_com, data.site_xpos,
                        *self._foot_chains, jac)  # two layers: cdof_dot, cvel not read
        _contact_jacobian_into(jac, self.foot_radius, J)
        return J

    # --- kinematics -------------------------------------------------------------------
    @cached_property
    def _robot_geoms(self) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
        """Ids, names and kinds of the geoms on the robot's bodies (static: read once)."""
        m = self.mj
        ids, names, kinds, unnamed = [], [], [], {}
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if body == 0:  # the world's geoms (the floor) are not the robot
                continue
            kind = GEOM_KINDS.get(int(m.geom_type[g]))
            if kind is None:
                raise RuntimeError(f"{MJCF_FILE}: geom {g} of body {m.body(body).name!r} has "
                                   f"type {int(m.geom_type[g])}; only "
                                   f"{sorted(GEOM_KINDS.values())} have a simple shape")
            name = m.geom(g).name
            if not name:
                k = unnamed.get(body, 0)
                unnamed[body] = k + 1
                name = f"{m.body(body).name}/{k}"
            ids.append(g)
            names.append(name)
            kinds.append(kind)
        return np.array(ids, dtype=np.intp), tuple(names), tuple(kinds)

    def geom_shapes(self, data: mujoco.MjData) -> GeomShapes:
        """Type, size, world pose and colour of every robot geom (after `set_state`).

        The single source of the robot's shapes for the 3D markers and the report's pictures.
        """
        ids, names, kinds = self._robot_geoms
        quat = np.empty((len(ids), 4))
        for row, g in enumerate(ids):
            mujoco.mju_mat2Quat(quat[row], data.geom_xmat[g])
        return GeomShapes(names=names, kinds=kinds, size=self.mj.geom_size[ids].copy(),
                          pos=data.geom_xpos[ids].copy(), quat_wxyz=quat,
                          rgba=self.mj.geom_rgba[ids].copy())

    def foot_centres(self, data: mujoco.MjData) -> np.ndarray:
        """[3x3] world positions of the foot sphere centres (after `set_state`)."""
        return data.site_xpos[self._foot_chains[1]]  # fancy indexing: a copy

    @cached_property
    def _foot_drop(self) -> np.ndarray:
        """[3] (0, 0, r): from a foot centre down to the point touching flat ground."""
        drop = np.array([0.0, 0.0, self.foot_radius])
        drop.setflags(write=False)
        return drop

    @cached_property
    def _base_body(self) -> int:
        return self.mj.body("base").id

    def contact_points(self, data: mujoco.MjData) -> np.ndarray:
        """[3x3] the points of the feet that touch flat ground: the centres moved down by r."""
        return self.foot_centres(data) - self._foot_drop

    def com(self, data: mujoco.MjData) -> np.ndarray:
        """[3] whole-body centre of mass (after `set_state`)."""
        return data.subtree_com[self._base_body].copy()

    def feet_fk(self, q) -> np.ndarray:
        """[3x3] analytic world positions of the foot centres at q (no MjData needed):
        q[0:3] + R(rpy) LegGeometry.fk of each leg, compiled (`_feet_fk`)."""
        out = np.empty((3, 3))
        _feet_fk(_check_vector("q", q, NQ), self._leg_params, out)
        return out

    @cached_property
    def _leg_params(self) -> np.ndarray:
        """[3 x 7] hip (3), yaw0, l0, l1, l2 of each leg, for `_feet_fk`."""
        return np.array([[*g.hip, g.yaw0, g.l0, g.l1, g.l2] for g in self.legs])

    def contact_points_fk(self, q) -> np.ndarray:
        """[3x3] analytic contact points at q: the foot centres moved down by the radius (the
        points of the rolling feet that touch flat ground)."""
        return self.feet_fk(q) - self._foot_drop

    def feet_ik(self, base_pose, foot_centres) -> np.ndarray:
        """[9] leg joint angles placing the foot centres [3x3, world] for a base pose [6].

        Raises ValueError naming the leg when a target is out of reach or needs a joint
        outside its limits.
        """
        base_pose = _check_vector("base_pose", base_pose, 6)
        foot_centres = np.asarray(foot_centres, dtype=np.float64).reshape(3, 3)
        R = rpy_matrix(base_pose[3:6])
        local = (foot_centres - base_pose[0:3]) @ R  # rows: Rᵀ (p - p_b)
        return np.concatenate([g.ik(p) for g, p in zip(self.legs, local)])


def constrained_acceleration(terms: RigidBodyTerms, force) -> tuple[np.ndarray, np.ndarray]:
    r"""q̈ [18] and the foot forces λ [9] of the support phase under a generalized force [18].

    The rigid-contact dynamics of DESIGN.md section 3, eq. (1) of [GEA] with the feet held:

    .. math:: M\ddot q + h = f + J_c^T\lambda,\qquad J_c\ddot q + \dot J_c\dot q = 0

    solved as one KKT system (f = Sᵀτ + d). The estimator's process model and the
    controller's delay compensation use it on the nominal model, so both predict alike.
    """
    M, J = _f64(terms.M), _f64(terms.J_c)
    force, h, Jd_qd = _f64(force), _f64(terms.h), _f64(terms.Jdot_qdot)
    n, m = M.shape[0], J.shape[0]
    if M.shape != (n, n) or J.shape != (m, n) or force.shape != (n,) or h.shape != (n,) or \
            Jd_qd.shape != (m,):
        raise ValueError(f"constrained_acceleration: expected M [n x n], J_c [m x n], h and "
                         f"force [n], Jdot_qdot [m], got {M.shape}, {J.shape}, {h.shape}, "
                         f"{force.shape}, {Jd_qd.shape}")
    At, b = np.empty((n + m, n + m)), np.empty(n + m)
    _kkt_system(M, J, force - h, Jd_qd, At, b)
    # LAPACK's dgesv, the routine np.linalg.solve calls (the same numbers on this project's
    # pinned wheels), without numpy's wrapping, which cost more than the solve
    sol, info = dgesv(At.T, b, overwrite_a=1, overwrite_b=1)[2:]
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return sol[:n], sol[n:]


@njit(cache=True, nogil=True)
def _kkt_system(M, J, rhs, Jd_qd, At, b):  # pragma: no cover - compiled
    """At [(n+m)²] ← the KKT matrix [[M, −J_cᵀ], [J_c, 0]] transposed (so At.T is it in
    column-major order, what LAPACK reads without a copy); b ← [rhs; −J̇_c q̇]."""
    n, m = M.shape[0], J.shape[0]
    for i in range(n + m):
        for j in range(n + m):
            At[i, j] = 0.0
    for i in range(n):
        for j in range(n):
            At[j, i] = M[i, j]
        b[i] = rhs[i]
    for i in range(m):
        for j in range(n):
            At[n + i, j] = -J[i, j]
            At[j, n + i] = J[i, j]
        b[n + i] = -Jd_qd[i]


def _cross2(a, b) -> float:
    """z component of the cross product of two planar vectors."""
    return float(a[0] * b[1] - a[1] * b[0])


def support_margin(com, contact_points) -> float:
    """Signed distance of the CoM's ground projection to the support triangle's nearest edge.

    Positive inside (there it is exactly the distance to the nearest edge), negative outside
    (the signed distance to the most violated edge's line). com [3] or [2]; contact_points [3x3]
    or [3x2]; only x and y are used.
    """
    p = np.asarray(com, dtype=np.float64)[:2]
    v = np.asarray(contact_points, dtype=np.float64)[:, :2]
    if v.shape != (3, 2):
        raise ValueError(f"contact_points: expected 3 feet, got shape {v.shape}")
    area2 = _cross2(v[1] - v[0], v[2] - v[0])
    if abs(area2) < 1e-12:
        raise ValueError("contact_points: the feet are collinear, no support triangle")
    if area2 < 0:  # make the triangle counter-clockwise so inward normals point left
        v = v[::-1]
    d = []
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        edge = b - a
        d.append(_cross2(edge, p - a) / np.linalg.norm(edge))
    return float(min(d))
