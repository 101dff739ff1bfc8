"""The installed version, for every CLI's ``--version``: read from the package metadata, so
that pyproject.toml's ``version`` is the one source (no copy to keep in step here)."""
from __future__ import annotations

import argparse
from importlib import metadata

# pip installs the whole stack as the distribution of pyproject.toml; a colcon install has one
# distribution per ament package instead (its setup.py, kept equal by tests/test_wheel.py).
DISTRIBUTIONS = ("tripod-stack", "tripod_runtime")


def package_version() -> str:
    for dist in DISTRIBUTIONS:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return "unknown (not installed)"


def add_version_argument(parser: argparse.ArgumentParser) -> None:
    """``--version``: print ``<prog> <version>`` and exit 0."""
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
