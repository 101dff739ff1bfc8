"""The sweep's axes of issue 27: the joint the disturbance acts on and the speed of the
square, and cells with given gains (`SweepBase.with_law_params`). No cell runs here.

- at their defaults the new axes leave every key and every scenario as they were, so the
  cells of an existing sweep directory are still found and give the same numbers;
- off their defaults they name the cell and reach the scenario the cell runs;
- a grid cannot set them twice (a ``scenario:`` override of an axis' field is refused).

The sweep's axes of issue 28: terrain roughness, slope, payload; a grid on the robot's own
sensors; their report section. No cell runs here (the demo sweep of the README did).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

import tripod_bringup.sweep.report as sweep_report
from tripod_bringup.sweep.grid import Cell, SweepBase, load_grid, parse_grid
from tripod_controller.laws import IdConfig

pytestmark = pytest.mark.core


CONFIG = Path(__file__).resolve().parents[2] / "config"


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


def test_terrain_axes_name_the_cell_and_reach_its_scenario_only_off_their_defaults(base):
    flat = Cell("dhsmc", "ukf", 1.0, 1.0, 1.0, 0, 0)
    assert flat.key == "dhsmc-ukf-d1-m1-n1-c0-s0"  # the key before issue 28
    assert base.scenario_of(flat) == base.scenario   # tripod.xml's flat floor, no payload
    cell = Cell("id", "ukf", 1.0, 1.0, 1.0, 0, 0, roughness_m=0.03, slope_deg=10.0,
                payload_kg=0.5)
    assert cell.key == "id-ukf-d1-m1-n1-c0-s0-r0.03-a10-p0.5"
    sc = base.scenario_of(cell)
    # roughness: the largest height difference between the feet's grounds
    assert max(sc.terrain_heights_m) - min(sc.terrain_heights_m) == pytest.approx(0.03)
    assert sc.slope_deg == 10.0 and sc.payload_mass_kg == 0.5


@pytest.mark.parametrize("doc, match", [
    ({"slope_deg": [12.0]}, r"slope_deg must be in \[0, 10.0\]"),
    ({"payload_kg": [2.0]}, r"payload_mass_kg must be in \[0, 1.5\] kg"),
    ({"roughness_m": [-0.01]}, "roughness_m must be a finite number >= 0"),
    ({"motion_capture": "no"}, "motion_capture must be true or false"),
])
def test_bad_terrain_axis_values_are_refused(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_grid(doc)


def test_a_scenario_override_of_a_terrain_axis_field_is_refused():
    for field, value in (("terrain_heights_m", (0.01, 0.0, 0.0)), ("slope_deg", 5.0),
                         ("payload_mass_kg", 0.5)):
        with pytest.raises(ValueError, match="are set by the grid's axes"):
            SweepBase.from_config_dir(CONFIG, {field: value})


def test_the_terrain_grid_runs_on_the_robots_own_sensors(base):
    grid = load_grid(CONFIG / "sweep_terrain.yaml")
    assert not grid.motion_capture
    own = base.without_motion_capture()
    assert not own.sensors.base_pose.enabled and not own.estimator_config.use_base_pose
    assert own.digest != base.digest  # never mixed with cells that had motion capture
    levels = {a: sorted({getattr(c, a) for c in grid.cells})
              for a in ("roughness_m", "slope_deg", "payload_kg")}
    assert levels == {"roughness_m": [0.0, 0.01, 0.02, 0.03, 0.06, 0.1],
                      "slope_deg": [0.0, 5.0, 10.0],
                      "payload_kg": [0.0, 0.25, 0.5, 1.0, 1.5]}


def _fake(cell: Cell, rmse: float, kept: bool = True) -> dict:
    m = {"kept_footing": kept, "diverged": "no", "base_xy_rmse_mm": rmse,
         "est_base_xy_rmse_mm": rmse / 2, "torque_tv_per_s": 1.0, "arm_rmse_deg": 0.1,
         "shock_peak_err_mm": 2 * rmse, "com_margin_min_mm": 90.0,
         "foot_slip_max_mm": 1.0 if kept else 5.0}
    return {"key": cell.key, "cell": cell.as_dict(), "metrics": m,
            "lost": "" if kept else "a foot slipped 5.0 mm", "wall_s": 1.0}


def test_the_report_says_where_each_law_loses_its_footing_on_an_axis(tmp_path, base):
    grid = parse_grid({"controller": ["dhsmc", "id"], "slope_deg": [0.0, 5.0, 10.0]})
    rmse = {("dhsmc", 0.0): 0.4, ("dhsmc", 5.0): 0.5, ("dhsmc", 10.0): 0.8,
            ("id", 0.0): 2.0, ("id", 5.0): 3.0, ("id", 10.0): 9.0}
    results = {c.key: _fake(c, rmse[(c.controller, c.slope_deg)],
                            kept=not (c.controller == "id" and c.slope_deg == 10.0))
               for c in grid.cells}
    findings = sweep_report.write_all(grid, base, results, tmp_path, timing=None)
    report = (tmp_path / "report.md").read_text()
    assert "| DHSMC | 0.40 / 0.20 (margin 90) | 0.50 / 0.25 (margin 90) | 0.80 / 0.40 " \
        "(margin 90) |" in report
    assert "| ID | 2.00 / 1.00 (margin 90) | 3.00 / 1.50 (margin 90) | lost |" in report
    assert "- ID: loses its footing from 10° (a foot slipped 5.0 mm); kept up to 5°" in report
    assert "- DHSMC: keeps its footing at every level tried, up to 10°; from 0° to 10° its " \
        "base RMSE goes 0.40 -> 0.80 mm (2.00x)" in report
    assert findings["slope_deg"]["id"][10.0]["kept"] is False
    assert (tmp_path / "slope_effect.png").stat().st_size > 10_000
    assert not (tmp_path / "payload_effect.png").exists()  # one level: no section
