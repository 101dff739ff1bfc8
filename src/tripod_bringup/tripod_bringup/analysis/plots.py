"""PNG figures of the comparison (paper Fig. 3a, 3b and the tracking/torque/estimation plots),
then the pictures of the robot (tripod_bringup.analysis.robot_figures).

Pure: takes decoded `RunData`; matplotlib with the Agg backend (no display needed).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tripod_bringup.analysis.run_data as an
from tripod_description import RobotModel  # noqa: E402
from tripod_msgs_py import topics  # noqa: E402
from tripod_msgs_py.names import COORDINATES, coordinate_index  # noqa: E402
from tripod_scenario.scenario import ScenarioConfig  # noqa: E402

DPI = 110
EST_COORDINATE = "leg1_knee"  # the coordinate shown in the estimation plot


def _label(run: an.RunData) -> str:
    info = run.run_info
    return f"{run.name} ({info.get('controller', '?')}/{info.get('estimator', '?')})"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def base_path(runs: Sequence[an.RunData], out: Path) -> Path:
    """Base x-y path of each run against the commanded square (paper Fig. 3a), mm."""
    fig, ax = plt.subplots(figsize=(6, 6))
    for k, run in enumerate(runs):
        tr = an.tracking(run)
        if k == 0:
            corners = ScenarioConfig(square_side_m=run.scenario["square_side_m"]) \
                .square_corners_xy(tr["q_d"][0, 0:2]) * 1e3
            sq = np.vstack([corners, corners[:1]])
            ax.plot(sq[:, 0], sq[:, 1], "k:", lw=1, label="square (corners)")
            ax.plot(tr["q_d"][:, 0] * 1e3, tr["q_d"][:, 1] * 1e3, "k--", lw=1, label="reference")
        ax.plot(tr["q"][:, 0] * 1e3, tr["q"][:, 1] * 1e3, lw=1.2, label=_label(run))
    ax.set(xlabel="x (mm)", ylabel="y (mm)", title="Base path in the x-y plane", aspect="equal")
    ax.legend(fontsize=7)
    return _save(fig, out / "base_xy.png")


def com_support(runs: Sequence[an.RunData], robot: RobotModel, out: Path) -> Path:
    """CoM ground projection inside the support triangle, one panel per run (paper Fig. 3b)."""
    fig, axes = plt.subplots(1, len(runs), figsize=(4.5 * len(runs), 4.5), squeeze=False)
    for ax, run in zip(axes[0], runs):
        q = an.tracking(run)["q"]
        com = an.com_path(robot, q) * 1e3
        cp = an.contact_points(robot, q[[0, -1]]) * 1e3
        for pts, style, lab in ((cp[0], "g-", "support (start)"), (cp[1], "g--", "support (end)")):
            tri = np.vstack([pts[:, 0:2], pts[0, 0:2]])
            ax.plot(tri[:, 0], tri[:, 1], style, lw=1, label=lab)
        ax.plot(com[:, 0], com[:, 1], "b-", lw=1, label="CoM projection")
        ax.plot(com[0, 0], com[0, 1], "bo", ms=3, label="CoM at start")
        ax.set(title=_label(run), xlabel="x (mm)", ylabel="y (mm)", aspect="equal")
        ax.legend(fontsize=7)
    return _save(fig, out / "com_support.png")


def _windows(ax, run: an.RunData) -> None:
    sc = run.scenario
    ax.axvspan(sc["shock_start_s"], sc["shock_end_s"], color="r", alpha=0.1, lw=0)
    ax.axvline(sc["load_start_s"], color="r", ls=":", lw=1)


def tracking_errors(runs: Sequence[an.RunData], out: Path) -> Path:
    """Base x-y error (mm) and arm error (RMS over 3 joints, deg) against time."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for run in runs:
        tr = an.tracking(run)
        a1.plot(tr["t"], tr["e_xy"] * 1e3, lw=1, label=_label(run))
        a2.plot(tr["t"], np.degrees(np.sqrt(np.mean(tr["e_arm"] ** 2, axis=1))), lw=1)
    _windows(a1, runs[0])
    _windows(a2, runs[0])
    a1.set(ylabel="base x-y error (mm)", title="Tracking errors (shaded: shock, dotted: load)")
    a2.set(ylabel="arm error RMS (deg)", xlabel="sim time (s)")
    a1.legend(fontsize=7)
    return _save(fig, out / "tracking_errors.png")


def torques(runs: Sequence[an.RunData], out: Path) -> Path:
    """Commanded torques of the 12 joints against time, one panel per run."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.6 * len(runs)), squeeze=False,
                             sharex=True)
    for ax, run in zip(axes[:, 0], runs):
        cmd = run.stream(topics.CONTROLLER_EFFORT_COMMANDS)
        ax.plot(cmd.t_s, cmd.values["tau"], lw=0.7)
        ax.set(title=_label(run), ylabel="τ (N m)")
    axes[-1, 0].set(xlabel="sim time (s)")
    return _save(fig, out / "torques.png")


def estimation(runs: Sequence[an.RunData], out: Path) -> Path | None:
    """Estimate vs truth vs raw encoder for one joint (position, velocity); None if no run
    has an estimate."""
    runs = [r for r in runs if r.stream(topics.ESTIMATOR_STATE) is not None]
    if not runs:
        return None
    j = coordinate_index(EST_COORDINATE)
    fig, axes = plt.subplots(len(runs), 2, figsize=(10, 2.8 * len(runs)), squeeze=False)
    for row, run in zip(axes, runs):
        truth, est = run.stream(topics.GROUND_TRUTH_STATE), run.stream(topics.ESTIMATOR_STATE)
        raw = run.stream(topics.JOINT_STATES)
        for ax, key, unit in ((row[0], "q", "rad"), (row[1], "qd", "rad/s")):
            if raw is not None:
                ax.plot(raw.t_s, raw.values[key][:, j - 6], ".", ms=1, color="0.6", label="raw")
            ax.plot(truth.t_s, truth.values[key][:, j], "k-", lw=1, label="truth")
            ax.plot(est.t_s, est.values[key][:, j], "b-", lw=0.8, label="estimate")
            ax.set(title=f"{_label(run)}: {COORDINATES[j]} {key}", ylabel=unit)
        row[0].legend(fontsize=7)
    return _save(fig, out / "estimation.png")


def comparison_plots(runs: Sequence[an.RunData], robot: RobotModel, out: Path) -> list[Path]:
    """The figures that put the runs side by side."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [base_path(runs, out), com_support(runs, robot, out), tracking_errors(runs, out),
             torques(runs, out), estimation(runs, out)]
    return [p for p in paths if p is not None]

