"""The estimator's outgoing messages and its answer to a re-sent sample, pure (no rclpy).

estimator_node only publishes what this builds (STYLE.md 6): /estimator/state as CDR bytes,
/estimator/odom while somebody subscribes, the translucent robot on /robot/markers when due
(issue 13). Each answer carries the stamp of the /joint_states it answers, echoed exactly; a
repeated stamp (the simulator re-sends while the pipeline starts) is answered with the last
estimate again (`again`), the filter stepping once.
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
        self.markers = estimate_markers(robot, markers)  # None: rate 0, no markers
        self.last = None  # (stamp, Estimate) of the last answer

    def answer(self, stamp_ns: int, est: Estimate) -> None:
        """``est`` answers the sample of stamp ``stamp_ns``: remembered for `messages`."""
        self.last = (conv.ns_to_stamp(stamp_ns), est)

    def messages(self, *, odom: bool) -> tuple[bytes, object | None] | None:
        """(state CDR, Odometry or None unless ``odom``) of the last answer (None: none yet).
        Raises MessageError for an estimate the contract refuses (nothing NaN goes out: the
        caller keeps what it published last)."""
        if self.last is None:
            return None
        stamp, est = self.last
        state = self._state.cdr(stamp, position=est.q, velocity=est.qd)
        return state, (base_odometry(est.t_s, est.q, est.qd, est.pose_cov, est.twist_cov)
                       if odom else None)

    def markers_due(self, est: Estimate, *, wanted) -> object | None:
        """The MarkerArray of ``est`` when due on its sim time and ``wanted()`` (somebody
        subscribes), else None (the schedule moves on either way)."""
        if self.markers is not None and self.markers.due(est.t_s) and wanted():
            return self.markers.to_msg(est.t_s, est.q)
        return None

    def forget(self) -> None:
        """A simulation reset: no answer to repeat."""
        self.last = None
