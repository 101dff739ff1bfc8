"""Real-time scheduling of a node process (issue 10): the SCHED_FIFO priority that
$TRIPOD_RT_PRIORITY asks for (set by tripod-launch), applied to every thread. No rclpy.
"""
from __future__ import annotations

import contextlib
import os

RT_PRIORITY_ENV = "TRIPOD_RT_PRIORITY"  # SCHED_FIFO priority of a node process (0: none)


def realtime_priority_from_env(environ=None) -> int:
    """The priority $TRIPOD_RT_PRIORITY asks for (0 when unset or empty); ValueError, naming
    the variable, for anything but an integer in 0..max of SCHED_FIFO (99 on Linux)."""
    text = (os.environ if environ is None else environ).get(RT_PRIORITY_ENV, "").strip()
    if not text:
        return 0
    top = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 0
    try:
        priority = int(text)
    except ValueError:
        priority = -1
    if not 0 <= priority <= top:
        raise ValueError(f"${RT_PRIORITY_ENV}={text!r}: expected an integer in 0..{top} "
                         "(a SCHED_FIFO priority; 0: normal scheduling)")
    return priority


def realtime_scheduling(priority: int) -> str:
    """Put every thread of this process (the executor's, the middleware's) under SCHED_FIFO
    at ``priority``; threads made later inherit it from their creator. Returns "" on
    success, else why not (no permission: needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at
    least ``priority``; not Linux). Issue 10: on a 2-core machine the free run's late periods
    were the chain's threads waiting behind other processes (a thread at normal priority
    is preempted: the controller's callback took 2.5 times its CPU time at the 90th
    percentile); a real-time process of the loop runs when its message is there, as a
    ros2_control node's control thread does (its ``thread_priority``)."""
    if not (hasattr(os, "sched_setscheduler") and os.path.isdir("/proc/self/task")):
        return "real-time scheduling needs Linux"
    done = 0
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            done += 1
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except PermissionError as exc:
            for t in os.listdir("/proc/self/task") if done else ():  # all or none
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(int(t), os.SCHED_OTHER, os.sched_param(0))
            return f"not permitted ({exc.strerror}: needs root, CAP_SYS_NICE or RLIMIT_RTPRIO)"
    return ""


def apply_realtime_priority(node) -> None:
    priority = realtime_priority_from_env()  # (checked before the node was built)
    if priority:
        why = realtime_scheduling(priority)
        if why:
            node.get_logger().warning(f"SCHED_FIFO priority {priority} asked for by "
                                      f"${RT_PRIORITY_ENV}: {why}; running at normal priority")
        else:
            node.get_logger().info(f"running under SCHED_FIFO priority {priority}")
