"""The state a controller sees without the UKF (estimator ``enabled: false``).

Joint positions and velocities come straight from the encoders, base orientation from the IMU,
base angular rates from the gyro (converted to roll/pitch/yaw rates), base position from the
latest base pose sample (held between samples; the stance until one arrives). Nothing measures
the base's linear velocity, so it is reported as zero: the controller then acts on raw
sensors, which is the comparison the paper's UKF is meant to win.
"""
from __future__ import annotations

import numpy as np

from tripod_description import ACTUATED, NQ
from tripod_estimator.rotations import body_rate_matrix_inverse, rpy_from_quat
from tripod_scenario.sensors import BASE_POSE, ENCODERS, IMU


class RawStateAssembler:
    """``update_*`` with the raw measurement vectors of tripod_sim.sensors; ``q``, ``qd``."""

    def __init__(self, q0):
        self.q0 = np.array(q0, dtype=np.float64).reshape(NQ)
        self.q = self.q0.copy()
        self.qd = np.zeros(NQ)

    def update_encoders(self, z) -> None:
        z = np.asarray(z, dtype=np.float64)
        self.q[ACTUATED], self.qd[ACTUATED] = ENCODERS.split(z)

    def update_imu(self, z) -> None:
        z = np.asarray(z, dtype=np.float64)
        rpy = rpy_from_quat(z[IMU.slice("orientation")])
        self.q[3:6] = rpy
        self.qd[3:6] = body_rate_matrix_inverse(rpy) @ z[IMU.slice("angular_velocity")]

    def update_base_pose(self, z) -> None:
        self.q[0:3] = np.asarray(z, dtype=np.float64)[BASE_POSE.slice("position")]
