"""What `tripod-tune` searches: a compact parametrisation of each law's gains (issue 27, item 1).

Per-coordinate arrays of 18 are far too many dimensions for a small, equal budget, so every
law is searched in a few shared parameters, from which its 18-coordinate config follows by a
fixed rule (the rule the hand-tuned gains of config/{dhsmc,ismc,id}.yaml were made with):

- DHSMC (eq. 2, 3, 7 [GEA]): Λ (``lambda``), the boundary layer's slope σ (``slope``: ds/dt =
  −σ s inside it), the scale κ (``kappa``) of the switching gain on eq. 8's ε, K₂ (``k2``),
  β (``beta``) and q: K₁ = κ ε, a = σ / K₁, b = β a^q (so b s^q = β at the layer's edge s =
  1/a), K₂ the same on every coordinate, q ∈ {1, 3, 5};
- ISMC: Λ, σ, κ and ρ (``rho``): K = κ ε, φ = K / σ, K_i = ρ Λ² / 4 (ρ = 1: the surface's
  error dynamics critically damped);
- ID: its bandwidth ω (``omega``): K_p = ω², K_d = 2ω (critically damped).

ε [18] is eq. 8's disturbance acceleration (tripod_controller.gain_condition): the envelope
over the nine leg joints of a disturbance of the scenario's peak size, so κ > 1 keeps eq. 8
wherever on the legs the disturbance acts. The bounds come from the physics (`spaces`):
the control period T bounds the rates (Λ T ≤ 0.2, σ T ≤ 0.5, ω T ≤ 0.4), the motors bound κ
(κ × the disturbance ≤ the weakest leg motor), the friction cone is left to the footing
requirement of the objective (a foot that slides loses the cell). Pure: no Optuna import here
(`suggest` takes any object with Optuna's ``suggest_float`` / ``suggest_categorical``).

.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tripod_controller.laws import LAMBDA, LAYER_SLOPE, DhsmcConfig, IdConfig, IsmcConfig

HAND_KAPPA = 1.5  # the hand-tuned switching gain: 1.5 times the disturbance bound
KAPPA_MIN = 1.1   # eq. 8 is strict (K₁ > ε): a 10 % margin
LAMBDA_T_MAX = 0.2  # Λ T: the surface's discrete pole 1 − Λ T stays at or above 0.8
SLOPE_T_MAX = 0.5   # σ T: the boundary layer's map s ← (1 − σ T) s stays monotone with margin
OMEGA_T_MAX = 0.4   # ω T of ID's double pole


@dataclass(frozen=True)
class Dim:
    """One searched parameter: [low, high] (log-uniform if ``log``) or ``choices``; ``hand``
    its value under the hand-tuning rule; ``why`` where its bounds come from."""

    name: str
    low: float
    high: float
    hand: float
    unit: str
    why: str
    log: bool = True
    choices: tuple = ()

    def __post_init__(self):
        if not self.choices and not (0 < self.low <= self.hand <= self.high):
            raise ValueError(f"{self.name}: bounds [{self.low}, {self.high}] must be > 0 and "
                             f"hold the hand-tuned value {self.hand}")

    def bounds_text(self) -> str:
        if self.choices:
            return "{" + ", ".join(f"{c:g}" for c in self.choices) + "}"
        return f"[{self.low:.4g}, {self.high:.4g}]" + (" log" if self.log else "")


@dataclass(frozen=True)
class Space:
    """A law's searched parameters and the rule from them to its config."""

    law: str
    dims: tuple[Dim, ...]
    eps: tuple[float, ...]  # eq. 8's ε [18] the switching gain is scaled on

    def hand_params(self) -> dict:
        """The hand-tuning rule as a point of the space (each study's trial 0)."""
        return {d.name: (int(d.hand) if d.choices else float(d.hand)) for d in self.dims}

    def suggest(self, trial) -> dict:
        """The trial's parameters (Optuna's define-by-run: a trial that already holds one
        returns it, which is how an interrupted trial is resumed with its own)."""
        out = {}
        for d in self.dims:
            if d.choices:
                out[d.name] = trial.suggest_categorical(d.name, list(d.choices))
            else:
                out[d.name] = trial.suggest_float(d.name, d.low, d.high, log=d.log)
        return out

    def config(self, params: dict):
        """The law's config dataclass (18-coordinate arrays) of a point of the space."""
        missing = sorted({d.name for d in self.dims} - set(params))
        if missing:
            raise ValueError(f"{self.law}: parameters {missing} missing from {params}")
        eps = np.asarray(self.eps)
        p = params
        if self.law == "dhsmc":
            k1 = p["kappa"] * eps
            a = p["slope"] / k1
            q = int(p["q"])
            return DhsmcConfig(lambda_=_arr(p["lambda"]), k1=tuple(k1), k2=_arr(p["k2"]),
                               a=tuple(a), b=tuple(p["beta"] * a ** q), q=q)
        if self.law == "ismc":
            k = p["kappa"] * eps
            return IsmcConfig(lambda_=_arr(p["lambda"]),
                              ki=_arr(p["rho"] * p["lambda"] ** 2 / 4.0), k=tuple(k),
                              phi=tuple(k / p["slope"]))
        if self.law == "id":
            return IdConfig(kp=_arr(p["omega"] ** 2), kd=_arr(2.0 * p["omega"]))
        raise ValueError(f"no space for law {self.law!r}")

    def describe(self) -> list[str]:
        """Markdown rows: parameter, bounds, hand value, unit, where the bounds come from."""
        return [f"| {self.law} | `{d.name}` | {d.bounds_text()} | {d.hand:g} | {d.unit} | "
                f"{d.why} |" for d in self.dims]

    def as_dict(self) -> dict:
        return {"law": self.law, "eps": list(self.eps), "dims": [
            {"name": d.name, "low": d.low, "high": d.high, "log": d.log,
             "choices": list(d.choices), "hand": d.hand, "unit": d.unit, "why": d.why}
            for d in self.dims]}


def _arr(v: float) -> tuple:
    return (float(v),) * 18


RULES = {
    "dhsmc": "K1 = kappa eps, a = slope / K1, b = beta a^q, K2 = k2, Lambda = lambda on every "
             "coordinate",
    "ismc": "K = kappa eps, phi = K / slope, K_i = rho lambda^2 / 4, Lambda = lambda on every "
            "coordinate",
    "id": "K_p = omega^2, K_d = 2 omega on every coordinate (critically damped)",
}


def spaces(*, control_period_s: float, eps, torque_nm: float, leg_torque_limits_nm
           ) -> dict[str, Space]:
    """Each law's Space, its bounds from the physics: the control period bounds Λ, σ and ω;
    κ is at most the weakest leg motor over the disturbance's size (the switching term of
    a saturated reaching law asks for κ times the disturbance's torque on the disturbed
    joint); ``eps`` [18] is eq. 8's ε of that disturbance (gain_condition.epsilon)."""
    T = float(control_period_s)
    eps = tuple(float(e) for e in eps)
    if len(eps) != 18 or not all(math.isfinite(e) and e > 0 for e in eps):
        raise ValueError(f"eps: expected 18 finite values > 0, got {eps}")
    kappa_max = float(np.min(leg_torque_limits_nm)) / torque_nm if torque_nm > 0 else 4.0
    kappa_max = max(kappa_max, HAND_KAPPA)  # never below the hand rule's value
    lam = Dim("lambda", 5.0, LAMBDA_T_MAX / T, LAMBDA, "1/s",
              f"at least the square's 0.2 s segment pace; Λ T ≤ {LAMBDA_T_MAX}")
    slope = Dim("slope", 20.0, SLOPE_T_MAX / T, LAYER_SLOPE, "1/s",
                f"the layer reacts within the 0.25 s shock (σ ≥ 20); σ T ≤ {SLOPE_T_MAX} "
                "(the layer's discrete map monotone, with margin for the command delay)")
    kappa = Dim("kappa", KAPPA_MIN, kappa_max, HAND_KAPPA, "",
                f"eq. 8 K > ε with a 10 % margin; κ × {torque_nm:g} N m ≤ the weakest leg "
                f"motor ({float(np.min(leg_torque_limits_nm)):g} N m)", log=False)
    return {
        "dhsmc": Space("dhsmc", (
            lam, slope, kappa,
            Dim("k2", 10.0, 1000.0, LAYER_SLOPE, "1/s",
                "a tenth to ten times the hand value; the torque limits and the footing "
                "cut what is too much"),
            Dim("beta", 0.1, 10.0, 1.0, "",
                "b s^q at the layer's edge, a tenth to ten times the hand value"),
            Dim("q", 1, 5, 1, "", "a positive odd integer (eq. 2)", log=False,
                choices=(1, 3, 5))), eps),
        "ismc": Space("ismc", (
            lam, slope, kappa,
            Dim("rho", 0.1, 4.0, 1.0, "",
                "K_i = ρ Λ²/4: damping ratio 1/√ρ of the surface's error dynamics from 3.2 "
                "down to 0.5")), eps),
        "id": Space("id", (
            Dim("omega", 5.0, OMEGA_T_MAX / T, LAMBDA, "1/s",
                f"as Λ at the low end; ω T ≤ {OMEGA_T_MAX} (K_d = 2ω amplifies the noise "
                "into the torques)"),), eps),
    }
