"""Controller.compute and its parts, this tree beside a baseline revision, in the same run.

Usage: .venv/bin/python bench/controller_cost.py [--baseline 51be05b] [--seconds 1.0]
       [--delay 2] [--repeats 5] [--write-results]

The baseline's tripod_description and tripod_controller are taken from git
(bench/baseline.py) under the names baseline_tripod_description and baseline_tripod_controller,
so both implementations run in one process, call by call interleaved (the machine's load
falls on both alike). 51be05b is the tree before issue 24's work on the controller.

States: the true states of a lock-step ClosedLoop run of the paper scenario (DHSMC on the
truth, config/*.yaml) of ``--seconds``. For each law (config/<law>.yaml), without delay
compensation and with ``--delay`` periods compensated, prints the CPU median per call
(time.thread_time, over ``--repeats`` passes) of:

- Controller.compute, old and new, and their ratio;
- its parts in compute's order (reference lookup, law, robot terms, inverse dynamics; with a
  delay, the prediction first), each timed alone on the same inputs;
- RobotModel.terms with the geometry (the estimator's and analysis' call),
  constrained_acceleration and RobotModel.feet_fk, the other callers' pieces;
- the largest relative difference of the torques of the two implementations (bit for bit
  where the arithmetic is unchanged; the inverse dynamics' reflections changed its order).

With ``--write-results`` the figures docs/performance.md quotes (the ranges over the laws, in
ms, and the ratios to the baseline) go to docs/results/bench/controller_cost.json.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
LAWS = ("dhsmc", "ismc", "id")
PACKAGES = ("tripod_description", "tripod_controller")
sys.path.insert(0, str(ROOT / "bench"))
import bench_results  # noqa: E402
from baseline import load_baseline  # noqa: E402


def load_old(rev: str):
    """The baseline's packages (`baseline.load_baseline`): RobotModel's package, the
    controller module and the robot model module of revision ``rev``."""
    load_baseline(rev, PACKAGES)
    return (importlib.import_module("baseline_tripod_description"),
            importlib.import_module("baseline_tripod_controller.controller"),
            importlib.import_module("baseline_tripod_description.robot_model"))


def recorded_states(seconds: float):
    from tripod_loop.closed_loop import ClosedLoop
    from tripod_scenario import SensorSpec, load_scenario
    scenario = load_scenario(CONFIG / "scenario.yaml")
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="truth", sensors=SensorSpec.from_yaml(CONFIG / "noise.yaml"))
    log = loop.run(seconds)
    loop.close()
    return scenario, np.asarray(log["t"]), np.asarray(log["q"]), np.asarray(log["qd"])


def cpu_median(fn, n: int, repeats: int, reset=None) -> float:
    """Median over repeats of the CPU per call (us) of fn(k), k = 0 .. n-1 (``reset()``, not
    timed, before each pass: the ISMC integral and the commands in flight start over)."""
    tt, runs = time.thread_time, []
    for _ in range(repeats):
        if reset is not None:
            reset()
        t0 = tt()
        for k in range(n):
            fn(k)
        runs.append((tt() - t0) / n)
    return float(np.median(runs)) * 1e6


def parts(ctrl, t, q, qd, data):
    """Callables of k for each part of compute, on its own inputs (the law's and the inverse
    dynamics' inputs computed once beforehand)."""
    n = len(t)
    ctrl.reset()
    act, taus = [], []
    for k in range(n):  # the states compute acts on, and the torques it sends
        act.append(ctrl.predictor.predict(t[k], q[k], qd[k]) if ctrl.delay_periods
                   else (q[k], qd[k]))
        taus.append(ctrl.compute(t[k], q[k], qd[k]).tau)
    t_act = t + ctrl.delay_periods * ctrl.period_s
    refs = [ctrl.reference.at(s) for s in t_act]
    ctrl.reset()
    laws = [ctrl.law.compute(t_act[k], *act[k], refs[k]) for k in range(n)]
    terms = [ctrl.robot.terms(data, *act[k], geometry=False) for k in range(n)]
    out = {}
    if ctrl.delay_periods:  # with the torques in flight that compute sent
        def predict(k):
            ctrl.predictor.predict(t[k], q[k], qd[k])
            ctrl.predictor.commanded(t[k], taus[k])
        out["delay prediction"] = predict
    out.update({
        "reference lookup": lambda k: ctrl.reference.at(t_act[k]),
        "law": lambda k: ctrl.law.compute(t_act[k], *act[k], refs[k]),
        "robot terms": lambda k: ctrl.robot.terms(data, *act[k], geometry=False),
        "inverse dynamics": lambda k: ctrl.inverse_dynamics.compute(terms[k],
                                                                    laws[k].qdd_star)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="51be05b", help="git revision of the old code")
    ap.add_argument("--seconds", type=float, default=1.0, help="recorded seconds of states")
    ap.add_argument("--delay", type=int, default=2, help="compensated delay (periods)")
    ap.add_argument("--repeats", type=int, default=5)
    bench_results.add_flag(ap)
    args = ap.parse_args(argv)
    from tripod_controller.controller import make_controller
    from tripod_description import RobotModel
    from tripod_description.robot_model import constrained_acceleration
    old_desc, old_ctrl, old_rm = load_old(args.baseline)
    scenario, t, q, qd = recorded_states(args.seconds)
    n = len(t)
    print(f"{n} recorded true states; CPU medians per call (us) over {args.repeats} "
          f"passes; old = {args.baseline}, new = this tree\n")
    robots = {"old": old_desc.RobotModel.load(mass_scale=scenario.nominal_mass_scale),
              "new": RobotModel.load(mass_scale=scenario.nominal_mass_scale)}
    makers = {"old": old_ctrl.make_controller, "new": make_controller}
    print(f"{'':40s}{'old':>10s}{'new':>10s}{'new/old':>9s}")
    row = lambda name, a, b: print(f"{name:40s}{a:10.1f}{b:10.1f}{b / a:9.2f}")  # noqa
    measured: dict[tuple, dict] = {}  # (delay, law) -> {"old", "new", "prediction"} us
    for delay in (0, args.delay):
        sc = replace(scenario, command_delay_periods=delay)
        for law in LAWS:
            ctrls = {v: makers[v](law, robots[v], sc, CONFIG / f"{law}.yaml")
                     for v in ("old", "new")}
            dtau = 0.0
            for c in ctrls.values():
                c.reset()
            for k in range(n):  # the torques of both, and the warm-up of both
                a, b = (ctrls[v].compute(t[k], q[k], qd[k]).tau for v in ("old", "new"))
                dtau = max(dtau, float(np.max(np.abs(a - b)) / np.max(np.abs(a))))
            cost = {}
            for v, c in ctrls.items():
                cost[v] = cpu_median(lambda k, c=c: c.compute(t[k], q[k], qd[k]), n,
                                     args.repeats, reset=c.reset)
            row(f"{law} compute, delay {delay}", cost["old"], cost["new"])
            measured[delay, law] = dict(cost)
            split = {v: parts(ctrls[v], t, q, qd, robots[v].make_data())
                     for v in ("old", "new")}
            for name in split["new"]:
                part = [cpu_median(split[v][name], n, args.repeats, reset=ctrls[v].reset)
                        for v in ("old", "new")]
                row(f"  {name}", *part)
                if name == "delay prediction":
                    measured[delay, law]["prediction"] = part[1]
            print(f"  torques: largest relative difference {dtau:.1e}")
    print("\nthe other callers' pieces")
    data = {v: robots[v].make_data() for v in robots}
    row("RobotModel.terms (with geometry)",
        *(cpu_median(lambda k, v=v: robots[v].terms(data[v], q[k], qd[k]), n,
                     args.repeats) for v in ("old", "new")))
    terms = [robots["new"].terms(data["new"], q[k], qd[k]) for k in range(n)]
    force = np.zeros(18)
    row("constrained_acceleration",
        *(cpu_median(lambda k, f=f: f(terms[k], force), n, args.repeats)
          for f in (old_rm.constrained_acceleration, constrained_acceleration)))
    row("RobotModel.feet_fk", *(cpu_median(lambda k, v=v: robots[v].feet_fk(q[k]), n,
                                            args.repeats) for v in ("old", "new")))
    if args.write_results:
        bench_results.write_results(
            "controller_cost", figures(measured, args.delay),
            command=".venv/bin/python bench/controller_cost.py --write-results "
            f"--baseline {args.baseline} --seconds {args.seconds:g} --delay {args.delay}",
            baseline={f"{law}.delay{d}.old_us": round(m["old"], 2)
                      for (d, law), m in measured.items()},
            provenance=f"bench/controller_cost.py: CPU medians per call (thread_time) over "
            f"{args.repeats} passes, this tree beside {args.baseline} in the same process")
    return 0


def _span(values) -> list[float]:
    """[min, max] in ms of CPU medians given in us, to the microsecond."""
    return [round(min(values) / 1e3, 3), round(max(values) / 1e3, 3)]


def figures(measured: dict, delay: int) -> dict:
    """docs/performance.md's figures: over the three laws, without delay and with ``delay``
    periods compensated, the new code's cost, the old one's and their ratio."""
    out: dict = {"delay_periods": delay}
    for d, name in ((0, "no_delay"), (delay, "delay")):
        ms = [m for (dd, _), m in measured.items() if dd == d]
        out[f"{name}.compute_ms"] = _span([m["new"] for m in ms])
        out[f"{name}.old_compute_ms"] = _span([m["old"] for m in ms])
        ratios = [m["new"] / m["old"] for m in ms]
        out[f"{name}.ratio"] = [round(min(ratios), 3), round(max(ratios), 3)]
    out["delay.prediction_ms"] = _span([m["prediction"] for (d, _), m in measured.items()
                                        if d == delay and "prediction" in m])
    return out


if __name__ == "__main__":
    raise SystemExit(main())
