"""Plausibility of incoming stamps and clocks (DESIGN.md section 8): pure, so the rules are
tested without ROS.

A node takes a message's stamp only if it is not older than the newest stamp it accepted on
that stream and not more than ``max_future_s`` ahead of its reference time (the newer of that
stamp and the node's simulation clock, when it has one). A stamp from the far future would
otherwise make the estimator predict over the whole gap, and lock every later message out as
"from the past". Which /clock a node takes is `ClockGuard`'s rule.
"""
from __future__ import annotations

import math

from tripod_common.errors import MessageError

NS_PER_S = 1_000_000_000


def ns_to_s(ns: int) -> float:
    """Float seconds of integer nanoseconds, with exactly the arithmetic of a message stamp
    (sec + 1e-9 nanosec), so a time that crossed a message is the same float as one that did
    not (the closed loop and the nodes agree bit for bit)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return sec + 1e-9 * nanosec


# After the sim clock jumps back (a simulator reset), samples from before the reset may still
# be in flight, stamped ahead of the new clock: until a node has taken its first sample of the
# new run, a stamp may lead its clock by at most this (5 periods at 500 Hz).
RESET_MAX_LEAD_S = 0.01


def check_stamp_order(t_s: float, *, last_s: float | None, now_s: float | None,
                      max_future_s: float, allow_equal: bool = True) -> None:
    """Raise MessageError ("stamp") unless ``last_s <= t_s <= max(last_s, now_s) + max_future_s``.

    ``last_s``: newest accepted stamp of the stream (None: none yet); ``now_s``: the node's
    simulation time (None: no clock). With neither, any stamp is accepted. Seconds.
    """
    if not (math.isfinite(max_future_s) and max_future_s >= 0):
        raise ValueError(f"max_future_s must be a finite number >= 0, got {max_future_s!r}")
    if last_s is not None and (t_s < last_s or (not allow_equal and t_s == last_s)):
        raise MessageError("stamp", f"stamp {t_s:.6f} s is older than the last accepted one "
                           f"({last_s:.6f} s)", field="header.stamp")
    ref = now_s if last_s is None else last_s if now_s is None else max(last_s, now_s)
    if ref is not None and t_s - ref > max_future_s:
        raise MessageError("stamp", f"stamp {t_s:.6f} s is {t_s - ref:.3f} s ahead of "
                           f"{ref:.6f} s (limit {max_future_s} s)", field="header.stamp")



# Sim seconds per wall second that no simulation of this robot reaches (the bare plant steps
# at a few times real time, bench/pipeline.py): how far the clock may have moved on while a
# node was held up.
MAX_SIM_SPEED = 100.0


class ClockGuard:
    """Which /clock a node takes (DESIGN.md section 8: only the simulator resets a run).

    - The first clock is taken as it comes (a node may join a running simulation).
    - A clock ahead of the last one taken by more than ``max_jump_s`` plus what the simulator
      could have run since (`MAX_SIM_SPEED` x the wall time since that clock) is refused: a
      clock from the far future would move the node's time there, while a node that was
      held up (descheduled, or its /clock queue lost a stretch) follows the simulator again
      instead of refusing every later clock.
    - A clock going back is a reset only when the simulator has announced a run newer than
      the one the node follows (`announce`, from /sim/run, before the simulator's clock
      goes back), and then once: a valid past /clock from anyone else (a player, a stale or
      second publisher) is refused and changes nothing.

    Runs are named by the wall time (ns) they started at; the first announced is the run the
    node joined. Times in seconds; ``wall_s`` the caller's monotonic clock.
    """

    def __init__(self, max_jump_s: float, *, max_speed: float = MAX_SIM_SPEED):
        if not (math.isfinite(max_jump_s) and max_jump_s >= 0):
            raise ValueError(f"max_jump_s must be a finite number >= 0, got {max_jump_s!r}")
        self.max_jump_s = max_jump_s
        self.max_speed = max_speed
        self.last_s: float | None = None  # newest clock taken
        self._last_wall_s = 0.0
        self.run_ns: int | None = None        # the run the node follows
        self.announced_ns: int | None = None  # the newest run the simulator announced
        self.resets = 0

    def announce(self, run_ns: int) -> None:
        """The simulator announced the run that started at wall time ``run_ns``."""
        if self.announced_ns is None or run_ns > self.announced_ns:
            self.announced_ns = run_ns
        if self.run_ns is None:
            self.run_ns = run_ns  # the run the node joined: no reset to wait for

    def take(self, t_s: float, wall_s: float) -> bool:
        """Take the valid clock ``t_s``: True if it starts a new run (a reset), False if it
        continues this one; MessageError ("stamp") if it is refused."""
        reset = False
        if self.last_s is not None:
            lead_s = t_s - self.last_s
            held_s = max(0.0, wall_s - self._last_wall_s)
            limit_s = self.max_jump_s + self.max_speed * held_s
            if lead_s > limit_s:
                raise MessageError("stamp", f"clock {t_s:.6f} s jumps {lead_s:.3f} s ahead of "
                                   f"{self.last_s:.6f} s (limit {limit_s:.3f} s after "
                                   f"{held_s:.3f} s)")
            if lead_s < 0:
                if self.announced_ns is None or self.run_ns is None or \
                        self.announced_ns <= self.run_ns:
                    raise MessageError("stamp", f"clock {t_s:.6f} s goes back from "
                                       f"{self.last_s:.6f} s, and the simulator announced no "
                                       "new run: not a reset")
                self.run_ns = self.announced_ns
                self.resets += 1
                reset = True
        self.last_s, self._last_wall_s = t_s, wall_s
        return reset
