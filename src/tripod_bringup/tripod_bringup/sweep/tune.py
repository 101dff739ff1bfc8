"""`tripod-tune PLAN.yaml --out DIR`: every law tuned with the same budget (issue 27).

Each law gets an Optuna study (SQLite, ``DIR/study.db``, one study per law, named
``tripod-tune-<law>``) of ``trials`` trials; a trial is one run of every training cell of
the plan (`tune_plan`) with the trial's gains (`tune_space`), as cells of the sweep
(`sweep.run_batches`: lock-step `ClosedLoop` runs on the Dask cluster, written to
``DIR/trials/<law>/<number>/cells/`` as they finish). The three studies advance together,
one trial each per round, so the workers always have 3 x the training cells to run.

Objective (minimised; `score`, written into each study's user attributes): the mean base x-y
RMSE (mm) over the training cells, where

- **footing is required in every cell**: each cell that loses it adds LOST_PENALTY_MM (the
  RMSE of a cut run means nothing), so a trial that loses one ranks behind every trial that
  keeps all;
- **the chattering budget**: the trial's high-frequency torque power (`torque_hf_power_nm2`,
  summed over the cells) at most the hand-tuned ISMC's over the same cells; above it the
  RMSE is multiplied by the excess (ratio 1.3: x 1.3), the declared penalty.

A trial that keeps every cell and the budget is *feasible*; the tuned gains are the best
feasible trial's (the best trial's if none is, and the report says so).

Sampler: TPE (Optuna's TPESampler, multivariate, ``startup_trials`` random trials first, no
constant liar), trial 0 of each study the law's hand-tuning rule (`Space.hand_params`).
Every trial's sampler is seeded from (plan seed, law, trial number), so a study is a
function of its seed: run again, or interrupted and resumed, it holds the same trials with
the same values. An interrupted trial stays RUNNING in the database with its parameters; the
next call runs it again with them (its finished cells are read back, not rerun).

Then the tuned gains go to ``--tuned-dir`` (default DIR/tuned) as parameter files
(``<law>.yaml``, beside links to the other files of the config directory, so that
``tripod-launch --config-dir`` and ``tripod-sweep --config-dir`` take the directory as it
is), and the hand-tuned and tuned gains of every law run the held-out and statistics cells
(``DIR/held_out/<law>-<hand|tuned>/``); `tune_report` writes DIR/report.md and its figures.

The engine is no node: no rclpy here.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from tripod_bringup.sweep.grid import SweepBase, run_cell
from tripod_bringup.sweep.run import (
    Batch,
    SweepError,
    add_cluster_arguments,
    check_cluster_arguments,
    local_cluster,
    run_batches,
)
from tripod_bringup.sweep.tune_plan import TunePlan, load_plan, scenario_key
from tripod_bringup.sweep.tune_space import RULES, Space, spaces
from tripod_controller.laws import CONTROLLERS, load_law_params
from tripod_runtime.version import add_version_argument

STUDY_DB = "study.db"
LOST_PENALTY_MM = 100.0  # per cell that lost its footing: more than any kept cell's RMSE
BUDGET_LAW = "ismc"      # the chattering budget: the hand-tuned ISMC's power
OTHER_CONFIG_FILES = ("scenario.yaml", "noise.yaml", "estimator.yaml")

OBJECTIVE = (
    "minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the "
    "mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if "
    "none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded "
    "torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's "
    "on the same cells")
CONSTRAINTS = (
    "footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 "
    "(above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains "
    "are the best feasible trial's")
SAMPLER = ("TPE (optuna.samplers.TPESampler: multivariate=True, constant_liar=False, "
           "n_startup_trials = the plan's startup_trials), seeded per trial from (plan seed, "
           "law, trial number); trial 0 = the law's hand-tuning rule (enqueued)")


class TuneError(RuntimeError):
    """A tuning that cannot go on: another plan's study in DIR, cells that failed."""


def storage_url(out: Path) -> str:
    return f"sqlite:///{Path(out).resolve() / STUDY_DB}"


def study_name(law: str) -> str:
    return f"tripod-tune-{law}"


# ---- the objective --------------------------------------------------------------------------

def chattering_budget(results: dict[str, dict]) -> dict[str, float]:
    """scenario key -> the hand-tuned ISMC's torque_hf_power_nm2 on each training cell it
    kept (``results``: its cells' results by key)."""
    return {scenario_key_of(r): r["metrics"]["torque_hf_power_nm2"] for r in results.values()
            if r["metrics"]["kept_footing"] and r["metrics"].get("torque_hf_power_nm2")
            is not None}


def scenario_key_of(result: dict) -> str:
    return result["key"].split("-", 1)[1]


def score(results: dict[str, dict], budget: dict[str, float]) -> dict:
    """The objective of one law's gains on a set of cells (their results by key): J and its
    parts, per cell RMSE, HF power and footing (JSON-safe)."""
    per = {}
    for r in results.values():
        m = r["metrics"]
        per[scenario_key_of(r)] = {"kept": bool(m["kept_footing"]),
                                   "rmse_mm": m.get("base_xy_rmse_mm"),
                                   "hf_nm2": m.get("torque_hf_power_nm2"),
                                   "tv": m.get("torque_tv_per_s"), "lost": r["lost"],
                                   "cpu_s": r.get("cpu_s")}
    kept = [k for k, c in per.items() if c["kept"]]
    lost = sorted(k for k, c in per.items() if not c["kept"])
    rmse = float(np.mean([per[k]["rmse_mm"] for k in kept])) if kept else math.nan
    common = [k for k in kept if k in budget and per[k]["hf_nm2"] is not None]
    spent = sum(per[k]["hf_nm2"] for k in common)
    allowed = sum(budget[k] for k in common)
    ratio = spent / allowed if common and allowed > 0 else math.nan
    r_kept = rmse * max(1.0, ratio) if kept and math.isfinite(ratio) else \
        rmse if kept else LOST_PENALTY_MM
    J = r_kept + LOST_PENALTY_MM * len(lost)
    return {"objective": J, "rmse_mean_mm": _safe(rmse), "hf_ratio": _safe(ratio),
            "n_lost": len(lost), "lost": lost, "n_cells": len(per),
            "feasible": not lost and math.isfinite(ratio) and ratio <= 1.0,
            "cells": per}


def _safe(x: float):
    return None if x is None or not math.isfinite(x) else float(x)


# ---- the studies ----------------------------------------------------------------------------

def _optuna():
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def sampler_for(plan: TunePlan, law: str, number: int):
    """The TPE sampler of trial ``number`` of ``law``'s study: seeded from (plan seed, law,
    number), so trial n is the same whatever happened to the process before it."""
    optuna = _optuna()
    seed = int(np.random.SeedSequence([plan.seed, CONTROLLERS.index(law), number])
               .generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=plan.startup_trials,
                                      multivariate=True, constant_liar=False)


def open_study(out: Path, law: str, plan: TunePlan, space: Space, budget: dict[str, float],
               base_digest: str):
    """The law's study in DIR/study.db, created with its declaration in the user attributes
    (objective, constraints, sampler, parametrisation, training cells, budget), or loaded;
    a study of another plan (training cells, seed, scenario, gains' base) is refused."""
    optuna = _optuna()
    study = optuna.create_study(storage=storage_url(out), study_name=study_name(law),
                                direction="minimize", load_if_exists=True,
                                sampler=sampler_for(plan, law, 0))
    attrs = study.user_attrs
    ident = {"plan_digest": plan.digest, "base_digest": base_digest}
    if attrs:
        old = {k: attrs.get(k) for k in ident}
        if old != ident:
            raise TuneError(f"{out / STUDY_DB}: study {study_name(law)} was made for another "
                            f"plan or base ({old}, this run {ident}); use another --out")
        return study
    declared = {
        **ident, "law": law, "objective": OBJECTIVE, "constraints": CONSTRAINTS,
        "sampler": SAMPLER, "seed": plan.seed, "startup_trials": plan.startup_trials,
        "lost_penalty_mm": LOST_PENALTY_MM, "budget_law": BUDGET_LAW,
        "chattering_budget_nm2": budget, "parametrisation": RULES[law],
        "space": space.as_dict(),
        "training_cells": [c.key for c in plan.cells_for(plan.training, law)]}
    for k, v in declared.items():
        study.set_user_attr(k, v)
    study.enqueue_trial(space.hand_params())  # trial 0: the hand-tuning rule, every law
    return study


def _next_trial(study, plan: TunePlan, law: str, space: Space):
    """(trial, params): an interrupted trial (left RUNNING) with its own parameters, else a
    new one from the seeded sampler. Sequential: trial n is the n-th of the study."""
    optuna = _optuna()
    from optuna.trial import TrialState
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == TrialState.RUNNING]
    if running:
        ft = min(running, key=lambda t: t.number)
        study.sampler = sampler_for(plan, law, ft.number)
        trial = optuna.trial.Trial(study, ft._trial_id)
    else:
        waiting = [t.number for t in trials if t.state == TrialState.WAITING]
        number = min(waiting) if waiting else len(trials)
        study.sampler = sampler_for(plan, law, number)
        trial = study.ask()
        if trial.number != number:
            raise TuneError(f"{study_name(law)}: expected trial {number}, got {trial.number} "
                            "(another process on the same study?)")
    return trial, space.suggest(trial)


def completed(study) -> list:
    from optuna.trial import TrialState
    return [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


def best_trial(study, trials: int | None = None):
    """(the best feasible COMPLETE trial, True), else (the lowest J's, False); None if none.
    ``trials``: only the first that many COMPLETE trials (the budget every law gets: a study
    interrupted one trial ahead of the others is not judged on more)."""
    done = sorted(completed(study), key=lambda t: t.number)[:trials]
    if not done:
        return None, False
    feasible = [t for t in done if t.user_attrs.get("feasible")]
    pool = feasible or done
    return min(pool, key=lambda t: (t.value, t.number)), bool(feasible)


def trial_dir(out: Path, law: str, number: int) -> Path:
    return Path(out) / "trials" / law / f"{number:04d}"


def run_baseline(plan: TunePlan, base: SweepBase, out: Path, *, client, laws, cell_fn,
                 echo) -> dict[str, dict]:
    """Every law's hand-tuned gains (the base's) on the training cells, in DIR/baseline/:
    the chattering budget (ISMC's) and the 'before' of the report. law -> results."""
    batches = [Batch(plan.grid(plan.training, law), base, Path(out) / "baseline" / law)
               for law in laws]
    outcomes = run_batches(batches, client=client, cell_fn=cell_fn, echo=echo,
                           prog="tripod-tune")
    _raise_failed(outcomes)
    return {law: o.results for law, o in zip(laws, outcomes)}


def _raise_failed(outcomes) -> None:
    failed = {k: v for o in outcomes for k, v in o.failed.items()}
    if failed:
        raise TuneError(f"{len(failed)} cell(s) failed (the same command retries them): "
                        + "; ".join(f"{k}: {v}" for k, v in list(failed.items())[:3]))


def run_studies(plan: TunePlan, base: SweepBase, out: Path, *, client, laws,
                spaces_: dict[str, Space], budget: dict[str, float], trials: int,
                cell_fn=run_cell, echo: Callable[[str], None] = print,
                on_round: Callable[[int], None] | None = None) -> dict:
    """Advance every law's study to ``trials`` COMPLETE trials, one trial per law per round;
    returns law -> study. Only training cells are ever run here. ``on_round(n)`` after each
    round (a test interrupts there)."""
    studies = {law: open_study(out, law, plan, spaces_[law], budget, base.digest)
               for law in laws}
    rounds = 0
    while True:
        todo = [law for law in laws if len(completed(studies[law])) < trials]
        if not todo:
            return studies
        picked = {law: _next_trial(studies[law], plan, law, spaces_[law]) for law in todo}
        batches = []
        for law in todo:
            trial, params = picked[law]
            cfg = spaces_[law].config(params)
            batches.append(Batch(plan.grid(plan.training, law), base.with_law_params(law, cfg),
                                 trial_dir(out, law, trial.number)))
        outcomes = run_batches(batches, client=client, cell_fn=cell_fn, echo=lambda s: None,
                               prog="tripod-tune")
        _raise_failed(outcomes)
        for law, outcome in zip(todo, outcomes):
            trial, params = picked[law]
            s = score(outcome.results, budget)
            for k in ("rmse_mean_mm", "hf_ratio", "n_lost", "lost", "feasible"):
                trial.set_user_attr(k, s[k])
            trial.set_user_attr("cells", {k: {"kept": c["kept"], "rmse_mm": c["rmse_mm"],
                                              "hf_nm2": c["hf_nm2"]}
                                          for k, c in s["cells"].items()})
            trial.set_user_attr("cpu_s", sum(c["cpu_s"] or 0.0 for c in s["cells"].values()))
            studies[law].tell(trial.number, s["objective"])
            best, feasible = best_trial(studies[law])
            echo(f"[tripod-tune] {law} trial {trial.number + 1}/{trials}: J {s['objective']:.3f}"
                 f" (RMSE {_fmt(s['rmse_mean_mm'])} mm, chattering {_fmt(s['hf_ratio'])}x "
                 f"budget, {s['n_lost']} lost{', feasible' if s['feasible'] else ''}); best "
                 f"{best.value:.3f} (trial {best.number}"
                 f"{'' if feasible else ', none feasible yet'})")
        rounds += 1
        if on_round is not None:
            on_round(rounds)


def _fmt(x) -> str:
    return "–" if x is None else f"{x:.2f}"


# ---- the tuned files ------------------------------------------------------------------------

def write_tuned(tuned_dir: Path, config_dir: Path, law: str, cfg, *, header: list[str]) -> Path:
    """``tuned_dir/<law>.yaml`` (the controller_node file of config/<law>.yaml's shape,
    exact floats), and links to config_dir's other files where tuned_dir has none, so that
    the directory is a whole config set (tripod-launch / tripod-sweep --config-dir)."""
    tuned_dir = Path(tuned_dir)
    tuned_dir.mkdir(parents=True, exist_ok=True)
    link_config_set(tuned_dir, config_dir)
    lines = [f"# {h}" if h else "#" for h in header]
    lines += ["/**/controller_node:  # in any namespace (tripod-launch --namespace)",
              "  ros__parameters:", f"    controller: {law}"]
    for name in cfg.__dataclass_fields__:
        v = getattr(cfg, name)
        if isinstance(v, np.ndarray):
            lines.append(f"    {name}: [" + ", ".join(repr(float(x)) for x in v) + "]")
        else:
            lines.append(f"    {name}: {int(v)}")
    path = tuned_dir / f"{law}.yaml"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
    back = load_law_params(path, controller=law)  # what every reader will get
    for name in cfg.__dataclass_fields__:
        if not np.array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(cfg, name))):
            raise TuneError(f"{path}: {name} does not read back as written")
    return path


def link_config_set(tuned_dir: Path, config_dir: Path) -> None:
    """Relative links in tuned_dir to config_dir's scenario, noise, estimator and law files
    that tuned_dir lacks (a law not tuned keeps its shipped gains)."""
    for name in (*OTHER_CONFIG_FILES, *(f"{law}.yaml" for law in CONTROLLERS)):
        link = Path(tuned_dir) / name
        if link.exists() or link.is_symlink():
            continue
        target = Path(config_dir).resolve() / name
        link.symlink_to(os.path.relpath(target, Path(tuned_dir).resolve()))


def tuned_header(law: str, trial, feasible: bool, plan: TunePlan, eps_info: dict, *,
                 trials: int) -> list[str]:
    p = trial.params
    rows = ", ".join(f"{k} = {p[k]:.6g}" if isinstance(p[k], float) else f"{k} = {p[k]}"
                     for k in p)
    kappa = p.get("kappa")
    lines = [
        f"{law.upper()} gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), "
        f"plan digest {plan.digest}:",
        f"trial {trial.number} of study {study_name(law)} ({trials} trials, seed "
        f"{plan.seed}), objective J = {trial.value:.4f}"
        + ("" if feasible else " (NO trial met the constraints: the best J is given)") + ".",
        f"Searched parameters: {rows}.",
        f"Rule: {RULES[law]}; every array below follows from them exactly.",
        f"Objective: {OBJECTIVE}.",
        f"Constraints: {CONSTRAINTS}.",
        "Training cells (the study saw only these): "
        + ", ".join(scenario_key(c) for c in plan.training) + ".",
    ]
    if kappa is not None:
        joints = ", ".join(eps_info["joints"])
        lines += [
            "Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the",
            f"acceleration a disturbance of {eps_info['torque_nm']:g} N m gives each coordinate"
            f" on the nominal plant, enveloped over {joints}",
            "and the stance configurations of the scenario; the switching gain is kappa x eps,",
            f"so eq. 8 holds for a disturbance up to {kappa:.3g} x {eps_info['torque_nm']:g} = "
            f"{kappa * eps_info['torque_nm']:.3g} N m on any leg joint (a plant of mass m",
            "scales eps by about 1/m). For another joint or size: python -m",
            "tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.",
        ]
    return lines + ["Arrays: one value per coordinate in COORDINATES order (base x y z roll "
                    "pitch yaw, legs 1-3", "hip_yaw hip_pitch knee, arm 1 2 3)."]


# ---- the judgement ----------------------------------------------------------------------------

def run_evaluation(plan: TunePlan, hand: SweepBase, tuned: SweepBase, out: Path, *, client,
                   laws, cell_fn, echo) -> dict[tuple[str, str], dict]:
    """The held-out and statistics cells with the hand-tuned and the tuned gains of every
    law in ``laws`` (and the hand-tuned ISMC's, the chattering reference, in any case):
    (law, "hand" | "tuned") -> results by key."""
    pairs = [(law, which) for law in laws for which in ("hand", "tuned")]
    if (BUDGET_LAW, "hand") not in pairs:
        pairs.append((BUDGET_LAW, "hand"))
    batches = [Batch(plan.grid(plan.evaluation, law), hand if which == "hand" else tuned,
                     Path(out) / "held_out" / f"{law}-{which}") for law, which in pairs]
    outcomes = run_batches(batches, client=client, cell_fn=cell_fn, echo=echo,
                           prog="tripod-tune")
    _raise_failed(outcomes)
    return {n: o.results for n, o in zip(pairs, outcomes)}


def tune(plan: TunePlan, config_dir, out, *, client, laws=CONTROLLERS, trials=None,
         tuned_dir=None, cell_fn=run_cell, echo: Callable[[str], None] = print,
         evaluate: bool = True, on_round=None) -> dict:
    """The whole tuning: baseline, studies, tuned files, held-out evaluation, report.
    Returns the report's findings (tune_report.write_report)."""
    import tripod_bringup.sweep.tune_report as tune_report
    from tripod_controller.gain_condition import LEG_JOINTS, epsilon, peak_torque_nm
    from tripod_description import RobotModel
    out, config_dir = Path(out), Path(config_dir)
    out.mkdir(parents=True, exist_ok=True)
    tuned_dir = Path(tuned_dir) if tuned_dir is not None else out / "tuned"
    trials = plan.trials if trials is None else trials
    base = SweepBase.from_config_dir(config_dir, plan.scenario_overrides)
    t0, cpu0 = time.monotonic(), time.process_time()
    # (1) eq. 8's eps and the spaces
    torque = peak_torque_nm(base.scenario)
    eps = epsilon(base.scenario, LEG_JOINTS, torque_nm=torque)
    eps_info = {"joints": list(LEG_JOINTS), "torque_nm": torque,
                "envelope": eps.envelope.tolist()}
    limits = RobotModel.load().torque_limits[:9]
    sp = spaces(control_period_s=base.scenario.control_period_s, eps=eps.envelope,
                torque_nm=torque, leg_torque_limits_nm=limits)
    # (2) the hand-tuned gains on the training cells: the budget and the "before"
    need = list(dict.fromkeys([*laws, BUDGET_LAW]))
    baseline = run_baseline(plan, base, out, client=client, laws=need, cell_fn=cell_fn,
                            echo=echo)
    budget = chattering_budget(baseline[BUDGET_LAW])
    # (3) the studies: training cells only
    studies = run_studies(plan, base, out, client=client, laws=laws, spaces_=sp, budget=budget,
                          trials=trials, cell_fn=cell_fn, echo=echo, on_round=on_round)
    # (4) the tuned files, read back by every later step
    best = {}
    for law in laws:
        trial, feasible = best_trial(studies[law], trials)
        cfg = sp[law].config(trial.params)
        write_tuned(tuned_dir, config_dir, law, cfg,
                    header=tuned_header(law, trial, feasible, plan, eps_info, trials=trials))
        best[law] = {"trial": trial.number, "feasible": feasible, "objective": trial.value,
                     "params": dict(trial.params)}
    link_config_set(tuned_dir, config_dir)
    (out / "tune.json").write_text(json.dumps({
        "plan_digest": plan.digest, "base_digest": base.digest, "trials": trials,
        "laws": list(laws), "best": best, "chattering_budget_nm2": budget, "eps": eps_info,
        "tuned_dir": str(tuned_dir)}, indent=1) + "\n")
    evaluation = {}
    if evaluate:
        tuned_base = SweepBase.from_config_dir(tuned_dir, plan.scenario_overrides)
        evaluation = run_evaluation(plan, base, tuned_base, out, client=client, laws=laws,
                                    cell_fn=cell_fn, echo=echo)
    timing = {"wall_s": time.monotonic() - t0, "client_cpu_s": time.process_time() - cpu0}
    return tune_report.write_report(out, plan=plan, laws=laws, spaces_=sp, studies=studies,
                                    best=best, baseline=baseline, budget=budget,
                                    evaluation=evaluation, eps_info=eps_info,
                                    tuned_dir=tuned_dir, timing=timing)


# ---- the command line ------------------------------------------------------------------------

def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="tripod-tune", description=__doc__.splitlines()[0])
    add_version_argument(ap)
    ap.add_argument("plan", help="the tuning plan (see config/tune.yaml)")
    ap.add_argument("--out", required=True,
                    help="output directory: study.db, the cells, report.md (resumes it)")
    ap.add_argument("--law", action="append", choices=CONTROLLERS, default=None,
                    help="tune this law (repeat; default: all three)")
    ap.add_argument("--trials", type=int, default=None,
                    help="trials per law (default: the plan's; the same for every law)")
    ap.add_argument("--tuned-dir", default=None,
                    help="where the tuned parameter files go (default: OUT/tuned)")
    add_cluster_arguments(ap, config_what="the hand-tuned parameter files")
    ap.add_argument("--no-held-out", action="store_true",
                    help="tune and write the files only; no held-out evaluation")
    opts = ap.parse_args(argv)
    check_cluster_arguments(ap, opts)
    if opts.trials is not None and opts.trials < 1:
        ap.error(f"--trials must be >= 1, got {opts.trials}")
    return opts


def main(argv=None) -> int:
    opts = parse_args(argv)
    laws = tuple(c for c in CONTROLLERS if c in (opts.law or CONTROLLERS))
    try:
        plan = load_plan(opts.plan)
        SweepBase.from_config_dir(opts.config_dir, plan.scenario_overrides)  # fail early
    except (OSError, ValueError) as exc:
        print(f"tripod-tune: {exc}", file=sys.stderr)
        return 2
    from distributed import Client
    cluster = client = None
    out = Path(opts.out)
    try:
        if opts.scheduler:
            client = Client(opts.scheduler)
        else:
            cluster = local_cluster(opts.workers or os.cpu_count() or 1)
            client = Client(cluster)
        findings = tune(plan, opts.config_dir, out, client=client, laws=laws,
                        trials=opts.trials, tuned_dir=opts.tuned_dir,
                        evaluate=not opts.no_held_out)
    except (TuneError, SweepError) as exc:
        print(f"tripod-tune: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, SweepError) else 1
    except KeyboardInterrupt:
        print(f"\n[tripod-tune] interrupted: the studies are in {out / STUDY_DB}, the cells "
              f"in {out}; the same command resumes", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    print(f"[tripod-tune] {out / 'report.md'}; tuned files in {findings['tuned_dir']}")
    if findings.get("answer"):
        print(f"[tripod-tune] {findings['answer']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
