"""The controller's safe actions (safe_hold.py): the stance hold's torque and the model-free modes.

The stance hold is checked against the dynamics it claims (its feedforward makes the nominal
model follow the plan's acceleration) and against its PD law term by term; the damping and
zero-torque modes against their formulas; bad modes by their messages.
"""
import numpy as np
import pytest

from tripod_controller.inverse_dynamics import ConstrainedInverseDynamics
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.safe_hold import SAFE_MODES, SafeAction, StanceHold, safe_torque
from tripod_description import ACTUATED, NQ, NU
from tripod_description.robot_model import constrained_acceleration
from tripod_scenario.scenario import ScenarioConfig

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

SC = ScenarioConfig()
KP, KD = 40.0, 0.5  # different, so that swapped gains show
# mid-motion: the base on its square and the arm moving (the plan's q̇_d, q̈_d are nonzero)
T_MOVING = SC.arm_start_s + 0.5 * SC.arm_duration_s


@pytest.fixture(scope="module")
def parts(robot):
    ref = ReferenceTrajectory(robot, SC)
    return robot, ConstrainedInverseDynamics(robot), ref


def test_the_stance_hold_feedforward_gives_the_plans_acceleration(parts):
    """Without encoders τ = τ_ID(q_d, q̇_d, q̈_d): on the nominal model under τ the feet-held
    dynamics (eq. 1) accelerate as the plan, q̈ = q̈_d. The residual is the KKT solve's and
    the inverse dynamics' rounding on |M q̈| ~ 10 N m: 1e-8 rad/s² is far below a mutant's."""
    robot, idyn, ref = parts
    hold = StanceHold(robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD)
    data = robot.make_data()
    for t in (0.0, T_MOVING):
        r = ref.at(t)
        tau = hold.torque(t)
        assert tau.shape == (NU,)
        assert np.all(np.abs(tau) < robot.torque_limits)  # unsaturated: the law itself
        force = np.zeros(NQ)
        force[ACTUATED] = tau
        qdd, lam = constrained_acceleration(robot.terms(data, r.q, r.qd), force)
        np.testing.assert_allclose(qdd, r.qdd, rtol=0, atol=1e-8)
    assert np.abs(ref.at(T_MOVING).qdd).max() > 1e-3  # the moving case moves


def test_the_stance_hold_adds_the_joint_pd_on_fresh_encoders(parts):
    """τ = τ_ID + K_p (θ_d − θ_enc) + K_d (θ̇_d − θ̇_enc): exact to rounding of the sum."""
    robot, idyn, ref = parts
    hold = StanceHold(robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD)
    r = ref.at(T_MOVING)
    feedforward = hold.torque(T_MOVING)
    rng = np.random.default_rng(3)
    dq, dqd = rng.uniform(-0.01, 0.01, NU), rng.uniform(-0.1, 0.1, NU)
    encoders = np.concatenate([r.q[ACTUATED] - dq, r.qd[ACTUATED] - dqd])
    tau = hold.torque(T_MOVING, encoders)
    np.testing.assert_allclose(tau, feedforward + KP * dq + KD * dqd, rtol=0, atol=1e-12)
    on_plan = np.concatenate([r.q[ACTUATED], r.qd[ACTUATED]])
    np.testing.assert_array_equal(hold.torque(T_MOVING, on_plan), feedforward)


def test_the_stance_hold_saturates_at_the_motor_limits(parts):
    robot, idyn, ref = parts
    hold = StanceHold(robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD)
    r = ref.at(0.0)
    far = np.concatenate([r.q[ACTUATED] + 10.0, r.qd[ACTUATED] - 10.0])  # 400 N m asked
    np.testing.assert_array_equal(hold.torque(0.0, far), -robot.torque_limits)
    other_way = np.concatenate([r.q[ACTUATED] - 10.0, r.qd[ACTUATED] + 10.0])
    np.testing.assert_array_equal(hold.torque(0.0, other_way), robot.torque_limits)


def test_the_model_free_modes():
    limits = np.full(NU, 2.0)
    qd = np.linspace(-3.0, 3.0, NU)
    qd[0] = np.nan  # a rate the estimate lost: no torque on that joint
    np.testing.assert_array_equal(safe_torque("damping", qd, 1.5, limits),
                                  np.clip(-1.5 * np.nan_to_num(qd), -2.0, 2.0))
    assert safe_torque("damping", qd, 1.5, limits)[0] == 0.0
    assert np.abs(safe_torque("damping", qd, 1.5, limits)).max() == 2.0  # saturated ends
    zero = safe_torque("zero_torque", qd, 1.5, limits)
    assert zero.shape == (NU,) and not zero.any()
    # integer rates (a list of ints) still give a float64 command, as the message needs
    ints = safe_torque("zero_torque", [0] * NU, 1.5, limits)
    assert ints.dtype == np.float64 and ints.shape == (NU,)


def test_the_safe_action_takes_the_joint_rates_of_the_last_estimate(parts):
    robot, idyn, ref = parts
    action = SafeAction("damping", robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD,
                        damping_nms=0.25)
    assert action.stance is None and action.mode == "damping"
    qd_last = np.arange(NQ, dtype=float) * 0.1  # base rates differ from the joints'
    np.testing.assert_array_equal(action.torque(0.0, qd_last),
                                  np.clip(-0.25 * qd_last[ACTUATED], -robot.torque_limits,
                                          robot.torque_limits))
    hold = SafeAction("stance_hold", robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD,
                      damping_nms=0.25)
    twin = StanceHold(robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD)
    r = ref.at(T_MOVING)
    encoders = np.concatenate([r.q[ACTUATED] + 0.01, r.qd[ACTUATED]])
    np.testing.assert_array_equal(hold.torque(T_MOVING, qd_last, encoders),
                                  twin.torque(T_MOVING, encoders))


def test_a_bad_mode_is_named(parts):
    robot, idyn, ref = parts
    with pytest.raises(ValueError) as e:
        SafeAction("brake", robot, idyn, ref, kp_nm_rad=KP, kd_nms_rad=KD, damping_nms=1.0)
    assert str(e.value) == f"safe_mode must be one of {SAFE_MODES}, got 'brake'"
    with pytest.raises(ValueError) as e:
        safe_torque("stance_hold", np.zeros(NU), 1.0, np.ones(NU))
    assert str(e.value) == ("safe_torque has no model for mode 'stance_hold'; modes "
                            f"{SAFE_MODES}")
