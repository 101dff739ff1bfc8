"""The tuning file of `tripod-tune` (config/tune.yaml): budget, training and held-out cells.

Pure (no rclpy, no Dask, no Optuna). The file names the budget (``trials`` per law, the
same for every law; the samplers' ``seed``; TPE's ``startup_trials``), ``scenario:``
overrides of config/scenario.yaml for every cell, and three sets of cells in the sweep's
grid grammar (`sweep_grid.parse_grid`: each block the product of its axes) but without a
``controller`` axis, since every law runs every cell:

- ``training``: what the studies see, and nothing else;
- ``held_out``: what the tuned gains are judged on afterwards; no held-out cell may be a
  training cell (`TunePlan` refuses it), and `novelty` says what each one has that training
  lacks (another seed, joint, disturbance scale, speed);
- ``statistics``: ``seeds`` of the paper cell, on the UKF and the raw sensors, for the
  README's headline ratios with their spread (held out too: their seeds are not training's).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace

import yaml

from tripod_bringup.sweep.grid import Cell, Grid, parse_grid
from tripod_controller.laws import CONTROLLERS

PLAN_KEYS = ("trials", "seed", "startup_trials", "scenario", "training", "held_out",
             "statistics")
STATISTICS_KEYS = ("seeds", "estimators")
NOVELTY_AXES = ("seed", "disturbance_joint", "disturbance_scale", "speed_scale")


def scenario_key(cell: Cell) -> str:
    """A cell's key without its law: the same scenario for every law."""
    return cell.key.split("-", 1)[1]


@dataclass(frozen=True)
class TunePlan:
    """The parsed tuning file. Cells are law-free: ``training`` etc. hold them with the law
    of CONTROLLERS[0]; `cells_for` gives any law's."""

    trials: int
    seed: int
    startup_trials: int
    scenario_overrides: dict
    training: tuple[Cell, ...]
    held_out: tuple[Cell, ...]
    statistics: tuple[Cell, ...]
    blocks: dict  # scenario key -> the name of its block

    def __post_init__(self):
        for name, low in (("trials", 1), ("seed", 0), ("startup_trials", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"tune plan: {name} must be an integer >= {low}, got {v!r}")
        if not self.training:
            raise ValueError("tune plan: training has no cell")
        seen = {scenario_key(c) for c in self.training}
        leak = sorted(scenario_key(c) for c in (*self.held_out, *self.statistics)
                      if scenario_key(c) in seen)
        if leak:
            raise ValueError(f"tune plan: held-out cell(s) {leak} are training cells too: "
                             "tuning must never see a held-out cell")

    @staticmethod
    def cells_for(cells, law: str) -> tuple[Cell, ...]:
        return tuple(replace(c, controller=law) for c in cells)

    def grid(self, cells, law: str) -> Grid:
        """A sweep Grid of ``cells`` for ``law`` (one block per set)."""
        return Grid(cells=self.cells_for(cells, law), scenario_overrides=self.scenario_overrides,
                    blocks=tuple(dict.fromkeys(self.blocks[scenario_key(c)] for c in cells)))

    @property
    def evaluation(self) -> tuple[Cell, ...]:
        """Held-out and statistics cells, each once: what the gains are judged on."""
        out = {scenario_key(c): c for c in (*self.held_out, *self.statistics)}
        return tuple(out.values())

    def novelty(self, cell: Cell) -> list[str]:
        """What a held-out cell has that no training cell has, e.g. ["seed 3",
        "joint leg2_knee"]; [] for a cell that only combines training's values anew."""
        words = {"seed": "seed {}", "disturbance_joint": "joint {}",
                 "disturbance_scale": "disturbance {:g}x", "speed_scale": "speed {:g}x"}
        out = []
        for axis in NOVELTY_AXES:
            v = getattr(cell, axis)
            if v not in {getattr(c, axis) for c in self.training}:
                out.append(words[axis].format(v))
        return out

    def coverage(self) -> dict[str, bool]:
        """Issue 27's demands of the held-out set: another seed, a joint, a scale and a
        speed not in training; and training's own: at least three disturbed joints."""
        new = {axis: any(getattr(c, axis) not in {getattr(t, axis) for t in self.training}
                         for c in self.held_out) for axis in NOVELTY_AXES}
        new["training_joints_ge_3"] = len({c.disturbance_joint for c in self.training}) >= 3
        return new

    @property
    def digest(self) -> str:
        """sha256 of what the studies see (training cells, scenario, seed, start-up): a study
        resumes only under the same digest. The trial count is not in it (a budget may be
        extended), nor the held-out cells (tuning never sees them)."""
        text = json.dumps({"training": [c.key for c in self.training],
                           "scenario": self.scenario_overrides, "seed": self.seed,
                           "startup_trials": self.startup_trials}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _cells(doc: dict, where: str, overrides: dict) -> tuple[list[Cell], dict]:
    if "controller" in doc or any(isinstance(b, dict) and "controller" in b
                                  for b in doc.get("blocks") or []):
        raise ValueError(f"tune plan {where}: no controller axis (every law runs every cell)")
    g = parse_grid({**doc, "scenario": overrides, "controller": [CONTROLLERS[0]]})
    names = {}
    for i, b in enumerate(doc.get("blocks") or [{"name": where}]):
        sub = parse_grid({"blocks": [b], "controller": [CONTROLLERS[0]]})
        for c in sub.cells:
            names.setdefault(scenario_key(c), f"{where}: {b.get('name', f'block{i}')}")
    return list(g.cells), names


def parse_plan(doc: dict) -> TunePlan:
    """A TunePlan from the mapping of a tuning file; unknown keys and bad values raise
    ValueError naming them."""
    if not isinstance(doc, dict):
        raise ValueError(f"tune plan: expected a mapping, got {type(doc).__name__}")
    unknown = sorted(set(doc) - set(PLAN_KEYS))
    if unknown:
        raise ValueError(f"tune plan: unknown key(s) {unknown}; known: {list(PLAN_KEYS)}")
    overrides = doc.get("scenario") or {}
    if not isinstance(overrides, dict):
        raise ValueError("tune plan: scenario must be a mapping of ScenarioConfig fields")
    blocks = {}
    sets = {}
    for name in ("training", "held_out"):
        part = doc.get(name)
        if part is None:
            raise ValueError(f"tune plan: {name} is missing")
        if isinstance(part, list):
            part = {"blocks": part}
        cells, names = _cells(part, name, overrides)
        sets[name] = cells
        for k, v in names.items():
            blocks.setdefault(k, v)
    stats = doc.get("statistics") or {}
    unknown = sorted(set(stats) - set(STATISTICS_KEYS))
    if unknown:
        raise ValueError(f"tune plan statistics: unknown key(s) {unknown}; known: "
                         f"{list(STATISTICS_KEYS)}")
    stat_cells = []
    if stats.get("seeds"):
        block = {"name": "seeds", "seed": stats["seeds"],
                 "estimator": stats.get("estimators", ["ukf", "raw"])}
        stat_cells, names = _cells({"blocks": [block]}, "statistics", overrides)
        for k, v in names.items():
            blocks.setdefault(k, v)
    return TunePlan(trials=doc.get("trials", 30), seed=doc.get("seed", 0),
                    startup_trials=doc.get("startup_trials", 8),
                    scenario_overrides=dict(overrides), training=tuple(sets["training"]),
                    held_out=tuple(sets["held_out"]), statistics=tuple(stat_cells),
                    blocks=blocks)


def load_plan(path) -> TunePlan:
    with open(path) as f:
        return parse_plan(yaml.safe_load(f) or {})
