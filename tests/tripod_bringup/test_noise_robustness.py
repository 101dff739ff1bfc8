"""Robust to sensor noise (issue 19): the paper scenario with its shock and constant load, the
encoders 3x and 5x noisier than config/noise.yaml, the filter's R matched (it defaults from
the same SensorSpec the simulator samples), each law acting on the UKF's estimate.

Measured (seed 0, full scenario): base x-y RMSE DHSMC 0.38 / 0.35 / 0.44 / 0.74 mm at
1x / 3x / 5x / 10x, ISMC 0.47 / 0.51 / 0.57 / 0.67, ID 2.20 / 2.19 / 2.24 / 2.33; every run
kept its footing; the estimate's q error is 0.20-0.34 of the encoders' and its q̇ error
0.06-0.23 (the filter gains more the noisier the sensor).
"""
import pytest

from tripod_controller.laws import CONTROLLERS
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop
from tripod_scenario import SensorSpec, load_scenario

SCALES = (3.0, 5.0)
# DHSMC's base RMSE at 3x and 5x the noise: issue 19's target was 2 mm; measured (seed 0)
# 0.35 and 0.44 mm; the bounds are 2x those (issue 26), and still under ISMC's 1x 0.47 mm
# doubled: a filter that lets the noise through (raw DHSMC loses its footing from 2x) fails.
DHSMC_RMSE_MM = {3.0: 0.7, 5.0: 0.9}


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario("config/scenario.yaml")
    robot = RobotModel.load(mass_scale=scenario.nominal_mass_scale)
    nominal = SensorSpec.from_yaml("config/noise.yaml")
    cfg = EstimatorConfig.from_yaml("config/estimator.yaml")
    out = {}
    for law in CONTROLLERS:
        for scale in SCALES:
            loop = ClosedLoop(scenario, controller=law, law_params=f"config/{law}.yaml",
                              estimator="ukf", estimator_config=cfg,
                              sensors=nominal.with_encoder_noise_scale(scale), seed=0,
                              nominal_robot=robot)
            log = loop.run()
            out[law, scale] = compute_metrics(from_loop(
                log, scenario, controller=law, estimator="ukf", diverged=loop.log.diverged),
                robot)
    return out


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("law", CONTROLLERS)
def test_every_law_keeps_its_footing_on_the_filtered_noisy_encoders(runs, law, scale):
    m = runs[law, scale]
    assert m["diverged"] == "no" and m["kept_footing"], m
    # the filter is never worse than the raw sensors
    assert m["est_raw_q_ratio"] < 1 and m["est_raw_qd_ratio"] < 1


@pytest.mark.parametrize("scale", SCALES)
def test_dhsmc_tracks_within_twice_its_measured_error_on_noisier_encoders(runs, scale):
    rmse = runs["dhsmc", scale]["base_xy_rmse_mm"]
    print(f"DHSMC at {scale:g}x noise: base RMSE {rmse:.3f} mm")
    assert rmse <= DHSMC_RMSE_MM[scale]


# The docs' noise table quotes these runs (docs/results/tests/noise_robustness.json, filled
# into docs/results.md by tools/doc_figures.py): the test is the figures' source. A ClosedLoop
# run is exact from its seed, so the only tolerance is the table's rounding to 0.01 mm (half
# of it, and a little for the last bit).
DOC_ROUNDING_MM = 0.005 + 1e-9


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("law", CONTROLLERS)
def test_the_docs_noise_table_is_this_measurement(runs, law, scale):
    import json
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "docs/results/tests/noise_robustness.json"
    quoted = json.loads(path.read_text())["figures"][f"{law}.{scale:g}x.base_xy_rmse_mm"]
    measured = runs[law, scale]["base_xy_rmse_mm"]
    assert abs(measured - quoted) <= DOC_ROUNDING_MM, (
        f"{law} at {scale:g}x: measured {measured:.4f} mm, {path.name} quotes {quoted}: "
        "write the measured value there and run tools/doc_figures.py")
