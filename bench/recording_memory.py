"""The recorder's writer memory over a long recording (issue 25: memory flat after the first
minute), the shipped chunk size beside the one before it, in the same run.

Usage: .venv/bin/python bench/recording_memory.py [--minutes 10] [--rtf 1.0]
       [--chunk-kb 256 4096 ...]

No ROS graph: the loop's traffic at ``--rtf`` (the topics and sizes of bench/recorder.py's
replay: eleven topics at 500 Hz, markers at ~31 Hz, /diagnostics at 1 Hz) is written through
`McapRecordingWriter`, whose clock follows the messages' times, so its flush policy closes a
chunk as often as in a real run at that factor. Each chunk size runs in a process of its own
and reports its resident memory after the first minute and at the end (garbage collected
both times). The MCAP writer keeps every chunk's index in memory until the file is finished
(the summary at its end): that, not the messages, is what grows.
"""
from __future__ import annotations

import argparse
import gc
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/recorder.py
from recorder import DIAGNOSTICS_EVERY, FAST_TOPICS, MARKERS_EVERY, payloads  # noqa: E402

PERIOD_NS = 2_000_000  # 500 Hz


def _rss_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def write_for(minutes: float, rtf: float, chunk_bytes: int, out: Path) -> dict:
    from tripod_bringup.recording.recorder import ChannelSpec, McapRecordingWriter
    from tripod_msgs_py import qos, topics
    from tripod_msgs_py.mcap_schema import ros2msg_schema

    data = payloads()
    specs = []
    for topic in data:
        schema = ros2msg_schema(topics.topic_type(topic))
        specs.append(ChannelSpec(topic=topic, schema_name=schema.name,
                                 schema_data=schema.data,
                                 offered_qos_yaml=qos.topic_offered_qos_yaml(topic)))
    wall = [0.0]  # the writer's clock: sim time over the real-time factor
    writer = McapRecordingWriter(out, specs, chunk_size_bytes=chunk_bytes,
                                 clock=lambda: wall[0])
    periods = int(minutes * 60 * rtf * 1e9 / PERIOD_NS)
    first_minute = int(60 * rtf * 1e9 / PERIOD_NS)
    rss = {}
    for k in range(periods):
        t = k * PERIOD_NS
        wall[0] = t * 1e-9 / rtf
        for topic in FAST_TOPICS:
            writer.write(topic, data[topic], log_time_ns=t, publish_time_ns=t, sequence=k)
        if k % MARKERS_EVERY == 0:
            writer.write("/robot/markers", data["/robot/markers"], log_time_ns=t,
                         publish_time_ns=t)
        if k % DIAGNOSTICS_EVERY == 0:
            writer.write("/diagnostics", data["/diagnostics"], log_time_ns=t, publish_time_ns=t)
        if k in (first_minute, periods - 1):
            gc.collect()
            rss["after_first_minute" if k == first_minute else "end"] = _rss_kb()
        if k % (periods // 10 or 1) == 0:
            print(f"  chunk {chunk_bytes // 1024} kB: {100 * k / periods:3.0f} %",
                  file=sys.stderr, flush=True)
    summary = writer.close()
    return {"chunk_kb": chunk_bytes // 1024, "messages": summary.message_count,
            "chunks": len(_chunk_indexes(out)), **rss}


def _chunk_indexes(path: Path) -> list:
    from mcap.reader import make_reader
    with path.open("rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rtf", type=float, default=1.0)
    ap.add_argument("--chunk-kb", type=int, nargs="+", default=None,
                    help="chunk sizes to compare (default: 256, the size before issue 25, "
                    "and the shipped default)")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    if opts.child:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(write_for(opts.minutes, opts.rtf, opts.child * 1024,
                                       Path(tmp) / "memory.mcap")))
        return 0
    from tripod_bringup.recording.recorder import CHUNK_SIZE_BYTES
    sizes = opts.chunk_kb or [256, CHUNK_SIZE_BYTES // 1024]
    print(f"recorder writer memory, {opts.minutes:g} min at {opts.rtf:g}x "
          "(resident memory after the first minute and at the end; target growth < 2 % of the "
          "recorder's resident memory, ~120 MB in a run)")
    print(f"{'chunk kB':>9} {'chunks':>7} {'messages':>9} {'1 min MB':>9} {'end MB':>7} "
          f"{'growth MB':>10}")
    for kb in sizes:
        done = subprocess.run([sys.executable, __file__, "--child", str(kb), "--minutes",
                               str(opts.minutes), "--rtf", str(opts.rtf)],
                              stdout=subprocess.PIPE, text=True, check=True)
        r = json.loads(done.stdout.splitlines()[-1])
        a, e = r["after_first_minute"] / 1024, r["end"] / 1024
        print(f"{kb:>9} {r['chunks']:>7} {r['messages']:>9} {a:>9.1f} {e:>7.1f} {e - a:>10.2f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
