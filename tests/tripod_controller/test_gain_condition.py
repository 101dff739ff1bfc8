"""Eq. 8's ε per joint (issue 27, item 6; tripod_controller.gain_condition) against a direct
simulation: MuJoCo's own answer to a torque on a joint of the standing robot.

At states of a closed-loop run (ID on the true state, the paper's square, no disturbance),
the plant's data is copied and stepped through mj_forward with and without a torque on one
joint: the difference of the two qacc is what the disturbance does to the accelerations,
contacts and all. It must be N_c(q) d of `disturbance_acceleration` and stay within ε.
"""
from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from tripod_controller.gain_condition import (
    LEG_JOINTS,
    disturbance_acceleration,
    epsilon,
    main,
    peak_torque_nm,
    violations,
)
from tripod_controller.laws import DhsmcConfig
from tripod_description import COORDINATES
from tripod_loop.closed_loop import ClosedLoop
from tripod_scenario import ScenarioConfig

pytestmark = pytest.mark.core

QUIET = replace(ScenarioConfig(), shock_torque_nm=0.0, load_torque_nm=0.0)
# (joint, torque): sizes that leave every foot inside its friction cone (|f_t| / f_n < 0.65
# here). 3 N m on a knee alone pushes its foot to the cone (μ = 1): the foot would slide,
# and no rigid-contact bound holds for a sliding foot (the sweep's footing judges that).
CASES = (("leg1_hip_yaw", 3.0), ("leg2_hip_pitch", 3.0), ("leg3_knee", 0.5),
         ("arm_joint1", 3.0))


@pytest.fixture(scope="module")
def states():
    """Plant data at eight instants of the first 2 s of the paper scenario (the base on its
    way to the first corner and along the first side, the arm rising)."""
    loop = ClosedLoop(QUIET, controller="id", estimator="truth")
    robot = loop.sim.plant.robot
    out = []
    for k in range(1000):
        loop.step()
        if k % 125 == 60:
            d = mujoco.MjData(robot.mj)
            mujoco.mj_copyData(d, robot.mj, loop.sim.plant.data)
            out.append(d)
    loop.close()
    return robot, out


@pytest.fixture(scope="module")
def eps():
    """ε of 1 N m on each joint of CASES (linear in the torque)."""
    return epsilon(QUIET, tuple(j for j, _ in CASES), torque_nm=1.0, step_s=0.02)


def _mujoco_response(robot, data, joint, torque_nm):
    d = mujoco.MjData(robot.mj)
    qacc = []
    for tau in (0.0, torque_nm):
        mujoco.mj_copyData(d, robot.mj, data)
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[COORDINATES.index(joint)] = tau
        mujoco.mj_forward(robot.mj, d)
        qacc.append(d.qacc.copy())
    return qacc[1] - qacc[0]


@pytest.mark.parametrize("joint, torque_nm", CASES)
def test_the_constrained_response_is_mujocos_and_stays_within_epsilon(states, eps, joint,
                                                                      torque_nm):
    robot, datas = states
    for data in datas:
        got = _mujoco_response(robot, data, joint, torque_nm)
        want = disturbance_acceleration(robot, data.qpos.copy(), [joint],
                                        torque_nm=torque_nm)[0]
        # 20 %: MuJoCo's contacts are soft (solimp 0.95: a constraint yields about
        # (1 - 0.95) / 0.95 = 5 % of its rigid reaction), N_c is rigid. A hip yaw or the arm
        # hardly loads the contacts (under 0.5 % seen), a hip pitch more (4-7 %), a knee's
        # torque goes into the softest direction, the feet's normals (9-16 %; the same at
        # 0.1 N m: softness, linear, not the cone)
        assert np.linalg.norm(got - want) <= 0.20 * np.linalg.norm(want), (joint, data.time)
        # ε is the max over the reference's configurations; the plant is within a
        # millimetre of them and its contacts soft: 15 % (at most 10 % seen, on a hip pitch)
        bound = torque_nm * eps.of(joint)
        worst = int(np.argmax(np.abs(got) / bound))
        assert np.abs(got)[worst] <= 1.15 * bound[worst], (joint, COORDINATES[worst])


def test_epsilon_is_linear_in_the_torque_and_falls_with_the_plants_mass():
    joints = ("leg2_hip_pitch",)
    e3 = epsilon(QUIET, joints, torque_nm=3.0, step_s=0.5)
    e6 = epsilon(QUIET, joints, torque_nm=6.0, step_s=0.5)
    np.testing.assert_allclose(e6.envelope, 2 * e3.envelope, rtol=1e-12)  # N_c d is linear
    heavy = epsilon(QUIET, joints, torque_nm=3.0, step_s=0.5, mass_scale=1.25)
    # every body's mass and inertia 1.25 times: N_c falls, but by less than 1 / 1.25, as the
    # joints' armature (the motors' rotors) is not scaled
    assert (heavy.envelope < e3.envelope).all()
    assert (heavy.envelope > e3.envelope / 1.25).all()


def test_peak_torque_is_the_shock_or_the_load_or_both_where_they_overlap():
    assert peak_torque_nm(ScenarioConfig()) == 3.0  # the paper's: no overlap
    assert peak_torque_nm(replace(ScenarioConfig(), load_start_s=1.1)) == 4.5


def test_the_shipped_switching_gain_misses_eq_8_where_the_rigid_contacts_say():
    """Regression of a finding (issue 27): K1 = 1.5 x the bound measured in one ID run covers
    the paper's disturbance on leg 1's hip yaw on 15 coordinates, not on leg 2's hip pitch
    and the arm's first two joints, which that run's configuration did not show."""
    e = epsilon(ScenarioConfig(), ("leg1_hip_yaw",))
    bad = [name for name, _, _ in violations(DhsmcConfig().k1, e.envelope)]
    assert bad == ["leg2_hip_pitch", "arm_joint1", "arm_joint2"]
    assert violations(2.0 * np.asarray(DhsmcConfig().k1), e.envelope) == []


def test_cli_prints_epsilon_and_checks_a_parameter_file(capsys, tmp_path):
    from pathlib import Path
    cfg = Path(__file__).resolve().parents[2] / "config"
    assert main(["--joint", "leg1_hip_yaw", "--params", str(cfg / "dhsmc.yaml")]) == 1
    out = capsys.readouterr().out
    assert "violated on 3: leg2_hip_pitch, arm_joint1, arm_joint2" in out
    assert main(["--joint", "nowhere"]) == 2
    assert "joints: expected names among" in capsys.readouterr().err
    assert len(LEG_JOINTS) == 9 and all(j.startswith("leg") for j in LEG_JOINTS)
