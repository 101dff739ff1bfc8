r"""The three control laws of the comparison, one interface: (t, q, q̇, reference) -> q̈*.

Each law returns only the desired generalized acceleration q̈* [18] and its diagnostics; the
shared `ConstrainedInverseDynamics` turns it into torques (DESIGN.md section 3), so the laws
differ only in their feedback. e = q − q_d over all 18 coordinates.

- ID:    q̈* = q̈_d − K_d ė − K_p e
- ISMC:  s = ė + Λe + K_i ∫e;  q̈* = q̈_d − Λė − K_i e − K sat(s/φ)
- DHSMC: s = ė + Λe (eq. 3 [GEA]), q̇_r = q̇_d − Λe (eq. 4);
         q̈* = q̈_r − K₁ tanh(a s) − K₂ |s| asinh(b s^q)  (eq. 7 with eq. 2 [GEA]),
  elementwise, q a positive odd integer. With q̈ = q̈* the surface obeys eq. (2) exactly.

Gains are per coordinate (arrays of 18, in COORDINATES order; a scalar is broadcast).

.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from tripod_common.params import read_params
from tripod_common.shapes import as_shape
from tripod_controller.reference import Reference
from tripod_description import NQ

CONTROLLERS = ("dhsmc", "ismc", "id")
NODE_NAME = "controller_node"


def per_coordinate(name: str, value, *, positive: bool = True) -> np.ndarray:
    """A read-only [18] float array from a scalar or 18 values; raises ValueError naming ``name``
    (a string or a boolean is no number: ``true`` must not become a gain of 1)."""
    items = value if isinstance(value, (list, tuple)) else [value]
    if any(isinstance(v, (bool, np.bool_, str, bytes)) for v in items):
        raise ValueError(f"{name}: expected a number or 18 numbers, got {value!r}")
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number or 18 numbers, got {value!r}") from None
    if a.ndim == 0:
        a = np.full(NQ, float(a))
    if a.shape != (NQ,):
        raise ValueError(f"{name}: expected 18 values (one per coordinate) or a scalar, "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: every value must be finite, got {a.tolist()}")
    if positive and not np.all(a > 0):
        bad = int(np.argmin(a > 0))
        raise ValueError(f"{name}: every value must be > 0, got {a[bad]} at index {bad}")
    a.setflags(write=False)
    return a


# Default gains, the same as config/{id,ismc,dhsmc}.yaml (where the reasoning is written).
LAMBDA = 25.0  # shared error bandwidth Λ (rad/s) of all three laws
# Largest disturbance acceleration per coordinate seen in an ID run under the 3 N m shock
# (m/s², rad/s²), rounded up; the switching gains are 1.5 times it.
DISTURBANCE_BOUND = (2.0, 5.0, 0.5, 40.0, 20.0, 120.0, 250.0, 30.0, 30.0, 150.0, 40.0, 40.0,
                     150.0, 60.0, 30.0, 40.0, 20.0, 10.0)
SWITCHING_GAIN = tuple(1.5 * v for v in DISTURBANCE_BOUND)
LAYER_SLOPE = 100.0  # ds/dt = -slope s inside both SMC boundary layers (1/s)


def _set_arrays(cfg, names):
    for n in names:
        object.__setattr__(cfg, n, per_coordinate(n, getattr(cfg, n)))


@dataclass(frozen=True, eq=False)
class IdConfig:
    """ID gains: K_p [18] (1/s²), K_d [18] (1/s). Critically damped at Λ: K_p = Λ², K_d = 2Λ."""

    kp: object = LAMBDA ** 2
    kd: object = 2.0 * LAMBDA
    controller = "id"

    def __post_init__(self):
        _set_arrays(self, ("kp", "kd"))


@dataclass(frozen=True, eq=False)
class IsmcConfig:
    """ISMC: Λ [18] (1/s), K_i [18] (1/s²), K [18] switching gain (1/s² times units of q),
    φ [18] boundary layer (units of s)."""

    lambda_: object = LAMBDA
    ki: object = LAMBDA ** 2 / 4.0
    k: object = SWITCHING_GAIN
    phi: object = tuple(k / LAYER_SLOPE for k in SWITCHING_GAIN)
    controller = "ismc"

    def __post_init__(self):
        _set_arrays(self, ("lambda_", "ki", "k", "phi"))


@dataclass(frozen=True, eq=False)
class DhsmcConfig:
    """DHSMC, eq. (2), (3), (7) [GEA]: Λ, K₁, K₂, a, b [18] each, q a positive odd integer."""

    lambda_: object = LAMBDA
    k1: object = SWITCHING_GAIN
    k2: object = LAYER_SLOPE
    a: object = tuple(LAYER_SLOPE / k for k in SWITCHING_GAIN)
    b: object = tuple(LAYER_SLOPE / k for k in SWITCHING_GAIN)
    q: int = 1
    controller = "dhsmc"

    def __post_init__(self):
        _set_arrays(self, ("lambda_", "k1", "k2", "a", "b"))
        if isinstance(self.q, bool) or not isinstance(self.q, (int, np.integer)) or \
                self.q < 1 or self.q % 2 == 0:
            raise ValueError(f"q must be a positive odd integer (eq. 2 [GEA]), got {self.q!r}")


CONFIGS = {"dhsmc": DhsmcConfig, "ismc": IsmcConfig, "id": IdConfig}


@dataclass(frozen=True)
class LawOutput:
    """qdd_star [18] desired acceleration; e [18] = q − q_d; ed [18] = q̇ − q̇_d; s [18] the
    sliding variable (ID reports s = ė + Λe with Λ = K_d/2 for comparison)."""

    qdd_star: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    s: np.ndarray


# --- the laws' arithmetic, compiled (issue 24) ---------------------------------------------
# Each kernel does the numpy expression written beside it element by element, in the same
# order, so the numbers are numpy's (some eight numpy calls on 18 values cost ten times the
# arithmetic); the kernels write into arrays the caller made (numba's boxing of an array it
# returns costs more than making one). np.tanh stays numpy's: its vectorized tanh is not
# libm's, so a compiled one would differ in the last bit; arcsinh and pow are libm's in both.

def _vector(name: str, a) -> np.ndarray:
    return as_shape(name, a, (NQ,))


def _outputs(q, qd):
    """(q, q̇ checked [18]; e, ė, s, q̈* [18] to be filled)."""
    return (_vector("q", q), _vector("qd", qd), np.empty(NQ), np.empty(NQ), np.empty(NQ),
            np.empty(NQ))


@njit(cache=True, nogil=True)
def _id_law_kernel(q, qd, ref_q, ref_qd, ref_qdd, kp, kd, e, ed, s, qdd):  # pragma: no cover
    """e = q − q_d, ė = q̇ − q̇_d, q̈* = q̈_d − K_d ė − K_p e, s = ė + (K_d/2) e."""
    for i in range(q.shape[0]):
        e[i] = q[i] - ref_q[i]
        ed[i] = qd[i] - ref_qd[i]
        qdd[i] = ref_qdd[i] - kd[i] * ed[i] - kp[i] * e[i]
        s[i] = ed[i] + 0.5 * kd[i] * e[i]


@njit(cache=True, nogil=True)
def _ismc_kernel(q, qd, ref_q, ref_qd, ref_qdd, integral, lam, ki, k, phi, e, ed, s,
                 qdd):  # pragma: no cover - compiled
    """e, ė; s = ė + Λe + K_i ∫e; q̈* = q̈_d − Λė − K_i e − K clip(s/φ, −1, 1)."""
    for i in range(q.shape[0]):
        e[i] = q[i] - ref_q[i]
        ed[i] = qd[i] - ref_qd[i]
        s[i] = ed[i] + lam[i] * e[i] + ki[i] * integral[i]
        x = s[i] / phi[i]
        sat = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)  # NaN goes through, as np.clip
        qdd[i] = ref_qdd[i] - lam[i] * ed[i] - ki[i] * e[i] - k[i] * sat


@njit(cache=True, nogil=True)
def _dhsmc_surface(q, qd, ref_q, ref_qd, ref_qdd, lam, a, e, ed, s, qdd_r,
                   a_s):  # pragma: no cover - compiled
    """e, ė; s = ė + Λe (eq. 3), q̈_r = q̈_d − Λė (eq. 4) and a s, the argument of tanh."""
    for i in range(q.shape[0]):
        e[i] = q[i] - ref_q[i]
        ed[i] = qd[i] - ref_qd[i]
        s[i] = ed[i] + lam[i] * e[i]
        qdd_r[i] = ref_qdd[i] - lam[i] * ed[i]
        a_s[i] = a[i] * s[i]


@njit(cache=True, nogil=True)
def _add_dhsmc_reaching(s, tanh_a_s, k1, k2, b, q, qdd):  # pragma: no cover - compiled
    """qdd += ṡ = −K₁ tanh(a s) − K₂ |s| asinh(b s^q) (eq. 2), tanh(a s) given; q a float
    (libm's pow, as numpy's s ** q; exact for q = 1)."""
    for i in range(s.shape[0]):
        qdd[i] += -k1[i] * tanh_a_s[i] - k2[i] * abs(s[i]) * math.asinh(b[i] * math.pow(s[i], q))


class _Law:
    """What the three laws share: their gains ``cfg`` and a live change of them."""

    name = ""

    def retune(self, cfg) -> None:
        """New gains from the next `compute` on (a live parameter change, issue 30); the
        law's memory (the ISMC integral) is kept."""
        if type(cfg) is not CONFIGS[self.name]:
            raise ValueError(f"{self.name}: gains must be a {CONFIGS[self.name].__name__}, "
                             f"got {type(cfg).__name__}")
        self.cfg = cfg


class IdLaw(_Law):
    """Inverse dynamics (computed torque) feedback: q̈* = q̈_d − K_d ė − K_p e."""

    name = "id"

    def __init__(self, cfg: IdConfig = IdConfig()):
        self.cfg = cfg

    def reset(self) -> None:
        pass

    def resume(self) -> None:
        pass

    def compute(self, t_s: float, q, qd, ref: Reference) -> LawOutput:
        q, qd, e, ed, s, qdd = _outputs(q, qd)
        _id_law_kernel(q, qd, ref.q, ref.qd, ref.qdd, self.cfg.kp, self.cfg.kd, e, ed, s, qdd)
        return LawOutput(qdd_star=qdd, e=e, ed=ed, s=s)


class IsmcLaw(_Law):
    """Integral sliding mode: s = ė + Λe + K_i∫e, q̈* = q̈_d − Λė − K_i e − K sat(s/φ).

    The integral of e starts at zero at the first call after construction or `reset` and is
    advanced by the explicit Euler rule with the time since the previous call.
    """

    name = "ismc"

    def __init__(self, cfg: IsmcConfig = IsmcConfig()):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(NQ)
        self._t_prev: float | None = None
        self._e_prev = np.zeros(NQ)

    def resume(self) -> None:
        """After a pause in the calls (a stale estimate): keep the integral, but do not
        integrate the last error across the gap."""
        self._t_prev = None

    def compute(self, t_s: float, q, qd, ref: Reference) -> LawOutput:
        q, qd, e, ed, s, qdd = _outputs(q, qd)
        if self._t_prev is not None:
            dt = t_s - self._t_prev
            if dt < 0:
                raise ValueError(f"t_s went backwards: {t_s} after {self._t_prev}; call reset()")
            self._integral = self._integral + dt * self._e_prev
        c = self.cfg
        _ismc_kernel(q, qd, ref.q, ref.qd, ref.qdd, self._integral, c.lambda_, c.ki, c.k, c.phi,
                     e, ed, s, qdd)
        self._t_prev, self._e_prev = float(t_s), e
        return LawOutput(qdd_star=qdd, e=e, ed=ed, s=s)


def dhsmc_reaching(s, cfg: DhsmcConfig) -> np.ndarray:
    """ṡ = −K₁ tanh(a s) − K₂ |s| asinh(b s^q), eq. (2) [GEA], elementwise; s [18]."""
    return -cfg.k1 * np.tanh(cfg.a * s) - cfg.k2 * np.abs(s) * np.arcsinh(cfg.b * s ** cfg.q)


class DhsmcLaw(_Law):
    """Double hyperbolic SMC: q̈* = q̈_r + ṡ_des(s), q̈_r = q̈_d − Λė, eq. (7) [GEA]."""

    name = "dhsmc"

    def __init__(self, cfg: DhsmcConfig = DhsmcConfig()):
        self.cfg = cfg

    def reset(self) -> None:
        pass

    def resume(self) -> None:
        pass

    def compute(self, t_s: float, q, qd, ref: Reference) -> LawOutput:
        c = self.cfg
        q, qd, e, ed, s, qdd = _outputs(q, qd)
        a_s = np.empty(NQ)
        _dhsmc_surface(q, qd, ref.q, ref.qd, ref.qdd, c.lambda_, c.a, e, ed, s, qdd, a_s)
        _add_dhsmc_reaching(s, np.tanh(a_s, out=a_s), c.k1, c.k2, c.b, float(c.q), qdd)
        return LawOutput(qdd_star=qdd, e=e, ed=ed, s=s)


LAWS = {"dhsmc": DhsmcLaw, "ismc": IsmcLaw, "id": IdLaw}


def _check_name(name) -> str:
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")
    return name


def load_law_params(source, *, controller: str | None = None, extra_keys=()):
    """A validated law config from a ROS 2 params file (path), its dict, or a flat dict.

    The file holds ``controller_node: ros__parameters: {controller: <name>, <gains>...}``.
    ``controller`` overrides / supplies the name when the mapping has none. Keys in
    ``extra_keys`` (a node's own parameters) are ignored; any other unknown key raises
    ValueError naming it, as do an unknown controller name, a non-positive gain or an array
    whose length is not 18.
    """
    if isinstance(source, tuple(CONFIGS.values())):
        if controller is not None and controller != source.controller:
            raise ValueError(f"controller {controller!r} given with a {source.controller} config")
        return source
    params = read_params(source, NODE_NAME)
    in_file = params.pop("controller", None)
    if controller is not None and in_file is not None and in_file != controller:
        raise ValueError(f"controller: the parameters are for {in_file!r}, not {controller!r}")
    name = _check_name(controller if controller is not None else in_file)
    cls = CONFIGS[name]
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(params) - known - set(extra_keys))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; known: {sorted(known)}")
    return cls(**{k: v for k, v in params.items() if k in known})


def make_law(name: str, params=None):
    """DhsmcLaw | IsmcLaw | IdLaw from a name and params (config, dict or path; None: defaults)."""
    _check_name(name)
    cfg = CONFIGS[name]() if params is None else load_law_params(params, controller=name)
    return LAWS[name](cfg)
