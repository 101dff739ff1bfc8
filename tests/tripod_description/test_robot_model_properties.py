"""robot_model.py against MuJoCo and geometry: mass scaling, the analytic contact points, the
KKT solution at a moving state, the support margin's invariances, and named input errors."""
import numpy as np
import pytest

from tripod_description import NQ, RobotModel
from tripod_description.robot_model import constrained_acceleration, support_margin

pytestmark = pytest.mark.core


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
