"""The executor and the spinning of every node, benchmark and test (issue 10).

The executor is rclpy's EventsExecutor for every node, in every process and in the tests
(issue 10: measured several times cheaper per message than the SingleThreadedExecutor, see
bench/pipeline.py). Its ``spin()`` does not return when a signal shuts the context down, and
``spin_until_future_complete`` without a timeout never returns: so it is only ever driven
with a timeout, in `spin_while`: by `spin_once` (one event, then the caller's condition), or,
where the condition can wait a few milliseconds (a node process's stop, a benchmark's end),
by ``spin_until_future_complete`` on a future nobody completes, for ``poll_s`` (every event
of that time handled without returning to Python: 5 to 10 % of a period's CPU, issue 10).
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

SPIN_TIMEOUT_S = 0.1  # every executor wait is bounded (the EventsExecutor's are not, otherwise)


NODE_POLL_S = 0.05   # a node process asks whether to stop this often (`run`)


def make_executor(context=None, *, message_info: bool = False):
    """The executor of every node and test: rclpy's EventsExecutor (module docstring).

    ``message_info``: for a node whose callbacks take the message info (the recorder reads
    the middleware's receive time from it), which the EventsExecutor of this rclpy cannot
    call ("null argument to internal routine"): a SingleThreadedExecutor. The recorder is off
    the control loop's path, so its executor costs the loop nothing."""
    if message_info:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def spin_while(executor, keep_going, *, timeout_s: float = float("inf"),
               poll_s: float | None = None) -> bool:
    """Spin ``executor`` while ``keep_going()`` is true and its context is ok, at most
    ``timeout_s`` wall seconds; True if ``keep_going()`` turned false. ``keep_going`` is asked
    after every event, or, with ``poll_s``, every ``poll_s`` seconds (module docstring)."""
    deadline = time.monotonic() + timeout_s
    context = executor.context if hasattr(executor, "context") else None
    while keep_going():
        if context is not None and not context.ok():
            return False
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        if not poll_s:
            executor.spin_once(timeout_sec=min(SPIN_TIMEOUT_S, remaining))
        else:
            # a future of each chunk's own, never done: every call adds a done callback to
            # the future it is given, and one future kept for the whole spin grew by two
            # callbacks a chunk under the SingleThreadedExecutor (issue 25: the recorder grew
            # 7 kB/s in a soak)
            executor.spin_until_future_complete(Future(), timeout_sec=min(poll_s, remaining))
    return True


def steady_timer(node: Node, period_s: float, callback):
    """A timer on the steady (wall) clock: diagnostics keep coming while the simulation is
    paused and whatever the sim clock does (issue 11)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
