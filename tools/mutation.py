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
"""
from __future__ import annotations

import argparse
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
TARGET = 0.80  # issue 17: at least 80 % of the mutants killed in each module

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
    "tests/test_control_closed_loop.py::test_whole_scenario_under_both_disturbances",
    "tests/test_control_closed_loop.py::test_dhsmc_is_more_accurate_than_id_under_the_disturbance",
    "tests/test_control_closed_loop.py::test_disturbance_visibly_raises_the_id_error",
    "tests/test_reference.py::test_planned_contact_points_stay_on_the_ground_and_move_only_by_rolling",
    "tests/test_ukf.py::test_the_stance_filter_is_at_least_as_good_as_a_plain_ukf_on_the_same_data",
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
# golden files of tools/make_golden.py).
DATA_DIRS = ("config", "tests/data")

# mutmut's exit-code classes (mutmut.stats.status_by_exit_code, mutmut 3.8)
KILLED = {1, 3}
SURVIVED = {0}
TIMEOUT = {36, -24, 24, 152, 255}
NO_TESTS = {5, 33}


def core_test_files(packages: set[str]) -> list[str]:
    """The test files that carry the core marker and import one of the packages."""
    files = []
    imports = re.compile(r"^\s*(from|import)\s+(" + "|".join(sorted(packages)) + r")\b", re.M)
    for f in sorted((ROOT / "tests").glob("test_*.py")):
        text = f.read_text()
        if "mark.core" in text and imports.search(text):
            files.append(f"tests/{f.name}")
    return files


def stage(modules: dict[str, str], tests: list[str]) -> None:
    """A fresh build/mutation: flat packages, the selected tests, their data, mutmut's config."""
    shutil.rmtree(STAGE, ignore_errors=True)
    (STAGE / "src").mkdir(parents=True)
    for pkg_dir in sorted((ROOT / "src").glob("tripod_*")):
        shutil.copytree(pkg_dir / pkg_dir.name, STAGE / "src" / pkg_dir.name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    (STAGE / "tests").mkdir()
    for f in (ROOT / "tests").iterdir():
        if f.suffix == ".py":
            # every file (a selected test may import another's helpers: test_faults_timing's
            # stand-in); only the selection runs; each fixture built anew for every test
            (STAGE / "tests" / f.name).write_text(WIDE_SCOPE.sub("@pytest.fixture",
                                                                 f.read_text()))
    for d in DATA_DIRS:
        shutil.copytree(ROOT / d, STAGE / d)
    only = ", ".join(f'"src/{p}"' for p in modules.values())
    selection = ", ".join(f'"{t}"' for t in tests)
    (STAGE / "pyproject.toml").write_text(
        (ROOT / "pyproject.toml").read_text()
        + "\n[tool.mutmut]  # written by tools/mutation.py\n"
        + 'source_paths = ["src"]\n'
        + f"only_mutate = [{only}]\n"
        + f"also_copy = [{', '.join(repr(d).replace(chr(39), chr(34)) for d in DATA_DIRS)}]\n"
        + 'pytest_add_cli_args = ["-m", "core", "-p", "no:cacheprovider"'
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
    args = ap.parse_args(argv)
    unknown = set(args.modules) - set(MODULES)
    if unknown:
        ap.error(f"unknown module(s) {sorted(unknown)}; expected some of {list(MODULES)}")
    modules = {m: MODULES[m] for m in (args.modules or MODULES)}
    STAGE = args.stage.resolve()
    t0 = time.monotonic()
    if not args.report_only:
        tests = core_test_files({m.split(".")[0] for m in modules})
        stage(modules, tests)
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
    return report(modules, time.monotonic() - t0, ran=not args.report_only)


def report(modules: dict[str, str], elapsed_s: float, *, ran: bool) -> int:
    equivalent = load_equivalent()
    rows, failed, survivors_out, open_survivors, listed_alive = [], False, [], [], set()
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
            survivors_out.append(f"### {n} ({tag})\n{show(n)}")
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
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
