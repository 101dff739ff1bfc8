"""The simulator's core: plant, sensors, disturbance, command delay, zero-order hold, protocol.

Pure (no rclpy): `sim_node` only turns what this returns into messages (DESIGN.md sections 5
and 6), and `tripod_loop.closed_loop.ClosedLoop` drives the same object without ROS. One
``seed`` makes a run reproducible: the sensor noise generator is rebuilt from it at every
reset. Time is counted in whole control periods: the stamp of period k is exactly
k × control_period_ns, so the stamps a node receives and the times the closed loop uses are
the same floats.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from tripod_common.params import finite_positive
from tripod_common.stamps import check_stamp_order, ns_to_s
from tripod_description import NU, RobotModel
from tripod_scenario import DisturbanceSchedule, ScenarioConfig, SensorSpec
from tripod_scenario.terrain import plant_mjcf, plant_robot, start_configuration
from tripod_sim.drives import CommandWatchdog, DrivesConfig
from tripod_sim.plant import Plant
from tripod_sim.sensors import Measurements, SensorSuite

STARTUP_RESEND_S = 0.1  # wall time between re-sends until the first command arrives
STAMP_EPS_S = 1e-7      # a command answers the measurement of its stamp to within this
LATENCY_WINDOW = 5000   # latencies kept for the percentiles on /diagnostics
OVERRUN_WINDOW = 250    # free-run periods over which the late share is measured (0.5 s)
START_PERIODS = 500     # free-run periods of the start, left out of the *_after_start counts (1 s)


@dataclass(frozen=True)
class SimConfig:
    """sim_node parameters of its own (the scenario and the sensors come in their sections;
    the control period is the scenario's)."""

    seed: int = 0                     # all randomness of a run (sensor noise, biases)
    lock_step: bool = True            # advance only when the command answering the latest
    #                                   measurement arrived (reproducible runs)
    lock_step_resend_s: float = 0.05  # wall time without an answer before the measurement is
    #                                   sent again (a message lost in a flooded queue)
    lock_step_timeout_s: float = 1.0  # wall time to wait for the answer, then hold and warn
    real_time_factor: float = 1.0     # free run pacing; 0 runs as fast as possible
    overrun_late_share: float = 0.1   # free run: warn when more periods than this are late
    disturbance_enabled: bool = True  # the scenario's shock and load (off: same timing, zero)
    diagnostics_period_s: float = 1.0  # wall time between /diagnostics messages
    end_time_s: float = 0.0           # stop stepping at this sim time (0: run until stopped)
    start_wait_s: float = 0.0         # hold t = 0 (re-sending) until /ground_truth/state has a
    #                                   matched subscriber, the recorder, for at most this wall
    #                                   time (tripod-launch --record: a recording from t = 0)
    start_wait_nodes: tuple[str, ...] = ()  # ...a subscriber from each of these nodes (in
    #                                   the simulator's namespace), not any (empty: any;
    #                                   tripod-launch --record: recorder_node, so a viewer or
    #                                   probe that subscribed first does not start the run
    #                                   before the recorder; a test adds its own follower)

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("lock_step_resend_s", "lock_step_timeout_s", "diagnostics_period_s",
                     "overrun_late_share"):
            finite_positive(name, getattr(self, name))
        if not (math.isfinite(self.end_time_s) and self.end_time_s >= 0):
            raise ValueError(f"end_time_s must be a finite time >= 0 (0: no end), got "
                             f"{self.end_time_s!r}")
        if not (math.isfinite(self.start_wait_s) and self.start_wait_s >= 0):
            raise ValueError(f"start_wait_s must be a finite time >= 0 (0: no wait), got "
                             f"{self.start_wait_s!r}")
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor >= 0):
            raise ValueError("real_time_factor must be a finite number >= 0 (0: as fast as "
                             f"possible), got {self.real_time_factor!r}")
        if not self.overrun_late_share < 1.0:
            raise ValueError(f"overrun_late_share must be < 1, got {self.overrun_late_share}")


@dataclass
class SimCounters:
    """What /diagnostics reports for the simulator (issue 7)."""

    periods: int = 0
    late_commands: int = 0          # free run: periods stepped without an answer to the last
    #                                 measurement; lock-step: commands that arrived too late
    lock_step_resends: int = 0      # lock-step: measurements sent again for want of an answer
    lock_step_timeouts: int = 0     # lock-step: periods stepped on the held command
    # free run after its first START_PERIODS (the processes' first second: caches, page
    # faults, the first garbage collections), as a run's steady rate is judged (issue 24)
    periods_after_start: int = 0
    late_after_start: int = 0


class Simulation:
    """Plant + sensors + disturbance + command delay, stepped one control period at a time.

    ``sample()`` gives the measurements due at the current period; ``step(tau)`` applies the
    command for one period (``tau`` None holds the previous command). With the scenario's
    ``command_delay_periods`` d, the command given at period k is applied during period
    k + d (until then the first command is held): a transport delay, deterministic in
    lock-step. After the plant diverges it refuses to step; ``diverged`` names the quantity
    and ``diverged_at_s`` the sim time at the start of the period it diverged in. In a free
    run (``lock_step`` False) the drives' command watchdog (`drives`, tripod_sim.drives)
    holds the stance in place of a command older than its timeout, judged by the stamp of
    the newest command (``stepping.held_stamp_s``).
    """

    def __init__(self, cfg: SimConfig, sensors: SensorSpec, scenario: ScenarioConfig,
                 drives: DrivesConfig | None = None):
        self.cfg = cfg
        self.sensor_spec = sensors
        self.scenario = scenario
        self.period_ns = scenario.control_period_ns
        # the plant on the scenario's ground, with its payload (issue 28): the nodes' models
        # stay tripod.xml's
        self.robot = plant_robot(scenario)
        self.q_start = start_configuration(self.robot, scenario)
        self.plant = Plant(self.robot, control_period_s=scenario.control_period_s,
                           q0=self.q_start, payload_mass_kg=scenario.payload_mass_kg)
        self.disturbance = DisturbanceSchedule(scenario, enabled=cfg.disturbance_enabled)
        # the drives' command watchdog (free run only), on the nominal model
        nominal = self.robot if scenario.nominal_mass_scale == scenario.plant_mass_scale \
            and plant_mjcf(scenario) is None \
            else RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        self.drives = CommandWatchdog(nominal, drives or DrivesConfig(),
                                      period_s=scenario.control_period_s,
                                      enabled=not cfg.lock_step)
        self.reset()

    def reset(self) -> None:
        self.plant.reset()
        self.sensors = SensorSuite(self.robot, self.sensor_spec,
                                   np.random.default_rng(self.cfg.seed))
        self.k = 0  # control periods simulated
        self._t = (0, 0.0)  # (k, t_s of k)
        self.command = np.zeros(NU)  # the latest command given (what "hold" keeps)
        self._in_flight: deque[np.ndarray] = deque()  # given, not yet applied (delay line)
        self.diverged = ""
        self.diverged_at_s = math.nan
        self.counters = SimCounters()
        self.stepping = Stepping(self.cfg, self.counters)
        self.drives.reset()

    @property
    def t_s(self) -> float:
        """Sim time of the current period: exactly the stamp its messages carry."""
        k, t_s = self._t
        if k != self.k:  # (computed once a period: read several times in each)
            t_s = ns_to_s(self.k * self.period_ns)
            self._t = (self.k, t_s)
        return t_s

    @property
    def finished(self) -> bool:
        """The configured end time is reached: step() does nothing more."""
        return self.cfg.end_time_s > 0 and self.t_s >= self.cfg.end_time_s - 1e-9

    def sample(self) -> Measurements:
        return self.sensors.sample(self.plant, self.t_s)

    def disturbance_now(self) -> np.ndarray:
        """[18] the disturbance applied during the coming period."""
        return self.disturbance.at(self.t_s)

    def step(self, tau=None) -> str:
        """One control period under tau [12] (None holds the last command). Returns the
        diverged quantity ("" while finite)."""
        if self.diverged:
            return self.diverged
        if self.finished:
            return ""
        if tau is not None:
            tau = np.asarray(tau, dtype=np.float64)
            # (a NaN or Inf makes the sum so; a huge torque may too: then the full check)
            if tau.shape != (NU,) or not (math.isfinite(sum(tau.tolist()))
                                          or np.isfinite(tau).all()):
                raise ValueError(f"tau: expected {NU} finite torques, got {tau!r}")
            self.command = tau.copy()
        applied = self._delayed(self.command)
        # free run: a command older than the drives' timeout gives way to their stance hold
        applied = self.drives.torque(self.t_s, applied, self.stepping.held_stamp_s,
                                     self.plant.data.qpos, self.plant.data.qvel)
        d = self.disturbance_now()
        t_before = self.t_s
        if self.scenario.payload_mass_kg > 0:
            self._grip(t_before)
        self.diverged = self.plant.step(applied, d)
        self.k += 1
        self.counters.periods += 1
        if self.diverged:
            # the start of the period it diverged in: after a bad acceleration MuJoCo resets
            # the data, time included, so the plant's time no longer tells
            self.diverged_at_s = t_before
        return self.diverged

    def _grip(self, t_s: float) -> None:
        """The gripper holds the payload during [payload_attach_s, payload_release_s) (to the
        end if the release is 0), from the first period that starts in it."""
        sc = self.scenario
        held = t_s >= sc.payload_attach_s - 1e-9 and \
            (sc.payload_release_s == 0 or t_s < sc.payload_release_s - 1e-9)
        if held != self.plant.payload_held:
            self.plant.set_payload(held)

    def _delayed(self, command: np.ndarray) -> np.ndarray:
        """The command to apply now: the one given command_delay_periods periods ago."""
        d = self.scenario.command_delay_periods
        if d == 0:
            return command
        self._in_flight.append(command)
        if len(self._in_flight) > d:
            return self._in_flight.popleft()
        return self._in_flight[0]  # start-up: the first command until the line has filled


class Action(Enum):
    """What the node does after a command or a timer tick (`Stepping`)."""

    NONE = 0     # nothing
    STEP = 1     # step one period with the command just received
    HOLD = 2     # free run: keep the command as the zero-order hold
    PREPARE = 5  # free run: the answer to the last measurement: step with it now, send the
    #              measurements at the tick (the period's zero-order hold is this command)
    STEP_HELD = 3  # step one period on the held command (free-run tick, lock-step timeout)
    RESEND = 4   # re-send the last measurements (nobody has answered them yet)


class Stepping:
    """The lock-step / free-run protocol of DESIGN.md section 5, pure so it is tested without ROS.

    Stamps are simulation seconds, ``wall_s`` the caller's steady clock. `sent` records a
    measurement going out; `command` says what a command does and measures its latency (wall
    time from the measurement it answers); `tick` says what a timer tick does. In lock-step a
    measurement that is not answered within ``lock_step_resend_s`` is sent again (a message
    can be lost from a flooded queue; the estimator and controller answer a repeated stamp
    again), and after ``lock_step_timeout_s`` the period is stepped on the held command.
    Counts late commands, re-sends and timeouts into ``counters``.
    """

    def __init__(self, cfg: SimConfig, counters: SimCounters):
        self.lock_step = cfg.lock_step
        self.timeout_s = cfg.lock_step_timeout_s
        self.resend_s = min(cfg.lock_step_resend_s, cfg.lock_step_timeout_s)
        self.counters = counters
        self.latency_s: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.expected_stamp_s = math.nan  # the measurement a command must answer
        self.sent_wall_s = math.nan       # when it was first sent
        self.resent_wall_s = math.nan     # when it was last sent
        self.answered = True       # free run: did a command answer the last measurement?
        self.ever_commanded = False
        self.held_stamp_s: float | None = None  # free run: stamp of the held command
        self.recent_late: deque[bool] = deque(maxlen=OVERRUN_WINDOW)  # free run, per period
        self.free_periods = 0

    @property
    def waiting(self) -> bool:
        return not math.isnan(self.expected_stamp_s)

    def sent(self, stamp_s: float, wall_s: float) -> None:
        """A new measurement went out (a re-send is `resent`)."""
        self.expected_stamp_s, self.sent_wall_s, self.resent_wall_s = stamp_s, wall_s, wall_s
        self.answered = False

    def resent(self, wall_s: float) -> None:
        self.resent_wall_s = wall_s

    def resumed(self, wall_s: float) -> None:
        """The simulation was paused and goes on: the time paused is no one's delay, so the
        re-send and timeout clocks of the waiting measurement start again now."""
        if self.waiting:
            self.sent_wall_s = self.resent_wall_s = wall_s

    def admits(self, stamp_s: float, *, sim_t_s: float) -> bool:
        """Whether a command of this stamp can do anything, judged before it is decoded (a
        flood of stale commands then costs a stamp read each, issue 11). False for an old
        answer in lock-step (counted as late); raises MessageError ("stamp") as `command`."""
        check_stamp_order(stamp_s, last_s=None if self.lock_step else self.held_stamp_s,
                          now_s=sim_t_s, max_future_s=STAMP_EPS_S)
        if self.lock_step and not (self.waiting and
                                   abs(stamp_s - self.expected_stamp_s) < STAMP_EPS_S):
            self.ever_commanded = True
            self.counters.late_commands += 1  # answers an older measurement
            return False
        return True

    def command(self, stamp_s: float, *, sim_t_s: float, wall_s: float) -> Action:
        """Raises MessageError ("stamp") for a command answering a measurement not taken yet
        or, in free run, older than the held one. In free run the first command answering the
        last measurement is the coming period's command (PREPARE: the caller may step with it
        at once and hold the measurements until the tick, issue 10), a second one for that
        measurement does nothing, an older answer is held for the period after."""
        check_stamp_order(stamp_s, last_s=None if self.lock_step else self.held_stamp_s,
                          now_s=sim_t_s, max_future_s=STAMP_EPS_S)
        self.ever_commanded = True
        answers = self.waiting and abs(stamp_s - self.expected_stamp_s) < STAMP_EPS_S
        if self.lock_step:
            if not answers:
                self.counters.late_commands += 1  # answers an older measurement
                return Action.NONE
            self.latency_s.append(wall_s - self.sent_wall_s)
            self.expected_stamp_s = math.nan
            return Action.STEP
        if answers and not self.answered:
            self.latency_s.append(wall_s - self.sent_wall_s)
            self.answered = True
            self.held_stamp_s = stamp_s
            return Action.PREPARE
        if answers:  # another answer to the same measurement: the first one is applied
            return Action.NONE
        self.held_stamp_s = stamp_s
        return Action.HOLD

    def tick(self, wall_s: float) -> Action:
        """A timer tick: the lock-step re-send and timeout checks, or the free-run period."""
        if not self.ever_commanded:  # start-up: hold t = 0 until the pipeline answers once
            due = wall_s - self.resent_wall_s > STARTUP_RESEND_S
            return Action.RESEND if due and (self.waiting or not self.lock_step) else Action.NONE
        if self.lock_step:
            if not self.waiting:
                return Action.NONE
            if wall_s - self.sent_wall_s > self.timeout_s:
                self.counters.lock_step_timeouts += 1
                self.expected_stamp_s = math.nan
                return Action.STEP_HELD
            if wall_s - self.resent_wall_s > self.resend_s:
                self.counters.lock_step_resends += 1
                return Action.RESEND
            return Action.NONE
        late = not self.answered
        self.counters.late_commands += late
        self.recent_late.append(late)
        self.free_periods += 1
        if self.free_periods > START_PERIODS:
            self.counters.periods_after_start += 1
            self.counters.late_after_start += late
        return Action.STEP_HELD

    @property
    def late_share(self) -> float:
        """Free run: share of the last OVERRUN_WINDOW periods stepped before their answer."""
        return sum(self.recent_late) / len(self.recent_late) if self.recent_late else 0.0

    def overrun(self, late_share_limit: float) -> bool:
        """Free run: a full window with more late periods than the limit (issue 15)."""
        return len(self.recent_late) == OVERRUN_WINDOW and self.late_share > late_share_limit
