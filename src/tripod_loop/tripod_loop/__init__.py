"""tripod_loop: the control loop without ROS (DESIGN.md section 1, the loop layer).

- `closed_loop`: `ClosedLoop`, plant -> sensors -> estimator -> controller, one control period
  per step, the same numbers as the in-process ROS run.
- `metrics`: the tracking, chattering and support metrics of a run.
"""
