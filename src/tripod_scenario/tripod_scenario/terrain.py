"""The scenario's ground and payload in the plant (issue 28): the MJCF the simulator loads, and
the stance the robot starts in on that ground.

Pure (no rclpy). The terrain and the payload exist in the plant only: the controller's and
the estimator's `RobotModel` stay tripod.xml's, and what they know of the ground is what a
real robot would know at start, its configuration (the base where its world frame is defined,
level at the nominal height; the legs as the encoders read them), `start_configuration`.

The ground (`ScenarioConfig`'s terrain keys): a plane through the origin tilted by
``slope_deg`` about the horizontal axis a = (cos φ, sin φ, 0), φ = ``slope_axis_deg``, so its
normal is n = R_a(slope) ẑ = (sin s sin φ, −sin s cos φ, cos s); the ground of foot i is that
plane raised by ``terrain_heights_m[i]`` (vertically), n·p = n_z h_i. Uneven feet stand on
pads (boxes tilted with the plane, 10 cm square, top face on the foot's ground) and the floor
lies 5 cm under the plane (a foot that slides off its pad falls). The friction of each foot
is its geom's, given priority over the ground's (MuJoCo otherwise takes the larger of the
two). The payload is a 3 cm cube held in the gripper (body ``payload`` on the last arm link),
massless until the scenario attaches it (`tripod_sim.plant.Plant.set_payload`).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from tripod_description import LEGS, RobotModel, UnreachableError
from tripod_description.robot_model import mjcf_text
from tripod_scenario.scenario import ScenarioConfig

# the stance on a terrain keeps every leg joint this far inside its limits (the margin
# tests/test_description.py holds along the 9 cm square on flat ground: ~6 degrees)
STANCE_LIMIT_MARGIN_RAD = 0.1
PAD_HALF_SIDE_M = 0.05       # a foot rolls and creeps by millimetres, the base moves 4.5 cm
PAD_HALF_THICKNESS_M = 0.04  # reaches below the floor from the highest ground (+3 cm)
FLOOR_BELOW_M = 0.05         # the floor under uneven ground: 2 cm below the lowest pad's top
PAYLOAD_BODY = "payload"
PAYLOAD_HALF_SIDE_M = 0.015
PAYLOAD_POS_M = (0.0, 0.0, 0.14 + PAYLOAD_HALF_SIDE_M)  # on the end effector (tripod.xml)
PAD_RGBA = "0.55 0.45 0.35 1"


def ground_normal(scenario: ScenarioConfig) -> np.ndarray:
    """[3] the unit normal of the scenario's ground plane (ẑ on level ground)."""
    s, phi = math.radians(scenario.slope_deg), math.radians(scenario.slope_axis_deg)
    return np.array([math.sin(s) * math.sin(phi), -math.sin(s) * math.cos(phi), math.cos(s)])


def ground_height(scenario: ScenarioConfig, leg: int, xy) -> float:
    """Height (m) of leg ``leg``'s (0-2) ground at the horizontal point ``xy`` [2]."""
    n = ground_normal(scenario)
    return float(scenario.terrain_heights_m[leg] - (n[0] * xy[0] + n[1] * xy[1]) / n[2])


def distance_to_ground(scenario: ScenarioConfig, leg: int, point) -> float:
    """Signed distance (m) of ``point`` [3] above leg ``leg``'s ground plane, along n."""
    n = ground_normal(scenario)
    return float(n @ np.asarray(point, dtype=np.float64) - n[2] * scenario.terrain_heights_m[leg])


def _quat_of_normal(n: np.ndarray) -> str:
    """MuJoCo quat (w x y z) of the rotation taking ẑ to n (about ẑ × n)."""
    axis = np.cross([0.0, 0.0, 1.0], n)
    s = float(np.linalg.norm(axis))
    if s == 0.0:
        return "1 0 0 0"
    angle = math.atan2(s, float(n[2]))
    axis = axis / s
    w, v = math.cos(angle / 2), math.sin(angle / 2) * axis
    return " ".join(repr(float(x)) for x in (w, *v))


def _nominal_foot_centres() -> np.ndarray:
    robot = RobotModel.load()
    return robot.feet_fk(robot.stance_q())


def plant_mjcf(scenario: ScenarioConfig, *, nominal_centres=None) -> str | None:
    """The MJCF text of the plant's world for ``scenario``, or None where it is tripod.xml's
    own (flat ground, the MJCF's friction, no payload: the model is then tripod.xml's, bit for
    bit). ``nominal_centres`` [3x3]: the stance's foot centres (read from tripod.xml if not
    given)."""
    uneven = any(scenario.terrain_heights_m)
    if scenario.flat and scenario.payload_mass_kg == 0:
        return None
    root = ET.fromstring(mjcf_text())
    world = root.find("worldbody")
    n = ground_normal(scenario)
    floor = world.find("geom[@name='floor']")
    quat = _quat_of_normal(n)
    if scenario.slope_deg:
        floor.set("quat", quat)
    if uneven:
        floor.set("pos", " ".join(repr(float(v)) for v in
                                  (n * (n[2] * (min(scenario.terrain_heights_m) - FLOOR_BELOW_M)))))
        centres = _nominal_foot_centres() if nominal_centres is None else \
            np.asarray(nominal_centres, dtype=np.float64)
        for i, leg in enumerate(LEGS):
            # the pad's top face centred under the foot: the contact point of its sphere
            z = ground_height(scenario, i, centres[i, :2])
            top = np.array([centres[i, 0], centres[i, 1], z])
            centre = top - PAD_HALF_THICKNESS_M * n
            ET.SubElement(world, "geom", {
                "name": f"ground_{leg}", "type": "box",
                "size": f"{PAD_HALF_SIDE_M} {PAD_HALF_SIDE_M} {PAD_HALF_THICKNESS_M}",
                "pos": " ".join(repr(float(v)) for v in centre), "quat": quat,
                "contype": "0", "conaffinity": "1", "friction": floor.get("friction"),
                "rgba": PAD_RGBA})
    for leg, mu in zip(LEGS, scenario.foot_friction):
        foot = root.find(f".//geom[@name='{leg}_foot']")
        if mu != float(root.find("default/default[@class='foot']/geom").get(
                "friction").split()[0]):
            torsion, rolling = root.find("default/default[@class='foot']/geom").get(
                "friction").split()[1:]
            foot.set("friction", f"{mu!r} {torsion} {rolling}")
            foot.set("priority", "1")  # the foot's friction, not the larger of the two
    if scenario.payload_mass_kg > 0:
        link = root.find(".//body[@name='arm_link3']")
        body = ET.SubElement(link, "body", {"name": PAYLOAD_BODY,
                                            "pos": " ".join(map(repr, PAYLOAD_POS_M))})
        a = PAYLOAD_HALF_SIDE_M
        ET.SubElement(body, "geom", {"name": PAYLOAD_BODY, "type": "box", "size": f"{a} {a} {a}",
                                     "mass": repr(float(scenario.payload_mass_kg)),
                                     "rgba": "0.8 0.3 0.1 1"})
    return ET.tostring(root, encoding="unicode")


def plant_robot(scenario: ScenarioConfig) -> RobotModel:
    """The plant's `RobotModel`: tripod.xml (mass-scaled by ``plant_mass_scale``) standing on
    the scenario's ground, with its payload body (massless until attached)."""
    return RobotModel.load(mass_scale=scenario.plant_mass_scale, xml=plant_mjcf(scenario))


def start_configuration(robot: RobotModel, scenario: ScenarioConfig) -> np.ndarray:
    """[18] where the robot stands at t = 0 on the scenario's ground: the stance keyframe's
    base pose (level, at the nominal height) and arm, each foot centre above its stance point
    at the foot radius from its ground (n·c = n_z h_i + r), the legs by the leg IK. On flat
    ground the keyframe itself.

    Raises ValueError naming the foot whose ground is out of reach or whose stance would put
    a joint closer than `STANCE_LIMIT_MARGIN_RAD` to its limit.
    """
    q = robot.stance_q()
    if not any(scenario.terrain_heights_m) and scenario.slope_deg == 0:
        return q
    centres = robot.feet_fk(q)
    n = ground_normal(scenario)
    lo, hi = robot.joint_ranges[6:15].T
    for i, leg in enumerate(LEGS):
        h = scenario.terrain_heights_m[i]
        c = centres[i]
        c[2] = (robot.foot_radius + n[2] * h - n[0] * c[0] - n[1] * c[1]) / n[2]
        where = (f"terrain: {leg}'s foot on ground {h:+.4f} m (slope {scenario.slope_deg} deg "
                 f"about {scenario.slope_axis_deg} deg)")
        try:
            angles = robot.feet_ik(q[:6], centres)[3 * i:3 * i + 3]
        except UnreachableError as exc:
            raise ValueError(f"{where} is out of reach: {exc}") from None
        low, high = angles - lo[3 * i:3 * i + 3], hi[3 * i:3 * i + 3] - angles
        k = int(np.argmin(np.minimum(low, high)))
        if min(low[k], high[k]) < STANCE_LIMIT_MARGIN_RAD:
            joint = robot.coordinate_names[6 + 3 * i + k]
            raise ValueError(
                f"{where} is out of reach: {joint} would stand at {angles[k]:.4f} rad, expected "
                f"at least {STANCE_LIMIT_MARGIN_RAD} rad inside its limits "
                f"[{lo[3 * i + k]:.4f}, {hi[3 * i + k]:.4f}]")
        q[6 + 3 * i:9 + 3 * i] = angles
    return q
