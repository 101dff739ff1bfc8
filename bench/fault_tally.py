"""The fault tests, run again and again, with the second core kept busy (issue 11).

Usage: .venv/bin/python bench/fault_tally.py [--runs 10] [--no-busy] [--tests FILE ...]

Each run is one ``pytest`` of the fault tests in a fresh process (its own ROS domain ids, as
conftest gives them). While the runs go on, a helper process started and stopped here keeps
one core busy (a pure Python loop), as a second user of a 2-core machine would. Prints the
passes and failures of every test over the runs, and the wall time of each run.
"""
from __future__ import annotations

import argparse
import glob
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUSY = "while True:\n    pass\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--no-busy", action="store_true", help="no helper keeping a core busy")
    ap.add_argument("--tests", nargs="+", default=sorted(glob.glob(str(ROOT / "tests" / "faults" /
                                                                     "test_*.py"))))
    opts = ap.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    busy = None if opts.no_busy else subprocess.Popen([sys.executable, "-c", BUSY])
    tally: dict[str, list[str]] = defaultdict(list)
    walls = []
    out_dir = Path(tempfile.mkdtemp(prefix="tripod_fault_tally_"))
    print(f"fault tests x {opts.runs}, {'a helper keeping one core busy' if busy else 'no helper'}"
          f"; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)
    try:
        for run in range(1, opts.runs + 1):
            xml = out_dir / f"run{run}.xml"
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                f"--junitxml={xml}", *opts.tests], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            walls.append(time.monotonic() - t0)
            (out_dir / f"run{run}.log").write_text(r.stdout)
            failed = 0
            for case in ET.parse(xml).getroot().iter("testcase"):
                name = f"{case.get('classname').split('.')[-1]}::{case.get('name')}"
                bad = case.find("failure") is not None or case.find("error") is not None
                failed += bad
                tally[name].append("fail" if bad else
                                   "skip" if case.find("skipped") is not None else "pass")
            print(f"run {run}: {failed} failed, {walls[-1]:.0f} s, load average "
                  f"{os.getloadavg()[0]:.2f}", flush=True)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    print(f"\n{'test':<100} {'pass':>4} {'fail':>4}")
    for name, results in sorted(tally.items()):
        print(f"{name:<100} {results.count('pass'):>4} {results.count('fail'):>4}")
    total_fail = sum(r.count("fail") for r in tally.values())
    print(f"\n{len(tally)} tests x {opts.runs} runs: {total_fail} failures; runs took "
          f"{min(walls):.0f} to {max(walls):.0f} s (logs in {out_dir})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
