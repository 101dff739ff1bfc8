"""DHSMC, ISMC and ID on the paper's scenario, on the true state and on the UKF (issues 3, 10).

Usage: .venv/bin/python bench/compare_controllers.py [--duration 7.3] [--seed 0] [--workers 2]

Each law (its gains from config/<law>.yaml) runs the paper scenario of config/scenario.yaml
(the square, the arm motion, the shock and the constant load), with the sensors of
config/noise.yaml and the seed, as a lock-step `ClosedLoop`: once on the true state
(``estimator="truth"``: the laws alone) and once on the stance UKF of config/estimator.yaml
(the paper's Fig. 2). Six runs in a process pool (2 workers by default: one per core), each
run's figures from `tripod_loop.metrics.from_loop` + `compute_metrics` (the same figures
`tripod-analyze` gives a recording). Then the ratio DHSMC / ID of the tracking figures, the
paper's claim being that DHSMC tracks better (ratio < 1), and DHSMC / ISMC beside it.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import queue
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
LAWS = ("dhsmc", "ismc", "id")
ESTIMATORS = ("truth", "ukf")
PROGRESS_EVERY_S = 10.0
COLUMNS = (  # metric, header, format
    ("base_xy_rmse_mm", "xy RMSE mm", "{:.3f}"), ("shock_peak_err_mm", "shock pk mm", "{:.3f}"),
    ("load_mean_err_mm", "load mean mm", "{:.3f}"), ("torque_tv_per_s", "τ TV N m/s", "{:.0f}"),
    ("com_margin_min_mm", "CoM min mm", "{:.1f}"), ("foot_slip_max_mm", "slip max mm", "{:.3f}"),
    ("kept_footing", "footing", "{}"), ("est_raw_q_ratio", "est/raw q", "{:.3f}"),
    ("est_raw_qd_ratio", "est/raw q̇", "{:.3f}"), ("est_base_xy_rmse_mm", "est xy mm", "{:.3f}"),
)
RATIO_KEYS = ("base_xy_rmse_mm", "shock_peak_err_mm", "load_mean_err_mm", "torque_tv_per_s")


def run_one(law: str, estimator: str, duration_s: float | None, seed: int, progress) -> dict:
    """One ClosedLoop run and its metrics (in a worker process)."""
    from tripod_estimator.config import EstimatorConfig
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_loop.metrics import compute_metrics, from_loop
    from tripod_scenario import SensorSpec, load_scenario
    t0 = time.perf_counter()
    scenario = load_scenario(CONFIG / "scenario.yaml")
    loop = ClosedLoop(scenario, controller=law, law_params=CONFIG / f"{law}.yaml",
                      estimator=estimator,
                      estimator_config=EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"),
                      sensors=SensorSpec.from_yaml(CONFIG / "noise.yaml"), seed=seed)
    t1 = time.perf_counter()
    log = loop.run(duration_s, progress=lambda k, n: progress.put((law, estimator, k, n)))
    t2 = time.perf_counter()
    loop.close()
    run = from_loop(log, scenario, controller=law, estimator=estimator, wall_s=t2 - t1,
                    diverged=loop.log.diverged)
    m = compute_metrics(run, loop.robot)
    return {**m, "build_s": t1 - t0, "loop_s": t2 - t1, "metrics_s": time.perf_counter() - t2,
            "periods": len(log["t"])}


def print_table(results: dict) -> None:
    from tripod_bringup.analysis.report import format_cell
    head = f"{'law':<6} {'estimator':<9}" + "".join(f"{h:>13}" for _, h, _ in COLUMNS) + \
        f"{'loop s':>8}"
    print("\n" + head)
    for est in ESTIMATORS:
        for law in LAWS:
            m = results.get((law, est))
            if m is None:
                continue
            print(f"{law:<6} {est:<9}" + "".join(f"{format_cell(m.get(k), f):>13}"
                                                 for k, _, f in COLUMNS) + f"{m['loop_s']:8.1f}")
            if m["diverged"] != "no":
                print(f"    diverged: {m['diverged']}")


def print_ratios(results: dict) -> None:
    print("\nratios (< 1: DHSMC better; the paper claims DHSMC beats ID)")
    print(f"{'estimator':<9} {'ratio':<13}" + "".join(f"{k:>19}" for k in RATIO_KEYS))
    for est in ESTIMATORS:
        d = results.get(("dhsmc", est))
        for other in ("id", "ismc"):
            o = results.get((other, est))
            if d is None or o is None:
                continue
            cells = []
            for k in RATIO_KEYS:
                a, b = d.get(k), o.get(k)
                ok = isinstance(a, float) and isinstance(b, float) and b > 0
                cells.append(f"{a / b:19.3f}" if ok else f"{'–':>19}")
            print(f"{est:<9} {'DHSMC/' + other.upper():<13}" + "".join(cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds per run (default: the whole scenario)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="process pool size (default 2)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    from tripod_scenario import load_scenario
    sc = load_scenario(CONFIG / "scenario.yaml")
    print(f"scenario {args.duration or sc.duration_s:.2f} s of {sc.duration_s:.2f} s; shock "
          f"{sc.shock_torque_nm} N m [{sc.shock_start_s}, {sc.shock_end_s}) s, load "
          f"{sc.load_torque_nm} N m from {sc.load_start_s} s on {sc.disturbance_joint}; mass "
          f"scale nominal {sc.nominal_mass_scale}, plant {sc.plant_mass_scale}; seed "
          f"{args.seed}; {len(LAWS) * len(ESTIMATORS)} runs on {args.workers} workers "
          f"({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f})", flush=True)
    t0 = time.monotonic()
    results = {}
    ctx = mp.get_context("spawn")  # a fresh interpreter per worker (no forked threads)
    with mp.Manager() as manager, ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
        progress = manager.Queue()
        futures = {pool.submit(run_one, law, est, args.duration, args.seed, progress):
                   (law, est) for est in ESTIMATORS for law in LAWS}
        state: dict = {}
        pending = set(futures)
        last_print = time.monotonic()
        while pending:
            try:
                law, est, k, n = progress.get(timeout=0.5)
                state[(law, est)] = (k, n)
            except queue.Empty:
                pass
            for f in [f for f in pending if f.done()]:
                pending.discard(f)
                key = futures[f]
                results[key] = m = f.result()
                print(f"  [{time.monotonic() - t0:5.0f} s] done {key[0]} + {key[1]}: "
                      f"{m['periods']} periods, loop {m['loop_s']:.1f} s (RTF "
                      f"{m['real_time_factor']:.2f}), set-up {m['build_s']:.1f} s, metrics "
                      f"{m['metrics_s']:.1f} s", flush=True)
            if pending and time.monotonic() - last_print > PROGRESS_EVERY_S:
                last_print = time.monotonic()
                running = ", ".join(f"{a} + {b} {100 * k / n:.0f} %"
                                    for (a, b), (k, n) in sorted(state.items())
                                    if (a, b) not in results)
                print(f"  [{time.monotonic() - t0:5.0f} s] running: {running or 'starting'}",
                      flush=True)
        for f in as_completed(futures):  # re-raise a worker's exception, if any
            f.result()
    print_table(results)
    print_ratios(results)
    print(f"\n{len(results)} runs in {time.monotonic() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
