"""The loop's rate under a flood of malformed messages (issue 11), in-process and multi-process.

Usage: .venv/bin/python bench/faults.py [--window-s 8] [--rate-hz 600] [--domain-id N]

For each stack, one run: the lock-step pipeline (sim, estimator, controller with the UKF,
config/ as ``tripod-launch`` gives it) started as ``tripod-launch --in-process`` (all nodes
in one process and one executor) or as ``tripod-launch`` (a process per node). In the run, five
windows of ``--window-s`` wall seconds each: quiet, flood with every bad message stamped 0,
quiet, flood stamped with the newest sim time the flooder has seen (plausible stamps: the
nodes have to decode each one to reject it), quiet. The flood comes from a separate process
(``--flooder``): ``--rate-hz`` messages per second on each of /joint_states, /imu,
/estimator/state and /controller/effort_commands, cycling through NaN, Inf, too short,
unknown names, ragged arrays, absurd values (1e300; an IMU with a non-unit quaternion for
the /imu equivalent of a ragged array).

The loop rate is control periods per wall second: distinct /clock stamps seen by a probe in
this process over the window, times the sim's period. The baseline of a flood window is the
mean of the quiet windows on either side of it. The probe also reads every message the
nodes publish on the loop (/joint_states, /estimator/state, /controller/effort_commands; the
flood's own are recognised by their frame_id and skipped) and counts non-finite values.
Target: every flood window keeps >= 50 % of its baseline (moonshot 90 %) with zero
non-finite outputs. The simulator's /diagnostics give the re-sends, timeouts and late
commands of each window, and /proc the CPU of the stack, the flooder and this probe (where
the time went: a stack short of CPU on a shared machine, or one waiting).

Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own. About
2 x (15 + 5 x window) s.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


# each stack runs in a namespace of its own (tripod-launch --namespace): the flood goes there
def run_namespace(mode: str) -> str:
    return f"/bench_faults_{os.getpid()}_{mode.replace('-', '_')}"


sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/harness.py
from domains import bench_domain_id  # noqa: E402

from tests.harness import stop_processes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
FLOOD_FRAME = b"flood"  # frame_id of every flood message (the probe skips them)
TARGET, MOONSHOT = 0.5, 0.9
ABSURD = 1e300
OUTPUTS = ("/joint_states", "/estimator/state", "/controller/effort_commands")  # the loop's
STARTUP_DEADLINE_S = 90.0
WARMUP_S = 3.0  # wall seconds of stepping before the first window (JIT, caches, discovery)


# --- the flooder (a separate process: this file run with --flooder) --------------------------
def flood_messages() -> dict:
    """{topic: [message]}: the malformed cases of every flooded topic (stamped when sent)."""
    from sensor_msgs.msg import Imu, JointState

    from tripod_msgs_py import topics
    from tripod_msgs_py.names import ACTUATED_JOINTS, COORDINATES

    def joint_cases(names, fields):
        n = len(names)

        def msg(names_=names, **over):
            m = JointState()
            m.header.frame_id = FLOOD_FRAME.decode()
            m.name = list(names_)
            for f in ("position", "velocity", "effort"):
                setattr(m, f, over.get(f, [0.01] * n if f in fields else []))
            return m
        nan = [0.01] * n
        nan[1] = math.nan
        inf = [0.01] * n
        inf[-1] = math.inf
        return [msg(**{fields[0]: nan}), msg(**{fields[-1]: inf}),
                msg(**{fields[0]: [0.01] * (n - 1)}),
                msg(names_=[*names[:-1], "bogus_joint"]),
                msg(position=[0.01] * n, velocity=[0.01] * (n - 3), effort=[0.01] * 2),
                msg(**{f: [ABSURD] * n for f in fields})]

    def imu(**over):
        m = Imu()
        m.header.frame_id = FLOOD_FRAME.decode()
        m.orientation.w = 1.0
        for path, v in over.items():
            obj, (*head, last) = m, path.split(".")
            for h in head:
                obj = getattr(obj, h)
            setattr(obj, last, v)
        return m
    return {
        topics.JOINT_STATES: joint_cases(ACTUATED_JOINTS, ("position", "velocity", "effort")),
        topics.ESTIMATOR_STATE: joint_cases(COORDINATES, ("position", "velocity")),
        topics.CONTROLLER_EFFORT_COMMANDS: joint_cases(ACTUATED_JOINTS, ("effort",)),
        topics.IMU: [imu(**{"orientation.w": math.nan}), imu(**{"angular_velocity.y": math.inf}),
                     imu(**{"orientation_covariance": [math.nan] * 9}),
                     imu(**{"orientation.w": 0.3}), imu(**{"orientation.x": 0.9}),
                     imu(**{"linear_acceleration.z": ABSURD})],
    }


def run_flooder(stamps: str, rate_hz: float, namespace: str, only=None) -> int:
    """Publish the cases at ``rate_hz`` per topic until SIGINT/SIGTERM; print what was sent."""
    import threading

    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from tripod_msgs_py import qos, topics
    from tripod_runtime.spinning import make_executor, spin_while
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("flooder")
    clock, stop = [Time()], []
    if stamps == "current":  # the newest /clock, followed by a thread of its own
        clock_node = rclpy.create_node("flooder_clock")
        clock_node.create_subscription(Clock, topics.in_namespace(namespace, topics.CLOCK),
                                       lambda m: clock.__setitem__(0, m.clock), qos.CLOCK_QOS)
        ex = make_executor()
        ex.add_node(clock_node)
        follower = threading.Thread(target=spin_while, args=(ex, lambda: not stop))
    cases = {t: m for t, m in flood_messages().items() if not only or t in only}
    pubs = {t: node.create_publisher(topics.TOPIC_TYPES[t], topics.in_namespace(namespace, t),
                                     qos.TOPIC_QOS[t]) for t in cases}
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    if stamps == "current":
        follower.start()
    deadline = time.monotonic() + 30.0
    while not stop and time.monotonic() < deadline and \
            not all(p.get_subscription_count() for p in pubs.values()):
        rclpy.spin_once(node, timeout_sec=0.01)
    print("ready", flush=True)
    sent, t0, k = 0, time.monotonic(), 0
    while not stop:
        due = t0 + k / rate_hz
        now = time.monotonic()
        if now < due:
            time.sleep(due - now)
            continue
        for topic, msgs in cases.items():
            m = msgs[k % len(msgs)]
            m.header.stamp = clock[0]
            pubs[topic].publish(m)
            sent += 1
        k += 1
    wall = time.monotonic() - t0
    print(f"sent {sent} {wall:.3f} {k / wall:.1f}", flush=True)
    if stamps == "current":
        follower.join()
        ex.remove_node(clock_node)
        clock_node.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --- the probe (this process) ------------------------------------------------------------------
class Probe:
    """Distinct /clock stamps (wall, sim); non-finite values in the nodes' outputs; the
    simulator's latest /diagnostics."""

    def __init__(self, node, namespace: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        from tripod_msgs_py import conversions as conv
        from tripod_msgs_py import qos, topics
        self._conv = conv
        self.clock: list[tuple[float, float]] = []
        self.outputs = 0
        self.non_finite: list[str] = []
        self.diag: dict = {}
        ns = lambda t: topics.in_namespace(namespace, t)  # noqa: E731 (the run's names)
        node.create_subscription(Clock, ns(topics.CLOCK), self._on_clock, qos.CLOCK_QOS)
        node.create_subscription(DiagnosticArray, ns(topics.DIAGNOSTICS), self._on_diag,
                                 qos.DIAGNOSTICS_QOS)
        for topic in OUTPUTS:
            node.create_subscription(JointState, ns(topic), self._checker(topic),
                                     qos.TOPIC_QOS[topic], raw=True)

    def _on_clock(self, msg) -> None:
        t = self._conv.clock_from_msg(msg)
        if not self.clock or t != self.clock[-1][1]:
            self.clock.append((time.monotonic(), t))

    def _on_diag(self, msg) -> None:
        sim = self._conv.counters_from_msg(msg).get("tripod_sim")
        if sim is not None:
            self.diag = sim

    def _checker(self, topic: str):
        from tripod_msgs_py.cdr import read_joint_state
        n = len(FLOOD_FRAME) + 1
        flood_len = n.to_bytes(4, "little")

        def check(data: bytes) -> None:
            if data[12:16] == flood_len and data[16:16 + n - 1] == FLOOD_FRAME:
                return  # the flood's own message, not a node's output
            self.outputs += 1
            v = read_joint_state(data)
            if not all(map(math.isfinite, v.position + v.velocity + v.effort)):
                self.non_finite.append(topic)
        return check

    def rate(self, w0: float, w1: float, period_s: float) -> float:
        """Control periods per wall second in the wall window [w0, w1]."""
        c = [(w, s) for w, s in self.clock if w0 <= w <= w1]
        if len(c) < 2 or c[-1][0] <= c[0][0]:
            return 0.0
        return (c[-1][1] - c[0][1]) / period_s / (w1 - w0)


# --- one run ---------------------------------------------------------------------------------
def _spin(ex, seconds: float) -> None:
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ex.spin_once(timeout_sec=min(0.05, left))


def _stop(proc: subprocess.Popen, timeout_s: float = 15.0) -> int:
    """SIGINT, then kill after ``timeout_s`` (tests/harness.py); the exit code."""
    return stop_processes({"": proc}, timeout_s=timeout_s)[""]


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads) from /proc; 0 once gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def process_tree(pid: int) -> list[int]:
    """pid and its descendants (the launcher's node processes)."""
    out = [pid]
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return out
    for k in kids:
        out += process_tree(int(k))
    return out


def run_stack(mode: str, opts, log_dir: Path) -> list[dict]:
    """Windows quiet, flood (stamps 0), quiet, flood (current stamps), quiet of one run."""
    import rclpy

    from tripod_runtime.spinning import make_executor
    from tripod_scenario.scenario import load_scenario
    period_s = load_scenario(CONFIG / "scenario.yaml").control_period_s
    env = dict(os.environ)
    cmd = [sys.executable, "-m", "tripod_bringup.launch.main", "--duration", "100000", "--quiet",
           "--config-dir", str(CONFIG), "--namespace", run_namespace(mode),
           "--second-source", "report"] + \
        (["--in-process"] if mode == "in-process" else [])
    log = open(log_dir / f"{mode}.log", "w")
    stack = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=opts.domain_id)
    node = rclpy.create_node("faults_probe", context=ctx)
    probe = Probe(node, run_namespace(mode))
    ex = make_executor(ctx)
    ex.add_node(node)
    windows = []
    try:
        t0 = time.monotonic()
        while not probe.clock or probe.clock[-1][1] < 0.1:
            if time.monotonic() - t0 > STARTUP_DEADLINE_S or stack.poll() is not None:
                raise SystemExit(f"{mode}: the stack did not start; see {log.name}")
            ex.spin_once(timeout_sec=0.1)
        _spin(ex, WARMUP_S)
        for kind in ("quiet", "zero", "quiet", "current", "quiet"):
            flooder = None
            if kind != "quiet":
                flooder = subprocess.Popen(
                    [sys.executable, __file__, "--flooder", kind, "--rate-hz", str(opts.rate_hz),
                     "--namespace", run_namespace(mode)],
                    env=env, stdout=subprocess.PIPE, text=True)
                assert flooder.stdout.readline().strip() == "ready", "flooder did not start"
            d0, n0 = dict(probe.diag), len(probe.non_finite)
            pids = process_tree(stack.pid)
            cpu0 = (sum(cpu_s(p) for p in pids), cpu_s(flooder.pid) if flooder else 0.0,
                    time.process_time())
            w0 = time.monotonic()
            _spin(ex, opts.window_s)
            w1 = time.monotonic()
            cpu1 = (sum(cpu_s(p) for p in pids), cpu_s(flooder.pid) if flooder else 0.0,
                    time.process_time())
            cpu = [100.0 * (b - a) / (w1 - w0) for a, b in zip(cpu0, cpu1)]
            sent = ""
            if flooder is not None:
                _stop(flooder)
                sent = flooder.stdout.read().split()
                _spin(ex, 1.0)  # the flood's backlog drains before the next window
            _spin(ex, 1.2)  # a /diagnostics from after the window (1 s wall period)
            d1 = probe.diag
            windows.append({
                "kind": kind, "rate": probe.rate(w0, w1, period_s), "cpu": cpu,
                "flood_hz": float(sent[3]) if len(sent) >= 4 else 0.0,
                "non_finite": len(probe.non_finite) - n0,
                **{k: d1.get(k, 0) - d0.get(k, 0) for k in
                   ("lock_step_resends", "lock_step_timeouts", "late_commands",
                    "rejected_messages")}})
            if stack.poll() is not None:
                raise SystemExit(f"{mode}: the stack stopped; see {log.name}")
        windows[0]["outputs"] = probe.outputs
    finally:
        code = _stop(stack)
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        log.close()
    if code not in (0, 130):
        raise SystemExit(f"{mode}: the stack exited {code}; see {log_dir / (mode + '.log')}")
    return windows


def report(mode: str, windows: list[dict]) -> bool:
    quiet = [w["rate"] for w in windows if w["kind"] == "quiet"]
    print(f"\n{mode} lock-step (UKF), {windows[0].get('outputs', 0)} node outputs decoded")
    print(f"  {'window':<26} {'periods/s':>9} {'of base':>8} {'flood/topic':>11} "
          f"{'re-sends':>8} {'timeouts':>8} {'late':>6} {'non-finite':>10}   CPU % of a core: "
          "stack / flooder / probe")
    ok = True
    q = 0
    for w in windows:
        if w["kind"] == "quiet":
            base, q = None, q + 1
            label = f"quiet {q}"
        else:
            base = 0.5 * (quiet[q - 1] + quiet[q])
            label = f"flood, stamps {'0' if w['kind'] == 'zero' else 'current'}"
        share = w["rate"] / base if base else math.nan
        if base is not None:
            ok &= share >= TARGET and w["non_finite"] == 0
        of_base = "" if base is None else f"{100 * share:.0f} %"
        flood = "" if base is None else f"{w['flood_hz']:.0f} Hz"
        print(f"  {label:<26} {w['rate']:9.1f} {of_base:>8} {flood:>11} "
              f"{w['lock_step_resends']:>8} {w['lock_step_timeouts']:>8} "
              f"{w['late_commands']:>6} {w['non_finite']:>10}   "
              + " / ".join(f"{c:.0f}" for c in w["cpu"]))
        if base is not None:
            w["share"] = share
    shares = [w["share"] for w in windows if "share" in w]
    print(f"  target >= {100 * TARGET:.0f} % of the quiet rate with zero non-finite outputs: "
          f"{'PASS' if ok else 'FAIL'} (worst {100 * min(shares):.0f} %; moonshot "
          f"{100 * MOONSHOT:.0f} %: {'met' if min(shares) >= MOONSHOT else 'not met'})")
    return ok


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window-s", type=float, default=8.0, help="wall seconds per window")
    ap.add_argument("--rate-hz", type=float, default=600.0, help="flood messages/s per topic")
    ap.add_argument("--domain-id", type=int, default=bench_domain_id())
    ap.add_argument("--stacks", nargs="+", default=["in-process", "multi-process"],
                    choices=["in-process", "multi-process"])
    ap.add_argument("--flooder", choices=["zero", "current"], help=argparse.SUPPRESS)
    ap.add_argument("--flood-topics", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--namespace", default="/", help=argparse.SUPPRESS)  # the flooder's run
    opts = ap.parse_args(argv)
    if not 0 <= opts.domain_id <= 101:
        ap.error(f"--domain-id must be in 0..101, got {opts.domain_id}")
    return opts


def main(argv=None) -> int:
    opts = parse_args(argv)
    if opts.flooder:
        return run_flooder(opts.flooder, opts.rate_hz, opts.namespace, opts.flood_topics)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(opts.domain_id)
    print(f"tripod flood bench: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, "
          f"ROS_DOMAIN_ID={opts.domain_id}, {opts.rate_hz:g} Hz of malformed messages on each "
          f"of 4 topics, {opts.window_s:g} s windows", flush=True)
    log_dir = Path(tempfile.mkdtemp(prefix="tripod_bench_faults_"))
    ok = True
    for mode in opts.stacks:
        ok &= report(mode, run_stack(mode, opts, log_dir))
    print(f"\noverall: {'PASS' if ok else 'FAIL'} (node logs in {log_dir})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
