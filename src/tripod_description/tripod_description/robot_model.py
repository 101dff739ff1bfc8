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

from dataclasses import dataclass
from functools import cached_property
from importlib import resources

import mujoco
import numpy as np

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
_MASS_SCALE_MUST_BE_POSITIVE = "mass_scale must be a finite number > 0, got {!r}"


def _check_vector(name: str, a, n: int) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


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
    def load(cls, *, mass_scale: float = 1.0) -> "RobotModel":
        if not (np.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(_MASS_SCALE_MUST_BE_POSITIVE.format(mass_scale))
        xml = resources.files("tripod_description").joinpath(MJCF_FILE).read_text()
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
        J_c, Jdot_qdot = self.contact_jacobian(data, with_dot=True)
        return RigidBodyTerms(M=M, h=bias - data.qfrc_passive, J_c=J_c, Jdot_qdot=Jdot_qdot,
                              contact_points=self.contact_points(data) if geometry else None,
                              com=self.com(data) if geometry else None)

    def contact_jacobian(self, data: mujoco.MjData, *, with_dot: bool = False):
        r"""[9x18] Jacobian of the rolling feet's contact points (and J̇_c q̇ [9]).

        The contact point of a sphere of radius r touching the ground below its centre moves,
        as a material point of the shank, with :math:`v = v_c + \omega \times (-r\hat z)
        = v_c + r\,\hat z \times \omega`, so :math:`J_c = J_p + r [\hat z]_\times J_r`
        (issue 2); [ẑ]× J_r has the rows (−J_r,y, J_r,x, 0). With ẑ fixed in the world,
        :math:`\dot J_c \dot q = \dot J_p \dot q + r\,\hat z \times \dot J_r \dot q`.
        Needs the kinematics (and, with ``with_dot``, the velocities) of ``data``.
        """
        r, m = self.foot_radius, self.mj
        P, W = np.empty((N_CONTACT, NQ)), np.empty((N_CONTACT, NQ))  # translation, rotation
        for i, (site, body) in enumerate(self.feet):
            mujoco.mj_jac(m, data, P[3 * i:3 * i + 3], W[3 * i:3 * i + 3], data.site_xpos[site],
                          body)
        J = P
        J[0::3] -= r * W[1::3]
        J[1::3] += r * W[0::3]
        if not with_dot:
            return J
        Wd = np.empty((N_CONTACT, NQ))
        for i, (site, body) in enumerate(self.feet):  # W reused: J holds what it needs
            mujoco.mj_jacDot(m, data, W[3 * i:3 * i + 3], Wd[3 * i:3 * i + 3],
                             data.site_xpos[site], body)
        Jd_qd = W @ data.qvel                        # J̇_p q̇
        Jr_qd = Wd @ data.qvel                       # J̇_r q̇
        Jd_qd[0::3] -= r * Jr_qd[1::3]
        Jd_qd[1::3] += r * Jr_qd[0::3]
        return J, Jd_qd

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
        return data.site_xpos[[site for site, _ in self.feet]].copy()

    def contact_points(self, data: mujoco.MjData) -> np.ndarray:
        """[3x3] the points of the feet that touch flat ground: the centres moved down by r."""
        return self.foot_centres(data) - np.array([0.0, 0.0, self.foot_radius])

    def com(self, data: mujoco.MjData) -> np.ndarray:
        """[3] whole-body centre of mass (after `set_state`)."""
        return data.subtree_com[self.mj.body("base").id].copy()

    def feet_fk(self, q) -> np.ndarray:
        """[3x3] analytic world positions of the foot centres at q (no MjData needed)."""
        q = _check_vector("q", q, NQ)
        R = rpy_matrix(q[3:6])
        return np.array([q[0:3] + R @ g.fk(q[s]) for g, s in zip(self.legs, LEG_SLICES)])

    def contact_points_fk(self, q) -> np.ndarray:
        """[3x3] analytic contact points at q: the foot centres moved down by the radius (the
        points of the rolling feet that touch flat ground)."""
        return self.feet_fk(q) - np.array([0.0, 0.0, self.foot_radius])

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
    M, J = terms.M, terms.J_c
    n, m = M.shape[0], J.shape[0]
    A = np.zeros((n + m, n + m))
    A[:n, :n], A[:n, n:], A[n:, :n] = M, -J.T, J
    b = np.concatenate([np.asarray(force, dtype=np.float64) - terms.h, -terms.Jdot_qdot])
    sol = np.linalg.solve(A, b)
    return sol[:n], sol[n:]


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
