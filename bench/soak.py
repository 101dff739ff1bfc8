"""A long recorded run of the multi-process stack loses nothing (issue 11).

Usage: .venv/bin/python bench/soak.py [--minutes 10] [--real-time-factor F | auto]
                                     [--domain-id N]

1. The factor: ``--real-time-factor F`` soaks at F as given (issue 25: the factor the machine
   holds now, measured beforehand); ``auto`` (the default) finds the rate this machine
   sustains: short recorded free runs of ``tripod-launch --free-run --record`` from 1x,
   halved until one holds it (the simulator's own /diagnostics: no overrun, under 2 % of
   the periods late, measured factor within 5 %).
2. The soak: ``tripod-launch --free-run --record`` at that factor, for ``--minutes`` of wall
   time (the simulator stops at the sim time that makes; the launcher is stopped with
   SIGINT once every node has reported its final counters). Meanwhile this process follows
   /diagnostics and reads the resident memory of every process of the run (the launcher,
   the three nodes, the recorder) from /proc: once the run has settled (``--settle-s``
   after the first /clock, default the first minute), every ``--sample-s`` after it and
   at the end.
3. It prints, per topic, the messages the nodes say they published (``published <topic>``
   of each node's last /diagnostics in the recording; a node's own /diagnostics count one
   more, the message that carries them) against the messages in the recording (target: none
   missing), the recorder's own account (``tripod_recorder`` record: received, and gaps in
   the publishers' sequence numbers), each node's resident memory at start and end (target:
   growth under 2 % after the first minute, at the end and at its highest), the rejected, late
   and drive-hold counters, and whether every node stayed alive.

Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/harness.py
from domains import bench_domain_id  # noqa: E402

from tests.harness import stop_processes  # noqa: E402

# each run in a namespace of its own (tripod-launch --namespace), where its follower looks
_run_namespaces = (f"/soak_{os.getpid()}_{k}" for k in range(1_000_000))

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
NODE_STATUS = {"sim_node": "tripod_sim", "estimator_node": "tripod_estimator",
               "controller_node": "tripod_controller"}
RSS_GROWTH_LIMIT = 0.02  # issue 25: memory flat after the first minute, every process
RSS_SAMPLE_S = 30.0
CALIBRATE_S = 25.0        # wall seconds per calibration run
STARTUP_DEADLINE_S = 120.0
FINAL_DIAGNOSTICS_S = 3.0  # after the sim's end: every node publishes its final counters


def rss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def node_pids(launcher_pid: int) -> dict[str, int]:
    """The launcher's node processes by node name (their command lines name the module)."""
    out = {}
    try:
        kids = Path(f"/proc/{launcher_pid}/task/{launcher_pid}/children").read_text().split()
    except OSError:
        return out
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        for arg in cmd:
            name = arg.decode().rsplit(".", 1)[-1]
            if name in (*NODE_STATUS, "recorder_node"):
                out[name] = int(k)
    return out


class Follower:
    """The latest /diagnostics of every status, and the newest /clock."""

    def __init__(self, domain_id: int, namespace: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock

        from tripod_msgs_py import conversions as conv
        from tripod_msgs_py import qos, topics
        from tripod_runtime.spinning import make_executor
        self._conv = conv
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("soak_follower", context=self.ctx)
        self.diag: dict[str, dict] = {}
        self.t_s = 0.0
        self.first_clock_wall = None
        self.node.create_subscription(DiagnosticArray,
                                      topics.in_namespace(namespace, topics.DIAGNOSTICS),
                                      self._on_diag,
                                      qos.DIAGNOSTICS_QOS)
        self.node.create_subscription(Clock, topics.in_namespace(namespace, topics.CLOCK),
                                      self._on_clock, qos.CLOCK_QOS)
        self.ex = make_executor(self.ctx)
        self.ex.add_node(self.node)

    def _on_diag(self, msg) -> None:
        self.diag.update(self._conv.counters_from_msg(msg))

    def _on_clock(self, msg) -> None:
        self.t_s = self._conv.clock_from_msg(msg)
        if self.first_clock_wall is None and self.t_s > 0:
            self.first_clock_wall = time.monotonic()

    def spin(self, seconds: float, until=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until():
                return True
            self.ex.spin_once(timeout_sec=0.1)
        return until()

    def close(self) -> None:
        import rclpy
        self.ex.remove_node(self.node)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def launch(rtf: float, end_s: float, record: Path | None, log: Path,
           namespace: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "tripod_bringup.launch.main", "--free-run", "--real-time-factor",
           f"{rtf:g}", "--duration", "1000000", "--quiet", "--config-dir", str(CONFIG),
           "--namespace", namespace,
           "--set", "sim_node", f"end_time_s:={end_s:.3f}"]
    if record is not None:
        cmd += ["--record", str(record)]
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen) -> int:
    """SIGINT, then kill after 60 s (tests/harness.py); the exit code."""
    return stop_processes({"": proc}, timeout_s=60)[""]


CALIBRATE_LATE_SHARE = 0.02  # a rate with more late periods degrades over a long run (measured:
#                              4 % late at 1x without the recorder, then 92 % in the soak)


def holds(rtf: float, domain_id: int, log_dir: Path, seconds: float) -> tuple[bool, dict]:
    """A short free run at ``rtf``, recorded as the soak is (the recorder is a fourth
    process on the same cores): whether the simulator kept it (its own verdict: no overrun)
    with under CALIBRATE_LATE_SHARE of its periods late."""
    ns = next(_run_namespaces)
    f = Follower(domain_id, ns)
    proc = launch(rtf, 1e6, log_dir / f"calibrate_{rtf:g}.mcap",
                  log_dir / f"calibrate_{rtf:g}.log", ns)
    try:
        if not f.spin(STARTUP_DEADLINE_S, lambda: f.first_clock_wall is not None):
            raise SystemExit(f"the stack did not start; see {log_dir}")
        f.spin(seconds)
        d = dict(f.diag.get("tripod_sim", {}))
    finally:
        stop(proc)
        f.close()
    measured = float(d.get("real_time_factor", -1.0))
    late = float(d.get("late_share", math.nan))
    ok = d.get("overrun") == "false" and measured >= 0.95 * rtf and late < CALIBRATE_LATE_SHARE
    return ok, {"rtf": rtf, "measured": measured, "late_share": d.get("late_share", math.nan)}


def recording_counts(path: Path):
    """(messages per topic, first and last /diagnostics values per status, their count per
    status, the recorder's own record) of the recording."""
    from diagnostic_msgs.msg import DiagnosticArray
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from tripod_msgs_py import conversions as conv
    from tripod_msgs_py import topics
    counts: dict[str, int] = {}
    first: dict[str, dict] = {}
    last: dict[str, dict] = {}
    diag_n: dict[str, int] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for cid, n in summary.statistics.channel_message_counts.items():
            counts[summary.channels[cid].topic] = n
        for _, channel, message in reader.iter_messages(topics=[topics.DIAGNOSTICS]):
            for status, values in conv.counters_from_msg(
                    deserialize_message(message.data, DiagnosticArray)).items():
                first.setdefault(status, values)
                last[status] = values
                diag_n[status] = diag_n.get(status, 0) + 1
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return counts, (first, last), diag_n, meta.get("tripod_recorder", {})


def _factor(text: str) -> float | None:
    """``--real-time-factor``: the launcher's (`launch.real_time_factor_argument`), but > 0
    (a soak is paced), or "auto" (None: found by short runs)."""
    from tripod_bringup.launch.arguments import real_time_factor_argument
    rtf = real_time_factor_argument(text)
    if rtf == "auto":
        return None
    if not rtf > 0:
        raise argparse.ArgumentTypeError(f"expected a factor > 0 or auto, got {text!r}")
    return rtf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="wall minutes of the soak")
    ap.add_argument("--real-time-factor", default="auto", type=_factor, metavar="F|auto",
                    help="the soak's factor; auto (default): the highest of 1, 1/2, 1/4, ... "
                    "that short recorded runs hold")
    ap.add_argument("--settle-s", type=float, default=60.0,
                    help="wall seconds after the first /clock before the start's memory")
    ap.add_argument("--sample-s", type=float, default=RSS_SAMPLE_S,
                    help="wall seconds between memory samples")
    ap.add_argument("--calibrate-s", type=float, default=CALIBRATE_S,
                    help="wall seconds of each short free run that finds the factor")
    ap.add_argument("--domain-id", type=int, default=bench_domain_id())
    ap.add_argument("--out", default=None, help="recording (default: a temporary directory)")
    opts = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(opts.domain_id)
    log_dir = Path(tempfile.mkdtemp(prefix="tripod_soak_"))
    out = Path(opts.out) if opts.out else log_dir / "soak.mcap"
    print(f"tripod soak: {opts.minutes:g} min, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}, ROS_DOMAIN_ID={opts.domain_id}, logs in {log_dir}",
          flush=True)

    # 1. the real-time factor this machine holds (or the one given)
    rtf, tried = opts.real_time_factor or 1.0, []
    while opts.real_time_factor is None:
        ok, info = holds(rtf, opts.domain_id, log_dir, opts.calibrate_s)
        tried.append(info)
        print(f"  free run at {rtf:g}x for {opts.calibrate_s:g} s: measured "
              f"{info['measured']:.3f}x, "
              f"late share {info['late_share']} -> {'holds' if ok else 'does not hold'}",
              flush=True)
        if ok or rtf < 0.05:
            break
        rtf /= 2
    end_s = opts.minutes * 60.0 * rtf

    # 2. the soak
    ns = next(_run_namespaces)
    f = Follower(opts.domain_id, ns)
    proc = launch(rtf, end_s, out, log_dir / "soak.log", ns)
    alive_at_end, codes_ok = {}, False
    try:
        if not f.spin(STARTUP_DEADLINE_S, lambda: f.first_clock_wall is not None):
            raise SystemExit(f"the stack did not start; see {log_dir / 'soak.log'}")
        f.spin(opts.settle_s)
        pids = {"tripod-launch": proc.pid, **node_pids(proc.pid)}
        rss0 = {n: rss_kb(p) for n, p in pids.items()}
        peak = dict(rss0)
        t0 = (time.monotonic(), f.t_s)
        deadline = time.monotonic() + opts.minutes * 60.0 * 1.5 + 120.0

        def ended() -> bool:
            return f.diag.get("tripod_sim", {}).get("sim_time_s", 0.0) >= end_s - 1e-6 or \
                proc.poll() is not None
        while not ended() and time.monotonic() < deadline:
            f.spin(opts.sample_s, ended)
            for n, p in pids.items():
                peak[n] = max(peak[n], rss_kb(p))
        wall = (time.monotonic() - t0[0], f.t_s - t0[1])
        f.spin(FINAL_DIAGNOSTICS_S)
        rss1 = {n: rss_kb(p) for n, p in pids.items()}
        for n in pids:
            peak[n] = max(peak[n], rss1[n])
        alive_at_end = {n: Path(f"/proc/{p}").exists() and proc.poll() is None
                        for n, p in pids.items()}
        diag = {k: dict(v) for k, v in f.diag.items()}
    finally:
        code = stop(proc)
        f.close()
    codes_ok = code == 130  # stopped by SIGINT, every node exited cleanly (launch.report)

    # 3. the figures
    counts, (first, last), diag_n, recorder = recording_counts(out)
    published: dict[str, int] = {}
    for node, status in NODE_STATUS.items():
        for key, n in last.get(status, {}).items():
            if key.startswith("published /"):
                topic = key.split(" ", 1)[1]
                published[topic] = published.get(topic, 0) + int(n)
    # a node's /diagnostics: its last one counts the ones before it. Those it sent before the
    # recorder's subscription had matched it (a node's first, on a wall-clock timer from its
    # start, while the simulator holds t = 0 for the recorder) are before the recording: its
    # first recorded one counts them, and they are said apart, not as missing
    def _sent_before(values: dict) -> int:  # (a count of 0 is not in the message)
        return int(values.get("published /diagnostics", 0))

    before = {n: _sent_before(first[s]) for n, s in NODE_STATUS.items() if s in first}
    published["/diagnostics"] = sum(_sent_before(last[s]) + 1 for s in NODE_STATUS.values()
                                    if s in last) - sum(before.values())
    recorded_diag = sum(diag_n.get(s, 0) for s in NODE_STATUS.values())
    factors = ", ".join(f"{t['rtf']:g}" for t in tried)
    tried_text = f"tried {factors}" if tried else "as given"
    print(f"\nsoak: free run at {rtf:g}x real time ({tried_text}), "
          f"{wall[0] / 60:.1f} min of wall time, {wall[1]:.1f} s of sim time measured "
          f"after the first {opts.settle_s:g} s ({wall[1] / wall[0]:.3f}x), recording "
          f"{out.stat().st_size / 1e6:.1f} MB")
    print(f"\n  {'topic':<30} {'published':>10} {'recorded':>10} {'missing':>8}")
    missing_total = 0
    for topic in sorted(set(published) | set(counts)):
        if topic in ("/parameter_events", "/rosout"):
            continue
        pub = published.get(topic)
        rec = recorded_diag if topic == "/diagnostics" else counts.get(topic, 0)
        miss = (pub - rec) if pub is not None else 0
        missing_total += max(0, miss)
        print(f"  {topic:<30} {pub if pub is not None else '-':>10} {rec:>10} {miss:>8}")
    lost = {k.split(" ", 1)[1]: int(v) for k, v in recorder.items() if k.startswith("dropped ")}
    received = sum(int(v) for k, v in recorder.items() if k.startswith("received "))
    gaps = {t: n for t, n in lost.items() if n}
    print(f"  recorder's own account: {received} received, sequence gaps "
          f"{sum(gaps.values())}" + (f" {gaps}" if gaps else ""))
    print("  /diagnostics sent before the recorder had matched their node (not in the run): "
          + ", ".join(f"{n} {k}" for n, k in before.items()))
    print(f"  target none missing: {'PASS' if missing_total == 0 else 'FAIL'} "
          f"({missing_total} missing)")

    print(f"\n  {'process':<16} {'RSS start MB':>12} {'RSS end MB':>11} {'growth':>8} "
          f"{'peak MB':>8} {'peak growth':>11}  alive")
    growth_ok = True
    for n in sorted(pids):
        g = (rss1[n] - rss0[n]) / rss0[n] if rss0[n] else math.nan
        gp = (peak[n] - rss0[n]) / rss0[n] if rss0[n] else math.nan
        growth_ok &= g < RSS_GROWTH_LIMIT
        print(f"  {n:<16} {rss0[n] / 1024:12.1f} {rss1[n] / 1024:11.1f} {100 * g:7.2f} % "
              f"{peak[n] / 1024:8.1f} {100 * gp:9.2f} %  {'yes' if alive_at_end.get(n) else 'NO'}")
    print(f"  target growth after the first {opts.settle_s:g} s under "
          f"{100 * RSS_GROWTH_LIMIT:.0f} %: {'PASS' if growth_ok else 'FAIL'}")
    all_alive = bool(alive_at_end) and all(alive_at_end.values()) and len(pids) == 5
    print(f"  every node alive to the end and stopped cleanly: "
          f"{'yes' if all_alive and codes_ok else 'NO'} (launcher exit {code})")

    sim, est, ctrl = (diag.get(s, {}) for s in NODE_STATUS.values())
    print("\n  counters (last /diagnostics):")
    print(f"  sim_node: periods {sim.get('periods')}, late_commands {sim.get('late_commands')}, "
          f"late share (last 0.5 s) {sim.get('late_share')}, real_time_factor "
          f"{sim.get('real_time_factor')}, rejected {sim.get('rejected_messages')}, "
          f"overrun {sim.get('overrun')}, mujoco_warnings {sim.get('mujoco_warnings')}, "
          f"command_timeouts {sim.get('command_timeouts')} (drives held "
          f"{sim.get('drive_hold_s')} s)")
    print(f"  estimator_node: rejected {est.get('rejected_messages')}, duplicate_samples "
          f"{est.get('duplicate_samples')}, gap_restarts {est.get('gap_restarts')}, "
          f"filter recoveries {est.get('covariance_resets')} covariance resets / "
          f"{est.get('gate_recoveries')} gate recoveries, mujoco_warnings "
          f"{est.get('mujoco_warnings')}")
    print(f"  controller_node: rejected {ctrl.get('rejected_messages')}, stale_periods "
          f"{ctrl.get('stale_periods')}, stale_estimates_ignored "
          f"{ctrl.get('stale_estimates_ignored')}, mujoco_warnings {ctrl.get('mujoco_warnings')}")
    rejected = {s: {k: v for k, v in d.items() if k.startswith("rejected /")}
                for s, d in diag.items() if s in NODE_STATUS.values()}
    if any(rejected.values()):
        print(f"  rejections by topic and reason: {rejected}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
