"""Constrained inverse dynamics (DESIGN.md section 3, issue 3 build item 2).

inverse_dynamics.py: the pseudo-inverse/null-space factorization on full and deficient rank,
and the friction cone report recomputed from the forces it returns.
"""
import dataclasses

import mujoco
import numpy as np
import pytest

from tripod_controller.inverse_dynamics import (
    TANGENTIAL_ROWS,
    ConstrainedInverseDynamics,
    _pinv_and_null,
)

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


S = np.hstack([np.zeros((12, 6)), np.eye(12)])  # the actuation selector [0 I₁₂]


def _rigid_contact_acceleration(terms, tau):
    """q̈ of M q̈ + h = Sᵀτ + J_cᵀλ, J_c q̈ = −J̇_c q̇ (hard contacts, KKT system)."""
    M, J = terms.M, terms.J_c
    K = np.block([[M, -J.T], [J, np.zeros((9, 9))]])
    sol = np.linalg.solve(K, np.concatenate([S.T @ tau - terms.h, -terms.Jdot_qdot]))
    return sol[:18], sol[18:]


def test_P_St_has_rank_9_of_12(robot, standing_plant):
    J = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd).J_c
    P = np.eye(18) - np.linalg.pinv(J) @ J
    sv = np.linalg.svd(P @ S.T, compute_uv=False)
    assert np.sum(sv > 1e-8 * sv[0]) == 9
    # P is an orthogonal projector and Sᵀ has orthonormal columns: no singular value above 1.
    # Measured sv[8] = 0.925 and sv[9] = 1.1e-15 (rounding, a few eps): the gap is seven
    # orders of magnitude on either side of rcond 1e-8, so the rank it gives is safe.
    assert sv[0] <= 1.0 + 1e-12
    assert sv[8] > 0.1 and sv[9] < 1e-10


def _textbook(terms, qdd_star, rcond=1e-8):
    """Steps (1)-(4) written with numpy's pseudo-inverses, as DESIGN.md section 3 states them
    (and as the first implementation computed them): P = I − J⁺J, τ₀ = (P Sᵀ)⁺ P b, the null
    space of P Sᵀ from its SVD, z by least squares."""
    M, h, J = terms.M, terms.h, terms.J_c
    J_pinv = np.linalg.pinv(J)
    P = np.eye(18) - J_pinv @ J
    qdd_c = P @ qdd_star - J_pinv @ terms.Jdot_qdot
    b = M @ qdd_c + h
    U, sv, Vt = np.linalg.svd(P @ S.T, full_matrices=True)
    r = int(np.sum(sv > rcond * sv[0]))
    tau = Vt[:r].T @ ((U[:, :r].T @ (P @ b)) / sv[:r])
    lam = np.linalg.pinv(J.T) @ (b - S.T @ tau)
    N = Vt[r:].T
    G = -np.linalg.pinv(J.T) @ (S.T @ N)
    z = np.linalg.lstsq(G[TANGENTIAL_ROWS], -lam[TANGENTIAL_ROWS], rcond=None)[0]
    return tau + N @ z, qdd_c, (lam + G @ z).reshape(3, 3)


def test_one_factorization_gives_the_textbook_pseudo_inverses(robot, standing_plant):
    """Issue 10: the QR-based implementation gives the same torques, accelerations and forces
    as the pseudo-inverse formulas to 1e-9 (measured 2e-13) on states around the stance."""
    idm = ConstrainedInverseDynamics(robot)
    rng = np.random.default_rng(5)
    d = robot.make_data()
    for _ in range(50):
        q = standing_plant.q + rng.normal(0.0, 0.02, 18)
        qd = rng.normal(0.0, 0.3, 18)
        terms = robot.terms(d, q, qd)
        qdd_star = rng.normal(0.0, 5.0, 18)
        r = idm.compute(terms, qdd_star)
        tau, qdd_c, forces = _textbook(terms, qdd_star)
        np.testing.assert_allclose(r.tau_unsaturated, tau, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.qdd_c, qdd_c, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.foot_forces, forces, rtol=0, atol=1e-9)


def test_torques_produce_the_constraint_consistent_acceleration(robot, standing_plant):
    """With the rigid-contact dynamics of the same model, τ yields exactly q̈*_c (and the
    reported forces are the contact forces); round-off only, so 1e-8 relative."""
    idm = ConstrainedInverseDynamics(robot)
    rng = np.random.default_rng(3)
    terms = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)
    for _ in range(5):
        r = idm.compute(terms, rng.normal(0.0, 2.0, 18), standing_plant.qd)
        assert not r.saturated
        qdd, lam = _rigid_contact_acceleration(terms, r.tau)
        np.testing.assert_allclose(qdd, r.qdd_c, atol=1e-8 * np.abs(r.qdd_c).max())
        # 30 N: a foot's largest load here (measured 25-28 N), so 1e-8 relative, as for q̈;
        # measured 3e-14 N
        np.testing.assert_allclose(lam.reshape(3, 3), r.foot_forces, atol=1e-8 * 30)


def test_reported_forces_match_mujoco_contact_forces(robot, standing_plant):
    """On the soft-contact plant, the forces MuJoCo computes for τ agree with the reported
    ones. Measured within 0.04 N of 26 N normal loads (the soft contacts give a little along
    the normal); 0.3 N is about 1 % of a foot's load."""
    idm = ConstrainedInverseDynamics(robot)
    rng = np.random.default_rng(4)
    d = standing_plant.data
    feet = [robot.mj.geom(f"leg{i}_foot").id for i in (1, 2, 3)]
    for _ in range(3):
        terms = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)
        r = idm.compute(terms, rng.normal(0.0, 1.0, 18), standing_plant.qd)
        d.ctrl[:] = r.tau
        d.qfrc_applied[:] = 0.0
        mujoco.mj_forward(robot.mj, d)
        F = np.zeros((3, 3))
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            mujoco.mj_contactForce(robot.mj, d, i, f6)
            leg = feet.index(c.geom2 if c.geom2 in feet else c.geom1)
            F[leg] += c.frame.reshape(3, 3).T @ f6[:3]   # force on the foot, world frame
        np.testing.assert_allclose(F, r.foot_forces, atol=0.3)
        assert r.in_friction_cone


def test_internal_forces_are_spent_on_the_tangential_forces(robot, standing_plant):
    """Both torques give the same P Sᵀτ (the same motion), but the minimum-norm one splays
    the feet; with the null space used the feet carry almost no tangential force at rest."""
    terms = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)
    qdd0 = np.zeros(18)
    tangential = ConstrainedInverseDynamics(robot).compute(terms, qdd0, standing_plant.qd)
    plain = ConstrainedInverseDynamics(robot, minimise_tangential=False).compute(
        terms, qdd0, standing_plant.qd)
    J = terms.J_c
    P = np.eye(18) - np.linalg.pinv(J) @ J
    np.testing.assert_allclose(P @ S.T @ tangential.tau, P @ S.T @ plain.tau, atol=1e-9)
    # At rest gravity is vertical: the feet's tangential forces are internal forces only, the
    # three directions of the null space of P Sᵀ, which z cancels to rounding (measured
    # 3e-13 of the 26 N loads). The minimum-norm torque splays the feet with 14 N each
    # (measured ratio 0.53).
    assert tangential.friction_ratio_max < 1e-6
    assert plain.friction_ratio_max > 0.25


def test_friction_cone_and_saturation_are_reported(robot, standing_plant):
    terms = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)
    idm = ConstrainedInverseDynamics(robot)
    # 30 m/s² of the base along x needs ~240 N of friction against ~80 N of weight. The leg
    # accelerations must come with it (J_c q̈ = 0), else P projects most of the push away.
    push = np.zeros(18)
    push[0] = 30.0
    J = terms.J_c
    push[6:15] = -np.linalg.solve(J[:, 6:15], J @ push)
    r = idm.compute(terms, push, standing_plant.qd)
    assert not r.in_friction_cone
    assert r.saturated
    assert np.all(np.abs(r.tau) <= robot.torque_limits)
    assert np.any(np.abs(r.tau_unsaturated) > robot.torque_limits)


def test_bad_input_is_rejected(robot, standing_plant):
    terms = robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)
    with pytest.raises(ValueError, match="qdd_star"):
        ConstrainedInverseDynamics(robot).compute(terms, np.zeros(12), standing_plant.qd)
    with pytest.raises(ValueError, match="rcond"):
        ConstrainedInverseDynamics(robot, rcond=0.0)


def test_the_compiled_steps_are_the_numpy_steps_and_refuse_a_singular_stance(robot, standing_plant):
    """Issue 10: the compiled steps (1)-(4) (Householder QR) and the numpy path that takes
    the SVD and least-squares cases (LAPACK QR) agree to 1e-9 (measured ~1e-13: two
    factorizations of the same full-rank matrices); on a J_c short of full row rank the
    kernel declines, and compute takes the numpy path (the SVD), still a finite answer."""
    from tripod_controller.id_kernel import constrained_inverse_dynamics
    idm = ConstrainedInverseDynamics(robot)
    rng = np.random.default_rng(11)
    d = robot.make_data()
    for _ in range(30):
        terms = robot.terms(d, standing_plant.q + rng.normal(0.0, 0.02, 18),
                            rng.normal(0.0, 0.3, 18))
        qdd_star = rng.normal(0.0, 5.0, 18)
        tau, qdd_c, lam, ok = constrained_inverse_dynamics(
            terms.M, terms.h, terms.J_c, terms.Jdot_qdot, qdd_star, 6, idm.rcond,
            TANGENTIAL_ROWS, True)
        assert ok
        ref = idm._steps(terms, qdd_star)
        for a, b in zip((tau, qdd_c, lam), ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    J = terms.J_c.copy()
    J[3] = J[0]  # two contact rows alike: rank 8
    singular = dataclasses.replace(terms, J_c=J)
    assert not constrained_inverse_dynamics(singular.M, singular.h, J, singular.Jdot_qdot,
                                            qdd_star, 6, idm.rcond, TANGENTIAL_ROWS, True)[3]
    r = idm.compute(singular, qdd_star)
    tau_ref, qdd_c_ref, _ = _textbook(singular, qdd_star)
    np.testing.assert_allclose(r.tau_unsaturated, tau_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.qdd_c, qdd_c_ref, rtol=0, atol=1e-9)


def _check_pinv_and_null(A, rcond, rank):
    A_pinv, N = _pinv_and_null(A, rcond)
    m, n = A.shape
    # the Moore-Penrose pseudo-inverse of the SVD definition with the same cut
    np.testing.assert_allclose(A_pinv, np.linalg.pinv(A, rcond=rcond), atol=1e-10)
    # an orthonormal basis of the null space, of dimension n − rank
    assert N.shape == (n, n - rank)
    np.testing.assert_allclose(N.T @ N, np.eye(n - rank), atol=1e-12)
    np.testing.assert_allclose(A @ N, 0.0, atol=1e-10 * max(1.0, np.abs(A).max()))
    # together with the row space it spans everything: A⁺A + NNᵀ = I
    np.testing.assert_allclose(A_pinv @ A + N @ N.T, np.eye(n), atol=1e-10)


@pytest.mark.parametrize("m, n", [(5, 7), (4, 4), (1, 3)])
def test_full_row_rank_gives_the_svd_pseudo_inverse_and_null_space(m, n):
    A = np.random.default_rng(m * 10 + n).standard_normal((m, n))
    _check_pinv_and_null(A, 1e-8, m)


@pytest.mark.parametrize("m, n, rank", [(5, 7, 3), (4, 6, 1), (3, 5, 0)])
def test_deficient_rank_takes_the_svd_path_with_the_cut(m, n, rank):
    # a singular leg makes J_c or P Sᵀ lose rank; the QR path refuses (tiny |R_ii|) and the
    # SVD path keeps the singular values above rcond·σ_max, as numpy's pinv does
    rng = np.random.default_rng(m + n + rank)
    A = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))
    if rank:
        A += 1e-14 * rng.standard_normal((m, n))  # rounding-level noise: still rank `rank`
    _check_pinv_and_null(A, 1e-8, rank)


@pytest.mark.parametrize("scale", [1e-3, 1e6])
def test_the_rank_cut_is_relative_to_the_largest_singular_value(scale):
    # singular values (3, 1, 1e-10)·scale: the last is below rcond = 1e-8 of the largest
    # whatever the scale, so A⁺ and the null space are those of rank 2 (numpy's pinv rule)
    rng = np.random.default_rng(7)
    U, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    V, _ = np.linalg.qr(rng.standard_normal((5, 5)))
    A = scale * (U * [3.0, 1.0, 1e-10]) @ V[:3]
    A_pinv, N = _pinv_and_null(A, 1e-8)
    np.testing.assert_allclose(A_pinv, np.linalg.pinv(A, rcond=1e-8), rtol=1e-8,
                               atol=1e-10 / scale)
    assert N.shape == (5, 3)
    np.testing.assert_allclose(N.T @ N, np.eye(3), atol=1e-12)


def test_a_zero_row_loses_exactly_one_rank():
    # a leg whose contact rows vanish: the SVD path with an exactly zero singular value
    A = np.array([[1.0, 2.0, 3.0, 0.5], [0.0, 0.0, 0.0, 0.0]])
    _check_pinv_and_null(A, 1e-8, 1)


@pytest.mark.parametrize("mu", [0.0, -0.5, float("nan"), float("inf")])
def test_friction_coefficient_must_be_finite_and_positive(robot, mu):
    with pytest.raises(ValueError, match=r"^friction_coefficient must be > 0, got"):
        ConstrainedInverseDynamics(robot, friction_coefficient=mu)


@pytest.mark.parametrize("rcond", [0.0, -1e-8, 1.0, 1.5, float("nan"), float("inf")])
def test_rcond_outside_the_open_unit_interval_is_refused(robot, rcond):
    with pytest.raises(ValueError, match=r"rcond must be in \(0, 1\)"):
        ConstrainedInverseDynamics(robot, rcond=rcond)


@pytest.fixture(scope="module")
def standing_terms(robot, standing_plant):
    return robot.terms(robot.make_data(), standing_plant.q, standing_plant.qd)


def _sideways_push(terms, ax, ay):
    """A base acceleration (ax, ay) with the leg accelerations that keep J_c q̈ = 0."""
    push = np.zeros(18)
    push[0], push[1] = ax, ay
    J = terms.J_c
    push[6:15] = -np.linalg.solve(J[:, 6:15], J @ push)
    return push


def test_friction_report_is_the_ratio_of_the_returned_forces(robot, standing_terms):
    # a diagonal push, so both tangential components are loaded
    idm = ConstrainedInverseDynamics(robot)
    r = idm.compute(standing_terms, _sideways_push(standing_terms, 2.0, -1.5))
    f = r.foot_forces
    ratio = np.hypot(f[:, 0], f[:, 1]) / f[:, 2]
    assert np.all(f[:, 2] > 1.0)  # every foot loaded by several newtons
    assert np.all(np.abs(f[:, :2]) > 1e-3)  # and pushed along both x and y
    np.testing.assert_allclose(r.friction_ratio_max, ratio.max(), rtol=1e-12)
    assert r.in_friction_cone == bool(ratio.max() <= idm.mu)


def test_friction_cone_bounds_are_inclusive(robot, standing_terms):
    # "every normal force ≥ min_normal_force_n and every tangential/normal ratio ≤ μ"
    push = _sideways_push(standing_terms, 2.0, -1.5)
    r = ConstrainedInverseDynamics(robot).compute(standing_terms, push)
    f_min, ratio = float(r.foot_forces[:, 2].min()), r.friction_ratio_max
    at_limits = ConstrainedInverseDynamics(robot, friction_coefficient=ratio,
                                           min_normal_force_n=f_min)
    assert at_limits.compute(standing_terms, push).in_friction_cone
    # each bound on its own decides
    too_light = ConstrainedInverseDynamics(robot, friction_coefficient=10.0,
                                           min_normal_force_n=f_min * (1 + 1e-9))
    assert not too_light.compute(standing_terms, push).in_friction_cone
    too_slippery = ConstrainedInverseDynamics(robot, friction_coefficient=ratio * (1 - 1e-9),
                                              min_normal_force_n=0.0)
    assert not too_slippery.compute(standing_terms, push).in_friction_cone


def test_default_friction_coefficient_is_the_mjcfs_sliding_friction(robot):
    # read from the MJCF text, not from the compiled model: the first friction number (the
    # sliding one; the others are torsional and rolling) of the feet's class and of the floor
    import xml.etree.ElementTree as ET
    from importlib import resources
    root = ET.fromstring(resources.files("tripod_description").joinpath("tripod.xml").read_text())
    foot = root.find(".//default[@class='foot']/geom").get("friction")
    floor = root.find(".//geom[@name='floor']").get("friction")
    mu = min(float(foot.split()[0]), float(floor.split()[0]))
    assert ConstrainedInverseDynamics(robot).mu == mu


def test_the_compiled_saturation_and_cone_report_are_numpys_nan_included():
    # id_kernel._saturate_into against np.clip, np.hypot, np.maximum and max: the same
    # numbers and flags on forces inside, outside and on the cone, with a clipped torque,
    # and with a NaN force (the ratio NaN, the cone False: nothing claims a NaN is feasible)
    from tripod_controller.id_kernel import saturate_and_check_cone
    rng = np.random.default_rng(8)
    limits = np.full(12, 2.0)
    for case in range(40):
        tau = rng.normal(scale=1.5, size=12)
        lam = rng.normal(size=9)
        lam[2::3] = rng.uniform(-0.1, 3.0, 3)
        if case == 0:
            lam[4] = np.nan
        got_tau, ratio, in_cone, saturated = saturate_and_check_cone(tau, lam, limits, 0.8,
                                                                     0.05)
        forces = lam.reshape(3, 3)
        expected_ratio = float((np.hypot(forces[:, 0], forces[:, 1])
                                / np.maximum(forces[:, 2], 1e-12)).max())
        clipped = np.clip(tau, -limits, limits)
        np.testing.assert_array_equal(got_tau, clipped)
        np.testing.assert_array_equal(ratio, expected_ratio)  # NaN equals NaN here
        assert in_cone == (bool((forces[:, 2] >= 0.05).all()) and expected_ratio <= 0.8)
        assert saturated == bool((clipped != tau).any())
    assert np.isnan(saturate_and_check_cone(tau, np.full(9, np.nan), limits, 0.8, 0.0)[1])
