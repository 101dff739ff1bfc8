"""The stance UKF's CPU per period with the feet's heights held (33 states) and learned (36),
beside the filter before issue 28's learned heights, in the same run.

Usage: .venv/bin/python bench/foot_heights.py [--seconds 1.0] [--seed 0]

Two truth runs are recorded (the DHSMC on the true state, `estimator.record`): the paper's
scenario on flat ground, and on rough terrain (front foot 3 cm up, back left 3 cm down).
On each, the filters run on the same samples in the same loop, period by period, the order
alternating (the machine's load falls on all alike), each doing what estimator_node does:
``predict_ahead`` with the command of the period before, ``predict`` with the applied torque,
the encoder update, the IMU (every 2nd period), the base pose (every 5th). CPU per period
(thread_time of those calls together), median and mean, after a warm-up:

- flat: the filter at BASELINE_REV (`baseline.load_baseline`) beside ours with
  ``foot_heights: auto`` (held on level ground: the 33 states), whose estimates must be the
  old ones bit for bit;
- rough: ours held (33 states) beside ours learned (36 states, 73 sigma points).
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from estimator import CONFIG, record  # noqa: E402

# main before issue 28's learned foot heights (the branch terrain-ukf started here)
BASELINE_REV = "ba9152e809938f4677e1aa6e29dd4c403f132838"
WARMUP_PERIODS = 20


def old_estimator_class():
    from baseline import load_baseline
    if "baseline_tripod_estimator" not in sys.modules:
        load_baseline(BASELINE_REV, ("tripod_estimator", "tripod_description"))
    return importlib.import_module("baseline_tripod_estimator.estimator").Estimator


def run_filters(rec, filters: dict) -> dict:
    """CPU per period (ms) of each filter of ``filters`` on recording ``rec``, and whether
    the estimates of the first two were equal bit for bit throughout."""
    tt = time.thread_time
    cpu = {k: [] for k in filters}
    equal = True
    names = list(filters)
    for k in range(len(rec.t)):
        order = names if k % 2 == 0 else names[::-1]
        for name in order:
            est = filters[name]
            c0 = tt()
            if k:
                est.predict_ahead(rec.tau[k - 1])
                est.predict(rec.effort[k])
            est.update_encoders(rec.z_enc[k])
            if rec.imu[k] is not None:
                est.update_imu(rec.imu[k])
            if rec.base_pose[k] is not None:
                est.update_base_pose(rec.base_pose[k])
            _ = (est.q, est.qd)
            cpu[name].append(tt() - c0)
        a, b = filters[names[0]], filters[names[1]]
        equal &= bool(np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd))
    out = {}
    for name, v in cpu.items():
        v = np.array(v[WARMUP_PERIODS:]) * 1e3
        out[name] = (float(np.median(v)), float(np.mean(v)))
    return {"cpu_ms": out, "equal": equal}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from tripod_estimator.config import EstimatorConfig
    from tripod_estimator.estimator import Estimator
    from tripod_scenario import load_scenario
    from tripod_scenario.terrain import start_configuration
    cfg = EstimatorConfig.from_yaml(CONFIG / "estimator.yaml")
    Old = old_estimator_class()
    flat = load_scenario(CONFIG / "scenario.yaml")
    rough = replace(flat, terrain_heights_m=(0.03, -0.03, 0.0))
    for label, scenario in (("flat", flat), ("rough 3 cm", rough)):
        rec = record(args.seconds, seed=args.seed, scenario=scenario)
        q0 = start_configuration(rec.robot, scenario)
        kw = dict(control_period_s=scenario.control_period_s, q0=q0)
        if scenario is flat:
            filters = {"old (before issue 28)": Old(rec.robot, cfg, rec.sensors, **kw),
                       "new, auto (held)": Estimator(rec.robot, cfg, rec.sensors, **kw)}
        else:
            filters = {"new, held (33)": Estimator(rec.robot, replace(cfg, foot_heights="held"),
                                                   rec.sensors, **kw),
                       "new, learned (36)": Estimator(rec.robot, replace(
                           cfg, foot_heights="learned"), rec.sensors, **kw)}
        r = run_filters(rec, filters)
        print(f"{label}, {len(rec.t)} periods: CPU per period (thread_time, ms; median / mean)")
        for name, (med, mean) in r["cpu_ms"].items():
            print(f"  {name:24s} {med:.3f} / {mean:.3f}")
        if scenario is flat:
            print(f"  estimates equal bit for bit throughout: {r['equal']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
