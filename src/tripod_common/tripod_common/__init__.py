"""tripod_common: the pure helpers every layer uses (DESIGN.md section 1, the bottom layer).

Modules (no rclpy, no messages; import them directly):

- `params`: config dataclasses from parameter files and ROS parameters, validated.
- `stamps`: time arithmetic (`NS_PER_S`, `ns_to_s`), stamp order, `ClockGuard`.
- `schedule`: `RateSchedule`, when a fixed-rate stream is due in simulation time.
- `shapes`: `as_shape`, the one array shape check.
- `quaternions`: the Hamilton product and the exponential map.
- `errors`: `MessageError`, the one exception for a rejected input.
- `notices`: how loud a core's notices are (`Say`), throttled per kind (`NoticeThrottle`).
"""
