"""The robustness grid of `tripod-sweep` and one cell of it (issue 12, DESIGN.md section 9).

Pure (no rclpy, no Dask): a `Grid` is a union of blocks, each block the product of its axes
(controller, estimator, disturbance scale, plant mass scale, encoder noise scale, command
delay, seed, the joint the disturbance acts on, the speed of the square: issue 27; terrain
roughness, slope and an unknown payload: issue 28); a `Cell`
is one point of it, and `run_cell` runs it as one lock-step
`ClosedLoop` run of the paper scenario and returns the metrics of `compute_metrics`. Every
input of a cell travels with it (`SweepBase`: the scenario, sensors, estimator and gains read
once from the parameter files), so a worker on another machine needs the package, not the
files, and the same cell gives the same numbers wherever it runs (the seed is the cell's).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, fields, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

from tripod_controller.controller import make_controller
from tripod_controller.laws import CONTROLLERS, load_law_params
from tripod_controller.reference import ReferenceTrajectory
from tripod_description import COORDINATES, RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ESTIMATORS, ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop, json_safe
from tripod_scenario import ScenarioConfig, SensorSpec, load_scenario
from tripod_scenario.terrain import start_configuration

SWEEP_ESTIMATORS = tuple(e for e in ESTIMATORS if e != "truth")  # what a robot has: ukf, raw
FALL_M = 0.03  # a base more than 3 cm below its reference has fallen: the cell is cut there
# the paper's joint (leg 1's hip yaw): a cell on it keeps the key it had before the axis
DEFAULT_DISTURBANCE_JOINT = ScenarioConfig().disturbance_joint
AXES = ("controller", "estimator", "disturbance_scale", "mass_scale", "noise_scale",
        "delay_periods", "seed", "disturbance_joint", "speed_scale", "roughness_m",
        "slope_deg", "payload_kg")
# issue 28: a roughness r puts the front foot's ground r/2 up and the back left one's r/2
# down (r the largest height difference between the feet), the back right one's at 0
ROUGHNESS_PATTERN = (0.5, -0.5, 0.0)
AXIS_DEFAULTS = {"controller": list(CONTROLLERS), "estimator": ["ukf"],
                 "disturbance_scale": [1.0], "mass_scale": [1.0], "noise_scale": [1.0],
                 "delay_periods": [0], "seed": [0],
                 "disturbance_joint": [DEFAULT_DISTURBANCE_JOINT], "speed_scale": [1.0],
                 "roughness_m": [0.0], "slope_deg": [0.0], "payload_kg": [0.0]}
# a scenario field that an axis sets: a grid's ``scenario:`` must not set it too
AXIS_OWNED_SCENARIO_FIELDS = {"disturbance_joint": "disturbance_joint",
                              "command_delay_periods": "delay_periods",
                              "terrain_heights_m": "roughness_m", "slope_deg": "slope_deg",
                              "payload_mass_kg": "payload_kg"}
GRID_KEYS = ("scenario", "motion_capture", "blocks", *AXES)
BLOCK_KEYS = ("name", *AXES)


def _num(x: float) -> str:
    """A scale in a cell key: 1 -> "1", 0.5 -> "0.5" (10 significant digits: no collisions
    between levels a grid would use)."""
    return format(float(x), ".10g")


@dataclass(frozen=True, order=True)
class Cell:
    """One run of the grid. disturbance_scale multiplies the scenario's shock and load;
    mass_scale is the plant's mass against the nominal model of the controller and the
    estimator; noise_scale multiplies the encoders' white noise (the filter is told, as a
    real one would be by the sensor's data sheet); delay_periods is the scenario's
    command_delay_periods; disturbance_joint the coordinate the shock and the load act on
    (default the paper's, leg 1's hip yaw); speed_scale how much faster the base drives the
    square (its segments take 1/speed_scale of their time; the arm, the shock and the load
    keep theirs); roughness_m the largest height difference between the feet's grounds
    (`ROUGHNESS_PATTERN`), slope_deg the ground's tilt about the scenario's slope axis,
    payload_kg the object the gripper takes at the scenario's payload_attach_s (issue 28;
    the plant's alone: the models are not told)."""

    controller: str
    estimator: str
    disturbance_scale: float
    mass_scale: float
    noise_scale: float
    delay_periods: int
    seed: int
    disturbance_joint: str = DEFAULT_DISTURBANCE_JOINT
    speed_scale: float = 1.0
    roughness_m: float = 0.0
    slope_deg: float = 0.0
    payload_kg: float = 0.0

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.estimator not in SWEEP_ESTIMATORS:
            raise ValueError(f"estimator must be one of {SWEEP_ESTIMATORS}, got "
                             f"{self.estimator!r}")
        for name, low, closed in (("disturbance_scale", 0.0, True), ("mass_scale", 0.0, False),
                                  ("noise_scale", 0.0, False), ("speed_scale", 0.0, False),
                                  ("roughness_m", 0.0, True), ("slope_deg", 0.0, True),
                                  ("payload_kg", 0.0, True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not (v >= low if closed else v > low):
                raise ValueError(f"{name} must be a finite number {'>=' if closed else '>'} "
                                 f"{low:g}, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("delay_periods", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        try:  # the scenario's own bounds (a slope up to 10 degrees, a payload up to 1.5 kg)
            ScenarioConfig(terrain_heights_m=tuple(self.roughness_m * f
                                                   for f in ROUGHNESS_PATTERN),
                           slope_deg=self.slope_deg, payload_mass_kg=self.payload_kg)
        except ValueError as exc:
            raise ValueError(f"roughness_m, slope_deg, payload_kg: {exc}") from None
        if self.disturbance_joint not in COORDINATES:
            raise ValueError(f"disturbance_joint must be one of {COORDINATES}, got "
                             f"{self.disturbance_joint!r}")

    @property
    def key(self) -> str:
        """The cell's name: its file under DIR/cells/ and its row in sweep.csv. The axes of
        issue 27 appear only off their defaults (``-j<joint>``, ``-v<speed>``), so a cell of
        the paper's joint and speed keeps the key it had before them."""
        return (f"{self.controller}-{self.estimator}-d{_num(self.disturbance_scale)}"
                f"-m{_num(self.mass_scale)}-n{_num(self.noise_scale)}"
                f"-c{self.delay_periods}-s{self.seed}"
                + (f"-j{self.disturbance_joint}"
                   if self.disturbance_joint != DEFAULT_DISTURBANCE_JOINT else "")
                + (f"-v{_num(self.speed_scale)}" if self.speed_scale != 1.0 else "")
                + (f"-r{_num(self.roughness_m)}" if self.roughness_m else "")
                + (f"-a{_num(self.slope_deg)}" if self.slope_deg else "")
                + (f"-p{_num(self.payload_kg)}" if self.payload_kg else ""))

    def as_dict(self) -> dict:
        return asdict(self)


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


@dataclass(frozen=True)
class SweepBase:
    """What every cell shares: the scenario (grid overrides applied), the sensors, the
    estimator's configuration and each law's gains, as read from the parameter files."""

    scenario: ScenarioConfig
    sensors: SensorSpec
    estimator_config: EstimatorConfig
    law_params: tuple  # ((law, its config dataclass), ...)

    @classmethod
    def from_config_dir(cls, config_dir, scenario_overrides=None) -> "SweepBase":
        d = Path(config_dir)
        scenario = load_scenario(d / "scenario.yaml")
        if scenario_overrides:
            owned = sorted(set(scenario_overrides) & set(AXIS_OWNED_SCENARIO_FIELDS))
            if owned:
                raise ValueError(f"grid scenario: {owned} are set by the grid's axes "
                                 f"({[AXIS_OWNED_SCENARIO_FIELDS[k] for k in owned]}), not by "
                                 "scenario:")
            try:
                scenario = replace(scenario, **scenario_overrides)
            except TypeError as exc:  # an unknown field
                known = [f.name for f in fields(ScenarioConfig)]
                raise ValueError(f"grid scenario: {exc}; known: {known}") from None
        flat = ScenarioConfig()
        for name, axis in (("terrain_heights_m", "roughness_m"), ("slope_deg", "slope_deg"),
                           ("payload_mass_kg", "payload_kg")):
            if getattr(scenario, name) != getattr(flat, name):
                raise ValueError(f"{d / 'scenario.yaml'}: {name} is {getattr(scenario, name)!r}; "
                                 f"in a sweep it is the grid's {axis} axis (default "
                                 f"{AXIS_DEFAULTS[axis][0]}): set it there")
        if scenario.disturbance_joint != DEFAULT_DISTURBANCE_JOINT:
            raise ValueError(f"{d / 'scenario.yaml'}: disturbance_joint is "
                             f"{scenario.disturbance_joint!r}; in a sweep the joint is the "
                             "grid's disturbance_joint axis (default "
                             f"{DEFAULT_DISTURBANCE_JOINT}): set it there")
        laws = tuple((law, load_law_params(d / f"{law}.yaml", controller=law))
                     for law in CONTROLLERS)
        return cls(scenario=scenario, sensors=SensorSpec.from_yaml(d / "noise.yaml"),
                   estimator_config=EstimatorConfig.from_yaml(d / "estimator.yaml"),
                   law_params=laws)

    def as_dict(self) -> dict:
        """Plain JSON data (arrays as lists): DIR/sweep.json and the digest."""
        return _plain({"scenario": asdict(self.scenario), "sensors": asdict(self.sensors),
                       "estimator_config": asdict(self.estimator_config),
                       "law_params": {law: asdict(p) for law, p in self.law_params}})

    @property
    def digest(self) -> str:
        """sha256 of everything a cell's numbers depend on besides the cell and the code: a
        resumed sweep reuses a finished cell only under the same digest."""
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def without_motion_capture(self) -> "SweepBase":
        """The same base on the robot's own sensors: no base pose sensor, and an estimator
        that does not wait for one (a grid's ``motion_capture: false``). Another digest."""
        return replace(self, sensors=self.sensors.without_base_pose(),
                       estimator_config=replace(self.estimator_config, use_base_pose=False))

    def with_law_params(self, law: str, params) -> "SweepBase":
        """The same base with ``law``'s gains replaced by ``params`` (its config dataclass,
        validated): the base of a cell with given gains (tripod-tune's trials). The digest
        changes with the gains, so their cells never mix with another base's."""
        cfg = load_law_params(params, controller=law)
        return replace(self, law_params=tuple((name, cfg if name == law else p)
                                              for name, p in self.law_params))

    def scenario_of(self, cell: Cell) -> ScenarioConfig:
        sc = self.scenario
        k = cell.speed_scale
        return replace(sc.with_disturbance_scale(cell.disturbance_scale),
                       plant_mass_scale=sc.plant_mass_scale * cell.mass_scale,
                       command_delay_periods=cell.delay_periods,
                       disturbance_joint=cell.disturbance_joint,
                       to_corner_s=sc.to_corner_s / k, side_s=sc.side_s / k,
                       back_s=sc.back_s / k,
                       terrain_heights_m=tuple(cell.roughness_m * f for f in ROUGHNESS_PATTERN),
                       slope_deg=cell.slope_deg, payload_mass_kg=cell.payload_kg)

    def sensors_of(self, cell: Cell) -> SensorSpec:
        return self.sensors.with_encoder_noise_scale(cell.noise_scale)


@dataclass(frozen=True)
class Grid:
    """The cells of a sweep, in the order of the grid file, each once."""

    cells: tuple[Cell, ...]
    scenario_overrides: dict
    blocks: tuple[str, ...]  # block names, for the report
    motion_capture: bool = True  # false: every cell on the robot's own sensors (issue 28)

    def __post_init__(self):
        if not self.cells:
            raise ValueError("grid: no cell (every block needs at least one value per axis)")


def _values(where: str, axis: str, v) -> list:
    vals = v if isinstance(v, list) else [v]
    if not vals:
        raise ValueError(f"{where}: {axis} is empty")
    return vals


def parse_grid(doc: dict) -> Grid:
    """A Grid from the mapping of a grid file (see config/sweep.yaml); unknown keys, empty
    axes and bad values raise ValueError naming them."""
    if not isinstance(doc, dict):
        raise ValueError(f"grid: expected a mapping, got {type(doc).__name__}")
    unknown = sorted(set(doc) - set(GRID_KEYS))
    if unknown:
        raise ValueError(f"grid: unknown key(s) {unknown}; known: {list(GRID_KEYS)}")
    top = {a: _values("grid", a, doc[a]) for a in AXES if a in doc}
    blocks = doc.get("blocks") or [{"name": "grid"}]
    if not isinstance(blocks, list):
        raise ValueError("grid: blocks must be a list of mappings")
    cells, names = {}, []
    for i, b in enumerate(blocks):
        if not isinstance(b, dict):
            raise ValueError(f"grid: block {i} must be a mapping, got {b!r}")
        name = str(b.get("name", f"block{i}"))
        unknown = sorted(set(b) - set(BLOCK_KEYS))
        if unknown:
            raise ValueError(f"grid block {name}: unknown key(s) {unknown}; known: "
                             f"{list(BLOCK_KEYS)}")
        axes = {a: _values(f"grid block {name}", a, b[a]) if a in b
                else top.get(a, AXIS_DEFAULTS[a]) for a in AXES}
        names.append(name)
        for combo in itertools.product(*(axes[a] for a in AXES)):
            try:
                cell = Cell(*combo)
            except ValueError as exc:
                raise ValueError(f"grid block {name}: {exc}") from None
            cells.setdefault(cell.key, cell)
    overrides = doc.get("scenario") or {}
    if not isinstance(overrides, dict):
        raise ValueError("grid: scenario must be a mapping of ScenarioConfig fields")
    mocap = doc.get("motion_capture", True)
    if not isinstance(mocap, bool):
        raise ValueError(f"grid: motion_capture must be true or false, got {mocap!r}")
    return Grid(cells=tuple(cells.values()), scenario_overrides=dict(overrides),
                motion_capture=mocap,
                blocks=tuple(names))


def load_grid(path) -> Grid:
    with open(path) as f:
        return parse_grid(yaml.safe_load(f) or {})


@lru_cache(maxsize=4)
def _nominal(scenario: ScenarioConfig) -> tuple[RobotModel, ReferenceTrajectory]:
    """The nominal model and the reference of a scenario's trajectory, built once per worker
    process (0.5 s of a 5 s cell): neither depends on the disturbance, the plant or the
    delay, and the reference is immutable, so cells share it. The terrain's heights and
    slope do: the robot starts in its stance on them (`start_configuration`)."""
    robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    return robot, ReferenceTrajectory(robot, scenario, q0=start_configuration(robot, scenario))


def _trajectory_only(scenario: ScenarioConfig) -> ScenarioConfig:
    d = ScenarioConfig()
    return replace(scenario, shock_torque_nm=0.0, load_torque_nm=0.0, plant_mass_scale=1.0,
                   command_delay_periods=0, disturbance_joint=DEFAULT_DISTURBANCE_JOINT,
                   foot_friction=d.foot_friction, payload_mass_kg=0.0, payload_attach_s=0.0,
                   payload_release_s=0.0)


def base_fell(log) -> str:
    """`ClosedLoop.run`'s stop: the base more than FALL_M below its reference."""
    drop = log.q_ref[-1][2] - log.q[-1][2]
    if drop > FALL_M:
        return f"base {drop * 1e3:.0f} mm below its reference at t = {log.t[-1]:.3f} s"
    return ""


def lost_reason(m: dict) -> str:
    """Why a cell lost its footing ("" if it kept it), from its metrics."""
    if m["kept_footing"]:
        return ""
    if m["diverged"] != "no":
        return m["diverged"]
    why = []
    if not m["com_margin_min_mm"] > 0:
        why.append(f"CoM {-m['com_margin_min_mm']:.1f} mm outside the support triangle")
    if not m["foot_slip_max_mm"] < 3.0:
        why.append(f"a foot slipped {m['foot_slip_max_mm']:.1f} mm")
    return "; ".join(why) or "lost"


def run_cell(cell: Cell, base: SweepBase) -> dict:
    """One lock-step ClosedLoop run of the cell -> its result (JSON-safe).

    ``metrics``: compute_metrics of the run (no wall-clock figure, so they are the same
    bit for bit wherever the cell runs); ``lost``: why it lost its footing, "" if it kept
    it; the run stops early when the plant diverges or the base falls (FALL_M)."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    scenario = base.scenario_of(cell)
    robot, reference = _nominal(_trajectory_only(scenario))
    ctrl = make_controller(cell.controller, robot, scenario, dict(base.law_params)[cell.controller],
                           reference=reference)
    loop = ClosedLoop(scenario, controller=ctrl, estimator=cell.estimator,
                      estimator_config=base.estimator_config, sensors=base.sensors_of(cell),
                      seed=cell.seed, nominal_robot=robot)
    # a cell that loses its footing may overflow on its way out (an estimate that blew up):
    # that is its result (``lost``), not a warning per period on a worker's log
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            log = loop.run(stop=base_fell)
        finally:
            loop.close()
        m = compute_metrics(from_loop(log, scenario, controller=cell.controller,
                                      estimator=cell.estimator,
                                      diverged=loop.log.diverged or loop.log.stopped), robot)
    m = json_safe({k: v for k, v in m.items() if k != "real_time_factor"})
    return {"key": cell.key, "cell": cell.as_dict(), "base_digest": base.digest, "metrics": m,
            "lost": lost_reason(m), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - cpu0,  # what a cell costs, whatever else runs
            "host": socket.gethostname(), "pid": os.getpid()}
