"""supervisor.py without ROS: the hold, its hysteresis and the resume's blend (issue 24 §3).

Every test counts control periods: the clock moves one period of 2 ms per step, and the
estimate of a period arrives (or not) after that period's clock, as the pipeline sends them.

PlanClock without ROS: the plan waits for a robot its controller stopped commanding (issue 25).

The simulated drives hold the stance where it stood while no command comes; a controller that
comes back (a pause) or starts mid-run (a respawn) finds its plan where the robot stands
instead of where the clock says. Times are whole control periods, as the simulator stamps them.
"""
import numpy as np
import pytest

from tripod_controller.config import ControllerNodeConfig
from tripod_controller.controller import make_controller
from tripod_controller.reference import ReferenceTrajectory
from tripod_controller.supervisor import Command, PlanClock, ResumeBlend, Supervisor
from tripod_description import ACTUATED
from tripod_scenario import ScenarioConfig

pytestmark = pytest.mark.core


T = 0.002          # control period (s)
TIMEOUT = 0.01     # controller_node's default stale_timeout_s: 5 periods
N = 25             # its default resume_after_estimates


def _sup(n=N):
    return Supervisor(stale_timeout_s=TIMEOUT, resume_after_estimates=n)


def _t(k: int) -> float:
    return 1.0 + k * T  # stamps as the simulator makes them: 1 s plus k periods


def test_no_hold_before_the_first_estimate():
    # the pipeline is starting: clocks without any estimate are no outage
    sup = _sup()
    assert all(sup.on_clock(_t(k)) is Command.NOTHING for k in range(100))
    assert not sup.holding and sup.counters.hold_entries == 0


def test_a_real_stall_holds_within_the_timeout_and_on_every_clock_after():
    sup = _sup()
    for k in range(10):
        assert sup.on_clock(_t(k)) is Command.NOTHING
        assert sup.on_estimate(_t(k)) is Command.CONTROL
    # the estimator stops after the estimate of period 9
    commands = [sup.on_clock(_t(k)) for k in range(10, 40)]
    first = commands.index(Command.START_HOLD)
    # held at the first clock more than the timeout (5 periods) after the last estimate;
    # the 5th clock is 10 ms on, not more, up to the stamps' rounding: the 5th or the 6th
    assert first + 1 in (5, 6), commands
    assert commands[:first] == [Command.NOTHING] * first
    assert commands[first + 1:] == [Command.HOLD] * (len(commands) - first - 1)
    assert sup.counters.hold_entries == 1 and sup.counters.hold_periods == 30 - first


def _old_rule_switches(events) -> int:
    """Mode switches of the rule controller_node had before the supervisor: hold past the
    timeout, the law back on the first estimate within the timeout of the clock."""
    holding, last, clock, switches = False, None, None, 0
    for kind, t in events:
        if kind == "clock":
            clock = t
            if last is not None and t - last > TIMEOUT and not holding:
                holding, switches = True, switches + 1
        elif clock - t <= TIMEOUT:
            last = t
            if holding:
                holding, switches = False, switches + 1
    return switches


def _overloaded(cycles: int, fresh_periods: int = 2, stalled_periods: int = 6):
    """Issue 24's overloaded loop: per cycle, the estimates of a few periods arrive on time,
    then the estimator stalls for ``stalled_periods`` (more than the timeout) and delivers
    its queue at once, the older part of it stale on arrival."""
    events, k = [], 0
    for _ in range(cycles):
        for _ in range(fresh_periods):
            events += [("clock", _t(k)), ("estimate", _t(k))]
            k += 1
        first_queued = k
        for _ in range(stalled_periods):
            events.append(("clock", _t(k)))
            k += 1
        events += [("estimate", _t(j)) for j in range(first_queued, k)]
    return events


def _feed(sup, events):
    return [sup.on_clock(t) if kind == "clock" else sup.on_estimate(t) for kind, t in events]


def test_an_overloaded_loop_does_not_toggle():
    # 50 cycles of 8 periods: the old rule switched twice a cycle (a hold, then the law on
    # the first fresh estimate of the queue); the supervisor enters the hold once and stays
    # in it while the stream keeps lapsing (no 25 fresh estimates in a row)
    events = _overloaded(50)
    assert _old_rule_switches(events) >= 2 * 49  # the sequence does toggle the old rule
    sup = _sup()
    commands = _feed(sup, events)
    assert sup.counters.hold_entries == 1 and sup.counters.resumes == 0
    assert Command.RESUME not in commands and sup.holding
    assert sup.counters.stale_estimates_ignored > 0  # the queue's old part, counted
    # every period still gets a command: the hold on each stale clock or held estimate
    assert commands.count(Command.CONTROL) == 2  # only before the first stall


def test_the_law_resumes_on_the_nth_fresh_estimate_in_a_row_and_not_before():
    sup = _sup()
    events = _overloaded(3) + [("clock", _t(100))]  # a stall: holding
    _feed(sup, events)
    assert sup.holding
    answers = []
    for k in range(101, 101 + N + 5):  # a sustained fresh stream
        # its first clock still finds the stream stale; after that each period's estimate
        # answers it
        assert sup.on_clock(_t(k)) is (Command.HOLD if k == 101 else Command.NOTHING)
        answers.append(sup.on_estimate(_t(k)))
    assert answers[:N - 1] == [Command.HOLD] * (N - 1)
    assert answers[N - 1] is Command.RESUME
    assert answers[N:] == [Command.CONTROL] * 5
    assert sup.counters.resumes == 1 and sup.counters.estimates_held >= N - 1


@pytest.mark.parametrize("lapse", ["stale clock", "stale estimate"])
def test_a_lapse_in_the_fresh_stream_starts_the_count_again(lapse):
    sup = _sup(n=5)
    sup.on_estimate(_t(0))
    for k in range(1, 10):
        sup.on_clock(_t(k))
    assert sup.holding
    k = 10
    for _ in range(4):  # four fresh in a row: one short
        sup.on_clock(_t(k))
        assert sup.on_estimate(_t(k)) is Command.HOLD
        k += 1
    if lapse == "stale clock":  # the estimator stalls again past the timeout
        k += 6
        assert sup.on_clock(_t(k)) is Command.HOLD
    else:  # one arrives more than the timeout late
        sup.on_clock(_t(k + 6))
        assert sup.on_estimate(_t(k)) is Command.IGNORE
        k += 6
    answers = []
    for j in range(k + 1, k + 6):
        sup.on_clock(_t(j))
        answers.append(sup.on_estimate(_t(j)))
    assert answers == [Command.HOLD] * 4 + [Command.RESUME]


def test_an_estimate_stale_on_arrival_is_ignored_in_control_too():
    sup = _sup()
    sup.on_clock(_t(0))
    sup.on_estimate(_t(0))
    sup.on_clock(_t(3))
    assert sup.on_estimate(_t(3) - TIMEOUT - T) is Command.IGNORE
    assert not sup.holding and sup.last_estimate_s == _t(0)
    assert sup.counters.stale_estimates_ignored == 1


def test_reset_forgets_the_outage_but_keeps_the_counts():
    sup = _sup()
    sup.on_estimate(_t(0))
    sup.on_clock(_t(10))
    assert sup.holding
    sup.reset()
    assert not sup.holding and sup.clock_s is None
    assert sup.on_clock(0.0) is Command.NOTHING  # nothing estimated since the reset
    assert sup.counters.hold_entries == 1


@pytest.mark.parametrize("kwargs, match", [
    ({"stale_timeout_s": 0.0}, "stale_timeout_s must be a finite number > 0"),
    ({"stale_timeout_s": float("nan")}, "stale_timeout_s"),
    ({"resume_after_estimates": 0}, "resume_after_estimates must be an integer >= 1"),
    ({"resume_after_estimates": 2.5}, "resume_after_estimates"),
    ({"resume_after_estimates": True}, "resume_after_estimates")])
def test_bad_parameters_are_refused_naming_them(kwargs, match):
    args = {"stale_timeout_s": TIMEOUT, "resume_after_estimates": N, **kwargs}
    with pytest.raises(ValueError, match=match):
        Supervisor(**args)
    with pytest.raises(ValueError, match=match.split()[0]):
        ControllerNodeConfig(**kwargs)


def test_the_blend_fades_the_step_from_the_hold_to_the_law_linearly():
    limits = np.full(12, 10.0)
    blend = ResumeBlend(4)
    hold, law = np.full(12, 2.0), np.full(12, -2.0)
    assert blend.held(hold) is hold
    blend.start(law)
    got = [blend.apply(law, limits)[0] for _ in range(6)]
    # k = 0 is the hold's torque, k = 4 the law's; the step is a quarter per command
    np.testing.assert_allclose(got, [2.0, 1.0, 0.0, -1.0, -2.0, -2.0], atol=1e-15)
    assert not blend.active
    # clipped to the motor limits; no blend without a hold torque or with 0 periods
    blend.held(np.full(12, 30.0))
    blend.start(law)
    np.testing.assert_array_equal(blend.apply(law, limits), limits)
    blend.stop()  # a new outage or a reset: no hold torque to start from
    blend.start(law)
    assert blend.apply(law, limits) is law
    never = ResumeBlend(0)
    never.held(hold)
    never.start(law)
    assert never.apply(law, limits) is law
    with pytest.raises(ValueError, match="resume_blend_periods"):
        ResumeBlend(-1)


LAPSE = 0.01  # controller_node's stale_timeout_s, the drives' command timeout: 5 periods


@pytest.fixture(scope="module")
def reference(robot):
    return ReferenceTrajectory(robot, ScenarioConfig())


def _stamp(k: int) -> float:
    return k * T


def _joints(reference, k: int) -> np.ndarray:
    return reference.at(_stamp(k)).q[ACTUATED].copy()


def test_a_stream_without_a_lapse_keeps_the_simulations_time_exactly(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(0, 2000, 7):  # every period commanded (seven at a time: no matter)
        for j in range(k, k + 7):
            assert not clock.lapsed(_stamp(j))
            assert clock.plan_time(_stamp(j)) == _stamp(j)  # bit for bit: no offset is applied
            clock.commanded(_stamp(j))
    assert clock.resyncs == 0 and clock.offset_periods == 0


def test_a_pause_sets_the_plan_back_to_where_the_drives_held_the_robot(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1300):  # mid-square (the base moves from 0.5 s on)
        clock.commanded(_stamp(k))
    held = 1300 + 5  # the drives hold after their 5-period timeout, at the stance of then
    back = held + 1000  # a 2 s pause
    assert clock.lapsed(_stamp(back))
    assert clock.resync(_stamp(back), _joints(reference, held)) == back - held
    assert clock.plan_time(_stamp(back)) == pytest.approx(_stamp(held), abs=1e-12)
    clock.commanded(_stamp(back))
    assert not clock.lapsed(_stamp(back + 1))


def test_after_a_resync_the_plan_restarts_at_rest_and_returns_to_the_clocks_pace(reference):
    clock = PlanClock(reference, gap_s=LAPSE, ramp_s=0.5)
    for k in range(1300):
        clock.commanded(_stamp(k))
    back, held = 2305, 1305
    clock.resync(_stamp(back), _joints(reference, held))
    plan = reference.at(_stamp(held))
    start = clock.at(_stamp(back))
    # at rest where the robot stands: the plan's configuration, no velocity, no acceleration
    np.testing.assert_array_equal(start.q, plan.q)
    assert np.abs(start.qd).max() == 0.0 and np.abs(start.qdd).max() == 0.0
    assert np.abs(plan.qd[:2]).max() > 0.05  # the plan itself moves there (m/s)
    # the time-scaled rates: at a quarter of the ramp, q̇ = r q̇_p(τ) with r = σ(1/4)
    u = 0.25
    mid = clock.at(_stamp(back) + u * 0.5)
    tau = _stamp(held) + 0.5 * u ** 4 * (2.5 - 3 * u + u ** 2)
    r = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    np.testing.assert_allclose(mid.qd, r * reference.at(tau).qd, rtol=1e-12, atol=1e-15)
    # the ramp's end: half the ramp on from where it began, then one period per period, a
    # whole number of periods behind the clock (the reference's own table rows, bit for bit)
    end = back + 250
    assert clock.plan_time(_stamp(end)) == pytest.approx(_stamp(held) + 0.25, abs=1e-12)
    for k in (end, end + 1, end + 100):
        expected = reference.at(_stamp(k - (back - held) - 125))
        got = clock.at(_stamp(k))
        for a, b in ((got.q, expected.q), (got.qd, expected.qd), (got.qdd, expected.qdd)):
            np.testing.assert_array_equal(a, b)
def test_a_controller_started_mid_run_finds_the_plan_where_the_robot_stands(reference):
    clock = PlanClock(reference, gap_s=LAPSE)  # a respawned controller: nothing sent yet
    assert not clock.lapsed(0.0)  # the run's start is no lapse (the plan starts at 0)
    assert clock.lapsed(_stamp(1500))
    clock.resync(_stamp(1500), _joints(reference, 900))
    assert clock.plan_time(_stamp(1500)) == pytest.approx(_stamp(900), abs=1e-12)


def test_the_plan_never_runs_ahead_of_the_clock_nor_back_before_the_last_command(reference):
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1000):
        clock.commanded(_stamp(k))
    # joints of a plan time before the last command: the plan goes back no further than it
    clock.resync(_stamp(1500), _joints(reference, 400))
    assert clock.plan_time(_stamp(1500)) == pytest.approx(_stamp(999), abs=1e-12)
    # joints of a plan time after now: the plan stays at now
    clock = PlanClock(reference, gap_s=LAPSE)
    for k in range(1000):
        clock.commanded(_stamp(k))
    assert clock.resync(_stamp(1200), _joints(reference, 2500)) == 0


def test_a_robot_a_few_periods_behind_keeps_the_clocks_plan(reference):
    # a short lapse (the robot coasted on the last torque) or an estimator outage (the hold
    # servoed the running plan): 25 periods behind or less is the law's to catch up
    clock = PlanClock(reference, gap_s=LAPSE, keep_periods=25)
    for k in range(1300):
        clock.commanded(_stamp(k))
    assert clock.resync(_stamp(1310), _joints(reference, 1290)) == 0
    assert clock.plan_time(_stamp(1310)) == _stamp(1310) and clock.resyncs == 0
    assert clock.resync(_stamp(1340), _joints(reference, 1300)) == 40 and clock.resyncs == 1


def test_at_a_dwell_the_latest_of_the_equal_plan_points_is_taken(reference):
    # before the base and the arm move (the plan starts at rest) every plan point is the
    # stance: a robot held there waited, it did not go back to t = 0
    clock = PlanClock(reference, gap_s=LAPSE, keep_periods=0)
    clock.commanded(0.0)
    rest = _joints(reference, 0)
    k_moving = next(k for k in range(1, 1000) if np.sum((_joints(reference, k) - rest) ** 2)
                    > 1e-8)
    assert clock.resync(_stamp(k_moving - 1), rest) == 0  # set back by nothing
    assert clock.plan_time(_stamp(k_moving - 1)) == pytest.approx(_stamp(k_moving - 1), abs=1e-12)


def test_the_controller_tracks_the_resynchronized_plan(robot, reference):
    # the whole controller: after a 2 s lapse at a held stance, at rest, its reference is that
    # stance's plan point at rest: no error to answer (not 2 s of plan, centimetres away)
    ctrl = make_controller("dhsmc", robot, ScenarioConfig(), reference=reference)
    for k in range(1300):
        ref = reference.at(_stamp(k))
        ctrl.compute(_stamp(k), ref.q, ref.qd)
    held = reference.at(_stamp(1305))
    out = ctrl.compute(_stamp(2305), held.q, np.zeros_like(held.qd))
    assert np.abs(out.e).max() < 1e-12 and np.abs(out.s).max() < 1e-12
    assert ctrl.plan.resyncs == 1
    far = reference.at(_stamp(2305)).q
    assert np.abs(far[:2] - held.q[:2]).max() > 0.01  # the clock's plan point was cm away


def test_a_join_starts_at_the_measured_state_and_ends_on_the_plan(reference):
    """Bumpless transfer (`PlanClock.join`): at the join the reference is the robot's state
    (position and rate), over ramp_s it blends into the plan (continuous rates: the blend's
    q̇ is the derivative of its q), and from ramp_s on it is the plan's own, bit for bit."""
    clock = PlanClock(reference, gap_s=LAPSE, ramp_s=0.5)
    k0 = 1300  # on the square: the plan moves
    plan0 = reference.at(_t(k0))
    q = plan0.q.copy()
    q[0] += 0.004  # the base 4 mm off and at rest, as the drives left it
    qd = np.zeros(18)
    clock.join(_t(k0), q, qd)
    start = clock.at(_t(k0))
    np.testing.assert_allclose(start.q, q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(start.qd, qd, rtol=0, atol=1e-15)
    # q̇ of the blend against a central difference of its q (1e-7: the difference's O(dt²)
    # error on millimetre offsets over a 0.5 s blend)
    dt = 1e-5
    for u in (0.1, 0.5, 0.9):
        t = _t(k0) + u * 0.5
        fd = (clock.at(t + dt).q - clock.at(t - dt).q) / (2 * dt)
        np.testing.assert_allclose(clock.at(t).qd, fd, rtol=0, atol=1e-7)
    # the offset only shrinks: the base's distance to the plan never grows along the blend
    gaps = [abs(clock.at(_t(k)).q[0] - reference.at(_t(k)).q[0]) for k in range(k0, k0 + 251)]
    assert gaps[0] == pytest.approx(0.004, abs=1e-12) and gaps[-1] < 1e-15
    assert all(b <= a + 1e-15 for a, b in zip(gaps, gaps[1:]))
    for k in (k0 + 250, k0 + 300):
        got, expected = clock.at(_t(k)), reference.at(_t(k))
        for a, b in ((got.q, expected.q), (got.qd, expected.qd), (got.qdd, expected.qdd)):
            np.testing.assert_array_equal(a, b)
