"""The MJCF and RobotModel (issue 2): structure, standing, IK/FK, dynamics, Jacobians, margin.

robot_model.py against MuJoCo and geometry: mass scaling, the analytic contact points, the
KKT solution at a moving state, the support margin's invariances, and named input errors.
"""
import xml.etree.ElementTree as ET
from importlib import resources

import mujoco
import numpy as np
import pytest

from tripod_description import (
    ACTUATED_JOINTS,
    COORDINATES,
    LEG_SLICES,
    NQ,
    NU,
    RobotModel,
    UnreachableError,
    support_margin,
)
from tripod_description.robot_model import MJCF_FILE, constrained_acceleration
from tripod_sim.plant import Plant

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


SQUARE_HALF_SIDE_M = 0.045  # the paper's 9 cm square, centred on the stance point
MARGIN_M = 0.010            # reach this much beyond the square


def random_state(robot, rng, *, spread=0.3):
    """A state inside the joint limits, near the stance, with random velocities."""
    q = robot.stance_q()
    q[:6] += rng.uniform(-0.05, 0.05, 6)
    lo, hi = robot.joint_ranges[6:].T
    q[6:] = np.clip(q[6:] + rng.uniform(-spread, spread, NU), lo + 0.05, hi - 0.05)
    return q, rng.normal(0.0, 1.0, NQ)


def test_model_structure(robot):
    m = robot.mj
    assert (m.nq, m.nv, m.nu) == (18, 18, 12)
    # read from the MJCF, not from the model's constants: one scalar joint per coordinate,
    # in the order of COORDINATES (qpos and qvel index = place in COORDINATES) ...
    assert tuple(m.joint(j).name for j in range(m.njnt)) == COORDINATES
    assert m.jnt_qposadr.tolist() == list(range(18)) == m.jnt_dofadr.tolist()
    # ... and one motor per actuated joint in the order of ACTUATED_JOINTS: Plant.step writes
    # tau straight into data.ctrl, so motor k must drive coordinate 6 + k
    motors = tuple(m.joint(int(j)).name for j in m.actuator_trnid[:, 0])
    assert motors == ACTUATED_JOINTS
    assert m.jnt_qposadr[m.actuator_trnid[:, 0]].tolist() == list(range(6, 18))
    assert not set(motors) & set(COORDINATES[:6]), "base coordinates must be unactuated"
    assert m.jnt_type[:3].tolist() == [mujoco.mjtJoint.mjJNT_SLIDE] * 3
    assert m.jnt_type[3:].tolist() == [mujoco.mjtJoint.mjJNT_HINGE] * 15
    # the mass MuJoCo compiled is the sum of the masses the MJCF states, each geom's (none
    # is left to a density): base 4.0, 3 legs x (0.15 + 0.45 + 0.20 + 0.05), arm 0.5 + 0.4
    # + 0.3 + 0.3 = 8.05 kg
    xml = ET.fromstring(resources.files("tripod_description").joinpath(MJCF_FILE).read_text())
    geoms = [g for b in xml.find("worldbody").iter("body") for g in b.findall("geom")]
    assert all(g.get("mass") is not None for g in geoms)
    assert robot.total_mass == pytest.approx(sum(float(g.get("mass")) for g in geoms), rel=1e-12)
    assert robot.total_mass == pytest.approx(4.0 + 3 * (0.15 + 0.45 + 0.20 + 0.05) + 1.5)
    for name in ("imu", "leg1_foot", "leg2_foot", "leg3_foot"):
        m.site(name)  # raises KeyError if missing
    assert np.all(robot.torque_limits > 0)


def test_stance_keyframe_is_the_ik_of_the_stance(robot):
    q = robot.stance_q()
    angles = np.deg2rad([0.0, 120.0, -120.0])
    contacts = np.stack([0.30 * np.cos(angles), 0.30 * np.sin(angles), np.zeros(3)], axis=1)
    centres = contacts + [0.0, 0.0, robot.foot_radius]
    # 1e-9 rad: the keyframe is written to 10 decimals.
    np.testing.assert_allclose(robot.feet_ik(q[:6], centres), q[6:15], atol=1e-9)
    assert q[2] == pytest.approx(0.11)


def test_analytic_fk_matches_mujoco(robot):
    rng = np.random.default_rng(1)
    data = robot.make_data()
    for _ in range(20):
        q, qd = random_state(robot, rng)
        robot.set_state(data, q, qd)
        # Both are exact; only rounding separates them.
        np.testing.assert_allclose(robot.feet_fk(q), robot.foot_centres(data), atol=1e-12)


def test_robot_stands_five_seconds_under_joint_pd(robot):
    plant = Plant(robot)
    q0 = robot.stance_q()
    kp, kd = 300.0, 5.0  # stiff enough that the gravity sag settles within 0.5 s

    def hold():
        return plant.step(kp * (q0[6:] - plant.q[6:]) - kd * plant.qd[6:])

    for _ in range(250):  # settle into the contacts for 0.5 s
        hold()
    z0, c0 = plant.q[2], robot.contact_points(plant.data).copy()
    z, slip = [], 0.0
    for _ in range(2500):  # 5 s at 500 Hz
        assert hold() == ""
        z.append(plant.q[2] - z0)
        c = robot.contact_points(plant.data)
        slip = max(slip, np.linalg.norm((c - c0)[:, :2], axis=1).max())
        assert all(plant.feet_in_contact())
    # Measured 0.13 mm of height change and 0.33 mm of foot creep (soft contacts) over the
    # 5 s, deterministic. The PD settles a 1.6 mm gravity sag in the first 0.5 s: after it,
    # the height must hold to a third of that sag (0.5 mm; a robot that sinks or falls moves
    # by centimetres), and no contact point may creep 0.5 mm (a slipping foot slides by
    # millimetres; 0.5 mm is a sixth of the scenario's 3 mm slip limit).
    assert np.max(np.abs(z)) < 0.5e-3
    assert slip < 0.5e-3


def square_base_poses(robot, n_per_side=200):
    """Base poses along the 9 cm square plus margin, and along the way in from the centre."""
    a = SQUARE_HALF_SIDE_M + MARGIN_M
    corners = np.array([[0, 0], [a, -a], [a, a], [-a, a], [-a, -a], [a, -a]])
    s = np.linspace(0.0, 1.0, n_per_side)[:, None]
    xy = np.concatenate([p + s * (q - p) for p, q in zip(corners[:-1], corners[1:])])
    poses = np.tile(robot.stance_q()[:6], (len(xy), 1))
    poses[:, :2] = xy
    return poses


def test_leg_ik_stays_inside_limits_along_the_square(robot):
    q0 = robot.stance_q()
    centres = robot.feet_fk(q0)
    lo, hi = robot.joint_ranges[6:15].T
    worst_margin, min_knee = np.inf, np.inf
    for pose in square_base_poses(robot):
        legs = robot.feet_ik(pose, centres)
        worst_margin = min(worst_margin, np.min(legs - lo), np.min(hi - legs))
        min_knee = min(min_knee, legs[2::3].min())
    assert worst_margin > 0.1  # rad: at least ~6 degrees from every limit
    assert min_knee > 0.5      # rad: the knee stays well away from straight (0)


def test_ik_then_fk_returns_the_target(robot):
    rng = np.random.default_rng(2)
    for _ in range(500):
        q, _ = random_state(robot, rng, spread=0.6)
        target = robot.feet_fk(q)
        legs = robot.feet_ik(q[:6], target)
        q2 = q.copy()
        q2[6:15] = legs
        # Closed-form IK: only floating-point rounding remains.
        np.testing.assert_allclose(robot.feet_fk(q2), target, atol=1e-9)


def test_base_pose_from_feet_inverts_the_leg_kinematics(robot):
    """The rigid fit of the three feet gives back the base pose that placed them (the
    estimator's re-initialization): exact up to rounding for consistent points."""
    from tripod_description.stance import base_pose_from_feet
    rng = np.random.default_rng(5)
    for _ in range(200):
        q, _ = random_state(robot, rng, spread=0.4)
        q[3:6] = rng.uniform(-0.3, 0.3, 3)  # tilted and turned well beyond a stance
        np.testing.assert_allclose(base_pose_from_feet(robot, robot.feet_fk(q), q[6:]),
                                   q[:6], atol=1e-10)


@pytest.mark.parametrize("target, match", [
    ([0.60, 0.0, 0.015], "reach is"),     # far beyond l1 + l2
    ([0.13, 0.0, 0.05], "leg1_knee"),     # 5 cm from the pitch axis: knee beyond 150 deg
    ([-0.10, 0.0, 0.015], "leg1_hip_yaw"),  # behind the hip: yaw limit
])
def test_unreachable_targets_raise(robot, target, match):
    centres = robot.feet_fk(robot.stance_q())
    centres[0] = target
    with pytest.raises(UnreachableError, match=match):
        robot.feet_ik(robot.stance_q()[:6], centres)


def test_mass_matrix_and_bias_match_mujoco_inverse_dynamics():
    robot = RobotModel.load()
    # Without contacts, M q̈ + h is the whole generalized force (no constraint force).
    robot.mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    # mj_inverse adds the implicit-damping term dt·D·q̈ under implicit integrators; compare
    # the continuous-time model of eq. (1) [GEA] under the Euler integrator.
    robot.mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    rng = np.random.default_rng(3)
    data, inv = robot.make_data(), robot.make_data()
    for _ in range(30):
        q, qd = random_state(robot, rng)
        qdd = rng.normal(0.0, 5.0, NQ)
        t = robot.terms(data, q, qd)
        np.testing.assert_allclose(t.M, t.M.T, atol=1e-14)
        assert np.linalg.eigvalsh(t.M).min() > 0
        inv.qpos[:], inv.qvel[:], inv.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(robot.mj, inv)
        # Forces are O(10 N); both sides are exact rigid-body algorithms: 1e-8 is rounding.
        np.testing.assert_allclose(t.M @ qdd + t.h, inv.qfrc_inverse, atol=1e-8)


def material_contact_points(robot, data, q, bodies_and_points):
    robot.set_state(data, q, np.zeros(NQ))
    out = []
    for body, local in bodies_and_points:
        out.append(data.xpos[body] + data.xmat[body].reshape(3, 3) @ local)
    return np.concatenate(out)


def test_contact_jacobian_is_the_rolling_contact_point_velocity(robot):
    """J_c q̇ is the velocity of the shank's material point that touches the ground."""
    rng = np.random.default_rng(4)
    data = robot.make_data()
    eps = 1e-6
    for _ in range(10):
        q, qd = random_state(robot, rng)
        robot.set_state(data, q, qd)
        J = robot.contact_jacobian(data)
        contacts = robot.contact_points(data)
        frames = []
        for i, leg in enumerate(("leg1", "leg2", "leg3")):
            body = int(robot.mj.site(f"{leg}_foot").bodyid[0])
            R = data.xmat[body].reshape(3, 3)
            frames.append((body, R.T @ (contacts[i] - data.xpos[body])))
        plus = material_contact_points(robot, data, q + eps * qd, frames)
        minus = material_contact_points(robot, data, q - eps * qd, frames)
        # Central difference: truncation O(eps²·|q̇|²) ~ 1e-12, rounding ~ 1e-16/eps = 1e-10.
        np.testing.assert_allclose(J @ qd, (plus - minus) / (2 * eps), atol=1e-7)


def test_contact_jacobian_derivative_matches_finite_differences(robot):
    rng = np.random.default_rng(5)
    data = robot.make_data()
    eps = 1e-6
    for _ in range(10):
        q, qd = random_state(robot, rng)
        robot.set_state(data, q, qd)
        _, jd_qd = robot.contact_jacobian(data, with_dot=True)
        robot.set_state(data, q + eps * qd, qd)
        Jp = robot.contact_jacobian(data)
        robot.set_state(data, q - eps * qd, qd)
        Jm = robot.contact_jacobian(data)
        # J̇ q̇ = (∂J/∂q · q̇) q̇; same error budget as the Jacobian check above.
        np.testing.assert_allclose(jd_qd, (Jp - Jm) @ qd / (2 * eps), atol=1e-6)


def test_contact_points_lie_on_the_ground_at_stance(robot):
    data = robot.make_data()
    robot.set_state(data, robot.stance_q(), np.zeros(NQ))
    np.testing.assert_allclose(robot.contact_points(data)[:, 2], 0.0, atol=1e-9)


def test_support_margin_of_a_hand_built_triangle():
    # Right triangle (0,0), (4,0), (0,3): the incircle has radius (3+4-5)/2 = 1 at (1, 1).
    tri = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    assert support_margin([1.0, 1.0, 0.7], tri) == pytest.approx(1.0)
    assert support_margin([1.0, 0.25], tri) == pytest.approx(0.25)  # nearest edge y = 0
    assert support_margin([1.0, 0.25], tri[::-1]) == pytest.approx(0.25)  # either winding
    assert support_margin([2.0, -0.5], tri) == pytest.approx(-0.5)  # outside, below y = 0
    with pytest.raises(ValueError, match="collinear"):
        support_margin([0, 0], np.array([[0, 0, 0], [1, 1, 0], [2, 2, 0]], dtype=float))


def test_support_margin_at_stance_and_with_the_com_pushed_out(robot):
    data = robot.make_data()
    robot.set_state(data, robot.stance_q(), np.zeros(NQ))
    feet, com = robot.contact_points(data), robot.com(data)
    # Feet on a 0.30 m circle: the equilateral triangle's inradius is 0.15 m, and the stance
    # CoM sits on the centre (the model is symmetric in y and balanced in x to < 1 mm).
    assert support_margin(com, feet) == pytest.approx(0.15, abs=1e-3)
    # The back edge is the line x = -0.15 m: a CoM at x = -0.20 m is 0.05 m outside.
    assert support_margin(com + [-0.20, 0.0, 0.0], feet) == pytest.approx(-0.05, abs=1e-3)


def test_mass_scale_scales_masses_only():
    scaled = RobotModel.load(mass_scale=1.2)
    assert scaled.total_mass == pytest.approx(1.2 * RobotModel.load().total_mass)
    with pytest.raises(ValueError, match="mass_scale"):
        RobotModel.load(mass_scale=0.0)


def test_state_vectors_are_checked(robot):
    with pytest.raises(ValueError, match=r"q: expected shape \(18,\)"):
        robot.set_state(robot.make_data(), np.zeros(17), np.zeros(18))


def test_leg_slices_follow_the_canonical_names():
    for i, s in enumerate(LEG_SLICES):
        assert all(n.startswith(f"leg{i + 1}_") for n in COORDINATES[s])


def _moving_state(robot, seed=0):
    rng = np.random.default_rng(seed)
    q = robot.stance_q()
    q[3:6] += [0.1, -0.08, 0.4]
    q[6:] += rng.uniform(-0.2, 0.2, 12)
    return q, rng.uniform(-2.0, 2.0, NQ)


@pytest.mark.parametrize("scale", [1.3, 2.0])
def test_mass_scale_scales_every_mass_and_inertia(robot, scale):
    # M is linear in the masses and inertias: scaling all of them by k scales M by k, except
    # the motors' armature on the diagonal (a property of the drive, not of a body); the
    # centre of mass does not move (mj_setConst recomputed the subtree masses)
    heavy = RobotModel.load(mass_scale=scale)
    assert heavy.mass_scale == scale
    assert heavy.total_mass == pytest.approx(scale * robot.total_mass, rel=1e-12)
    np.testing.assert_allclose(heavy.mj.body_inertia, scale * robot.mj.body_inertia, rtol=1e-12)
    q, qd = _moving_state(robot)
    t0 = robot.terms(robot.make_data(), q, qd)
    t1 = heavy.terms(heavy.make_data(), q, qd)
    armature = np.diag(robot.mj.dof_armature)
    np.testing.assert_allclose(t1.M - armature, scale * (t0.M - armature), rtol=1e-10,
                               atol=1e-12)
    np.testing.assert_allclose(t1.com, t0.com, atol=1e-12)
    np.testing.assert_allclose(t1.J_c, t0.J_c, atol=1e-12)  # kinematics untouched


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_mass_scale_is_refused_with_the_value(scale):
    with pytest.raises(ValueError, match=rf"mass_scale must be a finite number > 0, got {scale}"):
        RobotModel.load(mass_scale=scale)


def test_analytic_contact_points_are_mujocos(robot):
    # contact_points_fk (no MjData) against MuJoCo's foot sites moved down by the radius
    q, qd = _moving_state(robot, seed=1)
    d = robot.make_data()
    robot.set_state(d, q, qd)
    np.testing.assert_allclose(robot.contact_points_fk(q), robot.contact_points(d), atol=1e-12)
    np.testing.assert_allclose(robot.contact_points_fk(q)[:, 2],
                               robot.feet_fk(q)[:, 2] - robot.foot_radius, atol=0)
    np.testing.assert_allclose(robot.contact_points_fk(q)[:, :2], robot.feet_fk(q)[:, :2],
                               atol=0)


def test_constrained_acceleration_solves_both_equations_at_a_moving_state(robot):
    # at q̇ ≠ 0 the J̇_c q̇ term matters: both residuals vanish to rounding
    q, qd = _moving_state(robot, seed=2)
    terms = robot.terms(robot.make_data(), q, qd)
    f = np.random.default_rng(3).normal(scale=5.0, size=NQ)
    qdd, lam = constrained_acceleration(terms, f)
    assert np.abs(terms.Jdot_qdot).max() > 0.1  # the term is not negligible here
    np.testing.assert_allclose(terms.J_c @ qdd + terms.Jdot_qdot, 0.0, atol=1e-9)
    np.testing.assert_allclose(terms.M @ qdd + terms.h, f + terms.J_c.T @ lam, atol=1e-8)


def test_shape_errors_name_the_argument(robot):
    d = robot.make_data()
    with pytest.raises(ValueError, match=r"^q: expected shape \(18,\), got \(17,\)"):
        robot.set_state(d, np.zeros(17), np.zeros(18))
    with pytest.raises(ValueError, match=r"^qd: expected shape \(18,\), got \(3,\)"):
        robot.set_state(d, robot.stance_q(), np.zeros(3))
    with pytest.raises(ValueError, match=r"^q: expected shape \(18,\), got \(16,\)"):
        robot.terms(d, np.zeros(16), np.zeros(18))
    with pytest.raises(ValueError, match=r"^qd: expected shape \(18,\), got \(19,\)"):
        robot.terms(d, robot.stance_q(), np.zeros(19))
    with pytest.raises(ValueError, match=r"^q: expected shape \(18,\), got \(5,\)"):
        robot.feet_fk(np.zeros(5))
    with pytest.raises(ValueError, match=r"^base_pose: expected shape \(6,\), got \(7,\)"):
        robot.feet_ik(np.zeros(7), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"^contact_points: expected 3 feet"):
        support_margin(np.zeros(2), np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"^contact_points: the feet are collinear"):
        support_margin(np.zeros(2), [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])


EQUILATERAL = np.array([[1.0, 0.0], [np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)],
                        [np.cos(4 * np.pi / 3), np.sin(4 * np.pi / 3)]])  # circumradius 1


@pytest.mark.parametrize("offset", [(0.0, 0.0), (40.0, -25.0)])
@pytest.mark.parametrize("order", [[0, 1, 2], [2, 1, 0], [1, 0, 2]])
def test_support_margin_is_the_inradius_at_the_centre_wherever_and_however_ordered(
        offset, order):
    # the centre of an equilateral triangle of circumradius 1 is 1/2 from every edge; the
    # margin does not depend on where the triangle is or in which order the feet come
    feet = EQUILATERAL[order] + offset
    assert support_margin(np.array(offset), feet) == pytest.approx(0.5, abs=1e-12)
    # a point 0.2 beyond the edge opposite foot 0 (the edge x = −1/2): margin −0.2
    p = np.array([-0.7, 0.0]) + offset
    assert support_margin(p, feet) == pytest.approx(-0.2, abs=1e-12)
    # 3-D inputs: only x and y count
    feet3 = np.column_stack([feet, [5.0, -3.0, 1.0]])
    assert support_margin(np.array([*offset, 9.0]), feet3) == pytest.approx(0.5, abs=1e-12)


def test_terms_carry_the_geometry_only_when_asked(robot):
    q, qd = _moving_state(robot, seed=4)
    d = robot.make_data()
    full = robot.terms(d, q, qd)
    np.testing.assert_allclose(full.contact_points, robot.contact_points_fk(q), atol=1e-12)
    np.testing.assert_allclose(full.com, robot.com(d), atol=0)
    # the centre of mass is the mass-weighted mean of the bodies' centres
    m = robot.mj.body_mass
    np.testing.assert_allclose(full.com, (m[:, None] * d.xipos).sum(0) / m.sum(), atol=1e-12)
    bare = robot.terms(d, q, qd, geometry=False)
    assert bare.contact_points is None and bare.com is None
    np.testing.assert_array_equal(bare.M, full.M)


def test_terms_depend_on_the_state_only_not_on_the_scratch_data(robot):
    # M, h, J_c and J̇_c q̇ are functions of (q, q̇): a scratch MjData that a full forward pass
    # at another state left with accelerations and forces gives the same terms as a fresh one
    import mujoco
    q, qd = _moving_state(robot, seed=5)
    used = robot.make_data()
    q2, qd2 = _moving_state(robot, seed=6)
    used.qpos[:], used.qvel[:] = q2, qd2
    used.ctrl[:] = 0.5 * robot.torque_limits
    mujoco.mj_forward(robot.mj, used)
    assert np.abs(used.qacc).max() > 1.0
    fresh = robot.terms(robot.make_data(), q, qd)
    again = robot.terms(used, q, qd)
    for name in ("M", "h", "J_c", "Jdot_qdot", "contact_points", "com"):
        np.testing.assert_allclose(getattr(again, name), getattr(fresh, name), rtol=1e-12,
                                   atol=1e-12, err_msg=name)


# --- the compiled terms against MuJoCo's functions and the numpy formulas (issue 24) ------
def _mujoco_terms(robot, d, q, qd):
    """M, h, J_c, J̇_c q̇ written out with MuJoCo's own functions (mj_jac, mj_jacDot per foot)
    and numpy, as robot_model computed them before its kernels."""
    import mujoco
    m, r = robot.mj, robot.foot_radius
    d.qpos[:], d.qvel[:] = q, qd
    for stage in (mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_crb):
        stage(m, d)
    M = np.empty((NQ, NQ))
    mujoco.mj_fullM(m, d, M)
    mujoco.mj_comVel(m, d)
    bias = np.empty(NQ)
    mujoco.mj_rne(m, d, 0, bias)
    mujoco.mj_passive(m, d)
    P, W, Pd, Wd = (np.empty((9, NQ)) for _ in range(4))
    for i, (site, body) in enumerate(robot.feet):
        rows = slice(3 * i, 3 * i + 3)
        mujoco.mj_jac(m, d, P[rows], W[rows], d.site_xpos[site], body)
        mujoco.mj_jacDot(m, d, Pd[rows], Wd[rows], d.site_xpos[site], body)
    J = P.copy()
    J[0::3] -= r * W[1::3]
    J[1::3] += r * W[0::3]
    Jd_qd, Jr_qd = Pd @ d.qvel, Wd @ d.qvel
    Jd_qd[0::3] -= r * Jr_qd[1::3]
    Jd_qd[1::3] += r * Jr_qd[0::3]
    return M, bias - d.qfrc_passive, J, Jd_qd


@pytest.mark.parametrize("seed", range(5))
def test_terms_are_mujocos_jacobians_bit_for_bit(robot, seed):
    # the contact Jacobian's kernel writes mj_jac's and mj_jacDot's products in their order:
    # the same bits (any slip in a cross product or a chain would be O(1), not 1 ulp); at
    # large, moving states so that every dof of each chain contributes
    q, qd = _moving_state(robot, seed=10 + seed)
    mine = robot.terms(robot.make_data(), q, qd)
    theirs = _mujoco_terms(robot, robot.make_data(), q, qd)
    for name, expected in zip(("M", "h", "J_c", "Jdot_qdot"), theirs):
        np.testing.assert_array_equal(getattr(mine, name), expected, err_msg=name)
    d = robot.make_data()
    robot.set_state(d, q, qd)
    np.testing.assert_array_equal(robot.contact_jacobian(d), theirs[2])  # without J̇ too
    J, Jd_qd = robot.contact_jacobian(d, with_dot=True)
    np.testing.assert_array_equal(J, theirs[2])
    np.testing.assert_array_equal(Jd_qd, theirs[3])


def _kkt_numpy(terms, f):
    """The KKT system of constrained_acceleration assembled and solved by numpy (LAPACK)."""
    M, J = terms.M, terms.J_c
    A = np.block([[M, -J.T], [J, np.zeros((9, 9))]])
    sol = np.linalg.solve(A, np.concatenate([f - terms.h, -terms.Jdot_qdot]))
    return sol[:NQ], sol[NQ:]


@pytest.mark.parametrize("seed", range(3))
def test_constrained_acceleration_is_numpys_kkt_solution(robot, seed):
    # the solve is LAPACK's dgesv (scipy's), the routine numpy's solve calls; measured bit
    # for bit on the pinned wheels. The tolerance (1e-12 relative) leaves room for another BLAS
    # build's rounding
    # while any error in assembling the system (a sign, a transposed block) is O(1)
    q, qd = _moving_state(robot, seed=20 + seed)
    terms = robot.terms(robot.make_data(), q, qd)
    f = np.random.default_rng(seed).normal(scale=5.0, size=NQ)
    for got, expected in zip(constrained_acceleration(terms, f), _kkt_numpy(terms, f)):
        np.testing.assert_allclose(got, expected, rtol=1e-12,
                                   atol=1e-12 * np.abs(expected).max())


def test_constrained_acceleration_keeps_numpys_answers_to_bad_systems(robot):
    # a NaN in the terms gives NaN (as numpy's solve did): the estimator's process model
    # treats that prediction as failed; a singular system raises LinAlgError, which it
    # catches
    from dataclasses import replace
    q, qd = _moving_state(robot, seed=7)
    terms = robot.terms(robot.make_data(), q, qd)
    M = terms.M.copy()
    M[0, 0] = np.nan
    qdd, lam = constrained_acceleration(replace(terms, M=M), np.zeros(NQ))
    assert np.isnan(qdd).any() and qdd.shape == (NQ,) and lam.shape == (9,)
    with pytest.raises(np.linalg.LinAlgError):
        constrained_acceleration(replace(terms, M=np.zeros((NQ, NQ)),
                                         J_c=np.zeros((9, NQ))), np.zeros(NQ))


@pytest.mark.parametrize("seed", range(3))
def test_feet_fk_is_the_numpy_composition_of_the_leg_geometry_bit_for_bit(robot, seed):
    # the compiled feet_fk against geometry.rpy_matrix and LegGeometry.fk composed in numpy,
    # as feet_fk computed it before: the same bits, at large base angles and joint angles
    from tripod_description.geometry import rpy_matrix
    from tripod_description.robot_model import LEG_SLICES
    rng = np.random.default_rng(30 + seed)
    for _ in range(50):
        q = robot.stance_q() + rng.normal(0.0, 0.4, NQ)
        R = rpy_matrix(q[3:6])
        expected = np.array([q[0:3] + R @ g.fk(q[s]) for g, s in zip(robot.legs, LEG_SLICES)])
        np.testing.assert_array_equal(robot.feet_fk(q), expected)
