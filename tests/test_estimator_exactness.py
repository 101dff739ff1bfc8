"""The compiled stance UKF (issue 24) computes what the stance UKF before it computed.

`bench/baseline/stance_ukf_v0` is a frozen copy of the estimator before issue 24 (numpy
steps around smaller compiled kernels). Both filters are fed, call for call, what a
closed-loop run's SensorStream hands the filter (predictions with the applied torque, encoder,
IMU and base pose updates) through the paper's shock, where the encoder updates are gated,
the unmodelled acceleration reopened and the covariance inflated: the counters must be equal
throughout and the numbers equal to rounding.
"""
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from tripod_bringup.closed_loop import ClosedLoop
from tripod_scenario import SensorSpec, load_scenario

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
sys.path.insert(0, str(ROOT / "bench" / "baseline"))
import stance_ukf_v0  # noqa: E402 (the frozen baseline, by path)

# Rounding bounds. The old steps subtract the mean from each sigma point and lose the digits
# of |x|/σ (up to 4e3: the base height, 0.11 m known to 29 µm), ~1e-12 relative; an update
# that shrinks a variance by a factor F (P0 to its posterior: up to ~1e5 at the first encoder
# update, and again after the shock reopens the acceleration) leaves eps·F ~ 2e-11 of it in
# either implementation. Measured over 1.3 s of this run: x 7e-11 of its standard deviation, P 5e-12
# of sqrt(P_ii P_jj), q and q̇ 3e-13 rad (rad/s); the bounds leave 14x, 100x and 30x.
X_OVER_STD = 1e-9
P_OVER_SCALE = 5e-10
Q_RAD = 1e-11


def counters(est) -> dict:
    """The counters both filters have (the causes of re-initializations and the mid-run start
    are new), but the
    consistency window's mean: the old one averaged the gated samples in, the new one leaves
    them out (issue 24), so they differ by design while a gated sample is in the window."""
    c = asdict(est.status)
    c.pop("nis_mean")
    c.pop("reinitializations_by_cause", None)
    c.pop("started_mid_run", None)  # new with Estimator.start_from
    return c


def test_the_compiled_filter_is_the_old_filter_to_rounding():
    scenario = load_scenario(CONFIG / "scenario.yaml")
    sensors = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="ukf", sensors=sensors, seed=2)
    new = loop.estimator
    old = stance_ukf_v0.Estimator(loop.robot, new.config, sensors,
                                  control_period_s=scenario.control_period_s)
    # the old filter gets every call the stream makes on the new one, in the same order
    for name in ("predict", "update_encoders", "update_imu", "update_base_pose"):
        def both(*args, _new=getattr(new, name), _old=getattr(old, name)):
            _old(*args)
            return _new(*args)
        setattr(new, name, both)
    worst = {"x": 0.0, "P": 0.0, "q": 0.0}
    gated, last_gated = 0, 0
    for k in range(700):  # 1.4 s: the shock from 1.0 s to 1.25 s
        loop.step()
        assert counters(new) == counters(old)
        if new.status.gated["encoders"] > gated:
            gated, last_gated = new.status.gated["encoders"], k
        sd = np.sqrt(np.diag(old.P))
        worst["x"] = max(worst["x"], np.max(np.abs(new.x - old.x) / sd))
        worst["P"] = max(worst["P"], np.max(np.abs(new.P - old.P) / np.outer(sd, sd)))
        worst["q"] = max(worst["q"], np.max(np.abs(np.r_[new.q - old.q, new.qd - old.qd])))
    s = new.status
    assert s.disturbance_reopenings > 0 and s.gate_recoveries > 0  # the paths were taken
    assert s.updates["imu"] > 0 and s.updates["base_pose"] > 0
    assert worst["x"] < X_OVER_STD and worst["P"] < P_OVER_SCALE and worst["q"] < Q_RAD, worst
    # the windows' means once neither holds a gated sample: equal to rounding
    assert 700 - last_gated > new.config.consistency_window, last_gated
    assert new.status.nis_mean == pytest.approx(old.status.nis_mean, rel=1e-12)
