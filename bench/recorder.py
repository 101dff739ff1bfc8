"""The recorder's CPU per message (issue 24): the sink beside the old callback path, one run.

Usage: .venv/bin/python bench/recorder.py [--periods 2500] [--rtf 1.0] [--priority 5]
       [--taskset CPUS] [--stall-ms MS] [--writer-depth N ...] [--only sink] [--domain-id N]

A publisher in this process replays the loop's traffic of a recorded free run: eleven topics
at 500 Hz (/clock, the sensors, the truth, the disturbance, the estimate, the odometry, the
reference, the commands, the sliding surface), /robot/markers at about 30 Hz, /diagnostics
at 1 Hz, as CDR bytes of the contract's messages, each publisher offering the contract's QoS
(`qos.offered`). Two recorders take it in turn, each in a process of its own (under
SCHED_FIFO ``--priority`` where permitted: 5, as tripod-launch runs it below a loop at 10):

- baseline: the recorder before issue 24, the messages taken by a SingleThreadedExecutor, each
  callback reading the stamp, following the sequence numbers and writing the MCAP message
  (chunks, compression, indexes) on the receive path;
- sink: recorder_node as it is (`recorder.RecordingSink`): a receive thread that takes the
  bytes, a writer thread at normal priority that does the rest.

Each recorder's CPU is the sum over all its threads (the middleware's included) of the
kernel's run time (/proc/PID/task/*/schedstat, ns), from the first message to the last
acknowledgement, divided by the messages sent; the threads that took more than 0.1 us per
message are listed (receive and writer are named, the middleware's are dds.*). What each
file holds is compared with what was sent: the messages lost.

``--stall-ms``: the recorder's process is stopped (SIGSTOP) that long in the middle of the
traffic, as a recorder the kernel does not run (every thread, the middleware's included);
what it then loses depends on the writers' history (``--writer-depth``, each value a run of
its own; default `qos.WRITER_DEPTH`): a reliable writer repairs only what it still keeps. The
publisher's resident memory when the traffic ends is printed beside it (the history costs
only while samples wait for a reader; compare runs of one depth each: a process's memory
does not shrink after the first).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py
from domains import bench_domain_id  # noqa: E402

FAST_TOPICS = ("/clock", "/joint_states", "/imu", "/base_pose", "/ground_truth/state",
               "/disturbance", "/estimator/state", "/estimator/odom", "/controller/reference",
               "/controller/effort_commands", "/controller/sliding_surface")
MARKERS_EVERY = 16    # periods: ~31 Hz at 500 Hz
DIAGNOSTICS_EVERY = 500


def payloads() -> dict[str, bytes]:
    """One message of each recorded topic, CDR, of the loop's sizes."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu
    from visualization_msgs.msg import Marker, MarkerArray

    from tripod_msgs_py import conversions as conv
    q18, q12 = np.linspace(-1, 1, 18), np.linspace(-1, 1, 12)
    coords = serialize_message(conv.coordinates_to_msg(1.0, q18, q18))
    joints = serialize_message(conv.encoders_to_msg(1.0, q12, q12, q12))
    markers = MarkerArray(markers=[Marker(ns="truth/links", id=i) for i in range(32)])
    for m in markers.markers:
        m.header.frame_id = "world"
    out = {t: coords for t in ("/ground_truth/state", "/estimator/state",
                                 "/controller/reference")}
    out.update({"/clock": serialize_message(conv.clock_to_msg(1.0)), "/joint_states": joints,
                "/disturbance": joints, "/controller/sliding_surface": joints,
                "/controller/effort_commands": serialize_message(
                    conv.effort_command_to_msg(1.0, q12)),
                "/imu": serialize_message(Imu()), "/base_pose": serialize_message(
                    PoseWithCovarianceStamped()), "/estimator/odom": serialize_message(Odometry()),
                "/robot/markers": serialize_message(markers),
                "/diagnostics": serialize_message(conv.counters_to_msg(1.0, "bench", {
                    f"counter {i}": i for i in range(20)}))})
    return out


def serve_baseline(out: str, topic_names: list[str]) -> int:
    """The recorder before issue 24 (its receive path, frozen here): callbacks on a
    SingleThreadedExecutor, each writing its message into the MCAP."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    from tripod_bringup.recording.mcap_file import RECORDER_METADATA
    from tripod_bringup.recording.recorder import ChannelSpec, McapRecordingWriter, SequenceGaps
    from tripod_msgs_py import qos, topics
    from tripod_msgs_py.cdr import SEQUENCE_STAMPED_TYPES, cdr_leading_stamp_ns
    from tripod_msgs_py.mcap_schema import ros2msg_schema
    from tripod_runtime.realtime import realtime_priority_from_env, realtime_scheduling
    rclpy.init()
    node = Node("recorder_node")
    specs, in_seq = [], {}
    for t in topic_names:
        s = ros2msg_schema(topics.topic_type(t))
        in_seq[t] = s.name in SEQUENCE_STAMPED_TYPES
        specs.append(ChannelSpec(t, s.name, s.data, qos.topic_offered_qos_yaml(t)))
    writer = McapRecordingWriter(out, specs)
    gaps = SequenceGaps()

    def on_message(topic, data, info):
        received_ns = int(info.get("received_timestamp", 0)) or time.time_ns()
        try:
            stamp_ns = cdr_leading_stamp_ns(data, in_sequence=in_seq[topic])
        except ValueError:
            stamp_ns = received_ns
        seq = int(info.get("publication_sequence_number") or 0)
        gaps.seen(topic, seq, lambda: node.count_publishers(topic))
        writer.write(topic, data, log_time_ns=received_ns, publish_time_ns=stamp_ns,
                     sequence=seq & 0xFFFFFFFF)

    for t in topic_names:
        o = qos.TOPIC_QOS[t]
        node.create_subscription(topics.topic_type(t), t,
                                 lambda d, i, t=t: on_message(t, d, i),
                                 QoSProfile(history=o.history, depth=1000,
                                            reliability=o.reliability, durability=o.durability),
                                 raw=True)
    node.create_timer(0.25, writer.flush_if_due)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    priority = realtime_priority_from_env()
    if priority:
        realtime_scheduling(priority)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    writer.add_metadata(RECORDER_METADATA, gaps.as_metadata())
    writer.close()
    return 0


def _threads(pid: int) -> dict[str, tuple[str, int]]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            ns = int(Path(f"/proc/{pid}/task/{tid}/schedstat").read_text().split()[0])
        except (OSError, ValueError):
            continue
        out[tid] = (name, ns)
    return out


def measure(kind: str, out: Path, opts, data: dict[str, bytes]) -> dict:
    """Start recorder ``kind``, send the traffic, stop it; its CPU and what it lost."""
    import rclpy
    from rclpy.duration import Duration

    from tripod_bringup.recording.mcap_file import open_recording
    from tripod_msgs_py import qos, topics
    names = list(data)
    env = {**os.environ, "TRIPOD_RT_PRIORITY": str(opts.priority)}
    if kind == "baseline":
        cmd = [sys.executable, __file__, "--serve-baseline", str(out), *names]
    else:
        cmd = [sys.executable, "-m", "tripod_bringup.recording.recorder_node", "--ros-args", "-p",
               f"output:={out}", "-p", f"topics:=[{','.join(names)}]"]
    if opts.taskset:
        cmd = ["taskset", "-c", opts.taskset] + cmd
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_publisher", context=ctx)
    depth, qos.WRITER_DEPTH = qos.WRITER_DEPTH, opts.depth  # (this process's writers only)
    try:
        pubs = {t: node.create_publisher(topics.topic_type(t), t,
                                         qos.offered(qos.TOPIC_QOS[t])) for t in names}
    finally:
        qos.WRITER_DEPTH = depth
    deadline = time.monotonic() + 30.0
    while any(p.get_subscription_count() < 1 for p in pubs.values()):
        if time.monotonic() > deadline or proc.poll() is not None:
            raise SystemExit(f"{kind}: the recorder did not subscribe")
        time.sleep(0.05)
    time.sleep(1.0)  # (the reader side matches after the writer side; a bench may wait)
    sent = dict.fromkeys(names, 0)
    before = _threads(proc.pid)
    period, t0, stall_end = 0.002 / opts.rtf, time.monotonic(), None
    for k in range(opts.periods):
        while time.monotonic() < t0 + k * period:
            time.sleep(0.0002)
        due = list(FAST_TOPICS) + (["/robot/markers"] if k % MARKERS_EVERY == 0 else []) + (
            ["/diagnostics"] if k % DIAGNOSTICS_EVERY == 0 else [])
        for t in due:
            pubs[t].publish(data[t])
            sent[t] += 1
        if opts.stall_ms and k == opts.periods // 2:
            proc.send_signal(signal.SIGSTOP)
            stall_end = time.monotonic() + opts.stall_ms / 1e3
        if opts.stall_ms and k > opts.periods // 2 and stall_end and time.monotonic() >= stall_end:
            proc.send_signal(signal.SIGCONT)
            stall_end = None
    if stall_end:
        proc.send_signal(signal.SIGCONT)
    rss_mb = _rss_mb()
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=30))
    time.sleep(0.5)  # the last batches written
    after = _threads(proc.pid)
    n = sum(sent.values())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    per_thread = {}
    for tid, (name, ns) in after.items():
        us = (ns - before.get(tid, (name, 0))[1]) / n / 1e3
        if us > 0.1:
            per_thread[f"{name}/{tid}"] = us
    counts = open_recording(out).counts()
    lost = {t: sent[t] - counts.get(t, 0) for t in names if sent[t] != counts.get(t, 0)}
    return {"us_per_msg": sum(per_thread.values()), "threads": per_thread, "sent": n,
            "lost": lost, "wall_s": time.monotonic() - t0, "stderr": err, "rss_mb": rss_mb}


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=2500, help="control periods sent (2 ms)")
    ap.add_argument("--rtf", type=float, default=1.0, help="pace (1: 500 periods a second)")
    ap.add_argument("--priority", type=int, default=5,
                    help="the recorders' SCHED_FIFO priority (0: normal)")
    ap.add_argument("--taskset", default="", help="CPUs of the recorders (taskset -c)")
    ap.add_argument("--stall-ms", type=float, default=0.0,
                    help="stop the recorder's process this long mid-run (SIGSTOP)")
    ap.add_argument("--writer-depth", type=int, nargs="+", default=None,
                    help="the publishers' history (default qos.WRITER_DEPTH); one run each")
    ap.add_argument("--only", choices=("baseline", "sink"), default=None)
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--out", default="/tmp/bench_recorder")
    ap.add_argument("--serve-baseline", nargs="+", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.serve_baseline:
        return serve_baseline(a.serve_baseline[0], a.serve_baseline[1:])
    os.environ["ROS_DOMAIN_ID"] = str(a.domain_id if a.domain_id is not None
                                      else bench_domain_id())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    data = payloads()
    from tripod_msgs_py import qos
    depths = a.writer_depth or [qos.WRITER_DEPTH]
    print(f"recorder CPU per message: {a.periods} periods at {a.rtf:g}x, SCHED_FIFO "
          f"{a.priority or 'off'}{f', CPUs {a.taskset}' if a.taskset else ''}"
          f"{f', the recorder stopped {a.stall_ms:g} ms mid-run' if a.stall_ms else ''}")
    for depth in depths:
        a.depth = depth
        for kind in [a.only] if a.only else ("baseline", "sink"):
            r = measure(kind, out / f"{kind}.mcap", a, data)
            threads = ", ".join(f"{k} {v:.1f}" for k, v in sorted(r["threads"].items(),
                                                                   key=lambda kv: -kv[1]))
            print(f"  {kind:<8} writers' history {depth}: {r['us_per_msg']:6.1f} us/msg of "
                  f"{r['sent']} (all threads; {threads}); lost {sum(r['lost'].values())} "
                  f"{r['lost'] or ''}; publisher RSS {r['rss_mb']:.0f} MB", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
