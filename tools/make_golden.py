"""Write the golden data of the tests (issue 26) to tests/data/, once, from the old code.

Usage: .venv/bin/python tools/make_golden.py [--out tests/data] [--only NAME ...]

- ``stance_ukf_v0.npz``: the stance UKF before issue 24 (its code at bench/baseline.py's
  BASELINE_REV, from git) fed, call for call, what a closed-loop run's SensorStream
  handed the filter over 1.4 s of the paper scenario (DHSMC on the UKF, seed 2: the shock from
  1.0 s gates the encoder updates, reopens the unmodelled acceleration and inflates the
  covariance). Kept: every call's input in order, the old filter's counters after every
  period, and its x, diag P, q, q̇ every STATE_EVERY periods and its whole P at FULL_P_AT.
  tests/tripod_estimator/test_estimator_exactness.py replays the calls into today's filter.
- ``stance_kinematics_v0.npz``: the stance kinematics kernel before issue 24 (the same
  revision) on the seeded states of tests/tripod_estimator/test_step_kernels.py: inputs and outputs.
- ``sensor_samples.npz``: the first samples of the seeded sensors (config/noise.yaml, seed
  SENSOR_SEED) at the keyframe: noise = measurement − truth (the orientations as measured),
  so a flipped or rescaled noise fails tests/tripod_scenario/test_pinned_constants.py.

The data are the old code's: regenerate only to add a case (a run of today's code would
make the tests test it against itself).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
UKF_SEED = 2
UKF_PERIODS = 700          # 1.4 s: the shock from 1.0 s to 1.25 s
STATE_EVERY = 10
FULL_P_AT = (0, 499, 560, 699)  # the start, just before the shock, in it, the end
KIN_SEED = {1.0: 20, 8.0: 20}   # spread -> rng seed of test_step_kernels._states
KIN_ROWS = 60
SENSOR_SEED = 5
METHODS = ("predict", "update_encoders", "update_imu", "update_base_pose")


def _old():
    """The stance UKF before issue 24 and its kinematics: tripod_estimator and
    tripod_description at bench/baseline.py's BASELINE_REV, loaded from git beside today's."""
    import importlib
    import types
    sys.path.insert(0, str(ROOT / "bench"))
    from baseline import BASELINE_REV, load_baseline
    if "baseline_tripod_estimator" not in sys.modules:
        load_baseline(BASELINE_REV, ("tripod_estimator", "tripod_description"))
    return types.SimpleNamespace(
        Estimator=importlib.import_module("baseline_tripod_estimator.estimator").Estimator,
        stance=importlib.import_module("baseline_tripod_description.stance"))


def counter_vector(status) -> tuple[list[str], list[int], str]:
    """The counters both filters have (test_estimator_exactness.counters) as names and ints,
    and the last event."""
    c = asdict(status)
    for k in ("nis_mean", "reinitializations_by_cause", "started_mid_run"):
        c.pop(k, None)
    last = c.pop("last_event")
    names, values = [], []
    for k, v in c.items():
        for kk, vv in (v.items() if isinstance(v, dict) else [(None, v)]):
            names.append(k if kk is None else f"{k}.{kk}")
            values.append(int(vv))
    return names, values, last


def stance_ukf() -> dict:
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_scenario import SensorSpec, load_scenario
    scenario = load_scenario(CONFIG / "scenario.yaml")
    sensors = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="ukf", sensors=sensors, seed=UKF_SEED)
    new = loop.estimator
    old = _old().Estimator(loop.robot, new.config, sensors,
                           control_period_s=scenario.control_period_s)
    calls = {m: [] for m in METHODS}
    order, period_of_call = [], []
    k_now = [0]
    for code, name in enumerate(METHODS):
        def both(*args, _new=getattr(new, name), _old=getattr(old, name), _code=code,
                 _name=name):
            (arg,) = args  # every call the stream makes has one array argument
            calls[_name].append(np.array(arg, dtype=np.float64))
            order.append(_code)
            period_of_call.append(k_now[0])
            _old(*args)
            return _new(*args)
        setattr(new, name, both)
    names, counters, events, x, Pd, q, qd, full_P = None, [], [], [], [], [], [], []
    for k in range(UKF_PERIODS):
        k_now[0] = k
        loop.step()
        names, values, last = counter_vector(old.status)
        counters.append(values)
        events.append(last)
        if k % STATE_EVERY == 0 or k == UKF_PERIODS - 1:
            x.append(old.x.copy())
            Pd.append(np.diag(old.P).copy())
            q.append(old.q.copy())
            qd.append(old.qd.copy())
        if k in FULL_P_AT:
            full_P.append(old.P.copy())
    state_at = sorted(set(range(0, UKF_PERIODS, STATE_EVERY)) | {UKF_PERIODS - 1})
    return {"order": np.array(order, dtype=np.int8),
            "period_of_call": np.array(period_of_call, dtype=np.int32),
            **{f"arg_{m}": np.array(calls[m]) for m in METHODS},
            "counter_names": np.array(names), "counters": np.array(counters, dtype=np.int64),
            "last_event": np.array(events), "state_at": np.array(state_at, dtype=np.int32),
            "x": np.array(x), "P_diag": np.array(Pd), "q": np.array(q), "qd": np.array(qd),
            "full_P_at": np.array(FULL_P_AT, dtype=np.int32), "full_P": np.array(full_P),
            "seed": np.array(UKF_SEED), "control_period_s": np.array(scenario.control_period_s)}


def stance_kinematics() -> dict:
    sys.path.insert(0, str(ROOT))
    from tests.tripod_estimator.test_step_kernels import _pitch_states, _states  # the tests' own
    old_stance = _old().stance
    out = {}
    for spread, seed in KIN_SEED.items():
        kin, c, v = _states(KIN_ROWS, np.random.default_rng(seed), spread)
        res = np.empty((KIN_ROWS, 9)), np.empty((KIN_ROWS, 9)), np.empty((KIN_ROWS, 6))
        old_stance.stance_kinematics_kernel(c, v, kin.legs, *res)
        tag = f"spread{spread:g}"
        out.update({f"{tag}_c": c, f"{tag}_v": v, f"{tag}_angles": res[0],
                    f"{tag}_rates": res[1], f"{tag}_rolling": res[2]})
        out["legs"] = kin.legs[:, :9]  # the old table: today's less its rolling radius (issue 28)
    kin, c, v = _pitch_states()
    res = np.empty((len(c), 9)), np.empty((len(c), 9)), np.empty((len(c), 6))
    old_stance.stance_kinematics_kernel(c, v, kin.legs, *res)
    out.update({"pitch_c": c, "pitch_v": v, "pitch_angles": res[0], "pitch_rates": res[1],
                "pitch_rolling": res[2]})
    return out


def sensor_samples() -> dict:
    from tripod_description import ACTUATED
    from tripod_scenario import SensorSpec, load_scenario
    from tripod_sim.simulation import SimConfig, Simulation
    sim = Simulation(SimConfig(seed=SENSOR_SEED, lock_step=True),
                     SensorSpec.from_yaml(CONFIG / "noise.yaml"),
                     load_scenario(CONFIG / "scenario.yaml"))
    p = sim.plant
    q, qd = p.q, p.qd
    imu_truth = sim.sensors.imu_truth(p)
    m = sim.sample()
    assert m.encoders is not None and m.imu is not None and m.base_pose is not None
    return {"seed": np.array(SENSOR_SEED),
            "encoder_noise": m.encoders - np.r_[q[ACTUATED], qd[ACTUATED]],
            "imu_quaternion": m.imu[:4], "imu_true_quaternion": imu_truth[:4],
            "imu_rate_noise": m.imu[4:10] - imu_truth[4:10],
            "pose_position_noise": m.base_pose[:3] - q[:3], "pose_quaternion": m.base_pose[3:]}


MAKERS = {"stance_ukf_v0": stance_ukf, "stance_kinematics_v0": stance_kinematics,
          "sensor_samples": sensor_samples}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    ap.add_argument("--only", nargs="*", choices=sorted(MAKERS), default=sorted(MAKERS))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for name in a.only:
        data = MAKERS[name]()
        path = a.out / f"{name}.npz"
        np.savez_compressed(path, **data)
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: "
              f"{path.stat().st_size / 1e3:.0f} kB, {sorted(data)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
