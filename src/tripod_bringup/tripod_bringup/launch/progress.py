"""What tripod-launch shows while a run goes (sim time, real-time factor, the nodes'
diagnostics) and says at its end (the recording's account).
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock

from tripod_bringup.launch.restarts import Restarts, second_sources_but_ghosts
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

PROGRESS_PERIOD_S = 1.0


BAR_WIDTH = 30


# what the launcher itself looks at when a run ends: one producer each (topics.PRODUCERS)
WATCHED = (topics.CLOCK, topics.JOINT_STATES, topics.ESTIMATOR_STATE,
           topics.CONTROLLER_EFFORT_COMMANDS)


class Progress:
    """Follows /clock; prints sim time and real-time factor about once a second, keeps the
    simulator's latest /diagnostics for the summary at the end, and the first second source
    any node reports (issue 18) in ``conflict``."""

    def __init__(self, node, duration_s: float, quiet: bool, *, stop_on_second_source=True,
                 restarts: Restarts | None = None, pacing: tuple[float, float] | None = None):
        self.stop_on_second_source = stop_on_second_source
        self.pacing = pacing  # a paced free run's (factor, control period s), for `advice`
        self._last_clock_wall = None
        self._node = node
        self.restarts = restarts or Restarts()
        self.reported = ""  # --second-source report: the first one, said once, run goes on
        self.t_s = 0.0
        self._duration, self._quiet = duration_s, quiet
        self._wall0 = None
        self._last_print = 0.0
        self.sim_diagnostics: dict = {}
        self.conflict = ""
        node.create_subscription(Clock, topics.node_topic(topics.CLOCK), self._on_clock,
                                 qos.CLOCK_QOS)
        node.create_subscription(DiagnosticArray, topics.node_topic(topics.DIAGNOSTICS),
                                 self._on_diagnostics, qos.DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg) -> None:
        statuses = conv.counters_from_msg(msg)
        sim = statuses.get("tripod_sim")
        if sim is not None:
            self.sim_diagnostics = sim
        for name, values in statuses.items():
            if not self.conflict and values.get("source_conflicts", 0) and self._confirmed():
                found = f"{name} reports {values.get('source_conflict', '')}"
                if self.stop_on_second_source:
                    self.conflict = found
                elif not self.reported:
                    self.reported = found
                    print(f"[tripod-launch] warning: {found} (--second-source report: the run "
                          "goes on)", file=sys.stderr, flush=True)

    def _confirmed(self) -> bool:
        """After a restart (--respawn) a node's report of a second source is checked against
        the launcher's own view of the graph, without the restarted nodes' killed processes
        (`second_sources_but_ghosts`): the nodes' counts of them stay in every later report.
        Without a restart, a report is taken as it comes."""
        if not self.restarts.counts:
            return True
        return bool(second_sources_but_ghosts(self._node, tuple(topics.PRODUCERS),
                                              self.restarts))

    def summary(self) -> str:
        """One line on the simulator's timing (issue 15: an overrun is said at the end)."""
        d = self.sim_diagnostics
        if not d:
            return ""
        periods = d.get("periods", 0)
        late = d.get("late_commands", 0)
        text = (f"[tripod-launch] simulator: {periods} periods, {late} late commands, "
                f"{d.get('lock_step_resends', 0)} re-sends, {d.get('lock_step_timeouts', 0)} "
                f"timeouts, latency p50 {d.get('latency_p50_ms', -1):.2f} ms")
        if d.get("command_timeouts", 0):  # issue 25: the drives' holds
            text += (f"; the drives held the stance {d['command_timeouts']} times "
                     f"({float(d.get('drive_hold_s', 0)):.3f} s) for want of a fresh command")
        if d.get("overrun") in (True, "true"):
            text += (f"; OVERRUN: {100 * float(d.get('late_share', 0)):.0f} % of the last "
                     f"periods stepped before their command arrived, real-time factor "
                     f"{d.get('real_time_factor', -1):.2f}")
        advice = self.advice()
        if advice is not None:  # issue 24: what the machine sustained, what to ask of it
            text += f"\n[tripod-launch] {advice.line()}"
        return text

    def _on_clock(self, msg) -> None:
        self.t_s = conv.clock_from_msg(msg)
        now = self._last_clock_wall = time.monotonic()
        if self._wall0 is None:
            self._wall0 = (now, self.t_s)
        if not self._quiet and now - self._last_print >= PROGRESS_PERIOD_S:
            self._last_print = now
            print(self.line(now), flush=True)

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        rtf = 0.0
        if self._wall0 is not None and now > self._wall0[0]:
            rtf = (self.t_s - self._wall0[1]) / (now - self._wall0[0])
        frac = min(1.0, self.t_s / self._duration)
        bar = "#" * round(BAR_WIDTH * frac) + "." * (BAR_WIDTH - round(BAR_WIDTH * frac))
        return f"[tripod-launch] [{bar}] {100 * frac:3.0f} %  t = {self.t_s:6.2f} / " \
               f"{self._duration:.2f} s, real-time factor {rtf:.2f}"

    @property
    def done(self) -> bool:
        return self.t_s >= self._duration - 1e-9

    def sustained_real_time_factor(self) -> float:
        """Sim seconds per wall second between the first and the last /clock seen (NaN
        before two)."""
        if self._wall0 is None or self._last_clock_wall <= self._wall0[0]:
            return math.nan
        return (self.t_s - self._wall0[1]) / (self._last_clock_wall - self._wall0[0])

    def advice(self):
        """A paced free run's `rate_advice.RateAdvice` from the simulator's last counts (its
        periods after the start, issue 24), None for other runs or without its counts."""
        d = self.sim_diagnostics
        if self.pacing is None or "periods_after_start" not in d:
            return None
        from tripod_bringup.launch.rate_advice import advise
        after = int(d["periods_after_start"])
        periods, late = (after, int(d["late_after_start"])) if after else \
            (int(d.get("periods", 0)), min(int(d.get("late_commands", 0)),
                                           int(d.get("periods", 0))))
        factor, period_s = self.pacing
        # the simulator's own rate over its last window, else the launcher's view of /clock
        # (which counts the start's hold at t = 0 against it)
        sustained = float(d.get("real_time_factor", -1.0))
        if not sustained > 0:
            sustained = self.sustained_real_time_factor()
        return advise(factor, sustained, periods, late, float(d.get("latency_p99_ms", -1.0)),
                      period_s)


def print_recording_account(opts, progress) -> None:
    """With --record: the recorder's own account of the file it closed (issue 24), checked
    against the simulator's own counts of what it published (its last /diagnostics), one line
    on stdout, on stderr when messages are missing (even with --quiet)."""
    if not getattr(opts, "record", None):
        return
    from tripod_bringup.recording.mcap_file import RecordingError, read_recorder_account
    try:
        account = read_recorder_account(opts.record)
    except RecordingError as exc:
        print(f"[tripod-launch] recording: {exc}", file=sys.stderr, flush=True)
        return
    published = {k[len("published "):]: int(v) for k, v in progress.sim_diagnostics.items()
                 if k.startswith("published ") and str(v).isdigit()}
    unseen = account.unaccounted(published)
    line = f"[tripod-launch] recording {opts.record}: {account.summary()}" + (
        "; by the simulator's counts, never received after the last one recorded: "
        + ", ".join(f"{t} {n}" for t, n in sorted(unseen.items())) if unseen else "")
    if account.whole and not unseen:
        if not opts.quiet:
            print(line, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)
