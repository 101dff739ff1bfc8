"""Delay tolerance (issue 15): each law under a command delay of d = 0 ... 6 control periods.

Usage: .venv/bin/python bench/delay.py [--delays 0,1,2,3,4,5,6] [--laws dhsmc,ismc,id]
                                       [--estimator ukf] [--duration S] [--jobs 2]
                                       [--write-results]

Each point is one lock-step `ClosedLoop` run of the paper scenario (config/*.yaml, seed 0,
shock and constant load), with ``command_delay_periods`` = d: the simulator applies each
command d periods after the measurement it answers (reproducible: no wall clock enters). Every
law runs with the delay compensated (the controller predicts the state to the period its
command takes effect, with the torques already in flight: DelayPredictor) and without; the
d = 0 row of each law is the baseline of its column. Per point: base x-y RMSE against the
reference, torque total variation, whether the robot kept its footing (CoM margin > 0 and no
foot sliding 3 mm, metrics.py), and the worst CoM margin and foot slide.

Target (issue 15): every law keeps its footing and tracks within 2 mm up to d = 3 (6 ms).
About 3 min on 2 cores for the full table (42 runs of 7.3 s of simulation). With
``--write-results`` (the whole default table only) the figures go to
docs/results/bench/delay.json, which docs/results.md's delay table quotes.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import bench_results  # noqa: E402

CONFIG = ROOT / "config"
TARGET_D, TARGET_RMSE_MM = 3, 2.0


def run_point(law: str, d: int, compensate: bool, estimator: str, duration_s: float | None):
    """(figures of one run, wall s)."""
    from tripod_controller.controller import make_controller
    from tripod_description import RobotModel
    from tripod_estimator.config import EstimatorConfig
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_loop.metrics import compute_metrics, from_loop
    from tripod_scenario import SensorSpec, load_scenario

    scenario = replace(load_scenario(CONFIG / "scenario.yaml"), command_delay_periods=d)
    robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    ctrl = make_controller(law, robot, scenario, CONFIG / f"{law}.yaml",
                           compensate_delay=compensate)
    loop = ClosedLoop(scenario, controller=ctrl, estimator=estimator,
                      estimator_config=EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"),
                      sensors=SensorSpec.from_yaml(CONFIG / "noise.yaml"), seed=0,
                      nominal_robot=robot)
    t0 = time.perf_counter()
    log = loop.run(duration_s)
    wall = time.perf_counter() - t0
    m = compute_metrics(from_loop(log, scenario, controller=law, estimator=estimator,
                                  diverged=loop.log.diverged), robot)
    return m, wall


def fmt(m) -> str:
    if m is None:
        return f"{'-':>8} {'-':>7} {'-':>7}"
    rmse = m["base_xy_rmse_mm"]
    ok = "yes" if m["kept_footing"] else "FELL"
    return f"{rmse:8.2f} {m['torque_tv_per_s']:7.0f} {ok:>7}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays", default="0,1,2,3,4,5,6")
    ap.add_argument("--laws", default="dhsmc,ismc,id")
    ap.add_argument("--estimator", default="ukf", choices=("ukf", "raw", "truth"))
    ap.add_argument("--duration", type=float, default=None, help="sim s (default: scenario)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    bench_results.add_flag(ap)
    a = ap.parse_args(argv)
    if a.write_results and (a.delays, a.laws, a.estimator, a.duration) != (
            "0,1,2,3,4,5,6", "dhsmc,ismc,id", "ukf", None):
        ap.error("--write-results: the docs quote the default table only (no --delays, "
                 "--laws, --estimator or --duration)")
    delays = [int(x) for x in a.delays.split(",")]
    laws = a.laws.split(",")
    points = [(law, d, comp) for law in laws for d in delays for comp in (True, False)
              if comp or d > 0]  # d = 0: nothing to compensate, one run
    results: dict[tuple, dict] = {}
    t0 = time.perf_counter()
    print(f"{len(points)} runs ({a.estimator}, {a.jobs} processes)", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        futures = {pool.submit(run_point, law, d, comp, a.estimator, a.duration):
                   (law, d, comp) for law, d, comp in points}
        for n, f in enumerate(as_completed(futures), 1):
            key = futures[f]
            m, wall = f.result()
            results[key] = m
            print(f"[{n}/{len(points)}] {key[0]} d={key[1]} "
                  f"{'compensated' if key[2] else 'uncompensated'}: "
                  f"{m['base_xy_rmse_mm']:.2f} mm, footing {m['kept_footing']} ({wall:.1f} s)",
                  file=sys.stderr, flush=True)
    for law in laws:
        results[(law, 0, False)] = results[(law, 0, True)]
    print(f"\nCommand delay, paper scenario, {a.estimator}, seed 0 "
          f"({time.perf_counter() - t0:.0f} s wall). Columns per law: base x-y RMSE (mm), "
          f"torque TV (N m/s), kept footing; uncompensated RMSE (! = fell)")
    head = "  d  ms |" + "|".join(f" {law.upper():^24} {'':^8}" for law in laws)
    print(head)
    print("        |" + "|".join(f" {'compensated':^24} {'uncomp.':>8}" for _ in laws))
    for d in delays:
        row = f"{d:3d} {d * 2:3d} |"
        for law in laws:
            mc, mu = results[(law, d, True)], results[(law, d, False)]
            unc = f"{mu['base_xy_rmse_mm']:7.2f}{' ' if mu['kept_footing'] else '!'}"
            row += f" {fmt(mc)} {unc:>8} |"
        print(row.rstrip("|"))
    print(f"\nTarget: footing kept and RMSE <= {TARGET_RMSE_MM} mm up to d = {TARGET_D} "
          f"(compensated)")
    for law in laws:
        run = {d: results[(law, d, True)] for d in delays}
        kept = [d for d in delays if all(run[e]["kept_footing"] for e in delays if e <= d)]
        within = all(run[d]["kept_footing"] and run[d]["base_xy_rmse_mm"] <= TARGET_RMSE_MM
                     for d in delays if d <= TARGET_D)
        print(f"  {law.upper():6s} footing kept at every d tested up to "
              f"{max(kept) if kept else 'none'}; RMSE <= {TARGET_RMSE_MM} mm at every d <= "
              f"{TARGET_D} tested: {'yes' if within else 'NO'} ("
              + ", ".join(f"d={d}: {run[d]['base_xy_rmse_mm']:.2f}" for d in delays) + " mm)")
    if a.write_results:
        bench_results.write_results("delay", figures(results, laws, delays),
                                    command=".venv/bin/python bench/delay.py --write-results",
                                    baseline={f"{law}.d0.compensated_mm": results[(law, 0, True)][
                                        "base_xy_rmse_mm"] for law in laws},
                                    provenance="bench/delay.py: each point one ClosedLoop run, "
                                    "seed 0, exact from the seed; d = 0 is each column's "
                                    "baseline")
    return 0


def figures(results: dict, laws: list[str], delays: list[int]) -> dict:
    """The keys docs/results.md's delay table quotes: ``<law>.d<d>.compensated_mm`` and
    ``.uncompensated_mm`` (base x-y RMSE), and DHSMC's torque TV at the ends."""
    out: dict = {}
    for d in delays:
        for law in laws:
            out[f"{law}.d{d}.compensated_mm"] = round(results[(law, d, True)]["base_xy_rmse_mm"], 4)
            if d > 0:
                out[f"{law}.d{d}.uncompensated_mm"] = round(
                    results[(law, d, False)]["base_xy_rmse_mm"], 4)
    for d in (delays[0], delays[-1]):
        out[f"dhsmc.d{d}.torque_tv_nm_s"] = round(results[("dhsmc", d, True)]["torque_tv_per_s"], 1)
    out["max_delay_periods"] = max(delays)
    kept = [d for d in delays if all(results[(law, e, True)]["kept_footing"]
                                     for law in laws for e in delays if e <= d)]
    out["compensated_kept_up_to_periods"] = max(kept) if kept else "none"
    out["compensated_kept_up_to_ms"] = 2 * max(kept) if kept else "none"
    for law in ("dhsmc", "ismc"):
        fell = [d for d in delays if d > 0 and not results[(law, d, False)]["kept_footing"]]
        out[f"{law}.uncompensated_falls_from_periods"] = min(fell) if fell else "never"
    return out


if __name__ == "__main__":
    raise SystemExit(main())
