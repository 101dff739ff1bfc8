"""What a sweep shows: DIR/sweep.csv, DIR/report.md and its figures (issue 12, item 4).

Pure (no rclpy; matplotlib with the Agg backend). The cells' results in, files out:

- ``sweep.csv``: one row per finished cell, its axes, ``lost`` and every metric;
- ``rmse_map.png``: base x-y RMSE of each law over disturbance scale x plant mass scale,
  on one shared colour scale; ``ratio_map.png``: DHSMC/ID and DHSMC/ISMC on the same axes;
- ``footing_boundary.png``: the largest disturbance each law survives at each mass scale;
- ``ukf_effect.png``: base RMSE and torque total variation over the noise scale, UKF against
  the raw sensors, per law; ``delay_effect.png`` when the grid has a command delay axis;
- ``roughness_effect.png``, ``slope_effect.png``, ``payload_effect.png`` (issue 28) when the
  grid has that axis: footing, base x-y RMSE and the estimate's base error over it, per law;
- ``report.md``: the tables behind the figures and, in plain words computed from them, where
  DHSMC wins, where it loses and by how much, each law's footing boundary and noise margin.

A map averages the seeds of a point; a point where any seed lost its footing is "lost" (its
RMSE over a cut run means nothing). Each map is drawn at the values of the other axes that
give it the most points (the grid's reference: UKF, 1x noise, no delay in config/sweep.yaml).
"""
from __future__ import annotations

import csv
import math
import statistics
from collections import defaultdict
from pathlib import Path

import numpy as np

from tripod_bringup.sweep.grid import AXES, DEFAULT_DISTURBANCE_JOINT
from tripod_controller.laws import CONTROLLERS
from tripod_loop.metrics import METRIC_DEFINITIONS

LAW_LABEL = {"dhsmc": "DHSMC", "ismc": "ISMC", "id": "ID"}
LAW_COLOUR = {"dhsmc": "tab:blue", "ismc": "tab:orange", "id": "tab:green"}
CELL_COLUMNS = AXES
PREFERRED = {"estimator": "ukf", "noise_scale": 1.0, "delay_periods": 0,
             "disturbance_scale": 1.0, "mass_scale": 1.0,
             "disturbance_joint": DEFAULT_DISTURBANCE_JOINT,
             "speed_scale": 1.0, "roughness_m": 0.0, "slope_deg": 0.0,
             "payload_kg": 0.0}  # tie-break of the slices
# issue 28's axes: (heading, axis label, the level as the table writes it)
TERRAIN_AXES = {
    "roughness_m": ("Terrain roughness", "roughness: largest height difference between feet (cm)",
                    lambda v: f"{100 * v:g} cm"),
    "slope_deg": ("Ground slope", "slope (degrees)", lambda v: f"{v:g}°"),
    "payload_kg": ("Unknown payload", "payload in the gripper (kg)", lambda v: f"{v:g} kg"),
}
TERRAIN_FIGURES = {"roughness_m": "roughness_effect.png", "slope_deg": "slope_effect.png",
                   "payload_kg": "payload_effect.png"}


def rows_of(results: dict[str, dict]) -> list[dict]:
    """One flat row per result: key, the cell's axes, lost, wall_s, then the metrics."""
    rows = []
    for key, r in results.items():
        rows.append({"key": key, **r["cell"], "kept_footing": r["metrics"]["kept_footing"],
                     "lost": r["lost"], "wall_s": r["wall_s"], "cpu_s": r.get("cpu_s"),
                     **r["metrics"]})
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    metric_keys = [k for k in METRIC_DEFINITIONS
                   if k not in ("controller", "estimator", "kept_footing")]
    extra = sorted({k for r in rows for k in r} - {"key", *CELL_COLUMNS, "kept_footing", "lost",
                                                   "wall_s", "cpu_s", *metric_keys,
                                                   "controller", "estimator"})
    cols = ["key", *CELL_COLUMNS, "kept_footing", "lost", "wall_s", "cpu_s",
            *[k for k in metric_keys if any(k in r for r in rows)], *extra]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})


# ---- slices and aggregates ----------------------------------------------------------------

def _closeness(fixed: dict) -> tuple:
    return tuple(0 if fixed.get(k) == v else 1 for k, v in PREFERRED.items() if k in fixed)


def best_slice(rows: list[dict], vary: tuple[str, ...], need_laws=1) -> tuple[dict, list[dict]]:
    """The rows at the values of the other axes (but controller and seed) that give the most
    distinct points of ``vary`` (ties: the closest to PREFERRED); (fixed values, rows)."""
    other = [a for a in AXES if a not in ("controller", "seed", *vary)]
    groups = defaultdict(list)
    for r in rows:
        groups[tuple(r[a] for a in other)].append(r)
    best, best_score = None, None
    for k, g in groups.items():
        fixed = dict(zip(other, k))
        laws = {r["controller"] for r in g}
        if len(laws) < need_laws:
            continue
        score = (len({tuple(r[a] for a in vary) for r in g}), len(laws),
                 tuple(-c for c in _closeness(fixed)))
        if best_score is None or score > best_score:
            best, best_score = k, score
    if best is None:
        return {}, []
    return dict(zip(other, best)), groups[best]


def aggregate(rows: list[dict], by: tuple[str, ...], metric: str) -> dict[tuple, dict]:
    """Per point of ``by``: mean of ``metric`` over its seeds, whether every seed kept its
    footing, the number of seeds and the first loss's reason."""
    acc = defaultdict(list)
    for r in rows:
        acc[tuple(r[a] for a in by)].append(r)
    out = {}
    for k, g in acc.items():
        vals = [r[metric] for r in g if r.get(metric) is not None]
        kept = all(r["kept_footing"] for r in g)
        out[k] = {"value": statistics.fmean(vals) if vals and kept else math.nan, "kept": kept,
                  "seeds": len(g), "lost": next((r["lost"] for r in g if r["lost"]), "")}
    return out


def footing_boundary(points: dict[tuple, dict], levels: list[float]) -> tuple[float, bool]:
    """(largest level kept before the first loss, whether every level was kept); nan if the
    lowest level was already lost. Levels are sorted ascending."""
    last = math.nan
    for lv in levels:
        p = points.get((lv,))
        if p is None:
            continue
        if not p["kept"]:
            return last, False
        last = lv
    return last, True


def _fmt(x: float, nd=2) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _x(v: float) -> str:
    return f"{v:g}x"


# ---- figures ------------------------------------------------------------------------------

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _map_axes(ax, dists, masses, title):
    ax.set_xticks(range(len(dists)), [_x(d) for d in dists])
    ax.set_yticks(range(len(masses)), [_x(m) for m in masses])
    ax.set_xlabel("disturbance scale (shock and load)")
    ax.set_ylabel("plant mass / nominal")
    ax.set_title(title)


def figure_rmse_map(maps, dists, masses, path: Path) -> None:
    plt = _plt()
    from matplotlib.colors import LogNorm
    vals = [p["value"] for m in maps.values() for p in m.values() if math.isfinite(p["value"])]
    norm = LogNorm(vmin=min(vals), vmax=max(vals)) if vals else None
    fig, axes = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.2), squeeze=False,
                             constrained_layout=True)
    im = None
    for ax, (law, pts) in zip(axes[0], maps.items()):
        grid = np.full((len(masses), len(dists)), np.nan)
        for (d, m), p in pts.items():
            grid[masses.index(m), dists.index(d)] = p["value"]
        ax.set_facecolor("0.85")  # lost or missing points show the background
        im = ax.imshow(grid, origin="lower", cmap="viridis", norm=norm, aspect="auto")
        for (d, m), p in pts.items():
            i, j = masses.index(m), dists.index(d)
            ax.text(j, i, f"{p['value']:.2f}" if p["kept"] else "lost", ha="center",
                    va="center", fontsize=8, color="w" if p["kept"] else "k")
        _map_axes(ax, dists, masses, f"{LAW_LABEL[law]}: base x-y RMSE (mm)")
    if im is not None and norm is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="base x-y RMSE (mm), one scale")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_ratio_map(ratios, dists, masses, path: Path) -> None:
    plt = _plt()
    from matplotlib.colors import LogNorm
    vals = [r for pts in ratios.values() for r, _ in pts.values() if math.isfinite(r)]
    span = max([abs(math.log10(v)) for v in vals] + [0.05])
    norm = LogNorm(vmin=10 ** -span, vmax=10 ** span)  # symmetric about 1: blue wins, red loses
    fig, axes = plt.subplots(1, len(ratios), figsize=(4.6 * len(ratios), 4.2), squeeze=False,
                             constrained_layout=True)
    im = None
    for ax, (other, pts) in zip(axes[0], ratios.items()):
        grid = np.full((len(masses), len(dists)), np.nan)
        for (d, m), (r, note) in pts.items():
            grid[masses.index(m), dists.index(d)] = r
        ax.set_facecolor("0.85")
        im = ax.imshow(grid, origin="lower", cmap="RdBu_r", norm=norm, aspect="auto")
        for (d, m), (r, note) in pts.items():
            dark = math.isfinite(r) and abs(math.log10(r)) > 0.6 * span
            ax.text(dists.index(d), masses.index(m), f"{r:.2f}" if math.isfinite(r) else
                    note.replace(" ", "\n"), ha="center", va="center",
                    fontsize=8 if math.isfinite(r) else 7, color="w" if dark else "k")
        _map_axes(ax, dists, masses, f"base RMSE DHSMC / {LAW_LABEL[other]}")
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="ratio (< 1: DHSMC better)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_footing(boundaries, masses, dists, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    offs = {law: (i - 1) * 0.004 for i, law in enumerate(boundaries)}
    for law, per_mass in boundaries.items():
        xs = [m + offs[law] for m in masses]
        ys = [per_mass[m][0] if math.isfinite(per_mass[m][0]) else 0.0 for m in masses]
        ax.plot(xs, ys, "-", color=LAW_COLOUR[law], label=LAW_LABEL[law])
        for x, y, m in zip(xs, ys, masses):
            everything = per_mass[m][1]
            ax.plot(x, y, "^" if everything else "o", color=LAW_COLOUR[law],
                    mfc="none" if everything else LAW_COLOUR[law], ms=8)
    ax.set_xlabel("plant mass / nominal")
    ax.set_ylabel("largest disturbance scale kept")
    ax.set_yticks(dists)
    ax.set_ylim(0, max(dists) * 1.1)
    ax.set_title("footing boundary (open ^: kept at every level tried)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_ukf(noise_pts, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, metric, label in ((axes[0], "base_xy_rmse_mm", "base x-y RMSE (mm)"),
                              (axes[1], "torque_tv_per_s", "torque total variation (N m/s)")):
        for (law, est), pts in sorted(noise_pts[metric].items()):
            ns = sorted(pts)
            ys = [pts[n]["value"] for n in ns]
            ax.plot(ns, ys, "-o" if est == "ukf" else "--s", color=LAW_COLOUR[law],
                    mfc=LAW_COLOUR[law] if est == "ukf" else "none",
                    label=f"{LAW_LABEL[law]} {'UKF' if est == 'ukf' else 'raw'}")
            lost = [n for n in ns if not pts[n]["kept"]]  # along the top edge
            ax.plot(lost, [0.96 if est == "ukf" else 0.9] * len(lost), "x",
                    color=LAW_COLOUR[law], ms=9, transform=ax.get_xaxis_transform())
        ax.set_xscale("log")
        if any(math.isfinite(p["value"]) and p["value"] > 0
               for pts in noise_pts[metric].values() for p in pts.values()):
            ax.set_yscale("log")  # (not when every point was lost: nothing to scale)
        ax.set_xlabel("encoder noise scale")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title("base tracking: UKF (solid) vs raw (dashed); x: lost")
    axes[1].set_title("chattering: UKF (solid) vs raw (dashed)")
    axes[1].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_delay(delay_pts, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for law, pts in delay_pts.items():
        ds = sorted(pts)
        ax.plot(ds, [pts[d]["value"] for d in ds], "-o", color=LAW_COLOUR[law],
                label=LAW_LABEL[law])
    ax.set_xlabel("command delay (control periods)")
    ax.set_ylabel("base x-y RMSE (mm)")
    if any(math.isfinite(p["value"]) for pts in delay_pts.values() for p in pts.values()):
        ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_terrain_axis(pts: dict, axis: str, path: Path) -> None:
    """Base x-y RMSE (tracking, truth against reference) and the estimate's base error over
    one of issue 28's axes, per law; a level where the law lost its footing is an x on the
    axis (its RMSE over a cut run means nothing)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    scale = 100.0 if axis == "roughness_m" else 1.0
    for ax, metric, title in zip(axes, ("base_xy_rmse_mm", "est_base_xy_rmse_mm"),
                                 ("base x-y RMSE, truth vs reference (mm)",
                                  "base x-y error of the estimate, RMS (mm)")):
        for law, p in pts.items():
            levels = sorted(p)
            kept = [v for v in levels if p[v]["kept"]]
            ax.plot([scale * v for v in kept], [p[v][metric] for v in kept], "-o",
                    color=LAW_COLOUR[law], label=LAW_LABEL[law])
            lost = [v for v in levels if not p[v]["kept"]]
            if lost:
                ax.plot([scale * v for v in lost], [0.02] * len(lost), "x", ms=11, mew=2,
                        color=LAW_COLOUR[law], transform=ax.get_xaxis_transform())
        ax.set_xlabel(TERRAIN_AXES[axis][1])
        ax.set_title(title, fontsize=10)
        if any(math.isfinite(p[v][metric]) and p[v][metric] > 0
               for p in pts.values() for v in p):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(title="x: footing lost", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def terrain_axis_points(rows: list[dict], axis: str) -> tuple[dict, dict]:
    """(fixed values of the other axes, {law: {level: {kept, lost, base_xy_rmse_mm,
    est_base_xy_rmse_mm, com_margin_min_mm, foot_slip_max_mm}}}) on the best slice of
    ``axis``; empty when the grid has one level of it."""
    fixed, sl = best_slice(rows, (axis,), need_laws=1)
    if len({r[axis] for r in sl}) < 2:
        return fixed, {}
    pts = {}
    for law in CONTROLLERS:
        g = [r for r in sl if r["controller"] == law]
        if not g:
            continue
        agg = {m: aggregate(g, (axis,), m) for m in (
            "base_xy_rmse_mm", "est_base_xy_rmse_mm", "com_margin_min_mm", "foot_slip_max_mm")}
        pts[law] = {k[0]: {"kept": a["kept"], "lost": a["lost"],
                           **{m: agg[m][k]["value"] for m in agg}}
                    for k, a in agg["base_xy_rmse_mm"].items()}
    return fixed, pts


def terrain_axis_section(axis: str, fixed: dict, pts: dict) -> list[str]:
    """The table and the words of one of issue 28's axes: where each law keeps its footing,
    how its base error and its estimate's error grow, why it is lost where it is."""
    heading, _, level = TERRAIN_AXES[axis]
    levels = sorted({v for p in pts.values() for v in p})
    md = [f"## {heading} ({_fixed_words(fixed)})", "",
          "Base x-y RMSE (truth against reference) / RMS base x-y error of the estimate, mm; "
          "the smallest CoM margin, mm; *lost*: the law lost its footing.", "",
          "| law | " + " | ".join(level(v) for v in levels) + " |",
          "|---|" + "---|" * len(levels)]
    for law, p in pts.items():
        md.append(f"| {LAW_LABEL[law]} | " + " | ".join(
            ("" if v not in p else
             f"{_fmt(p[v]['base_xy_rmse_mm'])} / {_fmt(p[v]['est_base_xy_rmse_mm'])} "
             f"(margin {_fmt(p[v]['com_margin_min_mm'], 0)})" if p[v]["kept"] else "lost")
            for v in levels) + " |")
    md.append("")
    for law, p in pts.items():
        lv = sorted(p)
        kept = [v for v in lv if p[v]["kept"]]
        lost = [v for v in lv if not p[v]["kept"]]
        words = f"- {LAW_LABEL[law]}: "
        if lost:
            words += f"loses its footing from {level(lost[0])} ({p[lost[0]]['lost']})"
            words += f"; kept up to {level(kept[-1])}" if kept and kept[-1] < lost[0] else ""
        else:
            words += f"keeps its footing at every level tried, up to {level(lv[-1])}"
        if len(kept) > 1:
            a, b = p[kept[0]], p[kept[-1]]
            words += (f"; from {level(kept[0])} to {level(kept[-1])} its base RMSE goes "
                      f"{_fmt(a['base_xy_rmse_mm'])} -> {_fmt(b['base_xy_rmse_mm'])} mm "
                      f"({_ratio(b['base_xy_rmse_mm'], a['base_xy_rmse_mm'])}), the "
                      f"estimate's base error {_fmt(a['est_base_xy_rmse_mm'])} -> "
                      f"{_fmt(b['est_base_xy_rmse_mm'])} mm "
                      f"({_ratio(b['est_base_xy_rmse_mm'], a['est_base_xy_rmse_mm'])})")
        md.append(words + ".")
    return md + [""]


def _ratio(b: float, a: float) -> str:
    return f"{b / a:.2f}x" if a and math.isfinite(a) and math.isfinite(b) else "–"


# ---- the report ---------------------------------------------------------------------------

def _ratio_words(r: float) -> str:
    return f"{r:.2f}x" + (f" ({1 / r:.1f} times lower)" if r < 1 else "")


def compare_words(ratios: dict, other: str, dhsmc_pts, other_pts) -> list[str]:
    """Plain sentences on DHSMC against ``other`` over the map, from the numbers."""
    lab = LAW_LABEL[other]
    both = {k: r for k, (r, _) in ratios.items() if math.isfinite(r)}
    lines = []
    if both:
        wins = {k: r for k, r in both.items() if r < 1}
        losses = {k: r for k, r in both.items() if r > 1}
        vals = sorted(both.values())
        lines.append(
            f"- **DHSMC against {lab}, base x-y RMSE**: lower in {len(wins)} of {len(both)} "
            f"points where both kept their footing, higher in {len(losses)}. DHSMC/{lab} "
            f"ranges from {vals[0]:.2f} to {vals[-1]:.2f} (median {statistics.median(vals):.2f}).")
        if wins:
            k = min(wins, key=wins.get)
            lines.append(f"  Its largest win: {_ratio_words(wins[k])} at disturbance "
                         f"{_x(k[0])}, mass {_x(k[1])}.")
        if losses:
            worst = sorted(losses.items(), key=lambda kv: -kv[1])
            where = ", ".join(f"disturbance {_x(d)} / mass {_x(m)} ({r:.2f}x)"
                              for (d, m), r in worst[:6])
            lines.append(f"  Where it loses: {where}" + (" …" if len(worst) > 6 else "") + ".")
    only_d = sorted(k for k in dhsmc_pts if dhsmc_pts[k]["kept"] and k in other_pts
                    and not other_pts[k]["kept"])
    only_o = sorted(k for k in other_pts if other_pts[k]["kept"] and k in dhsmc_pts
                    and not dhsmc_pts[k]["kept"])
    if only_d:
        lines.append(f"  DHSMC kept its footing where {lab} lost it at "
                     + ", ".join(f"{_x(d)} / {_x(m)}" for d, m in only_d) + ".")
    if only_o:
        lines.append(f"  {lab} kept its footing where DHSMC lost it at "
                     + ", ".join(f"{_x(d)} / {_x(m)}" for d, m in only_o) + ".")
    return lines


def write_all(grid, base, results: dict[str, dict], out, *, timing: dict | None) -> dict:
    """sweep.csv, the figures and report.md from the finished cells; returns the findings
    (a dict of the numbers the report states, for tests). The report's sections, each from
    its slice of the grid: the timing, disturbance x model mismatch, the UKF over the noise,
    the command delay, the terrain axes; each adds its figures and its numbers."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = rows_of(results)
    write_csv(rows, out / "sweep.csv")
    findings: dict = {"cells": len(rows), "grid_cells": len(grid.cells)}
    md = ["# Robustness sweep (tripod-sweep)", "",
          f"{len(rows)} of {len(grid.cells)} cells of the grid finished "
          f"({sum(1 for r in rows if r['lost'])} lost their footing). Every cell is one "
          "lock-step `ClosedLoop` run of the paper scenario"
          + (f" (overrides: {grid.scenario_overrides})" if grid.scenario_overrides else "")
          + f", {base.scenario.duration_s:g} s; base digest `{base.digest}`. Metrics: "
          "`compute_metrics` (docs/results.md); a cell *kept its footing* when it "
          "ran to the end without divergence, with the CoM margin > 0 and the foot slip < "
          "3 mm; a run whose base fell 3 cm below its reference was cut there and lost.", ""]
    if not rows:
        (out / "report.md").write_text("\n".join(md) + "\n")
        return findings
    md += _timing_section(rows, timing, findings)
    figures_md: list[str] = []
    for section in (_mismatch_section, _noise_section, _delay_section, _terrain_sections):
        md += section(rows, out, findings, figures_md)
    md += ["## Figures", ""] + figures_md + [""]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return findings


def _timing_section(rows, timing: dict | None, findings: dict) -> list[str]:
    """## Timing: the cells' wall and CPU time, and this call's."""
    md: list[str] = []
    walls = [r["wall_s"] for r in rows]
    md += ["## Timing", "",
           f"Cell wall time (one worker process each): median {statistics.median(walls):.1f} s, "
           f"min {min(walls):.1f} s, max {max(walls):.1f} s"
           + "".join(f"; {e}: median {statistics.median(v):.1f} s" for e, v in sorted(
               _by(rows, "estimator", "wall_s").items())) + "."]
    cpus = [r for r in rows if r.get("cpu_s") is not None]
    if cpus:
        md.append("CPU time per cell (the worker process's, so independent of what else runs): "
                  + "; ".join(f"{e}: median {statistics.median(v):.1f} s" for e, v in sorted(
                      _by(cpus, "estimator", "cpu_s").items()))
                  + f"; all {len(cpus)} cells: {sum(r['cpu_s'] for r in cpus):.0f} s.")
        findings["cell_cpu_median_s"] = statistics.median(r["cpu_s"] for r in cpus)
    findings["cell_wall_median_s"] = statistics.median(walls)
    if timing:
        md.append(f"This call: {timing['cells_run']} cells in {timing['sweep_wall_s']:.0f} s of "
                  f"wall time on {timing['workers']} workers (cluster start included).")
    md.append("")
    return md


def _mismatch_section(rows, out, findings: dict, figures_md: list) -> list[str]:
    """(1) The map over disturbance x mass: the RMSE, where DHSMC
    wins and loses, the footing boundary."""
    md: list[str] = []
    # (1) the map: disturbance x mass
    fixed, sl = best_slice(rows, ("disturbance_scale", "mass_scale"), need_laws=1)
    dists = sorted({r["disturbance_scale"] for r in sl})
    masses = sorted({r["mass_scale"] for r in sl})
    laws = [c for c in CONTROLLERS if any(r["controller"] == c for r in sl)]
    maps = {law: aggregate([r for r in sl if r["controller"] == law],
                           ("disturbance_scale", "mass_scale"), "base_xy_rmse_mm")
            for law in laws}
    if len(dists) * len(masses) > 1:
        md += [f"## Disturbance x model mismatch ({_fixed_words(fixed)})", ""]
        figure_rmse_map(maps, dists, masses, out / "rmse_map.png")
        figures_md.append("![base RMSE over disturbance and mass](rmse_map.png)")
        md += _map_table(maps, dists, masses, "base x-y RMSE (mm), mean over seeds")
        if "dhsmc" in maps:
            ratios = {}
            for other in ("id", "ismc"):
                if other not in maps:
                    continue
                ratios[other] = {}
                for k in maps["dhsmc"]:
                    a, b = maps["dhsmc"][k], maps[other].get(k)
                    if b is None:
                        continue
                    note = "both lost" if not (a["kept"] or b["kept"]) else \
                        "DHSMC lost" if not a["kept"] else f"{LAW_LABEL[other]} lost" \
                        if not b["kept"] else ""
                    ratios[other][k] = (a["value"] / b["value"] if not note else math.nan,
                                        note)
            if ratios:
                figure_ratio_map(ratios, dists, masses, out / "ratio_map.png")
                figures_md.append("![DHSMC / ID and DHSMC / ISMC](ratio_map.png)")
                md += ["### Where DHSMC wins and where it loses", ""]
                for other, rr in ratios.items():
                    md += compare_words(rr, other, maps["dhsmc"], maps[other])
                    findings[f"dhsmc_over_{other}"] = {f"{d:g}/{m:g}": r for (d, m), (r, _) in
                                                       rr.items()}
                md += _price_words(sl)
                md.append("")
        # footing boundary per law and mass
        boundaries = {law: {m: footing_boundary(
            {(d,): p for (d, mm), p in maps[law].items() if mm == m}, dists) for m in masses}
            for law in laws}
        findings["footing_boundary"] = {law: {f"{m:g}": v for m, v in b.items()}
                                        for law, b in boundaries.items()}
        figure_footing(boundaries, masses, dists, out / "footing_boundary.png")
        figures_md.append("![footing boundary](footing_boundary.png)")
        md += ["### Footing boundary: the largest disturbance kept at each mass", "",
               "| law | " + " | ".join(f"mass {_x(m)}" for m in masses) + " |",
               "|---|" + "---|" * len(masses)]
        for law in laws:
            md.append(f"| {LAW_LABEL[law]} | " + " | ".join(
                _boundary_text(*boundaries[law][m]) for m in masses) + " |")
        md += ["", "(≥: kept at every disturbance tried; –: lost already at the lowest.)", ""]
        lost = [r for r in sl if r["lost"]]
        if lost:
            md += ["Why the lost cells were lost:", ""] + [
                f"- {r['key']}: {r['lost']}" for r in lost[:30]] + [""]
    return md


def _noise_section(rows, out, findings: dict, figures_md: list) -> list[str]:
    """(2) The UKF against the raw sensors over the encoder noise,
    and each law's noise margin."""
    md: list[str] = []
    # (2) the UKF over the noise scale
    fixed_n, sn = best_slice(rows, ("noise_scale", "estimator"), need_laws=1)
    if len({r["noise_scale"] for r in sn}) > 1 or len({r["estimator"] for r in sn}) > 1:
        noise_pts = {metric: {} for metric in ("base_xy_rmse_mm", "torque_tv_per_s",
                                               "torque_hf_power_nm2")}
        for metric in noise_pts:
            for law in CONTROLLERS:
                for est in ("ukf", "raw"):
                    g = [r for r in sn if r["controller"] == law and r["estimator"] == est]
                    if g:
                        noise_pts[metric][(law, est)] = {
                            k[0]: v for k, v in aggregate(g, ("noise_scale",), metric).items()}
        figure_ukf(noise_pts, out / "ukf_effect.png")
        figures_md.append("![UKF vs raw over the noise scale](ukf_effect.png)")
        md += ["## The UKF against the raw sensors over the encoder noise "
               f"({_fixed_words(fixed_n)})", ""]
        md += _ukf_table(noise_pts)
        md += _ukf_words(noise_pts)
        margins = {}
        md += ["", "### Noise margin: the largest noise scale at which a law keeps its footing",
               ""]
        for (law, est), pts in sorted(noise_pts["base_xy_rmse_mm"].items()):
            levels = sorted(pts)
            lv, everything = footing_boundary({(n,): p for n, p in pts.items()}, levels)
            margins[f"{law}_{est}"] = (lv, everything)
            md.append(f"- {LAW_LABEL[law]} {'+ UKF' if est == 'ukf' else 'on the raw sensors'}: "
                      + _boundary_text(lv, everything)
                      + (" (kept at every level tried, up to "
                         f"{_x(levels[-1])})" if everything else ""))
        findings["noise_margin"] = margins
        md += _margin_words(margins)
        md.append("")
    return md


def _delay_section(rows, out, findings: dict, figures_md: list) -> list[str]:
    """(3) The base RMSE over the command delay."""
    md: list[str] = []
    # (3) the command delay
    fixed_c, sc = best_slice(rows, ("delay_periods",), need_laws=1)
    if len({r["delay_periods"] for r in sc}) > 1:
        delay_pts = {law: {k[0]: v for k, v in aggregate(
            [r for r in sc if r["controller"] == law], ("delay_periods",),
            "base_xy_rmse_mm").items()} for law in CONTROLLERS
            if any(r["controller"] == law for r in sc)}
        figure_delay(delay_pts, out / "delay_effect.png")
        figures_md.append("![base RMSE over the command delay](delay_effect.png)")
        ds = sorted({d for p in delay_pts.values() for d in p})
        md += [f"## Command delay ({_fixed_words(fixed_c)})", "",
               "| law | " + " | ".join(f"{d} periods" for d in ds) + " |",
               "|---|" + "---|" * len(ds)]
        for law, pts in delay_pts.items():
            md.append(f"| {LAW_LABEL[law]} | " + " | ".join(
                (_fmt(pts[d]["value"]) if pts[d]["kept"] else "lost") if d in pts else ""
                for d in ds) + " |")
        md += [""] + _delay_words(delay_pts)
        findings["delay"] = {law: {d: p["value"] for d, p in pts.items()}
                             for law, pts in delay_pts.items()}
        md.append("")
    return md


def _terrain_sections(rows, out, findings: dict, figures_md: list) -> list[str]:
    """(4) Issue 28: terrain roughness, slope, payload, a section
    each."""
    md: list[str] = []
    # (4) issue 28: terrain roughness, slope, payload
    for axis in TERRAIN_AXES:
        fixed_t, pts = terrain_axis_points(rows, axis)
        if not pts:
            continue
        figure_terrain_axis(pts, axis, out / TERRAIN_FIGURES[axis])
        figures_md.append(f"![{TERRAIN_AXES[axis][0].lower()}]({TERRAIN_FIGURES[axis]})")
        md += terrain_axis_section(axis, fixed_t, pts)
        findings[axis] = {law: {v: dict(q) for v, q in p.items()} for law, p in pts.items()}
    return md


def _by(rows, axis, metric):
    acc = defaultdict(list)
    for r in rows:
        acc[r[axis]].append(r[metric])
    return acc


def _fixed_words(fixed: dict) -> str:
    words = {"estimator": lambda v: "UKF" if v == "ukf" else "raw sensors",
             "noise_scale": lambda v: f"noise {_x(v)}",
             "delay_periods": lambda v: f"delay {v} periods",
             "disturbance_scale": lambda v: f"disturbance {_x(v)}",
             "mass_scale": lambda v: f"mass {_x(v)}",
             "disturbance_joint": lambda v: f"disturbance on {v}",
             "speed_scale": lambda v: f"square at {_x(v)} speed",
             "roughness_m": lambda v: f"roughness {100 * v:g} cm",
             "slope_deg": lambda v: f"slope {v:g}°",
             "payload_kg": lambda v: f"payload {v:g} kg"}
    return ", ".join(words[k](v) for k, v in fixed.items())


def _boundary_text(level: float, everything: bool) -> str:
    if not math.isfinite(level):
        return "–"
    return ("≥ " if everything else "") + _x(level)


def _map_table(maps, dists, masses, title) -> list[str]:
    md = [f"{title}; rows: law and plant mass, columns: disturbance scale.", "",
          "| law | mass | " + " | ".join(_x(d) for d in dists) + " |",
          "|---|---|" + "---|" * len(dists)]
    for law, pts in maps.items():
        for m in masses:
            cells = []
            for d in dists:
                p = pts.get((d, m))
                cells.append("" if p is None else _fmt(p["value"]) if p["kept"] else "lost")
            md.append(f"| {LAW_LABEL[law]} | {_x(m)} | " + " | ".join(cells) + " |")
    return md + [""]


def _price_words(sl) -> list[str]:
    """What DHSMC pays for its accuracy, over the same points: chattering and the arm."""
    lines = []
    for metric, what in (("torque_tv_per_s", "torque total variation"),
                         ("torque_hf_power_nm2", "high-frequency torque power (chattering)"),
                         ("arm_rmse_deg", "arm RMSE"),
                         ("shock_peak_err_mm", "peak error in the shock")):
        per = {law: aggregate([r for r in sl if r["controller"] == law],
                              ("disturbance_scale", "mass_scale"), metric) for law in CONTROLLERS}
        for other in ("id", "ismc"):
            rs = [per["dhsmc"][k]["value"] / per[other][k]["value"] for k in per["dhsmc"]
                  if k in per[other] and per["dhsmc"][k]["kept"] and per[other][k]["kept"]
                  and per[other][k]["value"] > 0]
            if rs:
                lines.append(f"- DHSMC/{LAW_LABEL[other]} {what}: median "
                             f"{statistics.median(rs):.2f} "
                             f"(from {min(rs):.2f} to {max(rs):.2f})"
                             + (" — DHSMC is worse here" if statistics.median(rs) > 1 else "")
                             + ".")
    return lines


def _ukf_table(noise_pts) -> list[str]:
    ns = sorted({n for pts in noise_pts["base_xy_rmse_mm"].values() for n in pts})
    md = ["base x-y RMSE (mm) / torque total variation (N m/s) per noise scale:", "",
          "| law | sensors | " + " | ".join(_x(n) for n in ns) + " |",
          "|---|---|" + "---|" * len(ns)]
    for (law, est), pts in sorted(noise_pts["base_xy_rmse_mm"].items()):
        tv = noise_pts["torque_tv_per_s"][(law, est)]
        md.append(f"| {LAW_LABEL[law]} | {'UKF' if est == 'ukf' else 'raw'} | " + " | ".join(
            ("" if n not in pts else f"{_fmt(pts[n]['value'])} / {_fmt(tv[n]['value'], 0)}"
             if pts[n]["kept"] else "lost") for n in ns) + " |")
    return md + [""]


def _ukf_words(noise_pts) -> list[str]:
    lines = []
    rm, tv = noise_pts["base_xy_rmse_mm"], noise_pts["torque_tv_per_s"]
    for law in CONTROLLERS:
        if (law, "ukf") not in rm or (law, "raw") not in rm:
            continue
        parts = []
        for n in sorted(set(rm[(law, "ukf")]) & set(rm[(law, "raw")])):
            u, r = rm[(law, "ukf")][n], rm[(law, "raw")][n]
            if not (u["kept"] and r["kept"]):
                parts.append(f"at {_x(n)} " + ("the raw run lost its footing, the UKF run "
                                                "kept it" if u["kept"] else
                                                "the UKF run lost its footing"
                                                + (", the raw run kept it" if r["kept"] else
                                                   ", so did the raw run")))
                continue
            hf = noise_pts.get("torque_hf_power_nm2", {})
            hf_u, hf_r = (hf.get((law, e), {}).get(n, {}).get("value", math.nan)
                          for e in ("ukf", "raw"))
            parts.append(f"at {_x(n)} RMSE {u['value'] / r['value']:.2f}x, torque TV "
                         f"{tv[(law, 'ukf')][n]['value'] / tv[(law, 'raw')][n]['value']:.2f}x"
                         + (f", HF torque power {hf_u / hf_r:.3f}x"
                            if math.isfinite(hf_u) and hf_r > 0 else ""))
        if parts:
            lines.append(f"- {LAW_LABEL[law]}, UKF / raw: " + "; ".join(parts) + ".")
    return lines


def _margin_words(margins: dict) -> list[str]:
    """DHSMC's noise margin against the others', per kind of sensing."""
    lines = []
    for est, what in (("raw", "On the raw sensors"), ("ukf", "With the UKF")):
        d = margins.get(f"dhsmc_{est}")
        others = {law: margins[f"{law}_{est}"] for law in ("ismc", "id")
                  if f"{law}_{est}" in margins}
        if d is None or not others or not math.isfinite(d[0]):
            continue
        below = [LAW_LABEL[k] for k, v in others.items() if math.isfinite(v[0]) and v[0] > d[0]]
        above = [LAW_LABEL[k] for k, v in others.items() if not math.isfinite(v[0]) or v[0] < d[0]]
        if below:
            lines.append(f"- {what}, DHSMC keeps its footing up to a smaller noise than "
                         f"{' and '.join(below)} ({_boundary_text(*d)} against "
                         + ", ".join(_boundary_text(*others[k.lower()]) for k in below)
                         + "): a loss for DHSMC.")
        elif above:
            lines.append(f"- {what}, DHSMC keeps its footing up to a larger noise than "
                         f"{' and '.join(above)}.")
        else:
            lines.append(f"- {what}, DHSMC's noise margin equals the others' "
                         f"({_boundary_text(*d)}).")
    return lines


def _delay_words(delay_pts: dict) -> list[str]:
    """DHSMC against each other law at each command delay."""
    lines = []
    d = delay_pts.get("dhsmc")
    if d is None:
        return lines
    for other in ("ismc", "id"):
        o = delay_pts.get(other)
        if o is None:
            continue
        parts, losses = [], []
        for k in sorted(set(d) & set(o)):
            if d[k]["kept"] and o[k]["kept"]:
                r = d[k]["value"] / o[k]["value"]
                parts.append(f"{k}: {r:.2f}x")
                if r > 1:
                    losses.append(k)
        if parts:
            lines.append(f"- DHSMC/{LAW_LABEL[other]} base RMSE by delay (periods) — "
                         + ", ".join(parts) + "."
                         + (f" DHSMC loses from {losses[0]} periods on." if losses else ""))
    return lines
