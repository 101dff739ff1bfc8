"""Offline analysis of recorded runs (tripod-analyze).

- `run_data`: a recording read into arrays (`load_file`) and its metrics.
- `report`: the comparison report of several runs, its tables and figures (tripod-analyze).
- `plots`, `robot_figures`: the figures of a run and of the robot.
"""
