"""Sensor samples as they arrive, in the order the filter needs them (DESIGN.md sections 4, 5).

Pure (no rclpy): estimator_node converts messages and hands them here. /joint_states drives
the filter: each sample predicts over the periods since the last one with the effort it
carries (the torque applied during that period; made ahead by `command` when the commanded
torque was known before, and kept if it is the one applied), updates with the encoders, then
with the IMU and base pose samples of stamps up to its own, which wait here until then. A
repeated /joint_states stamp (the simulator re-sends while the pipeline starts) filters
nothing: the caller answers with its last estimate. After a simulator reset (the node sees its
sim clock jump back) ``restart()`` starts over from the stance.

When the loop is late (issue 24) the filter is not: as robot_localization does, it predicts
over what is missing and processes what arrives, so that lateness costs answers time, never
the filter its consistency.

- Every /joint_states sample is filtered and answered, also one far behind the clock (more
  than ``max_lag_s``: a backlog after a stall; counted in ``lagging_samples``): its effort is
  the torque of its period, which no later sample tells, and its IMU and pose samples are
  used at their own time. Working through a backlog costs a few tenths of a millisecond a
  sample; skipping samples lost their torques (the gap was predicted with a later torque:
  gated updates) and, beyond MAX_GAP_PERIODS, re-initialized a filter that had nothing wrong.
- Samples that never arrive (a reader queue that overflowed while the node was held up) are
  predicted over with the torque of the next one that does (what the plant's zero-order hold
  most likely applied); the next encoder sample the gate rejects is then the prediction's
  error, taken at once with P inflated and kept out of the consistency monitor
  (`Estimator.predict`'s ``assumed``). Only a silence longer than MAX_GAP_PERIODS (an
  estimator that was stopped: over a longer one a torque assumed for all of it takes the
  prediction where no robot is) starts the filter over from the sensors (``gap_restarts``,
  ``reinitializations_gap``).
- An IMU or pose sample arriving after the step of its stamp is used at the next step; one
  older than the last step is late: dropped and counted (``late_samples``), not a bad message
  (up to LATE_MAX_S older; beyond, a stamp from the past: rejected).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripod_common.stamps import RESET_MAX_LEAD_S, check_stamp_order
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.passthrough import RawStateAssembler
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_scenario.sensors import SENSORS, WAITING
from tripod_scenario.terrain import start_configuration

STEPPING = SENSORS[-1].name  # the sensor whose sample steps the filter (the encoders)
STAMP_EPS_S = 1e-7         # stamps closer than this are the same sample
STAMP_MAX_FUTURE_S = 0.5   # sim s a stamp may lead the clock or the last step (250 periods)
LATE_MAX_S = 0.05          # sim s an IMU or pose sample may trail the last step and be late
#                            (dropped, counted) rather than from the past (rejected): the
#                            executor may hand a node's queues over in any order after a stall
PENDING_MAX = 4            # IMU / base pose samples kept waiting (a flood keeps the newest)
MAX_GAP_PERIODS = 50       # periods without a sample predicted across (0.1 s at 500 Hz,
#                            under the torque of the next one); a longer silence (an estimator
#                            that was stopped, not one held up: its reader queue keeps the last
#                            10 samples, so 0.12 s held up) starts the filter over instead
HELD_PERIODS = 500         # after a period whose command came too late, predict the held torque
#                            too for this many steps (1 s at 500 Hz; `predict_held`)


@dataclass(frozen=True)
class Estimate:
    """t_s; q, qd [18]; pose_cov, twist_cov [6x6] of the base pose and of (ṗ_b, d rpy/dt),
    or None (the raw pass-through has no covariance)."""

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    pose_cov: np.ndarray | None = None
    twist_cov: np.ndarray | None = None


class SensorStream:
    """Feeds ``ukf`` (or, when None, the raw pass-through ``raw``) from arriving samples.

    Every method raises tripod_common.errors.MessageError ("stamp") for a sample more than
    STAMP_MAX_FUTURE_S ahead of the last step or of ``now_s`` (the node's sim clock, None
    without one), and for an encoder sample older than the last step; an IMU or pose sample
    older than the last step is late (dropped and counted) up to LATE_MAX_S behind it.
    """

    def __init__(self, ukf: Estimator | None, q0, *, control_period_s: float,
                 max_lag_s: float = 0.0):
        self.ukf = ukf
        self.q0 = np.array(q0, dtype=np.float64)
        self.control_period_s = control_period_s
        self.max_lag_s = float(max_lag_s)
        self.restarts = 0
        self.lagging_samples = 0  # /joint_states samples further than max_lag_s behind now_s
        #                           (filtered and answered all the same)
        self.late_samples = dict.fromkeys(WAITING, 0)  # older than the last step: dropped
        self.duplicate_samples = 0  # IMU / pose samples dropped as copies (`admits`)
        self.missing_periods = 0  # periods predicted over without their sample
        self.gap_restarts = 0  # silences longer than MAX_GAP_PERIODS (started over)
        self.late_periods = 0  # steps whose applied torque was not the command answering the
        #                        step before (free run: its command came after the tick)
        self._start()

    @classmethod
    def for_node(cls, cfg: EstimatorConfig, scenario: ScenarioConfig, sensors: SensorSpec
                 ) -> tuple[SensorStream, RobotModel]:
        """estimator_node's stream and its nominal robot: the UKF (None when ``cfg.enabled``
        is false: the raw pass-through) on the scenario's nominal model, from where the robot
        stands at start (issue 28), its R from ``sensors`` (issue 19)."""
        robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        q0 = start_configuration(robot, scenario)
        ukf = Estimator(robot, cfg, sensors, control_period_s=scenario.control_period_s,
                        q0=q0) if cfg.enabled else None
        return cls(ukf, q0, control_period_s=scenario.control_period_s,
                   max_lag_s=cfg.max_lag_s), robot

    def restart(self) -> None:
        """The simulation went back to t = 0: forget everything, start from the stance."""
        self.restarts += 1
        self._start()
        self._after_reset = True

    def _reinitialize(self) -> None:
        if self.ukf is not None:
            self.ukf.initialize(self.q0, np.zeros_like(self.q0))
        self.raw = RawStateAssembler(self.q0)

    def _start(self) -> None:
        self._reinitialize()
        self._first = None  # {sensor: [z]} used by the first step, while it is the last
        self.pending = {name: [] for name in WAITING}  # (the registry's waiting sensors)
        self._used = dict.fromkeys(WAITING, -1.0)  # stamp of the newest sample used
        self.t_s: float | None = None  # stamp of the last step
        self._forget_commands()
        self._after_reset = False

    def _forget_commands(self) -> None:
        self._predicted_ahead_for: float | None = None  # the step a command was taken for
        self._commanded: tuple[float, bytes] | None = None  # (its stamp, its torque's bytes)
        self._previous_t_s: float | None = None  # the step before the last
        self._held: tuple[float, str] | None = None  # (step, "effort" | "late") last predicted
        self._effort: np.ndarray | None = None  # the last step's applied torque
        self.held_left = 0  # steps `predict_held` still predicts the held torque for

    def _admit(self, t_s: float, now_s: float | None, *, last_s: float | None = None) -> None:
        lead = RESET_MAX_LEAD_S if self._after_reset else STAMP_MAX_FUTURE_S
        if last_s is None and self.t_s is not None:
            last_s = self.t_s - STAMP_EPS_S
        check_stamp_order(t_s, last_s=last_s, now_s=now_s, max_future_s=lead)

    def admits(self, sensor: str, t_s: float, *, now_s: float | None = None) -> bool:
        """Whether a sample of ``sensor`` (its name in the registry: "encoders", "imu",
        "base_pose") stamped t_s can be used, judged from its stamp alone (before it is
        decoded: issue 11). Raises MessageError ("stamp") as `take`; False for an IMU or pose
        sample whose stamp one already waiting or already used has (a sensor gives one sample
        per instant: a copy, a re-sent one included, is dropped and counted in
        ``duplicate_samples``), and for one older than the last step (late: counted in
        ``late_samples``; the filter is past its time). An encoder sample, however far behind
        the clock, is always used (see the module docstring)."""
        if sensor == STEPPING:
            self._admit(t_s, now_s)
            return True
        if self.t_s is not None and t_s < self.t_s - STAMP_EPS_S:
            # too late for its step: dropped, unless older than any sample of this run could
            # be (then a stamp from the past: rejected, as a stamp from the future is)
            self._admit(t_s, now_s, last_s=self.t_s - LATE_MAX_S)
            if t_s >= self._used[sensor] + STAMP_EPS_S:
                self.late_samples[sensor] += 1
            else:  # a copy of one used already
                self.duplicate_samples += 1
            return False
        self._admit(t_s, now_s)
        if t_s < self._used[sensor] + STAMP_EPS_S or \
                any(abs(ts - t_s) < STAMP_EPS_S for ts, _ in self.pending[sensor]):
            self.duplicate_samples += 1  # used already (a re-sent sample) or waiting
            return False
        return True

    def take(self, sensor: str, t_s: float, z, *, now_s: float | None = None) -> bool:
        """Keep an IMU [10] or base pose [7] sample for the step of its stamp; False (and
        nothing kept) for a copy (`admits`)."""
        if not self.admits(sensor, t_s, now_s=now_s):
            return False
        pending = self.pending[sensor]
        pending.append((t_s, np.asarray(z, dtype=np.float64)))
        del pending[:-PENDING_MAX]
        return True

    def command(self, t_s: float, tau) -> bool:
        """The torque tau [12] commanded in answer to the last step (stamped with its stamp
        t_s): the filter predicts the coming period with it now (`Estimator.predict_ahead`),
        and the next `joints` keeps that prediction if the plant applied this torque. False,
        and nothing done, for another stamp (an old or a safe-hold command), before the
        first step and in the raw pass-through, and for any command after the first of a
        step (a re-sent answer, or another publisher's: one prediction a step at most, so a
        flood of commands costs no filter work; a wrong one is undone when /joint_states
        tells the torque applied). A command answering the step before the last, arriving
        after it (too late for its period), is the torque the plant holds if the next command
        is late too: while `predict_held` is on, that is predicted (once a step)."""
        if self.ukf is None or self.t_s is None:
            return False
        if self._answers(t_s, self._previous_t_s):
            if not self._wants_held(t_s):
                return False
            self._held = (self.t_s, "late")
            self.ukf.predict_ahead(tau, "held")
            return True
        if not self.answers_last_step(t_s) or self._predicted_ahead_for == self.t_s:
            return False
        self._predicted_ahead_for = self.t_s
        tau = np.asarray(tau, dtype=np.float64)
        self._commanded = (self.t_s, tau.tobytes())
        self.ukf.predict_ahead(tau)
        return True

    def predict_held(self) -> bool:
        """After a step's estimate is out (the filter is idle until the command comes): while
        periods come too late (`late_periods`, in the last HELD_PERIODS steps), predict the
        coming period also with the torque the plant holds when the command answering this
        step misses its period, the last one applied, so that such a period costs no
        prediction after its measurement (a late period would otherwise make the next one
        late: free run, issue 10). False, and nothing done, otherwise."""
        if self.ukf is None or self.t_s is None or self.held_left <= 0 or \
                self._effort is None or self._held is not None and self._held[0] == self.t_s:
            return False
        self._held = (self.t_s, "effort")
        self.ukf.predict_ahead(self._effort, "held")
        return True

    @staticmethod
    def _answers(t_s: float, step_s: float | None) -> bool:
        return step_s is not None and abs(t_s - step_s) < STAMP_EPS_S

    def _follow_commands(self, effort) -> None:
        """Before a step's prediction: was its applied torque the command answering the step
        before? A step without (commands are followed, `command`, and none came or another
        torque was applied) turns `predict_held` on for HELD_PERIODS steps."""
        effort = np.asarray(effort, dtype=np.float64)
        if self._commanded is not None:
            on_time = self._commanded == (self.t_s, effort.tobytes())
            if not on_time:
                self.late_periods += 1
                self.held_left = HELD_PERIODS
            elif self.held_left > 0:
                self.held_left -= 1
        self._effort = effort.copy()

    def answers_last_step(self, t_s: float) -> bool:
        """Whether a command stamped t_s is one `command` uses (judged before decoding it)."""
        return self.ukf is not None and self._answers(t_s, self.t_s)

    def wants_command(self, t_s: float) -> bool:
        """Whether `command` would use a command stamped t_s (judged before decoding it)."""
        return self.ukf is not None and (self.answers_last_step(t_s) or self._wants_held(t_s))

    def _wants_held(self, t_s: float) -> bool:
        """A late command answering the step before the last, while `predict_held` is on and
        none was predicted for this step yet."""
        return self.held_left > 0 and self._answers(t_s, self._previous_t_s) and \
            self._held != (self.t_s, "late")

    def joints(self, t_s: float, z_enc, effort, *, now_s: float | None = None) -> Estimate | None:
        """One filter step on encoders z_enc [24] and the applied effort [12]; None for a
        re-sent stamp (nothing filtered)."""
        self._admit(t_s, now_s)
        due = {k: [z for ts, z in v if ts <= t_s + STAMP_EPS_S] for k, v in self.pending.items()}
        if self.t_s is not None and abs(t_s - self.t_s) < STAMP_EPS_S:
            if self._first is None or not any(due.values()):
                return None
            # The first sample again (the simulator re-sends it until the pipeline answers),
            # now with IMU or pose samples of its stamp that were not there the first time (a
            # subscription matched late): the first step is redone with all of them, so that
            # where the filter starts does not depend on discovery.
            due = {k: self._first[k] + due[k] for k in due}
            self._reinitialize()
            self.t_s = None
            self._forget_commands()
        for k, v in self.pending.items():
            self._used[k] = max([self._used[k]] + [ts for ts, _ in v if ts <= t_s + STAMP_EPS_S])
        self.pending = {k: [(ts, z) for ts, z in v if ts > t_s + STAMP_EPS_S]
                        for k, v in self.pending.items()}
        if self.max_lag_s > 0 and now_s is not None and t_s < now_s - self.max_lag_s:
            self.lagging_samples += 1  # (filtered and answered all the same)
        if self.ukf is None:
            self.raw.update_encoders(z_enc)
            for name in WAITING:  # (each sensor's newest: update_<name>)
                for z in due[name][-1:]:
                    getattr(self.raw, f"update_{name}")(z)
            estimate = Estimate(t_s, self.raw.q.copy(), self.raw.qd.copy())
        else:
            periods = 1 if self.t_s is None else \
                max(1, round((t_s - self.t_s) / self.control_period_s))
            if self.t_s is None and t_s > 0.5 * self.control_period_s:
                # the first sample of a run under way (a restarted estimator, or one started
                # beside a running simulation): the robot stands where its encoders say on
                # its feet, not at the stance keyframe (issue 25: a respawned estimator that
                # filtered on from the keyframe was 71 mm off, and the robot fell)
                self.ukf.start_from(z_enc)
            elif self.t_s is not None and periods - 1 > MAX_GAP_PERIODS:
                self.gap_restarts += 1
                self.ukf.reinitialize_from(z_enc, f"no sample for {periods - 1} periods",
                                           cause="gap")
            elif self.t_s is not None:
                self._follow_commands(effort)
                # missing samples: their periods under this sample's torque (the plant's
                # zero-order hold held it, most likely; no sample tells otherwise), assumed
                self.missing_periods += periods - 1
                for _ in range(periods - 1):
                    self.ukf.predict(effort, assumed=True)
                self.ukf.predict(effort)
            self.ukf.update_encoders(z_enc)
            for name in WAITING:  # the registry's order (UPDATE_ORDER): update_<name>
                for z in due[name]:
                    getattr(self.ukf, f"update_{name}")(z)
            estimate = Estimate(t_s, self.ukf.q, self.ukf.qd, self.ukf.pose_covariance,
                                self.ukf.twist_covariance)
        self._first = due if self.t_s is None else None  # the samples of the first step
        self._previous_t_s, self.t_s = self.t_s, t_s
        self._after_reset = False
        return estimate
