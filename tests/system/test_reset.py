"""sim_node ~/reset with ISMC (issue 17; README failure table: the reset "restarts at the
stance, t = 0", the estimator "re-initializes the filter once", the controller "resets the law
(ISMC integral) and its watchdog").

The strongest form of the claim, checked here: the run after the reset is the run from the
start again, bit for bit, in lock-step in one process (same seed, the noise generator rebuilt
from it). Whatever of the old run survived the reset would show: an ISMC integral carried over
changes every torque from the first period on; a watchdog that kept the old run's last
estimate would take the new estimates (stamped from 0) for old ones and refuse them, so that
the simulator would time out; a plant not back at the stance, or a filter not started over,
would change the trajectory.
"""
from __future__ import annotations

import numpy as np
import rclpy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from tests.harness import spin_until
from tests.system.test_node_features import call, close, pipeline
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

RUN_S = 0.3  # 150 periods: the ISMC integral has grown, the shock (1 s) is far


class Runs:
    """The true state by stamp, one dict per run (a stamp going back starts the next)."""

    def __init__(self, node):
        self.runs: list[dict[float, np.ndarray]] = [{}]
        self._last = -1.0
        node.create_subscription(JointState, topics.GROUND_TRUTH_STATE, self._on_truth,
                                 qos.STATE_QOS)

    def _on_truth(self, msg) -> None:
        a = conv.coordinates_from_msg(msg)
        if a.t_s < self._last:
            self.runs.append({})
        self._last = a.t_s
        self.runs[-1].setdefault(a.t_s, np.concatenate([a.position, a.velocity]))


def test_the_run_after_a_reset_is_the_first_run_again_bit_for_bit(ros_context):
    nodes, ex = pipeline(ros_context, "--controller", "ismc")
    sim, ctrl = nodes["sim_node"], nodes["controller_node"]
    user = rclpy.create_node("user", context=ros_context)
    ex.add_node(user)
    runs = Runs(user)
    reset = user.create_client(Trigger, "/sim_node/reset")
    try:
        assert spin_until(ex, lambda: sim.sim.t_s >= RUN_S, 60.0)
        integral = ctrl.ctrl.law._integral.copy()
        assert np.abs(integral).max() > 0  # something to clear
        assert call(ex, reset, Trigger.Request()).success
        assert spin_until(ex, lambda: len(runs.runs) == 2 and sim.sim.t_s >= RUN_S, 60.0)
        for _ in range(20):  # the last true states in flight
            ex.spin_once(timeout_sec=0.01)
    finally:
        close(ex, [*nodes.values(), user])
    assert ctrl.clock_guard.resets == 1 and nodes["estimator_node"].stream.restarts == 1
    assert sim.sim.counters.lock_step_timeouts == 0  # every new estimate was answered
    first, second = runs.runs[0], runs.runs[1]
    # the second run started at the stance, t = 0 (the first may have begun before the
    # probe matched)
    assert min(second) == 0.0
    np.testing.assert_array_equal(second[0.0][:18], sim.sim.robot.stance_q())
    common = sorted(t for t in set(first) & set(second) if t <= RUN_S)
    assert len(common) >= 0.9 * RUN_S / 0.002, len(common)
    for t in common:
        assert np.array_equal(first[t], second[t]), f"the runs part at t = {t}"
