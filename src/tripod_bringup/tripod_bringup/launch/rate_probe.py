"""``tripod-launch --free-run --real-time-factor auto``: short probe runs find the factor.

Each probe is the run itself (the same nodes, parameters and, when the run records, a recorder
writing to a scratch file: the recorder is part of the load), free-running for `PROBE_WALL_S`
of wall time in a namespace of its own; the simulator's counts after its start say whether it
held (`rate_advice`). The first probe asks 1x; a probe that does not hold is followed by one
at its recommendation, until one holds or none is left (at most len(FACTOR_LADDER) probes).
"""
from __future__ import annotations

import copy
import sys
import tempfile
from pathlib import Path

from tripod_bringup.launch.rate_advice import FACTOR_LADDER, MIN_FACTOR, START_S, next_probe

PROBE_WALL_S = 3.0  # wall seconds each probe runs: its start (1 s of sim time) and 2 s judged


def probe_opts(opts, factor: float, scratch: Path, k: int):
    """The run's options for probe ``k`` at ``factor``: quiet, without restarts, in a fresh
    namespace, recording (if the run records) to ``scratch``."""
    from tripod_bringup.launch.planning import fresh_namespace
    probe = copy.copy(opts)
    probe.real_time_factor = factor
    probe.duration = max(PROBE_WALL_S * factor, START_S + 0.5)  # sim s: past the start
    probe.quiet, probe.respawn = True, ()
    probe.namespace, probe.namespace_chosen = fresh_namespace(), False
    probe.record = str(scratch / f"probe_{k}.mcap") if opts.record else None
    return probe


def probe_real_time_factor(opts, run_once) -> tuple[float, int]:
    """(the largest factor a probe held, 0) or (0, the failed probe's exit code); (0, 0) when
    not even MIN_FACTOR holds (said on stderr). ``run_once(plan, opts, outcome)`` runs one
    probe (`launch.run_once`)."""
    from tripod_bringup.launch.planning import plan
    factor = FACTOR_LADDER[0]
    with tempfile.TemporaryDirectory(prefix="tripod-rtf-") as scratch:
        for k in range(len(FACTOR_LADDER)):
            probe, outcome = probe_opts(opts, factor, Path(scratch), k), {}
            code = run_once(plan(probe), probe, outcome)
            if code:
                print(f"tripod-launch: --real-time-factor auto: the probe run at {factor:g}x "
                      f"failed (exit {code})", file=sys.stderr)
                return 0.0, code
            advice = outcome.get("advice")
            if advice is None:
                print("tripod-launch: --real-time-factor auto: the probe run at "
                      f"{factor:g}x ended without the simulator's counts", file=sys.stderr)
                return 0.0, 1
            print(f"[tripod-launch] --real-time-factor auto, probe {k + 1}: {advice.line()}",
                  flush=True)
            if advice.holds:
                print(f"[tripod-launch] --real-time-factor auto: running at {factor:g}",
                      flush=True)
                return factor, 0
            following = next_probe(advice)
            if following is None:
                break
            factor = following
    print(f"tripod-launch: --real-time-factor auto: not even {MIN_FACTOR:g}x holds on this "
          "machine; run in lock-step (without --free-run)", file=sys.stderr)
    return 0.0, 0
