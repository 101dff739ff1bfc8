"""PlanClock without ROS: the plan waits for a robot its controller stopped commanding (issue 25).

The simulated drives hold the stance where it stood while no command comes; a controller that
comes back (a pause) or starts mid-run (a respawn) finds its plan where the robot stands
instead of where the clock says. Times are whole control periods, as the simulator stamps them.
"""
import numpy as np
import pytest

from tripod_controller.controller import make_controller
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.supervisor import PlanClock
from tripod_description import ACTUATED
from tripod_scenario import ScenarioConfig

pytestmark = pytest.mark.core

T = 0.002
LAPSE = 0.01  # controller_node's stale_timeout_s, the drives' command timeout: 5 periods


@pytest.fixture(scope="module")
def reference(robot):
    return ReferenceTrajectory(robot, ScenarioConfig())


def _t(k: int) -> float:
    return k * T


def _joints(reference, k: int) -> np.ndarray:
    return reference.at(_t(k)).q[ACTUATED].copy()


def test_a_stream_without_a_lapse_keeps_the_simulations_time_exactly(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(0, 2000, 7):  # every period commanded (seven at a time: no matter)
        for j in range(k, k + 7):
            assert not clock.lapsed(_t(j))
            assert clock.plan_time(_t(j)) == _t(j)  # bit for bit: no offset is applied
            clock.commanded(_t(j))
    assert clock.resyncs == 0 and clock.offset_periods == 0


def test_a_pause_sets_the_plan_back_to_where_the_drives_held_the_robot(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1300):  # mid-square (the base moves from 0.5 s on)
        clock.commanded(_t(k))
    held = 1300 + 5  # the drives hold after their 5-period timeout, at the stance of then
    back = held + 1000  # a 2 s pause
    assert clock.lapsed(_t(back))
    assert clock.resync(_t(back), _joints(reference, held)) == back - held
    assert clock.plan_time(_t(back)) == pytest.approx(_t(held), abs=1e-12)
    clock.commanded(_t(back))
    assert not clock.lapsed(_t(back + 1))


def test_after_a_resync_the_plan_restarts_at_rest_and_returns_to_the_clocks_pace(reference):
    clock = PlanClock(reference, gap_s=LAPSE, ramp_s=0.5)
    for k in range(1300):
        clock.commanded(_t(k))
    back, held = 2305, 1305
    clock.resync(_t(back), _joints(reference, held))
    plan = reference.at(_t(held))
    start = clock.at(_t(back))
    # at rest where the robot stands: the plan's configuration, no velocity, no acceleration
    np.testing.assert_array_equal(start.q, plan.q)
    assert np.abs(start.qd).max() == 0.0 and np.abs(start.qdd).max() == 0.0
    assert np.abs(plan.qd[:2]).max() > 0.05  # the plan itself moves there (m/s)
    # the time-scaled rates: at a quarter of the ramp, q̇ = r q̇_p(τ) with r = σ(1/4)
    u = 0.25
    mid = clock.at(_t(back) + u * 0.5)
    tau = _t(held) + 0.5 * u ** 4 * (2.5 - 3 * u + u ** 2)
    r = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    np.testing.assert_allclose(mid.qd, r * reference.at(tau).qd, rtol=1e-12, atol=1e-15)
    # the ramp's end: half the ramp on from where it began, then one period per period, a
    # whole number of periods behind the clock (the reference's own table rows, bit for bit)
    end = back + 250
    assert clock.plan_time(_t(end)) == pytest.approx(_t(held) + 0.25, abs=1e-12)
    for k in (end, end + 1, end + 100):
        expected = reference.at(_t(k - (back - held) - 125))
        got = clock.at(_t(k))
        for a, b in ((got.q, expected.q), (got.qd, expected.qd), (got.qdd, expected.qdd)):
            np.testing.assert_array_equal(a, b)
def test_a_controller_started_mid_run_finds_the_plan_where_the_robot_stands(reference):
    clock = PlanClock(reference, gap_s=LAPSE)  # a respawned controller: nothing sent yet
    assert not clock.lapsed(0.0)  # the run's start is no lapse (the plan starts at 0)
    assert clock.lapsed(_t(1500))
    clock.resync(_t(1500), _joints(reference, 900))
    assert clock.plan_time(_t(1500)) == pytest.approx(_t(900), abs=1e-12)


def test_the_plan_never_runs_ahead_of_the_clock_nor_back_before_the_last_command(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1000):
        clock.commanded(_t(k))
    # joints of a plan time before the last command: the plan goes back no further than it
    clock.resync(_t(1500), _joints(reference, 400))
    assert clock.plan_time(_t(1500)) == pytest.approx(_t(999), abs=1e-12)
    # joints of a plan time after now: the plan stays at now
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1000):
        clock.commanded(_t(k))
    assert clock.resync(_t(1200), _joints(reference, 2500)) == 0


def test_a_robot_a_few_periods_behind_keeps_the_clocks_plan(reference):
    # a short lapse (the robot coasted on the last torque) or an estimator outage (the hold
    # servoed the running plan): 25 periods behind or less is the law's to catch up
    clock = PlanClock(reference, gap_s=LAPSE, keep_periods=25)
    for k in range(1300):
        clock.commanded(_t(k))
    assert clock.resync(_t(1310), _joints(reference, 1290)) == 0
    assert clock.plan_time(_t(1310)) == _t(1310) and clock.resyncs == 0
    assert clock.resync(_t(1340), _joints(reference, 1300)) == 40 and clock.resyncs == 1


def test_at_a_dwell_the_latest_of_the_equal_plan_points_is_taken(reference):
    # before the base and the arm move (the plan starts at rest) every plan point is the
    # stance: a robot held there waited, it did not go back to t = 0
    clock = PlanClock(reference, gap_s=LAPSE, keep_periods=0)
    clock.commanded(0.0)
    rest = _joints(reference, 0)
    k_moving = next(k for k in range(1, 1000) if np.sum((_joints(reference, k) - rest) ** 2)
                    > 1e-8)
    assert clock.resync(_t(k_moving - 1), rest) == 0  # set back by nothing
    assert clock.plan_time(_t(k_moving - 1)) == pytest.approx(_t(k_moving - 1), abs=1e-12)


def test_the_controller_tracks_the_resynchronized_plan(robot, reference):
    # the whole controller: after a 2 s lapse at a held stance, at rest, its reference is that
    # stance's plan point at rest: no error to answer (not 2 s of plan, centimetres away)
    ctrl = make_controller("dhsmc", robot, ScenarioConfig(), reference=reference)
    for k in range(1300):
        ref = reference.at(_t(k))
        ctrl.compute(_t(k), ref.q, ref.qd)
    held = reference.at(_t(1305))
    out = ctrl.compute(_t(2305), held.q, np.zeros_like(held.qd))
    assert np.abs(out.e).max() < 1e-12 and np.abs(out.s).max() < 1e-12
    assert ctrl.plan.resyncs == 1
    far = reference.at(_t(2305)).q
    assert np.abs(far[:2] - held.q[:2]).max() > 0.01  # the clock's plan point was cm away
