"""The README's and docs/results.md's results from `make demo`'s metrics (issue 29).

``python tools/readme_results.py [--from results/metrics.json] [--check]``

Writes, between the marker comments ``<!-- readme_results:NAME begin ... -->`` and
``<!-- readme_results:NAME end -->``, the blocks generated from the committed metrics file
``docs/results/metrics.json`` (a list of `tripod-analyze` metrics, one per run of
`tripod_bringup.demo.RUNS`): the headline sentence and the results table of README.md, the
same table, the figures of the paper's claims and the metric definitions of docs/results.md.
With ``--from FILE`` it first copies FILE (and the ``demo_timing.json`` beside it, if any)
into docs/results/, and the run's figures shown by the pages into docs/figures/ (`make demo`
and `make readme` do, from results/). With ``--check`` it
writes nothing and exits 1, naming the file and the block, where a document differs from
what the committed metrics give (`tests/test_docs.py` runs the same check). Exit 2: a
missing metrics file or marker.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
METRICS = REPO / "docs" / "results" / "metrics.json"
TIMING = "demo_timing.json"
FIGURES_DIR = REPO / "docs" / "figures"
# the figures of the same run, copied beside its metrics so that the pages show one run
FIGURES = ("base_xy.png", "com_support.png", "tracking_errors.png", "estimation.png",
           "robot_dhsmc_ukf.png", "robot_dhsmc_ukf.gif")
README = REPO / "README.md"
RESULTS_PAGE = REPO / "docs" / "results.md"

# (metric, column heading, format) of the README's table: the comparison's essentials; every
# metric of a run is in metrics.json and in results/report.md
COLUMNS = (
    ("base_xy_rmse_mm", "base x-y RMSE (mm)", "{:.2f}"),
    ("shock_peak_err_mm", "peak in shock (mm)", "{:.2f}"),
    ("load_mean_err_mm", "mean under load (mm)", "{:.2f}"),
    ("arm_rmse_deg", "arm RMSE (°)", "{:.2f}"),
    ("settling_time_s", "settling after shock (s)", None),  # `settling`
    ("torque_tv_per_s", "τ total variation (N m/s)", "{:.0f}"),
    ("com_margin_min_mm", "CoM margin min (mm)", "{:.1f}"),
    ("foot_slip_max_mm", "foot slip max (mm)", "{:.2f}"),
    ("kept_footing", "kept footing", None),
    ("est_raw_q_ratio", "est/raw q RMSE", "{:.2f}"),
    ("est_raw_qd_ratio", "est/raw q̇ RMSE", "{:.2f}"),
    ("est_base_xy_rmse_mm", "est base x-y RMSE (mm)", "{:.2f}"),
)


class DocsError(Exception):
    """A missing metrics file, run or marker: one line for the user."""


def run_labels() -> dict[str, str]:
    """Run name -> its label in the table, from the demo's own list of runs."""
    from tripod_bringup.demo import RUNS
    return {r.name: f"{r.controller.upper()}" + (f" + {r.sensors}" if r.sensors.startswith("UKF")
                                                  else f", {r.sensors}") for r in RUNS}


def load_metrics(path: Path = METRICS) -> dict[str, dict]:
    """{run name: metrics} in the demo's order; DocsError if a run of the demo is missing."""
    if not path.is_file():
        raise DocsError(f"{path}: no metrics file (run make demo, then make readme)")
    by_run = {m["recording"]: m for m in json.loads(path.read_text())}
    missing = [n for n in run_labels() if n not in by_run]
    if missing:
        raise DocsError(f"{path}: no metrics for the demo's runs {', '.join(missing)} "
                        f"(it has {', '.join(by_run)})")
    return {n: by_run[n] for n in run_labels()}


def settling(value, band_mm: float) -> str:
    """settling_time_s as the table says it: 0 never left the band, None never back in."""
    if value is None:
        return f"never (outside {band_mm:g} mm)"
    if value == 0:
        return f"0 (stays in {band_mm:g} mm)"
    return f"{value:.2f}"


def cell(m: dict, key: str, fmt: str | None, band_mm: float) -> str:
    from tripod_bringup.analysis.report import format_cell
    if key == "settling_time_s":
        return settling(m.get(key), band_mm)
    return format_cell(m.get(key), fmt or "{}")


def table(runs: dict[str, dict]) -> str:
    from tripod_bringup.analysis.run_data import AnalysisConfig
    band = AnalysisConfig.settle_band_mm
    labels = run_labels()
    lines = ["| run | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
             "|---|" + "---|" * len(COLUMNS)]
    for name, m in runs.items():
        lines.append(f"| {labels[name]} | "
                     + " | ".join(cell(m, k, f, band) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


def _mm(x: float) -> str:
    return f"{x:.2f} mm"


def headline(runs: dict[str, dict]) -> str:
    d, i, s = runs["dhsmc_ukf"], runs["id_ukf"], runs["ismc_ukf"]
    margin = min(m["com_margin_min_mm"] for m in runs.values())
    kept = sum(bool(m["kept_footing"]) for m in runs.values())
    return (f"**Headline** (`make demo`, seed 0): on the UKF's estimate, DHSMC tracks the base "
            f"with {_mm(d['base_xy_rmse_mm'])} RMSE through the shock and the load, against "
            f"{_mm(s['base_xy_rmse_mm'])} for ISMC and {_mm(i['base_xy_rmse_mm'])} for inverse "
            f"dynamics; the UKF cuts DHSMC's torque total variation "
            f"{runs['dhsmc_raw']['torque_tv_per_s'] / d['torque_tv_per_s']:.0f}-fold against "
            f"the raw sensors; the robot kept its footing in {kept} of {len(runs)} runs, the "
            f"centre of mass at least {margin:.1f} mm inside the support triangle.")


def load_timing(path: Path = METRICS.parent / TIMING) -> dict | None:
    """The demo's ``demo_timing.json`` beside the metrics, None where there is none."""
    return json.loads(path.read_text()) if path.is_file() else None


def timing(t: dict | None) -> str:
    """The committed demo's wall time, as `tripod-demo` measured it."""
    if t is None:
        return "(No `demo_timing.json` beside the committed metrics.)"
    walls = [r["wall_s"] for r in t["runs"].values()]
    rtfs = [r["real_time_factor"] for r in t["runs"].values()]
    return (f"The demo whose results are committed here took {t['wall_s']:.0f} s of wall time "
            f"({t['finished']}): each run {min(walls):.0f}–{max(walls):.0f} s at a real-time "
            f"factor of {min(rtfs):.2f}–{max(rtfs):.2f}, start-up included, and "
            f"{t['analysis_s']:.0f} s of analysis after the last (`docs/results/{TIMING}`). "
            "Lock-step is paced by the loop's round trip, so a loaded machine takes longer but "
            "runs the same scenario.")


def claims(runs: dict[str, dict]) -> str:
    """The paper's claims as this run's figures say them (docs/results.md)."""
    from tripod_bringup.analysis.run_data import AnalysisConfig
    band = AnalysisConfig.settle_band_mm
    d, s, i = runs["dhsmc_ukf"], runs["ismc_ukf"], runs["id_ukf"]
    raw, own = runs["dhsmc_raw"], runs["dhsmc_ukf_no_mocap"]

    def settles(m):
        t = m["settling_time_s"]
        return (f"never leaves the {band:g} mm band" if t == 0 else
                f"is still outside the {band:g} mm band at the end" if t is None else
                f"settles back into {band:g} mm after {t:.2f} s")
    return "\n".join([
        f"- DHSMC against ID: base error under the constant load {_mm(d['load_mean_err_mm'])} "
        f"against {_mm(i['load_mean_err_mm'])}, peak in the shock "
        f"{_mm(d['shock_peak_err_mm'])} against {_mm(i['shock_peak_err_mm'])}; DHSMC "
        f"{settles(d)}, ID {settles(i)}.",
        f"- DHSMC against ISMC: base RMSE {_mm(d['base_xy_rmse_mm'])} against "
        f"{_mm(s['base_xy_rmse_mm'])}, peak in the shock {_mm(d['shock_peak_err_mm'])} against "
        f"{_mm(s['shock_peak_err_mm'])}; ISMC {settles(s)}; arm RMSE {d['arm_rmse_deg']:.2f}° "
        f"against ISMC's {s['arm_rmse_deg']:.2f}°.",
        f"- The UKF against the raw sensors (DHSMC): joint position and velocity errors "
        f"{d['est_raw_q_ratio']:.2f} and {d['est_raw_qd_ratio']:.2f} of the raw encoders' RMSE; "
        f"torque total variation {d['torque_tv_per_s']:.0f} against "
        f"{raw['torque_tv_per_s']:.0f} N m/s; base RMSE {_mm(d['base_xy_rmse_mm'])} against "
        f"{_mm(raw['base_xy_rmse_mm'])}.",
        f"- Without motion capture (encoders and IMU only): base estimate "
        f"{_mm(own['est_base_xy_rmse_mm'])} RMSE off the truth ({_mm(d['est_base_xy_rmse_mm'])} "
        f"with it); DHSMC's base RMSE {_mm(own['base_xy_rmse_mm'])}.",
        f"- The centre of mass: at least "
        f"{min(m['com_margin_min_mm'] for m in runs.values()):.1f} mm inside the support "
        f"triangle over all runs; footing kept in "
        f"{sum(bool(m['kept_footing']) for m in runs.values())} of {len(runs)}.",
    ])


def definitions() -> str:
    from tripod_bringup.analysis.report import definitions_table
    return definitions_table()


def blocks(runs: dict[str, dict]) -> dict[Path, dict[str, str]]:
    """What each document's generated blocks hold."""
    t = table(runs)
    return {README: {"headline": headline(runs), "timing": timing(load_timing()), "table": t},
            RESULTS_PAGE: {"table": t, "claims": claims(runs), "definitions": definitions()}}


def begin_marker(name: str) -> str:
    return (f"<!-- readme_results:{name} begin (generated by tools/readme_results.py: "
            "do not edit) -->")


def end_marker(name: str) -> str:
    return f"<!-- readme_results:{name} end -->"


def fill(text: str, name: str, content: str, where: Path) -> str:
    """``text`` with block ``name`` replaced by ``content``; DocsError without its markers."""
    b, e = begin_marker(name), end_marker(name)
    if text.count(b) != 1 or text.count(e) != 1 or text.index(b) > text.index(e):
        raise DocsError(f"{where}: expected one '{b}' followed by one '{e}'")
    head, rest = text.split(b)
    _, tail = rest.split(e)
    return f"{head}{b}\n{content}\n{e}{tail}"


def generated(runs: dict[str, dict]) -> dict[Path, str]:
    """Each document as the committed metrics make it."""
    out = {}
    for path, named in blocks(runs).items():
        text = path.read_text()
        for name, content in named.items():
            text = fill(text, name, content, path)
        out[path] = text
    return out


def stale(runs: dict[str, dict]) -> list[str]:
    """'<file>: block <name>' for every generated block that differs from its document."""
    found = []
    for path, named in blocks(runs).items():
        text = path.read_text()
        for name, content in named.items():
            if fill(text, name, content, path) != text:
                found.append(f"{path.relative_to(REPO)}: block {name}")
    return found


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/readme_results.py",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", metavar="METRICS.json", default=None,
                    help="copy this metrics file (e.g. results/metrics.json) and the "
                    f"{TIMING} beside it into docs/results/, its figures into docs/figures/, first")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if a document differs from the metrics")
    opts = ap.parse_args(argv)
    try:
        if opts.source:
            src = Path(opts.source)
            if not src.is_file():
                raise DocsError(f"{src}: no such metrics file (run make demo first)")
            METRICS.parent.mkdir(parents=True, exist_ok=True)
            load_metrics(src)  # a file without the demo's runs is refused before the copy
            shutil.copyfile(src, METRICS)
            if (src.parent / TIMING).is_file():
                shutil.copyfile(src.parent / TIMING, METRICS.parent / TIMING)
            for name in FIGURES:
                if (src.parent / name).is_file():
                    shutil.copyfile(src.parent / name, FIGURES_DIR / name)
        runs = load_metrics()
        if opts.check:
            found = stale(runs)
            for f in found:
                print(f"{f} differs from {METRICS.relative_to(REPO)} (make readme)",
                      file=sys.stderr)
            return 1 if found else 0
        for path, text in generated(runs).items():
            if path.read_text() != text:
                path.write_text(text)
                print(f"wrote {path.relative_to(REPO)}")
    except DocsError as exc:
        print(f"tools/readme_results.py: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
