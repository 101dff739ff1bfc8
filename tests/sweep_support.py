"""Cell functions for the sweep tests (tests/tripod_bringup/test_sweep.py): `run_cell` wrapped
so that a test can count where and how often a cell ran, or kill its worker. Shipped to the Dask
workers by value (cloudpickle), as the workers cannot import the tests."""
from __future__ import annotations

import os
import signal
import uuid
from pathlib import Path

from tripod_bringup.sweep.grid import run_cell


class CountingCell:
    """run_cell, leaving one file per execution in ``log_dir``: ``<key>.<pid>.<random>``."""

    def __init__(self, log_dir: Path):
        self.log_dir = Path(log_dir)

    def __call__(self, cell, base):
        (self.log_dir / f"{cell.key}.{os.getpid()}.{uuid.uuid4().hex[:6]}").touch()
        return run_cell(cell, base)

    def executions(self) -> list[str]:
        """The keys of the cells run, once per execution."""
        return sorted(p.name.split(".")[0] for p in self.log_dir.iterdir())


class KillWorkerFirstTime(CountingCell):
    """As CountingCell, but the first time it gets ``victim`` it writes its pid to
    ``marker`` and SIGKILLs its own worker process, mid-cell."""

    def __init__(self, log_dir: Path, victim: str, marker: Path):
        super().__init__(log_dir)
        self.victim, self.marker = victim, Path(marker)

    def __call__(self, cell, base):
        if cell.key == self.victim:
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                (self.log_dir / f"{cell.key}.{os.getpid()}.killed").touch()
                os.kill(os.getpid(), signal.SIGKILL)
        return super().__call__(cell, base)
