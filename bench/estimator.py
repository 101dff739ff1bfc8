"""The stance UKF's cost per step, new beside the old implementation, and beside filterpy.

Usage: .venv/bin/python bench/estimator.py [--seconds 1.5] [--seed 0] [--write-results]

All filters run on the same recorded data, in the same loop, period by period (so the
machine's load falls on all alike): the paper's scenario (config/*.yaml) as a `ClosedLoop`
run of the DHSMC on the true state (``estimator="truth"``, so the data depend on no filter),
seed 0. Per period the run records the torque the plant applied during the period that ended
at the sample (what /joint_states carries as effort), the command that answered it, and the
noisy encoder, IMU and base pose samples.

1. Per step (issue 24), ours against the stance UKF as it was before issue 24 (its
   tripod_estimator and tripod_description at bench/baseline.py's BASELINE_REV, loaded from
   git beside the current ones), each doing per period what estimator_node does with it:
   ``predict_ahead`` with the command of the period before (on the command, off the critical
   path), ``predict`` with the applied torque (which takes that prediction), the encoder
   update, the IMU update (every 2nd period), the base pose update (every 5th), and the
   estimate out (q, q̇, the base covariances). CPU per call (thread_time), medians; the core's
   cost per period is predict_ahead + predict + encoders + IMU / 2 + base pose / 5. The
   nominal robot's dynamics at the mean (`RobotModel.terms` and `constrained_acceleration`,
   inside predict_ahead) are shown apart: both filters call the same ones. Both filters'
   estimates are compared on every period (the new one computes what the old one did, to
   rounding).
2. One predict + encoder update, ours against the plain filterpy UKF (issue 10):
   `tripod_estimator.reference_filter.plain_ukf`, filterpy's UnscentedKalmanFilter on
   [q; q̇] (36 states, 73 sigma points), one MuJoCo call (two 1 ms steps of the nominal
   model) per sigma point, with `plain_covariances`.

Accuracy validates the speed: q and q̇ RMSE of the 12 joints against the truth, and their
ratio to the raw encoders', before the shock (0.2 s to shock_start_s: the plain filter has no
disturbance model, ours has) and over the whole recording. `measure_estimator(seconds)` is
what bench/pipeline.py imports for its UKF row. ``--write-results`` writes the per-period
figures docs/performance.md and docs/mathematics.md quote (part 1) to
docs/results/bench/estimator.json.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/bench_results.py
import bench_results  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
WARMUP_PERIODS = 20       # not timed (first calls, caches)
SETTLE_S = 0.2            # accuracy from here (the filters' initial covariance)
TARGET_MS = 0.6           # issue 10: median of one predict + encoder update
MOONSHOT_MS = 0.3
CORE_TARGET_MS = 0.25     # issue 24: the core's CPU per period on this machine
CORE_MOONSHOT_MS = 0.15
# ours/plain RMSE bound (tests/tripod_estimator/test_ukf.py allows 10 % for the seed)
NO_WORSE = 1.10
STEPS = ("predict_ahead", "predict", "update_encoders", "update_imu", "update_base_pose",
         "estimate out")
PER_PERIOD = {"predict_ahead": 1.0, "predict": 1.0, "update_encoders": 1.0,
              "update_imu": 0.5, "update_base_pose": 0.2}  # calls per period (500, 250, 100 Hz)


@dataclass(frozen=True)
class Recording:
    """n periods of a truth run: t [n]; q, qd [n, 18] true state at t; z_enc [n, 24] the
    encoder sample at t; effort [n, 12] the torque applied during the period ending at t;
    tau [n, 12] the command answering the sample at t; imu, base_pose [n] the samples at t
    ([10], [7]) or None; robot, scenario, sensors of the run."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    z_enc: np.ndarray
    effort: np.ndarray
    robot: object
    scenario: object
    sensors: object
    wall_s: float
    tau: np.ndarray | None = None
    imu: tuple = ()
    base_pose: tuple = ()


def record(seconds: float, *, seed: int = 0, scenario=None) -> Recording:
    """The paper's scenario (or ``scenario``, a ScenarioConfig) under the DHSMC on the true
    state, ``seconds`` of it."""
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_scenario import SensorSpec, load_scenario
    scenario = scenario or load_scenario(CONFIG / "scenario.yaml")
    sensors = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    t0 = time.perf_counter()
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="truth", sensors=sensors, seed=seed)
    effort, samples = [], {"imu": [], "base_pose": []}
    take = loop.stream.take

    def keep(sensor, t_s, z, **kw):  # the IMU and pose samples the loop hands the stream
        samples[sensor][-1] = np.array(z, dtype=np.float64)
        return take(sensor, t_s, z, **kw)

    loop.stream.take = keep
    for _ in range(int(round(seconds / scenario.control_period_s))):
        # the torque applied during the period that ends at this sample (the node's effort)
        effort.append(loop.sim.plant.applied_torque())
        for v in samples.values():
            v.append(None)
        loop.step()
        if loop.log.diverged:
            raise RuntimeError(f"the recording run diverged: {loop.log.diverged}")
    log = loop.log.arrays()
    return Recording(t=log["t"], q=log["q"], qd=log["qd"], z_enc=log["z_enc"],
                     effort=np.array(effort), robot=loop.robot, scenario=scenario,
                     sensors=sensors, wall_s=time.perf_counter() - t0, tau=log["tau"],
                     imu=tuple(samples["imu"]), base_pose=tuple(samples["base_pose"]))


def _rmse(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def measure_estimator(seconds: float = 1.0, *, seed: int = 0,
                      recording: Recording | None = None) -> dict:
    """Time both filters on one recording (made here unless given); the figures as a dict:
    ``ours``/``plain`` -> {median_ms, p90_ms, cpu_median_ms, q_rmse, qd_rmse, ...},
    ``ours_split`` -> {predict, update_encoders, q, q̇ out} medians (ms), ``raw``,
    ``ratio`` (ours / plain median), ``periods``."""
    from tripod_description import ACTUATED, NQ
    from tripod_estimator.config import EstimatorConfig
    from tripod_estimator.estimator import Estimator
    from tripod_estimator.reference_filter import plain_covariances, plain_ukf
    rec = recording if recording is not None else record(seconds, seed=seed)
    sc, spec, robot = rec.scenario, rec.sensors, rec.robot
    cfg = EstimatorConfig.from_yaml(CONFIG / "estimator.yaml")
    ours = Estimator(robot, cfg, spec, control_period_s=sc.control_period_s)
    Q, P0, R = plain_covariances(encoder_position_rad=spec.encoders.position_std_rad,
                                 encoder_velocity_rad_s=spec.encoders.velocity_std_rad_s)
    plain = plain_ukf(robot, np.concatenate([robot.stance_q(), np.zeros(NQ)]),
                      period_s=sc.control_period_s, Q=Q, P0=P0, R=R)
    n = len(rec.t)
    wall = {"ours": np.full(n, np.nan), "plain": np.full(n, np.nan)}  # NaN: not run
    cpu = {"ours": np.full(n, np.nan), "plain": np.full(n, np.nan)}
    split = {k: np.zeros(n) for k in ("predict", "update_encoders", "q, q̇ out")}
    est = {"ours": np.zeros((n, 2 * NQ)), "plain": np.zeros((n, 2 * NQ))}
    plain_failed = ""
    pc, tt = time.perf_counter, time.process_time  # wall; CPU of this process

    def step_ours(k):
        c0, t0 = tt(), pc()
        if k:
            ours.predict(rec.effort[k])
        t1 = pc()
        ours.update_encoders(rec.z_enc[k])
        t2 = pc()
        cpu["ours"][k], wall["ours"][k] = tt() - c0, t2 - t0
        split["predict"][k], split["update_encoders"][k] = t1 - t0, t2 - t1
        q, qd = ours.q, ours.qd
        split["q, q̇ out"][k] = pc() - t2
        est["ours"][k] = np.concatenate([q, qd])

    def step_plain(k):
        c0, t0 = tt(), pc()
        if k:
            plain.predict(tau=rec.effort[k])
        plain.update(rec.z_enc[k])
        wall["plain"][k], cpu["plain"][k] = pc() - t0, tt() - c0
        est["plain"][k] = plain.x

    for k in range(n):
        # alternate which filter goes first: neither always finds the caches the other left
        for fn in ((step_ours, step_plain) if k % 2 == 0 else (step_plain, step_ours)):
            if fn is step_plain and plain_failed:
                continue
            try:
                fn(k)
            except np.linalg.LinAlgError as exc:  # filterpy's Cholesky can fail: say so
                if fn is not step_plain:
                    raise
                plain_failed = f"plain filter failed at t = {rec.t[k]:.3f} s: {exc}"
                est["plain"][k:] = np.nan
    timed = slice(WARMUP_PERIODS, n)
    t = rec.t
    windows = {"pre": (t >= SETTLE_S) & (t < sc.shock_start_s), "all": t >= SETTLE_S}
    if not (t >= sc.shock_start_s).any():  # a recording that ends before the shock
        del windows["all"]
    truth = np.concatenate([rec.q, rec.qd], axis=1)
    qi, qdi = ACTUATED, NQ + np.arange(NQ)[ACTUATED]
    out = {"periods": n, "seconds": float(t[-1] - t[0] + sc.control_period_s),
           "recording_wall_s": rec.wall_s, "plain_failed": plain_failed,
           "shock_start_s": sc.shock_start_s, "raw": {}}
    for w, m in windows.items():
        out["raw"][f"q_rmse_{w}"] = _rmse(rec.z_enc[m, :12] - rec.q[m][:, ACTUATED])
        out["raw"][f"qd_rmse_{w}"] = _rmse(rec.z_enc[m, 12:] - rec.qd[m][:, ACTUATED])
    for name in ("ours", "plain"):
        ms = wall[name][timed] * 1e3
        r = {"median_ms": float(np.nanmedian(ms)), "p90_ms": float(np.nanpercentile(ms, 90)),
             "cpu_median_ms": float(np.nanmedian(cpu[name][timed] * 1e3)),
             "cpu_p90_ms": float(np.nanpercentile(cpu[name][timed] * 1e3, 90))}
        e = est[name] - truth
        for w, m in windows.items():
            r[f"q_rmse_{w}"] = _rmse(e[m][:, qi])
            r[f"qd_rmse_{w}"] = _rmse(e[m][:, qdi])
            r[f"q_raw_ratio_{w}"] = r[f"q_rmse_{w}"] / out["raw"][f"q_rmse_{w}"]
            r[f"qd_raw_ratio_{w}"] = r[f"qd_rmse_{w}"] / out["raw"][f"qd_rmse_{w}"]
        out[name] = r
    out["ours_split"] = {k: float(np.median(v[timed]) * 1e3) for k, v in split.items()}
    out["ratio"] = out["ours"]["median_ms"] / out["plain"]["median_ms"]
    out["cpu_ratio"] = out["ours"]["cpu_median_ms"] / out["plain"]["cpu_median_ms"]
    out["load_average"] = os.getloadavg()[0]
    out["ours_status"] = ours.status
    return out


OLD_PACKAGES = ("tripod_estimator", "tripod_description")  # the stance UKF and its kinematics


def baseline_estimator_class():
    """`Estimator` of the stance UKF before issue 24 (`baseline.load_baseline` of
    OLD_PACKAGES at BASELINE_REV)."""
    import importlib
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from baseline import BASELINE_REV, load_baseline
    if "baseline_tripod_estimator" not in sys.modules:
        load_baseline(BASELINE_REV, OLD_PACKAGES)
    return importlib.import_module("baseline_tripod_estimator.estimator").Estimator


def measure_steps(recording: Recording) -> dict:
    """CPU per call of each step, the old stance UKF beside ours on the same data in the same
    loop (alternating which goes first): ``old``/``new`` -> {step: median ms}, ``core`` ->
    {old, new} ms per period, ``dynamics`` -> {old, new} median ms of RobotModel.terms +
    constrained_acceleration per prediction, ``agreement`` -> the largest differences of
    the two filters over the run (x over its standard deviation, P over its scale
    sqrt(P_ii P_jj), q in rad) and whether their counters were equal throughout."""
    import tripod_description.stance_dynamics as new_dynamics
    from tripod_estimator.config import EstimatorConfig
    from tripod_estimator.estimator import Estimator
    rec = recording
    if rec.tau is None or not rec.imu:
        raise ValueError("measure_steps needs a recording with commands and IMU samples")
    old_class = baseline_estimator_class()
    import baseline_tripod_description.stance_dynamics as old_dynamics
    cfg = EstimatorConfig.from_yaml(CONFIG / "estimator.yaml")
    period = rec.scenario.control_period_s
    filters = {"old": old_class(rec.robot, cfg, rec.sensors, control_period_s=period),
               "new": Estimator(rec.robot, cfg, rec.sensors, control_period_s=period)}
    tt = time.thread_time
    cpu = {k: {s: [] for s in STEPS} for k in filters}
    dyn = {k: [] for k in filters}
    modules = {"old": old_dynamics, "new": new_dynamics}
    untimed = {k: m.constrained_acceleration for k, m in modules.items()}
    for name, module in modules.items():
        # the robot's terms and constrained acceleration, as each filter's model calls them
        model = filters[name].model
        model.robot = _TimedTerms(model.robot, dyn[name])
        module.constrained_acceleration = _timed_solve(untimed[name], dyn[name])
    worst = {"x_over_std": 0.0, "P_over_scale": 0.0, "q_rad": 0.0, "counters_equal": True}
    try:
        for k in range(len(rec.t)):
            names = ("old", "new") if k % 2 == 0 else ("new", "old")
            for name in names:
                est, c = filters[name], cpu[name]
                if k:
                    c0 = tt()
                    est.predict_ahead(rec.tau[k - 1])
                    c1 = tt()
                    est.predict(rec.effort[k])
                    c2 = tt()
                    c["predict_ahead"].append(c1 - c0)
                    c["predict"].append(c2 - c1)
                c0 = tt()
                est.update_encoders(rec.z_enc[k])
                c["update_encoders"].append(tt() - c0)
                for step, z, fn in (("update_imu", rec.imu[k], est.update_imu),
                                    ("update_base_pose", rec.base_pose[k],
                                     est.update_base_pose)):
                    if z is not None:
                        c0 = tt()
                        fn(z)
                        c[step].append(tt() - c0)
                c0 = tt()
                _ = (est.q, est.qd, est.pose_covariance, est.twist_covariance)
                c["estimate out"].append(tt() - c0)
            old, new = filters["old"], filters["new"]
            sd = np.sqrt(np.maximum(np.diag(old.P), 1e-300))
            worst["x_over_std"] = max(worst["x_over_std"],
                                      float(np.max(np.abs(new.x - old.x) / sd)))
            worst["P_over_scale"] = max(worst["P_over_scale"], float(np.max(
                np.abs(new.P - old.P) / np.outer(sd, sd))))
            worst["q_rad"] = max(worst["q_rad"], float(np.max(np.abs(new.q - old.q))))
            a, b = asdict(old.status), asdict(new.status)
            for c in (a, b):  # (the causes and the mid-run start are new; the window's mean
                c.pop("nis_mean")  # leaves gated samples out now: test_estimator_exactness)
                c.pop("reinitializations_by_cause", None)
                c.pop("started_mid_run", None)
            worst["counters_equal"] &= a == b
    finally:
        for name, module in modules.items():
            module.constrained_acceleration = untimed[name]
    out = {"old": {}, "new": {}, "core": {}, "dynamics": {}, "agreement": worst,
           "periods": len(rec.t)}
    for name in filters:
        for step in STEPS:
            v = np.array(cpu[name][step][WARMUP_PERIODS // 2:]) * 1e3
            out[name][step] = float(np.median(v)) if len(v) else float("nan")
        out["core"][name] = sum(out[name][s] * f for s, f in PER_PERIOD.items())
        out["dynamics"][name] = float(np.median(np.array(dyn[name][WARMUP_PERIODS:]) * 1e3))
    out["status"] = filters["new"].status
    return out


class _TimedTerms:
    """A RobotModel whose ``terms`` appends its CPU time to ``log`` (the rest passed on)."""

    def __init__(self, robot, log: list):
        self._robot, self._log = robot, log

    def terms(self, *args, **kwargs):
        c0 = time.thread_time()
        out = self._robot.terms(*args, **kwargs)
        self._log.append(time.thread_time() - c0)
        return out

    def __getattr__(self, name):
        return getattr(self._robot, name)


def _timed_solve(solve, log: list):
    """``solve`` (constrained_acceleration) adding its CPU time to the last entry of log."""
    def timed(*args, **kwargs):
        c0 = time.thread_time()
        out = solve(*args, **kwargs)
        log[-1] += time.thread_time() - c0
        return out
    return timed


def print_steps(r: dict) -> None:
    o, n = r["old"], r["new"]
    print(f"per step on {r['periods']} recorded periods (CPU per call, thread_time, median; "
          "old: the stance UKF before issue 24 (git, bench/baseline.py's BASELINE_REV); "
          "both in the same loop)")
    print(f"{'step':<34} {'old ms':>8} {'new ms':>8} {'new/old':>8}")
    for step in STEPS:
        per = PER_PERIOD.get(step)
        label = step + (f" (x{per:g} a period)" if per not in (None, 1.0) else "")
        print(f"{label:<34} {o[step]:8.3f} {n[step]:8.3f} {n[step] / o[step]:8.2f}")
    d = r["dynamics"]
    print(f"{'  of predict_ahead: robot dynamics':<34} {d['old']:8.3f} {d['new']:8.3f}   "
          "(RobotModel.terms + constrained_acceleration at the mean: robot_model.py)")
    c = r["core"]
    print(f"{'core per period':<34} {c['old']:8.3f} {c['new']:8.3f} {c['new'] / c['old']:8.2f}"
          f"   (predict_ahead + predict + encoders + IMU/2 + base pose/5)")
    print(f"{'  without the robot dynamics':<34} {c['old'] - d['old']:8.3f} "
          f"{c['new'] - d['new']:8.3f} {(c['new'] - d['new']) / (c['old'] - d['old']):8.2f}")
    print(f"target core ≤ {CORE_TARGET_MS} ms: {verdict(c['new'] <= CORE_TARGET_MS)} "
          f"(moonshot ≤ {CORE_MOONSHOT_MS}: {verdict(c['new'] <= CORE_MOONSHOT_MS)}); "
          f"at least twice as cheap as the old: {verdict(c['new'] * 2 <= c['old'])}")
    a = r["agreement"]
    print(f"new against old over the run: x within {a['x_over_std']:.1e} of its standard "
          f"deviation, P within {a['P_over_scale']:.1e} of sqrt(P_ii P_jj), q within "
          f"{a['q_rad']:.1e} rad; counters equal throughout: {a['counters_equal']}")


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def estimator_row(r: dict) -> dict:
    """bench/pipeline.py's table row for one result of `measure_estimator`."""
    o, p = r["ours"], r["plain"]
    return {"what": "one UKF predict + encoder update (stance UKF, 33 states, 67 points)",
            "measured": f"CPU median {o['cpu_median_ms']:.3f} ms (wall median "
                        f"{o['median_ms']:.3f}, p90 {o['p90_ms']:.3f})",
            "baseline": f"plain filterpy UKF (36 states, 73 points, a MuJoCo call per point):"
                        f" CPU median {p['cpu_median_ms']:.2f} ms (wall {p['median_ms']:.2f});"
                        f" ours / plain {r['cpu_ratio']:.3f}",
            "target": f"≤ {TARGET_MS} ms (moonshot ≤ {MOONSHOT_MS})",
            "result": verdict(o["cpu_median_ms"] <= TARGET_MS)
            + (" (moonshot met)" if o["cpu_median_ms"] <= MOONSHOT_MS else "")}


def print_report(r: dict) -> None:
    o, p, raw = r["ours"], r["plain"], r["raw"]
    print(f"one predict + encoder update on {r['periods']} recorded periods "
          f"({r['seconds']:.2f} s of the paper scenario, DHSMC on the true state; the first "
          f"{WARMUP_PERIODS} not timed); both filters in the same loop, load average "
          f"{r['load_average']:.1f} on {os.cpu_count()} CPUs")
    print("wall: perf_counter; CPU: process_time (the wall time an idle machine would give; "
          "the verdicts use it)")
    print(f"{'filter':<40} {'wall med':>8} {'wall p90':>8} {'CPU med':>8} {'CPU p90':>8} "
          f"{'ratio':>6}")
    for label, x in (("ours: stance UKF, 33 states, 67 points", o),
                     ("plain: filterpy, 36 states, 73 points", p)):
        print(f"{label:<40} {x['median_ms']:8.3f} {x['p90_ms']:8.3f} {x['cpu_median_ms']:8.3f} "
              f"{x['cpu_p90_ms']:8.3f} {x['cpu_median_ms'] / p['cpu_median_ms']:6.3f}")
    s = r["ours_split"]
    print("  ours, wall medians: " + ", ".join(f"{k} {v:.3f} ms" for k, v in s.items())
          + " (the last is not in the pair: the generalized q, q̇ the node publishes)")
    cpu_med = o["cpu_median_ms"]
    print(f"target ≤ {TARGET_MS} ms median: {verdict(cpu_med <= TARGET_MS)} (CPU {cpu_med:.3f} "
          f"ms; wall {o['median_ms']:.3f} ms: {verdict(o['median_ms'] <= TARGET_MS)}); moonshot ≤ "
          f"{MOONSHOT_MS} ms: {verdict(cpu_med <= MOONSHOT_MS)}")
    if r["plain_failed"]:
        print(f"  {r['plain_failed']}")
    print(f"\naccuracy against the truth, 12 joints (raw encoders: q {raw['q_rmse_pre']:.2e} rad,"
          f" q̇ {raw['qd_rmse_pre']:.4f} rad/s before the shock)")
    print(f"{'filter':<8} {'window':<26} {'q RMSE rad':>11} {'/raw':>6} {'q̇ RMSE':>8} "
          f"{'/raw':>6}")
    for w, label in (("pre", f"{SETTLE_S} s .. shock {r['shock_start_s']} s"),
                     ("all", f"{SETTLE_S} s .. end ({r['seconds']:.2f} s)")):
        if f"q_rmse_{w}" not in o:
            continue
        for name, x in (("ours", o), ("plain", p)):
            print(f"{name:<8} {label:<26} {x[f'q_rmse_{w}']:11.3e} {x[f'q_raw_ratio_{w}']:6.3f} "
                  f"{x[f'qd_rmse_{w}']:8.4f} {x[f'qd_raw_ratio_{w}']:6.3f}")
    rq, rqd = o["q_rmse_pre"] / p["q_rmse_pre"], o["qd_rmse_pre"] / p["qd_rmse_pre"]
    print(f"ours / plain before the shock: q {rq:.3f}, q̇ {rqd:.3f}; no worse (≤ {NO_WORSE:.2f}, "
          f"the bound of tests/tripod_estimator/test_ukf.py): "
          f"{verdict(rq <= NO_WORSE and rqd <= NO_WORSE)}")
    st = r["ours_status"]
    print(f"ours: {st.updates['encoders']} encoder updates, {st.gated['encoders']} gated, "
          f"{st.covariance_resets} covariance resets, {st.reinitializations} re-initializations")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.5,
                    help="recorded scenario length (default 1.5: the shock at 1.0 s included)")
    ap.add_argument("--seed", type=int, default=0)
    bench_results.add_flag(ap)
    args = ap.parse_args(argv)
    if not args.seconds > 2 * (SETTLE_S + WARMUP_PERIODS * 0.002):
        ap.error(f"--seconds must be > {2 * (SETTLE_S + WARMUP_PERIODS * 0.002):g}")
    t0 = time.perf_counter()
    rec = record(args.seconds, seed=args.seed)
    steps = measure_steps(rec)
    print_steps(steps)
    print()
    r = measure_estimator(recording=rec)
    print_report(r)
    print(f"\n(recording {r['recording_wall_s']:.1f} s, total {time.perf_counter() - t0:.1f} s "
          f"wall)")
    if args.write_results:
        bench_results.write_results(
            "estimator", figures(steps),
            command=f".venv/bin/python bench/estimator.py --write-results --seconds "
            f"{args.seconds:g} --seed {args.seed}",
            baseline={"old_core_per_period_ms": steps["core"]["old"]},
            provenance="bench/estimator.py part 1: CPU medians per call (thread_time), the "
            "stance UKF beside itself before issue 24 (bench/baseline.py's BASELINE_REV) in the "
            "same loop, on the same recorded periods")
    return 0


def figures(steps: dict) -> dict:
    """The core's CPU per period, new and old, and its split: the nominal robot's dynamics at
    the mean (both filters call the same) and the rest (`measure_steps`)."""
    c, d = steps["core"], steps["dynamics"]
    return {"core_per_period_ms": round(c["new"], 4), "old_core_per_period_ms": round(c["old"], 4),
            "nominal_dynamics_ms": round(d["new"], 4),
            "rest_ms": round(c["new"] - d["new"], 4), "old_rest_ms": round(c["old"] - d["old"], 4)}


if __name__ == "__main__":
    raise SystemExit(main())
