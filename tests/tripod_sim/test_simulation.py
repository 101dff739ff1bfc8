"""The lock-step / free-run protocol (tripod_sim.simulation.Stepping), without ROS."""
import numpy as np
import pytest

from tripod_common.errors import MessageError
from tripod_sim.pacing import TickPacer
from tripod_sim.simulation import (
    STARTUP_RESEND_S,
    Action,
    SimConfig,
    SimCounters,
    Stepping,
)

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def stepping(**cfg):
    return Stepping(SimConfig(**cfg), SimCounters())


def test_lock_step_steps_only_on_the_answer_to_the_latest_measurement():
    s = stepping(lock_step=True, lock_step_timeout_s=1.0)
    s.sent(0.0, wall_s=10.0)
    assert s.command(0.0, sim_t_s=0.0, wall_s=10.004) is Action.STEP
    assert s.latency_s[-1] == pytest.approx(0.004)
    s.sent(0.002, wall_s=10.005)
    assert s.command(0.0, sim_t_s=0.002, wall_s=10.006) is Action.NONE  # answers the old one
    assert s.counters.late_commands == 1
    with pytest.raises(MessageError, match="ahead"):  # answers a measurement not taken yet
        s.command(0.004, sim_t_s=0.002, wall_s=10.006)
    assert s.command(0.002, sim_t_s=0.002, wall_s=10.007) is Action.STEP


def test_lock_step_re_sends_at_start_up_and_holds_after_a_timeout():
    s = stepping(lock_step=True, lock_step_timeout_s=0.5, lock_step_resend_s=10.0)
    s.sent(0.0, wall_s=0.0)
    assert s.tick(STARTUP_RESEND_S / 2) is Action.NONE
    assert s.tick(STARTUP_RESEND_S * 1.5) is Action.RESEND  # nobody answered yet: re-send
    s.resent(wall_s=0.15)
    assert s.command(0.0, sim_t_s=0.0, wall_s=0.2) is Action.STEP
    s.sent(0.002, wall_s=0.2)
    assert s.tick(0.6) is Action.NONE        # 0.4 s: still within the timeout
    assert s.tick(0.8) is Action.STEP_HELD   # 0.6 s: hold the last command, step
    assert s.counters.lock_step_timeouts == 1
    assert s.tick(2.0) is Action.NONE        # nothing pending until the next measurement


def test_lock_step_re_sends_an_unanswered_measurement_before_the_timeout():
    # issue 11: a measurement or its answer lost from a flooded queue costs a re-send
    # (lock_step_resend_s), not the whole timeout
    s = stepping(lock_step=True, lock_step_timeout_s=1.0, lock_step_resend_s=0.05)
    s.sent(0.0, wall_s=0.0)
    assert s.command(0.0, sim_t_s=0.0, wall_s=0.001) is Action.STEP
    s.sent(0.002, wall_s=1.0)
    assert s.tick(1.04) is Action.NONE
    assert s.tick(1.06) is Action.RESEND
    s.resent(wall_s=1.06)
    assert s.tick(1.1) is Action.NONE         # 0.04 s since the re-send
    assert s.tick(1.12) is Action.RESEND
    s.resent(wall_s=1.12)
    assert s.counters.lock_step_resends == 2
    assert s.command(0.002, sim_t_s=0.002, wall_s=1.13) is Action.STEP
    assert s.latency_s[-1] == pytest.approx(0.13)  # from the first send
    assert s.counters.lock_step_timeouts == 0


def test_free_run_holds_commands_and_counts_unanswered_periods():
    s = stepping(lock_step=False)
    s.sent(0.0, wall_s=0.0)
    assert s.tick(0.2) is Action.RESEND      # waits for the pipeline at t = 0
    # the answer to the last measurement: the coming period's command (stepped at once by
    # the node, sent at the tick); another answer to it changes nothing
    assert s.command(0.0, sim_t_s=0.0, wall_s=0.21) is Action.PREPARE
    assert s.command(0.0, sim_t_s=0.0, wall_s=0.211) is Action.NONE
    assert s.tick(0.22) is Action.STEP_HELD and s.counters.late_commands == 0
    s.sent(0.002, wall_s=0.22)
    assert s.tick(0.224) is Action.STEP_HELD and s.counters.late_commands == 1  # no answer
    s.sent(0.004, wall_s=0.224)
    with pytest.raises(MessageError, match="older"):  # older than the held command
        s.command(-0.002, sim_t_s=0.004, wall_s=0.225)
    # an answer to an older measurement, late: held for the period after, as it is
    assert s.command(0.002, sim_t_s=0.004, wall_s=0.2245) is Action.HOLD
    assert s.command(0.004, sim_t_s=0.004, wall_s=0.225) is Action.PREPARE
    assert s.tick(0.226) is Action.STEP_HELD and s.counters.late_commands == 1


def test_a_pause_is_no_lock_step_timeout():
    # ~/pause holds a waiting measurement; on resume its timeout counts from then (a run
    # paused for longer than lock_step_timeout_s stepped on the held command when resumed)
    s = stepping(lock_step=True, lock_step_timeout_s=0.5, lock_step_resend_s=10.0)
    s.sent(0.0, wall_s=0.0)
    assert s.command(0.0, sim_t_s=0.0, wall_s=0.001) is Action.STEP
    s.sent(0.002, wall_s=1.0)
    s.resumed(wall_s=9.0)                    # paused from about 1 s to 9 s
    assert s.tick(9.4) is Action.NONE        # 0.4 s after the resume: within the timeout
    assert s.command(0.002, sim_t_s=0.002, wall_s=9.41) is Action.STEP
    assert s.latency_s[-1] == pytest.approx(0.41)
    assert s.counters.lock_step_timeouts == 0
    s.resumed(wall_s=20.0)                   # nothing waiting: nothing to restart
    assert not s.waiting and s.tick(30.0) is Action.NONE


def test_free_run_counts_its_late_periods_after_the_start_apart():
    # issue 24: a run's verdict leaves out its first START_PERIODS (the processes' first
    # second); every period is still in late_commands
    from tripod_sim.simulation import START_PERIODS
    s = stepping(lock_step=False)
    n, late_at = START_PERIODS + 100, {3, 7, START_PERIODS + 1, START_PERIODS + 50}
    for k in range(n):
        stamp, wall = 0.002 * k, 10.0 + 0.002 * k
        s.sent(stamp, wall_s=wall)
        if k not in late_at:
            assert s.command(stamp, sim_t_s=stamp, wall_s=wall + 0.001) is Action.PREPARE
        assert s.tick(wall + 0.002) is Action.STEP_HELD
    c = s.counters
    assert (c.late_commands, c.periods_after_start, c.late_after_start) == (4, 100, 2)


# --- the tick schedule (TickPacer), on an injected clock (issue 26: no wall time in tests) ---
CONTROL_PERIOD_S = 0.002


@pytest.mark.parametrize("factor", [0.25, 0.5, 1.0, 2.0])
def test_free_run_ticks_at_the_real_time_factor_and_never_ahead_of_it(factor):
    """A timer asked every 0.1 ms of the injected clock for 2 s: after the first tick at the
    start, a tick every period / factor exactly (the earliest call within a quarter period
    of it), so the ticks over the clock's span are span / period, plus the one at the start and
    the quarter period the first is early. The spacing is exact up to the 0.1 ms grid of the
    calls (floats of 100 + k·1e-4)."""
    period = CONTROL_PERIOD_S / factor
    pacer = TickPacer(period, start_s=100.0)
    now = 100.0 + np.arange(0, 20000) * 1e-4
    ticks = now[[pacer.due(t) for t in now]]
    assert 0 <= len(ticks) - (now[-1] - now[0]) / period <= 1.25 + 1e-6
    np.testing.assert_allclose(np.diff(ticks[1:]), period, atol=1.01e-4)  # never ahead
    assert ticks[1] - ticks[0] == pytest.approx(0.75 * period, abs=1e-4)


def test_a_late_tick_moves_the_schedule_without_a_burst_of_catch_up_ticks():
    pacer = TickPacer(0.008, start_s=0.0)
    assert pacer.due(0.0)                   # the first tick at the start
    assert not pacer.due(0.005)             # 3 ms early: more than a quarter period
    assert pacer.due(0.0061)                # 1.9 ms early (within 2 ms): ticks, next at 16 ms
    assert pacer.next_s == pytest.approx(0.016)
    # a stall of 84 ms (ten ticks missed): the late call ticks and the schedule restarts
    # from it: one more tick is due at once, then the period again; not ten catch-up ticks
    assert pacer.due(0.100) and pacer.next_s == pytest.approx(0.100)
    assert pacer.due(0.1001) and pacer.next_s == pytest.approx(0.108)
    assert not pacer.due(0.1002) and not pacer.due(0.1059) and pacer.due(0.1061)


def test_as_fast_as_possible_ticks_at_every_call_and_a_bad_period_is_refused():
    pacer = TickPacer(0.0, start_s=5.0)
    assert all(pacer.due(5.0) for _ in range(10))  # real_time_factor 0: no waiting
    with pytest.raises(ValueError, match="tick period"):
        TickPacer(float("nan"), start_s=0.0)
