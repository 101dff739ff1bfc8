r"""The gain condition of eq. 8 [GEA] for a disturbance of a given size on any joint (issue 27).

Eq. 8 asks the switching gain to exceed the disturbance's acceleration, K₁ > ε with
:math:`|M^{-1} d| \le \varepsilon`, elementwise. On a robot standing on three feet the
disturbance does not reach q̈ through M⁻¹ alone: the contacts take part of it, and what is left
is the constrained inverse inertia applied to d (DESIGN.md section 3),

.. math:: \ddot q_d = N_c(q)\, d,\qquad
          N_c = M^{-1} - M^{-1}J_c^T (J_c M^{-1} J_c^T)^{-1} J_c M^{-1},

the part of :math:`M\ddot q + h = S^T\tau + J_c^T\lambda + d,\ J_c\ddot q + \dot J_c\dot q = 0`
that is linear in d (h, J̇_c q̇ and τ add the same to both sides of a comparison with and
without d). It is what each law's sliding variable feels: with q̈* realised by the shared
inverse dynamics, ṡ = ṡ_des + N_c d in the subspace the contacts allow. So for a torque of
size |τ_d| on joint j

.. math:: \varepsilon_i(j) = |\tau_d| \max_{q \in Q} |(N_c(q) e_j)_i|,

Q the stance configurations the scenario visits (its reference, sampled every ``step_s``),
on the plant's masses (a lighter plant accelerates more). `epsilon` gives it per joint and
the envelope over a set of joints; ``python -m tripod_controller.gain_condition --joint J``
prints it and checks a parameter file's K₁ (DHSMC) or K (ISMC) against it. The shipped
gains (laws.DISTURBANCE_BOUND) were measured in one ID run with the paper's disturbance on
leg 1's hip yaw; moving the disturbance elsewhere needs this ε.

Pure: no rclpy; `constrained_acceleration` of tripod_description is the one KKT solve.

.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

import numpy as np

from tripod_description import COORDINATES, NQ, RobotModel
from tripod_description.robot_model import constrained_acceleration
from tripod_scenario import ScenarioConfig, load_scenario

LEG_JOINTS = COORDINATES[6:15]  # the nine leg joints (DESIGN.md section 2)
STEP_S = 0.01  # sampling of the visited configurations: the base moves < 0.2 mm per step


def peak_torque_nm(scenario: ScenarioConfig) -> float:
    """The largest |torque| of the scenario's disturbance: the shock, the load, or both where
    they overlap (N m)."""
    sc = scenario
    both = sc.load_start_s < sc.shock_end_s  # the load starts before the shock ends
    return max(abs(sc.shock_torque_nm), abs(sc.load_torque_nm),
               abs(sc.shock_torque_nm + sc.load_torque_nm) if both else 0.0)


def disturbance_acceleration(robot: RobotModel, q, joints, *, torque_nm: float = 1.0,
                             data=None) -> np.ndarray:
    """[len(joints), 18] N_c(q) e_j τ_d: the generalized acceleration a torque of
    ``torque_nm`` on each joint of ``joints`` (coordinate names) adds at the stance
    configuration q [18] (the feet on the ground where q puts them)."""
    data = robot.make_data() if data is None else data
    idx = _indices(joints)
    terms = robot.terms(data, q, np.zeros(NQ), geometry=False)
    linear = replace(terms, h=np.zeros(NQ), Jdot_qdot=np.zeros_like(terms.Jdot_qdot))
    out = np.empty((len(idx), NQ))
    for row, j in enumerate(idx):
        d = np.zeros(NQ)
        d[j] = torque_nm
        out[row] = constrained_acceleration(linear, d)[0]
    return out


@dataclass(frozen=True)
class Epsilon:
    """ε of eq. 8: per_joint [J, 18] (row j: a disturbance of torque_nm on joints[j]) and
    envelope [18] (the max over the rows), in m/s² (base x y z) and rad/s² (the rest)."""

    joints: tuple[str, ...]
    torque_nm: float
    mass_scale: float
    per_joint: np.ndarray
    envelope: np.ndarray

    def of(self, joint: str) -> np.ndarray:
        return self.per_joint[self.joints.index(joint)]


def visited_configurations(robot: RobotModel, scenario: ScenarioConfig, *, step_s=STEP_S,
                           reference=None) -> np.ndarray:
    """[n, 18] the reference configurations of the scenario every ``step_s`` (both ends)."""
    from tripod_controller.reference import ReferenceTrajectory
    ref = reference or ReferenceTrajectory(robot, scenario)
    n = int(np.ceil(scenario.duration_s / step_s))
    return np.array([ref.at(min(k * step_s, scenario.duration_s)).q for k in range(n + 1)])


def epsilon(scenario: ScenarioConfig, joints=LEG_JOINTS, *, torque_nm: float | None = None,
            mass_scale: float = 1.0, step_s: float = STEP_S, reference=None) -> Epsilon:
    """ε of eq. 8 for a disturbance of ``torque_nm`` (default: the scenario's peak,
    `peak_torque_nm`) on each of ``joints``, over the configurations the scenario's reference
    visits, on a plant of ``mass_scale`` times the nominal masses."""
    tau = peak_torque_nm(scenario) if torque_nm is None else float(torque_nm)
    if not np.isfinite(tau) or tau < 0:
        raise ValueError(f"torque_nm must be a finite number >= 0, got {torque_nm!r}")
    joints = tuple(joints)
    _indices(joints)
    nominal = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    qs = visited_configurations(nominal, scenario, step_s=step_s, reference=reference)
    plant = nominal if mass_scale == scenario.nominal_mass_scale else \
        RobotModel.load(mass_scale=mass_scale)
    data = plant.make_data()
    per = np.zeros((len(joints), NQ))
    for q in qs:
        per = np.maximum(per, np.abs(disturbance_acceleration(plant, q, joints, torque_nm=tau,
                                                              data=data)))
    return Epsilon(joints=joints, torque_nm=tau, mass_scale=float(mass_scale), per_joint=per,
                   envelope=per.max(axis=0))


def violations(gain, eps) -> list[tuple[str, float, float]]:
    """The coordinates where eq. 8's K > ε fails: [(name, K, ε)], gain and eps [18]."""
    gain, eps = np.asarray(gain, dtype=np.float64), np.asarray(eps, dtype=np.float64)
    if gain.shape != (NQ,) or eps.shape != (NQ,):
        raise ValueError(f"gain and eps: expected shape ({NQ},), got {gain.shape} and "
                         f"{eps.shape}")
    return [(COORDINATES[i], float(gain[i]), float(eps[i])) for i in range(NQ)
            if not gain[i] > eps[i]]


def _indices(joints) -> list[int]:
    bad = [j for j in joints if j not in COORDINATES]
    if bad or not joints:
        raise ValueError(f"joints: expected names among {COORDINATES}, got {list(joints)!r}")
    return [COORDINATES.index(j) for j in joints]


def switching_gain(params) -> tuple[str, np.ndarray]:
    """(name, [18]) the switching gain of a law config: DHSMC's k1, ISMC's k."""
    if hasattr(params, "k1"):
        return "k1", np.asarray(params.k1)
    if hasattr(params, "k"):
        return "k", np.asarray(params.k)
    raise ValueError(f"{params.controller}: no switching gain (eq. 8 is for DHSMC's k1 and "
                     "ISMC's k)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tripod_controller.gain_condition",
        description="eq. 8's epsilon for a disturbance on given joints, and a check of K1 > "
        "epsilon")
    ap.add_argument("--joint", action="append", default=None,
                    help="a disturbed joint (repeat; default: the nine leg joints)")
    ap.add_argument("--torque-nm", type=float, default=None,
                    help="the disturbance's size (default: the scenario's peak)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="times the scenario's shock and load (with the default size)")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="the plant's mass scale")
    ap.add_argument("--scenario", default=None,
                    help="a scenario.yaml (default: the paper scenario's defaults)")
    ap.add_argument("--params", default=None,
                    help="a DHSMC or ISMC parameter file whose switching gain to check")
    a = ap.parse_args(argv)
    from tripod_controller.laws import load_law_params
    try:
        scenario = load_scenario(a.scenario) if a.scenario else ScenarioConfig()
        scenario = scenario.with_disturbance_scale(a.scale)
        eps = epsilon(scenario, tuple(a.joint or LEG_JOINTS), torque_nm=a.torque_nm,
                      mass_scale=a.mass_scale)
        gain = switching_gain(load_law_params(a.params)) if a.params else None
    except (OSError, ValueError) as exc:
        print(f"gain_condition: {exc}", file=sys.stderr)
        return 2
    print(f"eq. 8 epsilon for {eps.torque_nm:g} N m on {', '.join(eps.joints)} "
          f"(plant mass {eps.mass_scale:g}x):")
    for i, name in enumerate(COORDINATES):
        line = f"  {name:16s} {eps.envelope[i]:10.3g}"
        if gain is not None:
            ok = gain[1][i] > eps.envelope[i]
            line += f"   {gain[0]} {gain[1][i]:10.3g}  {'ok' if ok else 'VIOLATED'}"
        print(line)
    if gain is None:
        return 0
    bad = violations(gain[1], eps.envelope)
    print(f"{gain[0]} > epsilon: " + ("holds on every coordinate" if not bad else
                                      f"violated on {len(bad)}: "
                                      + ", ".join(n for n, _, _ in bad)))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
