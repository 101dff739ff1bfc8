"""controller_node's answers without ROS: the law under its supervisor (supervised.py).

The estimate stands still at the start pose and the clock moves one period of 2 ms per step;
every expectation counts periods and answers. The law's torques are compared with those of a
twin Controller computing the same estimates (bit for bit: the same arithmetic).
"""
import numpy as np
import pytest

from tripod_controller.config import node_parameters
from tripod_controller.supervised import Notice, SupervisedControl
from tripod_description import ACTUATED, NU

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

T = 0.002  # control period (s)
# the node's defaults: stale_timeout_s 0.01 s = 5 periods, resume_after_estimates 25,
# resume_blend_periods 10, safe_mode stance_hold


def _build(encoders=None, **given):
    """The node's core; ``encoders`` None: a fresh raw encoder sample at every clock, the
    robot standing at its start stance (what a stalled estimator leaves the node)."""
    cfg, scenario, law = node_parameters("controller_node", given)
    core = SupervisedControl.build(cfg, scenario, law, encoders=encoders or (lambda: fresh()))
    theta0 = np.concatenate([core._last_q[ACTUATED], np.zeros(NU)])

    def fresh():
        t = core.supervisor.clock_s
        return (0.0 if t is None else t), theta0
    return core, cfg


def _estimate(core, k):
    return k * T, core._last_q.copy(), np.zeros(core.ctrl.robot.mj.nv)


def _stall(core, k0, periods):
    """Clocks without estimates from period k0 on; returns the answers."""
    return [core.on_clock((k0 + j) * T) for j in range(periods)]


def test_a_fresh_stream_gets_the_laws_torque_exactly():
    core, _ = _build()
    twin, _ = _build()
    for k in range(5):
        t, q, qd = _estimate(core, k)
        assert core.on_clock(t) is None
        answer = core.on_estimate(t, q, qd)
        expected = twin.ctrl.compute(t, q, qd)
        assert answer.out is not None
        np.testing.assert_array_equal(answer.tau, expected.tau)
    assert not core.take_notices()


def test_a_stall_holds_on_every_clock_and_says_so_once():
    core, cfg = _build()
    for k in range(3):
        core.on_estimate(*_estimate(core, k))
    answers = _stall(core, 3, 20)
    # the last estimate at period 2; the timeout is 5 periods: the clocks of periods 3 to 6
    # (at most 4 periods after it) are no outage, those from 8 on (6 after it) all hold
    assert cfg.stale_timeout_s == 5 * T
    assert all(a is None for a in answers[:4])
    assert all(a is not None and a.out is None for a in answers[5:])
    assert [n for n, _ in core.take_notices()] == [Notice.STALE]
    assert core.counters()["stale"] and core.counters()["hold_entries"] == 1


def test_the_law_resumes_after_enough_fresh_estimates_from_the_holds_torque():
    core, cfg = _build()
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 20)
    core.take_notices()
    k, held = 21, []
    q = core._last_q.copy()
    q[8] += 0.05  # a joint 0.05 rad off the plan after the outage: the law's torque differs
    qd = np.zeros(core.ctrl.robot.mj.nv)
    for _ in range(cfg.resume_after_estimates - 1):  # the stream proves itself: held
        core.on_clock(k * T)
        held.append(core.on_estimate(k * T, q, qd))
        k += 1
    assert all(a.out is None for a in held)
    core.on_clock(k * T)
    resumed = core.on_estimate(k * T, q, qd)
    assert resumed.out is not None
    assert [n for n, _ in core.take_notices()] == [Notice.RESUMED]
    # the fade starts at the hold's last torque (k = 0 of ResumeBlend), not at the law's:
    # τ_law + (τ_hold − τ_law) equals τ_hold to the rounding of that sum (1e-12 N m)
    np.testing.assert_allclose(resumed.tau, held[-1].tau, rtol=0, atol=1e-12)
    assert np.abs(resumed.out.tau - held[-1].tau).max() > 1e-6


def test_a_gain_change_waits_out_the_hold_and_is_taken_when_the_law_runs():
    core, _ = _build()
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 20)
    asked = []

    def take():
        asked.append(True)
        return None
    core.on_clock(21 * T)
    core.on_estimate(*_estimate(core, 21), take_gains=take)  # held: the change not taken
    assert asked == []
    fresh, _ = _build()
    fresh.on_estimate(*_estimate(fresh, 0), take_gains=take)  # the law runs: taken
    assert asked == [True]


def test_a_state_the_law_cannot_take_is_held_and_counted():
    core, _ = _build()
    t, q, qd = _estimate(core, 0)
    q[3] = np.nan
    answer = core.on_estimate(t, q, qd)
    assert answer.out is None and np.isfinite(answer.tau).all()
    assert core.control_failures == 1
    assert [n for n, _ in core.take_notices()] == [Notice.CONTROL_FAILED]


def test_the_stance_hold_reads_the_encoders_only_while_they_are_fresh():
    reads = []

    def encoders():
        reads.append(True)
        return None
    core, _ = _build(encoders=encoders)
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 10)
    assert reads  # the stance hold asked for them
    damping, _ = _build(encoders=encoders, safe_mode="damping")
    reads.clear()
    damping.on_estimate(*_estimate(damping, 0))
    _stall(damping, 1, 10)
    assert reads == []  # no stance: never read
    assert damping.hold_reference(0.0) is None and core.hold_reference(0.0) is not None


@pytest.mark.parametrize("safe_mode", ["stance_hold", "damping", "zero_torque"])
def test_the_shell_subscribes_to_the_encoders_exactly_when_the_safe_action_reads_them(
        safe_mode):
    reads = []

    def encoders():
        reads.append(True)
        return None
    core, _ = _build(encoders=encoders, safe_mode=safe_mode)
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 10)  # an outage: the safe action holds
    assert core.supervisor.holding
    assert core.reads_encoders == bool(reads)


@pytest.mark.parametrize("sample_age_periods", [None, 6, 50])
def test_without_fresh_encoders_the_stance_hold_leaves_the_robot_to_the_drives(
        sample_age_periods):
    """No encoder sample, or one older than the 5-period timeout when the hold needs it: the
    hold commands nothing (the simulated drives hold on the plant's encoders after their own
    timeout) and counts it; never a blind feedforward-only torque."""
    holder = {}

    def encoders():
        core = holder["core"]
        if sample_age_periods is None:
            return None
        t = core.supervisor.clock_s - sample_age_periods * T
        return t, np.concatenate([core._last_q[ACTUATED], np.zeros(NU)])
    core, _ = _build(encoders=encoders)
    holder["core"] = core
    core.on_estimate(*_estimate(core, 0))
    answers = _stall(core, 1, 20)
    held = answers[5:]  # the clocks from 6 periods after the estimate on: the outage
    assert all(a is None for a in answers) and len(held) == 15
    assert core.counters()["hold_left_to_drives"] == len(held)
    assert core.counters()["stale_periods"] == len(held)  # still the supervisor's hold


def test_the_stance_hold_servoes_the_plan_on_fresh_encoders():
    """τ = τ_ID(plan) + K_p (θ_d − θ_enc) + K_d (θ̇_d − θ̇_enc) (safe_hold.py): a joint 0.05 rad
    off its plan angle gets K_p × 0.05 N m more than the one on it (the feedforward is the
    same: the plan and the time are)."""
    offset = np.zeros(2 * NU)
    holder = {}

    def encoders():
        core = holder["core"]
        theta = np.concatenate([core._last_q[ACTUATED], np.zeros(NU)]) + offset
        return core.supervisor.clock_s, theta
    core, cfg = _build(encoders=encoders)
    twin, _ = _build(encoders=encoders)
    for c in (core, twin):
        holder["core"] = c
        c.on_estimate(*_estimate(c, 0))
    holder["core"] = core
    on_plan = _stall(core, 1, 8)[-1]
    offset[4] = 0.05
    holder["core"] = twin
    off_plan = _stall(twin, 1, 8)[-1]
    assert on_plan is not None and off_plan is not None
    diff = on_plan.tau - off_plan.tau
    # the plan's joint angle minus the encoder's: -0.05 rad on joint 4 only (1e-9: rounding)
    np.testing.assert_allclose(diff[4], cfg.safe_kp_nm_rad * 0.05, rtol=1e-9)
    np.testing.assert_allclose(np.delete(diff, 4), 0.0, atol=1e-9)
    assert core.counters()["hold_left_to_drives"] == 0


def test_a_restart_forgets_the_stream():
    core, _ = _build()
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 20)
    core.restart()
    assert all(a is None for a in _stall(core, 0, 20))  # no estimate yet: no outage


def test_the_law_resumes_on_the_robots_state_not_on_a_plan_that_ran_on():
    """After a hold the drives held (no command reached them), the law takes over where the
    robot stands: the plan re-synchronized to it (it ran on while the robot stood) and joined
    from the measured state (`PlanClock.join`), so its first reference is the estimate and
    its error zero, instead of a reference that ran 0.3 s ahead of a robot at rest."""
    core, cfg = _build(encoders=lambda: None)  # no fresh encoders: the hold leaves it to
    k0 = 600  # 1.2 s: the base on the square     # the drives, the robot stands
    plan = core.ctrl.plan.reference
    for k in range(k0 - 5, k0 + 1):  # the law runs, the robot on its plan
        ref = plan.at(k * T)
        core.on_clock(k * T)
        assert core.on_estimate(k * T, ref.q, ref.qd).out is not None
    stood = plan.at(k0 * T)
    q_stood = stood.q.copy()
    q_stood[0] += 0.003  # the base sagged 3 mm under the drives' hold: off any plan point
    answers = _stall(core, k0 + 1, 150)  # 0.3 s: the drives hold the robot where it stood
    assert all(a is None for a in answers)
    k = k0 + 151
    for _ in range(cfg.resume_after_estimates):
        core.on_clock(k * T)
        answer = core.on_estimate(k * T, q_stood, np.zeros(18))
        k += 1
    assert answer.out is not None  # resumed
    ref_now = answer.out.ref_now
    np.testing.assert_allclose(ref_now.q, q_stood, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref_now.qd, 0.0, rtol=0, atol=1e-12)
    # the plan the clock would have given is centimetres on (m: the base's x-y)
    assert np.abs(plan.at((k - 1) * T).q[:2] - stood.q[:2]).max() > 0.005
    assert core.counters()["plan_resyncs"] == 1


def test_after_a_restart_only_an_estimate_of_the_new_run_is_admitted():
    """The stamp screen of controller_node (`admits`): after the sim clock went back, an
    estimate may lead the clock by RESET_MAX_LEAD_S only (a straggler of the old run, 0.1 s
    ahead, is refused); once one is taken, STAMP_MAX_FUTURE_S again. A stale one on arrival
    is counted and not read."""
    from tripod_common.errors import MessageError
    from tripod_common.stamps import RESET_MAX_LEAD_S
    from tripod_controller.supervised import STAMP_MAX_FUTURE_S
    assert RESET_MAX_LEAD_S < 0.1 < STAMP_MAX_FUTURE_S  # (what the stamps below probe)
    core, _ = _build()
    core.on_clock(0.0)
    assert core.admits(0.1)  # a running stream: 0.1 s ahead of the clock is within the limit
    core.restart()
    core.on_clock(0.0)
    with pytest.raises(MessageError, match="ahead"):
        core.admits(0.1)
    assert core.admits(0.0)
    core.on_estimate(*_estimate(core, 0))
    assert core.admits(0.1)  # the new run's first estimate taken: the usual lead
    ignored = core.supervisor.counters.as_counters()
    core.on_clock(1.0)
    assert not core.admits(0.5)  # stale on arrival (0.5 s > the 0.01 s timeout): not read
    assert core.supervisor.counters.as_counters() != ignored


def test_a_torque_the_contract_refuses_is_replaced_by_the_hold_and_said():
    """`command`: nothing NaN is published (DESIGN.md section 8): a law's answer whose
    encoding the contract refuses becomes the hold's, once, with its notice."""
    from tripod_msgs_py import conversions as conv
    from tripod_msgs_py.names import ACTUATED_JOINTS
    core, _ = _build()
    out = conv.JointStateOut(ACTUATED_JOINTS)
    answer = core.on_estimate(*_estimate(core, 0))
    good, same = core.command(0.0, answer, lambda tau: out.cdr(conv.s_to_stamp(0.0), effort=tau))
    assert same is answer
    np.testing.assert_array_equal(conv.effort_command_from_cdr(good)[1], answer.tau)
    answer.tau = answer.tau.copy()
    answer.tau[4] = np.nan
    cmd, held = core.command(0.0, answer, lambda tau: out.cdr(conv.s_to_stamp(0.0), effort=tau))
    assert held.out is None and np.isfinite(held.tau).all()
    assert [n for n, _ in core.take_notices()] == [Notice.OUTPUT_REJECTED]
    assert core.reference(0.0, held) is not None  # the stance hold's plan is said instead


def test_the_diagnostics_level_follows_the_hold_and_a_second_source():
    from tripod_msgs_py.conversions import DIAG_ERROR, DIAG_OK, DIAG_WARN
    core, _ = _build()
    values, level, message, stamp = core.status("dhsmc", {"rejected_messages": 3})
    assert (level, message, stamp) == (DIAG_OK, "", 0.0)  # no estimate yet: stamp 0
    assert values["controller"] == "dhsmc" and values["rejected_messages"] == 3
    core.on_estimate(*_estimate(core, 0))
    _stall(core, 1, 20)
    _, level, message, stamp = core.status("dhsmc", {})
    assert level == DIAG_WARN and "stance_hold" in message and stamp == 0.0
    _, level, message, _ = core.status("dhsmc", {}, second_source="/clock: 2 publishers")
    assert (level, message) == (DIAG_ERROR, "/clock: 2 publishers")


def test_every_notice_has_the_severity_and_throttle_the_shell_said_it_with():
    """`SAYINGS` (the shell logs by it): a failed law or an unpublishable torque an error
    and a re-sync a warning, throttled per kind (they can come every period); the hold and
    the resume, which come once per outage, unthrottled."""
    from tripod_common.notices import WARN_THROTTLE_S, Say, Severity
    from tripod_controller.supervised import SAYINGS
    assert set(SAYINGS) == set(Notice)
    assert SAYINGS[Notice.CONTROL_FAILED] == SAYINGS[Notice.OUTPUT_REJECTED] == \
        Say(Severity.ERROR, WARN_THROTTLE_S)
    assert SAYINGS[Notice.RESYNC] == Say(Severity.WARNING, WARN_THROTTLE_S)
    assert SAYINGS[Notice.RESUMED] == Say(Severity.INFO)
    assert SAYINGS[Notice.STALE] == Say(Severity.WARNING)
