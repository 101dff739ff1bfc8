"""Live parameters (issue 30): a node takes a valid change of a tunable at its next period
and refuses anything else with the reason, over rclpy's own SetParameters service.

- the pure `LiveParameters`: what it accepts builds the node's config as at start, what
  it refuses says why (the dataclass's ValueError text, or that the name is fixed at run time);
- controller_node, fed by the test: a DHSMC gain set through the service changes the torque
  the law commands for the very same estimate (DHSMC keeps no state between calls), from the
  next estimate on, and setting it back gives the old torque back bit for bit; a negative
  gain and a change of the law are refused with the reason, and change nothing;
- the three nodes in a lock-step run: the estimator's Q follows a changed q_* from its next
  sample, the simulator refuses real_time_factor in lock-step, saying why.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from tests.faults_support import Pipeline, node_args
from tests.harness import spin_until
from tests.tripod_controller.test_controller_node import Feeder, _clock, _estimate, _state
from tripod_common.params import LiveParameters, build_sections
from tripod_controller.config import node_parameters
from tripod_controller.laws import DhsmcConfig, DhsmcLaw, IdConfig, IsmcConfig, IsmcLaw
from tripod_controller.reference import Reference
from tripod_sim.simulation import SimConfig

T0_S = 1.0
WAIT_S = 30.0  # only against a hang


# --- pure ----------------------------------------------------------------------------------
@pytest.mark.core
def test_live_parameters_build_what_they_accept_and_say_why_they_refuse():
    live = LiveParameters("sim_node", {"seed": 3},
                          lambda v: build_sections("sim_node", {"": SimConfig}, v)[""],
                          ("real_time_factor",), live_what="real_time_factor")
    assert live.take() is None
    assert live.propose({"real_time_factor": 2.5}) == ""
    cfg = live.take()
    assert (cfg.real_time_factor, cfg.seed) == (2.5, 3)  # the other values as they stood
    assert live.take() is None  # taken once
    # the dataclass's own rule, naming node and parameter
    reason = live.propose({"real_time_factor": -1.0})
    assert reason.startswith("sim_node: real_time_factor must be a finite number >= 0")
    assert live.values["real_time_factor"] == 2.5 and live.take() is None
    reason = live.propose({"seed": 4})
    assert reason == "sim_node: seed cannot change at run time (real_time_factor); restart " \
        "the node with the new value"
    assert live.propose({"use_sim_time": True}) == ""  # rclpy's: always taken, builds nothing
    assert live.take() is None
    assert live.as_counters() == {"parameter_changes": 2, "parameter_changes_refused": 2}


@pytest.mark.core
def test_a_law_takes_new_gains_of_its_own_kind_only():
    law = DhsmcLaw()
    law.retune(DhsmcConfig(k1=1.0))
    assert np.all(law.cfg.k1 == 1.0)
    with pytest.raises(ValueError, match="dhsmc: gains must be a DhsmcConfig, got IdConfig"):
        law.retune(IdConfig())


@pytest.mark.core
def test_ismc_keeps_its_integral_across_new_gains():
    """A retuned ISMC goes on from the error it integrated (no bump from a reset), and its
    next output is the law's own with the new gains: s = ė + Λe + K_i ∫e."""
    ref = Reference(q=np.zeros(18), qd=np.zeros(18), qdd=np.zeros(18))
    e = np.full(18, 0.01)
    law = IsmcLaw()
    for k in range(3):  # ∫e = 2 periods of e (explicit Euler: the last e not yet in)
        law.compute(0.002 * k, e, np.zeros(18), ref)
    law.retune(IsmcConfig(ki=50.0))
    out = law.compute(0.006, e, np.zeros(18), ref)
    np.testing.assert_allclose(out.s, 25.0 * e + 50.0 * 3 * 0.002 * e, rtol=1e-12)


# --- controller_node -----------------------------------------------------------------------
def set_remote(ex, client_node, target: str, **values):
    """SetParameters on node ``target`` over its service; the results, one per value."""
    client = client_node.create_client(SetParameters, f"{target}/set_parameters")
    try:
        assert spin_until(ex, client.service_is_ready, WAIT_S), f"{target}: no service"
        request = SetParameters.Request(parameters=[
            Parameter(name, value=v).to_parameter_msg() for name, v in values.items()])
        future = client.call_async(request)
        assert spin_until(ex, future.done, WAIT_S), f"{target}: no answer"
        return future.result().results
    finally:
        client_node.destroy_client(client)


@pytest.fixture
def controller(ros_context):
    pipe = Pipeline(ros_context, node_args("--duration", "30", nodes=("controller_node",)))
    try:
        feeder = pipe.add(Feeder(context=ros_context))
        assert spin_until(pipe.executor, feeder.matched, WAIT_S), "feeder did not match"
        yield pipe.executor, pipe.nodes["controller_node"], feeder
    finally:
        pipe.close()


def test_a_dhsmc_gain_set_during_a_run_is_the_law_s_from_the_next_estimate(controller):
    ex, ctrl, feeder = controller
    q, qd = _state()
    _clock(ex, ctrl, feeder, T0_S)
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 1, WAIT_S)
    before = feeder.answered(T0_S)[0]
    k1_old = ctrl.get_parameter("k1").value
    assert len(k1_old) == 18 and ctrl.get_parameter("lambda_").value  # declared, as given
    k1_new = [2.0 * v for v in k1_old]
    [result] = set_remote(ex, feeder, "controller_node", k1=k1_new)
    assert result.successful, result.reason
    assert list(ctrl.get_parameter("k1").value) == k1_new
    assert list(ctrl.ctrl.law.cfg.k1) == list(k1_old)  # not in the middle of a period
    # the same estimate again: the law is stateless, so only the gain can change the torque
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 2, WAIT_S)
    after = feeder.answered(T0_S)[1]
    assert list(ctrl.ctrl.law.cfg.k1) == k1_new
    # the state is off the reference by about 0.01 rad, where tanh(a s) is far from 0: twice
    # K1 moves the torques by newton metres (a gain ignored would leave them bit-equal)
    assert np.abs(after - before).max() > 0.1
    assert ctrl.live.as_counters()["parameter_changes"] == 1
    # the old gain back: the old torque, bit for bit
    [result] = set_remote(ex, feeder, "controller_node", k1=list(k1_old))
    assert result.successful, result.reason
    _estimate(feeder, T0_S, q, qd)
    assert spin_until(ex, lambda: len(feeder.answered(T0_S)) == 3, WAIT_S)
    np.testing.assert_array_equal(feeder.answered(T0_S)[2], before)


def test_a_bad_gain_and_a_new_law_are_refused_with_the_reason(controller):
    ex, ctrl, feeder = controller
    k1 = list(ctrl.get_parameter("k1").value)
    bad = [-1.0] + k1[1:]
    [result] = set_remote(ex, feeder, "controller_node", k1=bad)
    assert not result.successful
    assert result.reason == "controller_node: k1: every value must be > 0, got -1.0 at index 0"
    [result] = set_remote(ex, feeder, "controller_node", controller="id")
    assert not result.successful
    assert result.reason == "controller_node: controller cannot change at run time (live: " \
        "the dhsmc gains a, b, k1, k2, lambda_, q); restart the node with the new value"
    # nothing changed: the parameter, the law, and what a start would have built
    assert list(ctrl.get_parameter("k1").value) == k1
    assert ctrl.get_parameter("controller").value == "dhsmc"
    assert list(ctrl.ctrl.law.cfg.k1) == k1 and ctrl.live.take() is None
    _, _, law = node_parameters("controller_node", ctrl.live.values)
    assert list(law.cfg.k1) == k1
    assert ctrl.live.as_counters() == {"parameter_changes": 0, "parameter_changes_refused": 2}


# --- the three nodes in a lock-step run -----------------------------------------------------
def test_the_estimator_takes_new_noise_and_the_simulator_refuses_a_pace_in_lock_step(
        ros_context):
    pipe = Pipeline(ros_context, node_args("--duration", "30"))
    try:
        ex, est, sim = pipe.executor, pipe.nodes["estimator_node"], pipe.nodes["sim_node"]
        client = pipe.add(Feeder(context=ros_context))
        assert spin_until(ex, lambda: sim.sim.t_s >= 0.05, WAIT_S), "the run did not start"
        q_old = est.ukf.ukf.Q.copy()
        std = 10.0 * est.cfg.q_base_acceleration_m_s2
        [result] = set_remote(ex, client, "estimator_node", q_base_acceleration_m_s2=std)
        assert result.successful, result.reason
        t_set = sim.sim.t_s
        assert spin_until(ex, lambda: sim.sim.t_s >= t_set + 0.01, WAIT_S)
        Q = est.ukf.ukf.Q
        # the base's unmodelled acceleration rows (stance state 24..26) only, std squared
        changed = np.flatnonzero(np.diag(Q) != np.diag(q_old))
        assert list(changed) == [24, 25, 26] and np.allclose(np.diag(Q)[24:27], std ** 2)
        # the core takes the noise only: anything else would be a new filter
        with pytest.raises(ValueError, match="retune_noise changes Q and R only, got new alpha"):
            est.ukf.retune_noise(dataclasses.replace(est.cfg, alpha=0.4))
        [result] = set_remote(ex, client, "estimator_node", r_imu_gyro_rad_s=-1.0)
        assert not result.successful
        assert result.reason == "estimator_node: r_imu_gyro_rad_s: must be >= 0 (0: the " \
            "sensor specification's), got -1.0"
        [result] = set_remote(ex, client, "sim_node", real_time_factor=2.0)
        assert not result.successful
        assert result.reason == "sim_node: real_time_factor cannot change at run time (a " \
            "lock-step run is paced by its commands: nothing is live); restart the node " \
            "with the new value"
        assert sim.runner.cfg.real_time_factor == 1.0
    finally:
        pipe.close()


def test_a_free_run_takes_a_new_pace_at_its_next_tick(ros_context):
    from tripod_runtime.spinning import make_executor
    from tripod_sim.sim_node import SimNode
    sim = SimNode(context=ros_context, cli_args=["--ros-args", "-p", "lock_step:=false",
                                                 "-p", "end_time_s:=0.05"])
    ex = make_executor(ros_context)
    ex.add_node(sim)
    try:
        period = sim.sim.scenario.control_period_s
        assert sim.runner.pacer.period_s == period  # 1x real time
        [result] = sim.set_parameters([Parameter("real_time_factor", value=4.0)])
        assert result.successful, result.reason
        assert sim.runner.pacer.period_s == period  # until the next tick
        assert spin_until(ex, lambda: sim.runner.pacer.period_s != period, WAIT_S)
        assert sim.runner.pacer.period_s == period / 4.0
        assert sim._tick_timer.timer_period_ns == round(period / 4.0 * 1e9)
        [result] = sim.set_parameters([Parameter("seed", value=1)])
        assert not result.successful and "seed cannot change at run time (live: " \
            "real_time_factor of a free run)" in result.reason
    finally:
        ex.remove_node(sim)
        sim.destroy_node()
        ex.shutdown()
