"""What estimator_node says of its stream and its filter on /diagnostics, pure (no rclpy)."""
from __future__ import annotations

from tripod_estimator.estimator import Estimator
from tripod_estimator.stream import SensorStream
from tripod_msgs_py.conversions import DIAG_ERROR, DIAG_OK, DIAG_WARN

EVENTS = (("covariance_resets", "reset its covariance"),
          ("reinitializations", "re-initialized from the sensors"))


def estimator_status(stream: SensorStream, ukf: Estimator | None) -> tuple[dict, int, str]:
    """(values, level, message): the stream's counters, and the filter's (None: disabled,
    the raw pass-through); a warning while the estimate is inconsistent."""
    values = {"enabled": ukf is not None, "duplicate_samples": stream.duplicate_samples,
              "gap_restarts": stream.gap_restarts, "lagging_samples": stream.lagging_samples,
              "missing_periods": stream.missing_periods,
              **{f"late_{k}": v for k, v in stream.late_samples.items()}}
    if ukf is None:
        return values, DIAG_OK, ""
    s = ukf.status
    values.update(predictions=s.predictions, covariance_resets=s.covariance_resets,
                  gate_recoveries=s.gate_recoveries, process_failures=s.process_failures,
                  reinitializations=s.reinitializations, started_mid_run=s.started_mid_run,
                  inconsistent=s.inconsistent,
                  **{f"reinitializations_{k}": v for k, v in s.reinitializations_by_cause.items()},
                  implausible_states=s.implausible_states,
                  nis_mean=s.nis_mean if s.nis_mean == s.nis_mean else -1.0,
                  non_finite_measurements=s.non_finite_measurements,
                  cholesky_jitter=s.cholesky_jitter, cholesky_clipped=s.cholesky_clipped,
                  predictions_ahead=s.predictions_ahead,
                  predictions_ahead_missed=s.predictions_ahead_missed,
                  predictions_ahead_unused=s.predictions_ahead_unused,
                  late_periods=stream.late_periods,
                  **{f"gated_{k}": v for k, v in s.gated.items()},
                  **{f"updates_{k}": v for k, v in s.updates.items()})
    if s.inconsistent:
        return values, DIAG_WARN, f"estimate inconsistent: {s.last_event}"
    return values, DIAG_OK, ""


def node_status(stream: SensorStream, ukf: Estimator | None, shell_counters: dict, *,
                second_source: str = "") -> tuple[dict, int, str, float]:
    """(values, level, message, stamp_s) of estimator_node's /diagnostics: `estimator_status`
    with the shell's ``shell_counters`` after it; ERROR when ``second_source`` names a second
    publisher of an input (issue 18); stamped at the last step (0 before any)."""
    values, level, message = estimator_status(stream, ukf)
    values.update(shell_counters)
    if second_source:
        level, message = DIAG_ERROR, second_source
    return values, level, message, stream.t_s if stream.t_s is not None else 0.0


class EventCounts:
    """The filter's recoveries (`EVENTS`) since they were last said: `news` gives
    [(what, count so far, last event)] for each that grew, once."""

    def __init__(self):
        self._said = {key: 0 for key, _ in EVENTS}

    def news(self, ukf: Estimator) -> list[tuple[str, int, str]]:
        s, out = ukf.status, []
        for key, what in EVENTS:
            n = getattr(s, key)
            if n > self._said[key]:
                self._said[key] = n
                out.append((what, n, s.last_event))
        return out
