"""tripod-sweep (issue 12, items 3 and 4): the grid, the engine on a real Dask LocalCluster of
two worker processes, resume, a worker that dies mid-cell, the same numbers wherever a cell
runs, and the report's words computed from the numbers.

The cells run a shortened paper scenario (1 s: the square 2 cm wide in 0.15 s segments, the
shock at 0.2 s, the load from 0.4 s) so a cell takes about a second; on the raw sensors the
robot falls early in it, so those cells are cut short (a fall is a result too). Wall-clock
limits here only guard against a hang; every expectation is a count or a number.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

import tripod_bringup.sweep.report as sweep_report
import tripod_bringup.sweep.run as sweep
from tests import sweep_support
from tests.conftest import next_domain_id
from tripod_bringup.sweep.grid import Cell, SweepBase, base_fell, load_grid, parse_grid, run_cell
from tripod_loop.closed_loop import ClosedLoop

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SHORT_SCENARIO = {"start_hold_s": 0.05, "to_corner_s": 0.15, "side_s": 0.15, "back_s": 0.15,
                  "end_hold_s": 0.05, "square_side_m": 0.02, "arm_start_s": 0.05,
                  "arm_duration_s": 0.5, "arm_target_rad": 0.5, "shock_start_s": 0.2,
                  "shock_end_s": 0.3, "load_start_s": 0.4}
# Four cells: two on the UKF (~1 s each), two on the raw sensors (cut when they fall).
GRID_DOC = {"scenario": SHORT_SCENARIO, "blocks": [
    {"name": "ukf", "controller": ["dhsmc", "id"], "estimator": ["ukf"]},
    {"name": "raw", "controller": ["dhsmc"], "estimator": ["raw"], "noise_scale": [1, 10]}]}
HANG_S = 240  # per test, against a hang only (these take 5-20 s here)

cloudpickle.register_pickle_by_value(sweep_support)  # the workers cannot import tests/


@pytest.fixture(scope="module")
def grid():
    return parse_grid(GRID_DOC)


@pytest.fixture(scope="module")
def base(grid):
    return SweepBase.from_config_dir(CONFIG, grid.scenario_overrides)


@pytest.fixture(scope="module")
def client():
    from distributed import Client
    cluster = sweep.local_cluster(2)
    c = Client(cluster)
    try:
        c.wait_for_workers(2, timeout=120)
        yield c
    finally:
        c.close()
        cluster.close()


def _workers(client) -> list[str]:
    return sorted(client.scheduler_info(n_workers=-1)["workers"])


# ---- the grid -----------------------------------------------------------------------------

def test_grid_is_the_union_of_its_blocks_each_cell_once(grid):
    keys = [c.key for c in grid.cells]
    assert keys == ["dhsmc-ukf-d1-m1-n1-c0-s0", "id-ukf-d1-m1-n1-c0-s0",
                    "dhsmc-raw-d1-m1-n1-c0-s0", "dhsmc-raw-d1-m1-n10-c0-s0"]
    overlap = parse_grid({"blocks": [{"controller": ["dhsmc"], "noise_scale": [1, 2]},
                                     {"controller": ["dhsmc"], "disturbance_scale": [1, 3]}]})
    assert [c.key for c in overlap.cells] == ["dhsmc-ukf-d1-m1-n1-c0-s0",
                                              "dhsmc-ukf-d1-m1-n2-c0-s0",
                                              "dhsmc-ukf-d3-m1-n1-c0-s0"]


def test_default_grid_loads_and_covers_every_axis_of_the_issue():
    g = load_grid(CONFIG / "sweep.yaml")
    axes = {a: {getattr(c, a) for c in g.cells} for a in
            ("controller", "estimator", "disturbance_scale", "mass_scale", "noise_scale",
             "delay_periods")}
    assert axes["controller"] == {"dhsmc", "ismc", "id"} and axes["estimator"] == {"ukf", "raw"}
    assert min(axes["disturbance_scale"]) <= 0.5 and max(axes["disturbance_scale"]) >= 3
    assert min(axes["mass_scale"]) <= 0.9 and max(axes["mass_scale"]) >= 1.3
    assert min(axes["noise_scale"]) == 1 and max(axes["noise_scale"]) >= 10
    assert len(axes["delay_periods"]) > 1


@pytest.mark.parametrize("doc, match", [
    ({"blocks": [{"controler": ["id"]}]}, r"unknown key\(s\) \['controler'\]"),
    ({"seeds": [0]}, r"unknown key\(s\) \['seeds'\]"),
    ({"blocks": [{"controller": ["pid"]}]}, "controller must be one of"),
    ({"blocks": [{"mass_scale": [0]}]}, "mass_scale must be a finite number > 0"),
    ({"blocks": [{"seed": [-1]}]}, "seed must be an integer >= 0"),
    ({"blocks": [{"noise_scale": []}]}, "noise_scale is empty"),
])
def test_bad_grids_are_refused_naming_the_key(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_grid(doc)


def test_bad_scenario_override_is_refused_naming_it():
    with pytest.raises(ValueError, match="grid scenario: .*shock_nm"):
        SweepBase.from_config_dir(CONFIG, {"shock_nm": 1.0})


def test_base_fell_cuts_at_3_cm_below_the_reference():
    class Log:
        t = [1.0]
        q_ref = [np.r_[0.0, 0.0, 0.11, np.zeros(15)]]
        q = [np.r_[0.0, 0.0, 0.079, np.zeros(15)]]
    assert base_fell(Log) == "base 31 mm below its reference at t = 1.000 s"
    Log.q = [np.r_[0.0, 0.0, 0.081, np.zeros(15)]]  # 29 mm
    assert base_fell(Log) == ""


def test_a_non_finite_command_ends_the_loop_as_a_divergence(base):
    # Regression: an estimate that blew up made NaN torques, and the plant's ValueError
    # crashed the cell instead of recording it as lost.
    loop = ClosedLoop(base.scenario, controller="id", estimator="raw", sensors=base.sensors)
    compute = loop.controller.compute

    def poisoned(t, q, qd):
        out = compute(t, q, qd)
        if t >= 0.02:
            out.tau[:] = np.nan
        return out

    loop.controller.compute = poisoned
    log = loop.run(0.1)
    assert loop.log.diverged == "non-finite command at t = 0.020 s"
    assert len(log["t"]) == 11 and loop.sim.k == 10  # the plant never got it


# ---- the engine ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def swept(grid, base, client, tmp_path_factory):
    """One sweep of the grid on the 2-worker cluster: (out dir, outcome, progress lines,
    files seen at each result)."""
    out = tmp_path_factory.mktemp("sweep")
    lines, seen = [], []

    def on_result(r):
        # written as soon as it is done: this cell's file is there, whole, before the next
        seen.append((r["key"], json.loads(sweep.cell_path(out, r["key"]).read_text()) == r,
                     len(list((out / "cells").glob("*.json")))))

    outcome = sweep.run_sweep(grid, base, out, client=client, echo=lines.append,
                              on_result=on_result)
    return out, outcome, lines, seen


@pytest.mark.timeout(HANG_S)
def test_sweep_writes_every_cell_as_it_finishes_and_shows_progress(swept, grid):
    out, outcome, lines, seen = swept
    n = len(grid.cells)
    assert not outcome.failed
    assert sorted(outcome.ran) == sorted(c.key for c in grid.cells) and not outcome.skipped
    assert [s[1] for s in seen] == [True] * n
    assert [s[2] for s in seen] == list(range(1, n + 1))
    progress = [ln for ln in lines if " cells (" in ln]
    assert [ln.split(" cells")[0].split()[-1] for ln in progress] == \
        [f"{i}/{n}" for i in range(1, n + 1)]
    assert all("ETA" in ln for ln in progress)
    # the two UKF cells keep their footing, the raw cells of this harsh short run fall
    lost = {k: r["lost"] for k, r in outcome.results.items()}
    assert lost["dhsmc-ukf-d1-m1-n1-c0-s0"] == "" and lost["id-ukf-d1-m1-n1-c0-s0"] == ""
    assert lost["dhsmc-raw-d1-m1-n10-c0-s0"] != ""


@pytest.mark.timeout(HANG_S)
def test_same_cell_same_numbers_alone_in_the_sweep_and_on_either_worker(swept, base, client):
    out, outcome, _, _ = swept
    cell = Cell("dhsmc", "ukf", 1.0, 1.0, 1.0, 0, 0)
    alone = run_cell(cell, base)  # in this process, outside Dask
    in_sweep = json.loads(sweep.cell_path(out, cell.key).read_text())  # through the file
    workers = _workers(client)
    assert len(workers) == 2
    on_each = [client.submit(run_cell, cell, base, workers=[w], allow_other_workers=False,
                             pure=False).result() for w in workers]
    assert len({r["pid"] for r in on_each}) == 2  # two different processes did run it
    for r in [in_sweep, *on_each]:
        assert r["metrics"] == alone["metrics"]  # bit for bit: floats compared with ==
    assert alone["metrics"]["base_xy_rmse_mm"] > 0 and alone["metrics"]["samples"] == 500


@pytest.mark.timeout(HANG_S)
def test_an_interrupted_sweep_resumes_without_redoing_finished_cells(grid, base, client,
                                                                      tmp_path):
    out = tmp_path / "sweep"
    first = sweep_support.CountingCell(tmp_path / "log1")
    first.log_dir.mkdir()

    def interrupt(r):
        raise KeyboardInterrupt  # Ctrl-C right after the first result was written

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(grid, base, out, client=client, cell_fn=first, echo=lambda s: None,
                        on_result=interrupt)
    done = {p.stem: p.read_bytes() for p in (out / "cells").glob("*.json")}
    assert len(done) == 1
    second = sweep_support.CountingCell(tmp_path / "log2")
    second.log_dir.mkdir()
    outcome = sweep.run_sweep(grid, base, out, client=client, cell_fn=second,
                              echo=lambda s: None)
    assert outcome.skipped == list(done) and not outcome.failed
    rest = sorted(c.key for c in grid.cells if c.key not in done)
    assert second.executions() == rest  # each unfinished cell exactly once, no finished one
    assert {p.stem: p.read_bytes() for p in (out / "cells").glob("*.json")
            if p.stem in done} == done  # untouched
    assert list(outcome.results) == [c.key for c in grid.cells]


@pytest.mark.timeout(HANG_S)
def test_a_worker_killed_mid_cell_is_survived_and_the_cell_redone(grid, base, client,
                                                                 tmp_path, swept):
    victim = "id-ukf-d1-m1-n1-c0-s0"
    fn = sweep_support.KillWorkerFirstTime(tmp_path / "log", victim, tmp_path / "killed.pid")
    fn.log_dir.mkdir()
    outcome = sweep.run_sweep(grid, base, tmp_path / "sweep", client=client, cell_fn=fn,
                              echo=lambda s: None)
    assert not outcome.failed and len(outcome.results) == len(grid.cells)
    killed_pid = int(fn.marker.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(killed_pid, 0)  # that worker is gone
    runs = fn.executions()
    assert runs.count(victim) == 2  # the killed attempt and the redone one
    assert all(runs.count(c.key) == 1 for c in grid.cells if c.key != victim)
    redone = outcome.results[victim]
    assert redone["pid"] != killed_pid
    assert redone["metrics"] == swept[1].results[victim]["metrics"]  # the same numbers
    client.wait_for_workers(2, timeout=120)  # the nanny replaced it


def test_a_directory_of_another_base_is_refused(grid, base, swept):
    other = SweepBase.from_config_dir(CONFIG, {**SHORT_SCENARIO, "load_start_s": 0.5})
    with pytest.raises(sweep.SweepError, match="another base"):
        sweep.prepare_out(swept[0], grid, other)


# ---- the report ---------------------------------------------------------------------------

def test_sweep_csv_and_report_from_the_sweep(swept, grid, base, tmp_path):
    out, outcome, _, _ = swept
    sweep_report.write_all(grid, base, outcome.results, tmp_path, timing=None)
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert len(rows) == 1 + len(grid.cells)
    assert {"key", "controller", "noise_scale", "kept_footing", "lost", "base_xy_rmse_mm",
            "torque_tv_per_s", "com_margin_min_mm", "foot_slip_max_mm"} <= set(header)
    assert len(header) == len(set(header))
    report = (tmp_path / "report.md").read_text()
    assert "## The UKF against the raw sensors" in report
    assert (tmp_path / "ukf_effect.png").stat().st_size > 10_000


def _fake(cell: Cell, rmse: float, kept: bool = True) -> dict:
    m = {"kept_footing": kept, "diverged": "no", "base_xy_rmse_mm": rmse,
         "torque_tv_per_s": 100.0 * rmse, "arm_rmse_deg": 0.1, "shock_peak_err_mm": 2 * rmse,
         "com_margin_min_mm": 90.0, "foot_slip_max_mm": 1.0 if kept else 5.0}
    return {"key": cell.key, "cell": cell.as_dict(), "metrics": m,
            "lost": "" if kept else "a foot slipped 5.0 mm", "wall_s": 1.0}


def test_report_says_where_dhsmc_wins_and_where_it_loses_from_the_numbers(tmp_path, base):
    # DHSMC/ID: 0.5 at (1x, 1x), 2.0 at (2x, 1.3x), and ID lost where DHSMC kept its footing.
    doc = {"blocks": [{"controller": ["dhsmc", "id"], "disturbance_scale": [1, 2],
                       "mass_scale": [1, 1.3]}]}
    grid = parse_grid(doc)
    rmse = {("dhsmc", 1, 1): 1.0, ("id", 1, 1): 2.0, ("dhsmc", 2, 1.3): 4.0,
            ("id", 2, 1.3): 2.0, ("dhsmc", 1, 1.3): 1.0, ("id", 1, 1.3): 1.0,
            ("dhsmc", 2, 1): 1.0, ("id", 2, 1): 9.0}
    results = {}
    for c in grid.cells:
        kept = not (c.controller == "id" and c.disturbance_scale == 2 and c.mass_scale == 1)
        results[c.key] = _fake(c, rmse[(c.controller, c.disturbance_scale, c.mass_scale)], kept)
    findings = sweep_report.write_all(grid, base, results, tmp_path, timing=None)
    report = (tmp_path / "report.md").read_text()
    assert "lower in 1 of 3 points where both kept their footing, higher in 1" in report
    assert "Its largest win: 0.50x (2.0 times lower) at disturbance 1x, mass 1x" in report
    assert "Where it loses: disturbance 2x / mass 1.3x (2.00x)" in report
    assert "DHSMC kept its footing where ID lost it at 2x / 1x" in report
    assert findings["footing_boundary"]["id"] == {"1": (1.0, False), "1.3": (2.0, True)}
    assert "| ID | 1x | ≥ 2x |" in report
    for f in ("rmse_map.png", "ratio_map.png", "footing_boundary.png"):
        assert (tmp_path / f).stat().st_size > 10_000


def test_report_of_a_slice_where_every_cell_was_lost(tmp_path, base):
    # Regression: the log-scaled UKF figure raised on an axis with no point to draw.
    grid = parse_grid({"blocks": [{"controller": ["dhsmc"], "estimator": ["raw"],
                                   "noise_scale": [1, 10]},
                                  {"controller": ["id"], "delay_periods": [1, 2]}]})
    results = {c.key: _fake(c, 9.0, kept=False) for c in grid.cells}
    sweep_report.write_all(grid, base, results, tmp_path, timing=None)
    report = (tmp_path / "report.md").read_text()
    assert "| DHSMC | raw | lost | lost |" in report
    assert "- DHSMC on the raw sensors: –" in report
    assert (tmp_path / "ukf_effect.png").is_file() and (tmp_path / "delay_effect.png").is_file()


# ---- the command line ---------------------------------------------------------------------

@pytest.mark.timeout(HANG_S)
def test_cli_runs_a_grid_then_resumes_it_with_nothing_left_to_do(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(json.dumps({"scenario": SHORT_SCENARIO, "blocks": [
        {"controller": ["dhsmc"], "estimator": ["raw"], "noise_scale": [1, 10]}]}))
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(next_domain_id())}
    cmd = [str(Path(sys.executable).parent / "tripod-sweep"), str(grid), "--out",
           str(tmp_path / "out"), "--workers", "2", "--config-dir", str(CONFIG)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=HANG_S)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "2/2 cells" in r.stdout and "2 cells: 0 already done" in r.stdout
    for f in ("sweep.csv", "report.md", "sweep.json", "ukf_effect.png"):
        assert (tmp_path / "out" / f).is_file(), f
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=HANG_S)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "2 cells: 2 already done" in again.stdout and "0 to run" in again.stdout
