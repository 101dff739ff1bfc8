"""The tripod's state estimator: a UKF on the stance state, the feet as landmarks.

With its three feet on the ground the robot has 9 degrees of freedom, and where its feet stand
is information (issue 14): the encoders and the IMU alone then determine the base pose
relative to the feet, which stay where they landed up to a slow slip. So the filter's state
is not x = [q; q̇] (36) but (DESIGN.md section 4)

    x = [c (15), v (9), a (9)],  c = [p_b, rpy, arm, foot centres x, y],
                                 v = [ṗ_b, d rpy/dt, arm rates],  a: unmodelled acceleration

(`tripod_description.stance`): every sigma point is a configuration with its feet on the
ground, and q, q̇ follow from it by the leg kinematics. On uneven ground the feet are 3-D
landmarks (issue 28; DESIGN.md section 4): x = [c, v, a, h (3)] (36), h the foot centres'
heights (`EstimatorConfig.foot_heights`, see `Estimator`). The foot positions are slowly varying
states (a random walk of the plant's slip); the unmodelled acceleration a, a random walk on
the nine degrees of freedom, takes the paper's disturbance (a shock, then a load, that no
model knows; issue 4 found that without it the shock diverged the filter).

``Estimator(robot_nominal, config, sensors)``: each control period call ``predict(tau)``
with the torque that was applied, then the update of every sensor with a new sample
(``update_encoders``, ``update_imu``, ``update_base_pose``); ``predict_ahead(tau)`` with the
commanded torque, as soon as it is known, makes that prediction before its measurement
arrives (the same numbers, off the critical path). The process model is
`tripod_description.stance_dynamics.StanceDynamics`; the encoder update (leg angles and rates
through the kinematics) and the IMU update (orientation, body rates) are unscented, the base
pose update (linear in x) the exact Kalman update. Each step is one compiled call
(`step_kernels`, issue 24) between the nominal robot's dynamics at the mean (MuJoCo) and
the checks here; the numpy paths of `ukf` remain where a matrix is not positive definite.

Nothing here raises on bad numbers or logs: a non-finite measurement, a gated innovation, a
covariance that lost definiteness are counted in ``status`` and described in the returned
info; x and P stay finite (on failure P is reset to P0). A consistency monitor (issue 19)
averages the normalized innovation squared of the encoder samples the filter took over a
window; when the average is beyond its χ² bound the filter has lost track, says so
(``status.inconsistent``) and re-initializes from the sensors. Re-initializations are
counted by cause (``status.reinitializations_by_cause``); a gated sample, and the one after
predictions whose torque was assumed (samples that never arrived), are no evidence of
inconsistency (issue 24). Wrong shapes raise ValueError (a programming error).

References
----------
.. [GEA] Ghoreishi, Ehyaei, Rahmani: Double hyperbolic sliding mode control based on unscented
   Kalman filter for three-legged mobile manipulator.
.. [BLO] M. Bloesch et al., State estimation for legged robots: consistent fusion of leg
   kinematics and IMU, RSS 2012 (the feet as filter states).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields
from enum import IntEnum

import numpy as np
from scipy.special import chdtri

from tripod_description import ACTUATED, ARM, NQ, NU, RobotModel
from tripod_description.stance import (
    StanceKinematics,
    base_pose_from_feet,
    ground_under_feet,
    standing_foot_heights,
)
from tripod_description.stance_dynamics import NX, NX_HEIGHTS, StanceDynamics
from tripod_estimator import sigma_kernels as kernels
from tripod_estimator import step_kernels as steps
from tripod_estimator.config import NOISE_PARAMETERS, EstimatorConfig, MeasurementNoise
from tripod_estimator.robust import CholeskyPath, symmetrize
from tripod_estimator.state_checks import all_finite, finite_with_positive_variances, standing_state
from tripod_estimator.ukf import BatchedUKF, CovarianceFailure, RobustSigmaPoints
from tripod_scenario import SensorSpec
from tripod_scenario.sensors import BASE_POSE, ENCODERS, IMU, UPDATE_ORDER


class Sx(IntEnum):
    """Estimator state layout (stance coordinates, tripod_description.stance)."""
    BASE_X = 0
    BASE_ROLL = 3
    ARM = 6
    FEET = 9
    BASE_VX = 15
    BASE_ROLL_RATE = 18
    ARM_RATE = 21
    ACCELERATION = 24
    FOOT_HEIGHTS = 33  # when learned (36 states); the 33 states end here


ACCELERATION = slice(Sx.ACCELERATION, Sx.FOOT_HEIGHTS)
ARM_OF_ACTUATED = slice(ARM.start - ACTUATED.start, ARM.stop - ACTUATED.start)  # [9:12]


# Bounds of `Estimator._plausible`: a leg reaches 0.33 m from the base centre (hip circle
# 0.10 m + thigh and shank 0.30 m, flat), the stance stands 0.11 m high; the scenario moves
# the base at centimetres per second and the arm at a few rad/s.
PLAUSIBLE = {"base_height_m": 0.4, "tilt_rad": 1.0, "foot_distance_m": 0.45,
             "speed_m_s": 5.0, "rate_rad_s": 100.0, "acceleration": 1.0e4}

KINEMATIC = slice(0, 24)   # the states with a true value (c, v): NEES is taken over them
#                            (and the foot heights, when learned: x[Sx.FOOT_HEIGHTS:])
BASE_POSE_IDX = np.arange(0, 6, dtype=np.int64)
SENSORS = UPDATE_ORDER  # (the registry's: encoders, imu, base_pose)
# why the filter started over: the consistency monitor, a silence too long to predict across
# (`stream.MAX_GAP_PERIODS`), a state no standing robot can be in, or a caller's request
REINIT_CAUSES = ("inconsistent", "gap", "implausible", "requested")
# a re-initialization takes the base from motion capture when its newest sample is at most
# this many periods old (50 ms: the robot moves centimetres per second, so well under a
# millimetre since; the shipped rate is 100 Hz, a sample every 5 periods)
REANCHOR_MAX_AGE_PERIODS = 25


@dataclass(frozen=True)
class UpdateInfo:
    """What one measurement update did. d2 = yᵀS⁻¹y (NaN if not computed)."""
    sensor: str
    accepted: bool
    gated: bool
    d2: float
    gate_d2: float
    reason: str = ""              # "", "gated", "non-finite measurement", "disabled", ...
    covariance_reset: bool = False


@dataclass(frozen=True)
class PredictInfo:
    ok: bool
    cholesky: CholeskyPath = CholeskyPath.PLAIN
    covariance_reset: bool = False


@dataclass
class EstimatorStatus:
    """Running counters (the core reports, the node logs)."""
    predictions: int = 0
    updates: dict = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    gated: dict = field(default_factory=lambda: dict.fromkeys(SENSORS, 0))
    non_finite_measurements: int = 0
    cholesky_jitter: int = 0
    cholesky_clipped: int = 0
    process_failures: int = 0
    covariance_resets: int = 0
    gate_recoveries: int = 0
    started_mid_run: int = 0       # first samples from a run under way (`start_from`)
    reinitializations: int = 0     # in all, and by cause (`REINIT_CAUSES`) below
    reinitializations_by_cause: dict = field(
        default_factory=lambda: dict.fromkeys(REINIT_CAUSES, 0))
    implausible_states: int = 0    # states no standing robot can be in, started over from
    disturbance_reopenings: int = 0  # gated encoders retried with the acceleration reopened
    predictions_ahead: int = 0     # steps whose prediction was made ahead and taken
    predictions_ahead_missed: int = 0  # steps whose predictions made ahead were all undone
    predictions_ahead_unused: int = 0  # predictions made ahead and not taken (an alternative
    #                                    for a torque not applied: the cost of speculating)
    inconsistent: bool = False     # the last window's NIS average was beyond its bound
    nis_mean: float = float("nan")  # encoders, averaged over the consistency window
    last_event: str = ""


class _Ahead:
    """A prediction made ahead: the torque it assumed (its float64 bytes: equal bytes, equal
    torque bit for bit), what it returned, and the filter after it (the one `predict` takes
    when that torque was applied), taken only once another alternative is predicted (while
    it is the last one made, the filter holds it)."""
    __slots__ = ("tau", "info", "after")

    def __init__(self, tau: bytes, info: "PredictInfo"):
        self.tau, self.info, self.after = tau, info, None


_AHEAD_COUNTERS = ("predictions_ahead", "predictions_ahead_missed", "predictions_ahead_unused")


def _copy_status(status: EstimatorStatus) -> EstimatorStatus:
    """A copy of the counters that shares nothing mutable (a third of `copy.copy`'s cost:
    predicting ahead takes one per prediction)."""
    st = object.__new__(EstimatorStatus)
    st.__dict__.update(status.__dict__)
    st.updates, st.gated = dict(status.updates), dict(status.gated)
    st.reinitializations_by_cause = dict(status.reinitializations_by_cause)
    return st


def _check(name: str, a, n: int) -> np.ndarray:
    """a as a C-contiguous float64 vector of n (what the compiled steps take)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


_PREDICTED = PredictInfo(ok=True)  # (frozen: the common result, shared)


class Estimator:
    """The stance UKF on the nominal robot; R from the sensor specification ``sensors``.

    The feet's heights (issue 28). Each foot centre's height starts where the start
    configuration ``q0``'s leg kinematics put it (`ground_under_feet`), sunk as the nominal
    robot's soft contacts let a loaded sphere sink (`standing_foot_heights`). Then, by
    ``config.foot_heights``:

    - held: the heights stay those of the start (the 33-state filter);
    - learned: they are three more states, x[33:36] (`Sx.FOOT_HEIGHTS`): a random walk of
      ``q_foot_height_m`` per period, P0 ``p0_foot_height_m``. The encoders measure the feet
      relative to the base, the IMU the base's tilt: together the heights relative to one
      another and to the base. Their common height with the base's is unobservable without
      motion capture (no sensor measures a height above the world), and stays where the
      start put it, the base's larger P0 taking the difference (a foot started 2 mm too
      high leaves all three 0.67 mm high, and the base with them; tests/test_foot_heights.py);
    - auto (the default): learned where the start configuration's grounds are further apart
      than ``foot_height_tolerance_m`` (1 mm: the ground of uneven terrain or a slope, never
      rounding), held on level ground, where the 33-state filter's numbers are kept bit for
      bit and its cost (issue 24's budget) is not raised.

    Why a random walk, and how much. On ground level under a foot rolling keeps its centre
    at its height (the models' assumption, `StanceKinematics`); what changes it is rolling on
    a slope s, r ω tan s (r = 15 mm, the shank's ω up to ~0.3 rad/s in the scenario: 0.8 mm/s
    on 10°, 1.6 µm a period while the base moves), and the sphere sinking deeper or less into
    the soft contact as the load moves between the feet (the 0.45 mm sink changes by a
    fraction of itself over seconds). The plant's foot centres change by 2-3 µm a period
    (the standard deviation of their steps, flat, 3 cm rough or 10° slope), by ~0.1 mm over
    the scenario's 5 s on level pads and by 0.8-2.0 mm on the 10° slope: 2 µm a period (as
    the feet's slip) is the first, and a random walk of it reaches 0.1 mm in 5 s. A larger
    one (1e-5) measured no better on the slope (base x-y RMSE 0.227 mm against 0.224) and
    worse on rough ground (0.167 against 0.148). Why last in x: the 33 states' layout is
    then a prefix of the 36 (every index and every kernel the same; the shapes tell the
    kernels whether the heights are states).
    """

    def __init__(self, robot_nominal: RobotModel, config: EstimatorConfig | None = None,
                 sensors: SensorSpec | None = None, *, control_period_s: float = 0.002,
                 q0=None, qd0=None):
        self.config = cfg = config if config is not None else EstimatorConfig()
        self.sensors = sensors if sensors is not None else SensorSpec()
        self.robot = robot_nominal
        q_start = robot_nominal.stance_q() if q0 is None else _check("q0", q0, NQ)
        # the feet as 3-D landmarks: where the nominal robot's soft contacts let them sink when
        # standing at its keyframe, moved by the heights at which the start configuration's
        # leg kinematics put them (issue 28: uneven ground; at the keyframe a difference of
        # exactly 0, the numbers of flat ground). Held or learned: see the class docstring.
        ground = ground_under_feet(robot_nominal, q_start)
        self._standing = standing_foot_heights(robot_nominal)
        self.kinematics = StanceKinematics(
            robot_nominal, foot_heights=self._standing + ground, ground_heights=ground)
        self.learns_foot_heights = cfg.foot_heights == "learned" or (
            cfg.foot_heights == "auto" and float(np.ptp(ground)) > cfg.foot_height_tolerance_m)
        self.nx = nx = NX_HEIGHTS if self.learns_foot_heights else NX
        self.model = StanceDynamics(robot_nominal, self.kinematics, period_s=control_period_s)
        points = RobustSigmaPoints(nx, cfg.alpha, cfg.beta, cfg.kappa,
                                   jitter=cfg.cholesky_jitter, min_eigenvalue=cfg.min_eigenvalue)
        self.ukf = BatchedUKF(nx, control_period_s, points, self.model.propagate)
        self._set_noise(cfg)
        self._P0 = cfg.P0(self.learns_foot_heights)
        # what the compiled steps take (`step_kernels`): the sigma points' scale n + λ, the
        # legs' constants, the period
        self._scale = float(points.alpha ** 2 * (nx + points.kappa))
        self._legs = self.kinematics.legs
        self._period_s = float(control_period_s)
        self._plausible_limits = tuple(float(PLAUSIBLE[k]) for k in (
            "base_height_m", "tilt_rad", "foot_distance_m", "speed_m_s", "rate_rad_s",
            "acceleration"))
        # χ² quantiles: chdtri(k, p) is what scipy.stats.chi2.isf(p, k) computes (scipy.stats
        # cost the estimator node a second of start-up to import)
        self._gate = {name: float(chdtri(MeasurementNoise.dof(name), cfg.gate_probability))
                      for name in SENSORS}
        # A consistent filter's encoder NIS averages its 24 dof; under the paper's shock it
        # reaches ~35 over 50 updates (the unmodelled acceleration is caught within a few
        # periods), a filter that lost track stays far above: a bound of 3 x 24 tells them apart
        self._nis_bound = cfg.consistency_nis_factor * MeasurementNoise.dof("encoders")
        self._nis: deque[float] = deque(maxlen=cfg.consistency_window)
        self._tau = np.zeros(NU)
        self._before: tuple | None = None  # the filter before the predictions made ahead
        self._ahead: dict[str, _Ahead] = {}  # by alternative ("command", "held")
        self.status = EstimatorStatus()
        self._warm_up(robot_nominal.stance_q())
        self.status = EstimatorStatus()
        self.initialize(q_start, np.zeros(NQ) if qd0 is None else qd0)

    def _set_noise(self, cfg: EstimatorConfig) -> None:
        """Q [n x n] and the measurement noise (R) of ``cfg``."""
        self.config = cfg
        self.noise = n = cfg.noise(self.sensors)
        self.ukf.Q = np.ascontiguousarray(cfg.Q(self.learns_foot_heights), dtype=np.float64)
        self._R_enc = np.diag(n.std("encoders") ** 2)  # (the IMU's and pose's: per state)

    def retune_noise(self, cfg: EstimatorConfig) -> None:
        """Q and R of ``cfg`` from the next prediction and update on (a live change of the
        ``q_*`` and ``r_*`` parameters, issue 30); the state and its covariance are kept.
        Raises ValueError if ``cfg`` differs from the current config in anything else."""
        other = [f.name for f in fields(cfg) if f.name not in NOISE_PARAMETERS
                 and getattr(cfg, f.name) != getattr(self.config, f.name)]
        if other:
            raise ValueError(f"retune_noise changes Q and R only, got new {', '.join(other)}")
        self._set_noise(cfg)

    def _warm_up(self, q0: np.ndarray) -> None:
        """Run each step once at construction (the filter is initialized afterwards): the
        compiled kernels load and each path runs before the first control period instead of
        in it (issue 10: in a free run the first prediction took 6 ms, three periods)."""
        self.initialize(q0, np.zeros(NQ))
        self.predict(np.zeros(NU))
        self.update_encoders(np.concatenate([q0[NQ - NU:], np.zeros(NU)]))
        self.update_imu(np.r_[1.0, np.zeros(9)])
        self.update_base_pose(np.r_[q0[:3], 1.0, np.zeros(3)])

    # --- state ---------------------------------------------------------------------------
    def initialize(self, q, qd, P0=None) -> None:
        """Set the state from generalized coordinates (q, q̇) [18] each (the feet where
        their leg kinematics put them, their heights too when learned, sunk as at the start;
        no unmodelled acceleration) and P = P0."""
        self._settle()
        q, qd = _check("q", q, NQ), _check("qd", qd, NQ)
        c, v = self.kinematics.stance_of(q, qd)
        parts = [c[0], v[0], np.zeros(9)]
        if self.learns_foot_heights:
            parts.append(self._standing + ground_under_feet(self.robot, q))
        self.ukf.x = np.concatenate(parts)
        P0 = self._P0 if P0 is None else np.asarray(P0, dtype=np.float64)
        if P0.shape != (self.nx, self.nx):
            raise ValueError(f"P0: expected shape ({self.nx}, {self.nx}), got {P0.shape}")
        self.ukf.P = symmetrize(P0)
        self._x_good = self.ukf.x.copy()
        q_act = np.asarray(q, dtype=np.float64)[NQ - NU:]
        self._last_encoders = np.concatenate([q_act, np.zeros(NU)])  # until the first sample
        self._last_pose, self._pose_age = None, 0  # the newest base pose sample, periods old
        self._consecutive = dict.fromkeys(SENSORS, 0)
        self._assumed_torque = False  # a prediction since the last encoder update assumed τ
        self._nis.clear()
        self._generalized = None

    @property
    def summary(self) -> str:
        """What this filter estimates, in a line (the node says it at start)."""
        heights = ", their heights learned" if self.learns_foot_heights else ""
        return f"UKF on the stance state ({self.nx} states, the feet as landmarks{heights})"

    @property
    def x(self) -> np.ndarray:
        """[33] the stance state (a copy); [36] with the foot heights learned."""
        return self.ukf.x.copy()

    @property
    def P(self) -> np.ndarray:
        """[33x33] its covariance (a copy); [36x36] with the foot heights learned."""
        return self.ukf.P.copy()

    @P.setter
    def P(self, P) -> None:
        P = np.asarray(P, dtype=np.float64)
        if P.shape != (self.nx, self.nx):
            raise ValueError(f"P: expected shape ({self.nx}, {self.nx}), got {P.shape}")
        self._settle()
        self.ukf.P = P.copy()

    def _full(self):
        """(q, q̇) of the current x, computed once per x (keyed by the array itself: x is
        replaced, never written in place, also when set from outside)."""
        x = self.ukf.x
        if self._generalized is None or self._generalized[0] is not x:
            self._generalized = (x, *self.model.generalized(x))
        return self._generalized[1:]

    @property
    def q(self) -> np.ndarray:
        """[18] the generalized coordinates of the estimate (leg angles by the kinematics)."""
        return self._full()[0].copy()

    @property
    def qd(self) -> np.ndarray:
        """[18] their rates (leg rates by the rolling contacts)."""
        return self._full()[1].copy()

    @property
    def pose_covariance(self) -> np.ndarray:
        """[6x6] covariance of the base pose (x, y, z, roll, pitch, yaw)."""
        return self.ukf.P[0:6, 0:6].copy()

    @property
    def twist_covariance(self) -> np.ndarray:
        """[6x6] covariance of (ṗ_b, d rpy/dt)."""
        return self.ukf.P[Sx.BASE_VX:Sx.ARM_RATE, Sx.BASE_VX:Sx.ARM_RATE].copy()

    @property
    def foot_centres(self) -> np.ndarray:
        """[3x3] estimated world foot centres, the 3-D landmarks: x, y filtered (the feet
        roll and slip), z the heights, learned or held at the start configuration's (see the
        class docstring)."""
        return self.kinematics.foot_centres(self._stance_position(self.ukf.x))[0]

    def _stance_position(self, x: np.ndarray) -> np.ndarray:
        """c [15] of x, or [18] with the foot heights when they are states."""
        if self.learns_foot_heights:
            return np.concatenate([x[:15], x[Sx.FOOT_HEIGHTS:]])
        return x[:15]

    @property
    def acceleration(self) -> np.ndarray:
        """[9] the estimated unmodelled acceleration on the stance velocities."""
        return self.ukf.x[ACCELERATION].copy()

    @property
    def std(self) -> np.ndarray:
        """[33] (or [36]) square roots of the diagonal of P."""
        return np.sqrt(np.maximum(np.diag(self.ukf.P), 0.0))

    def close(self) -> None:
        """Nothing to release (kept so that callers may use ``with``)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- failure handling ----------------------------------------------------------------
    def _reset_covariance(self, why: str) -> None:
        if not np.isfinite(self.ukf.x).all():
            self.ukf.x = self._x_good.copy()
        self.ukf.P = self._P0.copy()
        self.status.covariance_resets += 1
        self.status.last_event = f"covariance reset: {why}"

    def _healthy(self) -> bool:
        return finite_with_positive_variances(self.ukf.x, self.ukf.P)

    def _count_path(self) -> CholeskyPath:
        path = self.ukf.points_fn.last_path
        if path == CholeskyPath.JITTER:
            self.status.cholesky_jitter += 1
        elif path == CholeskyPath.CLIPPED:
            self.status.cholesky_clipped += 1
        return path

    def _plausible(self, x: np.ndarray) -> bool:
        """Whether x is a state a standing robot can be in: finite, the base above the ground
        within a leg's reach of every foot and not tipped over, speeds and the unmodelled
        acceleration within `PLAUSIBLE` (far beyond any motion of the scenario, far below
        the values of a filter that lost track, which run away by orders of magnitude)."""
        return standing_state(x, *self._plausible_limits)

    def _guard(self, event: str) -> None:
        """After every step: a state no standing robot can be in is not published on; the
        filter starts over from the sensors at once (the last encoder sample, the feet of the
        last plausible state)."""
        if self._plausible(self.ukf.x):
            self._x_good = self.ukf.x  # (replaced, never written in place: no copy)
            return
        self.status.implausible_states += 1
        if self._before is not None:
            # a prediction made ahead: the restart below settles it, and is not undone
            # (`predict_ahead`), so this step's counts stand as `predict` leaves them
            kept = _copy_status(self.status)
            self._settle()
            for key in _AHEAD_COUNTERS:
                setattr(kept, key, getattr(self.status, key))
            self.status = kept
        after = event if event == "predict" else f"{event} update"
        self.reinitialize_from(self._last_encoders, f"implausible state after {after}",
                               cause="implausible")

    # --- prediction ----------------------------------------------------------------------
    def predict(self, tau, *, assumed: bool = False) -> PredictInfo:
        """One control period under the applied torque τ [12] (zero-order hold); if
        `predict_ahead` made it already with this τ (bit for bit), that prediction is kept.

        ``assumed``: no sample told the torque of this period (a sample that never arrived:
        τ is the next one's). The prediction may then be off by more than Q allows, and the
        next encoder sample the gate rejects is taken as that error, not as an outlier: at
        once with the covariance inflated (the gate recovery), never as an inconsistency."""
        tau = _check("tau", tau, NU)
        self._pose_age += 1
        if assumed:
            self._assumed_torque = True
        if self._ahead:
            key = tau.tobytes()
            for ahead in self._ahead.values():
                if ahead.tau == key:
                    if ahead is not self._last_ahead:
                        self._restore(ahead.after)
                    unused = len(self._ahead) - 1
                    self._before, self._ahead = None, {}
                    self.status.predictions_ahead += 1
                    self.status.predictions_ahead_unused += unused
                    return ahead.info
            self._settle()
        return self._predict(tau)

    def predict_ahead(self, tau, alternative: str = "command") -> PredictInfo:
        """The coming period's prediction, made now with the torque τ [12] commanded for it,
        so that when its measurement arrives only the updates stand between the sample and
        its estimate (issue 10: the predict is then off the critical path). The next
        `predict` keeps it when it is given the same τ (what the plant applied, as
        /joint_states reports it) and goes back to the filter as it was before otherwise
        (another torque was applied: a late command, a saturated or delayed one); any other
        change of the filter first goes back the same way. Until then x, P and ``status``
        are those of the last prediction made. Exact: the same call as `predict` on the same
        state.

        Each ``alternative`` (a name) holds one prediction, from the same filter: a second
        one for the torque the plant holds when the command comes too late (``"held"``, see
        `SensorStream.predict_held`) lets `predict` keep whichever was applied; a new τ for
        an alternative replaces its prediction."""
        tau = _check("tau", tau, NU)
        key = tau.tobytes()
        for ahead in self._ahead.values():
            if ahead.tau == key:
                return ahead.info  # this torque is predicted already (a re-sent answer)
        if self._before is None:
            self._before = self._snapshot()
        else:
            last = self._last_ahead
            if last is not self._ahead.get(alternative) and last.after is None:
                last.after = self._snapshot()  # (the filter holds it until now)
            self._restore(self._before)
            self.status.predictions_ahead_unused += alternative in self._ahead
        info = self._predict(tau)
        if self._before is None:
            # the prediction re-initialized the filter (`_guard`) or reset its covariance,
            # which settled the predictions made ahead: that restart cannot be undone, so it
            # is what every alternative predicts from now (as `predict` would have done it)
            self._before = self._snapshot()
        self._ahead.pop(alternative, None)  # (re-inserted last: the filter holds it now)
        self._ahead[alternative] = _Ahead(key, info)
        return info

    @property
    def _last_ahead(self) -> _Ahead | None:
        """The prediction made ahead that x, P and ``status`` hold now."""
        return next(reversed(self._ahead.values())) if self._ahead else None

    def _snapshot(self) -> tuple:
        """Everything a prediction changes (arrays are replaced, never written in place)."""
        u = self.ukf
        return (u.x, u.P, u.points_fn.last_path, _copy_status(self.status), self._x_good,
                self._generalized, tuple(self._nis))

    def _restore(self, snapshot: tuple) -> None:
        """Back to a snapshot (which stays valid: restored again, it gives the same filter)."""
        u, previous = self.ukf, self.status
        (u.x, u.P, u.points_fn.last_path, status, self._x_good, self._generalized,
         nis) = snapshot
        self.status = _copy_status(status)
        for key in _AHEAD_COUNTERS:  # what speculating did is counted, never undone
            setattr(self.status, key, getattr(previous, key))
        self._nis.clear()
        self._nis.extend(nis)

    def _settle(self) -> None:
        """Predictions made ahead and not taken by `predict` are undone before the filter
        changes otherwise (an update without a predict, a re-initialization, a new P)."""
        if self._before is not None:
            unused = len(self._ahead)
            self._restore(self._before)
            self._before, self._ahead = None, {}
            self.status.predictions_ahead_missed += 1
            self.status.predictions_ahead_unused += unused

    def _predict(self, tau: np.ndarray) -> PredictInfo:
        self.status.predictions += 1
        # (q, q̇) of the mean: those of the estimate just published, if it was (`_full`)
        generalized = self._full()
        self._generalized = None
        u = self.ukf
        x_before, P_before = u.x, u.P  # (replaced, never written in place: no copies)
        vdot = np.ascontiguousarray(self.model.acceleration(u.x, tau, generalized))
        reset = False
        finite = all_finite(vdot)
        if finite:
            try:
                u.x, u.P = self._predict_points(vdot)
            except CovarianceFailure:
                self._reset_covariance("non-finite covariance in predict")
                self.ukf.x, reset = x_before, True
        path = u.points_fn.last_path
        if path != CholeskyPath.PLAIN:
            self._count_path()
        if not finite or not self._healthy():
            # no usable prediction: keep the state, grow the covariance by Q
            self.status.process_failures += 1
            self.status.last_event = "process model failure"
            self.ukf.x, self.ukf.P = x_before, symmetrize(P_before + self.ukf.Q)
            if not self._healthy():
                self._reset_covariance("process model failure")
                reset = True
            return PredictInfo(ok=False, cholesky=path, covariance_reset=reset)
        self._guard("predict")
        if path == CholeskyPath.PLAIN and not reset:
            return _PREDICTED
        return PredictInfo(ok=True, cholesky=path, covariance_reset=reset)

    def _sigma_points(self) -> tuple[np.ndarray, bool]:
        """(the sigma points of (x, P), whether they are the plain Cholesky factor's): the
        compiled kernel, and where P has none the robust square root of
        `ukf.RobustSigmaPoints` (jitter, clipping; raises CovarianceFailure for a non-finite
        P)."""
        u = self.ukf
        sig, ok = kernels.sigma_points(u.x, u.P, self._scale)
        if ok:
            u.points_fn.last_path = CholeskyPath.PLAIN
            return sig, True
        return u.points_fn.sigma_points(u.x, u.P), False

    def _predict_points(self, vdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x⁻, P⁻): the unscented prediction under v̇ [9] (`step_kernels.predict_moments`).
        Robust sigma points stand for the jittered or clipped covariance UᵀU / (n + λ), not
        for P: that one is given with them."""
        u = self.ukf
        sig, plain = self._sigma_points()
        P = u.P
        if not plain:
            U = sig[1:self.nx + 1] - sig[0]
            P = np.ascontiguousarray(U.T @ U / self._scale)
        return steps.predict_moments(sig, vdot, self._period_s, self._legs, u.Wm, u.Wc, P, u.Q)

    # --- updates ---------------------------------------------------------------------------
    def _update(self, sensor: str, z: np.ndarray, apply) -> UpdateInfo:
        gate = self._gate[sensor]
        if self._before is not None:
            self._settle()
        if not all_finite(z):
            self.status.non_finite_measurements += 1
            return UpdateInfo(sensor, False, False, float("nan"), gate, "non-finite measurement")
        self._generalized = None
        x_before, P_before = self.ukf.x, self.ukf.P  # (replaced, never written in place)
        reset = False
        try:
            applied, d2 = apply(gate)
            if self.ukf.points_fn.last_path != CholeskyPath.PLAIN:
                self._count_path()
            if not applied and sensor == "encoders" and self._reopen_disturbance():
                # an innovation no noise explains, on the encoders: most likely a step of the
                # unmodelled force (the paper's shock). Reopen the acceleration states to
                # their initial uncertainty and try again (an outlier stays gated).
                applied, d2 = apply(gate)
            if not applied and (self._consecutive[sensor] + 1 > self.config.gate_max_consecutive
                                or sensor == "encoders" and self._assumed_torque):
                # Rejected again: not an outlier but a model that lost track (or, after
                # predictions with an assumed torque, a prediction that erred). Fading memory:
                # scale P by d²/gate so that this innovation sits on the gate, then accept it.
                self.ukf.P = self.ukf.P * min(d2 / gate, self.config.gate_max_inflation)
                self.status.gate_recoveries += 1
                self.status.last_event = f"{sensor}: covariance inflated, d2={d2:.1f}"
                reset = True
                applied, _ = apply(np.inf)
        except CovarianceFailure:
            self._reset_covariance(f"non-finite covariance in {sensor} update")
            self.ukf.x = x_before
            return UpdateInfo(sensor, False, False, float("nan"), gate, "covariance failure", True)
        if not self._healthy():
            self.ukf.x, self.ukf.P = x_before, P_before
            self._reset_covariance(f"{sensor} update produced a non-finite state")
            return UpdateInfo(sensor, False, False, d2, gate, "numerical failure", True)
        if applied:
            self._consecutive[sensor] = 0
            self.status.updates[sensor] += 1
            self._guard(sensor)
            return UpdateInfo(sensor, True, False, d2, gate, "", reset)
        self._consecutive[sensor] += 1
        self.status.gated[sensor] += 1
        self.status.last_event = f"{sensor} gated: d2={d2:.1f} > {gate:.1f}"
        return UpdateInfo(sensor, False, True, d2, gate, "gated", reset)

    def _reopen_disturbance(self) -> bool:
        """P of the unmodelled acceleration back to P0 (decorrelated); False if it is there
        already (nothing to gain from another try)."""
        a = ACCELERATION
        P0a = self._P0[a, a]
        if np.all(np.diag(self.ukf.P)[a] >= 0.5 * np.diag(P0a)):
            return False
        P = self.ukf.P.copy()
        P[a, :], P[:, a] = 0.0, 0.0
        P[a, a] = P0a
        self.ukf.P = P
        self.status.disturbance_reopenings += 1
        return True

    def _correct(self, h, z, R, wrap, gate) -> tuple[bool, float]:
        """One unscented correction: sigma points, ``h(sig)`` (a compiled measurement function
        of `step_kernels`), `sigma_kernels.unscented_correction`."""
        u = self.ukf
        sig, _ = self._sigma_points()
        out = kernels.unscented_correction(sig, h(sig), u.x, u.P, z, R, u.Wm, u.Wc, wrap, gate)
        return u.take_correction(*out, gate_d2=gate)

    def _encoder_h(self, sig: np.ndarray) -> np.ndarray:
        return steps.encoder_h(sig, self._legs)

    def update_encoders(self, z) -> UpdateInfo:
        """z [24] = [q_act (12), q̇_act (12)]: the leg angles and rates through the stance
        kinematics (unscented), the arm directly. Feeds the consistency monitor."""
        z = _check("encoders z", z, ENCODERS.size)
        if all_finite(z):
            self._last_encoders = z.copy()
        assumed = self._assumed_torque
        info = self._update("encoders", z, lambda gate: self._correct(
            self._encoder_h, z, self._R_enc, steps.ENCODERS_WRAP, gate))
        if info.reason == "non-finite measurement":
            return info
        self._assumed_torque = False
        if info.accepted and not assumed:
            self._monitor(info.d2, z)
        return info

    def _monitor(self, d2: float, z: np.ndarray) -> None:
        """Consistency: the window mean of the encoders' NIS against its χ² bound.

        The window holds the samples the filter took (also those taken after the gate
        recovery inflated P, with the innovation that made it necessary), but for the first
        after predictions with an assumed torque (missing samples: its innovation is what
        the periods without a sample hid, not the filter's error); a sample the gate rejected
        is an outlier already dealt with. Neither is evidence that the filter lost track
        (issue 24: one such sample after a late period re-initialized the filter)."""
        self._nis.append(d2)
        if len(self._nis) < self._nis.maxlen:
            return
        self.status.nis_mean = sum(self._nis) / len(self._nis)  # (np.mean: 10 us)
        self.status.inconsistent = self.status.nis_mean > self._nis_bound
        if self.status.inconsistent:
            self.reinitialize_from(z, f"inconsistent (encoder NIS mean "
                                      f"{self.status.nis_mean:.1f} > {self._nis_bound:.1f})",
                                   cause="inconsistent")

    def reinitialize_from(self, z_enc, reason: str, *, cause: str = "requested") -> None:
        """Start over from the sensors (`_from_sensors`), counted by ``cause``
        (`REINIT_CAUSES`)."""
        if cause not in REINIT_CAUSES:
            raise ValueError(f"cause: expected one of {REINIT_CAUSES}, got {cause!r}")
        self._from_sensors(z_enc)
        self.status.reinitializations += 1
        self.status.reinitializations_by_cause[cause] += 1
        self.status.last_event = f"{reason}: re-initialized from the sensors"

    def start_from(self, z_enc) -> None:
        """Start from the sensors a filter whose first sample comes from a run under way (a
        restarted estimator: the robot is not at the stance keyframe it was built at;
        issue 25). Not a re-initialization (nothing lost track): counted in
        ``status.started_mid_run``."""
        self._from_sensors(z_enc)
        self.status.started_mid_run += 1
        self.status.last_event = "started mid-run: initialized from the sensors"

    def _from_sensors(self, z_enc) -> None:
        """The state from the sensors: with a recent motion-capture sample (`_pose_is_recent`)
        the base pose is its pose and the feet are where the encoders' leg angles put them
        from there; without one the feet stay where the estimate had them (the landmarks:
        nothing else says where the robot stands) and the base pose is the one the leg angles
        give on those feet (`base_pose_from_feet`); the arm from the encoders; velocities and
        acceleration zero, P = P0. A fresh start: the gate's count of rejections in a row
        starts again too (the first rejection of the new filter is an outlier, not "again": a
        re-initialized filter inflated P0 at its second sample and started over at once)."""
        self._settle()
        angles, rates = ENCODERS.split(z_enc)  # [12] each, ACTUATED_JOINTS' order
        x = self.ukf.x.copy() if self._plausible(self.ukf.x) else self._x_good.copy()
        if self._pose_is_recent():
            # motion capture says where the base is: the feet go where the legs put them
            # from there (the landmarks re-anchored; a filter whose feet drifted with its
            # base would otherwise start over as lost as it was, sample after sample)
            x[Sx.BASE_X:Sx.ARM], _ = steps.base_pose_measurement(
                x, self._last_pose, self.noise.base_position_m, self.noise.base_orientation_rad)
            q = np.zeros(NQ)
            q[:6], q[6:] = x[Sx.BASE_X:Sx.ARM], angles
            x[Sx.FEET:Sx.BASE_VX] = self.robot.feet_fk(q)[:, :2].reshape(6)
        else:
            feet = self.kinematics.foot_centres(self._stance_position(x))[0]
            x[Sx.BASE_X:Sx.ARM] = base_pose_from_feet(self.robot, feet, angles)
        x[Sx.ARM:Sx.FEET] = angles[ARM_OF_ACTUATED]
        x[Sx.BASE_VX:Sx.FOOT_HEIGHTS] = 0.0  # (the heights, when states, stay: landmarks)
        x[Sx.ARM_RATE:Sx.ACCELERATION] = rates[ARM_OF_ACTUATED]
        if not np.isfinite(x).all():
            x = self._x_good.copy()
        self.ukf.x, self.ukf.P = x, self._P0.copy()
        self._generalized = None
        self._nis.clear()
        self._consecutive = dict.fromkeys(SENSORS, 0)
        self._assumed_torque = False

    def _pose_is_recent(self) -> bool:
        """Whether a base pose sample (motion capture) came within `REANCHOR_MAX_AGE_PERIODS`
        and the filter takes the sensor."""
        return (self.config.use_base_pose and self._last_pose is not None
                and self._pose_age <= REANCHOR_MAX_AGE_PERIODS)

    def update_imu(self, z) -> UpdateInfo:
        """z [10] = [quaternion w,x,y,z, gyro (3, base frame), accelerometer (3)].

        Uses orientation (as roll, pitch, yaw) and angular velocity ω_b = E_b(rpy)·(d rpy/dt),
        an unscented update. The accelerometer is not used: it depends on q̈, which is not in
        the state, and the tilt it would tell is measured directly by the orientation.
        """
        z = _check("imu z", z, IMU.size)
        n = self.noise
        if not self.config.use_imu:
            return UpdateInfo("imu", False, False, float("nan"), float(self._gate["imu"]),
                              "disabled")
        if self._before is not None:
            self._settle()  # (R is taken at the mean the update corrects)
        zr, R = steps.imu_measurement(self.ukf.x, z, n.imu_orientation_rad, n.imu_gyro_rad_s)
        return self._update("imu", zr, lambda gate: self._correct(
            steps.imu_h, zr, R, steps.IMU_WRAP, gate))

    def update_base_pose(self, z) -> UpdateInfo:
        """z [7] = [position (3), quaternion w,x,y,z]: linear in x after quaternion -> rpy."""
        z = _check("base_pose z", z, BASE_POSE.size)
        n = self.noise
        if all_finite(z):
            self._last_pose, self._pose_age = z.copy(), 0
        if not self.config.use_base_pose:
            return UpdateInfo("base_pose", False, False, float("nan"),
                              float(self._gate["base_pose"]), "disabled")
        if self._before is not None:
            self._settle()  # (R is taken at the mean the update corrects)
        zr, R = steps.base_pose_measurement(self.ukf.x, z, n.base_position_m,
                                            n.base_orientation_rad)
        return self._update("base_pose", zr, lambda gate: self.ukf.take_linear_correction(
            *kernels.linear_correction(self.ukf.x, self.ukf.P, zr, BASE_POSE_IDX, R,
                                       steps.POSE_WRAP, gate),
            idx=BASE_POSE_IDX, R=R, gate_d2=gate))

    def step(self, tau, measurements) -> list[UpdateInfo]:
        """predict(tau), then every sensor present in ``measurements`` (fields may be None)."""
        self.predict(tau)
        infos = []
        for name in UPDATE_ORDER:  # the measurement model of each: update_<name>
            z = getattr(measurements, name, None)
            if z is not None:
                infos.append(getattr(self, f"update_{name}")(z))
        return infos
