"""supervisor.py without ROS: the hold, its hysteresis and the resume's blend (issue 24 §3).

Every test counts control periods: the clock moves one period of 2 ms per step, and the
estimate of a period arrives (or not) after that period's clock, as the pipeline sends them.
"""
import numpy as np
import pytest

from tripod_controller.config import ControllerNodeConfig
from tripod_controller.supervisor import Command, ResumeBlend, Supervisor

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
