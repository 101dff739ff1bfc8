"""A wheel of the repository installs and runs outside the repository (issue 16).

The wheel is built from a copy of the checkout's top-level files and ``src/`` (what
``pip install .`` reads), so that setuptools' ``build/`` never lands in the checkout and no
stale ``build/lib`` can leak into the wheel. It is installed with ``pip install --no-deps
--target`` into a temporary directory; the test venv's dependencies (rclpy, MuJoCo, ...) are
reused. That venv also holds the editable install of the checkout, so every command runs from a
directory outside the repository with PYTHONPATH = the target alone, and the runs go with
``PYTHONVERBOSE=1``: their stderr names the file every module was loaded from, which is how
the test knows that the code came from the wheel and not from ``src/``.
"""
from __future__ import annotations

import email.parser
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from tests.conftest import next_domain_id
from tripod_bringup.recording.mcap_file import open_recording

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
VERSION = PYPROJECT["project"]["version"]
SCRIPTS = PYPROJECT["project"]["scripts"]
# Every package of the repository: src/tripod_<x>/ holding the Python package tripod_<x>.
SRC_PACKAGES = [d.name for d in sorted((REPO / "src").glob("tripod_*"))
                if (d / d.name / "__init__.py").is_file()]
CONFIG_DATA = REPO / "src" / "tripod_bringup" / "tripod_bringup" / "config"
VERSIONED_CLIS = ("tripod-launch", "tripod-demo", "tripod-analyze", "tripod-record",
                  "tripod-play")
BUILD_TIMEOUT_S = 300.0  # build ~1 s, install ~1 s here
RUN_TIMEOUT_S = 300.0    # launch 0.2 sim s ~5 s, analysis ~2 s, demo run ~20 s here
# A module load line of PYTHONVERBOSE (as in tests/system/test_colcon.py): "# code object from
# /p/x.py" or "# /p/__pycache__/x.pyc matches /p/x.py".
# Not anchored to line ends: the node processes write to one stderr at once, so two load lines
# can share a line.
LOADED_FROM = re.compile(r"# (?:code object from|\S+ matches) '?(/\S+?\.py)'?")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "checkout"
    src.mkdir()
    for f in REPO.iterdir():
        if f.is_file() and not f.name.startswith("."):
            shutil.copy2(f, src)
    shutil.copytree(REPO / "src", src / "src", symlinks=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "--no-index", "--wheel-dir", str(tmp / "dist"), str(src)],
                       capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert r.returncode == 0, f"pip wheel failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    wheels = list((tmp / "dist").glob("*.whl"))
    assert len(wheels) == 1, f"expected one wheel, got {wheels}"
    return wheels[0]


@pytest.fixture(scope="module")
def target(wheel, tmp_path_factory) -> Path:
    t = tmp_path_factory.mktemp("target")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                        "--target", str(t), str(wheel)],
                       capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert r.returncode == 0, \
        f"pip install --target failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return t


def installed_env(target: Path, **extra: str) -> dict[str, str]:
    """The target first on the path, no config override, DDS on loopback on our own domain."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("TRIPOD_CONFIG_DIR", "AMENT_PREFIX_PATH", "PYTHONPATH")}
    env.update(PYTHONPATH=str(target), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(next_domain_id()), PYTHONUNBUFFERED="1", **extra)
    return env


def run(target: Path, cwd: Path, script: str, *args: str, env=None, **kw):
    """``script`` from the target's bin/ (pip --target writes the console scripts there)."""
    return subprocess.run([str(target / "bin" / script), *args], cwd=cwd,
                          env=env or installed_env(target), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, **kw)


def outside_repo(tmp_path: Path) -> Path:
    d = tmp_path / "elsewhere"
    d.mkdir()
    assert not d.resolve().is_relative_to(REPO), f"{d} is inside the repository"
    return d


def loaded_outside(stderr: str, target: Path) -> tuple[list[str], list[str]]:
    """(our modules loaded, those of them loaded from outside the target)."""
    ours = [p for p in LOADED_FROM.findall(stderr) if "/tripod_" in p]
    return ours, [p for p in ours if not Path(p).is_relative_to(target)]


def test_pyproject_packages_every_src_package():
    assert SRC_PACKAGES, "no src/tripod_*/tripod_* package found"
    where = PYPROJECT["tool"]["setuptools"]["packages"]["find"]["where"]
    assert sorted(where) == sorted(f"src/{p}" for p in SRC_PACKAGES), \
        "pyproject.toml [tool.setuptools.packages.find] where must list every src/tripod_* package"


def test_every_package_carries_the_pyproject_version():
    """One version: a colcon install reports its ament packages' versions (tripod_bringup's
    through `package_version`), so they must be pyproject.toml's."""
    for pkg in SRC_PACKAGES:
        d = REPO / "src" / pkg
        xml = re.search(r"<version>\s*([^<\s]+)\s*</version>", (d / "package.xml").read_text())
        setup = re.search(r"\bversion\s*=\s*['\"]([^'\"]+)['\"]", (d / "setup.py").read_text())
        assert xml and xml.group(1) == VERSION, f"{pkg}/package.xml version is not {VERSION}"
        assert setup and setup.group(1) == VERSION, f"{pkg}/setup.py version is not {VERSION}"


def test_config_is_one_copy_found_through_the_package(monkeypatch):
    from tripod_bringup.launch.arguments import parse_args
    from tripod_bringup.launch.planning import default_config_dir
    config = REPO / "config"
    assert config.is_symlink() and config.resolve() == CONFIG_DATA, \
        "the repository's config/ must be a link to tripod_bringup's package data"
    monkeypatch.delenv("TRIPOD_CONFIG_DIR", raising=False)
    assert default_config_dir() == CONFIG_DATA
    monkeypatch.setenv("TRIPOD_CONFIG_DIR", "/elsewhere/config")
    assert default_config_dir() == Path("/elsewhere/config")
    assert parse_args([]).config_dir == "/elsewhere/config"
    assert parse_args(["--config-dir", "/mine"]).config_dir == "/mine"


def test_wheel_carries_every_module_the_mjcf_the_config_and_the_metadata(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for pkg in SRC_PACKAGES:
            root = REPO / "src" / pkg
            modules = [p.relative_to(root).as_posix() for p in (root / pkg).rglob("*.py")
                       if "__pycache__" not in p.parts]
            missing = [m for m in modules if m not in names]
            assert not missing, f"the wheel lacks {missing}"
        assert "tripod_description/tripod.xml" in names, "the wheel lacks the MJCF"
        configs = sorted(p for p in CONFIG_DATA.iterdir() if p.is_file())
        assert {p.name for p in configs} >= {"scenario.yaml", "noise.yaml", "estimator.yaml",
                                             "dhsmc.yaml", "ismc.yaml", "id.yaml"}
        for p in configs:
            entry = f"tripod_bringup/config/{p.name}"
            assert entry in names, f"the wheel lacks {entry}"
            assert z.read(entry) == p.read_bytes(), f"{entry} differs from config/{p.name}"
        dist_info = f"tripod_stack-{VERSION}.dist-info"
        meta = email.parser.Parser().parsestr(z.read(f"{dist_info}/METADATA").decode())
        entry_points = z.read(f"{dist_info}/entry_points.txt").decode()
    assert meta["Name"] == "tripod-stack" and meta["Version"] == VERSION
    assert meta["License-Expression"] == "Apache-2.0"
    assert meta["Summary"]
    assert {u.split(",")[0] for u in meta.get_all("Project-URL")} >= {"Homepage", "Repository"}
    assert f"{dist_info}/licenses/LICENSE" in names
    for script, target in SCRIPTS.items():
        assert f"{script} = {target}" in entry_points, f"the wheel lacks the script {script}"


@pytest.mark.timeout(900)
def test_installed_wheel_launches_records_and_analyzes_outside_the_repo(target, tmp_path):
    cwd = outside_repo(tmp_path)
    for script in SCRIPTS:
        assert os.access(target / "bin" / script, os.X_OK), f"pip --target wrote no {script}"
    for cli in VERSIONED_CLIS:
        r = run(target, cwd, cli, "--version")
        assert (r.returncode, r.stdout.strip()) == (0, f"{cli} {VERSION}"), r.stderr
    r = subprocess.run([sys.executable, "-c", "from tripod_bringup.launch.planning import "
                        "default_config_dir; print(default_config_dir())"],
                       cwd=cwd, env=installed_env(target), capture_output=True, text=True,
                       timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip()) == target / "tripod_bringup" / "config"

    env = installed_env(target, PYTHONVERBOSE="1")
    r = run(target, cwd, "tripod-launch", "--in-process", "--duration", "0.2", "--record",
            "run.mcap", env=env)
    errors = [ln for ln in r.stderr.splitlines() if not ln.startswith(("#", "import "))]
    assert r.returncode == 0, "tripod-launch failed:\n" + "\n".join(errors[-30:])
    ours, outside = loaded_outside(r.stderr, target)
    assert any(p.endswith("tripod_sim/sim_node.py") for p in ours), "no load of sim_node seen"
    assert not outside, f"modules loaded from outside the wheel's target: {outside[:5]}"
    run_info = open_recording(cwd / "run.mcap").run_info
    assert run_info["scenario"] == str(target / "tripod_bringup" / "config" / "scenario.yaml")

    r = run(target, cwd, "tripod-analyze", "run.mcap", "--out", "an/", env=env)
    errors = [ln for ln in r.stderr.splitlines() if not ln.startswith(("#", "import "))]
    assert r.returncode == 0, "tripod-analyze failed:\n" + "\n".join(errors[-30:])
    _, outside = loaded_outside(r.stderr, target)
    assert not outside, f"modules loaded from outside the wheel's target: {outside[:5]}"
    metrics = json.loads((cwd / "an" / "metrics.json").read_text())
    assert [m["controller"] for m in metrics] == ["dhsmc"]
    assert metrics[0]["duration_s"] == pytest.approx(0.2, abs=0.01)
    assert (cwd / "an" / "report.md").stat().st_size > 0
    assert list((cwd / "an").glob("*.png")), "tripod-analyze wrote no plots"


@pytest.mark.timeout(900)
def test_installed_demo_writes_results_of_the_directory_it_runs_from(target, tmp_path):
    cwd = outside_repo(tmp_path)
    env = installed_env(target, PYTHONVERBOSE="1")
    r = run(target, cwd, "tripod-demo", "--runs", "dhsmc_raw", "--duration", "0.2", env=env)
    errors = [ln for ln in r.stderr.splitlines() if not ln.startswith(("#", "import "))]
    assert r.returncode == 0, "tripod-demo failed:\n" + "\n".join(errors[-30:])
    # separate node processes: each loaded its node from the wheel too
    ours, outside = loaded_outside(r.stderr, target)
    for node in ("tripod_sim/sim_node.py", "tripod_controller/controller_node.py",
                 "tripod_bringup/recording/recorder_node.py"):
        assert any(p.endswith(node) for p in ours), f"no load of {node} seen"
    assert not outside, f"modules loaded from outside the wheel's target: {outside[:5]}"
    results = cwd / "results"
    for f in ("dhsmc_raw.mcap", "metrics.json", "report.md"):
        assert (results / f).is_file(), f"tripod-demo wrote no results/{f} in {cwd}"


def test_installed_tools_name_a_missing_parameter_file_in_one_line(target, tmp_path):
    cwd = outside_repo(tmp_path)
    empty, other = cwd / "empty", cwd / "other"
    empty.mkdir()
    other.mkdir()
    hint = "does not exist (--config-dir or TRIPOD_CONFIG_DIR)"
    cases = [  # (script, args, TRIPOD_CONFIG_DIR, the directory the message must name)
        ("tripod-demo", ["--config-dir", str(empty)], None, empty),
        ("tripod-launch", ["--in-process"], str(empty), empty),
        # --config-dir beats the variable
        ("tripod-launch", ["--in-process", "--config-dir", str(other)], str(empty), other),
        ("tripod-demo", ["--config-dir", str(other)], str(empty), other),
    ]
    for script, args, env_dir, named in cases:
        env = installed_env(target, **({"TRIPOD_CONFIG_DIR": env_dir} if env_dir else {}))
        r = run(target, cwd, script, *args, env=env)
        assert r.returncode != 0
        assert r.stderr.strip() == f"{script}: parameter file {named / 'scenario.yaml'} {hint}", \
            f"{script} {args}:\n{r.stderr}"
