"""The three control laws and their parameter files (issue 3 build item 3).

The three laws' surface dynamics and diagnostics, recomputed independently (laws.py).

With q̈ = q̈* each law prescribes the error dynamics of its sliding variable s; these tests
rebuild s from q, q̇ and the reference (and the ISMC integral by the Euler rule) and check the
prescribed ṡ, on errors of both signs, inside and outside the ISMC boundary layer.
"""
import numpy as np
import pytest

from tripod_controller.laws import (
    CONFIGS,
    CONTROLLERS,
    DhsmcConfig,
    DhsmcLaw,
    IdConfig,
    IdLaw,
    IsmcConfig,
    IsmcLaw,
    dhsmc_reaching,
    load_law_params,
    make_law,
)
from tripod_controller.reference import Reference

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


RNG = np.random.default_rng(11)


def _ref():
    return Reference(q=RNG.normal(size=18), qd=RNG.normal(size=18), qdd=RNG.normal(size=18))


def test_dhsmc_qdd_star_makes_the_surface_obey_eq_2():
    """If q̈ = q̈*, then ṡ = ë + Λė equals −k1 tanh(a s) − k2 |s| asinh(b s^q) (eq. 2, 7)."""
    cfg = DhsmcConfig(q=3)
    ref, q, qd = _ref(), RNG.normal(size=18), RNG.normal(size=18)
    out = DhsmcLaw(cfg).compute(0.0, q, qd, ref)
    e, ed = q - ref.q, qd - ref.qd
    np.testing.assert_allclose(out.s, ed + cfg.lambda_ * e)
    sdot = (out.qdd_star - ref.qdd) + cfg.lambda_ * ed
    expected = -cfg.k1 * np.tanh(cfg.a * out.s) \
        - cfg.k2 * np.abs(out.s) * np.arcsinh(cfg.b * out.s ** 3)
    np.testing.assert_allclose(sdot, expected, rtol=1e-12, atol=1e-12)


def test_reaching_law_is_odd_and_attracting():
    cfg = DhsmcConfig()
    s = RNG.normal(size=18)
    np.testing.assert_allclose(dhsmc_reaching(-s, cfg), -dhsmc_reaching(s, cfg))
    assert np.all(s * dhsmc_reaching(s, cfg) < 0)      # V̇ = s ṡ < 0, eq. (8) with d = 0
    np.testing.assert_array_equal(dhsmc_reaching(np.zeros(18), cfg), 0.0)


def test_id_law_is_pd_plus_feedforward():
    cfg = IdConfig(kp=100.0, kd=20.0)
    ref, q, qd = _ref(), RNG.normal(size=18), RNG.normal(size=18)
    out = IdLaw(cfg).compute(0.0, q, qd, ref)
    np.testing.assert_allclose(out.qdd_star, ref.qdd - 20.0 * (qd - ref.qd) - 100.0 * (q - ref.q))


def test_ismc_integrates_the_error_and_saturates_in_the_boundary_layer():
    cfg = IsmcConfig(lambda_=10.0, ki=5.0, k=2.0, phi=0.1)
    law = IsmcLaw(cfg)
    ref = Reference(q=np.zeros(18), qd=np.zeros(18), qdd=np.zeros(18))
    q = np.full(18, 0.01)
    law.compute(0.0, q, np.zeros(18), ref)
    out = law.compute(0.5, q, np.zeros(18), ref)          # ∫e = 0.5 s × 0.01
    np.testing.assert_allclose(out.s, 10.0 * 0.01 + 5.0 * 0.005)
    # s = 0.125 > φ: the switching term is at its full magnitude k
    np.testing.assert_allclose(out.qdd_star, -5.0 * 0.01 - 2.0)
    law.reset()
    np.testing.assert_allclose(law.compute(3.0, q, np.zeros(18), ref).s, 0.1)
    with pytest.raises(ValueError, match="backwards"):
        law.compute(1.0, q, np.zeros(18), ref)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_parameter_files_equal_the_defaults(name):
    cfg = load_law_params(f"config/{name}.yaml")
    default = CONFIGS[name]()
    assert cfg.controller == name
    for f in default.__dataclass_fields__:
        np.testing.assert_allclose(getattr(cfg, f), getattr(default, f), rtol=1e-5)
    assert make_law(name, f"config/{name}.yaml").name == name


def test_all_laws_share_lambda():
    lam = DhsmcConfig().lambda_
    np.testing.assert_array_equal(IsmcConfig().lambda_, lam)
    np.testing.assert_array_equal(IdConfig().kd, 2 * lam)
    np.testing.assert_array_equal(IdConfig().kp, lam ** 2)


@pytest.mark.parametrize("params, match", [
    ({"controller": "pid"}, "controller"),
    ({}, "controller"),
    ({"controller": "dhsmc", "k1": [1.0] * 17}, "k1"),
    ({"controller": "dhsmc", "a": [1.0] * 17 + [0.0]}, "a: every value must be > 0"),
    ({"controller": "dhsmc", "q": 2}, "q must be a positive odd integer"),
    ({"controller": "ismc", "phi": -0.1}, "phi"),
    ({"controller": "id", "kp": [float("nan")] * 18}, "kp"),
    ({"controller": "id", "kpp": 1.0}, "kpp"),
])
def test_bad_parameters_raise_naming_the_parameter(params, match):
    doc = {"controller_node": {"ros__parameters": params}}
    with pytest.raises(ValueError, match=match):
        load_law_params(doc)


def test_extra_node_keys_and_controller_mismatch():
    params = {"controller": "id", "state_timeout_s": 0.1}
    assert isinstance(load_law_params(params, extra_keys=("state_timeout_s",)), IdConfig)
    with pytest.raises(ValueError, match="not 'dhsmc'"):
        make_law("dhsmc", {"controller": "id"})


@pytest.mark.parametrize("value", ["fast", True, [25.0] * 17 + [True]])
def test_a_gain_that_is_no_number_is_refused_naming_it(value):
    """Issue 17: a string gain raised numpy's "could not convert string to float" (no name),
    and a boolean became a gain of 1.0."""
    from tripod_controller.laws import DhsmcConfig
    with pytest.raises(ValueError, match="k1: expected a number or 18 numbers"):
        DhsmcConfig(k1=value)


PROPERTY_RNG = np.random.default_rng(17)


def _random_ref(rng):
    return Reference(q=rng.normal(size=18), qd=rng.normal(size=18), qdd=rng.normal(size=18))


@pytest.mark.parametrize("law", [IdLaw(), IsmcLaw(), DhsmcLaw()], ids=lambda law: law.name)
def test_every_law_reports_the_tracking_error_it_acts_on(law):
    rng = np.random.default_rng(1)
    ref, q, qd = _random_ref(rng), rng.normal(size=18), rng.normal(size=18)
    out = law.compute(0.0, q, qd, ref)
    np.testing.assert_array_equal(out.e, q - ref.q)
    np.testing.assert_array_equal(out.ed, qd - ref.qd)


def test_id_reports_the_surface_of_its_critically_damped_error_dynamics():
    # K_p = (K_d/2)²: ë + K_d ė + K_p e = (d/dt + K_d/2)² e, so s = ė + (K_d/2) e obeys
    # ṡ = −(K_d/2) s when q̈ = q̈*
    kd = np.linspace(10.0, 60.0, 18)
    cfg = IdConfig(kp=(kd / 2) ** 2, kd=kd)
    rng = np.random.default_rng(2)
    ref, q, qd = _random_ref(rng), rng.normal(size=18), rng.normal(size=18)
    out = IdLaw(cfg).compute(0.0, q, qd, ref)
    e, ed = q - ref.q, qd - ref.qd
    np.testing.assert_allclose(out.s, ed + 0.5 * kd * e, rtol=1e-14)
    s_dot = (out.qdd_star - ref.qdd) + 0.5 * kd * ed  # ë + (K_d/2) ė with ë = q̈* − q̈_d
    np.testing.assert_allclose(s_dot, -0.5 * kd * out.s, rtol=1e-12, atol=1e-12)


def test_ismc_surface_obeys_its_reaching_law_inside_and_outside_the_layer():
    # s = ė + Λe + K_i ∫e; with q̈ = q̈*: ṡ = ë + Λė + K_i e = −K sat(s/φ)
    lam, ki, k = np.full(18, 8.0), np.full(18, 3.0), np.full(18, 2.0)
    phi = np.full(18, 0.5)
    law = IsmcLaw(IsmcConfig(lambda_=lam, ki=ki, k=k, phi=phi))
    rng = np.random.default_rng(3)
    integral, t_prev, e_prev = np.zeros(18), None, None
    seen_inside = seen_pos = seen_neg = 0
    for t in (0.0, 0.01, 0.03, 0.06):
        ref = _random_ref(rng)
        q, qd = ref.q + rng.normal(scale=0.05, size=18), ref.qd + rng.normal(size=18)
        out = law.compute(t, q, qd, ref)
        e, ed = q - ref.q, qd - ref.qd
        if t_prev is not None:
            integral = integral + (t - t_prev) * e_prev  # explicit Euler, as documented
        t_prev, e_prev = t, e
        s = ed + lam * e + ki * integral
        np.testing.assert_allclose(out.s, s, rtol=1e-12, atol=1e-14)
        s_dot = (out.qdd_star - ref.qdd) + lam * ed + ki * e
        np.testing.assert_allclose(s_dot, -k * np.clip(s / phi, -1.0, 1.0), rtol=1e-12,
                                   atol=1e-12)
        seen_inside += np.count_nonzero(np.abs(s) < phi)
        seen_pos += np.count_nonzero(s > phi)
        seen_neg += np.count_nonzero(s < -phi)
    assert seen_inside and seen_pos and seen_neg  # every branch of sat() was exercised


def test_ismc_repeated_time_does_not_integrate_and_resume_skips_the_gap():
    law = IsmcLaw(IsmcConfig(lambda_=1.0, ki=1.0, k=1.0, phi=1.0))
    ref = Reference(q=np.zeros(18), qd=np.zeros(18), qdd=np.zeros(18))
    q, qd = np.full(18, 0.2), np.zeros(18)
    law.compute(1.0, q, qd, ref)
    # the same stamp twice (an estimate re-sent): dt = 0 is not "backwards", nothing is added
    np.testing.assert_allclose(law.compute(1.0, q, qd, ref).s, 0.2)
    np.testing.assert_allclose(law.compute(1.5, q, qd, ref).s, 0.2 + 0.5 * 0.2)
    # a pause: the integral is kept, the error is not integrated across the 10 s gap
    law.resume()
    np.testing.assert_allclose(law.compute(11.5, q, qd, ref).s, 0.2 + 0.1)
    np.testing.assert_allclose(law.compute(12.0, q, qd, ref).s, 0.2 + 0.1 + 0.5 * 0.2)


@pytest.mark.parametrize("q", [True, False, -1, -3, 0, 2, 3.0, "3"])
def test_dhsmc_exponent_must_be_a_positive_odd_integer(q):
    # s^q keeps the sign of s only for an odd q (eq. 2 [GEA]); a bool is not a number here
    with pytest.raises(ValueError, match="q must be a positive odd integer"):
        DhsmcConfig(q=q)


@pytest.mark.parametrize("q", [1, 3, np.int64(5)])
def test_dhsmc_accepts_odd_exponents(q):
    assert DhsmcConfig(q=q).q == q


def test_dhsmc_outputs_the_surface_and_errors_of_eq_3():
    cfg = DhsmcConfig(lambda_=np.linspace(5.0, 30.0, 18))
    rng = np.random.default_rng(4)
    ref, q, qd = _random_ref(rng), rng.normal(size=18), rng.normal(size=18)
    out = DhsmcLaw(cfg).compute(0.0, q, qd, ref)
    np.testing.assert_allclose(out.s, (qd - ref.qd) + cfg.lambda_ * (q - ref.q), rtol=1e-14)


def test_gains_are_read_only_float_arrays_and_a_bad_one_is_located():
    cfg = IdConfig(kp=[4] * 18)  # integers in, floats out
    assert cfg.kp.dtype == np.float64 and cfg.kp.shape == (18,)
    with pytest.raises(ValueError, match="read-only"):
        cfg.kp[0] = 1.0  # a frozen config cannot be changed through its arrays
    # the message names the first offending coordinate, after valid gains below 1
    gains = [0.5] * 18
    gains[5], gains[9] = 0.0, -2.0
    with pytest.raises(ValueError, match=r"kd: every value must be > 0, got 0.0 at index 5"):
        IdConfig(kd=gains)
    gains[5] = 0.25
    with pytest.raises(ValueError, match=r"got -2.0 at index 9"):
        IdConfig(kd=gains)


def test_a_config_object_passes_through_unless_it_is_for_another_controller():
    from tripod_controller.laws import load_law_params
    cfg = IdConfig(kp=9.0, kd=6.0)
    assert load_law_params(cfg) is cfg
    assert load_law_params(cfg, controller="id") is cfg
    with pytest.raises(ValueError, match="controller 'dhsmc' given with a id config"):
        load_law_params(cfg, controller="dhsmc")
    # a flat mapping without a controller entry takes the name it is given
    ismc = load_law_params({"ki": 3.0}, controller="ismc")
    assert isinstance(ismc, IsmcConfig)
    np.testing.assert_array_equal(ismc.ki, 3.0)


def test_the_compiled_laws_are_their_numpy_formulas_bit_for_bit():
    # issue 24: each law's kernel does its numpy expression element by element in the same
    # order (np.tanh kept numpy's), so the numbers are the very bits of the formulas below,
    # which are the laws as they were written in numpy; q = 3 exercises pow
    rng = np.random.default_rng(23)
    for _ in range(20):
        ref, q, qd = _random_ref(rng), rng.normal(size=18), rng.normal(scale=3.0, size=18)
        e, ed = q - ref.q, qd - ref.qd
        for cfg in (DhsmcConfig(), DhsmcConfig(q=3)):
            out = DhsmcLaw(cfg).compute(0.0, q, qd, ref)
            s = ed + cfg.lambda_ * e
            reaching = -cfg.k1 * np.tanh(cfg.a * s) - cfg.k2 * np.abs(s) * np.arcsinh(
                cfg.b * s ** cfg.q)
            np.testing.assert_array_equal(out.s, s)
            np.testing.assert_array_equal(out.qdd_star, ref.qdd - cfg.lambda_ * ed + reaching)
        c = IdConfig()
        out = IdLaw(c).compute(0.0, q, qd, ref)
        np.testing.assert_array_equal(out.qdd_star, ref.qdd - c.kd * ed - c.kp * e)
        np.testing.assert_array_equal(out.s, ed + 0.5 * c.kd * e)
        c = IsmcConfig()
        law = IsmcLaw(c)
        law.compute(0.0, q, qd, ref)
        out = law.compute(0.01, q, qd, ref)
        integral = 0.01 * e
        s = ed + c.lambda_ * e + c.ki * integral
        np.testing.assert_array_equal(out.s, s)
        np.testing.assert_array_equal(
            out.qdd_star, ref.qdd - c.lambda_ * ed - c.ki * e - c.k * np.clip(s / c.phi, -1, 1))


@pytest.mark.parametrize("law", [IdLaw(), IsmcLaw(), DhsmcLaw()], ids=lambda law: law.name)
def test_a_state_of_the_wrong_shape_is_refused_naming_it(law):
    ref = _random_ref(np.random.default_rng(4))
    with pytest.raises(ValueError, match=r"^qd: expected shape \(18,\), got \(17,\)"):
        law.compute(0.0, np.zeros(18), np.zeros(17), ref)
