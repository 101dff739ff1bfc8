"""A control law, the reference and the constrained inverse dynamics wired together.

``Controller.compute(t_s, q, q̇)`` is one control step on any state (true or estimated):
reference at t_s -> law's q̈* -> ConstrainedInverseDynamics on the nominal model -> τ.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripod_description import NQ, RobotModel

from tripod_controller.inverse_dynamics import ConstrainedInverseDynamics
from tripod_controller.laws import make_law
from tripod_controller.reference import Reference, ReferenceTrajectory
from tripod_controller.scenario import ScenarioConfig


@dataclass(frozen=True)
class ControlOutput:
    """tau [12] saturated torques (ACTUATED_JOINTS order); qdd_des [18] the law's q̈*;
    qdd_c [18] its constraint-consistent part; e, s [18]; ref the Reference at t_s;
    foot_forces [3x3] implied ground forces (world); in_friction_cone; saturated."""

    tau: np.ndarray
    qdd_des: np.ndarray
    qdd_c: np.ndarray
    e: np.ndarray
    s: np.ndarray
    ref: Reference
    foot_forces: np.ndarray
    in_friction_cone: bool
    friction_ratio_max: float
    saturated: bool


def _state(name, a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != (NQ,):
        raise ValueError(f"{name}: expected shape ({NQ},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or Inf")
    return a


class Controller:
    """One law on the nominal ``robot`` tracking ``reference``."""

    def __init__(self, law, robot: RobotModel, reference: ReferenceTrajectory, *,
                 inverse_dynamics: ConstrainedInverseDynamics | None = None):
        self.law = law
        self.name = law.name
        self.robot = robot
        self.reference = reference
        self.inverse_dynamics = inverse_dynamics or ConstrainedInverseDynamics(robot)
        self._data = robot.make_data()

    def reset(self) -> None:
        """Clear the law's memory (the ISMC integral)."""
        self.law.reset()

    def compute(self, t_s: float, q, qd) -> ControlOutput:
        q, qd = _state("q", q), _state("qd", qd)
        ref = self.reference.at(t_s)
        law_out = self.law.compute(t_s, q, qd, ref)
        terms = self.robot.terms(self._data, q, qd)
        r = self.inverse_dynamics.compute(terms, law_out.qdd_star, qd)
        return ControlOutput(tau=r.tau, qdd_des=law_out.qdd_star, qdd_c=r.qdd_c, e=law_out.e,
                             s=law_out.s, ref=ref, foot_forces=r.foot_forces,
                             in_friction_cone=r.in_friction_cone,
                             friction_ratio_max=r.friction_ratio_max, saturated=r.saturated)


def make_controller(name: str, robot: RobotModel, scenario: ScenarioConfig, params=None, *,
                    reference: ReferenceTrajectory | None = None, q0=None) -> Controller:
    """Controller for law ``name`` ("dhsmc", "ismc", "id"); params: config, dict, params-file
    path or None (the law's defaults). ``reference`` may be shared between controllers (it is
    immutable after construction); otherwise one is built from ``scenario`` and ``q0``."""
    law = make_law(name, params)
    if reference is None:
        reference = ReferenceTrajectory(robot, scenario, q0=q0)
    return Controller(law, robot, reference)
