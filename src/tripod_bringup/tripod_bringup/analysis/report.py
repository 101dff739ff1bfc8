"""``tripod-analyze FILE.mcap [FILE.mcap ...] --out DIR``: metrics.json, report.md, PNG plots.

Pure (no rclpy). Any unreadable input (missing, truncated, foreign, not a tripod run) ends the
program with one line ``tripod-analyze: error: ...`` on stderr and exit status 1.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Sequence

import tripod_bringup.analysis.run_data as an
from tripod_bringup.recording.mcap_file import RecordingError
from tripod_runtime.version import add_version_argument

TABLE_COLUMNS = (
    ("recording", "recording", "{}"), ("controller", "controller", "{}"),
    ("estimator", "estimator", "{}"), ("base_xy_rmse_mm", "base RMSE (mm)", "{:.2f}"),
    ("base_xy_max_err_mm", "base max (mm)", "{:.2f}"),
    ("shock_peak_err_mm", "shock peak (mm)", "{:.2f}"),
    ("load_mean_err_mm", "load mean (mm)", "{:.2f}"), ("arm_rmse_deg", "arm RMSE (°)", "{:.2f}"),
    ("settling_time_s", "settling (s)", "{:.2f}"), ("torque_tv_per_s", "τ TV (N m/s)", "{:.0f}"),
    ("torque_hf_power_nm2", "τ HF power ((N m)²)", "{:.3g}"),
    ("torque_rms_nm", "τ RMS (N m)", "{:.2f}"), ("com_margin_min_mm", "CoM margin (mm)", "{:.1f}"),
    ("foot_slip_max_mm", "slip max (mm)", "{:.2f}"), ("kept_footing", "kept footing", "yes"),
    ("est_q_rmse", "est q RMSE", "{:.2e}"),
    ("raw_q_rmse", "raw q RMSE", "{:.2e}"), ("est_qd_rmse", "est q̇ RMSE", "{:.2e}"),
    ("raw_qd_rmse", "raw q̇ RMSE", "{:.2e}"), ("est_raw_q_ratio", "est/raw q", "{:.2f}"),
    ("est_raw_qd_ratio", "est/raw q̇", "{:.2f}"),
    ("est_base_xy_rmse_mm", "est base RMSE (mm)", "{:.2f}"),
    ("latency_p50_ms", "latency p50 (ms)", "{:.2f}"),
    ("latency_p99_ms", "latency p99 (ms)", "{:.2f}"), ("real_time_factor", "RTF", "{:.2f}"),
    ("duration_s", "duration (s)", "{:.2f}"), ("recorder_lost", "lost msgs", "{}"),
)


def format_cell(value, fmt: str) -> str:
    """One table cell: – for a missing or non-finite value, yes/no for a bool, else ``fmt``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return fmt.format(value)


def comparison_table(metrics: Sequence[dict]) -> str:
    """Markdown table, one row per recording."""
    lines = ["| " + " | ".join(h for _, h, _ in TABLE_COLUMNS) + " |",
             "|" + "---|" * len(TABLE_COLUMNS)]
    for m in metrics:
        cells = (format_cell(m.get(k), f) for k, _, f in TABLE_COLUMNS)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def definitions_table() -> str:
    lines = ["| metric | definition |", "|---|---|"]
    lines += [f"| `{k}` | {v} |" for k, v in {**an.METRIC_DEFINITIONS,
                                              **an.RECORDING_DEFINITIONS}.items()]
    return "\n".join(lines)


def loss_note(m: dict) -> str:
    """What a recording's metrics rest on when it has holes: "" for a whole recording."""
    if m.get("recorder_lost") is None:
        return (f"{m['recording']}: the recorder's account is missing (the file was not closed "
                "by tripod's recorder): nothing says it is whole")
    if m["recorder_lost"]:
        return (f"{m['recording']}: the recorder lost {m['recorder_lost']} messages "
                f"({m['recorder_lost_topics']}): its metrics are computed over a recording "
                "with holes")
    return ""


class LossyRecording(RecordingError):
    """A recording whose recorder lost messages, or did not say whether it did."""


def refuse_holes(path: str | Path, run: str) -> None:
    """Raise `LossyRecording`, naming ``run``, the file and the topics, unless the recorder
    of ``path`` says it lost nothing (its ``tripod_recorder`` record)."""
    from tripod_bringup.recording.mcap_file import read_recorder_account
    account = read_recorder_account(path)
    if not account.whole:
        raise LossyRecording(f"run {run}: {path}: {account.summary()}; refusing to analyse a "
                             "recording with holes")


def report_markdown(metrics: Sequence[dict], plots: Sequence[Path]) -> str:
    notes = [f"- {m['recording']}: scenario timing from {m['scenario_source']}"
             for m in metrics if m["scenario_source"] != "run_info"]
    notes += [f"- {loss_note(m)}" for m in metrics if loss_note(m)]
    parts = ["# Comparison of the recorded runs", "", comparison_table(metrics), ""]
    if notes:
        parts += ["Notes:", *notes, ""]
    parts += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    parts += ["", "## Metric definitions", "", definitions_table(), ""]
    return "\n".join(parts)


def analyze_one(path: str, name: str, out: Path, plots: bool = True,
                cfg: an.AnalysisConfig = an.AnalysisConfig()):
    """One recording: (its run, its metrics, its robot pictures); a worker's share."""
    from tripod_bringup.analysis.robot_figures import robot_figures
    from tripod_description import RobotModel
    robot = RobotModel.load()
    run = an.load_file(path, name)
    metrics = an.json_safe(an.compute_metrics(run, robot, cfg))
    return run, metrics, robot_figures([run], robot, out) if plots else []


def analysis_pool(jobs: int):
    """Worker processes for `analyze_one` (spawned: the caller may hold rclpy and DDS
    threads, which a fork would copy in an unknown state)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))


def run_names(files: Sequence[str | Path]) -> list[str]:
    """Each recording's name in the report: its stem, or its path where two stems agree."""
    names = [Path(f).stem for f in files]
    return names if len(set(names)) == len(names) else [str(Path(f)) for f in files]


def write_report(done: Sequence[tuple], out: Path, *, plots: bool = True) -> list[dict]:
    """metrics.json, report.md and the cross-run figures from `analyze_one` results (in the
    order of the table); returns the metrics."""
    from tripod_bringup.analysis.plots import comparison_plots
    from tripod_description import RobotModel
    runs, metrics = [d[0] for d in done], [d[1] for d in done]
    pngs = comparison_plots(runs, RobotModel.load(), out) + [p for d in done for p in d[2]] \
        if plots else []
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(metrics, pngs))
    return metrics


def analyze(files: Sequence[str | Path], out: str | Path, *, plots: bool = True,
            cfg: an.AnalysisConfig = an.AnalysisConfig(), jobs: int | None = None) -> list[dict]:
    """Analyze ``files`` into ``out``/metrics.json, report.md and the plots; returns the
    metrics (nan as None). Raises RecordingError for any unreadable input.

    Each recording's loading, metrics and robot pictures (most of the time: 3D renderings)
    run in ``jobs`` worker processes (default: one per core, at most one per file); the
    figures that compare the runs are drawn from their results."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(files)))
    work = [(str(f), n, out, plots, cfg) for f, n in zip(files, run_names(files))]
    if jobs == 1:
        done = [analyze_one(*w) for w in work]
    else:
        with analysis_pool(jobs) as pool:
            done = list(pool.map(analyze_one, *zip(*work)))
    return write_report(done, out, plots=plots)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="tripod-analyze", description=__doc__.split("\n")[0])
    add_version_argument(p)
    p.add_argument("files", nargs="+", metavar="FILE.mcap")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--settle-band-mm", type=float, default=an.AnalysisConfig.settle_band_mm)
    p.add_argument("--hf-cutoff-hz", type=float, default=an.AnalysisConfig.hf_cutoff_hz,
                   help="cutoff of the chattering power torque_hf_power_nm2 (default "
                   "%(default)g Hz)")
    a = p.parse_args(argv)
    try:
        cfg = an.AnalysisConfig(settle_band_mm=a.settle_band_mm, hf_cutoff_hz=a.hf_cutoff_hz)
        metrics = analyze(a.files, a.out, plots=not a.no_plots, cfg=cfg)
    except (RecordingError, ValueError, OSError) as exc:
        print(f"tripod-analyze: error: {exc}", file=sys.stderr)
        return 1
    print(comparison_table(metrics))
    for m in metrics:
        if loss_note(m):
            print(f"tripod-analyze: warning: {loss_note(m)}", file=sys.stderr)
    print(f"\nwrote {Path(a.out) / 'metrics.json'} and {Path(a.out) / 'report.md'}")
    return 0


def cli_main() -> None:
    raise SystemExit(main())
