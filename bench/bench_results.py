"""A bench's measured figures as the committed results file the docs quote (issue 29 §2).

``write_results(name, figures, command=..., baseline=..., provenance=...)`` writes
``docs/results/bench/<name>.json``: the figures, the command that measured them, when (UTC),
the machine (CPU count, load average over 1, 5 and 15 minutes, platform) and the baseline
measured in the same run, then fills every page's figures from it (tools/doc_figures.py), so
that a bench run with ``--write-results`` updates README.md and docs/ in one step and
`tests/test_doc_figures.py` checks the pages against the file. A figure is a number, a
[low, high] range or a short string; its key is the one the pages' ``<!--fig:NAME.KEY-->``
markers name.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = ROOT / "docs" / "results" / "bench"


def machine() -> dict:
    """What the figures depend on besides the code: the CPUs and how loaded they were."""
    return {"cpus": os.cpu_count(), "load_average": [round(x, 2) for x in os.getloadavg()],
            "platform": platform.platform(), "python": platform.python_version(),
            "note": "measured by the bench at the end of its run"}


def add_flag(parser) -> None:
    parser.add_argument("--write-results", action="store_true",
                        help="write the measured figures to docs/results/bench/ and refill "
                        "the docs' figures from them (tools/doc_figures.py)")


def write_results(name: str, figures: dict, *, command: str, provenance: str,
                  baseline: dict | None = None, directory: Path = RESULTS_DIR,
                  fill_docs: bool = True) -> Path:
    """Write ``directory/<name>.json`` and (``fill_docs``) refill the pages; the path."""
    bad = [k for k, v in figures.items()
           if not isinstance(v, (int, float, str, list)) or isinstance(v, bool)]
    if bad:
        raise ValueError(f"figures {bad}: expected numbers, [low, high] or strings")
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.json"
    data = {"command": command,
            "measured": datetime.datetime.now(datetime.timezone.utc).strftime(
                "%Y-%m-%d %H:%M UTC"),
            "machine": machine(), "provenance": provenance, "baseline": baseline,
            "figures": figures}
    path.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}",
          file=sys.stderr)
    if fill_docs:
        subprocess.run([sys.executable, str(ROOT / "tools" / "doc_figures.py")], check=True)
    return path
