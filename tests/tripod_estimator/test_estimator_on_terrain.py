"""The DHSMC on the UKF on uneven ground without motion capture (issue 28): the base estimate
holds as on flat ground."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import SensorSpec, load_scenario

CONFIG = Path(__file__).resolve().parents[2] / "config"
SETTLE_S = 0.5  # the statistics skip the initial covariance's first 0.5 s


def base_xy_rmse_mm(**terrain) -> tuple[float, ClosedLoop]:
    scenario = replace(load_scenario(CONFIG / "scenario.yaml"), **terrain)
    spec = SensorSpec.from_yaml(CONFIG / "noise.yaml").without_base_pose()
    cfg = replace(EstimatorConfig.from_yaml(CONFIG / "estimator.yaml"), use_base_pose=False)
    loop = ClosedLoop(scenario, controller="dhsmc", estimator="ukf", estimator_config=cfg,
                      sensors=spec, seed=1)
    log = loop.run()
    assert not loop.log.diverged, loop.log.diverged
    k = log["t"] >= SETTLE_S
    e = log["q_est"][k, :2] - log["q"][k, :2]
    return float(np.sqrt((e ** 2).sum(axis=1).mean()) * 1e3), loop


@pytest.fixture(scope="module")
def flat():
    return base_xy_rmse_mm()


@pytest.fixture(scope="module")
def rough():
    return base_xy_rmse_mm(terrain_heights_m=(0.03, -0.03, 0.0))


def test_the_base_estimate_on_3_cm_of_roughness_is_within_2x_of_flat_ground(flat, rough):
    """The issue's bound. Measured (seed 1, the paper's scenario): 0.110 mm flat, 0.148 mm
    with the front foot 3 cm up and the back left one 3 cm down (the foot heights learned,
    `foot_heights: auto`; 0.097 mm held at the start's exact ones); an estimator that rolled
    its feet with their heights above z = 0 as radius (the kinematics before issue 28) gated
    388 encoder samples there and was 4.9 mm off (44x)."""
    rough, loop = rough
    assert rough < 2.0 * flat[0]
    # the filter stayed consistent: a few gated samples, as on flat ground (3)
    assert loop.estimator.status.gated["encoders"] < 20
    assert loop.estimator.status.reinitializations == 0


# docs/terrain.md quotes these two runs from docs/results/tests/terrain_closed_loop.json
# (tools/doc_figures.py): this test is their source. ClosedLoop is exact from its seed, so
# the tolerance is the page's rounding to 0.001 mm (half of it, and a little for the last bit).
DOC_ROUNDING_MM = 0.0005 + 1e-9


def test_the_docs_terrain_estimate_figures_are_these_runs(flat, rough):
    import json
    path = Path(__file__).resolve().parents[2] / "docs/results/tests/terrain_closed_loop.json"
    quoted = json.loads(path.read_text())["figures"]
    for name, measured in (("flat", flat[0]), ("rough_3cm", rough[0])):
        want = quoted[f"{name}.base_estimate_xy_rmse_mm"]
        assert abs(measured - want) <= DOC_ROUNDING_MM, (
            f"{name}: measured {measured:.4f} mm, {path.name} quotes {want}: write the "
            "measured value there and run tools/doc_figures.py")
