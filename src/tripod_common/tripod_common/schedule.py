"""When a stream at a fixed rate of simulation time is due (sensors, markers).

Pure. The decision is made from the sim time of the sample being published, never from the
wall clock: lock-step runs are not paced by the wall clock, and a recording stays the same
whatever the machine's speed.
"""
from __future__ import annotations

import math

SLACK_S = 5e-7  # absorbs the float sum of 1 ms physics steps (stamps are ms multiples)


class RateSchedule:
    """Due at the first stamp at or after each k / ``rate_hz`` (k = 0, 1, ...; the first at
    t = 0); several periods skipped at once give one sample, not a burst. A stamp before the
    last due one (a simulator reset sends time back to 0) starts the schedule over.
    ``rate_hz`` 0 is never due.
    """

    def __init__(self, rate_hz: float):
        if isinstance(rate_hz, bool) or not (isinstance(rate_hz, (int, float))
                                             and math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"rate_hz must be a finite number >= 0 (0: never), got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz if self.rate_hz > 0 else math.inf
        self._next_k = 0
        self._last_due_s = -math.inf

    def due(self, t_s: float) -> bool:
        if self.rate_hz == 0:
            return False
        if t_s + SLACK_S < self._last_due_s:  # time went back: a new run
            self._next_k = 0
        if t_s + SLACK_S >= self._next_k * self.period_s:
            self._next_k = int(math.floor((t_s + SLACK_S) / self.period_s)) + 1
            self._last_due_s = t_s
            return True
        return False
