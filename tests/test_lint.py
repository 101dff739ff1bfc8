"""ruff (lint and import order, configured in pyproject.toml's [tool.ruff]) finds nothing in
the project's Python: the sources, the tests, the benchmarks and the tools (issue 30)."""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.core  # no ROS node: `pytest -m core`

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ("src", "tests", "bench", "tools")


def test_ruff_finds_nothing():
    ruff = Path(sys.executable).parent / "ruff"
    assert ruff.is_file(), f"{ruff}: ruff is in requirements.txt (make venv installs it)"
    r = subprocess.run([str(ruff), "check", "--no-cache", *CHECKED], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"ruff check {' '.join(CHECKED)}:\n{r.stdout[-6000:]}{r.stderr}"
