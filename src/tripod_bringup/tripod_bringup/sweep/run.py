"""`tripod-sweep GRID.yaml --out DIR`: the robustness grid on Dask distributed (issue 12).

Every cell of the grid (`tripod_bringup.sweep.grid`) is one Dask task: a LocalCluster on
this machine by default (worker processes, one thread each, on 127.0.0.1, no dashboard), or
the scheduler of a cluster with ``--scheduler ADDRESS``. The client writes each cell's
result to ``DIR/cells/<key>.json`` the moment it arrives (atomically: a file there is
whole), so an interrupted sweep resumes where it stopped: a cell whose file holds the same
key and the same base digest is not run again. A worker that dies mid-cell is Dask's to
handle: the scheduler gives the cell to another worker (up to
``distributed.scheduler.allowed-failures`` deaths, default 3, then the cell fails with
KilledWorker) and the nanny starts a new worker. Then ``DIR/sweep.csv``, ``DIR/report.md``
and the figures are written from every finished cell of the grid (`sweep_report`).

The engine is no node: no rclpy here (the CLI only borrows the launcher's lookup of the
installed parameter files, lazily).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from tripod_bringup.sweep.grid import Cell, Grid, SweepBase, load_grid, run_cell
from tripod_runtime.version import add_version_argument

CELLS_DIR = "cells"
MANIFEST = "sweep.json"


class SweepError(RuntimeError):
    """A sweep that cannot start (an output directory of another base)."""


def cell_path(out: Path, key: str) -> Path:
    return Path(out) / CELLS_DIR / f"{key}.json"


def write_json_atomic(path: Path, obj) -> None:
    """Write, then rename: an interrupted write never leaves a half file under the name."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=False) + "\n")
    os.replace(tmp, path)


def read_cell(out: Path, cell: Cell, digest: str) -> dict | None:
    """A finished cell's result, or None if it has to be (re)run: no file, an unreadable one,
    or one of another cell or another base."""
    try:
        r = json.loads(cell_path(out, cell.key).read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(r, dict) and r.get("key") == cell.key and r.get("base_digest") == digest \
        and isinstance(r.get("metrics"), dict)
    return r if ok else None


def prepare_out(out: Path, grid: Grid, base: SweepBase) -> None:
    """DIR/cells/ and DIR/sweep.json (the base of its cells); refuses a DIR whose cells were
    computed from another base (the scenario, sensors, estimator or gains differ)."""
    out = Path(out)
    (out / CELLS_DIR).mkdir(parents=True, exist_ok=True)
    manifest = out / MANIFEST
    if manifest.is_file():
        try:
            old = json.loads(manifest.read_text()).get("base_digest")
        except (OSError, ValueError, AttributeError):
            old = None
        if old is not None and old != base.digest:
            raise SweepError(f"{out} holds a sweep of another base (digest {old}, this grid "
                             f"{base.digest}: the scenario, sensors, estimator or gains "
                             "differ); use another --out or remove it")
    write_json_atomic(manifest, {"base_digest": base.digest, "base": base.as_dict(),
                                 "scenario_overrides": grid.scenario_overrides,
                                 "blocks": list(grid.blocks), "cells": len(grid.cells)})


@dataclass
class SweepOutcome:
    """What one call of `run_sweep` did: results of every finished cell of the grid (key ->
    result, in grid order), the keys it ran now, those it found done, and those that failed
    (key -> the error)."""

    results: dict[str, dict] = field(default_factory=dict)
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = math.nan


def _clock(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60}:{s % 60:02d}"


class Progress:
    """One line per finished cell: the count, losses, elapsed time and the ETA of the cells
    left at the rate of those finished in this call."""

    def __init__(self, total: int, already: int, echo: Callable[[str], None], *,
                 prog: str = "tripod-sweep"):
        self.total, self.already, self.echo, self.prog = total, already, echo, prog
        self.done = self.lost = self.failed = 0
        self.t0 = time.monotonic()

    def line(self, key: str, what: str) -> str:
        n = self.already + self.done + self.failed
        elapsed = time.monotonic() - self.t0
        rate = (self.done + self.failed) / elapsed if elapsed > 0 else 0.0
        left = self.total - n
        eta = _clock(left / rate) if rate > 0 else "?"
        return (f"[{self.prog}] {n}/{self.total} cells ({self.lost} lost, {self.failed} "
                f"failed), {_clock(elapsed)} elapsed, ETA {eta}: {key} {what}")

    def result(self, r: dict) -> None:
        self.done += 1
        self.lost += bool(r["lost"])
        rmse = r["metrics"].get("base_xy_rmse_mm")
        what = f"{r['wall_s']:.1f} s, base RMSE " + \
            (f"{rmse:.2f} mm" if rmse is not None else "-") + \
            (f", LOST: {r['lost']}" if r["lost"] else "")
        self.echo(self.line(r["key"], what))

    def failure(self, key: str, err: str) -> None:
        self.failed += 1
        self.echo(self.line(key, f"FAILED: {err}"))


@dataclass(frozen=True)
class Batch:
    """Cells of one base, written to one directory: ``grid``'s cells with ``base``'s gains
    into ``out`` (DIR/cells/, DIR/sweep.json). tripod-tune runs several at once: the trials
    of three studies, the held-out cells of each law's gains."""

    grid: Grid
    base: SweepBase
    out: Path


def run_sweep(grid: Grid, base: SweepBase, out, *, client, cell_fn=run_cell,
              echo: Callable[[str], None] = print, on_result=None) -> SweepOutcome:
    """Run the grid's unfinished cells on ``client`` (a distributed.Client), writing each
    result as it arrives; returns a SweepOutcome. ``cell_fn(cell, base)`` is the task
    (`run_cell`; a test wraps it). ``on_result(result)`` is called after each write.

    On any exception (Ctrl-C included) the cells still queued are cancelled and it is
    re-raised: the files written so far are whole, and the next call resumes from them."""
    each = None if on_result is None else (lambda r, _batch: on_result(r))
    return run_batches([Batch(grid, base, Path(out))], client=client, cell_fn=cell_fn,
                       echo=echo, on_result=each)[0]


def run_batches(batches, *, client, cell_fn=run_cell, echo: Callable[[str], None] = print,
                on_result=None, prog: str = "tripod-sweep") -> list[SweepOutcome]:
    """`run_sweep` for several batches (`Batch`) at once: every unfinished cell of every
    batch is queued on the cluster together, so that the workers stay busy across them;
    one SweepOutcome per batch, in order. Resume, atomic writes and cancellation on an
    exception as in `run_sweep`; ``on_result(result, index)`` is called after each write,
    with the index of the cell's batch."""
    from distributed import as_completed

    batches = [b if isinstance(b, Batch) else Batch(*b) for b in batches]
    outcomes = [SweepOutcome() for _ in batches]
    todo = []
    for i, b in enumerate(batches):
        prepare_out(b.out, b.grid, b.base)
        for cell in b.grid.cells:
            r = read_cell(b.out, cell, b.base.digest)
            if r is None:
                todo.append((i, cell))
            else:
                outcomes[i].results[cell.key] = r
                outcomes[i].skipped.append(cell.key)
    total = sum(len(b.grid.cells) for b in batches)
    skipped = sum(len(o.skipped) for o in outcomes)
    progress = Progress(total, skipped, echo, prog=prog)
    where = batches[0].out / CELLS_DIR if len(batches) == 1 else f"{len(batches)} directories"
    echo(f"[{prog}] {total} cells: {skipped} already done in {where}, {len(todo)} to run on "
         f"{_workers(client)} workers")
    token = uuid.uuid4().hex[:8]  # a fresh task key per call: never an old task's result
    futures = {client.submit(cell_fn, cell, batches[i].base,
                             key=f"tripod-cell-{cell.key}-{i}-{token}", pure=False): (i, cell)
               for i, cell in todo}
    t0 = time.monotonic()
    try:
        for fut in as_completed(futures):
            i, cell = futures[fut]
            b, outcome = batches[i], outcomes[i]
            if fut.status != "finished":
                err = repr(fut.exception())
                outcome.failed[cell.key] = err
                progress.failure(cell.key, err)
                continue
            r = fut.result()
            fut.release()
            write_json_atomic(cell_path(b.out, cell.key), r)
            outcome.results[cell.key] = r
            outcome.ran.append(cell.key)
            progress.result(r)
            if on_result is not None:
                on_result(r, i)
    except BaseException:
        client.cancel(list(futures))
        raise
    wall = time.monotonic() - t0
    for b, outcome in zip(batches, outcomes):
        outcome.wall_s = wall
        order = {c.key: n for n, c in enumerate(b.grid.cells)}
        outcome.results = dict(sorted(outcome.results.items(), key=lambda kv: order[kv[0]]))
    return outcomes


def _workers(client) -> int:
    return len(client.scheduler_info(n_workers=-1)["workers"])


def local_cluster(n_workers: int):
    """A LocalCluster of worker processes (one thread each: a cell is single-threaded CPU
    work), on 127.0.0.1 only, without dashboards."""
    import logging

    from distributed import LocalCluster
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None,
                        silence_logs=logging.ERROR)


def add_cluster_arguments(ap: argparse.ArgumentParser, *, config_what: str) -> None:
    """The options tripod-sweep and tripod-tune share: where the cells run (``--scheduler``,
    ``--workers``) and the parameter files they read (``--config-dir``, ``config_what``)."""
    ap.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="a running Dask scheduler (tcp://host:8786); default: a LocalCluster")
    ap.add_argument("--workers", type=int, default=None,
                    help="LocalCluster worker processes (default: the number of CPUs)")
    ap.add_argument("--config-dir", default=None,
                    help=f"{config_what} (default: $TRIPOD_CONFIG_DIR, else those installed "
                    "with the package)")


def check_cluster_arguments(ap: argparse.ArgumentParser, opts: argparse.Namespace) -> None:
    """``add_cluster_arguments``' rules (argparse's exit 2 on a bad one); ``opts.config_dir``
    the installed files where none was given."""
    if opts.workers is not None and opts.workers < 1:
        ap.error(f"--workers must be >= 1, got {opts.workers}")
    if opts.scheduler and opts.workers:
        ap.error("--workers is for the LocalCluster; a --scheduler has its own workers")
    if opts.config_dir is None:
        from tripod_bringup.launch.planning import default_config_dir  # one lookup of the files
        opts.config_dir = str(default_config_dir())


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="tripod-sweep", description=__doc__.splitlines()[0])
    add_version_argument(ap)
    ap.add_argument("grid", help="the grid file (see config/sweep.yaml)")
    ap.add_argument("--out", required=True, help="output directory (resumes what it holds)")
    add_cluster_arguments(ap, config_what="parameter files")
    ap.add_argument("--report-only", action="store_true",
                    help="write sweep.csv, report.md and the figures from the finished cells")
    opts = ap.parse_args(argv)
    check_cluster_arguments(ap, opts)
    return opts


def main(argv=None) -> int:
    opts = parse_args(argv)
    try:
        grid = load_grid(opts.grid)
        base = SweepBase.from_config_dir(opts.config_dir, grid.scenario_overrides)
        if not grid.motion_capture:
            base = base.without_motion_capture()
    except (OSError, ValueError) as exc:
        print(f"tripod-sweep: {exc}", file=sys.stderr)
        return 2
    out = Path(opts.out)
    import tripod_bringup.sweep.report as sweep_report
    if opts.report_only:
        results = {c.key: r for c in grid.cells if (r := read_cell(out, c, base.digest))}
        sweep_report.write_all(grid, base, results, out, timing=None)
        print(f"[tripod-sweep] report of {len(results)}/{len(grid.cells)} cells: "
              f"{out / 'report.md'}")
        return 0
    from distributed import Client
    cluster = client = None
    t0 = time.monotonic()
    try:
        if all(read_cell(out, c, base.digest) is not None for c in grid.cells):
            prepare_out(out, grid, base)  # nothing to run: no cluster to start
            results = {c.key: read_cell(out, c, base.digest) for c in grid.cells}
            sweep_report.write_all(grid, base, results, out, timing=None)
            print(f"[tripod-sweep] {len(grid.cells)} cells: {len(grid.cells)} already done in "
                  f"{out / CELLS_DIR}, 0 to run; {out / 'sweep.csv'}, {out / 'report.md'}")
            return 0
        if opts.scheduler:
            client = Client(opts.scheduler)
        else:
            cluster = local_cluster(opts.workers or os.cpu_count() or 1)
            client = Client(cluster)
        workers = _workers(client)
        outcome = run_sweep(grid, base, out, client=client)
    except SweepError as exc:
        print(f"tripod-sweep: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        done = sum(read_cell(out, c, base.digest) is not None for c in grid.cells)
        print(f"\n[tripod-sweep] interrupted: {done}/{len(grid.cells)} cells are in "
              f"{out / CELLS_DIR}; the same command resumes", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    timing = {"workers": workers, "cells_run": len(outcome.ran), "sweep_wall_s":
              time.monotonic() - t0, "cells_wall_s": outcome.wall_s}
    sweep_report.write_all(grid, base, outcome.results, out, timing=timing)
    print(f"[tripod-sweep] {len(outcome.results)}/{len(grid.cells)} cells in "
          f"{_clock(timing['sweep_wall_s'])} on {workers} workers ({len(outcome.ran)} run now, "
          f"{len(outcome.skipped)} resumed); {out / 'sweep.csv'}, {out / 'report.md'}")
    for key, err in outcome.failed.items():
        print(f"tripod-sweep: cell {key} failed: {err}", file=sys.stderr)
    return 1 if outcome.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
