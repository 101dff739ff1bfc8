"""Every measured figure the docs quote, filled from the results file it comes from (issue 29 §2,
issue 26 item 2).

``python tools/doc_figures.py [--check]``

A figure in README.md or docs/*.md is written between two marker comments, invisible on the
rendered page::

    0.948 ms  ->  <!--fig:pipeline.chain.cpu_ms-->0.948<!--/fig--> ms
                  <!--fig:pipeline.chain.cpu_ms .2f-->0.95<!--/fig--> ms   (a format of its own)

``pipeline.chain.cpu_ms`` names figure ``chain.cpu_ms`` of the results file
``docs/results/bench/pipeline.json`` (or ``docs/results/tests/pipeline.json``), written by a
bench run with ``--write-results`` (`bench/bench_results.py`) or by hand from a run's printed
output, with its provenance: the command, when, the machine (CPUs, load average) and how the
figures were obtained. A figure whose source is a test's measured value lives in
``docs/results/tests/``; where the test reproduces it, the test checks its measurement against
the file (tests/tripod_bringup/test_scenario_regression.py,
tests/tripod_bringup/test_noise_robustness.py,
tests/tripod_estimator/test_estimator_on_terrain.py). ``tune_report`` names the committed
`make tune` report, docs/results/tune_report.md, read as it is (see `report_figures`);
``metrics`` the committed `make demo` metrics, docs/results/metrics.json
(``metrics.dhsmc_ukf.base_xy_rmse_mm``), ``demo_timing`` its docs/results/demo_timing.json
(`demo_timing`). The text between the markers is the value formatted
by the marker's format (a Python format spec; a list is a range, its ends joined by "–"),
else by the shortest form that gives the value back.

Without ``--check`` it rewrites every marker's text from its source (`make readme` runs it
after tools/readme_results.py, a bench with ``--write-results`` after writing its file). With
``--check`` it writes nothing and exits 1, naming the page, the figure, what the page says and
what its source says, and every measurement-looking number of a page that is neither a marker
nor an allowed constant (`CONSTANTS`) (`tests/test_doc_figures.py` runs the same checks).
Exit 2: a marker naming no figure, or a malformed results file.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "docs" / "results"
SOURCE_DIRS = (RESULTS / "bench", RESULTS / "tests")
REPORTS = {"tune_report": RESULTS / "tune_report.md"}
METRICS = RESULTS / "metrics.json"  # `make demo`'s, source ``metrics``
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
# what every results file states besides its figures: how they were obtained
PROVENANCE_KEYS = ("command", "measured", "machine", "provenance", "figures")

# a figure's text holds no '<': a marker never runs into the next one
MARKER = re.compile(r"<!--fig:([\w.#-]+)(?: ([^>]*?))?-->([^<]*)<!--/fig-->")
NUMBER = re.compile(r"(?<![\w.])[−-]?\d+(?:\.\d+)?")


class FigureError(Exception):
    """A marker naming no figure, or a malformed results file: one line for the user."""


def load_sources() -> dict[str, dict]:
    """{source name: results file's content}, from docs/results/bench/ and tests/."""
    out = {}
    for d in SOURCE_DIRS:
        for path in sorted(d.glob("*.json")):
            if path.stem in out:
                raise FigureError(f"{path}: a second results file named {path.stem}")
            data = json.loads(path.read_text())
            missing = [k for k in PROVENANCE_KEYS if k not in data]
            if missing:
                raise FigureError(f"{path.relative_to(REPO)}: no {', '.join(missing)} "
                                  f"(a results file states {', '.join(PROVENANCE_KEYS)})")
            out[path.stem] = data
    return out


def _slug(text: str) -> str:
    """Lower case, runs of other characters to '_'; a one-letter name keeps its case (the
    tune report's R and r are two columns)."""
    text = re.sub(r"`|\*", "", text).strip()
    if len(text) == 1:
        return text
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def report_figures(path: Path) -> dict[str, str]:
    """The figures of a generated markdown report, by position, as the report writes them.

    Every table cell: ``<section>.<row>.<column>`` with section the slug of the heading above
    the table, row the slug of the row's first cell and of the first word of its second
    (``dhsmc.tuned``), column the slug of the header (a repeated header gets ``_2``); a cell
    holding several numbers is also ``...#i``, its i-th number (from 1). Every section's prose
    (tables left out): ``<section>.text#i``. The value is the report's text.
    """
    out: dict[str, str] = {}
    section, header, prose = "top", None, []

    def add(key, text):
        nums = NUMBER.findall(text)
        if len(nums) == 1 and NUMBER.fullmatch(text.strip()):
            out[key] = text.strip()
        for i, n in enumerate(nums, 1):
            out[f"{key}#{i}"] = n

    def flush_prose():
        add(f"{section}.text", " ".join(prose))
        prose.clear()

    for line in path.read_text().splitlines():
        if line.startswith("#"):
            flush_prose()
            section, header = _slug(line.lstrip("#")), None
        elif line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if header is None:
                header, seen = [], {}
                for c in cells:
                    s = _slug(c) or "col"
                    seen[s] = seen.get(s, 0) + 1
                    header.append(s if seen[s] == 1 else f"{s}_{seen[s]}")
            elif not set("".join(cells)) <= set("-: "):
                second = (_slug(re.split(r"[ ,(]", cells[1])[0])
                          if len(cells) > 1 and not NUMBER.match(cells[1]) else "")
                row = ".".join(p for p in (_slug(cells[0]), second) if p)
                for h, c in zip(header, cells):
                    add(f"{section}.{row}.{h}", c)
        else:
            header = None
            prose.append(line)
    flush_prose()
    return out


def demo_metrics(path: Path = METRICS) -> dict[str, float]:
    """``<run>.<metric>``: every metric of `make demo`'s committed docs/results/metrics.json
    (the README's results table, tools/readme_results.py)."""
    runs = json.loads(path.read_text()) if path.is_file() else []
    return {f"{m['recording']}.{k}": v for m in runs for k, v in m.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool)}


def demo_timing(path: Path = RESULTS / "demo_timing.json") -> dict:
    """`make demo`'s committed docs/results/demo_timing.json (what the README's timing block
    says, tools/readme_results.py): ``wall_s``, ``analysis_s``, ``finished`` and, over its
    runs, ``run_wall_s`` and ``run_rtf`` as [least, largest]."""
    if not path.is_file():
        return {}
    d = json.loads(path.read_text())
    runs = list(d["runs"].values())
    span = lambda k: [min(r[k] for r in runs), max(r[k] for r in runs)]  # noqa: E731
    return {"wall_s": d["wall_s"], "analysis_s": d["analysis_s"], "finished": d["finished"],
            "run_wall_s": span("wall_s"), "run_rtf": span("real_time_factor")}


def lookup(key: str, sources: dict[str, dict], reports: dict[str, dict[str, str]]):
    """The value of figure ``source.name``; FigureError naming what is missing."""
    source, _, name = key.partition(".")
    if source == "demo_timing":
        if name not in reports["demo_timing"]:
            raise FigureError(f"no figure {name} in docs/results/demo_timing.json")
        return reports["demo_timing"][name]
    if source == "metrics":
        if name not in reports["metrics"]:
            raise FigureError(f"no metric {name} in {METRICS.relative_to(REPO)}")
        return reports["metrics"][name]
    if source in REPORTS:
        if name not in reports[source]:
            raise FigureError(f"no figure {name} in {REPORTS[source].relative_to(REPO)}")
        return reports[source][name]
    if source not in sources:
        raise FigureError(f"no results file {source}.json in docs/results/bench or tests")
    figures = sources[source]["figures"]
    if name not in figures:
        raise FigureError(f"no figure {name} in {source}.json")
    return figures[name]


def render(value, fmt: str | None) -> str:
    """A figure as the page shows it: ``fmt`` applied (a ',' in it groups by spaces), else
    the shortest text of the value; a list is a range."""
    if isinstance(value, list):
        return "–".join(render(v, fmt) for v in value)
    if isinstance(value, str):
        if fmt and NUMBER.fullmatch(value):
            return render(float(value), fmt)
        return value
    text = (format(value, fmt).replace(",", " ") if fmt else
            str(value) if isinstance(value, int) else repr(float(value)))
    return text.replace("-", "−")  # the pages' minus sign


def fill(text: str, where: str, sources, reports) -> tuple[str, list[str]]:
    """``text`` with every marker's figure rewritten; and '<where>: <key>: page says X,
    source Y' for every one that differed."""
    diffs = []

    def sub(m):
        key, fmt, shown = m.group(1), m.group(2), m.group(3)
        try:
            want = render(lookup(key, sources, reports), fmt)
        except FigureError as exc:
            raise FigureError(f"{where}: {exc}") from None
        if shown != want:
            diffs.append(f"{where}: {key}: the page says {shown!r}, its source {want!r}")
        return f"<!--fig:{key}{' ' + fmt if fmt else ''}-->{want}<!--/fig-->"
    return MARKER.sub(sub, text), diffs


# --- figures nobody sources ---------------------------------------------------------------

# The pages whose measured figures must all come from a source (issue 29 §2).
CHECKED_PAGES = PAGES
UNITS = (r"(?:ms|µs|us|%|mm|cm|m|x|×|s|MB|kB|GB|Hz|kHz|N m/s|N m|min|h|°|kg|rad/s²|rad/s|"
         r"periods|messages|cells|runs|trials|seeds|workers)")
# a number with a unit of measurement, or any decimal number (a ratio, a real-time factor)
MEASUREMENT = re.compile(
    rf"(?<![\w.−-])−?\d+(?:\.\d+)?(?:\s?[–-]\s?\d+(?:\.\d+)?)?\s?{UNITS}(?![\w²])"
    r"|(?<![\w.−])−?\d+\.\d+")


# Numbers on these pages that are not measurements: (pattern, why). A pattern matches a
# phrase; every number inside a match is left as written. Kept short: a measured figure never
# belongs here (it belongs in a results file), and tests/test_doc_figures.py fails on an entry
# that no longer matches anything.
CONSTANTS = [
    (r"\b2 ms(?= (?:control )?period)|\b2 ms(?= \(|\))|per 2 ms|2 ms control period",
     "the control period (config/scenario.yaml control_period_s; test_pinned_constants)"),
    (r"7\.3 s|3650 periods|the 9 cm square|9 cm square|go to 90°|a 3 N m shock|1\.0 to 1\.25 s|"
     r"1\.5 N m\s+load from 1\.5 s|(?:unknown|with a) 1 kg payload|scenario's 3 N m|"
     r"(?:κ × |a |for κ × )3 N m|3 N m (?:on|disturbance)"
     r"|0\.2 s segment|at 2\.0 s|from 1\.5 s|to 1\.25 s\b|at t = 1\.[06] s|at 2 s\b",
     "the paper scenario and its disturbance schedule (config/scenario.yaml; pinned by "
     "test_pinned_constants), and the times an experiment acts at"),
    (r"6 N m(?: hip-yaw)? motor|arm joint 3's 3 N m|up to 1\.5 kg|9 N m\s+shock|7\.5 N m",
     "the MJCF torque limits (test_pinned_constants) and the scaled disturbance they face"),
    (r"slip(?:s|ped)? 3 mm|(?:> |the )3 mm(?: limit)?|3 cm below|50 mm requirement|the 1 mm band|"
     r"inradius (?:is )?150 mm|100 mm × |1 mm (?:band|motion-capture)|within 2 mm|target 2 mm",
     "the footing and settling thresholds (AnalysisConfig, metrics.py) and the issues' targets"),
    (r"every 2 s|0\.5 s (?:ahead|plus)|100× the wall|50 ms older|\(25, 50 ms\)|= 10 ms|"
     r"after 0\.1 s|"
     r"0\.01 s sim, 5 periods|\(10 %\)|lease \(20 s\)|\(512 MB\)|30, 0\.5\)|every 10 ms|"
     r"\b25 periods on|within 1 mm of the truth|the 0\.5 s\b|at most 25 periods\s+old",
     "node parameter defaults and the middleware's lease, as config/*.yaml and the nodes set "
     "them (the test states each file's value)"),
    (r"500 Hz|50 Hz|1 mrad, 0\.1 rad/s|Λ = 25 rad/s|Kp 2500, Kd 125|0\.8 σ²|nominal 0\.11 m|"
     r"10 cm boxes|5 cm below|up to 10°|−0\.14 to \+0\.2 m|0\.1 rad inside|3 cm cube|"
     r"r sin 10° = 2\.6 mm|0\.45 mm sink",
     "sensor rates and noise, gains and model dimensions of the shipped config and MJCF, and "
     "a closed-form property a test states (the 0.8 σ² of white noise)"),
    (r"Λ T ≤ 0\.2, σ T ≤ 0\.5 and ω T ≤ 0\.4|κ ∈ \[1\.1, 2\]|a 10 % margin|1\.5 × the bound|"
     r"factor 10|up to 10x|1\.1 ≤|95 %\s+(?:interval|CI)",
     "the tuning space's bounds (tripod_bringup/sweep/tune_space.py, config/tune.yaml)"),
    (r"≤ 1\.0 ms, critical path ≤ 0\.6 ms|RTF ≥ 0\.99, < 0\.5 % late|≤ 0\.6 ms \(moonshot "
     r"0\.3\)|≤ 0\.3 ms|≤ 2\.5 s|≤ 60 s|≥ 50 %|≤ 15 us|< 5 %|< 2 %|< 0\.5 % aimed|under 1 %|"
     r"1\.5x over",
     "issue 24's and 25's targets, and the rate advice's rule "
     "(tripod_bringup/launch/rate_advice.py)"),
    (r"Python 3\.11|a 300 s timeout|License 2\.0|127\.0\.0\.1|1e-\d+|\d+\.\d+\.\d+(?:\.\d+)?|"
     r"§ \d+\.\d+",
     "versions, addresses, the paper's section numbers and tolerances of the code, not figures"),
    (r"(?s)\| base \(cylinder r 0\.12.*?\*\*8\.05\*\*|base 0\.11 m high.*?0\.02 N m s damping|"
     r"10, a 4 ms\s+and two|1 kHz",
     "the MJCF's own definition: masses, lengths, limits, the stance keyframe, the contact "
     "parameters (tests/tripod_description/test_robot_model.py pins the total mass and the "
     "stance's reach)"),
    (r"= 1\.5 × the disturbanc|= 1\.5 ε|ds/dt = −100 s|a 2 ms grid|arm joints 1 and 3 to 90°|"
     r"the next 500 periods|"
     r"encoders 500 Hz, 1 mrad, 0\.1 rad/s; IMU 250 Hz; base pose 100 Hz, 1 mm|"
     r"target 85 %|targets are below 0\.5 and 0\.3|bounds it at 0\.7 mm|"
     r"queues of 1000 per topic, 2 s at 500 Hz|in 2 ms batches|every 0\.1 s|\(default 4 s\)|"
     r"\(2 s\)|stretched 0\.25 s|beyond 0\.1 s",
     "the shipped gains' rule, the sensor defaults, node and recorder parameters, the tests' "
     "own bounds and the reviewer's mutant (config/*.yaml, the nodes, tests/, issue 26)"),
]


def input_scales() -> set[float]:
    """The factors an experiment is asked to run at: the sweep and tuning grids' axis values
    (config/sweep*.yaml, config/tune.yaml) and the rate advice's ladder. A number quoted with
    an 'x' is such an input, not a measured ratio, only if it is one of these, written without
    trailing zeros (a ratio is quoted with two decimals: 0.81x)."""
    import yaml
    values: set[float] = {1.0}

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k.endswith("_scale"):
                    values.update(float(x) for x in (v if isinstance(v, list) else [v])
                                  if isinstance(x, (int, float)))
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    for name in ("sweep.yaml", "sweep_terrain.yaml", "tune.yaml"):
        walk(yaml.safe_load((REPO / "config" / name).read_text()))
    sys.path.insert(0, str(REPO / "src" / "tripod_bringup"))
    from tripod_bringup.launch.rate_advice import FACTOR_LADDER
    return values | set(FACTOR_LADDER) | {1.5}  # 1.5: bench/slowdown.py's --slowdown 1.5


def allowed_patterns() -> list[tuple[str, str]]:
    """`CONSTANTS` and the input scales as (pattern, reason)."""
    scales = "|".join(sorted({re.escape(f"{v:g}") for v in input_scales()}, key=len,
                             reverse=True))
    return [*CONSTANTS, (rf"(?<![\w.])(?:{scales})(?:x|×)(?![\w.])",
                         "an input scale of a grid or a run (input_scales)")]


# a code span, which may run over a line break but not over a paragraph's end
CODE_SPAN = r"`(?:[^`\n]|\n(?!\n))*`"


def _blank(m: re.Match) -> str:
    return re.sub(r"[^\n]", " ", m.group(0))


def prose_for_figures(text: str) -> str:
    """``text`` with what is not a quoted figure blanked (same length, same lines): code
    blocks and spans, the figure markers, tools/readme_results.py's generated blocks, links'
    targets, HTML comments."""
    for pattern in (r"^```.*?^```", r"<!-- readme_results:(\w+) begin.*?readme_results:\1 end -->",
                    MARKER.pattern, r"<!--.*?-->", CODE_SPAN, r"\]\([^)\s]*\)"):
        text = re.sub(pattern, _blank, text, flags=re.S | re.M)
    return text


def unsourced(page: Path, allowed: list[tuple[str, str]]) -> list[str]:
    """'<page>:<line>: <figure> in "<context>"' for every measurement-looking number of the
    page that is neither inside a figure marker nor inside a match of an ``allowed``
    pattern (regex, reason)."""
    text = prose_for_figures(page.read_text())
    spans = [m.span() for pattern, _ in allowed for m in re.finditer(pattern, text)]
    found = []
    for m in MEASUREMENT.finditer(text):
        if any(a <= m.start() and m.end() <= b for a, b in spans):
            continue
        line = text.count("\n", 0, m.start()) + 1
        context = " ".join(text[max(0, m.start() - 30):m.end() + 15].split())
        found.append(f"{page.relative_to(REPO)}:{line}: {m.group(0)!r} in \"{context}\"")
    return found


def used_keys(pages=PAGES) -> set[str]:
    return {m.group(1) for p in pages for m in MARKER.finditer(p.read_text())}


def run(check: bool, pages=PAGES) -> list[str]:
    """Fill (or, with ``check``, compare) every page; the differences found."""
    sources = load_sources()
    reports = {name: report_figures(path) for name, path in REPORTS.items()}
    reports["metrics"] = demo_metrics()
    reports["demo_timing"] = demo_timing()
    found = []
    for page in pages:
        text = page.read_text()
        new, diffs = fill(text, str(page.relative_to(REPO)), sources, reports)
        found += diffs
        if not check and new != text:
            page.write_text(new)
            print(f"wrote {page.relative_to(REPO)}")
    return found


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/doc_figures.py",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if a page's figure differs from its source")
    opts = ap.parse_args(argv)
    try:
        found = run(opts.check)
    except (FigureError, json.JSONDecodeError) as exc:
        print(f"tools/doc_figures.py: {exc}", file=sys.stderr)
        return 2
    if opts.check:
        for f in found:
            print(f"{f} (make readme)", file=sys.stderr)
        typed = [u for page in CHECKED_PAGES for u in unsourced(page, allowed_patterns())]
        for u in typed:
            print(f"{u}: a measured figure without a source", file=sys.stderr)
        return 1 if found or typed else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
