"""Speed of the stack: every row of issue 24's table, in one run of about two minutes.

Usage: .venv/bin/python bench/pipeline.py [--slowdown 1.5] [--lock-step-s 1.5]
       [--free-run-s 3] [--recorded-free-run-s 10] [--multi-lock-step-s 2] [--estimator-s 1]
       [--no-baselines] [--domain-id N] [--write-results]

``--write-results`` writes the figures docs/performance.md's table quotes to
docs/results/bench/pipeline.json (``pipeline_slowdown_1_5.json`` with ``--slowdown 1.5``) and
refills the pages (bench/bench_results.py).

``--slowdown F`` runs every measurement on a machine F times slower (bench/slowdown.py: one
busy process per CPU takes 1 - 1/F of it, at the loop's SCHED_FIFO priority); the targets
are meant to hold at 1.5. There the chain's figures are the callbacks' wall times (what they
would cost on the slower machine), beside their CPU time on this one.

Everything is measured in this one run, on this machine, with real rclpy over Fast DDS, each
figure beside a baseline of the same run:

- chain CPU per 2 ms period: the three nodes in one process and one EventsExecutor, lock-step
  with the UKF (as ``tripod-launch --in-process``); time.thread_time (CPU of the executor's
  thread) around every subscription and timer callback of each node, and around the core
  calls inside them (Simulation.step / sample, SensorStream.joints, Estimator.predict_ahead
  / predict / update_*, Controller.compute), summed per node over the run and divided by the
  periods. The critical path is the command -> /joint_states -> estimate chain; the
  estimator's prediction, made ahead on the command (``predict_ahead``), is off it (in
  separate processes it runs while the simulator steps).
  Baseline: the same with the UKF off (``--no-ukf``, the raw pass-through).
- in-process lock-step RTF, UKF and raw: sim time stepped / wall time from the first to the
  last Simulation.step of those runs. Baseline: the bare plant (Simulation.step + sample, no
  ROS).
- multi-process free run at 500 Hz, real_time_factor 1.0, UKF: the three node processes
  started as ``tripod-launch --free-run`` starts them (their threads under SCHED_FIFO 10
  where permitted, `--rt-priority`); RTF from /clock received by a probe in this process
  (from the first period after the first command), late share from the simulator's
  /diagnostics (periods stepped before the command answering the last measurement
  arrived). Baselines: the same at normal priority (``--rt-priority 0``), and with the UKF
  off.
- the recorded free run at 1x with the UKF (issue 24's judged run): ``tripod-launch
  --free-run --real-time-factor 1.0 --record`` as a subprocess, judged from the recording as
  the reviewer's own measure does (`recording_timing`: RTF of /clock, measurements without a
  command within one period, periods missing per loop topic) and by the recorder's loss
  record. Baselines: the unrecorded free run, at SCHED_FIFO and at normal priority.
- multi-process lock-step: what `make demo` runs, ``tripod-launch --record`` (recorder
  included) at the demo's ``--rt-priority`` (`planning.unattended_priority`) as a
  subprocess; RTF from the recording's /clock (a real-time run outruns a probe here).
  Baselines: the in-process lock-step RTF with the
  UKF (the same work without the process hops), and the same run at normal priority
  (``--rt-priority 0``).
- a paper-scenario cell of the sweep (`run_cell`, DHSMC + UKF, 7.3 s): its process CPU, as
  the sweep and the tuning pay it per run. Baseline: the worker's first cell.
- UKF predict + encoder update: bench/estimator.py's `measure_estimator` (plain filterpy UKF
  as the baseline), on a recorded DHSMC run on the true state.
- /robot/markers (issue 13): bench/markers.py's `marker_cost`, the sim_node period with the
  markers off and at 30 Hz, and what one MarkerArray costs to build and publish.
- Controller.compute: on the recorded true states of that run, with its split (reference
  lookup, law, robot terms, inverse dynamics), timed by calling the same pieces in the same
  order on a second controller (checked to give the same torques). Baseline: one MuJoCo
  ``mj_step`` of the nominal model (1 ms physics step), same run.
- `make demo` wall time: what `make demo` printed and wrote to results/demo_timing.json
  (if it ran from this directory); measured by `make demo` itself.

CPU figures are the verdicts' basis where the machine is shared: wall figures beside them.
Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own ($ROS_DOMAIN_ID
if set, else one from the pid): benchmarks never join another run's graph.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/domains.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/harness.py
from domains import bench_domain_id  # noqa: E402

from tests.harness import stop_processes  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/estimator.py
import bench_results  # noqa: E402
from estimator import estimator_row, measure_estimator, record  # noqa: E402
from markers import marker_cost, print_marker_cost  # noqa: E402
from slowdown import Slowdown  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
RATE_HZ = 500.0
STARTUP_DEADLINE_S = 90.0   # wall time for imports, UKF set-up and discovery (a loaded machine)
STOP_TIMEOUT_S = 15.0
# issue 24 section 1, to hold on a machine 1.5x slower (run with --slowdown 1.5 to see it)
TARGETS = {"chain_ms": 1.0, "critical_ms": 0.6, "free_rtf": 0.99, "free_late_pct": 0.5,
           "in_rtf": 2.0, "multi_rtf": 1.0, "controller_ms": 0.3, "demo_s": 60.0,
           "cell_cpu_s": 2.5}
DEMO_TIMING = ROOT / "results" / "demo_timing.json"


# --- measuring helpers --------------------------------------------------------------------
class Timings:
    """Per label: CPU (thread_time) and wall (perf_counter) seconds of each call, and the wall
    times of the first call's start and the last call's end."""

    def __init__(self):
        self.cpu: dict[str, list[float]] = defaultdict(list)
        self.wall: dict[str, list[float]] = defaultdict(list)
        self.span: dict[str, list[float]] = {}

    def wrap(self, label: str, fn):
        cpu, wall, span = self.cpu[label], self.wall[label], self.span
        tt, pc = time.thread_time, time.perf_counter

        def timed(*args, **kwargs):
            c0, t0 = tt(), pc()
            try:
                return fn(*args, **kwargs)
            finally:
                t1 = pc()
                cpu.append(tt() - c0)
                wall.append(t1 - t0)
                span.setdefault(label, [t0, t1])[1] = t1
        return timed

    def total_cpu_s(self, label: str) -> float:
        return float(np.sum(self.cpu[label])) if self.cpu.get(label) else 0.0


def instrument(nodes: dict, t: Timings) -> None:
    """thread_time around every subscription and timer callback of the three nodes, and
    around the public core calls inside them (the node objects' own attributes: sim, stream,
    ukf, ctrl)."""
    for name in ("sim_node", "estimator_node", "controller_node"):
        node = nodes[name]
        for sub in node.subscriptions:
            sub.callback = t.wrap(f"{name} | {sub.topic_name}", sub.callback)
        for timer in node.timers:
            timer.callback = t.wrap(f"{name} | timer {timer.timer_period_ns * 1e-6:g} ms",
                                    timer.callback)
    sim = nodes["sim_node"].sim
    sim.step = t.wrap("  core sim_node: Simulation.step", sim.step)
    sim.sample = t.wrap("  core sim_node: Simulation.sample", sim.sample)
    est = nodes["estimator_node"]
    est.stream.joints = t.wrap("  core estimator_node: SensorStream.joints", est.stream.joints)
    if est.ukf is not None:  # the stream calls these on the same object
        for m in ("predict_ahead", "predict", "update_encoders", "update_imu",
                  "update_base_pose"):
            setattr(est.ukf, m, t.wrap(f"    core estimator_node: Estimator.{m}",
                                       getattr(est.ukf, m)))
    ctrl = nodes["controller_node"].ctrl
    ctrl.compute = t.wrap("  core controller_node: Controller.compute", ctrl.compute)


class Probe:
    """Follows /clock and the simulator's /diagnostics from this process."""

    def __init__(self, node, namespace: str = "/"):
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock

        from tripod_msgs_py import conversions as conv
        from tripod_msgs_py import qos, topics
        self._conv = conv
        self.t_s = 0.0
        self.first = None    # (wall, sim time) of the first /clock after t = 0
        self.last = None
        self.arrivals: list[float] = []   # wall time of each /clock after t = 0
        self.diag: dict = {}
        ns = lambda t: topics.in_namespace(namespace, t)  # noqa: E731 (the run's names)
        node.create_subscription(Clock, ns(topics.CLOCK), self._on_clock, qos.CLOCK_QOS)
        node.create_subscription(DiagnosticArray, ns(topics.DIAGNOSTICS), self._on_diag,
                                 qos.DIAGNOSTICS_QOS)

    def _on_clock(self, msg) -> None:
        self.t_s = self._conv.clock_from_msg(msg)
        now = time.monotonic()
        if self.t_s > 0 and self.first is None:
            self.first = (now, self.t_s)
        if self.first is not None:
            self.arrivals.append(now)
        self.last = (now, self.t_s)

    def _on_diag(self, msg) -> None:
        sim = self._conv.counters_from_msg(msg).get("tripod_sim")
        if sim is not None:
            self.diag = sim

    @property
    def real_time_factor(self) -> float:
        if self.first is None or self.last[0] <= self.first[0]:
            return math.nan
        return (self.last[1] - self.first[1]) / (self.last[0] - self.first[0])

    @property
    def diverged(self) -> bool:
        return self.diag.get("diverged", "no") != "no"

    def finished(self, end_s: float) -> bool:
        """The sim reached end_s (or its plant diverged) and a /diagnostics from after that
        arrived."""
        return self.diverged or (self.t_s >= end_s - 1e-9
                                 and self.diag.get("sim_time_s", 0.0) >= end_s - 1e-9)


def launch_args(*, duration_s: float, free_run: bool, no_ukf: bool,
                rt_priority: str = "auto") -> list[str]:
    argv = ["--duration", str(duration_s), "--config-dir", str(CONFIG), "--quiet",
            "--rt-priority", rt_priority]
    argv += ["--free-run", "--real-time-factor", "1.0"] if free_run else []
    return argv + (["--no-ukf"] if no_ukf else [])


def node_plan(**kw):
    """Each node's ROS arguments and environment, exactly as tripod-launch builds them."""
    from tripod_bringup.launch.arguments import parse_args
    from tripod_bringup.launch.planning import plan
    return plan(parse_args(launch_args(**kw)))


def node_args(**kw) -> dict[str, list[str]]:
    return node_plan(**kw).args


def new_context(domain_id: int):
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    return ctx


# --- runs ---------------------------------------------------------------------------------
def in_process_lock_step(duration_s: float, *, no_ukf: bool, domain_id: int) -> dict:
    """The three nodes in one EventsExecutor, lock-step, every callback timed."""
    import rclpy

    from tripod_bringup.launch.nodes import build_nodes
    from tripod_runtime.process import freeze_start_up_objects
    from tripod_runtime.spinning import make_executor, spin_while
    t_build = time.monotonic()
    ctx = new_context(domain_id)
    timings = Timings()
    try:
        args = node_args(duration_s=duration_s, free_run=False, no_ukf=no_ukf)
        for name in args:  # the nodes' start-up lines would interleave with the output
            rclpy.logging.set_logger_level(name, rclpy.logging.LoggingSeverity.WARN)
        nodes = build_nodes(args, context=ctx)
        instrument(nodes, timings)
        freeze_start_up_objects()  # as tripod-launch --in-process does
        ex = make_executor(ctx)
        for n in nodes.values():
            ex.add_node(n)
        sim = nodes["sim_node"].sim
        t0, thread0, process0 = time.monotonic(), time.thread_time(), time.process_time()
        done = spin_while(ex, lambda: not (sim.finished or sim.diverged),
                          timeout_s=STARTUP_DEADLINE_S + 20 * duration_s, poll_s=0.01)
        wall = time.monotonic() - t0
        thread_cpu, process_cpu = time.thread_time() - thread0, time.process_time() - process0
        for n in nodes.values():
            ex.remove_node(n)
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    span = timings.span.get("  core sim_node: Simulation.step")
    periods = sim.counters.periods
    rtf = (periods - 1) / RATE_HZ / (span[1] - span[0]) if span and periods > 1 else math.nan
    outcome = (f"diverged at t = {sim.diverged_at_s:.3f} s ({sim.diverged})" if sim.diverged
               else f"ran {sim.t_s:.2f} s" if done else f"stalled at t = {sim.t_s:.3f} s")
    return {"run": "in-process lock-step, " + ("raw (--no-ukf)" if no_ukf else "UKF"),
            "rtf": rtf, "periods": periods, "timeouts": sim.counters.lock_step_timeouts,
            "wall": wall, "build": t0 - t_build, "outcome": outcome, "timings": timings,
            "thread_ms": 1e3 * thread_cpu / max(periods, 1),
            "process_ms": 1e3 * process_cpu / max(periods, 1)}


def chain_costs(run: dict) -> dict:
    """Per node: CPU ms per period of all its callbacks; the critical path; the split."""
    t, periods = run["timings"], max(run["periods"], 1)
    per = {}
    for label in t.cpu:
        per[label] = (1e3 * t.total_cpu_s(label) / periods, 1e3 * float(np.sum(t.wall[label]))
                      / periods, len(t.cpu[label]))
    nodes = {n: sum(v[0] for k, v in per.items() if k.startswith(f"{n} |"))
             for n in ("sim_node", "estimator_node", "controller_node")}
    from tripod_msgs_py import topics
    # the free run's tick -> command path: the simulator sends what it stepped and sampled
    # early (its command callback less Simulation.step and .sample), the estimator takes the
    # period's samples, the controller answers; the prediction made ahead is off it
    path = [f"sim_node | {topics.CONTROLLER_EFFORT_COMMANDS}",
            f"estimator_node | {topics.IMU}", f"estimator_node | {topics.BASE_POSE}",
            f"estimator_node | {topics.JOINT_STATES}",
            f"controller_node | {topics.ESTIMATOR_STATE}"]
    early = ["  core sim_node: Simulation.step", "  core sim_node: Simulation.sample"]

    def path_ms(i: int) -> float:  # i = 0: CPU, 1: wall
        return sum(per.get(k, (0.0, 0.0))[i] for k in path) - \
            sum(per.get(k, (0.0, 0.0))[i] for k in early)
    return {"per": per, "nodes": nodes, "total": sum(nodes.values()),
            "total_wall": sum(v[1] for k, v in per.items() if " | " in k),
            "critical": path_ms(0), "critical_wall": path_ms(1),
            "thread": run["thread_ms"], "process": run["process_ms"]}


def multi_process_free_run(duration_s: float, *, no_ukf: bool, domain_id: int,
                           log_dir: Path, rt_priority: str = "auto") -> dict:
    import rclpy

    from tripod_bringup.launch.planning import NODES
    from tripod_runtime.process import PARENT_ENV
    from tripod_runtime.spinning import make_executor
    # the nodes stop when this bench dies, even by SIGKILL (as under tripod-launch)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **{PARENT_ENV: str(os.getpid())})
    tag = ("raw" if no_ukf else "ukf") + ("" if rt_priority == "auto" else f"_rt{rt_priority}")
    logs = {name: log_dir / f"free_run_{tag}_{name}.log" for name in NODES}
    procs = {}
    p = node_plan(duration_s=duration_s, free_run=True, no_ukf=no_ukf, rt_priority=rt_priority)
    for name, args in p.args.items():
        with open(logs[name], "w") as log:  # a file, never a pipe nobody reads
            procs[name] = subprocess.Popen([sys.executable, "-m", NODES[name], *args],
                                           env={**env, **p.env[name]},
                                           stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True)
    ctx = new_context(domain_id)
    node = rclpy.create_node("bench_probe", context=ctx)
    probe = Probe(node)
    ex = make_executor(ctx)
    ex.add_node(node)
    t0 = time.monotonic()
    failed = ""
    cpu0 = None
    policies = {}
    try:
        while not probe.finished(duration_s):
            ex.spin_once(timeout_sec=0.1)
            if cpu0 is None and probe.first is not None:
                cpu0 = (time.monotonic(), {n: cpu_s(p.pid) for n, p in procs.items()})
                policies = {n: scheduling(p.pid) for n, p in procs.items()}
            if time.monotonic() - t0 > STARTUP_DEADLINE_S + 5 * duration_s:
                failed = f"no end after {time.monotonic() - t0:.0f} s"
                break
            if any(p.poll() is not None for p in procs.values()) and not probe.diverged:
                failed = "a node exited"
                break
    finally:
        wall = time.monotonic() - t0
        cpu = {}
        if cpu0 is not None:
            dt = time.monotonic() - cpu0[0]
            cpu = {n: 100.0 * (cpu_s(p.pid) - cpu0[1][n]) / dt for n, p in procs.items()}
        codes = stop_processes(procs, timeout_s=STOP_TIMEOUT_S)
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    # sim_node exits 1 after its plant diverged: that is a measured outcome, not a failure
    bad = {n: c for n, c in codes.items() if c != 0 and not (probe.diverged and n == "sim_node")}
    if failed or bad:
        for name in procs:
            print(f"--- {name} (exit {codes[name]}):\n{logs[name].read_text()[-2000:]}",
                  file=sys.stderr)
        raise SystemExit(f"multi-process free run failed: {failed or bad}")
    d = probe.diag
    periods = d.get("periods", 0)
    gaps = np.diff(probe.arrivals) * 1e3
    sched = sorted(set(policies.values()))
    return {"run": "multi-process free run 1.0x, " + ("raw (--no-ukf)" if no_ukf else "UKF")
            + ", " + ("/".join(sched) if sched else "?"), "scheduling": sched,
            "rtf": probe.real_time_factor, "periods": periods,
            "late": 100.0 * d.get("late_commands", 0) / periods if periods else math.nan,
            "timeouts": d.get("lock_step_timeouts", 0),
            "p50": d.get("latency_p50_ms", math.nan), "p99": d.get("latency_p99_ms", math.nan),
            "wall": wall, "cpu": cpu,
            "tick_ms": (np.percentile(gaps, 50), np.percentile(gaps, 99)) if gaps.size else None,
            "outcome": (f"plant diverged after t = {probe.t_s:.3f} s ({d['diverged']})"
                        if probe.diverged else f"ran {d.get('sim_time_s', math.nan):.2f} s")}


def scheduling(pid: int) -> str:
    """The policy (and SCHED_FIFO priority) every thread of process ``pid`` runs under."""
    names = {os.SCHED_OTHER: "normal", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    seen = set()
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            policy = os.sched_getscheduler(int(tid))
            prio = os.sched_getparam(int(tid)).sched_priority
            seen.add(names.get(policy, str(policy)) + (f" {prio}" if prio else ""))
    except OSError:
        return "?"
    return "+".join(sorted(seen))


def recorded_run(duration_s: float, *, free_run: bool, domain_id: int, log_dir: Path,
                 rt_priority: str = "auto") -> dict:
    """tripod-launch --record as a subprocess, exactly as a user runs it: lock-step (what
    `make demo` runs for each of its runs) or the free run at 1x with the recorder (issue
    24's judged run); RTF from /clock as received by a probe here, and the recording judged
    as the reviewer does (`recording_timing`)."""
    import rclpy

    from tripod_runtime.spinning import make_executor
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    tag = ("free_run_recorded" if free_run else "lock_step") + \
        ("" if rt_priority == "auto" else f"_rt{rt_priority}")
    mcap = log_dir / f"{tag}.mcap"
    log = log_dir / f"{tag}_launch.log"
    namespace = f"/bench_pipeline_{os.getpid()}_{tag}"  # the run's (tripod-launch --namespace)
    cmd = [sys.executable, "-m", "tripod_bringup.launch.main", "--record", str(mcap),
           "--namespace", namespace,
           *launch_args(duration_s=duration_s, free_run=free_run, no_ukf=False,
                        rt_priority=rt_priority)]
    ctx = new_context(domain_id)
    node = rclpy.create_node("bench_probe", context=ctx)
    probe = Probe(node, namespace)
    ex = make_executor(ctx)
    ex.add_node(node)
    t0 = time.monotonic()
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        deadline = t0 + STARTUP_DEADLINE_S + 20 * duration_s
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=STOP_TIMEOUT_S + 20)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    finally:
        wall = time.monotonic() - t0
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    launcher = log.read_text()
    if code != 0:
        print(launcher[-3000:], file=sys.stderr)
        raise SystemExit(f"recorded {tag} run failed (tripod-launch exit {code})")
    d = probe.diag
    periods = d.get("periods", 0)
    recording = recording_timing(mcap)
    # the RTF as the reviewer reads it, from the recording's /clock: a real-time lock-step
    # run outruns this process's probe (normal priority), whose /clock comes in bursts
    rtf = recording["rtf"] if math.isfinite(recording["rtf"]) else probe.real_time_factor
    return {"run": ("multi-process free run 1.0x, UKF, recorded" if free_run else
                    "multi-process lock-step, UKF, recorded (make demo)"),
            "rtf": rtf, "probe_rtf": probe.real_time_factor, "periods": periods,
            "late": 100.0 * d.get("late_commands", 0) / periods if free_run and periods
            else math.nan,
            "timeouts": d.get("lock_step_timeouts", 0),
            "p50": d.get("latency_p50_ms", math.nan), "p99": d.get("latency_p99_ms", math.nan),
            "wall": wall, "recording": recording,
            "launcher_tail": [ln for ln in launcher.splitlines() if ln.strip()][-4:],
            "outcome": f"ran {probe.t_s:.2f} s, recording {mcap.stat().st_size / 1e6:.1f} MB"}


LOOP_TOPICS = ("/joint_states", "/estimator/state", "/controller/effort_commands",
               "/ground_truth/state")


def recording_timing(path: Path) -> dict:
    """A recorded run judged from the file alone, as the reviewer's free_run_report does
    (from the first second of sim time on): the real-time factor (sim time of /clock over its
    log time), the share of /joint_states measurements without a command of the same stamp
    logged within one control period, and per 500 Hz loop topic the periods between its
    first and last stamp that have no message; plus the recorder's own loss record."""
    from tripod_bringup.analysis.run_data import load_file
    from tripod_bringup.recording.mcap_file import open_recording
    period_ns = int(round(1e9 / RATE_HZ))
    run = load_file(path)
    clock = run.stream("/clock")
    out: dict = {"rtf": math.nan, "late_pct": math.nan, "missing": {}}
    if clock is not None and len(clock) > 1:
        keep = clock.t_s >= clock.t_s.min() + 1.0
        t, log = (clock.t_s[keep], clock.log_ns[keep]) if keep.sum() > 1 else \
            (clock.t_s, clock.log_ns)
        out["rtf"] = float((t.max() - t.min()) / max(1e-9, (log.max() - log.min()) / 1e9))
        t_lo, t_hi = float(t.min()), float(t.max()) - 0.1
        js, cmd = run.stream("/joint_states"), run.stream("/controller/effort_commands")
        if js is not None:
            stamp = lambda s: np.round(s.t_s * 1e9).astype(np.int64)  # noqa: E731
            cmd_log = {} if cmd is None else dict(zip(stamp(cmd)[::-1], cmd.log_ns[::-1]))
            meas = [(k, lg) for k, s_, lg in zip(stamp(js), js.t_s, js.log_ns)
                    if t_lo <= s_ <= t_hi]
            late = sum(1 for k, lg in meas if k not in cmd_log or cmd_log[k] - lg > period_ns)
            out["late_pct"] = 100.0 * late / max(1, len(meas))
            out["measurements"] = len(meas)
    for topic in LOOP_TOPICS:
        st = run.stream(topic)
        if st is not None:
            k = np.unique(np.round(st.t_s * 1e9).astype(np.int64))
            out["missing"][topic] = int((k.max() - k.min()) // period_ns + 1 - len(k))
    out["recorder"] = dict(open_recording(path).metadata.get("tripod_recorder", {}))
    return out


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads) from /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bare_plant(periods: int) -> dict:
    """Simulation.step + sample without ROS: the simulator's own ceiling."""
    from tripod_scenario import SensorSpec, load_scenario
    from tripod_sim.simulation import SimConfig, Simulation
    sim = Simulation(SimConfig(), SensorSpec.from_yaml(CONFIG / "noise.yaml"),
                     load_scenario(CONFIG / "scenario.yaml"))
    tau = np.zeros(12)
    t0 = time.perf_counter()
    for _ in range(periods):
        sim.step(tau)
        sim.sample()
    return {"rtf": sim.t_s / (time.perf_counter() - t0), "periods": periods}


def paper_cell() -> dict:
    """CPU of one paper-scenario cell of the sweep (DHSMC + UKF, 7.3 s, seed 0), as a sweep
    worker pays it: `run_cell` in this process, twice (the first also builds the reference
    and loads the compiled kernels: what a worker's first cell costs)."""
    from tripod_bringup.sweep.grid import Cell, SweepBase, run_cell
    base = SweepBase.from_config_dir(CONFIG)
    cell = Cell("dhsmc", "ukf", 1.0, 1.0, 1.0, 0, 0)
    first, second = run_cell(cell, base), run_cell(cell, base)
    return {"first_cpu_s": first["cpu_s"], "cpu_s": second["cpu_s"], "wall_s": second["wall_s"],
            "rmse_mm": second["metrics"].get("base_xy_rmse_mm", math.nan),
            "lost": second["lost"]}


def measure_controller(rec) -> dict:
    """Controller.compute (DHSMC, config/dhsmc.yaml) on the recorded true states, and its
    pieces on a second controller, in Controller.compute's order; wall and CPU medians."""
    import mujoco

    from tripod_controller.controller import make_controller
    whole = make_controller("dhsmc", rec.robot, rec.scenario, CONFIG / "dhsmc.yaml")
    parts = make_controller("dhsmc", rec.robot, rec.scenario, CONFIG / "dhsmc.yaml",
                            reference=whole.reference)
    data = rec.robot.make_data()
    pieces = ("reference lookup", "law", "robot terms", "inverse dynamics")
    n = len(rec.t)
    w = {k: np.zeros(n) for k in ("compute", *pieces)}
    c = {k: np.zeros(n) for k in ("compute", *pieces)}
    dtau = 0.0
    pc, tt = time.perf_counter, time.thread_time
    for k in range(n):
        t, q, qd = float(rec.t[k]), rec.q[k], rec.qd[k]
        c0, t0 = tt(), pc()
        out = whole.compute(t, q, qd)
        w["compute"][k], c["compute"][k] = pc() - t0, tt() - c0
        stamps = [(tt(), pc())]
        ref = parts.reference.at(t)
        stamps.append((tt(), pc()))
        law = parts.law.compute(t, q, qd, ref)
        stamps.append((tt(), pc()))
        terms = parts.robot.terms(data, q, qd, geometry=False)
        stamps.append((tt(), pc()))
        r = parts.inverse_dynamics.compute(terms, law.qdd_star)
        stamps.append((tt(), pc()))
        for i, name in enumerate(pieces):
            c[name][k] = stamps[i + 1][0] - stamps[i][0]
            w[name][k] = stamps[i + 1][1] - stamps[i][1]
        dtau = max(dtau, float(np.max(np.abs(r.tau - out.tau))))
    # floor: one 1 ms MuJoCo step of the nominal model, same run
    m, d = rec.robot.mj, rec.robot.make_data()
    steps = np.zeros(n)
    for k in range(n):
        d.qpos[:], d.qvel[:] = rec.q[k], rec.qd[k]
        t0 = pc()
        mujoco.mj_step(m, d)
        steps[k] = pc() - t0
    timed = slice(20, n)
    med = lambda a: float(np.median(a[timed]) * 1e3)  # noqa: E731
    return {"cpu": {k: med(v) for k, v in c.items()}, "wall": {k: med(v) for k, v in w.items()},
            "wall_p90": float(np.percentile(w["compute"][timed], 90) * 1e3),
            "mj_step_ms": med(steps), "calls": n - 20, "max_dtau": dtau,
            "delay_periods": whole.delay_periods}


def demo_timing() -> dict | None:
    try:
        return json.loads(DEMO_TIMING.read_text())
    except (OSError, ValueError):
        return None


# --- output -------------------------------------------------------------------------------
def fmt(v, spec):
    return "-" if isinstance(v, float) and math.isnan(v) else format(v, spec)


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def print_table(rows: list[dict]) -> None:
    keys = ("what", "measured", "baseline", "target", "result")
    print("\n" + " | ".join(k for k in keys))
    print("-" * 100)
    for r in rows:
        print(f"{r['what']}\n    measured: {r['measured']}\n    baseline: {r['baseline']}\n"
              f"    target:   {r['target']}  ->  {r['result']}")


def print_chain(run: dict, costs: dict) -> None:
    print(f"\nper-period CPU, {run['run']} ({run['periods']} periods; thread_time; per period ="
          f" total over the run / periods; wall beside it)")
    print(f"{'callback or core call':<62} {'calls':>6} {'CPU/call':>8} {'CPU/period':>10} "
          f"{'wall/period':>11}")
    for label, (cpu, wall, calls) in costs["per"].items():
        per_call = cpu * run["periods"] / calls if calls else math.nan
        print(f"{label:<62} {calls:>6d} {fmt(per_call, '8.3f')} {cpu:10.3f} {wall:11.3f}")
    print("  per node: " + ", ".join(f"{n} {v:.3f}" for n, v in costs["nodes"].items())
          + f"; all callbacks {costs['total']:.3f} ms; critical path (command -> "
          f"/joint_states -> estimate callbacks) {costs['critical']:.3f} ms")
    print(f"  the executor's thread: {costs['thread']:.3f} ms CPU per period (callbacks + the "
          f"executor and in-process DDS work on it: {costs['thread'] - costs['total']:.3f}); the "
          f"process, all threads (DDS): {costs['process']:.3f} ms; CPU-bound RTF 2 ms / thread "
          f"= {2.0 / costs['thread']:.2f}, measured {run['rtf']:.3f}")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lock-step-s", type=float, default=1.5,
                    help="sim seconds per in-process lock-step run")
    ap.add_argument("--free-run-s", type=float, default=3.0, help="sim seconds per free run")
    ap.add_argument("--multi-lock-step-s", type=float, default=2.0,
                    help="sim seconds of the multi-process lock-step run")
    ap.add_argument("--estimator-s", type=float, default=1.0,
                    help="recorded seconds for the UKF and controller rows")
    ap.add_argument("--recorded-free-run-s", type=float, default=10.0,
                    help="sim seconds of the recorded free run at 1x (issue 24's judged run)")
    ap.add_argument("--no-baselines", action="store_true",
                    help="skip the normal-priority and raw free runs and the paper cell")
    ap.add_argument("--slowdown", type=float, default=1.0,
                    help="run everything on a machine this many times slower (bench/slowdown.py: "
                    "busy processes take 1 - 1/F of every CPU at the loop's SCHED_FIFO priority)")
    bench_results.add_flag(ap)
    ap.add_argument("--domain-id", type=int,
                    default=bench_domain_id(),
                    help="ROS_DOMAIN_ID of this bench (default $ROS_DOMAIN_ID, else from the "
                    "pid, 10..89)")
    opts = ap.parse_args(argv)
    if not 0 <= opts.domain_id <= 101:
        ap.error(f"--domain-id must be in 0..101, got {opts.domain_id}")
    if not 1.0 <= opts.slowdown < 100.0:
        ap.error(f"--slowdown must be in [1, 100), got {opts.slowdown}")
    for name in ("lock_step_s", "free_run_s", "multi_lock_step_s", "recorded_free_run_s"):
        if not getattr(opts, name) > 0:
            ap.error(f"--{name.replace('_', '-')} must be > 0")
    if not opts.estimator_s > 0.5:
        ap.error("--estimator-s must be > 0.5 (the accuracy window starts at 0.2 s)")
    return opts


def results_name(slowdown: float) -> str:
    """The results file of a run: pipeline, or pipeline_slowdown_1_5 for --slowdown 1.5."""
    return "pipeline" if slowdown == 1.0 else f"pipeline_slowdown_{slowdown:g}".replace(".", "_")


def figures(*, chain, chain_raw, slowed: bool, inproc, bare, multi, free, recorded, est, ctrl,
            cell, load_average: float, wall_s: float, multi_normal=None) -> dict:
    """The figures docs/performance.md's table quotes, by the keys its markers name: the
    chain (CPU, or the callbacks' wall time on a slowed machine, and the critical path), the
    in-process, multi-process and recorded free runs, the UKF step, Controller.compute and a
    sweep cell; the baselines of the same run beside them."""
    key, crit = ("total_wall", "critical_wall") if slowed else ("total", "critical")
    n = chain["nodes"]
    rr = recorded["recording"]
    out = {"load_average": round(load_average, 2), "bench_minutes": round(wall_s / 60, 1),
           "chain.cpu_ms": chain["total"], "chain.sim_cpu_ms": n["sim_node"],
           "chain.estimator_cpu_ms": n["estimator_node"],
           "chain.controller_cpu_ms": n["controller_node"],
           "chain.critical_path_ms": chain[crit],
           "chain.critical_path_over_target_ms": round(chain[crit] - TARGETS["critical_ms"], 4),
           "chain.raw_cpu_ms": chain_raw[key],
           "in_process.rtf": inproc[False]["rtf"], "in_process.raw_rtf": inproc[True]["rtf"],
           "in_process.bare_plant_rtf": bare["rtf"],
           "multi_process.rtf": multi["rtf"], "multi_process.latency_p50_ms": multi["p50"],
           "multi_process.latency_p99_ms": multi["p99"],
           "free_run_1x.rtf": rr["rtf"], "free_run_1x.late_pct": rr["late_pct"],
           "free_run_1x.measurements": rr.get("measurements", 0),
           "free_run_1x.periods_without_estimate_or_command": sum(rr["missing"].values()),
           "free_run_1x.sim_counted_late_pct": recorded["late"],
           "free_run_1x.no_recorder_late_pct": free[False, "auto"]["late"],
           "ukf_step.cpu_median_ms": est["ours"]["cpu_median_ms"],
           "ukf_step.filterpy_cpu_median_ms": est["plain"]["cpu_median_ms"],
           "controller_compute.cpu_median_ms": ctrl["cpu"]["compute"],
           "controller_compute.reference_ms": ctrl["cpu"]["reference lookup"],
           "controller_compute.law_ms": ctrl["cpu"]["law"],
           "controller_compute.robot_terms_ms": ctrl["cpu"]["robot terms"],
           "controller_compute.inverse_dynamics_ms": ctrl["cpu"]["inverse dynamics"],
           "mj_step_ms": ctrl["mj_step_ms"]}
    if slowed:
        out["chain.wall_ms"] = chain["total_wall"]
    if multi_normal is not None:
        out["multi_process.normal_priority_rtf"] = multi_normal["rtf"]
    for k, name in (((False, "0"), "normal_priority_late_pct"), ((True, "auto"), "raw_late_pct")):
        if k in free:
            out[f"free_run_1x.{name}"] = free[k]["late"]
    if cell is not None:
        out["sweep_cell.cpu_s"] = cell["cpu_s"]
        out["sweep_cell.first_cpu_s"] = cell["first_cpu_s"]
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}


def main(argv=None) -> int:
    opts = parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(opts.domain_id)
    t_start = time.monotonic()
    load_at_start = os.getloadavg()[0]
    print(f"tripod pipeline bench: {os.cpu_count()} CPUs, load average "
          f"{load_at_start:.2f}, ROS_DOMAIN_ID={opts.domain_id}, {RATE_HZ:g} Hz control",
          flush=True)
    log_dir = Path(tempfile.mkdtemp(prefix="tripod_bench_pipeline_"))

    def done(what):
        print(f"  [{time.monotonic() - t_start:5.1f} s] {what}", flush=True)

    slow = Slowdown(opts.slowdown)
    with slow:
        print(f"  {slow.describe()}", flush=True)
        rec = record(opts.estimator_s, seed=0)
        done(f"recorded {opts.estimator_s:g} s of DHSMC on the true state (seed 0)")
        est = measure_estimator(recording=rec)
        done("UKF predict + update, ours and plain filterpy")
        ctrl = measure_controller(rec)
        done("Controller.compute and its split")
        markers = marker_cost(domain_id=opts.domain_id)
        done("/robot/markers: the sim_node period with markers off and on")
        bare = bare_plant(int(opts.lock_step_s * RATE_HZ))
        done(f"bare plant: RTF {bare['rtf']:.1f}")
        cell = None if opts.no_baselines else paper_cell()
        if cell is not None:
            done(f"a paper-scenario sweep cell (DHSMC + UKF): {cell['cpu_s']:.2f} s CPU")
        inproc = {}
        for no_ukf in (False, True):
            inproc[no_ukf] = in_process_lock_step(opts.lock_step_s, no_ukf=no_ukf,
                                                  domain_id=opts.domain_id)
            done(f"{inproc[no_ukf]['run']}: RTF {inproc[no_ukf]['rtf']:.3f}")
        free = {}  # (no_ukf, --rt-priority): as tripod-launch --free-run, and the baselines
        for key in (((False, "auto"),) if opts.no_baselines else
                    ((False, "auto"), (False, "0"), (True, "auto"))):
            free[key] = multi_process_free_run(opts.free_run_s, no_ukf=key[0],
                                               rt_priority=key[1], domain_id=opts.domain_id,
                                               log_dir=log_dir)
            done(f"{free[key]['run']}: RTF {free[key]['rtf']:.3f}, late "
                 f"{free[key]['late']:.2f} %")
        recorded = recorded_run(opts.recorded_free_run_s, free_run=True,
                                domain_id=opts.domain_id, log_dir=log_dir)
        done(f"{recorded['run']}: RTF {recorded['rtf']:.3f}, late {recorded['late']:.2f} %")
        from tripod_bringup.launch.planning import unattended_priority
        multi = recorded_run(opts.multi_lock_step_s, free_run=False, domain_id=opts.domain_id,
                             log_dir=log_dir, rt_priority=str(unattended_priority()))
        done(f"{multi['run']}: RTF {multi['rtf']:.3f}")
        multi_normal = None if opts.no_baselines else recorded_run(
            opts.multi_lock_step_s, free_run=False, domain_id=opts.domain_id, log_dir=log_dir,
            rt_priority="0")
        if multi_normal is not None:
            done(f"{multi_normal['run']} at normal priority: RTF {multi_normal['rtf']:.3f}")

    chain, chain_raw = chain_costs(inproc[False]), chain_costs(inproc[True])
    n = chain["nodes"]
    rows = []
    # On a slowed machine the callbacks' wall time is the CPU time they would take on a
    # machine that much slower (the busy processes preempt a normal-priority lock-step run):
    # that is the figure the targets are for; the thread CPU time beside it stays this
    # machine's.
    slowed = slow.active
    key, crit = ("total_wall", "critical_wall") if slowed else ("total", "critical")
    what_kind = f"wall under --slowdown {opts.slowdown:g}" if slowed else "CPU"
    rows.append({
        "what": f"chain {what_kind} per 2 ms period, in-process lock-step with the UKF (sim + "
                "estimator + controller callbacks); the free run's critical path (tick -> "
                "command: the simulator's send, the estimator's samples, the controller)",
        "measured": f"{chain[key]:.3f} ms (CPU {chain['total']:.3f}: sim {n['sim_node']:.3f}, "
                    f"estimator {n['estimator_node']:.3f}, controller "
                    f"{n['controller_node']:.3f}); critical path {chain[crit]:.3f} ms (CPU "
                    f"{chain['critical']:.3f})",
        "baseline": f"raw (--no-ukf): {chain_raw[key]:.3f} ms (estimator CPU "
                    f"{chain_raw['nodes']['estimator_node']:.3f}); the executor thread in all: "
                    f"{chain['thread']:.3f} ms UKF, {chain_raw['thread']:.3f} ms raw",
        "target": f"≤ {TARGETS['chain_ms']} ms, critical path ≤ {TARGETS['critical_ms']} ms",
        "result": verdict(chain[key] <= TARGETS["chain_ms"]
                          and chain[crit] <= TARGETS["critical_ms"])})
    rr = recorded["recording"]
    lost = sum(rr["missing"].values())
    ok = (rr["rtf"] >= TARGETS["free_rtf"] and rr["late_pct"] < TARGETS["free_late_pct"]
          and lost == 0)
    f = free[False, "auto"]
    base = [f"unrecorded: RTF {f['rtf']:.3f}, {f['late']:.2f} % late"]
    base += [f"{'raw (--no-ukf)' if k[0] else 'UKF at normal priority (--rt-priority 0)'}: "
             f"RTF {x['rtf']:.3f}, {x['late']:.2f} % late" for k, x in free.items()
             if k != (False, "auto")]
    rows.append({
        "what": f"free run at 500 Hz, real_time_factor 1.0, UKF, recorded ({recorded['run']}, "
                f"{opts.recorded_free_run_s:g} s; judged from the recording: RTF of /clock, "
                "measurements without a command within one period, periods missing per loop "
                "topic)",
        "measured": f"RTF {rr['rtf']:.3f}, {rr['late_pct']:.2f} % late of "
                    f"{rr.get('measurements', 0)}, {lost} missing ("
                    + ", ".join(f"{t} {m}" for t, m in rr["missing"].items())
                    + f"); the simulator counted {recorded['late']:.2f} % late",
        "baseline": "; ".join(base),
        "target": f"RTF ≥ {TARGETS['free_rtf']}, < {TARGETS['free_late_pct']:g} % late, "
                  "0 missing",
        "result": verdict(ok)})
    u, r = inproc[False], inproc[True]
    rows.append({
        "what": "in-process lock-step with the UKF (tripod-launch --in-process)",
        "measured": f"RTF {u['rtf']:.3f} ({u['outcome']}, {u['timeouts']} timeouts; CPU-bound "
                    f"2 ms / executor thread CPU per period: {2.0 / chain['thread']:.2f})",
        "baseline": f"raw (--no-ukf): RTF {r['rtf']:.3f}; bare plant (no ROS): RTF "
                    f"{bare['rtf']:.1f}",
        "target": f"RTF ≥ {TARGETS['in_rtf']}", "result": verdict(u["rtf"] >= TARGETS["in_rtf"])})
    rows.append({
        "what": "multi-process lock-step (what make demo runs: tripod-launch --record)",
        "measured": f"RTF {multi['rtf']:.3f} (command latency p50 {fmt(multi['p50'], '.2f')} "
                    f"ms, p99 {fmt(multi['p99'], '.2f')} ms, {multi['timeouts']} timeouts)",
        "baseline": f"in-process lock-step with the UKF: RTF {u['rtf']:.3f}" + (
            "" if multi_normal is None else "; at normal priority (--rt-priority 0): RTF "
            f"{multi_normal['rtf']:.3f} (latency p50 {fmt(multi_normal['p50'], '.2f')} ms)"),
        "target": f"RTF ≥ {TARGETS['multi_rtf']}",
        "result": verdict(multi["rtf"] >= TARGETS["multi_rtf"])})
    demo = demo_timing()
    if demo is None:
        rows.append({"what": "make demo wall time after set-up",
                     "measured": "measured by `make demo` itself (it prints its wall time and "
                                 "writes results/demo_timing.json; none here yet)",
                     "baseline": "-", "target": f"< {TARGETS['demo_s'] / 60:g} min",
                     "result": "see make demo"})
    else:
        per = ", ".join(f"{k} RTF {fmt(v.get('real_time_factor') or math.nan, '.2f')}"
                        for k, v in demo["runs"].items())
        rows.append({"what": "make demo wall time after set-up (printed by make demo, from "
                             f"{DEMO_TIMING.relative_to(ROOT)} of {demo['finished']})",
                     "measured": f"{demo['wall_s']:.0f} s for {len(demo['runs'])} runs ({per})",
                     "baseline": "-", "target": f"< {TARGETS['demo_s']:g} s",
                     "result": verdict(demo["wall_s"] < TARGETS["demo_s"])})
    rows.append(estimator_row(est))
    cc, cw = ctrl["cpu"], ctrl["wall"]
    rows.append({
        "what": "Controller.compute (DHSMC, on the recorded true states)",
        "measured": f"CPU median {cc['compute']:.3f} ms (wall {cw['compute']:.3f}, p90 "
                    f"{ctrl['wall_p90']:.3f}): reference lookup {cc['reference lookup']:.3f}, "
                    f"law {cc['law']:.3f}, robot terms {cc['robot terms']:.3f}, inverse "
                    f"dynamics {cc['inverse dynamics']:.3f}",
        "baseline": f"one 1 ms mj_step of the nominal model: {ctrl['mj_step_ms']:.3f} ms (wall)",
        "target": f"≤ {TARGETS['controller_ms']} ms",
        "result": verdict(cc["compute"] <= TARGETS["controller_ms"])})
    if cell is not None:
        rows.append({
            "what": "a paper-scenario ClosedLoop cell of the sweep (DHSMC + UKF, 7.3 s, 3650 "
                    "periods, seed 0; run_cell's process CPU)",
            "measured": f"{cell['cpu_s']:.2f} s CPU (wall {cell['wall_s']:.2f} s; base RMSE "
                        f"{cell['rmse_mm']:.3f} mm"
                        f"{', lost: ' + cell['lost'] if cell['lost'] else ''})",
            "baseline": f"the worker's first cell (reference built, kernels loaded): "
                        f"{cell['first_cpu_s']:.2f} s",
            "target": f"≤ {TARGETS['cell_cpu_s']} s",
            "result": verdict(cell["cpu_s"] <= TARGETS["cell_cpu_s"])})
    print_table(rows)
    print(f"\nController.compute split reproduces compute's torques to {ctrl['max_dtau']:.1e} N m "
          f"over {ctrl['calls']} calls (delay periods compensated: {ctrl['delay_periods']}); "
          f"the rest of compute (input checks, output) "
          f"{cc['compute'] - sum(cc[k] for k in cc if k != 'compute'):.3f} ms")
    o, p = est["ours"], est["plain"]
    print("UKF split (wall medians): " + ", ".join(f"{k} {v:.3f} ms" for k, v in
                                                   est["ours_split"].items()) +
          f"; accuracy before the shock, ours / plain: q {o['q_rmse_pre'] / p['q_rmse_pre']:.3f}"
          f", q̇ {o['qd_rmse_pre'] / p['qd_rmse_pre']:.3f}; ours / raw encoders: q "
          f"{o['q_raw_ratio_pre']:.3f}, q̇ {o['qd_raw_ratio_pre']:.3f} (bench/estimator.py "
          "prints the whole comparison)")
    print_chain(inproc[False], chain)
    print_chain(inproc[True], chain_raw)
    print()
    print_marker_cost(markers)
    print(f"\n{'run':<52} {'RTF':>6} {'periods':>8} {'late %':>7} {'p50 ms':>7} {'p99 ms':>7} "
          f"{'wall s':>7}  outcome (latency: the simulator's, measurement to command; in the "
          f"free run its p99 includes the start-up wait for the first answer)")
    for x in (*inproc.values(), *free.values(), recorded, multi):
        print(f"{x['run']:<52} {fmt(x['rtf'], '6.3f')} {x['periods']:>8d} "
              f"{fmt(x.get('late', math.nan), '7.2f')} {fmt(x.get('p50', math.nan), '7.3f')} "
              f"{fmt(x.get('p99', math.nan), '7.3f')} {x['wall']:7.1f}  {x['outcome']}")
    for x in free.values():
        tick = x.get("tick_ms")
        print(f"  {x['run']}: CPU " + ", ".join(f"{k} {fmt(v, '.0f')} %" for k, v in
                                               x["cpu"].items())
              + " of one core; /clock every " + (f"{tick[0]:.2f} ms (p50), {tick[1]:.2f} ms "
                                                 "(p99)" if tick else "-"))
    for x in (recorded, multi):
        r = x["recording"]
        print(f"  {x['run']}, from the recording: RTF {fmt(r['rtf'], '.3f')}, late "
              f"{fmt(r['late_pct'], '.2f')} %, missing {r['missing']}; recorder: "
              f"{r['recorder'] or '-'}; launcher: {' | '.join(x['launcher_tail'])}")
    print(f"\nbench wall time {time.monotonic() - t_start:.0f} s; load average at the end "
          f"{os.getloadavg()[0]:.2f}")
    if opts.write_results:
        bench_results.write_results(
            results_name(opts.slowdown),
            figures(chain=chain, chain_raw=chain_raw, slowed=slowed, inproc=inproc, bare=bare,
                    multi=multi, free=free, recorded=recorded, est=est, ctrl=ctrl, cell=cell,
                    load_average=load_at_start, wall_s=time.monotonic() - t_start,
                    multi_normal=multi_normal),
            command=".venv/bin/python bench/pipeline.py --write-results"
            + (f" --slowdown {opts.slowdown:g}" if slowed else ""),
            baseline={"chain.raw_cpu_ms": chain_raw["total"],
                      "in_process.bare_plant_rtf": bare["rtf"],
                      "ukf_step.filterpy_cpu_median_ms": est["plain"]["cpu_median_ms"]},
            provenance="bench/pipeline.py: one run, every figure beside its baseline of the "
            "same run" + (f"; on bench/slowdown.py's machine {opts.slowdown:g}x slower, the "
                          "chain as the callbacks' wall time" if slowed else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
