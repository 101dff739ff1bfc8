"""The closed loop without ROS: plant, sensors, estimator, controller, one period at a time.

DESIGN.md section 1 (STYLE.md convention 15): one pure loop serves the tests, the benchmarks
and the sweep, and it is built from the very cores the nodes run, wired in the order a
lock-step run takes through them:

    (1) the simulator samples the sensors at t_k        tripod_sim.simulation.Simulation
    (2) the estimator takes them and filters             tripod_estimator.stream.SensorStream
    (3) the controller answers the estimate              tripod_controller.controller.Controller
    (4) the simulator applies the command for a period (after command_delay_periods)

Every value that crosses a topic in a node run (float64 arrays, stamps of whole
nanoseconds) crosses here unchanged, so a `ClosedLoop` run and an in-process lock-step ROS
run with the same seed give the same trajectory bit for bit (tests/test_closed_loop.py).

``estimator``: "ukf" (the stance UKF), "raw" (the sensors passed through, as the node's
``enabled: false``) or "truth" (the controller reads the plant's state: the laws alone).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from tripod_controller.controller import Controller, make_controller
from tripod_description import ACTUATED, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_estimator.estimator import Estimator
from tripod_estimator.stream import SensorStream
from tripod_scenario import SENSORS, ScenarioConfig, SensorSpec
from tripod_scenario.sensors import ENCODERS
from tripod_scenario.terrain import start_configuration
from tripod_sim.simulation import SimConfig, Simulation

ESTIMATORS = ("ukf", "raw", "truth")


@dataclass
class LoopLog:
    """Per period k (n rows): what the analysis of a recording reads, without the recording.

    t [n] sim time of the measurement; q, qd [n, 18] true state at t; q_est, qd_est [n, 18]
    what the controller acted on; q_ref, qd_ref [n, 18]; tau [n, 12] commanded; z_enc
    [n, 24] encoder sample (NaN where none); feet_est [n, 3, 3] estimated foot centres (NaN
    without the UKF); d [n, 18] applied disturbance; diverged: "" or the quantity; stopped:
    "" or why ``run``'s ``stop`` ended the run early.
    """

    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    qd: list = field(default_factory=list)
    q_est: list = field(default_factory=list)
    qd_est: list = field(default_factory=list)
    q_ref: list = field(default_factory=list)
    qd_ref: list = field(default_factory=list)
    tau: list = field(default_factory=list)
    z_enc: list = field(default_factory=list)
    feet_est: list = field(default_factory=list)
    d: list = field(default_factory=list)
    diverged: str = ""
    stopped: str = ""

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if isinstance(v, list)}


@dataclass(frozen=True)
class StepRecord:
    """One period: the measurement time, the estimate used and the command it gave."""

    t_s: float
    q_est: np.ndarray
    qd_est: np.ndarray
    tau: np.ndarray


class ClosedLoop:
    """plant -> sensors -> estimator -> controller, one control period per `step`.

    ``controller``: a law name (its defaults or ``law_params``: a config, dict or params
    path) or a ready `Controller`. ``nominal_robot``: the model of the estimator and the
    controller (default: the scenario's nominal mass scale).
    """

    def __init__(self, scenario: ScenarioConfig, *, controller="dhsmc", law_params=None,
                 estimator: str = "ukf", estimator_config: EstimatorConfig | None = None,
                 sensors: SensorSpec | None = None, seed: int = 0,
                 sim_config: SimConfig | None = None, nominal_robot: RobotModel | None = None,
                 reference=None):
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
        self.scenario = scenario
        self.sensors = sensors if sensors is not None else SensorSpec()
        cfg = replace(sim_config or SimConfig(), seed=seed, lock_step=True)
        self.sim = Simulation(cfg, self.sensors, scenario)
        robot = nominal_robot or RobotModel.load(mass_scale=scenario.nominal_mass_scale)
        self.robot = robot
        # where the robot stands at start (on the scenario's terrain), as the nodes know it
        q0 = start_configuration(robot, scenario)
        self.controller: Controller = controller if isinstance(controller, Controller) else \
            make_controller(controller, robot, scenario, law_params, reference=reference, q0=q0)
        self.mode = estimator
        ukf = None
        if estimator == "ukf":
            ukf = Estimator(robot, estimator_config, self.sensors,
                            control_period_s=scenario.control_period_s, q0=q0)
        self.estimator = ukf
        self.stream = SensorStream(ukf, q0, control_period_s=scenario.control_period_s)
        self.log = LoopLog()

    @property
    def t_s(self) -> float:
        return self.sim.t_s

    def step(self) -> StepRecord:
        """One period (1)-(4); after a divergence (of the plant, or a non-finite command) it
        only reports it (see ``log.diverged``)."""
        sim = self.sim
        m = sim.sample()
        t = m.t_s
        # (2) the registry's order (SENSORS): IMU and base pose wait for the encoders of
        # their period, whose sample steps the filter
        est = None
        for sensor in SENSORS:
            z = getattr(m, sensor.name)
            if z is None:
                continue
            if sensor.steps:
                est = self.stream.joints(t, z, sim.plant.applied_torque(), now_s=t)
            else:
                self.stream.take(sensor.name, t, z, now_s=t)
        if self.mode == "truth" or est is None:
            q_est, qd_est = sim.plant.q, sim.plant.qd
        else:
            q_est, qd_est = est.q, est.qd
        # (3) the controller (a non-finite command ends the run: the node would publish none)
        try:
            out = self.controller.compute(t, q_est, qd_est)
        except (ValueError, np.linalg.LinAlgError) as exc:  # a state beyond the model's reach
            self.log.diverged = f"controller failed at t = {t:.3f} s: {exc}"
            return StepRecord(t, q_est, qd_est, np.full(12, np.nan))
        self._record(t, m, q_est, qd_est, out)
        # (4) the plant; a non-finite command (an estimate that blew up) ends the run as a
        # divergence of the loop: no node would publish it, and the plant refuses it
        if not np.isfinite(out.tau).all():
            if not self.log.diverged:
                self.log.diverged = f"non-finite command at t = {t:.3f} s"
            return StepRecord(t, q_est, qd_est, out.tau)
        bad = sim.step(out.tau)
        if bad and not self.log.diverged:
            self.log.diverged = f"{bad} at t = {sim.diverged_at_s:.3f} s"
        return StepRecord(t, q_est, qd_est, out.tau)

    def _record(self, t, m, q_est, qd_est, out) -> None:
        lg, p = self.log, self.sim.plant
        lg.t.append(t)
        lg.q.append(p.q)
        lg.qd.append(p.qd)
        lg.q_est.append(q_est)
        lg.qd_est.append(qd_est)
        lg.q_ref.append(out.ref_now.q)
        lg.qd_ref.append(out.ref_now.qd)
        lg.tau.append(out.tau)
        lg.z_enc.append(m.encoders if m.encoders is not None else
                        np.full(ENCODERS.size, np.nan))
        lg.feet_est.append(self.estimator.foot_centres if self.estimator is not None
                           else np.full((3, 3), np.nan))
        lg.d.append(self.sim.disturbance_now())

    def run(self, duration_s: float | None = None, *, progress=None, stop=None
            ) -> dict[str, np.ndarray]:
        """Step until ``duration_s`` (default: the scenario) or a divergence; the log arrays.

        ``progress(k, n)`` is called every 100 periods (a long run shows progress).
        ``stop(log)`` is asked after every period: a non-empty reason ends the run there and
        is kept in ``log.stopped`` (the sweep cuts a run whose base has fallen)."""
        duration_s = self.scenario.duration_s if duration_s is None else duration_s
        n = int(round(duration_s / self.scenario.control_period_s))
        for k in range(n):
            self.step()
            if self.log.diverged:
                break
            if stop is not None:
                self.log.stopped = stop(self.log)
                if self.log.stopped:
                    break
            if progress is not None and k % 100 == 0:
                progress(k, n)
        return self.log.arrays()

    def close(self) -> None:
        if self.estimator is not None:
            self.estimator.close()


def true_state_errors(log: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Estimate − truth of the actuated joints and raw encoder − truth, per period."""
    q, qd = log["q"][:, ACTUATED], log["qd"][:, ACTUATED]
    return {"q_est": log["q_est"][:, ACTUATED] - q, "qd_est": log["qd_est"][:, ACTUATED] - qd,
            "q_raw": log["z_enc"][:, ENCODERS.slice("position")] - q,
            "qd_raw": log["z_enc"][:, ENCODERS.slice("velocity")] - qd}

