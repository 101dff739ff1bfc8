"""The paper's claims as regression tests (issue 17), on the true state and with the UKF.

One `ClosedLoop` run per law and estimator of the paper scenario with the shipped gains
(config/*.yaml) and the seeded noise of config/noise.yaml, cut at RUN_S: the start, the
3 N m shock (1.0 s to 1.25 s) and one second of the 1.5 N m constant load; six runs shared
by every test of the module (about 15 s in all on this machine).

(1) DHSMC's base error under the disturbance is at least 2x lower than ID's;
(2) the centre of mass stays more than 50 mm inside the support triangle for every law;
(3) each law's error dynamics hold in the allowed subspace: with P = I − J_c⁺J_c the
    projection on the contact-consistent accelerations (DESIGN.md section 3), the plant's
    measured error dynamics obey the law's designed equation,

        DHSMC, eq. (2) [GEA]:  P(ë + Λė)         = P(−K₁ tanh(a s) − K₂|s| asinh(b s^q)) + a_d
        ISMC:                  P(ë + Λė + K_i e) = P(−K sat(s/φ)) + a_d
        ID:                    P ë               = P(−K_d ė − K_p e) + a_d

    with e, ė, s what the law saw (the true state or the estimate); on the true state a
    sliding law's left-hand side is the change of its own s over each period (the law's
    surface computation, not this test's), on the estimate ë is measured from the plant's
    true velocity over each period, and a_d the acceleration the known disturbance
    torque d imposes on the constrained robot (M q̈ = d + J_cᵀλ, J_c q̈ = 0; a_d lies in the
    allowed subspace). The right-hand sides are written here from the paper's equations, not
    taken from laws.py.

.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator (reference/dhsmc-ukf-tripod-paper.txt).
"""
from dataclasses import dataclass, replace

import numpy as np
import pytest

from tripod_controller.laws import CONTROLLERS
from tripod_description import support_margin
from tripod_description.robot_model import constrained_acceleration
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import com_path, contact_points
from tripod_scenario import SensorSpec, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ESTIMATORS = ("truth", "ukf")
RUN_S = 2.5     # the shock and 1 s of the constant load
SEED = 0
MARGIN_BOUND_MM = 50.0  # the paper's balance claim (issue 3, issue 17)


@dataclass
class Run:
    log: dict          # ClosedLoop.run's arrays
    e: np.ndarray      # [n, 18] e = q − q_d the law saw
    ed: np.ndarray     # [n, 18] ė
    s: np.ndarray      # [n, 18] the law's sliding variable
    qdd_d: np.ndarray  # [n, 18] reference acceleration
    loop: ClosedLoop


def _run(law: str, estimator: str) -> Run:
    scenario = load_scenario("config/scenario.yaml")
    loop = ClosedLoop(scenario, controller=law, law_params=f"config/{law}.yaml",
                      estimator=estimator, sensors=SensorSpec.from_yaml("config/noise.yaml"),
                      estimator_config=EstimatorConfig.from_yaml("config/estimator.yaml"),
                      seed=SEED)
    seen = []
    compute = loop.controller.law.compute

    def recorded(t_s, q, qd, ref):  # what the law saw (a record, the law itself runs)
        out = compute(t_s, q, qd, ref)
        seen.append((out.e, out.ed, out.s, ref.qdd))
        return out
    loop.controller.law.compute = recorded
    log = loop.run(RUN_S)
    loop.close()
    assert not loop.log.diverged, loop.log.diverged
    e, ed, s, qdd_d = (np.array(a) for a in zip(*seen))
    return Run(log=log, e=e, ed=ed, s=s, qdd_d=qdd_d, loop=loop)


@pytest.fixture(scope="module")
def runs():
    return {(law, est): _run(law, est) for est in ESTIMATORS for law in CONTROLLERS}


def _base_errors(run: Run) -> dict[str, float]:
    """metrics.py's definitions on the cut run (mm): x-y RMSE, shock peak, load mean."""
    sc, t = run.loop.scenario, run.log["t"]
    err = np.linalg.norm(run.log["q"][:, :2] - run.log["q_ref"][:, :2], axis=1) * 1e3
    return {"rmse": float(np.sqrt(np.mean(err ** 2))),
            "shock_peak": float(err[(t >= sc.shock_start_s) & (t < sc.load_start_s)].max()),
            "load_mean": float(err[t >= sc.load_start_s].mean())}


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_dhsmc_base_error_under_the_disturbance_is_at_least_half_of_ids(runs, estimator):
    """The paper's main claim with the shipped gains. Measured (seed 0), DHSMC / ID in mm:
    truth RMSE 0.372 / 1.984, shock peak 0.980 / 5.481, load mean 0.380 / 1.944 (5.3x, 5.6x,
    5.1x); UKF 0.329 / 1.952, 0.948 / 5.495, 0.295 / 1.880 (5.9x, 5.8x, 6.4x; seed 1: 5.6x,
    5.7x, 5.9x). The bound is the claim's factor 2, not a fit."""
    d, i = _base_errors(runs["dhsmc", estimator]), _base_errors(runs["id", estimator])
    for key in d:
        print(f"{estimator} {key}: DHSMC {d[key]:.3f} mm, ID {i[key]:.3f} mm "
              f"({i[key] / d[key]:.1f}x)")
        assert 2 * d[key] < i[key], (key, d[key], i[key])
    # the disturbance is what ID suffers from: its shock peak is several mm (a run whose
    # disturbance went missing would pass the ratio on noise alone)
    assert i["shock_peak"] > 2.0


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("law", CONTROLLERS)
def test_com_stays_50_mm_inside_the_support_triangle(runs, law, estimator):
    """The paper's balance claim on the true state of the plant, whatever the law acted on.
    Measured (seed 0): minimum 96.8-96.9 mm for every law and estimator over these 2.5 s
    (the whole truth runs of tests/tripod_controller/test_controller_closed_loop.py:
    90.8-92.3 mm); the bound is the requirement (issue 3), not a fit."""
    run = runs[law, estimator]
    robot = run.loop.sim.plant.robot
    q = run.log["q"]
    margin = np.array([support_margin(c, p) for c, p in
                       zip(com_path(robot, q), contact_points(robot, q))]) * 1e3
    print(f"{law} {estimator}: CoM margin min {margin.min():.1f} mm")
    assert margin.min() > MARGIN_BOUND_MM


def _designed(law: str, cfg, run: Run) -> np.ndarray:
    """[n, 18] the law's designed right-hand side, from the paper / DESIGN.md section 3."""
    e, ed, s = run.e, run.ed, run.s
    if law == "dhsmc":   # eq. (2) [GEA]: ṡ = −K₁ tanh(a s) − K₂ |s| asinh(b s^q)
        return -cfg.k1 * np.tanh(cfg.a * s) - cfg.k2 * np.abs(s) * np.arcsinh(cfg.b * s ** cfg.q)
    if law == "ismc":    # ṡ = −K sat(s/φ)
        return -cfg.k * np.clip(s / cfg.phi, -1.0, 1.0)
    return -(cfg.kd * ed + cfg.kp * e)   # ID: ë = −K_d ė − K_p e


def _measured(law: str, cfg, run: Run, qdd: np.ndarray, estimator: str) -> np.ndarray:
    """[n, 18] the left-hand side from the plant's acceleration qdd [n, 18] (the first n
    periods of the run).

    On the true state a sliding law's ṡ is the change of the law's own s from one period to
    the next (the controller's surface computation, `LawOutput.s`, not a formula of this
    test): a law whose s were not ė + Λe (+ K_i∫e) fails here. On the UKF's estimate that
    difference would carry the estimate's period-to-period noise over 2 ms, so there ṡ is
    taken from the plant's true acceleration with the law's e and ė (the surface's time
    derivative as DESIGN.md section 3 writes it)."""
    n = len(qdd)
    e, ed = run.e[:n], run.ed[:n]
    edd = qdd - run.qdd_d[:n]
    if law in ("dhsmc", "ismc") and estimator == "truth":
        dt = run.loop.scenario.control_period_s
        return np.diff(run.s[:n + 1], axis=0) / dt
    if law == "dhsmc":
        return edd + cfg.lambda_ * ed
    if law == "ismc":
        return edd + cfg.lambda_ * ed + cfg.ki * e
    return edd


def _allowed_subspace_pairs(law: str, run: Run, estimator: str):
    """P·(measured − a_d) and P·(designed) [n − 1, 18], from the disturbance's start on."""
    log, robot = run.log, run.loop.sim.plant.robot
    dt = run.loop.scenario.control_period_s
    qdd = np.diff(log["qd"], axis=0) / dt     # mean acceleration over each held period
    n = min(len(qdd), len(run.s) - 1)
    cfg = run.loop.controller.law.cfg
    lhs, rhs = _measured(law, cfg, run, qdd[:n], estimator), _designed(law, cfg, run)[:n]
    data = robot.make_data()
    keep = np.flatnonzero(log["t"][:n] >= run.loop.scenario.shock_start_s)
    P_lhs, P_rhs = [], []
    for k in keep:
        terms = robot.terms(data, log["q"][k], log["qd"][k], geometry=False)
        P = np.eye(18) - np.linalg.pinv(terms.J_c) @ terms.J_c
        # a_d: the disturbance's part of the constrained acceleration (the KKT system is
        # linear in the force; zero h and J̇q̇ leave only d's share)
        a_d = constrained_acceleration(replace(terms, h=np.zeros(18),
                                               Jdot_qdot=np.zeros(9)), log["d"][k])[0]
        P_lhs.append(P @ lhs[k] - a_d)
        P_rhs.append(P @ rhs[k])
    return np.array(P_lhs), np.array(P_rhs)


def _fit(x, y):
    """Least-squares slope of y on x and the relative residual ‖y − x‖ / ‖x‖."""
    x, y = x.ravel(), y.ravel()
    return x @ y / (x @ x), np.linalg.norm(y - x) / np.linalg.norm(x)


# Relative residual bounds of (3). Measured from the shock on (seed 0): truth, ṡ as the
# change of the law's own s per period, DHSMC 0.46 %, ISMC 0.52 % (s over a 2 ms period
# against the instantaneous law, and the 4 ms soft contacts), ID 0.13 %; UKF 0.44-1.08 %
# (seeds 0 and 1; the law's e, ė are the estimate's; the projection and a_d are the true
# state's); slopes within 0.001 of 1.
# Bounds 1 % and 2.5 %: about twice the largest measured value, and below what a law off its
# design gives (measured with this test's designed side changed, truth and UKF alike:
# ISMC without its K_i e 3.4-3.5 %, DHSMC with K₁ 1.2x 13 %, ID with K_d halved 23 %, DHSMC
# without its K₂ term 30 %, ISMC with φ doubled 99 %).
RESIDUAL_BOUND = {"truth": 0.01, "ukf": 0.025}


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("law", CONTROLLERS)
def test_error_dynamics_hold_in_the_allowed_subspace(runs, law, estimator):
    run = runs[law, estimator]
    P_meas, P_want = _allowed_subspace_pairs(law, run, estimator)
    slope, resid = _fit(P_want, P_meas)
    print(f"{law} {estimator}: slope {slope:.4f}, relative residual {resid:.4f}")
    assert abs(slope - 1.0) < RESIDUAL_BOUND[estimator]
    assert resid < RESIDUAL_BOUND[estimator]
