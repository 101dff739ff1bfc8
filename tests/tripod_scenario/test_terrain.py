"""Terrain and payload in the plant (issue 28): scenario keys, the plant's MJCF, the stance on
the ground, the payload's mass, flat ground unchanged."""
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tripod_description import RobotModel
from tripod_scenario import ScenarioConfig, SensorSpec, load_scenario
from tripod_scenario.terrain import (
    STANCE_LIMIT_MARGIN_RAD,
    distance_to_ground,
    plant_mjcf,
    plant_robot,
    start_configuration,
)
from tripod_sim.plant import Plant
from tripod_sim.simulation import SimConfig, Simulation

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROUGH = ScenarioConfig(terrain_heights_m=(0.03, -0.03, 0.01))
SLOPE = ScenarioConfig(slope_deg=10.0, slope_axis_deg=30.0)
# uneven and tilted together, one foot on a low-friction patch
BOTH = ScenarioConfig(terrain_heights_m=(0.03, -0.03, 0.01), slope_deg=10.0,
                      slope_axis_deg=200.0, foot_friction=(0.3, 1.0, 1.0))
TERRAINS = {"rough": ROUGH, "slope": SLOPE, "rough+slope": BOTH}


@pytest.mark.parametrize("key, value, match", [
    ("terrain_heights_m", (0.0, 0.25, 0.0), "terrain_heights_m of leg2 .* got 0.25"),
    ("terrain_heights_m", (0.0, 0.0), r"terrain_heights_m must be 3 numbers"),
    ("slope_deg", 12.0, r"slope_deg must be in \[0, 10.0\] degrees, got 12.0"),
    ("slope_axis_deg", float("nan"), "slope_axis_deg must be a finite angle"),
    ("foot_friction", (1.0, 1.0, 0.0), "foot_friction of leg3 .* > 0, got 0.0"),
    ("payload_mass_kg", 2.0, r"payload_mass_kg must be in \[0, 1.5\] kg .* got 2.0"),
    ("payload_attach_s", -1.0, "payload_attach_s"),
])
def test_bad_terrain_and_payload_values_are_rejected_naming_them(key, value, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(**{key: value})


def test_a_release_before_the_attachment_is_rejected():
    with pytest.raises(ValueError, match=r"payload_release_s must be 0 .* > payload_attach_s"):
        ScenarioConfig(payload_mass_kg=0.5, payload_attach_s=2.0, payload_release_s=1.0)


def test_the_scenario_file_reads_terrain_lists_as_the_defaults():
    sc = load_scenario({"/**": {"ros__parameters": {"scenario": {
        "terrain_heights_m": [0.01, 0.0, -0.02], "foot_friction": [0.5, 1, 1]}}}})
    assert sc.terrain_heights_m == (0.01, 0.0, -0.02) and sc.foot_friction == (0.5, 1.0, 1.0)
    assert not sc.flat and load_scenario("config/scenario.yaml").flat


def test_flat_ground_is_tripod_xml_itself():
    """No terrain and no payload: the plant loads tripod.xml untouched and starts at its
    keyframe (so every flat run keeps today's numbers bit for bit)."""
    sc = ScenarioConfig()
    assert plant_mjcf(sc) is None
    robot = RobotModel.load()
    assert np.array_equal(start_configuration(robot, sc), robot.stance_q())
    sim = Simulation(SimConfig(), SensorSpec(), sc)
    assert sim.robot.mj.ngeom == robot.mj.ngeom and sim.robot.mj.nbody == robot.mj.nbody
    assert np.array_equal(sim.plant.q, robot.stance_q())


def _held_plant(sc: ScenarioConfig, settle_s: float = 0.4) -> Plant:
    """The plant standing on its ground under a stiff joint PD hold of its start stance."""
    robot = plant_robot(sc)
    q0 = start_configuration(robot, sc)
    plant = Plant(robot, q0=q0)
    for _ in range(int(round(settle_s / plant.control_period_s))):
        plant.step(80.0 * (q0[6:] - plant.q[6:]) - 2.0 * plant.qd[6:])
    return plant


@pytest.mark.parametrize("name", list(TERRAINS))
def test_the_stance_puts_every_foot_on_its_ground_inside_the_joint_limits(name):
    sc = TERRAINS[name]
    robot = plant_robot(sc)
    q0 = start_configuration(robot, sc)
    # base level at the nominal height, arm as at the keyframe
    assert np.array_equal(q0[:6], robot.stance_q()[:6])
    # at t = 0 every sphere touches its ground plane: the IK's rounding only (1e-9 m)
    d = robot.make_data()
    robot.set_state(d, q0, np.zeros(18))
    centres = robot.foot_centres(d)
    for i in range(3):
        assert abs(distance_to_ground(sc, i, centres[i]) - robot.foot_radius) < 1e-9
    lo, hi = robot.joint_ranges[6:15].T
    assert np.all(q0[6:15] > lo + STANCE_LIMIT_MARGIN_RAD)
    assert np.all(q0[6:15] < hi - STANCE_LIMIT_MARGIN_RAD)
    # standing on MuJoCo's soft contacts: every foot touches its own ground and its contact
    # point stays within 1 mm of it (the loaded spheres sink 0.4-0.5 mm; a foot off its
    # ground, or one on the wrong pad, is centimetres off)
    plant = _held_plant(sc)
    assert all(plant.feet_in_contact())
    centres = robot.foot_centres(plant.data)
    for i in range(3):
        assert abs(distance_to_ground(sc, i, centres[i]) - robot.foot_radius) < 1e-3
    m = robot.mj
    for c in plant.data.contact[:plant.data.ncon]:  # each foot on its own pad
        names = {m.geom(c.geom1).name, m.geom(c.geom2).name}
        foot = next(n for n in names if n.endswith("_foot"))
        assert names - {foot} <= {"floor", f"ground_{foot[:4]}"}


def test_a_foot_on_a_low_friction_patch_has_that_friction_in_its_contact():
    plant = _held_plant(BOTH)
    m, d = plant.robot.mj, plant.data
    mu = {}
    for c in d.contact[:d.ncon]:
        names = {m.geom(c.geom1).name, m.geom(c.geom2).name}
        mu[next(n for n in names if n.endswith("_foot"))] = float(c.friction[0])
    # MuJoCo would take the larger of foot and ground (1.0) without the foot's priority
    assert mu == {"leg1_foot": 0.3, "leg2_foot": 1.0, "leg3_foot": 1.0}


def test_a_foot_out_of_reach_is_refused_by_name():
    with pytest.raises(ValueError, match="leg2's foot on ground -0.1800 m .* out of reach"):
        start_configuration(RobotModel.load(), ScenarioConfig(terrain_heights_m=(0, -0.18, 0)))
    with pytest.raises(ValueError, match="leg3's foot"):
        Simulation(SimConfig(), SensorSpec(), ScenarioConfig(terrain_heights_m=(0, 0, -0.2)))


def test_the_payload_changes_the_plant_mass_and_not_the_model():
    sc = ScenarioConfig(payload_mass_kg=0.8, payload_attach_s=0.1, payload_release_s=0.2)
    sim = Simulation(SimConfig(), SensorSpec(), sc)
    nominal = RobotModel.load(mass_scale=sc.nominal_mass_scale)
    m0 = nominal.total_mass
    masses = []
    for _ in range(150):  # 0.3 s
        sim.step(np.zeros(12))
        masses.append(sim.robot.total_mass)
    masses = np.array(masses)
    k_attach, k_release = 50, 100   # periods that start at 0.1 s and 0.2 s (2 ms each)
    assert np.all(masses[:k_attach] == m0)
    # 0.8 kg on exactly the periods in [0.1, 0.2) s (the mass after period k's step is
    # the one it was stepped with)
    np.testing.assert_allclose(masses[k_attach:k_release], m0 + 0.8, rtol=0, atol=1e-12)
    assert np.all(masses[k_release:] == m0)
    # the subtree mass MuJoCo's centre of mass uses went with it (mj_setConst)
    sim2 = Simulation(SimConfig(), SensorSpec(), sc)
    for _ in range(60):
        sim2.step(np.zeros(12))
    world = sim2.robot.mj.body_subtreemass[0]
    assert world == pytest.approx(m0 + 0.8, abs=1e-12)
    # the models of the controller and the estimator are not told
    assert nominal.total_mass == m0 == RobotModel.load().total_mass
    assert "payload" not in [nominal.mj.body(b).name for b in range(nominal.mj.nbody)]
    # a reset lets go of it
    sim2.reset()
    assert sim2.robot.total_mass == m0


def test_a_held_payload_loads_the_arm_as_its_weight_says():
    """1 kg in the gripper, the arm upright: the plant's gravity torque on arm joint 2 (its
    bias force at rest) changes by m g times the payload's horizontal lever, here 0."""
    sc = ScenarioConfig(payload_mass_kg=1.0)
    robot = plant_robot(sc)
    plant = Plant(robot, payload_mass_kg=1.0)
    q = robot.stance_q()
    q[16] = 0.5   # shoulder tilted: the payload (0.155 m above joint 3, 0.19 + 0.155 above
    d = robot.make_data()  # joint 2) has a lever of (0.15 + 0.155) sin 0.5 about joint 2
    bias = []
    for held in (False, True):
        plant.set_payload(held)
        robot.set_state(d, q, np.zeros(18))
        mujoco.mj_rne(robot.mj, d, 0, d.qfrc_bias)
        bias.append(d.qfrc_bias[16])
    lever = (0.15 + 0.14 + 0.015) * np.sin(0.5)
    assert abs(bias[1] - bias[0]) == pytest.approx(1.0 * 9.81 * lever, rel=1e-9)


def test_the_feet_roll_with_the_foot_radius_on_uneven_ground():
    """Each foot centre moves, as a point of its shank, by what the stance kinematics call
    its rolling, with its contact point still (MuJoCo's Jacobians), on a foot 3 cm up and
    one 3 cm down: the rolling radius is the foot's, not its centre's height above z = 0."""
    from tripod_description.stance import StanceKinematics, ground_under_feet
    robot = RobotModel.load()
    q0 = start_configuration(robot, ROUGH)
    ground = ground_under_feet(robot, q0)
    np.testing.assert_allclose(ground, ROUGH.terrain_heights_m, atol=1e-9)  # IK rounding
    kin = StanceKinematics(robot, foot_heights=robot.feet_fk(q0)[:, 2], ground_heights=ground)
    c, _ = kin.stance_of(q0, np.zeros(18))
    v = np.array([[0.01, 0.02, 0.0, 0.1, -0.2, 0.3, 0.5, 0.0, 0.0]])
    q, qd = kin.generalized(c, v)
    _, _, rolling = kin.kinematics(c, v)
    d = robot.make_data()
    robot.set_state(d, q[0], qd[0])
    # the contact points stand still (to rounding: 1e-12 m/s against rates of 1e-2 m/s)
    np.testing.assert_allclose(robot.contact_jacobian(d) @ qd[0], 0.0, atol=1e-12)
    jac = np.zeros((3, 18))
    for i, (site, _) in enumerate(robot.feet):
        mujoco.mj_jacSite(robot.mj, d, jac, None, site)
        np.testing.assert_allclose(rolling[0, 2 * i:2 * i + 2], (jac @ qd[0])[:2], rtol=0,
                                   atol=1e-12)


def test_the_estimator_takes_its_landmark_heights_from_the_start_configuration():
    from tripod_description.stance import standing_foot_heights
    from tripod_estimator.estimator import Estimator
    robot = RobotModel.load()
    standing = standing_foot_heights(robot)
    flat = Estimator(robot)
    # flat ground: today's table, bit for bit (the rolling radius is the foot height)
    assert np.array_equal(flat.kinematics.foot_heights, standing)
    assert np.array_equal(flat.kinematics.legs[:, 9], standing)
    q0 = start_configuration(robot, ROUGH)
    rough = Estimator(robot, q0=q0)
    np.testing.assert_allclose(rough.kinematics.foot_heights,
                               standing + np.array(ROUGH.terrain_heights_m), atol=1e-9)
    np.testing.assert_allclose(rough.kinematics.legs[:, 9], standing, atol=1e-9)
    np.testing.assert_allclose(rough.foot_centres, robot.feet_fk(q0) -
                               [0.0, 0.0, robot.foot_radius] + standing[:, None] *
                               [0.0, 0.0, 1.0], atol=1e-9)
    # the start: the base where q0 has it, the legs as they stand but for the sink of the
    # soft contacts the landmarks allow for (0.45 mm over the 0.15 m links: 3 mrad), as on
    # flat ground
    assert np.array_equal(rough.q[:6], q0[:6])
    assert np.abs(rough.q[6:15] - q0[6:15]).max() < 5e-3
    assert np.abs(flat.q[6:15] - robot.stance_q()[6:15]).max() < 5e-3


def test_a_recordings_run_info_tells_the_pictures_the_terrain(tmp_path):
    """tripod-launch writes the terrain keys off their defaults into the run info, the
    analysis reads them back, and the pictures draw that plant's pads and payload."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import tripod_bringup.analysis.robot_figures as robot_figures
    import tripod_bringup.analysis.run_data as analysis
    from tripod_bringup.demo import RUNS, _config_of
    from tripod_bringup.launch.planning import RUN_INFO_TERRAIN_KEYS, _run_info_value
    run = next(r for r in RUNS if r.scenario)
    config = _config_of(run, Path("config"), tmp_path)
    sc = load_scenario(config / "scenario.yaml")
    assert sc.terrain_heights_m == (0.03, -0.03, 0.0) and sc.payload_mass_kg == 1.0
    info = {k: _run_info_value(getattr(sc, k)) for k in RUN_INFO_TERRAIN_KEYS
            if getattr(sc, k) != getattr(ScenarioConfig(), k)}
    assert info["terrain_heights_m"] == "0.03 -0.03 0.0"
    scenario, source = analysis._scenario(info)
    assert source.startswith("defaults of ScenarioConfig")  # (no timing keys given here)
    terrain = analysis.terrain_of(scenario)
    assert terrain.terrain_heights_m == sc.terrain_heights_m
    assert terrain.payload_mass_kg == 1.0 and terrain.payload_attach_s == 2.0
    assert analysis.terrain_of(analysis._scenario({})[0]) is None  # flat: tripod.xml's floor
    # the pictures: three pads, the payload only while held
    robot = plant_robot(terrain)
    fig = plt.figure()
    ax = robot_figures._axes3d(fig, 111, "", robot_figures._zmin(terrain))
    n = len(ax.collections)
    robot_figures.draw_terrain(ax, robot)
    assert len(ax.collections) - n == 3
    assert robot_figures._hidden(terrain, 1.0) == ("payload",)
    assert robot_figures._hidden(terrain, 2.0) == ()
    plt.close(fig)
