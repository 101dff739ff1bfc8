"""The harness the tests and the benches share (bench/ puts tests/ on sys.path for it).

- `spin_until`: spin an executor until something happened, on
  `tripod_runtime.spinning.spin_while` (every executor wait bounded); the wall deadline is only
  against a hang: a test counts periods and messages, never wall time.
- `stop_processes` / `kill_processes`: end the node processes a test or bench started.
"""
from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterable, Mapping

from tripod_runtime.spinning import spin_while

WALL_DEADLINE_S = 60.0  # against a hang only: discovery takes 0.1 to 3.4 s here


def spin_until(executor, predicate, timeout_s: float = WALL_DEADLINE_S) -> bool:
    """Spin ``executor`` until ``predicate()`` is true (True) or ``timeout_s`` wall seconds
    passed (False)."""
    spin_while(executor, lambda: not predicate(), timeout_s=timeout_s)
    return bool(predicate())


def stop_processes(procs: Mapping[str, subprocess.Popen], *, timeout_s: float,
                   sig: int = signal.SIGINT) -> dict[str, int]:
    """Send ``sig`` to each process still running, then wait at most ``timeout_s`` for each;
    one that ignores it is killed. Returns name -> exit code (-9, -SIGKILL: it ignored ``sig``
    and was killed); a test asserts every code is 0."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(sig)
    codes: dict[str, int] = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
    return codes


def kill_processes(procs: Iterable[subprocess.Popen]) -> None:
    """Kill and reap each process still running (a ``finally`` after a failed or hung
    test: no process outlives it)."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()
