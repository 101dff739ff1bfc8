"""Whole-scenario regressions with the UKF (issue 26, item 1): the science the README claims.

The full paper scenario (7.3 s: the square, the arm, the 3 N m shock from 1.0 to 1.25 s and
the 1.5 N m load from 1.5 s), lock-step `ClosedLoop` runs of the sweep's own cell
(`sweep_grid.run_cell`: the shipped config/*.yaml, seeded noise), seeds 0 and 1, every law on
the UKF, DHSMC on the raw sensors at the nominal noise and at twice the encoder noise. The
ten runs are made once per module (about 18 s of CPU: too much for `-m core`, which already
takes ~90 s here, so they carry the `scenario` marker, run by `make test`).

Every bound below states what it was measured at (these very cells on the code of commit
6de1dc6) and why its margin.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tripod_bringup.sweep.grid import Cell, SweepBase, run_cell
from tripod_controller.laws import CONTROLLERS

pytestmark = pytest.mark.scenario

CONFIG = Path(__file__).resolve().parents[2] / "config"
SEEDS = (0, 1)
N_PERIODS = 3650  # 7.3 s at 2 ms: the whole scenario ran


def _cell(law: str, estimator: str, seed: int, noise: float = 1.0) -> Cell:
    return Cell(controller=law, estimator=estimator, disturbance_scale=1.0, mass_scale=1.0,
                noise_scale=noise, delay_periods=0, seed=seed)


@pytest.fixture(scope="module")
def metrics():
    """{(law, estimator, noise scale, seed): compute_metrics of the run}."""
    base = SweepBase.from_config_dir(CONFIG)
    keys = [(law, "ukf", 1.0, s) for s in SEEDS for law in CONTROLLERS]
    keys += [("dhsmc", "raw", n, s) for s in SEEDS for n in (1.0, 2.0)]
    out = {}
    for law, est, noise, seed in keys:
        r = run_cell(_cell(law, est, seed, noise), base)
        out[law, est, noise, seed] = r["metrics"]
    return out


# --- footing and balance -------------------------------------------------------------------
# CoM margin: the requirement is 50 mm (issue 3, the paper's balance claim); measured
# 90.75-92.36 mm over the three laws and both seeds (ISMC seed 1 the least). The regression
# bound 85 mm sits 5.7 mm under the least, over three times the 1.6 mm spread between laws and
# seeds: the margin is set by the geometry and the arm's swing, and a law that lets the base
# wander shows here first.
MARGIN_REQUIRED_MM = 50.0
MARGIN_REGRESSION_MM = 85.0
# foot slip: the footing's own limit (metrics.SLIP_FOOTING_M, 3 mm); measured 1.06-1.56 mm.


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("law", CONTROLLERS)
def test_every_law_on_the_ukf_keeps_its_footing_the_whole_scenario(metrics, law, seed):
    m = metrics[law, "ukf", 1.0, seed]
    print(f"{law} seed {seed}: CoM margin {m['com_margin_min_mm']:.2f} mm, slip "
          f"{m['foot_slip_max_mm']:.2f} mm")
    assert m["diverged"] == "no" and m["kept_footing"], m
    assert m["samples"] == N_PERIODS
    assert m["com_margin_min_mm"] > MARGIN_REQUIRED_MM
    assert m["com_margin_min_mm"] > MARGIN_REGRESSION_MM, m["com_margin_min_mm"]


# --- accuracy ----------------------------------------------------------------------------
# DHSMC + UKF base x-y RMSE, measured 0.3762 mm (seed 0) and 0.3743 mm (seed 1); the bound is
# 1.5x the measured value (issue 26): more than the 0.3 % between the seeds by far, and under
# ISMC's 0.47-0.52 mm, so DHSMC losing its edge over ISMC fails here too.
DHSMC_RMSE_MM = {0: 0.3762, 1: 0.3743}
DHSMC_RMSE_FACTOR = 1.5


@pytest.mark.parametrize("seed", SEEDS)
def test_dhsmc_base_rmse_is_within_1_5x_of_its_measured_value(metrics, seed):
    rmse = metrics["dhsmc", "ukf", 1.0, seed]["base_xy_rmse_mm"]
    print(f"seed {seed}: DHSMC + UKF base RMSE {rmse:.4f} mm (measured {DHSMC_RMSE_MM[seed]})")
    assert rmse < DHSMC_RMSE_FACTOR * DHSMC_RMSE_MM[seed]
    # and not far better either: a run that lost its disturbance would be (0.1 mm without)
    assert rmse > DHSMC_RMSE_MM[seed] / DHSMC_RMSE_FACTOR


# ID / DHSMC base RMSE: measured 5.86 (seed 0: 2.204 / 0.376) and 5.91 (seed 1: 2.210 /
# 0.374), over 10 seeds 4.3-6.7 (README: DHSMC/ID 0.15-0.23). The bound, 4, is issue 26's:
# a third under the measured ratio, where the paper's claim would start to weaken.
ID_OVER_DHSMC_MIN = 4.0


@pytest.mark.parametrize("seed", SEEDS)
def test_id_base_error_is_at_least_4x_dhsmcs(metrics, seed):
    d = metrics["dhsmc", "ukf", 1.0, seed]
    i = metrics["id", "ukf", 1.0, seed]
    ratio = i["base_xy_rmse_mm"] / d["base_xy_rmse_mm"]
    print(f"seed {seed}: ID / DHSMC base RMSE {ratio:.2f}; shock peak "
          f"{i['shock_peak_err_mm'] / d['shock_peak_err_mm']:.2f}, load mean "
          f"{i['load_mean_err_mm'] / d['load_mean_err_mm']:.2f}")
    assert ratio >= ID_OVER_DHSMC_MIN
    # the shock and the load each (measured 5.80 / 5.74 and 5.98 / 6.08, seed 0 / 1)
    assert i["shock_peak_err_mm"] >= ID_OVER_DHSMC_MIN * d["shock_peak_err_mm"]
    assert i["load_mean_err_mm"] >= ID_OVER_DHSMC_MIN * d["load_mean_err_mm"]


# DHSMC / ISMC base RMSE: measured 0.805 (seed 0: 0.376 / 0.467) and 0.718 (seed 1: 0.374 /
# 0.522). The two seeds differ by 0.09; the bound is the larger ratio plus that spread, 0.9,
# still below 1 (over ten seeds, README, three of ten come out at 1.00-1.03: the claim is
# these seeds', not every seed's).
DHSMC_OVER_ISMC_MAX = 0.9


@pytest.mark.parametrize("seed", SEEDS)
def test_dhsmc_base_error_is_below_ismcs(metrics, seed):
    ratio = (metrics["dhsmc", "ukf", 1.0, seed]["base_xy_rmse_mm"]
             / metrics["ismc", "ukf", 1.0, seed]["base_xy_rmse_mm"])
    print(f"seed {seed}: DHSMC / ISMC base RMSE {ratio:.3f}")
    assert ratio < DHSMC_OVER_ISMC_MAX


# ISMC's integral removes the load's bias from the arm (README: 0.05° against DHSMC's 0.30°);
# measured (seeds 0, 1) ISMC 0.054° / 0.056°, DHSMC 0.297° / 0.297°: the bound, ISMC's at most
# half of DHSMC's, leaves it room of 2.7x (it is a fifth). Settling into the 1 mm band after
# the shock: DHSMC never leaves it (0), ID never enters it (None: the load holds it 2.2 mm
# off); ISMC's 5.63 s / 5.60 s is printed, not bounded.
@pytest.mark.parametrize("seed", SEEDS)
def test_ismc_integral_removes_the_load_bias_on_the_arm(metrics, seed):
    d, i = metrics["dhsmc", "ukf", 1.0, seed], metrics["ismc", "ukf", 1.0, seed]
    print(f"seed {seed}: arm RMSE ISMC {i['arm_rmse_deg']:.3f}°, DHSMC "
          f"{d['arm_rmse_deg']:.3f}°; settling ISMC {i['settling_time_s']}, DHSMC "
          f"{d['settling_time_s']}, ID {metrics['id', 'ukf', 1.0, seed]['settling_time_s']}")
    assert i["arm_rmse_deg"] < 0.5 * d["arm_rmse_deg"]
    assert d["settling_time_s"] == 0.0  # DHSMC never leaves the 1 mm band
    assert metrics["id", "ukf", 1.0, seed]["settling_time_s"] is None  # ID never enters it


# --- the UKF against the raw sensors --------------------------------------------------------
# Torque total variation UKF / raw (DHSMC): measured 0.109 (seed 0: 499.6 / 4585.7 N m/s) and
# 0.110 (seed 1: 501.4 / 4544.8). The bound, 0.2, is issue 26's: the README's "9-fold" cut
# weakened to 5-fold, far from a filter that passes the encoder noise through (1).
TV_RATIO_MAX = 0.2


@pytest.mark.parametrize("seed", SEEDS)
def test_the_ukf_cuts_dhsmcs_torque_total_variation_five_fold(metrics, seed):
    ukf, raw = metrics["dhsmc", "ukf", 1.0, seed], metrics["dhsmc", "raw", 1.0, seed]
    ratio = ukf["torque_tv_per_s"] / raw["torque_tv_per_s"]
    print(f"seed {seed}: torque TV UKF {ukf['torque_tv_per_s']:.1f}, raw "
          f"{raw['torque_tv_per_s']:.1f} N m/s ({ratio:.3f})")
    assert raw["kept_footing"]  # at the nominal noise the raw sensors still stand
    assert ratio <= TV_RATIO_MAX


# High-frequency torque power (above 50 Hz, metrics.high_frequency_power) UKF / raw (DHSMC):
# measured 0.0178 (seed 0: 0.0862 / 4.847 (N m)²) and 0.0178 (seed 1: 0.0860 / 4.825), the
# README's "cut of about 55 times". The bound is twice the measured: the power is a square of
# the torque's noise, so a filter that passed a third more of the encoder noise through would
# already reach it.
HF_POWER_RATIO_MAX = 0.036


@pytest.mark.parametrize("seed", SEEDS)
def test_the_ukf_cuts_the_high_frequency_torque_power(metrics, seed):
    ukf, raw = metrics["dhsmc", "ukf", 1.0, seed], metrics["dhsmc", "raw", 1.0, seed]
    ratio = ukf["torque_hf_power_nm2"] / raw["torque_hf_power_nm2"]
    print(f"seed {seed}: torque power above 50 Hz UKF / raw {ratio:.4f}")
    assert ratio <= HF_POWER_RATIO_MAX


# At the nominal noise the UKF barely changes base tracking (README: 0.38 vs 0.42 mm): measured
# UKF / raw base RMSE 0.900 (seed 0) and 0.837 (seed 1). Bounded at 1: the filter's lag must
# not cost the tracking what it gains on the noise.
@pytest.mark.parametrize("seed", SEEDS)
def test_the_ukf_does_not_cost_base_tracking_at_the_nominal_noise(metrics, seed):
    ukf, raw = metrics["dhsmc", "ukf", 1.0, seed], metrics["dhsmc", "raw", 1.0, seed]
    print(f"seed {seed}: base RMSE UKF {ukf['base_xy_rmse_mm']:.3f}, raw "
          f"{raw['base_xy_rmse_mm']:.3f} mm")
    assert ukf["base_xy_rmse_mm"] < raw["base_xy_rmse_mm"]


@pytest.mark.parametrize("seed", SEEDS)
def test_raw_sensor_dhsmc_loses_its_footing_at_twice_the_noise(metrics, seed):
    """README (sweep findings): from 2x encoder noise on, DHSMC on the raw encoders loses its
    footing. Measured: seed 0 the base fell 31 mm at t = 1.278 s, seed 1 at 1.670 s (the
    sweep's cut), the CoM margin 0.36 and −85.7 mm, a foot slid 321 and 871 mm; at 1x both
    seeds kept it (above). A qualitative claim: the bound is the footing itself."""
    m = metrics["dhsmc", "raw", 2.0, seed]
    print(f"seed {seed}: raw 2x noise: kept {m['kept_footing']}, slip "
          f"{m['foot_slip_max_mm']:.0f} mm, {m['samples']} periods")
    assert not m["kept_footing"]
    assert m["samples"] < N_PERIODS  # cut by the fall, not a marginal slip at the end


# --- the docs' figures of these runs ---------------------------------------------------------
# docs/results/tests/closed_loop_seed0.json holds the seed-0 base RMSE docs/results.md quotes
# (its text and its noise table's 1x column, filled by tools/doc_figures.py): this test is
# their source. A ClosedLoop run is exact from its seed, so the tolerance is the pages'
# rounding to 0.01 mm (half of it, and a little for the last bit).
DOC_ROUNDING_MM = 0.005 + 1e-9


@pytest.mark.parametrize("law", CONTROLLERS)
def test_the_docs_seed_0_figures_are_these_runs(metrics, law):
    import json
    path = Path(__file__).resolve().parents[2] / "docs/results/tests/closed_loop_seed0.json"
    quoted = json.loads(path.read_text())["figures"][f"{law}.base_xy_rmse_mm"]
    measured = metrics[law, "ukf", 1.0, 0]["base_xy_rmse_mm"]
    assert abs(measured - quoted) <= DOC_ROUNDING_MM, (
        f"{law}: measured {measured:.4f} mm, {path.name} quotes {quoted}: write the measured "
        "value there and run tools/doc_figures.py")
