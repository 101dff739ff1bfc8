"""The compiled stance UKF (issue 24) computes what the stance UKF before it computed.

The estimator before issue 24 (numpy steps around smaller compiled kernels; bench/baseline.py's
BASELINE_REV, loaded from git) is golden data here: what it computed
(tests/data/stance_ukf_v0.npz, written once from it by tools/make_golden.py, issue 26: the
tests no longer import old code). Both filters are fed, call for call, what a
closed-loop run's SensorStream hands the filter (predictions with the applied torque, encoder,
IMU and base pose updates) through the paper's shock, where the encoder updates are gated,
the unmodelled acceleration reopened and the covariance inflated: the counters must be equal
throughout and the numbers equal to rounding.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_estimator.estimator import Estimator
from tripod_scenario import SensorSpec

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
from make_golden import counter_vector  # noqa: E402 (the one list the golden data were stored by)

CONFIG = ROOT / "config"
# the old filter's run, written once from its revision by tools/make_golden.py
GOLDEN = ROOT / "tests" / "data" / "stance_ukf_v0.npz"
METHODS = ("predict", "update_encoders", "update_imu", "update_base_pose")

# Rounding bounds. The old steps subtract the mean from each sigma point and lose the digits
# of |x|/σ (up to 4e3: the base height, 0.11 m known to 29 µm), ~1e-12 relative; an update
# that shrinks a variance by a factor F (P0 to its posterior: up to ~1e5 at the first encoder
# update, and again after the shock reopens the acceleration) leaves eps·F ~ 2e-11 of it in
# either implementation. Measured over the 1.4 s of this run (every 10th period, and P whole at
# four): x 9e-11 of its standard deviation, P 5e-12 of sqrt(P_ii P_jj), q and q̇ 3e-13 rad
# (rad/s); the bounds leave 11x, 100x and 30x.
X_OVER_STD = 1e-9
P_OVER_SCALE = 5e-10
Q_RAD = 1e-11


def counters(est) -> tuple[list[str], list[int], str]:
    """The counters both filters have (the causes of re-initializations and the mid-run start
    are new), but the consistency window's mean: the old one averaged the gated samples in,
    the new one leaves them out (issue 24), so they differ by design while a gated sample is
    in the window. As tools/make_golden.py stores them: names, values, the last event."""
    return counter_vector(est.status)


def test_the_compiled_filter_is_the_old_filter_to_rounding():
    """The filter before issue 24 was fed, call for call, what a closed-loop run's
    SensorStream handed it (DHSMC on the UKF, seed 2, 1.4 s of the paper scenario: the shock
    from 1.0 s); its counters after every period, its x, diag P, q, q̇ every 10 periods and its
    whole P at four are in the golden file. Today's filter gets the same calls in the same
    order: the counters equal throughout, the numbers equal to rounding."""
    g = np.load(GOLDEN)
    sensors = SensorSpec.from_yaml(CONFIG / "noise.yaml")
    new = Estimator(RobotModel.load(), None, sensors,
                    control_period_s=float(g["control_period_s"]))
    args = {m: iter(g[f"arg_{m}"]) for m in METHODS}
    state_at, full_at = list(g["state_at"]), list(g["full_P_at"])
    names = list(g["counter_names"])
    worst = {"x": 0.0, "P": 0.0, "q": 0.0, "full P": 0.0}
    gated, last_gated = 0, 0
    order, period_of_call = g["order"], g["period_of_call"]
    i, n_periods = 0, len(g["counters"])
    for k in range(n_periods):
        while i < len(order) and period_of_call[i] == k:
            name = METHODS[order[i]]
            getattr(new, name)(next(args[name]))
            i += 1
        got_names, values, last = counters(new)
        assert got_names == names
        assert values == list(g["counters"][k]) and last == g["last_event"][k], k
        if new.status.gated["encoders"] > gated:
            gated, last_gated = new.status.gated["encoders"], k
        if k in state_at:
            j = state_at.index(k)
            sd = np.sqrt(g["P_diag"][j])
            worst["x"] = max(worst["x"], np.max(np.abs(new.x - g["x"][j]) / sd))
            worst["P"] = max(worst["P"], np.max(np.abs(np.diag(new.P) - g["P_diag"][j])
                                                / sd ** 2))
            worst["q"] = max(worst["q"], np.max(np.abs(np.r_[new.q - g["q"][j],
                                                             new.qd - g["qd"][j]])))
        if k in full_at:
            old_P = g["full_P"][full_at.index(k)]
            sd = np.sqrt(np.diag(old_P))
            worst["full P"] = max(worst["full P"],
                                  np.max(np.abs(new.P - old_P) / np.outer(sd, sd)))
    assert i == len(order)  # every call replayed
    print({k: f"{v:.1e}" for k, v in worst.items()})
    s = new.status
    assert s.disturbance_reopenings > 0 and s.gate_recoveries > 0  # the paths were taken
    assert s.updates["imu"] > 0 and s.updates["base_pose"] > 0
    assert worst["x"] < X_OVER_STD and worst["q"] < Q_RAD, worst
    assert worst["P"] < P_OVER_SCALE and worst["full P"] < P_OVER_SCALE, worst
    # the windows' means once neither holds a gated sample: equal to rounding
    assert n_periods - last_gated > new.config.consistency_window, last_gated
