"""Measured test strength: mutation score of the mathematical cores against the core tests.

``make mutation`` (or ``python tools/mutation.py [MODULE ...]``) runs mutmut on the modules
in MODULES. Each mutant is one small change to one function (an operator, a constant, an
argument); it is killed when a test of ``pytest -m core`` that calls the mutated function
fails. A surviving mutant is a change the tests cannot see: either a missing test or an
equivalent mutant (one that cannot change behaviour), and those are listed with the reason in
tools/mutation_equivalent.txt.

mutmut names a mutant after the file's path below ``src/``, but the packages here sit at
``src/<pkg>/<pkg>``; so the run happens in a staging copy, build/mutation, with the packages
flat under ``src/`` (``build/mutation/src/tripod_controller/laws.py``), the core test files
that import them and the data they read. mutmut runs the core tests once with tracing to learn
which tests call which function, then, for each mutant, only those tests (``-x``: the first
failure kills). The staging copy is made anew each run, so a run is reproducible from the
commit alone. Not part of CI: it takes 11 to 16 minutes on two workers here.

Prints mutmut's progress while it runs, then one row per module: mutants, killed, survived,
timeout, no tests (no core test calls the function), equivalent (listed survivors), the raw
score (killed + timeout) / mutants, the score (killed + timeout) / (mutants − equivalent),
and pass/fail of the score against TARGET; then the survivors that are not listed as
equivalent. Their diffs, and the equivalent ones' with the reason, go to
build/mutation/survivors.txt. Exit code 1 if a module is under TARGET.

``--write-results`` (``make mutation`` passes it) records the run: each module's row, the
commit it ran on (and whether src/, tests/, tools/ or config/ differed from it), the
command, the date, the machine and the diffs of its open survivors go into
docs/results/bench/mutation.json, replacing that module's entry and keeping the others (a
subset run updates its own modules only), and docs/results/mutation_report.md is written anew
from that file: every module of MODULES, with the ones never run said so.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / "build" / "mutation"  # --stage changes it
EQUIVALENT_FILE = ROOT / "tools" / "mutation_equivalent.txt"
RESULTS_FILE = ROOT / "docs" / "results" / "bench" / "mutation.json"
REPORT_FILE = ROOT / "docs" / "results" / "mutation_report.md"
TARGET = 0.85  # issue 26: at least 85 % of the non-equivalent mutants killed in each module

# module label -> file, relative to src/<package>/<package>
MODULES = {
    "tripod_controller.laws": "tripod_controller/laws.py",
    "tripod_controller.inverse_dynamics": "tripod_controller/inverse_dynamics.py",
    "tripod_estimator.ukf": "tripod_estimator/ukf.py",
    "tripod_estimator.robust": "tripod_estimator/robust.py",
    "tripod_description.robot_model": "tripod_description/robot_model.py",
    "tripod_sim.sensors": "tripod_sim/sensors.py",
    "tripod_scenario.sensors": "tripod_scenario/sensors.py",
    # the rest of the loop's path (issue 26); mutmut 3.8 leaves decorated functions alone, so
    # of a module of numba kernels only its undecorated Python is mutated
    "tripod_controller.id_kernel": "tripod_controller/id_kernel.py",
    "tripod_controller.controller": "tripod_controller/controller.py",
    "tripod_controller.reference": "tripod_controller/reference.py",
    "tripod_controller.safe_hold": "tripod_controller/safe_hold.py",
    "tripod_estimator.sigma_kernels": "tripod_estimator/sigma_kernels.py",
    "tripod_estimator.estimator": "tripod_estimator/estimator.py",
    "tripod_description.stance": "tripod_description/stance.py",
    "tripod_description.stance_dynamics": "tripod_description/stance_dynamics.py",
    "tripod_scenario.disturbance": "tripod_scenario/disturbance.py",
    "tripod_loop.metrics": "tripod_loop/metrics.py",
}
# Left out of the run for its length: each takes 4 to 10 s (a closed-loop scenario, a planned
# gait, a filter comparison) and would run again for every mutant of the many functions it
# calls that survives the fast tests. The fast core tests of the same files stay in.
DESELECT = (
    "tests/tripod_controller/test_controller_closed_loop.py::test_whole_scenario_under_both_disturbances",
    "tests/tripod_controller/test_controller_closed_loop.py::test_dhsmc_is_more_accurate_than_id_under_the_disturbance",
    "tests/tripod_controller/test_controller_closed_loop.py::test_disturbance_visibly_raises_the_id_error",
    "tests/tripod_controller/test_reference.py::test_planned_contact_points_stay_on_the_ground_and_move_only_by_rolling",
    "tests/tripod_estimator/test_ukf.py::test_the_stance_filter_is_at_least_as_good_as_a_plain_ukf_on_the_same_data",
)
# A mutant whose tests use more than 2 x TIMEOUT_MULTIPLIER x (their clean time +
# TIMEOUT_CONSTANT_S) of CPU is a timeout, which mutmut counts as caught. The clean time counts
# only the tests' calls, not their fixtures (built for each test here, a settled plant among
# them), so the constant leaves room for those: a mutant that merely takes another, slower
# path (the SVD instead of the QR) must not pass for a caught one.
TIMEOUT_MULTIPLIER = 4.0
TIMEOUT_CONSTANT_S = 10.0
# mutmut credits a test with the functions that run while it runs. A session or module fixture
# runs once, inside the first test that asks for it, so the later tests that use its result
# (the robot model, a settled plant) would not be run against mutants of the functions that
# built it. In the staging copy every fixture is function-scoped: built for each test.
WIDE_SCOPE = re.compile(r"@pytest\.fixture\(scope=\"(session|module)\"\)")
# Data the selected tests read through paths relative to the repository (tests/data: the
# golden files of tools/make_golden.py; tools: test_estimator_exactness imports make_golden).
DATA_DIRS = ("config", "tests/data", "tools")

# mutmut's exit-code classes (mutmut.stats.status_by_exit_code, mutmut 3.8)
KILLED = {1, 3}
SURVIVED = {0}
TIMEOUT = {36, -24, 24, 152, 255}
NO_TESTS = {5, 33}


def core_test_files(packages: set[str]) -> list[str]:
    """The test files that carry the core marker and import one of the packages."""
    files = []
    imports = re.compile(r"^\s*(from|import)\s+(" + "|".join(sorted(packages)) + r")\b", re.M)
    for f in sorted((ROOT / "tests").rglob("test_*.py")):
        text = f.read_text()
        if "mark.core" in text and imports.search(text):
            files.append(f.relative_to(ROOT).as_posix())
    return files


def stage(modules: dict[str, str], tests: list[str]) -> None:
    """A fresh build/mutation: flat packages, the selected tests, their data, mutmut's config."""
    shutil.rmtree(STAGE, ignore_errors=True)
    (STAGE / "src").mkdir(parents=True)
    for pkg_dir in sorted((ROOT / "src").glob("tripod_*")):
        shutil.copytree(pkg_dir / pkg_dir.name, STAGE / "src" / pkg_dir.name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    for f in (ROOT / "tests").rglob("*.py"):
        # every file, in its package (a selected test may import another's helpers:
        # test_stopped_publisher's stand-in); only the selection runs; each fixture built anew
        # for every test
        staged = STAGE / f.relative_to(ROOT)
        staged.parent.mkdir(parents=True, exist_ok=True)
        staged.write_text(WIDE_SCOPE.sub("@pytest.fixture", f.read_text()))
    for d in DATA_DIRS:
        shutil.copytree(ROOT / d, STAGE / d, dirs_exist_ok=True)
    only = ", ".join(f'"src/{p}"' for p in modules.values())
    selection = ", ".join(f'"{t}"' for t in tests)
    (STAGE / "pyproject.toml").write_text(
        (ROOT / "pyproject.toml").read_text()
        + "\n[tool.mutmut]  # written by tools/mutation.py\n"
        + 'source_paths = ["src"]\n'
        + f"only_mutate = [{only}]\n"
        + f"also_copy = [{', '.join(repr(d).replace(chr(39), chr(34)) for d in DATA_DIRS)}]\n"
        # no pytest-timeout: its 300 s of wall time is a limit a traced test can pass on a
        # loaded machine (failing the stats run); mutmut's own CPU-time limit catches a hang
        + 'pytest_add_cli_args = ["-m", "core", "-p", "no:cacheprovider", "--timeout", "0"'
        + "".join(f', "--deselect", "{t}"' for t in DESELECT) + "]\n"
        + f"timeout_multiplier = {TIMEOUT_MULTIPLIER}\n"
        + f"timeout_constant = {TIMEOUT_CONSTANT_S}\n"
        + f"pytest_add_cli_args_test_selection = [{selection}]\n"
        + "use_git_change_detection = false\n"
        # each mutant in a process forked from a server that only collected the tests, not
        # from mutmut's own, which ran them and holds their caches (inverse_dynamics._UPPER)
        + 'process_isolation = "forkserver"\n')


def load_equivalent() -> dict[str, str]:
    """mutant name -> why it cannot change behaviour (tools/mutation_equivalent.txt)."""
    out = {}
    if EQUIVALENT_FILE.exists():
        for line in EQUIVALENT_FILE.read_text().splitlines():
            if line.strip() and not line.startswith("#"):
                name, _, reason = line.partition(" ")
                out[name] = reason.strip()
    return out


def results(label: str, rel: str) -> dict[str, int]:
    """mutant name -> mutmut exit code, from the module's .meta file."""
    meta = STAGE / "mutants" / "src" / (rel + ".meta")
    return json.loads(meta.read_text())["exit_code_by_key"]


def show(name: str) -> str:
    """The mutant's diff (what ``mutmut show`` prints), computed in this process."""
    from mutmut.mutation.diff_apply import find_mutant, get_diff_for_mutant
    cwd = os.getcwd()
    os.chdir(STAGE)  # mutmut reads its configuration and the mutants from the working directory
    try:
        return get_diff_for_mutant(name, path=find_mutant(name).path)
    finally:
        os.chdir(cwd)


def main(argv=None) -> int:
    global STAGE
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"a subset of {', '.join(MODULES)}")
    ap.add_argument("--workers", type=int, default=2, help="mutmut's --max-children (default 2)")
    ap.add_argument("--stage", type=Path, default=STAGE,
                    help=f"the staging directory, made anew (default {STAGE.relative_to(ROOT)})")
    ap.add_argument("--report-only", action="store_true",
                    help="print the table of the last run in build/mutation without running")
    ap.add_argument("--tests", nargs="+", metavar="FILE",
                    help="only these core test files (default: every core test file that "
                    "imports a mutated package). Fewer tests can only kill fewer mutants, so "
                    "the score is a lower bound of the default run's; the stats run (every "
                    "selected test traced once) is that much shorter")
    ap.add_argument("--write-results", action="store_true",
                    help=f"record the run in {RESULTS_FILE.relative_to(ROOT)} and write "
                    f"{REPORT_FILE.relative_to(ROOT)} from it")
    args = ap.parse_args(argv)
    unknown = set(args.modules) - set(MODULES)
    if unknown:
        ap.error(f"unknown module(s) {sorted(unknown)}; expected some of {list(MODULES)}")
    modules = {m: MODULES[m] for m in (args.modules or MODULES)}
    STAGE = args.stage.resolve()
    t0 = time.monotonic()
    if not args.report_only:
        tests = args.tests or core_test_files({m.split(".")[0] for m in modules})
        missing = [t for t in tests if not (ROOT / t).is_file()]
        if missing:
            ap.error(f"--tests: no file {missing} (paths relative to the repository)")
        stage(modules, tests)
        # what the staging copy was made from, for the record (--write-results)
        (STAGE / "source.json").write_text(json.dumps(
            {"commit": git("rev-parse", "HEAD"),
             "modified": git("status", "--porcelain", "--", "src", "tests", "tools",
                             "config").splitlines(),
             "command": " ".join(["tools/mutation.py", *(argv if argv is not None
                                                         else sys.argv[1:])]),
             "workers": args.workers, "test_files": tests,
             "started": utc_now()}, indent=1))
        print(f"mutation: {len(modules)} modules against {len(tests)} core test files "
              f"({' '.join(t.removeprefix('tests/') for t in tests)}) in {STAGE}", flush=True)
        env = dict(os.environ)
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        env.pop("PYTHONPATH", None)  # mutmut puts mutants/src first; nothing may shadow it
        rc = subprocess.run([sys.executable, "-m", "mutmut", "run",
                             "--max-children", str(args.workers)], cwd=STAGE, env=env).returncode
        if rc != 0:
            print(f"mutation: mutmut exited with {rc}", file=sys.stderr)
            return 2
    return report(modules, time.monotonic() - t0, ran=not args.report_only,
                  write_results=args.write_results)


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def report(modules: dict[str, str], elapsed_s: float, *, ran: bool,
           write_results: bool = False) -> int:
    equivalent = load_equivalent()
    rows, failed, survivors_out, open_survivors, listed_alive = [], False, [], [], set()
    open_diffs: dict[str, dict[str, str]] = {}
    for label, rel in modules.items():
        codes = results(label, rel)
        killed = sum(c in KILLED for c in codes.values())
        timeout = sum(c in TIMEOUT for c in codes.values())
        no_tests = sum(c in NO_TESTS for c in codes.values())
        alive = sorted(n for n, c in codes.items() if c in SURVIVED | NO_TESTS)
        equiv = [n for n in alive if n in equivalent]
        listed_alive.update(equiv)
        surv = sum(codes[n] in SURVIVED for n in alive)
        other = len(codes) - killed - timeout - no_tests - surv
        # a timeout is a mutant that made the tests hang: the tests did see it (mutmut's rule)
        caught = killed + timeout
        score = caught / max(len(codes) - len(equiv), 1)
        ok = score >= TARGET
        failed |= not ok
        rows.append((label, len(codes), killed, surv, timeout, no_tests, other, len(equiv),
                     f"{100 * caught / max(len(codes), 1):.1f}", f"{100 * score:.1f}",
                     "pass" if ok else "FAIL"))
        for n in alive:
            if n in equivalent:
                tag = f"equivalent: {equivalent[n]}"
            else:
                tag = "no tests" if codes[n] in NO_TESTS else "survived"
                open_survivors.append(n)
            diff = show(n)
            if n not in equivalent:
                open_diffs.setdefault(label, {})[n] = f"({tag})\n{diff}"
            survivors_out.append(f"### {n} ({tag})\n{diff}")
    (STAGE / "survivors.txt").write_text("\n".join(survivors_out))
    head = ("module", "mutants", "killed", "survived", "timeout", "no tests", "other",
            "equivalent", "raw %", "score %", f">= {100 * TARGET:.0f} %")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    line = lambda r: "  ".join(str(v).ljust(w) if i == 0 else str(v).rjust(w)  # noqa: E731
                               for i, (v, w) in enumerate(zip(r, widths)))
    print()
    if open_survivors:
        print(f"survivors not listed as equivalent ({len(open_survivors)}):")
        for n in open_survivors:
            print(f"  {n}")
    stale = sorted(n for n in equivalent if n not in listed_alive
                   and any(n.startswith(m + ".") for m in modules))
    if stale:
        print(f"listed as equivalent but killed or gone this run ({len(stale)}): "
              + " ".join(stale))
    print()
    print(line(head))
    for r in rows:
        print(line(r))
    total = [sum(r[i] for r in rows) for i in range(1, 8)]
    print(f"total: {total[0]} mutants, {total[1]} killed, {total[2]} survived, {total[3]} "
          f"timeout, {total[4]} without a core test; {total[6]} of the survivors equivalent "
          f"({EQUIVALENT_FILE.relative_to(ROOT)})" + (f"; {elapsed_s / 60:.1f} min" if ran else ""))
    print(f"diffs of the survivors: {STAGE / 'survivors.txt'}")
    if write_results:
        record(rows, open_diffs, elapsed_s if ran else None)
    return 1 if failed else 0


ROW_KEYS = ("mutants", "killed", "survived", "timeout", "no_tests", "other", "equivalent",
            "raw_pct", "score_pct")


def record(rows: list[tuple], open_diffs: dict[str, dict[str, str]],
           elapsed_s: float | None) -> None:
    """This run's modules into RESULTS_FILE (the others kept), then REPORT_FILE from it."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_results import machine
    source = json.loads((STAGE / "source.json").read_text())
    data = json.loads(RESULTS_FILE.read_text()) if RESULTS_FILE.exists() else {}
    entries = data.get("modules", {})
    figures = {k: v for k, v in data.get("figures", {}).items()
               if not any(k.startswith(r[0] + ".") for r in rows)}
    for r in rows:
        label, values = r[0], dict(zip(ROW_KEYS, r[1:10]))
        values["raw_pct"], values["score_pct"] = float(values["raw_pct"]), float(
            values["score_pct"])
        entries[label] = {**values, "pass": values["score_pct"] >= 100 * TARGET,
                          "commit": source["commit"], "modified": source["modified"],
                          "command": f"nice -n 19 .venv/bin/python {source['command']}",
                          "workers": source["workers"], "started": source["started"],
                          "finished": utc_now(),
                          "minutes": None if elapsed_s is None else round(elapsed_s / 60, 1),
                          "test_files": source["test_files"],
                          "open_survivors": open_diffs.get(label, {})}
        for k in ("mutants", "raw_pct", "score_pct"):
            figures[f"{label}.{k}"] = values[k]
    data = {"command": "make mutation (tools/mutation.py --write-results [MODULE ...])",
            "measured": max(e["finished"] for e in entries.values()),
            "machine": machine(),
            "provenance": "each module's row from its own run of tools/mutation.py "
                          "--write-results: the commit, command, date and open survivors "
                          "under modules; figures '<module>.<column>' are those rows. The "
                          "figures without a module name are the older run's, before issue "
                          "24's compiled kernels, typed in by hand from the docs at ba9152e "
                          "(date not recorded)",
            "baseline": None, "target_pct": 100 * TARGET, "figures": figures,
            "modules": {k: entries[k] for k in sorted(entries)}}
    RESULTS_FILE.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n")
    REPORT_FILE.write_text(report_markdown(data))
    print(f"wrote {RESULTS_FILE.relative_to(ROOT)} and {REPORT_FILE.relative_to(ROOT)}")


def tests_of(entry: dict) -> str:
    """The test selection of a row: the default one, or the --tests files named."""
    files = entry["test_files"]
    if "--tests" not in entry["command"]:
        return f"{len(files)} core test files"
    return "only " + " ".join(f"`{f.removeprefix('tests/')}`" for f in files) + \
        " (a lower bound)"


def report_markdown(data: dict) -> str:
    """The committed report: one row per module of MODULES, the open survivors' diffs."""
    entries = data.get("modules", {})
    out = ["# Mutation scores of the loop's modules (`make mutation`)", "",
           f"Written by `tools/mutation.py --write-results` from "
           f"`{RESULTS_FILE.relative_to(ROOT)}`; do not edit. Each module's row is from its "
           "own run (commit, date and command below); `make mutation` runs them all, "
           "`make mutation MODULES=...` some. Mutants of `pytest -m core` (without the "
           "tests DESELECT in tools/mutation.py lists); the score leaves out the survivors "
           "argued equivalent in `tools/mutation_equivalent.txt`; a timeout counts as "
           f"caught (mutmut's rule). Target: {100 * TARGET:.0f} % per module.", "",
           "| module | mutants | killed | survived | timeout | no tests | equivalent | "
           "raw % | score % | target | commit | run |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label in MODULES:
        e = entries.get(label)
        if e is None:
            out.append(f"| {label} | not run | | | | | | | | | | |")
            continue
        commit = e["commit"][:7] + (" (modified)" if e["modified"] else "")
        out.append(f"| {label} | {e['mutants']} | {e['killed']} | {e['survived']} | "
                   f"{e['timeout']} | {e['no_tests']} | {e['equivalent']} | "
                   f"{e['raw_pct']:.1f} | {e['score_pct']:.1f} | "
                   f"{'pass' if e['pass'] else 'FAIL'} | {commit} | {e['started']}, "
                   f"{e['minutes']} min, {e['workers']} worker(s), {tests_of(e)} |")
    if any(label not in entries for label in MODULES):
        out += ["", "A module *not run* has no row of this record yet (the modules before "
                "issue 26 were last scored before issue 24's compiled kernels, by a run not "
                "committed: docs/mathematics.md quotes its figures)."]
    out += ["", "Commands:", ""]
    for cmd in sorted({e["command"] for e in entries.values()}):
        mods = [k for k in MODULES if k in entries and entries[k]["command"] == cmd]
        out.append(f"- `{cmd}`: {', '.join(mods)}")
    out += ["", "## Survivors not argued equivalent", ""]
    any_open = False
    for label in MODULES:
        for name, diff in entries.get(label, {}).get("open_survivors", {}).items():
            any_open = True
            tag, _, body = diff.partition("\n")
            out += [f"### {name} {tag}", "", "```diff", body.rstrip(), "```", ""]
    if not any_open:
        out.append("None.")
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.exit(main())
