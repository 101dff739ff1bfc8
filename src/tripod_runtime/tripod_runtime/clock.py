"""The sim clock guard of a node: every /clock through one `ClockGuard` before rclpy's
TimeSource sees it (DESIGN.md section 8).
"""
from __future__ import annotations

import time

from rclpy.node import Node

from tripod_common.errors import MessageError
from tripod_common.stamps import ClockGuard
from tripod_msgs_py import topics
from tripod_runtime.counters import Rejections


def guard_sim_clock(node: Node, rejections: Rejections, *, max_jump_s: float,
                    on_clock=None, on_reset=None) -> ClockGuard:
    """Validate /clock before rclpy's TimeSource sees it (DESIGN.md section 8).

    With ``use_sim_time`` the TimeSource subscribes to /clock itself; a stamp with a negative
    ``sec`` or ``nanosec >= 1e9`` raises inside its callback and would end the node's spin,
    a clock from the far future would move the node's time there, and a valid clock from the
    past, published by anyone, would take the node's time back. Wrap that subscription's
    callback (and any other /clock subscription the node made before) so that every clock
    goes through one `ClockGuard`: what it refuses is counted (once) and never reaches the
    TimeSource. A clock going back is a reset only after the simulator announced a new run
    on /sim/run (subscribed here); then ``on_reset()`` runs, after the TimeSource took the
    clock. ``on_clock(t_s)`` runs after each clock taken (a node's watchdog). The wrapping is
    redone after every parameter change, so a /clock subscription that ``use_sim_time``
    switched on at run time is guarded too.
    """
    from sensor_msgs.msg import TimeReference

    from tripod_msgs_py import qos
    from tripod_msgs_py.conversions import clock_from_msg, run_start_from_msg
    from tripod_msgs_py.topics import CLOCK, SIM_RUN

    guard = ClockGuard(max_jump_s)

    def on_run(msg) -> None:
        try:
            guard.announce(run_start_from_msg(msg))
        except MessageError as exc:
            rejections.reject(SIM_RUN, exc)

    node.create_subscription(TimeReference, topics.node_topic(SIM_RUN), on_run, qos.RUN_QOS)

    def guarded(inner):
        def callback(msg) -> None:
            try:
                t_s = clock_from_msg(msg)
                reset = guard.take(t_s, time.monotonic())
            except MessageError as exc:
                return rejections.reject(CLOCK, exc)
            inner(msg)
            if reset and on_reset is not None:
                on_reset()
            if on_clock is not None:
                on_clock(t_s)
        callback.tripod_guarded = True
        return callback

    clock = node.resolve_topic_name(CLOCK)  # the TimeSource's: under the node's namespace

    def wrap(*_) -> None:
        for sub in node.subscriptions:
            if sub.topic_name == clock and not getattr(sub.callback, "tripod_guarded", False):
                sub.callback = guarded(sub.callback)

    wrap()
    node.add_post_set_parameters_callback(wrap)
    return guard
