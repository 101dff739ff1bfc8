"""Every figure the docs quote comes from a results file (issue 29 §2, issue 26 item 2).

tools/doc_figures.py fills each ``<!--fig:SOURCE.KEY-->...<!--/fig-->`` marker of README.md and
docs/*.md from docs/results/bench/SOURCE.json, docs/results/tests/SOURCE.json or the committed
tune report. These tests fail when a page's figure differs from its source (a number edited by
hand, or a results file rewritten without `make readme`), when a marker names no figure, when
a results file does not say where its figures come from, and when a page of measured figures
(`CHECKED_PAGES`) quotes a measurement-looking number (a unit, or a decimal) that is neither
a marker nor on the short allow-list of constants (`CONSTANTS`, `input_scales`).
"""
from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.core  # files only: no ROS, no simulation


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


df = _tool("doc_figures")


def test_every_figure_on_the_pages_is_its_sources():
    found = df.run(check=True)
    assert not found, "\n".join(found) + "\n(run `make readme` or tools/doc_figures.py)"
    assert len(df.used_keys()) > 500  # the pages' figures are markers (about 580 today)


@pytest.mark.parametrize("page", df.CHECKED_PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_measured_figure_is_typed_in(page):
    found = df.unsourced(page, df.allowed_patterns())
    assert not found, ("measured figures without a source (put each in a results file and "
                       "quote it with <!--fig:SOURCE.KEY-->, or, for a constant, extend "
                       "tools/doc_figures.CONSTANTS with the reason):\n" + "\n".join(found))


@pytest.mark.parametrize("page", df.PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_marker_where_markdown_shows_it_as_text(page):
    """An HTML comment in a code span, a heading, or a link's or picture's text is shown as
    written (or changes the heading's anchor): a figure there cannot be a marker."""
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    bad = [m.group(0)[:80] for pattern in (df.CODE_SPAN, r"^#+ .*$", r"!?\[[^\]]*\]\(")
           for m in re.finditer(pattern, text, flags=re.M) if df.MARKER.search(m.group(0))]
    assert not bad, bad


def test_every_allowed_constant_is_still_quoted():
    """An allow-list entry that matches nothing is dead weight that could later hide a figure."""
    text = "\n".join(df.prose_for_figures(p.read_text()) for p in df.CHECKED_PAGES)
    dead = [pattern for pattern, _ in df.CONSTANTS if not re.search(pattern, text)]
    assert not dead, dead


def test_every_results_file_states_its_provenance():
    sources = df.load_sources()
    assert {"pipeline", "delay", "stall_pause", "noise_robustness"} <= set(sources)
    for name, data in sources.items():
        assert data["command"] and data["measured"] and data["provenance"], name
        assert "cpus" in data["machine"] and "load_average" in data["machine"], name
        assert data["figures"], f"{name}.json quotes nothing"
    # every figure of a file seeded by hand is quoted somewhere (a stale key is found, not
    # kept); a file a bench writes may hold more than the pages quote
    used = df.used_keys()
    unused = [f"{n}.{k}" for n, d in sources.items() if d["provenance"].startswith("seeded")
              for k in d["figures"] if f"{n}.{k}" not in used]
    assert not unused, unused


def test_a_changed_figure_fails_the_check(tmp_path, monkeypatch):
    """The mechanism itself: a page whose figure was edited by hand, and a results file whose
    figure changed, are both reported, naming the page and the key; --fill rewrites the page."""
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "demo.json").write_text(json.dumps({
        "command": "bench/x.py", "measured": "now", "machine": {"cpus": 2, "load_average": 1},
        "provenance": "a test", "figures": {"chain_ms": 0.948, "range_pct": [1.0, 1.5]}}))
    page = tmp_path / "page.md"
    page.write_text("costs <!--fig:demo.chain_ms .2f-->0.95<!--/fig--> ms, "
                    "<!--fig:demo.range_pct .1f-->1.0–1.6<!--/fig--> % late\n")
    monkeypatch.setattr(df, "SOURCE_DIRS", (bench,))
    monkeypatch.setattr(df, "REPO", tmp_path)
    found = df.run(check=True, pages=[page])
    assert found == ["page.md: demo.range_pct: the page says '1.0–1.6', its source '1.0–1.5'"]
    df.run(check=False, pages=[page])
    assert "1.0–1.5<!--/fig--> % late" in page.read_text()
    assert df.run(check=True, pages=[page]) == []
    page.write_text("<!--fig:demo.nothing-->1<!--/fig-->")
    with pytest.raises(df.FigureError, match="no figure nothing in demo.json"):
        df.run(check=True, pages=[page])


def test_the_detector_finds_typed_in_figures(tmp_path, monkeypatch):
    allowed = df.allowed_patterns()
    monkeypatch.setattr(df, "REPO", tmp_path)
    page = tmp_path / "p.md"
    page.write_text("one 2 ms period; costs 0.95 ms, RTF 1.82, 14.7 % late at 0.25x;\n"
                    "`0.5 ms` in code, <!--fig:a.b-->3.1<!--/fig--> mm quoted\n"
                    "```\n1.23 ms in a block\n```\n")
    found = [f.split(": ", 1)[1].split(" in ")[0] for f in df.unsourced(page, allowed)]
    assert found == ["'0.95 ms'", "'1.82'", "'14.7 %'"]


def test_report_figures_read_the_tune_report_by_row_and_column():
    rep = df.report_figures(df.REPORTS["tune_report"])
    scores = "scores_hand_tuned_against_tuned"
    # the row as the report writes it: | DHSMC | hand-tuned | J | R | r | lost | J | R | r | lost |
    row = next(line for line in df.REPORTS["tune_report"].read_text().splitlines()
               if line.startswith("| DHSMC | hand-tuned |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert rep[f"{scores}.dhsmc.hand_tuned.R"] == cells[3]  # R and r are two columns
    assert rep[f"{scores}.dhsmc.hand_tuned.r"] == cells[4]
    assert rep[f"{scores}.dhsmc.hand_tuned.R_2"] == cells[7]  # the held-out half's R
    assert cells[3] != cells[4] or cells[3] != cells[7]  # (a row that could tell them apart)


def test_a_bench_writes_a_results_file_the_pages_can_quote(tmp_path):
    sys.path.insert(0, str(REPO / "bench"))
    try:
        import bench_results
    finally:
        sys.path.remove(str(REPO / "bench"))
    path = bench_results.write_results("x", {"a_ms": 0.5, "r": [1, 2]}, command="bench/x.py",
                                       provenance="a test", baseline={"a_ms": 1.0},
                                       directory=tmp_path, fill_docs=False)
    data = json.loads(path.read_text())
    assert set(df.PROVENANCE_KEYS) <= set(data)
    assert data["machine"]["cpus"] >= 1 and len(data["machine"]["load_average"]) == 3
    with pytest.raises(ValueError, match="figures"):
        bench_results.write_results("y", {"a": {"nested": 1}}, command="c", provenance="p",
                                    directory=tmp_path, fill_docs=False)


def _bench(name: str):
    """bench/<name>.py as a module (registered: its dataclasses look themselves up)."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", REPO / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    path = list(sys.path)
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path[:] = path  # a bench puts bench/ first on the path: not for the other tests
    return module


def _quoted(source: str) -> set[str]:
    return {k.split(".", 1)[1] for k in df.used_keys() if k.split(".", 1)[0] == source}


LAWS = ("dhsmc", "ismc", "id")


def test_bench_delay_writes_every_figure_the_pages_quote():
    """A bench run with --write-results replaces its file: every key the pages quote from it
    must be one the bench writes (else the next run leaves the page naming a missing
    figure). Synthetic results in the bench's own shape."""
    delays = list(range(7))
    results = {(law, d, c): {"base_xy_rmse_mm": 0.4 + d / 10, "kept_footing": c or d < 3,
                             "torque_tv_per_s": 500.0}
               for law in LAWS for d in delays for c in (True, False)}
    written = _bench("delay").figures(results, list(LAWS), delays)
    assert _quoted("delay") <= set(written), _quoted("delay") - set(written)
    assert written["dhsmc.uncompensated_falls_from_periods"] == 3


def test_bench_controller_cost_writes_every_figure_the_pages_quote():
    measured = {(d, law): {"old": 170.0, "new": 62.0, **({"prediction": 280.0} if d else {})}
                for d in (0, 2) for law in LAWS}
    written = _bench("controller_cost").figures(measured, 2)
    assert _quoted("controller_cost") <= set(written), _quoted("controller_cost") - set(written)
    assert written["no_delay.compute_ms"] == [0.062, 0.062]


def test_bench_stall_pause_writes_every_figure_the_pages_quote():
    results = {(law, f, p): {"kept_footing": p < 0.5, "margin_mm": 96.9, "slip_mm": 0.6,
                             "held_margin_mm": 96.9, "held_slip_mm": 0.5,
                             "drive_hold_s": 0.015 + p / 4}
               for law in LAWS for f in (0.25, 1.0) for p in (0.1, 0.5, 2.0)}
    written = _bench("stall").pause_figures(results)
    assert _quoted("stall_pause") <= set(written), _quoted("stall_pause") - set(written)
    assert written["p0_1.held_ms"] == [40, 40] and written["dhsmc.p2.footing"] == "lost"


@pytest.mark.parametrize("slowdown", (1.0, 1.5))
def test_bench_pipeline_writes_every_figure_the_pages_quote(slowdown):
    chain = {"total": 0.95, "total_wall": 1.75, "critical": 0.6, "critical_wall": 1.1,
             "nodes": {"sim_node": 0.26, "estimator_node": 0.47, "controller_node": 0.21}}
    free = {(False, "auto"): {"late": 1.0}, (False, "0"): {"late": 0.9},
            (True, "auto"): {"late": 0.0}}
    recorded = {"late": 4.2, "recording": {"rtf": 1.0, "late_pct": 1.0, "measurements": 4451,
                                           "missing": {"/joint_states": 0}}}
    ctrl = {"cpu": {"compute": 0.065, "reference lookup": 0.005, "law": 0.011,
                    "robot terms": 0.023, "inverse dynamics": 0.021}, "mj_step_ms": 0.018}
    pipeline = _bench("pipeline")
    written = pipeline.figures(
        chain=chain, chain_raw=chain, slowed=slowdown > 1, inproc={False: {"rtf": 1.8},
                                                                   True: {"rtf": 2.8}},
        bare={"rtf": 20.0}, multi={"rtf": 0.84, "p50": 1.05, "p99": 3.6}, free=free,
        recorded=recorded, est={"ours": {"cpu_median_ms": 0.26},
                                "plain": {"cpu_median_ms": 5.2}},
        ctrl=ctrl, cell={"cpu_s": 1.9, "first_cpu_s": 2.4}, load_average=1.3, wall_s=90.0,
        multi_normal={"rtf": 0.9})
    name = pipeline.results_name(slowdown)
    assert name == ("pipeline" if slowdown == 1.0 else "pipeline_slowdown_1_5")
    assert _quoted(name) <= set(written), _quoted(name) - set(written)


def test_bench_estimator_writes_every_figure_the_pages_quote():
    steps = {"core": {"old": 0.51, "new": 0.29}, "dynamics": {"old": 0.11, "new": 0.11}}
    written = _bench("estimator").figures(steps)
    assert _quoted("estimator") <= set(written), _quoted("estimator") - set(written)
    assert written["rest_ms"] == 0.18
