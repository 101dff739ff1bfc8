"""A run with every node in this process (``tripod-launch --in-process``): the nodes of
`nodes.build_nodes` on one executor.
"""
from __future__ import annotations

import contextlib
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException

from tripod_bringup.launch.planning import LaunchPlan, pacing
from tripod_bringup.launch.processes import (
    conflict_exit,
    last_look,
    start_launcher_node,
    stopped_for,
)
from tripod_bringup.launch.progress import Progress, print_recording_account
from tripod_runtime.process import freeze_start_up_objects
from tripod_runtime.sources import SecondSimulator
from tripod_runtime.spinning import make_executor, spin_while

IN_PROCESS_POLL_S = 0.01  # --in-process: the run's end and failures are checked this often


def _spin_quietly(executor) -> None:
    """A side executor's thread: spin until shutdown, which ends it (no traceback)."""
    with contextlib.suppress(ExternalShutdownException):
        spin_while(executor, rclpy.ok)


def run_in_process(p: LaunchPlan, opts, outcome: dict | None = None) -> int:
    """All nodes in one process and one executor (lock-step runs are then bit-reproducible)."""
    from tripod_bringup.launch.nodes import build_nodes
    progress_node, code = start_launcher_node(opts)
    if progress_node is None:
        return code
    try:
        nodes = build_nodes(p.args)
    except Exception as exc:
        progress_node.destroy_node()
        rclpy.try_shutdown()
        if isinstance(exc, SecondSimulator):
            return conflict_exit(str(exc))
        print(f"[tripod-launch] {exc}", file=sys.stderr)
        return 2
    freeze_start_up_objects()
    executor = make_executor()
    # a node that needs message info (the recorder) gets an executor of its own, in a thread
    side = make_executor(message_info=True)
    for n in nodes.values():
        (side if getattr(n, "NEEDS_MESSAGE_INFO", False) else executor).add_node(n)
    side_thread = threading.Thread(target=_spin_quietly, args=(side,), daemon=True)
    side_thread.start()
    progress = Progress(progress_node, opts.duration, opts.quiet,
                        stop_on_second_source=opts.second_source == "stop", pacing=pacing(opts))
    executor.add_node(progress_node)
    code = 0
    def failed() -> bool:
        return any(getattr(n, "exit_code", 0) for n in nodes.values())

    try:  # the condition every 10 ms, the events in between without returning to Python
        spin_while(executor, lambda: not (progress.done or progress.conflict or failed()),
                   poll_s=IN_PROCESS_POLL_S)
        if not progress.done and not progress.conflict and failed():
            code = 1
        if progress.done:
            last_look(progress_node, progress)
    except KeyboardInterrupt:
        code = 130
    finally:
        for n in list(nodes.values())[::-1] + [progress_node]:
            (side if getattr(n, "NEEDS_MESSAGE_INFO", False) else executor).remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown()
        side_thread.join(timeout=5.0)
    if outcome is not None:
        outcome["advice"] = progress.advice()
    if progress.conflict:
        return stopped_for(progress.conflict)
    if not opts.quiet:
        print(progress.line(), flush=True)
        if progress.summary():
            print(progress.summary(), flush=True)
    print_recording_account(opts, progress)
    return code
