"""Reference trajectory and scenario config (issue 3, build item 1)."""
import dataclasses

import mujoco
import numpy as np
import pytest

from tripod_controller.reference import ReferenceTrajectory
from tripod_scenario.scenario import ScenarioConfig, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

SC = ScenarioConfig()


@pytest.fixture(scope="module")
def ref(robot):
    return ReferenceTrajectory(robot, SC)


def _segment_ends(sc):
    return sc.start_hold_s + np.cumsum(sc.segment_durations_s)


def test_base_goes_around_the_square_centred_on_the_stance(robot, ref):
    q0 = robot.stance_q()
    # the legs come back from the inverse kinematics of where q0 puts the feet: q0 to
    # round-off (the IK's arccos and atan2 of a 0.15 m leg: a few 1e-16 rad)
    np.testing.assert_allclose(ref.at(0.0).q, q0, rtol=0, atol=1e-12)
    h = SC.square_side_m / 2
    corners = [(h, h), (-h, h), (-h, -h), (h, -h), (h, h), (0.0, 0.0)]
    for t, xy in zip(_segment_ends(SC), corners):
        r = ref.at(t)
        np.testing.assert_allclose(r.q[0:2], q0[0:2] + xy, atol=1e-12)
        np.testing.assert_allclose(r.qd[0:2], 0.0, atol=1e-12)   # min-jerk rests at corners
    for t in np.linspace(0.0, SC.duration_s, 37):
        r = ref.at(t)
        np.testing.assert_allclose(r.q[2:6], q0[2:6], atol=0)      # z, roll, pitch, yaw held
        assert np.all(np.abs(r.q[0:2] - q0[0:2]) <= h + 1e-12)


def test_arm_joints_1_and_3_go_to_90_degrees(ref):
    end = ref.at(SC.arm_start_s + SC.arm_duration_s)
    np.testing.assert_allclose(end.q[[15, 17]], np.pi / 2, atol=1e-12)
    assert end.q[16] == 0.0
    np.testing.assert_array_equal(ref.at(SC.arm_start_s).q[15:18], 0.0)


def test_leg_velocities_and_accelerations_satisfy_the_contact_constraint(robot, ref):
    """J_c q̇_d = 0 and J_c q̈_d + J̇_c q̇_d = 0: solved exactly per leg (round-off only)."""
    data = robot.make_data()
    for t in np.linspace(0.1, SC.duration_s - 0.1, 25):
        r = ref.at(t)
        terms = robot.terms(data, r.q, r.qd)
        assert np.abs(terms.J_c @ r.qd).max() < 1e-12
        assert np.abs(terms.J_c @ r.qdd + terms.Jdot_qdot).max() < 1e-10


def test_derivatives_match_finite_differences(ref):
    """Central differences with h = 1e-5 s: truncation ~h²·q⁽³⁾ < 1e-8, round-off ~1e-11.
    q̈_d is exact on the interpolated legs while the finite difference of q̇_d also sees
    the cubic Hermite interpolation of the leg positions between 2 ms RK4 nodes, measured
    below 1e-4 of the peak acceleration; the tolerances leave a factor of ten."""
    h = 1e-5
    ts = np.linspace(0.05, SC.duration_s - 0.05, 97)
    qdd_peak = max(np.abs(ref.at(t).qdd).max() for t in ts)
    for t in ts:
        r, up, dn = ref.at(t), ref.at(t + h), ref.at(t - h)
        np.testing.assert_allclose((up.q - dn.q) / (2 * h), r.qd, atol=1e-6)
        np.testing.assert_allclose((up.qd - dn.qd) / (2 * h), r.qdd, atol=1e-3 * qdd_peak)


def test_planned_contact_points_stay_on_the_ground_and_move_only_by_rolling(robot, ref):
    """The contact point moves only as the sphere rolls: v_centre = r ω_shank × ẑ.

    Independent of the contact Jacobian: the foot centre's displacement from the analytic FK
    is compared with r ∫ ω × ẑ dt, ω from MuJoCo's rotational Jacobian of the shank
    (trapezoid rule, 1 ms: error ~1e-7 m against displacements of millimetres).
    """
    r_foot = robot.foot_radius
    data = robot.make_data()
    zhat = np.array([0.0, 0.0, 1.0])
    jacr = np.zeros((3, 18))
    shanks = [robot.mj.body(f"leg{i}_shank").id for i in (1, 2, 3)]
    ts = np.arange(0.0, SC.duration_s + 1e-9, 0.001)
    rolled, prev = np.zeros((3, 3)), None
    p0 = ref.planned_contact_points(0.0)
    for t in ts:
        r = ref.at(t)
        robot.set_state(data, r.q, r.qd)
        v = np.array([r_foot * np.cross(_omega(robot, data, b, jacr, r.qd), zhat)
                      for b in shanks])
        if prev is not None:
            rolled += 0.5 * (v + prev) * 0.001
        prev = v
    p_end = ref.planned_contact_points(ts[-1])
    np.testing.assert_allclose(p_end[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(p_end - p0, rolled, atol=2e-6)
    # rolling matters: a feet-fixed IK would misplace some foot by more than a millimetre
    assert np.linalg.norm(rolled, axis=1).max() > 1e-3


def test_planned_contact_points_are_the_feet_one_radius_down_on_the_ground(robot, ref):
    """The fast part of the test above (deselected from `make mutation` for its length): the
    planned contact point is the foot centre of the plan's q moved down by the foot radius,
    on the flat ground (z = 0 to the IK's rounding, 1e-9 m as above)."""
    for t in (0.0, SC.arm_start_s + 0.5 * SC.arm_duration_s, SC.duration_s):
        p = ref.planned_contact_points(t)
        centres = robot.feet_fk(ref.at(t).q)
        assert p.shape == (3, 3)
        np.testing.assert_array_equal(p[:, 0:2], centres[:, 0:2])
        np.testing.assert_allclose(p[:, 2], centres[:, 2] - robot.foot_radius, rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-9)


def _omega(robot, data, body, jacr, qd):
    mujoco.mj_jacBody(robot.mj, data, None, jacr, body)
    return jacr @ qd


def test_step_profile_jumps_with_the_feet_fixed(robot):
    sc = dataclasses.replace(SC, profile="step")
    ref = ReferenceTrajectory(robot, sc)
    r = ref.at(sc.start_hold_s + 1e-6)
    np.testing.assert_allclose(r.q[0:2], [0.045, 0.045], atol=1e-12)
    np.testing.assert_array_equal(r.qd, 0.0)
    np.testing.assert_allclose(robot.feet_fk(r.q), robot.feet_fk(robot.stance_q()), atol=1e-9)


def test_scenario_file_equals_the_defaults():
    assert load_scenario("config/scenario.yaml") == ScenarioConfig()
    # the run the file describes: 0.2 s hold + 0.8 s to the corner + 4 sides of 1.25 s
    # + 0.8 s back + 0.5 s hold = 7.3 s (the yaml's own sum), i.e. 3650 periods of 2 ms
    assert SC.duration_s == pytest.approx(0.2 + 0.8 + 4 * 1.25 + 0.8 + 0.5, abs=1e-12)
    assert SC.n_steps == 3650
    # ... and it holds everything the scenario schedules: the arm's motion, the shock, the load
    assert SC.arm_start_s + SC.arm_duration_s < SC.duration_s
    assert SC.shock_end_s < SC.load_start_s < SC.duration_s


@pytest.mark.parametrize("key, value, match", [
    ("profile", "linear", "profile"),
    ("side_s", 0.0, "side_s"),
    ("start_hold_s", -1.0, "start_hold_s"),
    ("shock_end_s", 0.5, "shock_end_s"),
    ("plant_mass_scale", -2.0, "plant_mass_scale"),
])
def test_bad_scenario_values_are_rejected(key, value, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(**{key: value})


def test_unknown_scenario_key_is_rejected():
    with pytest.raises(ValueError, match="side_length"):
        load_scenario({"/**": {"ros__parameters": {"side_length": 0.1}}})
    assert load_scenario({"side_length": 0.1}, ignore_unknown=True) == ScenarioConfig()


def test_mass_scale_keeps_the_centre_of_mass():
    """Regression (found in issue 3): scaling masses without mj_setConst left the subtree
    masses stale and scaled the reported CoM by the mass scale."""
    from tripod_description import RobotModel
    coms = []
    for scale in (1.0, 1.2):
        robot = RobotModel.load(mass_scale=scale)
        data = robot.make_data()
        robot.set_state(data, robot.stance_q(), np.zeros(18))
        coms.append(robot.com(data))
    np.testing.assert_allclose(coms[1], coms[0], atol=1e-12)


def test_a_grid_lookup_hands_out_read_only_rows_of_the_table(ref):
    # issue 24: `at` returns the table's rows, not copies; a caller writing into one would
    # change the plan for every later caller, so the rows refuse it
    r = ref.at(1.0)
    for a in (r.q, r.qd, r.qdd):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0
    np.testing.assert_array_equal(ref.at(1.0).q, r.q)
