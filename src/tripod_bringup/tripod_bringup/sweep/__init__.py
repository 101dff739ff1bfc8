"""Robustness sweeps and gain tuning on the ROS-free loop (tripod-sweep, tripod-tune).

- `grid`: the axes, the grid of cells and one cell's run (`run_cell`, on `ClosedLoop`).
- `run`: tripod-sweep, the cells on a dask cluster, resumable; `report`: its tables, figures.
- `tune`, `tune_plan`, `tune_space`, `tune_report`: tripod-tune, every law tuned with the
  same budget (Optuna), its plan, its search spaces and its report.
"""
