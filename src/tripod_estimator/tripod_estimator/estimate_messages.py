"""The estimator's outgoing messages and its answer to a re-sent sample, pure (no rclpy).

estimator_node only publishes what this builds (STYLE.md 6): /estimator/state and, while
somebody subscribes, /estimator/odom as CDR bytes, the translucent robot on /robot/markers
when due (issue 13). Each answer carries the stamp of the /joint_states it answers, echoed
exactly; a repeated stamp (the simulator re-sends while the pipeline starts) is answered with
the last estimate again (`again`), the filter stepping once.
"""
from __future__ import annotations

from tripod_description import RobotModel
from tripod_estimator.odometry import base_odometry
from tripod_estimator.stream import Estimate
from tripod_msgs_py import conversions as conv
from tripod_msgs_py.markers import MarkersConfig, estimate_markers
from tripod_msgs_py.names import COORDINATES


class EstimateMessages:
    """Message builders made once; the last answer kept for `again`."""

    def __init__(self, robot: RobotModel, markers: MarkersConfig):
        self._state = conv.JointStateOut(COORDINATES)
        self._odom = conv.OdomOut()
        self.markers = estimate_markers(robot, markers)  # None: rate 0, no markers
        self.last = None  # (stamp, Estimate) of the last answer

    def answer(self, stamp_ns: int, est: Estimate) -> None:
        """``est`` answers the sample of stamp ``stamp_ns``: remembered for `messages`."""
        self.last = (conv.ns_to_stamp(stamp_ns), est)

    def state(self) -> bytes | None:
        """/estimator/state's CDR of the last answer (None: none yet). Raises MessageError for
        an estimate the contract refuses (nothing NaN goes out: the caller keeps what it
        published last)."""
        if self.last is None:
            return None
        stamp, est = self.last
        return self._state.cdr(stamp, position=est.q, velocity=est.qd)

    def odometry(self) -> bytes | None:
        """/estimator/odom's CDR of the last answer (None: none yet; MessageError as `state`).
        Built after the state is out (issue 24: on the critical path it made a recorded
        period 0.1-0.2 ms later)."""
        if self.last is None:
            return None
        est = self.last[1]
        *fields, pose_cov, twist_cov = base_odometry(est.q, est.qd, est.pose_cov,
                                                     est.twist_cov)
        return self._odom.cdr(est.t_s, *fields, pose_cov=pose_cov, twist_cov=twist_cov)

    def markers_due(self, est: Estimate, *, wanted) -> object | None:
        """The MarkerArray of ``est`` when due on its sim time and ``wanted()`` (somebody
        subscribes), else None (the schedule moves on either way)."""
        if self.markers is not None and self.markers.due(est.t_s) and wanted():
            return self.markers.to_cdr(est.t_s, est.q)
        return None

    def forget(self) -> None:
        """A simulation reset: no answer to repeat."""
        self.last = None
