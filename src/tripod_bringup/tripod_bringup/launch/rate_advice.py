"""What real-time factor a machine sustains, and which one to ask of it (issue 24, section 3).

Pure: the simulator's counts and latencies in, a verdict out. A free run keeps its factor F
when every command answers its measurement within the period's wall time, period / F; the
simulator counts the periods stepped without one (``late_commands``) and keeps the command
latencies (measurement sent to command received, wall ms) of the last periods. The
recommendation is the largest factor of `FACTOR_LADDER`, at most the asked one, whose period in
wall time leaves `LATENCY_MARGIN` over the 99th percentile latency (the latency was measured
at the asked factor, and a slower run loads the machine less, so it errs on the safe side), or
0 when not even `MIN_FACTOR` would: run that machine in lock-step.
`tripod-launch --real-time-factor auto` probes the factors this recommends (`next_probe`).
"""
from __future__ import annotations

from dataclasses import dataclass

LATE_LIMIT = 0.01        # a run holds its factor with fewer late periods than this (issue 24)
LATENCY_MARGIN = 1.5     # the period's wall time over the p99 latency a recommendation leaves
SUSTAIN_SHARE = 0.95     # and its simulator keeps at least this share of the factor
FACTOR_LADDER = (1.0, 0.75, 0.5, 0.35, 0.25, 0.15, 0.1, 0.05)  # what is recommended, fastest first
MIN_FACTOR = FACTOR_LADDER[-1]
START_S = 1.0  # sim s of a free run's start that its verdict leaves out (the simulator's
#                START_PERIODS at 500 Hz)


@dataclass(frozen=True)
class RateAdvice:
    """One free run's verdict: the factor asked and sustained (sim s per wall s), the share of
    its periods stepped without their command, the command latency p99 (wall ms; < 0
    unknown), and the factor recommended on this machine, with why."""

    asked: float
    sustained: float
    late_share: float
    latency_p99_ms: float
    recommended: float
    reason: str

    @property
    def holds(self) -> bool:
        return self.recommended >= self.asked

    def line(self) -> str:
        said = f"{self.recommended:g}" if self.recommended else "none, run in lock-step"
        return (f"real-time factor: asked {self.asked:g}, sustained {self.sustained:.3f}, "
                f"{100 * self.late_share:.2f} % of the periods late; recommended {said} "
                f"({self.reason})")


def ladder_below(factor: float, limit: float) -> float:
    """The largest factor of `FACTOR_LADDER` under ``factor`` and at most ``limit``; 0 if none."""
    return next((f for f in FACTOR_LADDER if f < factor and f <= limit), 0.0)


def advise(asked: float, sustained: float, periods: int, late_commands: int,
           latency_p99_ms: float, period_s: float) -> RateAdvice:
    """The verdict on a free run at ``asked`` x real time (> 0) of ``periods`` control
    periods of ``period_s``, ``late_commands`` of them stepped without their command, the
    simulator's rate ``sustained`` (sim s per wall s; NaN unknown)."""
    if not asked > 0:
        raise ValueError(f"asked: a paced free run's factor must be > 0, got {asked}")
    if periods < 0 or not 0 <= late_commands <= max(periods, 0):
        raise ValueError(f"late_commands must be in 0..periods ({periods}), got {late_commands}")
    late = late_commands / periods if periods else 0.0
    wall_period_ms = 1e3 * period_s / asked
    if latency_p99_ms < 0:  # no command answered: nothing to extrapolate from
        return RateAdvice(asked, sustained, late, latency_p99_ms, MIN_FACTOR,
                          "no command latency measured")
    by_latency = 1e3 * period_s / (LATENCY_MARGIN * latency_p99_ms) if latency_p99_ms else asked
    kept = not sustained < SUSTAIN_SHARE * asked  # (NaN: not measured, not held against it)
    if late < LATE_LIMIT and latency_p99_ms <= wall_period_ms and kept:
        return RateAdvice(asked, sustained, late, latency_p99_ms, asked,
                          f"under {100 * LATE_LIMIT:g} % late, command latency p99 "
                          f"{latency_p99_ms:.2f} ms within the {wall_period_ms:.2f} ms period")
    recommended = ladder_below(asked, by_latency if kept else min(by_latency, sustained))
    why = f"command latency p99 {latency_p99_ms:.2f} ms"
    if late >= LATE_LIMIT:
        why = f"{100 * late:.1f} % late, {why}"
    if not kept:
        why = f"the simulator kept only {sustained:.3f}x, {why}"
    return RateAdvice(asked, sustained, late, latency_p99_ms, recommended,
                      f"{why}: a period of {1e3 * period_s / recommended:.2f} ms wall leaves "
                      f"{LATENCY_MARGIN:g}x over it" if recommended else
                      f"{why}: not even {MIN_FACTOR:g}x leaves {LATENCY_MARGIN:g}x over it")


def next_probe(advice: RateAdvice) -> float | None:
    """The factor `--real-time-factor auto` tries after a probe run gave ``advice``: None when
    the probe held its factor or nothing is left to try, else its recommendation (always below
    the probe's factor, so that a run of probes ends)."""
    return None if advice.holds or not advice.recommended else advice.recommended
