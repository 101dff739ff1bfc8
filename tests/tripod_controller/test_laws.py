"""The three control laws and their parameter files (issue 3 build item 3)."""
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
