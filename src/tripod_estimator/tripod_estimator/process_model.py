"""Process model: the nominal robot's contact dynamics over one control period, for a batch.

x = [q; q̇] (36) at t → x at t + T under the applied torque τ [12] held constant (zero-order
hold, as the plant does), with the three foot contacts with the ground simulated by MuJoCo,
so that the feet constrain the base (DESIGN.md sections 3 and 4). All sigma points go through
``mujoco.rollout`` in one call: no Python round trip per point, and the points are spread over
``threads`` native threads (MuJoCo releases the GIL).

The estimator's copy of the nominal model may be cheaper than the plant (issue 4): a single
step of T instead of T / 1 ms steps, and fewer noslip iterations. Both choices are validated
against the full model by ``bench/estimator.py`` and ``tests/test_ukf.py``.
"""
from __future__ import annotations

import copy

import mujoco
import numpy as np
from mujoco import rollout

from tripod_description import NQ, NU, RobotModel

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)


class ContactDynamicsModel:
    """Batched one-period prediction on a private copy of the nominal `RobotModel`'s MjModel.

    ``substeps`` MuJoCo steps of ``period_s / substeps`` each; ``noslip_iterations`` overrides
    the MJCF's; ``euler`` replaces the
    MJCF's implicitfast integrator by explicit Euler (1 us of 10 cheaper per step);
    ``threads`` = 0 runs on the calling thread. Call ``close()`` (or use ``with``)
    to stop the thread pool.
    """

    def __init__(self, robot: RobotModel, *, period_s: float = 0.002, substeps: int = 1,
                 noslip_iterations: int = 0, euler: bool = True, threads: int = 2):
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps}")
        self.mj = copy.deepcopy(robot.mj)
        self.mj.opt.timestep = period_s / substeps
        self.mj.opt.noslip_iterations = int(noslip_iterations)
        self.mj.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)  # sensors unused
        if euler:
            # explicit Euler: joint damping 0.02 N m s over >= 0.002 kg m² armature makes
            # b·dt/I <= 0.02, far inside the explicit stability bound of 2
            self.mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
            self.mj.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        self.period_s = float(period_s)
        self.substeps = int(substeps)
        self.threads = int(threads)
        self._datas = [mujoco.MjData(self.mj) for _ in range(max(1, self.threads))]
        self._nstate = mujoco.mj_stateSize(self.mj, _STATE_SPEC)
        if self._nstate != 1 + 2 * NQ:
            raise RuntimeError(f"unexpected MuJoCo state size {self._nstate}, want {1 + 2 * NQ}")
        self._pool = rollout.Rollout(nthread=self.threads)
        self._models: list = []
        self._buffers: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _buffers_for(self, n: int):
        if n not in self._buffers:
            self._buffers[n] = (np.zeros((n, self._nstate)),
                                np.zeros((n, self.substeps, NU + NQ)),
                                np.zeros((n, self.substeps, self._nstate)))
            if len(self._models) < n:
                self._models = [self.mj] * n
        return self._buffers[n]

    def propagate(self, X: np.ndarray, tau: np.ndarray, qfrc=None) -> np.ndarray:
        """X [N x 36] states -> [N x 36] states one period later, all under the same τ [12]
        and generalized force ``qfrc`` ([18] or [N x 18]; e.g. an estimated disturbance).

        Rows whose rollout diverged (MuJoCo resets a state with a bad acceleration) come back
        as NaN so that the caller sees them.
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 2 * NQ:
            raise ValueError(f"X: expected shape (N, {2 * NQ}), got {X.shape}")
        tau = np.ascontiguousarray(tau, dtype=np.float64)
        if tau.shape != (NU,):
            raise ValueError(f"tau: expected shape ({NU},), got {tau.shape}")
        if self._pool is None:
            raise RuntimeError("ContactDynamicsModel.propagate after close()")
        n = X.shape[0]
        state0, ctrl, out = self._buffers_for(n)
        state0[:, 0] = 0.0
        state0[:, 1:] = X
        ctrl[:, :, :NU] = tau
        if qfrc is None:
            ctrl[:, :, NU:] = 0.0
        else:
            ctrl[:, :, NU:] = np.asarray(qfrc, dtype=np.float64).reshape(-1, 1, NQ)
        self._pool.rollout(self._models[:n], self._datas, state0, ctrl, nstep=self.substeps,
                           control_spec=_CONTROL_SPEC, state=out, skip_checks=True)
        Xn = out[:, -1, 1:].copy()
        # a reset by MuJoCo after a bad qacc leaves time at 0 instead of period_s
        bad = np.abs(out[:, -1, 0] - self.period_s) > 1e-9
        if bad.any():
            Xn[bad] = np.nan
        return Xn

    def force_response(self, x, tau, *, coordinates=slice(6, NQ)) -> np.ndarray:
        """[m x m] A with Δq̈[c] ≈ A f for a generalized force f on ``coordinates`` c at x.

        One period of finite differences (unit forces, one rollout of m + 1 states): the
        contact-constrained response that a disturbance observer inverts.
        """
        idx = np.arange(NQ)[coordinates]
        m = len(idx)
        F = np.zeros((m + 1, NQ))
        F[np.arange(1, m + 1), idx] = 1.0
        Y = self.propagate(np.tile(np.asarray(x, dtype=np.float64), (m + 1, 1)), tau, F)
        dv = Y[1:, NQ + idx] - Y[0, NQ + idx]
        return dv.T / self.period_s
