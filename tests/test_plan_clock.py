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
    # from there the plan runs on with the clock, one period per period
    assert not clock.lapsed(_t(back + 1))
    assert clock.plan_time(_t(back + 1)) == pytest.approx(_t(held + 1), abs=1e-12)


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


def test_at_a_dwell_the_latest_of_the_equal_plan_points_is_taken(reference):
    # before the base and the arm move (the plan starts at rest) every plan point is the
    # stance: a robot held there waited, it did not go back to t = 0
    clock = PlanClock(reference, gap_s=LAPSE)
    clock.commanded(0.0)
    rest = _joints(reference, 0)
    k_moving = next(k for k in range(1, 1000) if np.sum((_joints(reference, k) - rest) ** 2)
                    > 1e-8)
    clock.resync(_t(k_moving - 1), rest)
    assert clock.offset_periods == 0


def test_the_controller_tracks_the_resynchronized_plan(robot, reference):
    # the whole controller: after a 2 s lapse at a held stance its reference is that stance's
    # plan point, not the clock's (the error it answers is the tracking error, not 2 s of plan)
    ctrl = make_controller("dhsmc", robot, ScenarioConfig(), reference=reference)
    for k in range(1300):
        ref = reference.at(_t(k))
        ctrl.compute(_t(k), ref.q, ref.qd)
    held = reference.at(_t(1305))
    out = ctrl.compute(_t(2305), held.q, np.zeros_like(held.qd))
    assert np.abs(out.e[:6]).max() < 1e-12  # the plan's position is the robot's
    assert ctrl.plan.resyncs == 1
    far = reference.at(_t(2305)).q
    assert np.abs(far[:2] - held.q[:2]).max() > 0.01  # the clock's plan point was cm away
