"""What `tripod-tune` shows: DIR/report.md, DIR/summary.json and the figures (issue 27, item 3).

Pure (no rclpy; matplotlib with the Agg backend). In: the plan, the finished studies, the
hand-tuned gains' results on the training cells (the baseline) and every law's hand-tuned
and tuned results on the held-out and statistics cells. Out:

- the setup: budget, sampler, parametrisation with its bounds, objective and constraints;
- per law, the hand-tuned and the tuned scores on the training and the held-out cells, the
  ranking of the laws before and after, per held-out cell what each got;
- the headline ratios of the README over the statistics seeds, with min-max and a 95 %
  interval of the mean (Student's t), for the hand-tuned and the tuned gains;
- the answer, computed from the numbers: does DHSMC still beat ISMC and ID when each law
  gets the same tuning effort?
- figures: ``tune_convergence.png`` (best J so far per trial), ``tune_held_out.png`` (base
  RMSE per held-out cell, hand-tuned vs tuned), ``tune_seeds.png`` (the ratios per seed).
"""
from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import numpy as np

from tripod_bringup.sweep.tune_plan import scenario_key

LAW_LABEL = {"dhsmc": "DHSMC", "ismc": "ISMC", "id": "ID"}
LAW_COLOUR = {"dhsmc": "tab:blue", "ismc": "tab:orange", "id": "tab:green"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _f(x, nd=2) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def spread(values) -> dict:
    """n, median, min, max, mean and the 95 % interval of the mean (Student's t) of
    ``values``; nan where undefined (n < 2 for the interval)."""
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    out = {"n": len(v), "median": math.nan, "min": math.nan, "max": math.nan,
           "mean": math.nan, "ci95": (math.nan, math.nan)}
    if not v:
        return out
    out.update(median=statistics.median(v), min=min(v), max=max(v), mean=statistics.fmean(v))
    if len(v) > 1:
        from scipy.stats import t
        half = t.ppf(0.975, len(v) - 1) * statistics.stdev(v) / math.sqrt(len(v))
        out["ci95"] = (out["mean"] - half, out["mean"] + half)
    return out


def spread_text(s: dict, nd=2) -> str:
    if not s["n"]:
        return "–"
    lo, hi = s["ci95"]
    return (f"{s['mean']:.{nd}f} (95 % CI {_f(lo, nd)}–{_f(hi, nd)}; min–max "
            f"{s['min']:.{nd}f}–{s['max']:.{nd}f}; n = {s['n']})")


def _by_scenario(results: dict) -> dict:
    return {r["key"].split("-", 1)[1]: r for r in results.values()}


def seed_ratios(evaluation: dict, plan, which: str) -> dict:
    """Per statistics seed, the README's headline ratios for one set of gains ("hand" |
    "tuned"): DHSMC/ID and DHSMC/ISMC base RMSE (UKF), and each law's UKF/raw torque total
    variation and HF power (the UKF's chattering cut). A seed counts only where both cells
    kept their footing; name -> {"values": {seed: ratio}, "dropped": [seeds]}."""
    seeds = sorted({c.seed for c in plan.statistics})
    out = {}

    def metric(law, est, m, seed):
        res = evaluation.get((law, which))
        if res is None:
            return None, False
        r = _by_scenario(res).get(_stat_key(plan, est, seed))
        if r is None:
            return None, False
        return r["metrics"].get(m), bool(r["metrics"]["kept_footing"])

    def ratio(name, a, b):
        vals, dropped = {}, []
        for s in seeds:
            x, kx = metric(*a, s)
            y, ky = metric(*b, s)
            if x is None or y is None:
                continue
            if kx and ky and y > 0:
                vals[s] = x / y
            else:
                dropped.append(s)
        if vals or dropped:
            out[name] = {"values": vals, "dropped": dropped}

    for other in ("id", "ismc"):
        ratio(f"dhsmc_over_{other}_rmse", ("dhsmc", "ukf", "base_xy_rmse_mm"),
              (other, "ukf", "base_xy_rmse_mm"))
    for law in ("dhsmc", "ismc", "id"):
        ratio(f"{law}_ukf_over_raw_tv", (law, "ukf", "torque_tv_per_s"),
              (law, "raw", "torque_tv_per_s"))
        ratio(f"{law}_ukf_over_raw_hf", (law, "ukf", "torque_hf_power_nm2"),
              (law, "raw", "torque_hf_power_nm2"))
    return out


def _stat_key(plan, est, seed) -> str:
    for c in plan.statistics:
        if c.estimator == est and c.seed == seed:
            return scenario_key(c)
    return ""


RATIO_WORDS = {
    "dhsmc_over_id_rmse": "DHSMC / ID, base x-y RMSE (UKF)",
    "dhsmc_over_ismc_rmse": "DHSMC / ISMC, base x-y RMSE (UKF)",
    "dhsmc_ukf_over_raw_tv": "the UKF's chattering cut, DHSMC: torque TV UKF / raw",
    "ismc_ukf_over_raw_tv": "the UKF's chattering cut, ISMC: torque TV UKF / raw",
    "id_ukf_over_raw_tv": "the UKF's chattering cut, ID: torque TV UKF / raw",
    "dhsmc_ukf_over_raw_hf": "the UKF's chattering cut, DHSMC: HF torque power UKF / raw",
    "ismc_ukf_over_raw_hf": "the UKF's chattering cut, ISMC: HF torque power UKF / raw",
    "id_ukf_over_raw_hf": "the UKF's chattering cut, ID: HF torque power UKF / raw",
}


def _ranking(scores: dict) -> list[str]:
    return sorted(scores, key=lambda law: (scores[law]["objective"], law))


def answer(tuned_ho: dict, tuned_cells: dict, stats_tuned: dict, trials: int) -> str:
    """The plain answer, from the tuned laws' held-out scores and cells."""
    if "dhsmc" not in tuned_ho or len(tuned_ho) < 2:
        return ""
    others = [law for law in ("ismc", "id") if law in tuned_ho]
    rank = _ranking(tuned_ho)
    first = rank[0]
    d = tuned_ho["dhsmc"]
    parts = []
    for o in others:
        common = [k for k in tuned_cells["dhsmc"] if k in tuned_cells[o]
                  and tuned_cells["dhsmc"][k]["kept"] and tuned_cells[o][k]["kept"]]
        wins = sum(tuned_cells["dhsmc"][k]["rmse_mm"] < tuned_cells[o][k]["rmse_mm"]
                   for k in common)
        parts.append(f"against {LAW_LABEL[o]}: held-out J {d['objective']:.3f} vs "
                     f"{tuned_ho[o]['objective']:.3f}, cells lost {d['n_lost']} vs "
                     f"{tuned_ho[o]['n_lost']}, lower base RMSE in {wins} of the {len(common)} "
                     "held-out cells both kept")
    seeds = stats_tuned.get("dhsmc_over_ismc_rmse")
    seed_words = ""
    if seeds and seeds["values"]:
        s = spread(seeds["values"].values())
        lo, hi = s["ci95"]
        where = "below 1" if hi < 1 else "above 1" if lo > 1 else "straddling 1"
        seed_words = (f" On the {s['n']} statistics seeds tuned DHSMC/ISMC is {s['mean']:.2f} "
                      f"(95 % CI {_f(lo)}–{_f(hi)}, {where}).")
    beats = all(tuned_ho["dhsmc"]["objective"] < tuned_ho[o]["objective"] for o in others)
    verdict = ("Yes: with the same tuning effort" if beats else
               "No: with the same tuning effort")
    who = " and ".join(LAW_LABEL[o] for o in others)
    tail = (f" DHSMC still beats {who} on the held-out cells" if beats else
            f" DHSMC does not beat {who} on the held-out cells ({LAW_LABEL[first]} ranks "
            "first)")
    return (f"{verdict} ({trials} Optuna trials per law on the same training cells),{tail}: "
            + "; ".join(parts) + "." + seed_words)


def write_report(out, *, plan, laws, spaces_, studies, best, baseline, budget, evaluation,
                 eps_info, tuned_dir, timing) -> dict:
    """report.md, summary.json and the figures; returns the findings (numbers the report
    states, for tests and the CLI)."""
    import tripod_bringup.sweep.tune as tn
    out = Path(out)
    held = {scenario_key(c) for c in plan.held_out}
    findings = {"tuned_dir": str(tuned_dir), "laws": list(laws), "best": best}
    # (1) scores: training (hand: the baseline; tuned: the best trial) and held-out
    train = {}
    for law in laws:
        hand = tn.score(baseline[law], budget)
        t = best[law]
        ft = studies[law].trials[t["trial"]]
        train[law] = {"hand": hand, "tuned": {
            "objective": ft.value, "rmse_mean_mm": ft.user_attrs.get("rmse_mean_mm"),
            "hf_ratio": ft.user_attrs.get("hf_ratio"), "n_lost": ft.user_attrs.get("n_lost"),
            "feasible": ft.user_attrs.get("feasible"), "cells": ft.user_attrs.get("cells")},
            "trial0": _trial0(studies[law])}
    ho = {}
    if evaluation:
        ref = evaluation[(tn.BUDGET_LAW, "hand")]
        ho_budget = tn.chattering_budget({k: r for k, r in ref.items()
                                          if r["key"].split("-", 1)[1] in held})
        for law in laws:
            ho[law] = {}
            for which in ("hand", "tuned"):
                res = {k: r for k, r in evaluation[(law, which)].items()
                       if r["key"].split("-", 1)[1] in held}
                ho[law][which] = tn.score(res, ho_budget)
    findings["training"] = {law: {w: _brief(v) for w, v in train[law].items() if w != "trial0"}
                            for law in laws}
    findings["held_out"] = {law: {w: _brief(v) for w, v in ho[law].items()} for law in ho}
    stats = {w: seed_ratios(evaluation, plan, w) for w in ("hand", "tuned")} if evaluation \
        else {}
    findings["statistics"] = {w: {k: {**spread(v["values"].values()), "dropped": v["dropped"]}
                                  for k, v in r.items()} for w, r in stats.items()}
    trials = len(tn.completed(studies[laws[0]]))
    ans = answer({law: ho[law]["tuned"] for law in ho},
                 {law: ho[law]["tuned"]["cells"] for law in ho},
                 stats.get("tuned", {}), trials) if ho else ""
    findings["answer"] = ans
    if ho:
        findings["ranking"] = {"hand": _ranking({law: ho[law]["hand"] for law in ho}),
                               "tuned": _ranking({law: ho[law]["tuned"] for law in ho})}
    # (2) figures
    figs = []
    figure_convergence(studies, out / "tune_convergence.png")
    figs.append("![best objective so far per trial](tune_convergence.png)")
    if ho:
        figure_held_out(plan, ho, out / "tune_held_out.png")
        figs.append("![held-out cells: hand-tuned vs tuned](tune_held_out.png)")
    if stats and any(stats.values()):
        figure_seeds(stats, out / "tune_seeds.png")
        figs.append("![headline ratios per seed](tune_seeds.png)")
    # (3) the text
    md = ["# Fair tuning (tripod-tune, issue 27)", ""]
    if ans:
        md += ["**The answer.** " + ans, ""]
    md += _setup_md(plan, laws, spaces_, studies, budget, eps_info, trials)
    md += _scores_md(laws, train, ho, best)
    if ho:
        md += _held_out_md(plan, ho, findings["ranking"])
    if stats:
        md += _stats_md(stats, plan)
    md += _gains_md(laws, best, tuned_dir)
    md += _timing_md(out, timing, trials, laws, plan)
    md += ["## Figures", "", *figs, ""]
    (out / "report.md").write_text("\n".join(md) + "\n")
    (out / "summary.json").write_text(json.dumps(_jsonable(findings), indent=1,
                                                 allow_nan=False) + "\n")
    return findings


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def _brief(s: dict) -> dict:
    return {k: s.get(k) for k in ("objective", "rmse_mean_mm", "hf_ratio", "n_lost",
                                  "feasible")}


def _trial0(study) -> dict:
    t = study.trials[0] if study.trials else None
    if t is None or t.value is None:
        return {}
    return {"objective": t.value, "rmse_mean_mm": t.user_attrs.get("rmse_mean_mm"),
            "hf_ratio": t.user_attrs.get("hf_ratio"), "n_lost": t.user_attrs.get("n_lost")}


def _setup_md(plan, laws, spaces_, studies, budget, eps_info, trials) -> list[str]:
    import tripod_bringup.sweep.tune as tn
    md = ["## Setup", "",
          f"- **Budget**: {trials} trials per law (the same for every law), each trial one "
          f"run of the {len(plan.training)} training cells; sampler: {tn.SAMPLER}; plan seed "
          f"{plan.seed}. Studies in `study.db` (SQLite): `optuna-dashboard "
          "sqlite:///DIR/study.db` shows them (`pip install optuna-dashboard`).",
          f"- **Objective**: {tn.OBJECTIVE}.",
          f"- **Constraints**: {tn.CONSTRAINTS}. The chattering budget is the hand-tuned "
          f"ISMC's HF torque power on {len(budget)} training cells it kept "
          f"(sum {sum(budget.values()):.3g} (N m)²).",
          f"- **Eq. 8's ε** (the switching gains' scale): the envelope over "
          f"{', '.join(eps_info['joints'])} of the acceleration a {eps_info['torque_nm']:g} "
          "N m disturbance gives each coordinate (tripod_controller.gain_condition).", "",
          "Parametrisation (rules; every one of the 18 coordinates follows from them):", ""]
    md += [f"- {LAW_LABEL[law]}: {tn.RULES[law]}." for law in laws]
    md += ["", "| law | parameter | bounds | hand rule | unit | bounds from |",
           "|---|---|---|---|---|---|"]
    for law in laws:
        md += spaces_[law].describe()
    md += ["", "Training cells (the only cells a study ever ran):", ""]
    md += [f"- `{scenario_key(c)}` ({plan.blocks[scenario_key(c)]})" for c in plan.training]
    md += ["", "Held-out cells (never seen by a study) and what is new in each:", ""]
    md += [f"- `{scenario_key(c)}` ({plan.blocks[scenario_key(c)]}): "
           + (", ".join(plan.novelty(c)) or "a new combination") for c in plan.held_out]
    cov = plan.coverage()
    missing = [k for k, v in cov.items() if not v]
    md += ["", "Coverage of issue 27's held-out kinds: "
           + ("all present (another seed, joint, scale, speed; three or more training joints)"
              if not missing else f"MISSING {missing}"), ""]
    return md


def _score_cells(s: dict | None) -> str:
    if not s:
        return "– | – | – | –"
    return (f"{_f(s.get('objective'), 3)} | {_f(s.get('rmse_mean_mm'))} | "
            f"{_f(s.get('hf_ratio'))} | {s.get('n_lost', '–')}")


def _scores_md(laws, train, ho, best) -> list[str]:
    md = ["## Scores: hand-tuned against tuned", "",
          "J: the objective (lower is better); R: mean base x-y RMSE (mm) over the cells kept; "
          "r: HF torque power over the hand-tuned ISMC's on the same cells; lost: cells that "
          "lost their footing. Hand-tuned: the shipped config/<law>.yaml; trial 0: the "
          "hand-tuning rule on eq. 8's ε (the study's start); tuned: the best trial's.", "",
          "| law | gains | training J | R | r | lost | held-out J | R | r | lost |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for law in laws:
        h = ho.get(law, {})
        md.append(f"| {LAW_LABEL[law]} | hand-tuned | {_score_cells(train[law]['hand'])} | "
                  f"{_score_cells(h.get('hand'))} |")
        md.append(f"| {LAW_LABEL[law]} | trial 0 (hand rule) | "
                  f"{_score_cells(train[law]['trial0'])} | – | – | – | – |")
        feas = "" if best[law]["feasible"] else " (none feasible)"
        md.append(f"| {LAW_LABEL[law]} | tuned, trial {best[law]['trial']}{feas} | "
                  f"{_score_cells(train[law]['tuned'])} | {_score_cells(h.get('tuned'))} |")
    return md + [""]


def _held_out_md(plan, ho, ranking) -> list[str]:
    laws = list(ho)
    md = ["## Held-out cells", "",
          "Ranking by held-out J, hand-tuned: " + " < ".join(LAW_LABEL[x] for x in
                                                           ranking["hand"])
          + "; tuned: " + " < ".join(LAW_LABEL[x] for x in ranking["tuned"]) + ".", "",
          "Base x-y RMSE (mm) per held-out cell ('lost': lost its footing):", "",
          "| cell | new | " + " | ".join(f"{LAW_LABEL[x]} hand | {LAW_LABEL[x]} tuned"
                                         for x in laws) + " |",
          "|---|---|" + "---|---|" * len(laws)]
    for c in plan.held_out:
        k = scenario_key(c)
        row = []
        for law in laws:
            for which in ("hand", "tuned"):
                cell = ho[law][which]["cells"].get(k)
                row.append("" if cell is None else _f(cell["rmse_mm"]) if cell["kept"]
                           else "lost")
        md.append(f"| `{k}` | {', '.join(plan.novelty(c)) or '–'} | " + " | ".join(row) + " |")
    return md + [""]


def _stats_md(stats, plan) -> list[str]:
    seeds = sorted({c.seed for c in plan.statistics})
    md = ["## Headline ratios over seeds", "",
          f"The paper cell (UKF and raw sensors) on seeds {seeds[0]}–{seeds[-1]} "
          f"({len(seeds)} seeds, none of them a training seed); per seed the ratio of the "
          "two runs, then the mean with its 95 % interval (Student's t) and min–max. A seed "
          "where either run lost its footing is left out and counted.", "",
          "| ratio | hand-tuned | tuned |", "|---|---|---|"]
    names = [n for n in RATIO_WORDS if any(n in stats[w] for w in stats)]
    for n in names:
        cells = []
        for w in ("hand", "tuned"):
            v = stats.get(w, {}).get(n)
            if v is None:
                cells.append("–")
                continue
            nd = 3 if n.endswith("_hf") else 2
            txt = spread_text(spread(v["values"].values()), nd)
            if v["dropped"]:
                txt += f"; left out: seeds {v['dropped']}"
            cells.append(txt)
        md.append(f"| {RATIO_WORDS[n]} | {cells[0]} | {cells[1]} |")
    return md + [""]


def _gains_md(laws, best, tuned_dir) -> list[str]:
    md = ["## The tuned gains", "",
          f"Written to `{tuned_dir}/<law>.yaml` (with links to the other files of the config "
          "directory): `tripod-launch --config-dir` and `tripod-sweep --config-dir` take the "
          "directory as it is.", "", "| law | trial | feasible | parameters |", "|---|---|---|---|"]
    for law in laws:
        b = best[law]
        p = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                      for k, v in b["params"].items())
        md.append(f"| {LAW_LABEL[law]} | {b['trial']} | {'yes' if b['feasible'] else 'no'} | "
                  f"{p} |")
    return md + [""]


def _timing_md(out, timing, trials, laws, plan) -> list[str]:
    cpus, n = 0.0, 0
    for f in Path(out).rglob("cells/*.json"):
        try:
            r = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if r.get("cpu_s") is not None:
            cpus += r["cpu_s"]
            n += 1
    per = cpus / n if n else math.nan
    return ["## Timing", "",
            f"{n} cells in DIR ({len(laws)} laws x {trials} trials x {len(plan.training)} "
            f"training cells, the baseline and the evaluation), {cpus:.0f} s of CPU in the "
            f"workers ({_f(per)} s per cell on average); this call {timing['wall_s']:.0f} s "
            "of wall time (a resumed call counts only its own part).", ""]


# ---- figures ----------------------------------------------------------------------------------

def figure_convergence(studies, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for law, st in studies.items():
        vals = [t.value for t in st.trials if t.value is not None]
        if not vals:
            continue
        best = np.minimum.accumulate(vals)
        ax.plot(range(len(vals)), vals, ".", color=LAW_COLOUR[law], alpha=0.4)
        ax.plot(range(len(vals)), best, "-", color=LAW_COLOUR[law], label=LAW_LABEL[law])
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective J (mm; + 100 per lost cell)")
    ax.set_title("tuning: each trial (dots) and the best so far (line)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_held_out(plan, ho, path: Path) -> None:
    plt = _plt()
    keys = [scenario_key(c) for c in plan.held_out]
    laws = list(ho)
    fig, ax = plt.subplots(figsize=(max(7, 1.1 * len(keys)), 4.5), constrained_layout=True)
    w = 0.8 / (2 * len(laws))
    top = 1.0
    for i, law in enumerate(laws):
        for j, which in enumerate(("hand", "tuned")):
            xs, ys, lost = [], [], []
            for n, k in enumerate(keys):
                c = ho[law][which]["cells"].get(k)
                x = n + (2 * i + j - len(laws) + 0.5) * w
                if c is None:
                    continue
                if c["kept"]:
                    xs.append(x)
                    ys.append(c["rmse_mm"])
                    top = max(top, c["rmse_mm"])
                else:
                    lost.append(x)
            ax.bar(xs, ys, width=w, color=LAW_COLOUR[law], alpha=0.45 if which == "hand" else 1,
                   label=f"{LAW_LABEL[law]} {'hand-tuned' if which == 'hand' else 'tuned'}")
            ax.plot(lost, [0.02] * len(lost), "x", color=LAW_COLOUR[law], ms=9,
                    transform=ax.get_xaxis_transform())
    ax.set_xticks(range(len(keys)), [k.replace("ukf-", "").replace("-", "\n", 2) for k in keys],
                  fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("base x-y RMSE (mm); x: lost")
    ax.set_title("held-out cells: hand-tuned (pale) vs tuned (solid)")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3, axis="y", which="both")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_seeds(stats, path: Path) -> None:
    plt = _plt()
    names = [n for n in ("dhsmc_over_id_rmse", "dhsmc_over_ismc_rmse", "dhsmc_ukf_over_raw_tv",
                         "dhsmc_ukf_over_raw_hf") if any(n in stats[w] for w in stats)]
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.8),
                             constrained_layout=True, squeeze=False)
    for ax, n in zip(axes[0], names):
        for j, w in enumerate(("hand", "tuned")):
            v = list(stats.get(w, {}).get(n, {}).get("values", {}).values())
            ax.plot([j] * len(v), v, "o", alpha=0.6, color="tab:blue" if j else "tab:gray")
            if v:
                ax.plot([j - 0.2, j + 0.2], [statistics.fmean(v)] * 2, "k-")
        ax.set_xticks([0, 1], ["hand", "tuned"])
        ax.set_xlim(-0.5, 1.5)
        ax.set_title(RATIO_WORDS[n].replace(", ", "\n", 1), fontsize=8)
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
