"""tripod_msgs_py: the interface contract of DESIGN.md section 6 in one place.

Modules (import them directly; none needs ``rclpy.init``):

- `topics`: every topic name and its message type (`topics.TOPIC_TYPES`).
- `names`: canonical coordinate and actuated joint names (from tripod_description).
- `conversions`: numpy <-> JointState, Imu, PoseWithCovarianceStamped, Odometry, Clock,
  DiagnosticArray; validation raising `tripod_common.errors.MessageError`.
- `qos`: QoS profiles per topic and their rosbag2 ``offered_qos_profiles`` YAML (imports
  ``rclpy.qos``; no node code).
- `mcap_schema`: ``ros2msg`` schema names and complete definitions for MCAP.
"""
