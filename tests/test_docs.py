"""Docs that cannot rot (issue 29): README.md and docs/*.md checked against the repository.

- Every command of a shell code block is exercised cheaply: a `tripod-launch` line by the
  launcher's own `parse_args`, `plan` and `check_parameter_files` (the exact flags, the
  parameter files and every ``--set`` checked by the nodes' own rules, no process started); a
  node's line (``tripod-sim --ros-args --params-file ... -p ...``) by the same file check; any
  other ``tripod-*``, ``bench/*.py``, ``tools/*.py`` or ``python -m`` line by its own
  argparse parser, stopped right after it parsed; ``make`` lines as ``make -n``; ``python -c``
  and Python blocks run. A command none of these can check is in ``UNCHECKED`` with the reason.
- Every link and image resolves to a file (a ``#section`` to a heading of its page), and every
  repository path in backquotes exists.
- The generated blocks equal what tools/readme_results.py makes from docs/results/metrics.json.
- The contract's topic table is `tripod_msgs_py.topics.TOPIC_TYPES`; every function the
  equation map names is defined in its file.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import inspect
import re
import runpy
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
SHELL_LANGS = {"sh", "bash", "shell", "console"}

# Commands no cheap check can exercise, by their first word(s): the reason beside each.
UNCHECKED = {
    "pip install": "installs from PyPI: network, minutes",
    "python3.11 -m venv": "creates a virtual environment (what `make venv` does, tested by CI)",
    "optuna-dashboard": "a third-party web server, installed by the user on demand",
}
SHELL_BUILTINS = {"cd", "export"}  # change only the shell's own state
# Backquoted paths under these are outputs of a run (or a colcon install, or a placeholder
# directory), not files of the repository.
OUTPUT_DIRS = ("results/", "sweep/", "tune/", "build/", "report/", "runs/", "f/", "dist/",
               "share/", "DIR/")
ROS_ARGUMENTS = {"--ros-args", "--params-file", "--remap", "--param", "--log-level", "--enclave"}
NODE_SCRIPTS = {"tripod-sim": "sim_node", "tripod-estimator": "estimator_node",
                "tripod-controller": "controller_node"}


def _text(path: Path) -> str:
    return path.read_text()


def _rel(path: Path) -> str:
    return str(path.relative_to(REPO))


def code_blocks(path: Path) -> list[tuple[str, int, str]]:
    """(language, line of the opening fence, text) of every fenced block of ``path``."""
    blocks, lang, start, body = [], None, 0, []
    for n, line in enumerate(_text(path).splitlines(), 1):
        if line.startswith("```"):
            if lang is None:
                lang, start, body = line[3:].strip(), n, []
            else:
                blocks.append((lang, start, "\n".join(body)))
                lang = None
        elif lang is not None:
            body.append(line)
    assert lang is None, f"{_rel(path)}:{start}: a code block is never closed"
    return blocks


def prose(path: Path) -> str:
    """``path`` without its fenced code blocks."""
    return re.sub(r"^```.*?^```", "", _text(path), flags=re.S | re.M)


def shell_commands() -> list[tuple[str, list[str]]]:
    """("file:line", argv) of every simple command in the docs' shell blocks."""
    found = []
    for path in DOCS:
        for lang, start, body in code_blocks(path):
            if lang not in SHELL_LANGS:
                continue
            for n, line in enumerate(body.replace("\\\n", " ").splitlines(), start + 1):
                lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
                lexer.whitespace_split, lexer.commenters = True, "#"
                argv: list[str] = []
                for tok in [*lexer, ";"]:
                    if tok in (";", "&", "&&", "|", "||"):
                        while argv and re.fullmatch(r"[A-Z_]+=\S*", argv[0]):
                            argv.pop(0)  # VAR=value before a command
                        if argv:
                            found.append((f"{_rel(path)}:{n}", argv))
                        argv = []
                    else:
                        argv.append(tok)
    return found


COMMANDS = shell_commands()


def test_the_docs_show_commands_and_every_page_is_reachable_from_the_readme():
    assert len(COMMANDS) > 30, COMMANDS  # the extraction works (the README alone has 15)
    linked = set(re.findall(r"\]\((docs/[\w.]+\.md)", _text(REPO / "README.md")))
    pages = {_rel(p) for p in DOCS[1:]}
    assert pages <= linked, f"pages the README does not link: {sorted(pages - linked)}"


class _Parsed(BaseException):
    """Raised once a command's argparse parser has parsed it: the program stops there (a
    BaseException, so that no ``except Exception`` of the program swallows it)."""


@contextlib.contextmanager
def stop_after_parsing():
    """Every ArgumentParser raises `_Parsed` when its outermost parse returns (a sub-parser's
    parse happens inside its parent's)."""
    original = argparse.ArgumentParser.parse_known_args
    depth = [0]

    def parse_known_args(self, *args, **kwargs):
        depth[0] += 1
        try:
            result = original(self, *args, **kwargs)
        finally:
            depth[0] -= 1
        if depth[0] == 0:
            raise _Parsed(result)
        return result

    argparse.ArgumentParser.parse_known_args = parse_known_args
    try:
        yield
    finally:
        argparse.ArgumentParser.parse_known_args = original


def _parse_with_own_parser(where: str, prog: str, run, monkeypatch) -> None:
    """Run ``run()`` as program ``prog`` with its arguments in sys.argv until its parser has
    parsed them; an argparse error (SystemExit) fails with its message."""
    monkeypatch.setattr(sys, "argv", [prog, *sys.argv[1:]])
    with stop_after_parsing():
        try:
            run()
        except _Parsed:
            return
        except SystemExit as exc:
            if exc.code == 0:  # --version, --help: accepted
                return
            pytest.fail(f"{where}: {prog}: its parser refused the command (exit {exc.code})")
    pytest.fail(f"{where}: {prog} returned without parsing arguments with argparse: it cannot "
                "be checked cheaply (list it in UNCHECKED with the reason)")


def _entry_points() -> dict[str, str]:
    return tomllib.loads(_text(REPO / "pyproject.toml"))["project"]["scripts"]


def _check_paths(where: str, argv: list[str]) -> None:
    """Arguments naming a file of the repository (config/..., tests, bench/...) exist."""
    for a in argv:
        value = a.split("=", 1)[-1] if a.startswith("--") else a
        if re.match(r"(config|docs|src|tests|bench|tools)(/|$)", value):
            assert (REPO / value).exists(), f"{where}: {value}: no such file in the repository"


def _check_launch(where: str, args: list[str]) -> None:
    import tripod_bringup.launch.arguments as launch_arguments
    import tripod_bringup.launch.param_files as param_files
    import tripod_bringup.launch.planning as planning
    try:
        opts = launch_arguments.parse_args(args)
    except SystemExit as exc:
        if exc.code == 0:  # --version, --help: accepted, and nothing to plan
            return
        pytest.fail(f"{where}: tripod-launch {' '.join(args)}: refused by parse_args ({exc})")
    if opts.real_time_factor == "auto":  # as `main.main`: the files checked at 1x first
        opts.real_time_factor = 1.0
    p = planning.plan(opts)
    try:
        param_files.check_parameter_files(p)
    finally:
        shutil.rmtree(next(iter(p.own.values())).parent, ignore_errors=True)


def _check_node(where: str, node: str, args: list[str], tmp_path: Path) -> None:
    """A node's ``--ros-args``: its parameter files exist and, with its ``-p`` values, pass
    the node's own rules (the launcher's check of the same files)."""
    import yaml

    import tripod_bringup.launch.param_files as param_files
    import tripod_bringup.launch.planning as planning
    assert args[:1] == ["--ros-args"], f"{where}: {node}: expected --ros-args, got {args}"
    files, values, i = [], {}, 1
    while i < len(args):
        flag, value = args[i], args[i + 1]
        if flag == "--params-file":
            assert (REPO / value).is_file(), f"{where}: {value}: no such parameter file"
            files.append(REPO / value)
        elif flag == "-p":
            name, _, v = value.partition(":=")
            values[name] = yaml.safe_load(v)
        else:
            assert flag == "-r", f"{where}: {node}: unexpected ROS argument {flag}"
        i += 2
    own = tmp_path / f"{node}.yaml"
    own.write_text(yaml.safe_dump({f"/**/{node}": {"ros__parameters": values}}))
    p = planning.LaunchPlan(files={node: [*files, own]}, own={node: own})
    param_files.check_parameter_files(p)


def _check_pytest(where: str, args: list[str]) -> None:
    markers = tomllib.loads(_text(REPO / "pyproject.toml"))["tool"]["pytest"]["ini_options"][
        "markers"]
    declared = {m.split(":")[0] for m in markers}
    for flag, value in zip(args, args[1:]):
        if flag == "-m":
            assert set(re.findall(r"\w+", value)) - {"and", "or", "not"} <= declared, \
                f"{where}: pytest -m {value}: undeclared marker"
    _check_paths(where, args)


def _check_python(where: str, args: list[str], monkeypatch) -> None:
    if args[:1] == ["-c"]:
        exec(compile(args[1], where, "exec"), {"__name__": "__docs__"})
    elif args[:2] == ["-m", "pytest"]:
        _check_pytest(where, args[2:])
    elif args[:1] == ["-m"]:
        monkeypatch.setattr(sys, "argv", [args[1], *args[2:]])
        _parse_with_own_parser(where, args[1],
                               lambda: runpy.run_module(args[1], run_name="__main__"),
                               monkeypatch)
    else:
        _check_script(where, args[0], args[1:], monkeypatch)


def _check_script(where: str, script: str, args: list[str], monkeypatch) -> None:
    path = REPO / script
    assert path.is_file(), f"{where}: {script}: no such script"
    assert "argparse" in _text(path), \
        f"{where}: {script} takes no argparse arguments: list it in UNCHECKED with the reason"
    monkeypatch.setattr(sys, "argv", [script, *args])
    monkeypatch.syspath_prepend(str(path.parent))
    _parse_with_own_parser(where, script, lambda: runpy.run_path(str(path), run_name="__main__"),
                           monkeypatch)


@pytest.mark.parametrize("where,argv", COMMANDS, ids=[w for w, _ in COMMANDS])
def test_every_command_shown_is_valid(where, argv, monkeypatch, tmp_path):
    monkeypatch.chdir(REPO)  # the docs' relative paths are the repository's
    for prefix, reason in UNCHECKED.items():
        if " ".join(argv).startswith(prefix) or \
                " ".join([Path(argv[0]).name, *argv[1:]]).startswith(prefix):
            pytest.skip(f"not checked: {reason}")
    exe, args = Path(argv[0]).name, argv[1:]  # .venv/bin/tripod-x, ~/venv/bin/tripod-x
    if argv[0] in SHELL_BUILTINS:
        return
    if exe == "make":
        done = subprocess.run(["make", "-n", *args], cwd=REPO, capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 0, f"{where}: make -n {' '.join(args)}: {done.stderr}"
    elif exe == "tripod-launch":
        _check_launch(where, args)
    elif exe in NODE_SCRIPTS:
        _check_node(where, NODE_SCRIPTS[exe], args, tmp_path)
    elif exe in _entry_points():
        module, func = _entry_points()[exe].split(":")
        main = getattr(importlib.import_module(module), func)
        monkeypatch.setattr(sys, "argv", [exe, *args])
        run = (lambda: main(args)) if inspect.signature(main).parameters else main
        _parse_with_own_parser(where, exe, run, monkeypatch)
    elif re.fullmatch(r"python[\d.]*", exe):
        _check_python(where, args, monkeypatch)
    elif re.match(r"(bench|tools)/\w+\.py$", argv[0]):
        _check_script(where, argv[0], args, monkeypatch)
    else:
        pytest.fail(f"{where}: {' '.join(argv)}: no check for this command (add one, or list "
                    "it in UNCHECKED with the reason)")
    _check_paths(where, args)


def test_python_blocks_run():
    ran = 0
    for path in DOCS:
        for lang, start, body in code_blocks(path):
            if lang == "python":
                exec(compile(body, f"{_rel(path)}:{start + 1}", "exec"), {"__name__": "__docs__"})
                ran += 1
    assert ran >= 1


# --- links, pictures and paths ------------------------------------------------------------

def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {slug(m) for m in re.findall(r"^#+ (.+)$", prose(path), flags=re.M)}


def links(path: Path) -> list[str]:
    return re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", prose(path))


@pytest.mark.core
@pytest.mark.parametrize("page", DOCS, ids=_rel)
def test_every_link_and_picture_resolves(page):
    for target in links(page):
        if re.match(r"[a-z]+:", target):  # https:, mailto:: not the repository's
            continue
        file, _, anchor = target.partition("#")
        path = (page.parent / file).resolve() if file else page
        rel = _rel(path) if path.is_relative_to(REPO) else str(path)
        assert path.exists(), f"{_rel(page)}: link {target}: {rel} does not exist"
        if anchor:
            assert path.suffix == ".md" and anchor in anchors(path), \
                f"{_rel(page)}: link {target}: no heading #{anchor} in {rel}"


def _repo_path(span: str, page: Path) -> Path | None:
    """The file a backquoted ``span`` names, or None where it names none of the repository's
    (an output of a run, a placeholder, a topic)."""
    if not re.fullmatch(r"[\w.\-/]+", span) or "/" not in span or span.startswith("/") \
            or span.startswith(OUTPUT_DIRS) or "//" in span:
        return None
    if not re.search(r"\.(py|yaml|md|json|txt|xml|toml|png|gif|cfg)$|/$", span):
        return None
    first = span.split("/")[0]
    for base in (REPO, REPO / "src" / first, page.parent):
        if (base / span).exists():
            return base / span
    return REPO / span


@pytest.mark.core
@pytest.mark.parametrize("page", DOCS, ids=_rel)
def test_every_repository_path_in_backquotes_exists(page):
    spans = re.findall(r"`([^`\n]+)`", prose(page))
    missing = [s for s in spans if (p := _repo_path(s, page)) is not None and not p.exists()]
    assert not missing, f"{_rel(page)}: no such files: {missing}"


# --- generated and checked tables --------------------------------------------------------

def _readme_results():
    spec = importlib.util.spec_from_file_location("readme_results",
                                                  REPO / "tools" / "readme_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.core
def test_results_are_those_of_the_committed_metrics():
    """README's headline, timing and table and docs/results.md's table, claims and metric
    definitions, regenerated from docs/results/metrics.json: a changed number in either
    without `make readme` fails here."""
    rr = _readme_results()
    runs = rr.load_metrics()
    assert not rr.stale(runs), f"{rr.stale(runs)}: run `make readme` (or make demo)"
    # the table is the metrics: one row per demo run, its base RMSE as metrics.json has it
    table = rr.table(runs)
    for name, label in rr.run_labels().items():
        row = next(r for r in table.splitlines() if r.startswith(f"| {label} |"))
        assert row.split(" | ")[1] == f"{runs[name]['base_xy_rmse_mm']:.2f}"


@pytest.mark.core
def test_the_generator_refuses_a_document_without_its_markers(tmp_path):
    rr = _readme_results()
    with pytest.raises(rr.DocsError, match="expected one"):
        rr.fill("no markers here\n", "table", "| x |", tmp_path / "x.md")


@pytest.mark.core
def test_the_generator_refuses_metrics_without_the_demos_runs(tmp_path):
    """A metrics file of some other analysis (tripod-analyze of one recording) is not the
    demo's: refused, naming the runs it lacks, before anything is copied."""
    import json
    rr = _readme_results()
    one = json.loads(rr.METRICS.read_text())[:1]
    (tmp_path / "metrics.json").write_text(json.dumps(one))
    with pytest.raises(rr.DocsError, match="no metrics for the demo's runs ismc_ukf"):
        rr.load_metrics(tmp_path / "metrics.json")
    assert rr.main(["--check"]) == 0  # and the committed documents are up to date


@pytest.mark.core
def test_the_topic_table_is_the_contract():
    from tripod_msgs_py.topics import TOPIC_TYPES
    page = _text(REPO / "docs" / "contract_and_failures.md")
    rows = dict(re.findall(r"^\| `(/[\w/]+)` \| `(\w+/msg/\w+)` \|", page, flags=re.M))
    contract = {name: f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
                for name, cls in TOPIC_TYPES.items()}
    assert rows == contract


def _defined(name: str, source: str) -> bool:
    pattern = rf"^\s*(def|class) {name}\b|^\s*{name}(\[[^]]*\])?\s*[:=]"
    return re.search(pattern, source, flags=re.M) is not None


@pytest.mark.core
def test_every_function_of_the_equation_map_is_where_it_says():
    page = _text(REPO / "docs" / "mathematics.md")
    section = page.split("## Where each equation of the paper lives")[1].split("\n## ")[0]
    checked = 0
    for row in re.findall(r"^\|(.+)\|$", section, flags=re.M)[2:]:
        cells = [c.strip() for c in row.split(" | ")]
        files, package = [], None
        for f in re.findall(r"`([\w/.]+\.py)`", cells[2]):
            package = f.split("/")[0] if "/" in f else package  # `estimator.py`: the same package
            files.append(REPO / "src" / package / (f if "/" in f else f"{package}/{f}"))
        sources = "\n".join(_text(f) for f in files)
        for name in re.findall(r"`([A-Za-z_][\w.]*)`", cells[3]):
            if not files:
                continue
            for part in name.split("."):
                assert _defined(part, sources), f"equation map: {name} is not in {files}"
            checked += 1
    assert checked >= 15


# --- commands named in the prose ------------------------------------------------------------

def inline_commands() -> list[tuple[str, list[str]]]:
    """(page, argv) of every backquoted span of the prose that starts with a command: a
    ``tripod-*`` executable, ``make``, a ``bench/`` or ``tools/`` script, ``python -m``. Its
    values may be placeholders (``--out DIR``); its command and its options are checked."""
    dist = tomllib.loads(_text(REPO / "pyproject.toml"))["project"]["name"]
    found = []
    for page in DOCS:
        for span in re.findall(r"`([^`\n]+)`", prose(page)):
            m = re.match(r"(\.venv/bin/)?(tripod-[a-z]+|make|bench/\w+\.py|tools/\w+\.py|"
                         r"(\.venv/bin/)?python -m [\w.]+)( |$)", span)
            if m and span != dist and not re.match(r"tripod-[a-z]+:", span) \
                    and span not in ("make -n", "python -m"):
                found.append((_rel(page), shlex.split(span.replace("<", "").replace(">", ""))))
    return found


INLINE = inline_commands()


def _help(argv: list[str], monkeypatch, capsys) -> str:
    """What ``argv --help`` prints (its parser's options), run in this process."""
    exe = Path(argv[0]).name
    if exe == "tripod-launch":
        import tripod_bringup.launch.arguments as launch_arguments
        run = lambda: launch_arguments.parse_args(["--help"])  # noqa: E731
    elif exe in _entry_points():
        module, func = _entry_points()[exe].split(":")
        main = getattr(importlib.import_module(module), func)
        monkeypatch.setattr(sys, "argv", [exe, "--help"])
        run = (lambda: main(["--help"])) if inspect.signature(main).parameters else main
    elif exe.startswith("python"):
        monkeypatch.setattr(sys, "argv", [argv[2], "--help"])
        run = lambda: runpy.run_module(argv[2], run_name="__main__")  # noqa: E731
    else:
        assert "argparse" in _text(REPO / argv[0]), f"{argv[0]} has no options to check"
        monkeypatch.setattr(sys, "argv", [argv[0], "--help"])
        monkeypatch.syspath_prepend(str((REPO / argv[0]).parent))
        run = lambda: runpy.run_path(str(REPO / argv[0]), run_name="__main__")  # noqa: E731
    capsys.readouterr()
    with pytest.raises(SystemExit):
        run()
    return capsys.readouterr().out


@pytest.mark.parametrize("where,argv", INLINE, ids=[f"{w}:{' '.join(a)}" for w, a in INLINE])
def test_every_command_named_in_the_prose_exists_with_its_options(where, argv, monkeypatch,
                                                                  capsys):
    monkeypatch.chdir(REPO)
    exe = Path(argv[0]).name
    if exe == "make":
        targets = set(re.findall(r"^([\w-]+):", _text(REPO / "Makefile"), flags=re.M))
        goals = [a for a in argv[1:] if "=" not in a and not a.startswith("-")]
        assert set(goals) <= targets, f"{where}: make {goals}: no such target"
        return
    if exe.startswith("tripod-"):
        assert exe in _entry_points(), f"{where}: {exe}: no such executable (pyproject.toml)"
    elif exe.startswith("python"):
        assert importlib.util.find_spec(argv[2]), f"{where}: no module {argv[2]}"
    else:
        assert (REPO / argv[0]).is_file(), f"{where}: {argv[0]}: no such script"
    flags = [a.split("=")[0] for a in argv[1:] if a.startswith("--")]
    if exe in NODE_SCRIPTS:  # a node takes ROS arguments only (rclpy, no parser of ours)
        assert set(flags) <= ROS_ARGUMENTS, f"{where}: {' '.join(argv)}: not ROS arguments"
    elif flags:
        shown = _help(argv, monkeypatch, capsys)
        unknown = [f for f in flags if not re.search(rf"{re.escape(f)}\b", shown)]
        assert not unknown, f"{where}: {' '.join(argv)}: {unknown} are not options of {exe}"
