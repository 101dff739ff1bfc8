"""sim_node's run policy, pure so it is tested without ROS or a wall clock (STYLE.md 17).

`TickPacer` is the protocol's tick schedule, `tick_period_s` its period for a configuration,
`StartHold` the hold of t = 0 for the recorder, `RealTimeFactorMeter` the measured pace of the
run and `sim_status` what /diagnostics says of the simulation core. The shell (sim_node) feeds
them its steady clock (``time.monotonic``) and what the ROS graph shows, and acts on what they
answer; `Stepping` (simulation.py) is the lock-step / free-run protocol they pace.
"""
from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence

import numpy as np

from tripod_msgs_py.conversions import DIAG_ERROR, DIAG_OK, DIAG_WARN

RTF_WINDOW_S = 2.0  # wall seconds over which the real-time factor is measured
LOCK_STEP_TICK_S = 0.01  # lock-step: the re-send and timeout checks at least this often


def tick_period_s(*, lock_step: bool, lock_step_resend_s: float, real_time_factor: float,
                  control_period_s: float) -> float:
    """The wall time between protocol ticks: lock-step, often enough to re-send on time (a
    quarter of ``lock_step_resend_s``, at most LOCK_STEP_TICK_S); a free run at real-time
    factor r, control period / r (0, every call: as fast as possible)."""
    if lock_step:
        return min(LOCK_STEP_TICK_S, lock_step_resend_s / 4)
    return control_period_s / real_time_factor if real_time_factor > 0 else 0.0


class TickPacer:
    """The protocol's tick schedule (DESIGN.md section 5): a tick every ``period_s`` of the
    caller's steady clock from ``start_s``.

    `due(now_s)` is asked by the timer and by every command (sim_node); it says whether to
    tick now and moves the schedule: the ticks keep their period whoever asks, one at a time
    (a late one moves the schedule, no burst of catch-up ticks follows; a call up to a quarter
    period early still ticks, so a timer firing slightly early loses no period). A free run
    at real_time_factor r ticks every control period / r: it never runs ahead of r.
    """

    EARLY_SHARE = 0.25  # of a period: a call this early still ticks

    def __init__(self, period_s: float, start_s: float):
        if not (math.isfinite(period_s) and period_s >= 0):
            raise ValueError(f"tick period must be a finite number >= 0 s, got {period_s!r}")
        self.period_s = float(period_s)
        self.next_s = float(start_s)

    def due(self, now_s: float) -> bool:
        if now_s < self.next_s - self.EARLY_SHARE * self.period_s:
            return False
        self.next_s = max(self.next_s + self.period_s, now_s)
        return True


class Hold(enum.Enum):
    """What `StartHold.check` answers."""

    WAIT = "wait"        # keep t = 0: send nothing, step on no command
    START = "start"      # the recorder is there (or no hold): run
    EXPIRED = "expired"  # the wait is over without it: run, and say so (answered once)


class StartHold:
    """t = 0 held for the recorder (SimConfig.start_wait_s, start_wait_nodes): a message
    nobody records would be missing from the recording.

    The run waits until /ground_truth/state has a matched subscriber (and, with ``nodes``,
    one from each of those nodes, in the simulator's namespace), at most ``wait_s`` of the
    caller's steady clock from ``now_s``; ``wait_s`` 0: no hold. Once it starts it never
    holds again (`active` False: the shell stops querying the graph).
    """

    def __init__(self, wait_s: float, nodes: Iterable[str] = (), *, now_s: float):
        self.nodes = frozenset(nodes)
        self.deadline_s = now_s + wait_s if wait_s > 0 else None

    @property
    def active(self) -> bool:
        return self.deadline_s is not None

    def check(self, now_s: float, subscribers: Iterable[str] | None) -> Hold:
        """``subscribers``: the node names of the truth's matched subscribers in this
        namespace (None: it has no matched subscriber at all)."""
        if self.deadline_s is None:
            return Hold.START
        if subscribers is None or not self.nodes <= set(subscribers):
            if now_s < self.deadline_s:
                return Hold.WAIT
            self.deadline_s = None
            return Hold.EXPIRED
        self.deadline_s = None
        return Hold.START


class RealTimeFactorMeter:
    """Sim seconds per wall second, measured over windows of at least ``window_s`` of the
    caller's steady clock (NaN until the first window is over): the value stays that of the
    last full window between measurements."""

    def __init__(self, now_s: float, *, window_s: float = RTF_WINDOW_S):
        self.window_s = window_s
        self._wall0_s, self._sim0_s, self.value = now_s, 0.0, math.nan

    def measure(self, now_s: float, sim_t_s: float) -> float:
        if now_s - self._wall0_s >= self.window_s:
            self.value = (sim_t_s - self._sim0_s) / (now_s - self._wall0_s)
            self._wall0_s, self._sim0_s = now_s, sim_t_s
        return self.value


def latency_percentiles_ms(latency_s: Sequence[float]) -> tuple[float, float]:
    """(p50, p99) of the command latencies in ms, rounded for /diagnostics; -1 each for none."""
    lat = np.array(latency_s) * 1e3
    if not lat.size:
        return -1.0, -1.0
    return (round(float(np.percentile(lat, 50)), 4), round(float(np.percentile(lat, 99)), 4))


def sim_status(sim, *, paused: bool, commands_received: int, rejected: int,
               real_time_factor: float, second_source: str = "") -> tuple[dict, int, str]:
    """What /diagnostics says of the simulation ``sim`` (a `Simulation`): (values, level,
    message). ``second_source``: the second publisher's description, "" if none; ``rejected``
    the commands rejected; ``real_time_factor`` NaN before a window is measured."""
    c, stepping, drives = sim.counters, sim.stepping, sim.drives
    overrun = not sim.cfg.lock_step and stepping.overrun(sim.cfg.overrun_late_share)
    p50, p99 = latency_percentiles_ms(stepping.latency_s)
    rtf = real_time_factor
    values = {
        "sim_time_s": round(sim.t_s, 6), "periods": c.periods, "paused": paused,
        "late_commands": c.late_commands, "lock_step_resends": c.lock_step_resends,
        "lock_step_timeouts": c.lock_step_timeouts,
        "periods_after_start": c.periods_after_start, "late_after_start": c.late_after_start,
        "command_timeouts": drives.command_timeouts,  # the drives' holds
        "drive_hold": drives.holding, "drive_hold_s": round(drives.hold_s, 6),
        "rejected_commands": rejected, "rejected_messages": rejected,
        "commands_received": commands_received,
        "real_time_factor": round(rtf, 4) if rtf == rtf else -1.0,  # NaN before a window
        "late_share": round(stepping.late_share, 4), "overrun": overrun,
        "latency_p50_ms": p50, "latency_p99_ms": p99, "diverged": sim.diverged or "no",
        "diverged_at_s": round(sim.diverged_at_s, 6) if sim.diverged else -1.0,
    }
    level = DIAG_ERROR if sim.diverged or second_source else \
        DIAG_WARN if overrun or drives.holding else DIAG_OK
    message = ("plant diverged" if sim.diverged else second_source if second_source else
               "cannot keep the real-time factor" if overrun else
               "no fresh command: the drives hold the stance" if drives.holding else "")
    return values, level, message
