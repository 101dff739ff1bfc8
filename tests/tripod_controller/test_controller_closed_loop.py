"""Closed loop on the MuJoCo plant with the true state (issue 3 "Done when"; issue 17: the
paper's claims as regression tests).

One `ClosedLoop` run per law of the whole paper scenario with both disturbances, the
controller reading the plant's true state, is shared by the asserts (module fixture); the
error-dynamics tests use a short run each.
"""
import numpy as np
import pytest

from tripod_controller.controller import make_controller
from tripod_controller.laws import CONTROLLERS
from tripod_controller.reference import ReferenceTrajectory
from tripod_description import RobotModel
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop
from tripod_scenario.scenario import ScenarioConfig, load_scenario
from tripod_sim.plant import Plant

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

CONFIG = {name: f"config/{name}.yaml" for name in CONTROLLERS}
# Base x-y RMSE bound per law over the disturbed scenario, each about 1.5x its measured value
# (seed 0, true state): DHSMC 0.43 mm and ISMC 0.51 mm (the boundary layers' 100 1/s slope
# against the 1.5 N m load), ID 2.23 mm (its static error under the load, about
# eps/Kp = 1.4 m/s² / 625 s⁻² ≈ 2.2 mm). A law that lost its tuning moves by far more.
BASE_RMSE_BOUND_MM = {"dhsmc": 0.65, "ismc": 0.8, "id": 3.4}
# Requirements, not fits (measured with seed 0, true state: slip 1.23 / 1.25 / 1.55 mm and
# CoM margin 91.1 / 90.8 / 92.3 mm for DHSMC / ISMC / ID):
SLIP_BOUND_MM = 3.0       # issue 3: no foot slides 3 mm on the ground (metrics.foot_slip)
MARGIN_BOUND_MM = 50.0    # issue 3 and the paper's balance claim: CoM margin above 50 mm


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("config/scenario.yaml")


@pytest.fixture(scope="module")
def disturbed_runs(scenario):
    nominal = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    reference = ReferenceTrajectory(nominal, scenario)
    runs = {}
    for name in CONTROLLERS:
        ctrl = make_controller(name, nominal, scenario, CONFIG[name], reference=reference)
        loop = ClosedLoop(scenario, controller=ctrl, estimator="truth", nominal_robot=nominal)
        log = loop.run()
        m = compute_metrics(from_loop(log, scenario, controller=name, estimator="truth",
                                      diverged=loop.log.diverged), nominal)
        runs[name] = (m, log)
    return runs


@pytest.mark.parametrize("name", CONTROLLERS)
def test_whole_scenario_under_both_disturbances(disturbed_runs, scenario, name):
    m, log = disturbed_runs[name]
    assert m["diverged"] == "no" and m["kept_footing"]
    assert m["samples"] == scenario.n_steps
    assert np.isfinite(log["tau"]).all() and np.isfinite(log["q"]).all()
    assert m["foot_slip_max_mm"] < SLIP_BOUND_MM
    assert m["com_margin_min_mm"] > MARGIN_BOUND_MM
    assert m["base_xy_rmse_mm"] < BASE_RMSE_BOUND_MM[name]
    limits = RobotModel.load().torque_limits
    assert (np.abs(log["tau"]) < limits).all()  # not decided by the motor limits


def test_dhsmc_is_more_accurate_than_id_under_the_disturbance(disturbed_runs):
    """The paper's main claim with the shipped gains: DHSMC's base error at least 2x lower
    than ID's, on the whole run, in the shock and under the load (measured 5x, 5.6x, 5.1x)."""
    d, i = disturbed_runs["dhsmc"][0], disturbed_runs["id"][0]
    for key in ("base_xy_rmse_mm", "shock_peak_err_mm", "load_mean_err_mm"):
        print(f"{key}: DHSMC {d[key]:.3f}, ID {i[key]:.3f}")
        assert 2 * d[key] < i[key], key


def test_disturbance_visibly_raises_the_id_error(disturbed_runs, scenario):
    """The default magnitudes must matter (issue 3): ID's base error during the shock is
    many times its error before it (0.1 mm tracking error without disturbance)."""
    _, log = disturbed_runs["id"]
    t = log["t"]
    err = np.linalg.norm(log["q"][:, :2] - log["q_ref"][:, :2], axis=1)
    before = err[(t > 0.3) & (t < scenario.shock_start_s)].max()
    during = err[(t >= scenario.shock_start_s) & (t < scenario.load_start_s)].max()
    # measured 0.086 mm before and 5.48 mm in the shock (64x; bench/compare_controllers.py's
    # 5.5 mm peak): a tenth of that ratio, and 2 mm, still say the disturbance dominates the
    # error; ID's error is about linear in the torque: a shock of a third of 3 N m fails
    assert during > 10 * before
    assert during > 2e-3


# --- designed error dynamics (exact model, no disturbance) ------------------------------
# Fast scenario: the window analysed lies in the start hold, so the reference is at rest and
# only the initial error is being removed; the short segments keep the reference cheap.
SHORT = ScenarioConfig(start_hold_s=1.0, to_corner_s=0.1, side_s=0.1, back_s=0.1,
                       end_hold_s=0.0)
OFFSET = {0: 1.5e-3, 1: -1.0e-3, 5: 5e-3}   # base x, y (m) and yaw (rad) initial errors
HORIZONTAL = [0, 1, 5, 6, 9, 12]            # base x, y, yaw and the three hip yaws


@pytest.fixture(scope="module")
def settled(robot):
    """The plant after 0.3 s standing under ID, and a reference offset from it by OFFSET with
    the legs solved for the feet where they stand (a constraint-consistent initial error)."""
    plant = Plant(robot)
    hold = make_controller("id", robot, SHORT)
    for _ in range(150):
        plant.step(hold.compute(0.0, plant.q, plant.qd).tau)
    q_ref = plant.q
    for i, v in OFFSET.items():
        q_ref[i] += v
    q_ref[6:15] = robot.feet_ik(q_ref[:6], robot.feet_fk(plant.q))
    return plant, plant.q, plant.qd, ReferenceTrajectory(robot, SHORT, q0=q_ref)


def _projected_pairs(robot, settled, name, designed, n_steps=60):
    """Run ``name`` from the settled state; per step P·(measured) and P·(designed) [18]."""
    plant, q0, qd0, reference = settled
    plant.reset(q0, qd0)
    ctrl = make_controller(name, robot, SHORT, CONFIG[name], reference=reference)
    data = robot.make_data()
    measured, wanted, full_measured, full_wanted = [], [], [], []
    for k in range(n_steps):
        q, qd = plant.q, plant.qd
        out = ctrl.compute(k * 0.002, q, qd)
        plant.step(out.tau)
        qdd = (plant.qd - qd) / 0.002        # mean acceleration over the held period
        robot.set_state(data, q, qd)
        J = robot.contact_jacobian(data)
        P = np.eye(18) - np.linalg.pinv(J) @ J
        lhs, rhs = designed(ctrl.law.cfg, out, q, qd, qdd)
        measured.append(P @ lhs)
        wanted.append(P @ rhs)
        full_measured.append(lhs)
        full_wanted.append(rhs)
    return [np.array(a) for a in (measured, wanted, full_measured, full_wanted)]


def _fit(x, y):
    """Least-squares slope of y on x and the relative residual ‖y − x‖ / ‖x‖."""
    x, y = x.ravel(), y.ravel()
    return x @ y / (x @ x), np.linalg.norm(y - x) / np.linalg.norm(x)


def test_dhsmc_surface_follows_the_reaching_law_in_the_allowed_subspace(robot, settled):
    """P ds/dt = P(−k1 tanh(a s) − k2 |s| asinh(b s^q)), eq. (2) with (3) and (7).

    ds/dt = ë + Λė is measured from the plant's mean acceleration over each 2 ms period.
    Tolerances: the soft contacts (solref 4 ms) let the feet give slightly along the normal,
    so in the vertical directions (z, roll, pitch, hip pitch, knee) the plant's acceleration
    departs from the rigid-contact one by up to tens of per cent during the 10 ms reaching
    transient (measured: slope 1.06, residual 21 % over all 18 projected coordinates); in the
    horizontal ones (base x, y, yaw, hip yaws) the contacts are stiff (measured residual 6 %).
    A wrong reaching law (e.g. k2 = 0 or s without Λ) moves the slope by far more.
    """
    def designed(cfg, out, q, qd, qdd):
        # written here from the paper, not taken from laws.py (issue 26: no oracle from the
        # code under test): e, ė from the plant's state and the reference, S = ė + Λe
        # (eq. 3), and eq. (2)'s ṡ = −K₁ tanh(aS) − K₂|S| asinh(bS^q)
        e, ed = q - out.ref.q, qd - out.ref.qd
        S = ed + cfg.lambda_ * e
        reaching = -cfg.k1 * np.tanh(cfg.a * S) \
            - cfg.k2 * np.abs(S) * np.arcsinh(cfg.b * S ** cfg.q)
        return qdd - out.ref.qdd + cfg.lambda_ * ed, reaching

    P_meas, P_want, meas, want = _projected_pairs(robot, settled, "dhsmc", designed)
    slope, resid = _fit(P_want, P_meas)
    assert 0.95 < slope < 1.15 and resid < 0.3
    h_slope, h_resid = _fit(P_want[:, HORIZONTAL], P_meas[:, HORIZONTAL])
    assert 0.95 < h_slope < 1.05 and h_resid < 0.1
    # In full coordinates the identity does not hold: P removes the part of the feedback
    # that the contacts forbid (the legs cannot follow their own reaching law). The initial
    # error here is constraint-consistent, so the forbidden part is small (measured full
    # residual 27 % against 21 %), but it is there.
    assert _fit(want, meas)[1] > resid


def test_id_error_dynamics_in_the_allowed_subspace(robot, settled):
    """P(ë + K_d ė + K_p e) is small against P(K_d ė + K_p e) (ID, exact model).

    Measured: P ë fits −P(K_d ė + K_p e) with slope 1.01 and 9 % residual, almost all of it
    in the first 50 ms where the command jumps (ZOH over 2 ms and contact compliance, as in
    the DHSMC test); the tolerance below allows about twice that.
    """
    def designed(cfg, out, q, qd, qdd):
        e, ed = q - out.ref.q, qd - out.ref.qd  # from the state, not the law's outputs
        return qdd - out.ref.qdd, -(cfg.kd * ed + cfg.kp * e)

    P_meas, P_want, meas, want = _projected_pairs(robot, settled, "id", designed)
    slope, resid = _fit(P_want, P_meas)
    assert 0.95 < slope < 1.05 and resid < 0.2
    assert _fit(want, meas)[1] > resid      # full coordinates: measured 14 % against 9 %
