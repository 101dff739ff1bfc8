"""The sweep's axes of issue 27: the joint the disturbance acts on and the speed of the
square, and cells with given gains (`SweepBase.with_law_params`). No cell runs here.

- at their defaults the new axes leave every key and every scenario as they were, so the
  cells of an existing sweep directory are still found and give the same numbers;
- off their defaults they name the cell and reach the scenario the cell runs;
- a grid cannot set them twice (a ``scenario:`` override of an axis' field is refused).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tripod_bringup.sweep.grid import Cell, SweepBase, parse_grid
from tripod_controller.laws import IdConfig

pytestmark = pytest.mark.core

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module")
def base():
    return SweepBase.from_config_dir(CONFIG)


def test_default_axes_keep_the_old_keys_and_scenarios(base):
    cell = Cell("dhsmc", "ukf", 2.0, 1.15, 1.0, 3, 0)
    assert cell.key == "dhsmc-ukf-d2-m1.15-n1-c3-s0"  # the key before issue 27
    sc = base.scenario_of(cell)
    # the formula before issue 27, field for field
    old = replace(base.scenario.with_disturbance_scale(2.0),
                  plant_mass_scale=base.scenario.plant_mass_scale * 1.15,
                  command_delay_periods=3)
    assert sc == old
    keys = [c.key for c in parse_grid({"controller": ["id"], "seed": [0, 1]}).cells]
    assert keys == ["id-ukf-d1-m1-n1-c0-s0", "id-ukf-d1-m1-n1-c0-s1"]


def test_joint_and_speed_name_the_cell_and_reach_its_scenario(base):
    cell = Cell("ismc", "ukf", 1.5, 1.0, 1.0, 0, 4, disturbance_joint="leg2_hip_pitch",
                speed_scale=1.5)
    assert cell.key == "ismc-ukf-d1.5-m1-n1-c0-s4-jleg2_hip_pitch-v1.5"
    sc = base.scenario_of(cell)
    assert sc.disturbance_joint == "leg2_hip_pitch"
    assert sc.side_s == pytest.approx(base.scenario.side_s / 1.5)
    assert sc.to_corner_s == pytest.approx(base.scenario.to_corner_s / 1.5)
    assert sc.back_s == pytest.approx(base.scenario.back_s / 1.5)
    # the arm, the shock and the load keep their times
    for f in ("arm_start_s", "arm_duration_s", "shock_start_s", "shock_end_s", "load_start_s"):
        assert getattr(sc, f) == getattr(base.scenario, f)
    g = parse_grid({"controller": ["id"], "disturbance_joint": ["leg1_hip_yaw", "leg3_knee"],
                    "speed_scale": [1.0, 2.0]})
    assert [c.key for c in g.cells] == ["id-ukf-d1-m1-n1-c0-s0", "id-ukf-d1-m1-n1-c0-s0-v2",
                                        "id-ukf-d1-m1-n1-c0-s0-jleg3_knee",
                                        "id-ukf-d1-m1-n1-c0-s0-jleg3_knee-v2"]


@pytest.mark.parametrize("doc, match", [
    ({"disturbance_joint": ["leg4_knee"]}, "disturbance_joint must be one of"),
    ({"speed_scale": [0.0]}, "speed_scale must be a finite number > 0"),
])
def test_bad_axis_values_are_refused(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_grid(doc)


def test_a_scenario_override_of_an_axis_field_is_refused():
    for field in ("disturbance_joint", "command_delay_periods"):
        with pytest.raises(ValueError, match="are set by the grid's axes"):
            SweepBase.from_config_dir(CONFIG, {field: "leg2_knee" if "joint" in field else 2})


def test_a_cell_with_given_gains_changes_that_law_and_the_digest_only(base):
    fast = IdConfig(kp=2500.0, kd=100.0)
    b = base.with_law_params("id", fast)
    assert dict(b.law_params)["id"] is fast
    assert dict(b.law_params)["dhsmc"] is dict(base.law_params)["dhsmc"]
    assert b.digest != base.digest and b.scenario == base.scenario
    assert base.with_law_params("id", dict(base.law_params)["id"]).digest == base.digest
    with pytest.raises(ValueError, match="not 'ismc'"):
        base.with_law_params("ismc", {"controller": "id", "kp": 1.0})
