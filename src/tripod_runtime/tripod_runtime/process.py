"""The entry point of every node process (STYLE.md convention 7): init with our own signal
handling, the node built, the start-up objects frozen out of the garbage collector's
reach, spun until a signal, the launcher's end or the node's own exit code.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from tripod_common.params import ParameterError
from tripod_runtime.graph import EXIT_SECOND_RUN
from tripod_runtime.realtime import apply_realtime_priority, realtime_priority_from_env
from tripod_runtime.sources import SecondSimulator
from tripod_runtime.spinning import NODE_POLL_S, make_executor, spin_while


def _ros_arguments(argv) -> list[str]:
    """The ROS part of a command line: everything from its first ``--ros-args`` on."""
    argv = list(argv)
    return argv[argv.index("--ros-args"):] if "--ros-args" in argv else []


_STOP = threading.Event()  # set by SIGINT or SIGTERM: `run` stops between two spins


def _stop(signum, frame) -> None:
    _STOP.set()


def _init(args) -> bool:
    """rclpy.init; False (with the reason on stderr) when rcl refuses the command line, for
    example a ``--params-file`` that does not exist or is not valid YAML.

    rclpy's own signal handlers would shut the context down at once, while a callback may
    still be publishing (it then fails on an invalid context, loudly); instead SIGINT and
    SIGTERM set a flag that `run` reads between two bounded spins, and it stops the node in
    order (an exception raised from the handler would surface inside whatever callback was
    running, and the EventsExecutor would report that callback as failed)."""
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:
        text = str(exc).replace("failed to initialize rcl: ", "")
        print(f"[ERROR] cannot start: {text.split(', at ')[0]}", file=sys.stderr, flush=True)
        return False
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    return True


PARENT_ENV = "TRIPOD_LAUNCHER_PID"  # set by tripod-launch for the node processes it starts


def _stop_with_launcher() -> None:
    """Started by tripod-launch: ask the kernel for SIGTERM when the launcher dies (even by
    SIGKILL), so that no node outlives its run (Linux prctl PR_SET_PDEATHSIG); if the
    launcher is already gone, stop at once."""
    pid = os.environ.get(PARENT_ENV)
    if not pid or not sys.platform.startswith("linux"):
        return
    import ctypes
    PR_SET_PDEATHSIG = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != pid:
        _STOP.set()


def freeze_start_up_objects() -> None:
    """Everything built so far (modules, the model, the nodes: about 125 000 objects) out of
    the garbage collector's reach: a full collection over them paused a node 30 to 60 ms,
    15 to 30 control periods, whenever it came (issue 10: the free run's late tail)."""
    gc.collect()
    gc.freeze()


def run(node_class, args=None) -> int:
    """Entry point of every node executable: init, build, spin until Ctrl-C or shutdown.

    Returns 0 on a clean stop, 2 when the node refused its parameters or rcl its command line
    (the message names the parameter or the file), 3 when the simulator refused to start beside
    another one (`EXIT_SECOND_RUN`), 1 when the node failed while running or set a
    non-zero ``exit_code`` (the simulator after a divergence).
    """
    try:
        realtime_priority_from_env()
    except ValueError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        return 2
    if not _init(args):
        return 2
    _stop_with_launcher()
    try:
        node = node_class(cli_args=_ros_arguments(sys.argv if args is None else args))
    except ParameterError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    except SecondSimulator as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return EXIT_SECOND_RUN
    code = 0
    freeze_start_up_objects()
    executor = make_executor(message_info=getattr(node, "NEEDS_MESSAGE_INFO", False))
    executor.add_node(node)
    apply_realtime_priority(node)  # every thread exists by now
    try:
        spin_while(executor, lambda: not _STOP.is_set() and not getattr(node, "exit_code", 0),
                   poll_s=NODE_POLL_S)
        drained = getattr(node, "drained", None)
        if drained is not None and _STOP.is_set() and node.context.ok():
            # asked to stop: a node that keeps what it receives (the recorder) first takes
            # what is still queued for it, bounded (its writers have stopped before it)
            spin_while(executor, lambda: not drained(), timeout_s=node.DRAIN_MAX_S,
                       poll_s=NODE_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a failing node must exit non-zero, with the cause
        if node.context.ok():
            node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
            code = 1
        # else: a signal shut the context down while the executor waited; a clean stop
    code = max(code, getattr(node, "exit_code", 0))
    executor.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return code
