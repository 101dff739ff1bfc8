"""`tripod-launch --in-process` reruns bit for bit (issue 17; README: "a run is reproducible
from its seed: bit for bit with --in-process (tested)").

tests/system/test_pipeline.py checks it on nodes the test builds and spins itself; here the
launcher's own in-process path runs, as a user starts it, twice with the same seed (side by
side, each in a namespace of its own), each recording itself: the true state, the estimate
and the command of every period are the same bytes in both recordings.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.harness import kill_processes
from tripod_bringup.recording.mcap_file import open_recording
from tripod_msgs_py import topics

CONFIG = Path(__file__).resolve().parents[2] / "config"
DURATION_S = 0.4  # 200 periods (the start-up, ~5 s a run, dominates)
PERIODS = round(DURATION_S / 0.002)
COMPARED = (topics.GROUND_TRUTH_STATE, topics.ESTIMATOR_STATE,
            topics.CONTROLLER_EFFORT_COMMANDS)


def _launch(out: Path, seed: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tripod_bringup.launch.main", "--in-process", "--duration",
         str(DURATION_S), "--seed", str(seed), "--config-dir", str(CONFIG), "--quiet",
         "--record", str(out)],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _by_stamp(path: Path) -> dict[str, dict[int, bytes]]:
    """{topic: {stamp ns: the CDR bytes first recorded with it}} (a start-up re-send repeats
    a stamp with the same bytes)."""
    out = {t: {} for t in COMPARED}
    for m in open_recording(path).messages:
        if m.topic in out:
            out[m.topic].setdefault(m.publish_time_ns, bytes(m.data))
    return out


def test_two_in_process_launches_with_one_seed_record_the_same_bytes(ros_context, tmp_path):
    runs = {name: (tmp_path / f"{name}.mcap", seed)
            for name, seed in (("first", 3), ("again", 3))}
    procs = {name: _launch(path, seed) for name, (path, seed) in runs.items()}
    outputs = {}
    try:
        for name, p in procs.items():
            outputs[name] = p.communicate(timeout=240)[0]  # only against a hang
    finally:
        kill_processes(procs.values())
    for name, p in procs.items():
        assert p.returncode == 0, f"{name}:\n{outputs[name][-3000:]}"
    first, again = (_by_stamp(runs[n][0]) for n in ("first", "again"))
    for topic in COMPARED:
        # every period from t = 0 is recorded (the simulator held t = 0 for the recorder)
        assert len(first[topic]) >= PERIODS and min(first[topic]) == 0, topic
        assert first[topic].keys() == again[topic].keys(), topic
        differing = [t for t in first[topic] if first[topic][t] != again[topic][t]]
        assert not differing, f"{topic}: the runs part at t = {min(differing) / 1e9} s"
    # what is compared moves: the noisy estimate and the commands change every period
    for topic in (topics.ESTIMATOR_STATE, topics.CONTROLLER_EFFORT_COMMANDS):
        assert len(set(first[topic].values())) == len(first[topic]), topic
