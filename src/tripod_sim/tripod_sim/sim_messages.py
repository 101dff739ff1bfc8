"""The simulator's outgoing messages, as CDR bytes rclpy publishes as they are (issue 24).

Pure (the contract's conversions, no rclpy): sim_node only publishes what this builds. The
order of `measurements` is the order they go out in: the sensor registry's (SENSORS: IMU and
pose before /joint_states, which the estimator steps on), /clock after them (at the tick the
estimator's work comes first, the other nodes' clock callbacks after).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tripod_msgs_py import conversions as conv
from tripod_msgs_py.markers import RobotMarkers
from tripod_msgs_py.names import COORDINATES
from tripod_scenario import SENSORS, SensorSpec
from tripod_sim.sensors import Measurements


class SimMessages:
    """Message builders made once for the sensor specification (its covariances)."""

    def __init__(self, sensors: SensorSpec, markers: RobotMarkers | None = None):
        """``markers``: the robot's markers (`truth_markers`; None: none published)."""
        self.markers, self._last_markers = markers, None  # (t, MarkerArray) last sent
        self._truth = conv.JointStateOut(COORDINATES)
        self._dist = conv.JointStateOut(COORDINATES)
        # the writer of each sensor's samples (the contract's conversion), the covariances
        # its message carries from the specification's noise, in the registry's order
        self._encode = [(s.name, conv.SAMPLE_TO_CDR[s.name](*(s.std(sensors, f.name)
                                                               for f in s.fields)))
                        for s in SENSORS]

    def measurements(self, m: Measurements, applied_torque: np.ndarray):
        """(stamp, [(key, CDR)]) of the sensors due in ``m``, then the clock; keys: each
        sensor's name in the registry (its topic: topics.SENSOR_TOPICS), then "clock". The
        encoders' effort is the torque applied during the period that ended at the sample,
        [12]."""
        stamp = conv.s_to_stamp(m.t_s)
        out = []
        for name, encode in self._encode:  # (the registry's order; layouts: its fields)
            z = getattr(m, name)
            if z is not None:
                out.append((name, encode(stamp, z, applied_torque)))
        out.append(("clock", conv.clock_to_cdr(stamp)))
        return stamp, out

    def analysis(self, t_s: float, stamp, plant, disturbance: Callable[[], np.ndarray], *,
                 wanted: Callable[[str], bool]) -> list[tuple[str, object]]:
        """[(key, message)] of the analysis topics at t_s for whoever subscribes now
        (``wanted(key)``, asked per key: "truth", "dist", "markers"; a re-send serves one that
        joined since): the plant's truth, the disturbance ``disturbance()`` of the coming
        period, the robot's markers when due on the sim time (counted only when sent; the
        same message again on a re-send of t_s)."""
        out = []
        if wanted("truth"):
            out.append(("truth", self.truth(stamp, plant.q, plant.qd)))
        if wanted("dist"):
            out.append(("dist", self.disturbance(stamp, disturbance())))
        if self.markers is not None and wanted("markers"):
            if self.markers.due(t_s):
                self._last_markers = (t_s, self.markers.to_cdr(t_s, plant.q))
            if self._last_markers is not None and self._last_markers[0] == t_s:
                out.append(("markers", self._last_markers[1]))
        return out

    def truth(self, stamp, q: np.ndarray, qd: np.ndarray) -> bytes:
        """/ground_truth/state: the plant's q [18] and q̇ [18]."""
        return self._truth.cdr(stamp, position=q, velocity=qd)

    def disturbance(self, stamp, d: np.ndarray) -> bytes:
        """/disturbance: the generalized force [18] applied during the coming period."""
        return self._dist.cdr(stamp, effort=d)
