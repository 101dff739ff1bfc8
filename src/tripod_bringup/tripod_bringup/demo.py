"""`tripod-demo` / `make demo`: the paper's comparison, the project's main job (issue 6).

Runs the paper scenario in lock-step with DHSMC + UKF, ISMC + UKF, ID + UKF, DHSMC on the
raw sensors, DHSMC + UKF on the robot's own sensors only (encoders and IMU: the simulator's
motion-capture base pose sensor off, issue 14) and DHSMC + UKF on them on rough terrain with
an unknown 1 kg payload taken at 2 s (issue 28: the front foot's ground 3 cm up, the back
left one's 3 cm down; its parameter files are the others' with that scenario, written to
``results/config_<run>/``), each as separate node processes recorded to
``results/<run>.mcap`` (under SCHED_FIFO where permitted: `planning.unattended_priority`),
then analyzes the recordings into ``results/metrics.json``,
``results/report.md``, the PNG figures and the pictures of the robot (``robot_<run>.png``,
``robot_<run>.gif``), and prints the comparison table, each run's wall time and real-time
factor, and its own wall time (issue 10), also written to ``results/demo_timing.json``.
``results/`` is that of the directory it is run from (or ``--out``); the parameter files are
those installed with the package (or ``--config-dir``). A run whose recorder lost a message
(or did not say, its account missing) ends the demo with exit 1 and a line naming the run,
the file and the topics (`report.refuse_holes`): the comparison is never drawn from a
recording with holes.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import tripod_bringup.launch.main as launch_main
import tripod_bringup.launch.planning as planning
from tripod_bringup.analysis.report import (
    analysis_pool,
    analyze_one,
    comparison_table,
    refuse_holes,
    run_names,
    write_report,
)
from tripod_bringup.recording.mcap_file import RecordingError
from tripod_runtime.version import add_version_argument


class DemoRun(NamedTuple):
    name: str
    controller: str
    ukf: bool             # False: the estimator passes the raw sensors through
    sensors: str          # what the run's estimator reads, for the progress line
    launch_args: tuple = ()  # more tripod-launch arguments
    scenario: tuple = ()     # (key, value) of config/scenario.yaml this run changes


NO_MOCAP = ("--set", "sim_node", "sensors.base_pose.enabled:=false")
RUNS = (
    DemoRun("dhsmc_ukf", "dhsmc", True, "UKF"),
    DemoRun("ismc_ukf", "ismc", True, "UKF"),
    DemoRun("id_ukf", "id", True, "UKF"),
    DemoRun("dhsmc_raw", "dhsmc", False, "raw sensors"),
    DemoRun("dhsmc_ukf_no_mocap", "dhsmc", True, "UKF, encoders and IMU only", NO_MOCAP),
    DemoRun("dhsmc_ukf_rough_payload", "dhsmc", True,
            "UKF, encoders and IMU only, rough terrain, 1 kg payload at 2 s", NO_MOCAP,
            (("terrain_heights_m", [0.03, -0.03, 0.0]), ("payload_mass_kg", 1.0),
             ("payload_attach_s", 2.0))),
)
TIMING_FILE = "demo_timing.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tripod-demo", description=__doc__.splitlines()[0])
    add_version_argument(ap)
    ap.add_argument("--out", default="results",
                    help="output directory (default: results/ of the current directory)")
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds per run (default: the whole scenario)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", nargs="+", choices=[r.name for r in RUNS], default=None,
                    help="a subset of the runs")
    ap.add_argument("--config-dir", default=None,
                    help="directory of the parameter files (default: $TRIPOD_CONFIG_DIR, else "
                    "those installed with the package)")
    opts = ap.parse_args(argv)
    t_start = time.monotonic()
    runs = [r for r in RUNS if opts.runs is None or r.name in opts.runs]
    # every file of every run checked up front: a missing one is one line, not a late failure
    config = Path(opts.config_dir) if opts.config_dir else planning.default_config_dir()
    planning.check_config_dir(config, sorted({r.controller for r in runs}), "tripod-demo")
    duration_s = opts.duration
    if duration_s is None:
        try:
            duration_s = _scenario_duration(config)
        except ValueError as exc:  # a malformed scenario.yaml (ParameterError)
            print(f"tripod-demo: {exc}", file=sys.stderr)
            return 2
    out = Path(opts.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"tripod-demo: cannot create the output directory {out}: {exc.strerror}",
              file=sys.stderr)
        return 1
    files, run_wall, analyses = [], {}, []
    # each recording is analyzed while the next run goes on (a run keeps about one of the two
    # cores busy: the round trip of lock-step, not CPU, paces it); the cross-run figures last
    pool = analysis_pool(1)  # one worker keeps pace with the runs (about 12 s a recording)
    try:
        code = _run_all(runs, opts, config, duration_s, out, files, run_wall, analyses, pool)
        if code:
            return code
        print(f"\n=== analysing {len(files)} recordings -> {out}/", flush=True)
        t0 = time.monotonic()
        try:
            metrics = write_report([a.result() for a in analyses], out)
        except (RecordingError, OSError) as exc:
            print(f"tripod-demo: {exc}", file=sys.stderr)
            return 1
    finally:
        pool.shutdown(cancel_futures=True)
    analysis_s = time.monotonic() - t0
    print(comparison_table(metrics))
    figures = sorted([*out.glob("*.png"), *out.glob("*.gif")])
    print(f"\nreport: {out / 'report.md'}; figures: "
          + ", ".join(f"{p.name} ({p.stat().st_size / 1024:.0f} kB)" for p in figures))
    print_timing(out, runs, metrics, run_wall, analysis_s, time.monotonic() - t_start)
    return 0


def _run_all(runs, opts, config: Path, duration_s: float, out: Path, files: list,
             run_wall: dict, analyses: list, pool) -> int:
    """Every run in turn, each recording handed to ``pool`` for its analysis; 0 or 1."""
    names = run_names([out / f"{r.name}.mcap" for r in runs])
    for i, run in enumerate(runs, 1):
        path = out / f"{run.name}.mcap"
        path.unlink(missing_ok=True)
        run_config = _config_of(run, config, out)
        args = ["--controller", run.controller, "--seed", str(opts.seed), "--record", str(path),
                "--duration", str(duration_s), "--config-dir", str(run_config),
                "--rt-priority", str(planning.unattended_priority()), *run.launch_args]
        if not run.ukf:
            args.append("--no-ukf")
        print(f"\n=== run {i}/{len(runs)}: {run.name} ({run.controller}, {run.sensors}) -> "
              f"{path}", flush=True)
        t0 = time.monotonic()
        code = launch_main.main(args)
        run_wall[run.name] = time.monotonic() - t0
        if code != 0:
            print(f"tripod-demo: run {run.name} failed (exit {code})", file=sys.stderr)
            return 1
        print(f"=== run {run.name}: {duration_s:g} sim s in {run_wall[run.name]:.1f} s wall "
              "(start-up included)", flush=True)
        try:  # the comparison rests on whole recordings (issue 24): a hole stops the demo
            refuse_holes(path, run.name)
        except RecordingError as exc:
            print(f"tripod-demo: {exc}", file=sys.stderr, flush=True)
            return 1
        files.append(path)
        analyses.append(pool.submit(analyze_one, str(path), names[i - 1], out))
    return 0


def _config_of(run: DemoRun, config: Path, out: Path) -> Path:
    """The parameter files of ``run``: ``config``'s, or, for a run that changes the scenario,
    a copy of them in ``out/config_<run>/`` with those scenario values (checked here, as
    tripod-launch would: a bad one fails before any node starts)."""
    if not run.scenario:
        return config
    import shutil

    import yaml

    from tripod_scenario.scenario import load_scenario
    target = out / f"config_{run.name}"
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(config, target)
    doc = yaml.safe_load((config / "scenario.yaml").read_text())
    doc["/**"]["ros__parameters"]["scenario"].update(dict(run.scenario))
    (target / "scenario.yaml").write_text(
        f"# {config / 'scenario.yaml'} with the scenario of the demo run {run.name}\n"
        + yaml.safe_dump(doc, sort_keys=False))
    load_scenario(target / "scenario.yaml")
    return target


def print_timing(out: Path, runs, metrics, run_wall: dict, analysis_s: float,
                 wall_s: float) -> None:
    """Each run's wall time and real-time factor (sim-time span / wall-time span of its
    recording, `real_time_factor` of the metrics), the demo's own wall time; the same in
    ``out/demo_timing.json``."""
    rtf = {r.name: m.get("real_time_factor") for r, m in zip(runs, metrics)}
    print("\ntiming (lock-step, separate node processes; RTF from each recording):")
    for r in runs:
        x = rtf[r.name]
        print(f"  {r.name:<20} {run_wall[r.name]:6.1f} s wall, real-time factor "
              + (f"{x:.2f}" if x is not None else "–"))
    print(f"  analysis             {analysis_s:6.1f} s")
    print(f"tripod-demo: {len(runs)} runs and their analysis in {wall_s:.0f} s wall "
          f"({wall_s / 60:.1f} min)", flush=True)
    timing = {"finished": time.strftime("%Y-%m-%d %H:%M:%S"), "wall_s": round(wall_s, 2),
              "analysis_s": round(analysis_s, 2),
              "runs": {r.name: {"wall_s": round(run_wall[r.name], 2),
                                "real_time_factor": rtf[r.name]} for r in runs}}
    (out / TIMING_FILE).write_text(json.dumps(timing, indent=2) + "\n")


def _scenario_duration(config: Path) -> float:
    from tripod_scenario.scenario import load_scenario
    return load_scenario(config / "scenario.yaml").duration_s


if __name__ == "__main__":
    raise SystemExit(main())
