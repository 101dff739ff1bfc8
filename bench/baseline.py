"""The code of an older revision, importable beside the current one, for benchmarks that print
the old figure beside the new in the same run (issue 24).

``load_baseline(rev, packages)`` copies each package of ``packages`` (``src/<pkg>/<pkg>``) at
git revision ``rev`` into a temporary directory as ``baseline_<pkg>``, its imports of those
packages renamed, and puts the directory on sys.path: ``import baseline_tripod_sim`` is then
the old simulator, using the old tripod_msgs_py, and the current versions of every other
package (tripod_description, tripod_scenario, rclpy).
"""
from __future__ import annotations

import atexit
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the last commit before issue 24's work on the simulator and the messages
BASELINE_REV = "51be05bf9605173a2ce13b593a6c0353bb96993b"


def load_baseline(rev: str = BASELINE_REV,
                  packages: tuple[str, ...] = ("tripod_msgs_py", "tripod_sim")) -> Path:
    """The directory holding ``baseline_<pkg>`` for each package at ``rev`` (now importable)."""
    out = Path(tempfile.mkdtemp(prefix="tripod-baseline-"))
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    renamed = re.compile(r"^(\s*(?:from|import)\s+)(" + "|".join(packages) + r")\b", re.M)
    for pkg in packages:
        prefix = f"src/{pkg}/{pkg}/"
        listing = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "-r", "--name-only", rev,
                                  prefix], check=True, capture_output=True, text=True).stdout
        files = [f for f in listing.splitlines() if f.endswith(".py")]
        if not files:
            raise RuntimeError(f"no {prefix}*.py at revision {rev}")
        for path in files:
            text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True,
                                  capture_output=True, text=True).stdout
            target = out / f"baseline_{pkg}" / path[len(prefix):]
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(renamed.sub(r"\1baseline_\2", text))
    sys.path.insert(0, str(out))
    return out
