"""The simulator's core: plant, sensors, disturbance, zero-order hold and lock-step gate.

Pure (no rclpy): `sim_node` only turns what this returns into messages (DESIGN.md sections 5
and 6). One `seed` makes a run reproducible: the sensor noise generator is rebuilt from it at
every reset.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tripod_controller.scenario import ScenarioConfig
from tripod_description import NU, RobotModel
from tripod_sim.disturbance import DisturbanceConfig, DisturbanceSchedule
from tripod_sim.plant import Plant
from tripod_sim.sensors import Measurements, NoiseConfig, SensorSuite


@dataclass(frozen=True)
class SimConfig:
    """sim_node parameters of its own (the scenario and sensor noise come in their sections)."""

    seed: int = 0                     # all randomness of a run (sensor noise, biases)
    control_rate_hz: float = 500.0    # sensors and commands; physics runs at 1 kHz (MJCF)
    lock_step: bool = True            # advance only when the command answering the latest
    #                                   measurement arrived (reproducible runs)
    lock_step_timeout_s: float = 1.0  # wall time to wait for that command, then hold and warn
    real_time_factor: float = 1.0     # free run pacing; 0 runs as fast as possible
    disturbance_enabled: bool = True  # the paper's shock and load (scenario section)
    diagnostics_period_s: float = 1.0  # wall time between /diagnostics messages
    end_time_s: float = 0.0           # stop stepping at this sim time (0: run until stopped)

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("control_rate_hz", "lock_step_timeout_s", "diagnostics_period_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.end_time_s) and self.end_time_s >= 0):
            raise ValueError(f"end_time_s must be a finite time >= 0 (0: no end), got "
                             f"{self.end_time_s!r}")
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor >= 0):
            raise ValueError("real_time_factor must be a finite number >= 0 (0: as fast as "
                             f"possible), got {self.real_time_factor!r}")

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz


@dataclass
class SimCounters:
    """What /diagnostics reports for the simulator (issue 7)."""

    periods: int = 0
    late_commands: int = 0          # free run: periods stepped without an answer to the last
    #                                 measurement; lock-step: commands that arrived too late
    lock_step_timeouts: int = 0     # lock-step: periods stepped on the held command
    rejected_commands: int = 0      # malformed, NaN, or answering an old measurement
    extra: dict = field(default_factory=dict)


class Simulation:
    """Plant + sensors + disturbance, stepped one control period at a time.

    ``sample()`` gives the measurements due at the current time; ``step(tau)`` applies tau
    (or holds the previous command when tau is None) with the disturbance for one period.
    After the plant diverges it refuses to step; ``diverged`` names the quantity and
    ``diverged_at_s`` the sim time at the start of the period it diverged in.
    """

    def __init__(self, cfg: SimConfig, noise: NoiseConfig, scenario: ScenarioConfig):
        self.cfg = cfg
        self.noise = noise
        self.robot = RobotModel.load(mass_scale=scenario.plant_mass_scale)
        self.plant = Plant(self.robot, control_period_s=cfg.control_period_s)
        self.disturbance = DisturbanceSchedule(
            DisturbanceConfig.from_scenario(scenario, enabled=cfg.disturbance_enabled))
        self.reset()

    def reset(self) -> None:
        self.plant.reset()
        self.sensors = SensorSuite(self.robot, self.noise, np.random.default_rng(self.cfg.seed))
        self.command = np.zeros(NU)
        self.diverged = ""
        self.diverged_at_s = math.nan
        self.counters = SimCounters()

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    @property
    def finished(self) -> bool:
        """The configured end time is reached: step() does nothing more."""
        return self.cfg.end_time_s > 0 and self.plant.t_s >= self.cfg.end_time_s - 1e-9

    def sample(self) -> Measurements:
        return self.sensors.sample(self.plant)

    def disturbance_now(self) -> np.ndarray:
        """[18] the disturbance applied during the coming period."""
        return self.disturbance.at(self.plant.t_s)

    def step(self, tau=None) -> str:
        """One control period under tau [12] (None holds the last command). Returns the
        diverged quantity ("" while finite)."""
        if self.diverged:
            return self.diverged
        if self.finished:
            return ""
        if tau is not None:
            tau = np.asarray(tau, dtype=np.float64)
            if tau.shape != (NU,) or not np.isfinite(tau).all():
                raise ValueError(f"tau: expected {NU} finite torques, got {tau!r}")
            self.command = tau.copy()
        d = self.disturbance_now()
        t_before = self.plant.t_s
        self.diverged = self.plant.step(self.command, d)
        self.counters.periods += 1
        if self.diverged:
            # the start of the period it diverged in: after a bad acceleration MuJoCo resets
            # the data, time included, so plant.t_s no longer tells
            self.diverged_at_s = t_before
        return self.diverged


class LockStepGate:
    """Lock-step bookkeeping: which measurement stamp the next command must answer.

    Times are wall-clock seconds from the caller (the node's steady clock), stamps are
    simulation seconds. Pure, so the protocol is tested without ROS.
    """

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.expected_stamp_s = math.nan
        self.sent_wall_s = math.nan

    def expect(self, stamp_s: float, wall_s: float) -> None:
        """A measurement with ``stamp_s`` went out at ``wall_s``."""
        self.expected_stamp_s = stamp_s
        self.sent_wall_s = wall_s

    def answers(self, stamp_s: float) -> bool:
        """Does a command stamped ``stamp_s`` answer the pending measurement?"""
        return not math.isnan(self.expected_stamp_s) and abs(stamp_s - self.expected_stamp_s) < 1e-7

    def settle(self) -> None:
        self.expected_stamp_s = math.nan

    @property
    def waiting(self) -> bool:
        return not math.isnan(self.expected_stamp_s)

    def timed_out(self, wall_s: float) -> bool:
        return self.waiting and wall_s - self.sent_wall_s > self.timeout_s
