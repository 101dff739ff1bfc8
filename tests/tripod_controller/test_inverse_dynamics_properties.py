"""inverse_dynamics.py: the pseudo-inverse/null-space factorization on full and deficient rank,
and the friction cone report recomputed from the forces it returns."""
import numpy as np
import pytest

from tripod_controller.inverse_dynamics import ConstrainedInverseDynamics, _pinv_and_null

pytestmark = pytest.mark.core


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
