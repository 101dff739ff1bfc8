"""A run as node processes: started, watched (a second run, a node that died, restarts with
``--respawn``), stopped in order, and its exit code.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions

from tripod_bringup.launch.planning import (
    EXIT_BAD_PARAMETERS,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    NODES,
    LaunchPlan,
    pacing,
)
from tripod_bringup.launch.progress import WATCHED, Progress, print_recording_account
from tripod_bringup.launch.restarts import Restarts, second_sources_but_ghosts
from tripod_msgs_py import topics
from tripod_runtime.graph import EXIT_SECOND_RUN, wait_for_graph, wait_for_publishers
from tripod_runtime.parameters import node_options
from tripod_runtime.process import PARENT_ENV
from tripod_runtime.sources import SecondSimulator
from tripod_runtime.spinning import make_executor

STOP_GRACE_S = 10.0     # after SIGTERM, wait this long before SIGKILL


def launcher_node(namespace: str | None):
    """The launcher's own node, in the run's namespace (progress, graph checks)."""
    return rclpy.create_node("tripod_launch", **node_options(namespace=namespace or "/"))


def start_launcher_node(opts):
    """rclpy.init and the launcher's node, unless another run shows in a chosen namespace
    (`other_run`; a fresh namespace is empty): then (None, the conflict's exit code), after its
    line."""
    _init_interruptible()
    node = launcher_node(opts.namespace)
    other = other_run(node, opts.discovery_wait) if opts.namespace_chosen else ""
    if not other:
        return node, 0
    node.destroy_node()
    rclpy.try_shutdown()
    return None, conflict_exit(f"{other} (tripod-launch --namespace NAME, or stop that run)")


def other_run(node, wait_s: float) -> str:
    """Another run in the launcher's namespace, looked for ``wait_s`` wall seconds: a
    simulator that publishes its clock (said at once), or another launcher (said at the end:
    two launchers started at once both stay to see each other, and both refuse); ""."""
    clock = node.resolve_topic_name(topics.node_topic(topics.CLOCK))
    me = (node.get_name(), node.get_namespace())
    launchers = []

    def simulator() -> str:
        names = wait_for_publishers(node, clock, 0.0)
        if not names and sum(1 for n in node.get_node_names_and_namespaces() if n == me) > 1:
            launchers.append(me)
        return str(SecondSimulator(clock, names)) if names else ""

    found = wait_for_graph(simulator, wait_s)
    if found or not launchers:
        return found
    return (f"another tripod-launch is starting a run in {me[1]}: this one refuses to start; "
            "give each run a namespace of its own")


def conflict_exit(text: str) -> int:
    """The one line of a conflict between runs (issue 18); the launcher's exit code for it."""
    print(f"[tripod-launch] conflict: {text}", file=sys.stderr, flush=True)
    return EXIT_SECOND_RUN


def last_look(node, progress: Progress) -> None:
    """At the end of a run, the graph itself: a second run discovered after the nodes' last
    report (discovery slower than ``--discovery-wait``) still makes the run fail."""
    if not progress.stop_on_second_source:
        return
    found = [] if progress.conflict else \
        second_sources_but_ghosts(node, WATCHED, progress.restarts)
    if found:
        progress.conflict = "tripod-launch sees " + "; ".join(str(f) for f in found)


def stopped_for(conflict: str) -> int:
    return conflict_exit(f"{conflict}; stopped the run (give each run a namespace of its own)")


def _init_interruptible() -> None:
    """rclpy.init, with SIGINT and SIGTERM raising KeyboardInterrupt, which the run loops
    handle by stopping the nodes in order (rclpy's own handler shut the context down under
    the running spin: the spin in `finally` raised again and the nodes were left running;
    an inherited ignored SIGINT, as in a script's background job, is overridden too)."""
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)  # (its argv is ours)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.default_int_handler)


def run_processes(p: LaunchPlan, opts, outcome: dict | None = None) -> int:
    node, code = start_launcher_node(opts)
    if node is None:
        return code
    executor = make_executor()
    executor.add_node(node)
    procs = {}

    def start(name):
        cmd = [sys.executable, "-m", NODES[name], *p.args[name]]
        # the nodes stop when the launcher dies, even by SIGKILL (tripod_runtime.process.run
        # reads it)
        env = {**os.environ, PARENT_ENV: str(os.getpid()), **p.env[name]}
        procs[name] = subprocess.Popen(cmd, start_new_session=True, env=env)

    restarts = Restarts(opts.respawn)
    progress = Progress(node, opts.duration, opts.quiet,
                        stop_on_second_source=opts.second_source == "stop", restarts=restarts,
                        pacing=pacing(opts))
    failed = ""
    try:  # from the first process on: whatever stops the launcher stops them all
        # every process at once, the recorder first: the simulator holds t = 0 until the
        # recorder has matched every stream (its start hold, `pacing.StartHold`), so nothing
        # waits here for the recorder to start (issue 24: that wait was a second or two of
        # each recorded run, of `make demo`'s six)
        for name in sorted(p.args, key=lambda n: n != "recorder_node"):
            start(name)
        while not progress.done:
            executor.spin_once(timeout_sec=0.1)
            if progress.conflict:
                break
            dead = {n: pr.returncode for n, pr in procs.items() if pr.poll() is not None}
            if dead.get("sim_node") == EXIT_SECOND_RUN:  # it said why, on stderr
                progress.conflict = (f"sim_node refused to start: another simulator already "
                                     f"publishes {node.resolve_topic_name(topics.CLOCK)}")
                break
            stops = [why for n, c in dead.items()
                     if (why := restarts.stop_reason(n, c, wall_s=time.monotonic()))]
            if stops:
                failed = ", ".join(stops)
                break
            for n, c in dead.items():  # --respawn: started again
                print(f"[tripod-launch] {n} exited with {c} at t = {progress.t_s:.3f} s: "
                      f"restarted ({restarts.counts[n]} so far)", file=sys.stderr, flush=True)
                start(n)
        if progress.done:
            last_look(node, progress)
    except KeyboardInterrupt:
        failed = "interrupted"
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the stop
        # the simulator's /diagnostics after the end of the run, for the summary (it
        # publishes them every second of wall time); a run that failed keeps the last ones
        last_diagnostics, progress.sim_diagnostics = progress.sim_diagnostics, {}
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and not progress.sim_diagnostics and not failed \
                and not progress.conflict:
            executor.spin_once(timeout_sec=0.05)
        progress.sim_diagnostics = progress.sim_diagnostics or last_diagnostics
        codes = stop(procs)
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    if outcome is not None:
        outcome["advice"] = progress.advice()
    return report(codes, failed, progress, opts)


def stop(procs: dict) -> dict[str, int]:
    """SIGTERM the pipeline, then the recorder (so it records to the end), then SIGKILL any
    node that ignores SIGTERM for STOP_GRACE_S. A running node stops on SIGTERM as on SIGINT
    (tripod_runtime.process.run); one still importing its modules (a run stopped in its first
    seconds, issue 18, or a node restarted near the end) dies quietly of that SIGTERM instead of
    printing a KeyboardInterrupt traceback, and counts as stopped (0), as asked."""
    codes = {}
    groups = [[n for n in procs if n != "recorder_node"],
              [n for n in procs if n == "recorder_node"]]
    for group in groups:
        asked = set()
        for name in group:
            if procs[name].poll() is None:
                procs[name].send_signal(signal.SIGTERM)
                asked.add(name)
        deadline = time.monotonic() + STOP_GRACE_S
        for name in group:
            try:
                codes[name] = procs[name].wait(timeout=max(0.1, deadline - time.monotonic()))
                if name in asked and codes[name] == -signal.SIGTERM:
                    codes[name] = 0  # still starting (a restarted node): stopped as asked
            except subprocess.TimeoutExpired:
                procs[name].kill()
                codes[name] = procs[name].wait()
                print(f"[tripod-launch] {name} ignored SIGTERM for {STOP_GRACE_S:g} s: killed",
                      file=sys.stderr)
    return codes


def report(codes: dict[str, int], failed: str, progress: Progress, opts) -> int:
    if progress.conflict:  # one line: the other nodes' exit codes say nothing more
        return stopped_for(progress.conflict)
    bad = {n: c for n, c in codes.items() if c != 0}
    if not opts.quiet:
        print(progress.line(), flush=True)
        if progress.summary():
            print(progress.summary(), flush=True)
    print_recording_account(opts, progress)
    if progress.restarts.nodes:  # --respawn: said even with --quiet
        print(progress.restarts.summary(), flush=True)
    if failed and failed != "interrupted":
        print(f"[tripod-launch] stopped early: {failed}", file=sys.stderr)
    if bad:
        print("[tripod-launch] failed: " + ", ".join(f"{n} (exit {c})" for n, c in bad.items()),
              file=sys.stderr)
    return exit_code(bad, failed)


def exit_code(bad: dict[str, int], failed: str) -> int:
    """What the launcher promises (docs/running.md): 2 when a node refused its parameters (a node
    exits 2 for nothing else; the launcher's own check comes first and should have said it),
    1 when a node failed, 130 when interrupted, else 0; a conflict with another run (3) is
    decided before. ``bad``: the nodes' non-zero exit codes; ``failed``: why the run stopped
    early ("interrupted" for Ctrl-C or SIGTERM)."""
    if EXIT_BAD_PARAMETERS in bad.values():
        return EXIT_BAD_PARAMETERS
    if bad or (failed and failed != "interrupted"):
        return EXIT_FAILED
    return EXIT_INTERRUPTED if failed else 0
