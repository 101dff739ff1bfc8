"""Issue 7, case 7, node level (the core-level cases are in tests/tripod_estimator/test_ukf.py:
a damaged P).

estimator_node with a process noise far too small (P collapses towards singular) is fed
thousands of /joint_states whose every fifth sample carries a 1 rad / 50 rad/s outlier, with
zero applied effort (so its model sees the robot sag while the encoders say it stands). It
must answer every sample, never raise and never publish NaN/Inf, gate every outlier and count
it on /diagnostics, and never re-initialize for an outlier (issue 24).
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tests.faults_support import Pipeline, Probe
from tests.harness import spin_until
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

STEPS = 1500
TINY = "1.0e-12"


def test_collapsing_covariance_and_outliers_never_raise_or_emit_nan(ros_context):
    args = {"estimator_node": ["--ros-args", "-p", "use_imu:=false"]
            + [a for name in ("q_base_position_m", "q_base_orientation_rad", "q_arm_rad",
                              "q_foot_position_m", "q_base_velocity_m_s", "q_base_rate_rad_s",
                              "q_arm_velocity_rad_s", "q_base_acceleration_m_s2",
                              "q_base_angular_acceleration_rad_s2", "q_arm_acceleration_rad_s2")
               for a in ("-p", f"{name}:={TINY}")]}
    pipe = Pipeline(ros_context, args)
    try:
        probe = pipe.add(Probe(context=ros_context))
        feeder = pipe.add(Node("feeder", context=ros_context))
        pub = feeder.create_publisher(JointState, topics.JOINT_STATES, qos.SENSOR_QOS)
        q_joints = RobotModel.load().stance_q()[ACTUATED]
        rng = np.random.default_rng(11)
        ex = pipe.executor
        for k in range(1, STEPS + 1):
            q = q_joints + 1e-3 * rng.standard_normal(12)
            qd = 0.1 * rng.standard_normal(12)
            if k % 5 == 0:
                q = q + 1.0
                qd = qd + 50.0
            pub.publish(conv.encoders_to_msg(k * 0.002, q, qd, np.zeros(12)))
            n = k
            assert spin_until(ex, lambda: probe.counts[topics.ESTIMATOR_STATE] >= n, 60.0), k
        # a diagnostics message after the last step (every wall second; the deadline: a hang)
        assert spin_until(ex, lambda: probe.diagnostics.get("tripod_estimator", {}).get(
            "predictions", 0) >= STEPS - 1, 60.0)
    finally:
        pipe.close()
    assert probe.non_finite == []
    assert probe.counts[topics.ESTIMATOR_STATE] == STEPS
    assert probe.counts[topics.ESTIMATOR_ODOM] == STEPS
    diag = probe.diagnostics["tripod_estimator"]
    assert diag["predictions"] >= STEPS - 1
    # every outlier gated, every other sample taken, and none of the outliers re-initialized
    # the filter (issue 24: a gated sample is not an inconsistency; before, each window
    # holding outliers re-initialized it); its window stays about its 24 dof
    assert diag["gated_encoders"] == STEPS // 5
    assert diag["updates_encoders"] == STEPS - STEPS // 5
    assert diag["reinitializations"] == 0 and diag["nis_mean"] < 48
    # re-initializations are counted by cause, the causes adding up to the total
    causes = ("inconsistent", "gap", "implausible", "requested")
    assert sum(diag[f"reinitializations_{c}"] for c in causes) == diag["reinitializations"]
