"""Golden seeded runs of the simulator core (issue 24 section 1, issue 26): the sensor samples
and the plant trajectory of a seed, pinned bit for bit.

Every speed-up of tripod_sim (the plant's stepping, the sensors' noise and quaternions, the
delay line, the disturbance) must keep the same random draws in the same order and the same
arithmetic: the sweep, the tests comparing a `ClosedLoop` with the ROS run and the paper
comparison all rest on a seed giving one run. The values were recorded from the code before
issue 24's changes (the run below; MuJoCo and numpy as pinned in requirements.txt, x86-64).
A hash fails on any change; the explicit leading values say which stream moved and how (a
noise sign flip shows as a mirrored value).
"""
import hashlib
import math
from dataclasses import replace

import numpy as np
import pytest

from tripod_description import ACTUATED
from tripod_scenario import ScenarioConfig, SensorSpec
from tripod_sim.simulation import SimConfig, Simulation

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

PERIODS = 200  # 0.4 s: the shock (0.1 to 0.2 s) and the load (from 0.3 s) inside
# the shock and the load early, so that 200 periods go through both
SCENARIO = ScenarioConfig(shock_start_s=0.1, shock_end_s=0.2, load_start_s=0.3)
# every bias drawn (the draws at construction come first, in a fixed order)
BIASED = replace(
    SensorSpec(),
    encoders=replace(SensorSpec().encoders, position_bias_std_rad=1e-3,
                     velocity_bias_std_rad_s=0.01),
    imu=replace(SensorSpec().imu, orientation_bias_std_rad=0.01, gyro_bias_std_rad_s=0.002,
                accel_bias_std_m_s2=0.02),
    base_pose=replace(SensorSpec().base_pose, position_bias_std_m=1e-3,
                      orientation_bias_std_rad=3e-3))
# name: (seed, sensors, command delay in periods)
RUNS = {"seed 0": (0, SensorSpec(), 0), "seed 3, biases, delay 2": (3, BIASED, 2)}

# sha256 of each stream's float64 bytes, stacked over the run (C order)
GOLDEN_SHA256 = {
    "seed 0": {
        "encoders": "8f16c12d7b3b948dffbd886de7b99e752431d70085d971f595a6436abe88a5c8",
        "imu": "6aceafab6cb1ac011aed90926f9d26404cfdd9f12f0193f288a81649c4710b61",
        "base_pose": "ab373394f2b05a0a41b4181165ca8703a7cb92e5dcbd72dbc3f20caf449b5cc5",
        "q": "7b0606b1d2655d4dc1ee57dee559a7f1d404ae8c6b0813424d46204930d15cff",
        "qd": "9ba478ddec82eda7d5361023a80f805913ee150e914d0e1ed1cae84a677d1d9b",
        "applied_torque": "e2e88cf4f81d64e45bd0990fcf51907d8ed7652a36a43d1f03dc0f6a4f68a943",
    },
    "seed 3, biases, delay 2": {
        "encoders": "976a3257f2fd52b47c00d436e6773414e4a81f72f2a1bc16697e36237f5b69b6",
        "imu": "00d9631713ebd58b3c67a93167c186fba9d8fe688089200c052c5a856967127d",
        "base_pose": "1a1b3c20342139bb1f28c011a8c06e64d905f614b84d19237105b089f4be06dc",
        "q": "96285a3e1edec7ab12c5882eb78364ac01877381b33be9e79b2d88dc488f9b06",
        "qd": "9aff48cdc5572b15c7016aca7d3011faae3e3245b063d09e64c3936cba928716",
        "applied_torque": "a77ef2f47b9a5c45050998bd8d7aebbfaabe36d1549739f2b2724d7ac5084af4",
    },
}
# the second sample of each sensor (the first whose noise follows a step), and the last base
# position: readable where a hash is not
GOLDEN_SECOND = {
    "seed 0": {
        "encoders": [4.4324578793841134e-05, 0.3569641290058619, 1.7290651598401416],
        "imu": [0.9999699689765779, -0.007080333271080392, 0.0013685406819513816,
                -0.0028385070290958404, 0.02239067686703556, 0.053680224801433175,
                0.0039725720084053, 0.29271195362574154, -0.1702968811039537,
                0.17806675326916702],
        "base_pose": [7.83161276267321e-06, -0.0005749917744586422, 0.1086071990695273,
                      0.9999565166460661, 0.007847860782740492, 0.00017805141741174664,
                      -0.00503430192710509],
    },
    "seed 3, biases, delay 2": {
        "encoders": [0.0016639385223530963, 0.3506878864411698, 1.7309765650394215],
        "imu": [0.9998185556274527, 0.002959281832872725, 0.0035582145247516628,
                0.01847802975059374, 0.03226892069372923, 0.06942522838948491,
                -8.104012143567499e-06, 0.2772928062184801, -0.31664297623468524,
                0.08513910940413467],
        "base_pose": [0.000461916141819624, -0.00011148967344415113, 0.10929804473810588,
                      0.9999823970475668, -0.004517164253613761, -0.0033944556471620668,
                      -0.0018106609201994136],
    },
}
GOLDEN_LAST_BASE_XYZ = {
    "seed 0": [-0.0011388913657767211, -0.0018052639583366157, 0.09119149109913328],
    "seed 3, biases, delay 2": [-0.0010560097228906754, -0.0015868128334220733,
                                0.09040905094121272],
}


def golden_run(seed: int, sensors: SensorSpec, delay: int) -> dict[str, np.ndarray]:
    """PERIODS periods under a fixed torque law, a function of the plant's state and k alone:
    a PD hold of the actuated joints at the keyframe plus a small sinusoid per joint (the
    robot sags onto its contacts and keeps standing, the shock and the load act). Returns the
    stacked samples of each sensor and the plant's q, q̇ and applied torque after each step."""
    sim = Simulation(SimConfig(seed=seed), sensors,
                     replace(SCENARIO, command_delay_periods=delay))
    p = sim.plant
    q0 = p.data.qpos[ACTUATED].copy()
    out = {k: [] for k in GOLDEN_SHA256["seed 0"]}
    for k in range(PERIODS):
        m = sim.sample()
        for key in ("encoders", "imu", "base_pose"):
            if getattr(m, key) is not None:
                out[key].append(getattr(m, key).copy())
        tau = 20.0 * (q0 - p.data.qpos[ACTUATED]) - 0.5 * p.data.qvel[ACTUATED] \
            + np.array([0.3 * math.sin(0.05 * k + j) for j in range(12)])
        assert sim.step(tau) == ""
        out["q"].append(p.q)
        out["qd"].append(p.qd)
        out["applied_torque"].append(p.applied_torque())
    return {k: np.array(v, dtype=np.float64) for k, v in out.items()}


@pytest.mark.parametrize("name", list(RUNS))
def test_a_seed_gives_the_recorded_samples_and_trajectory_bit_for_bit(name):
    run = golden_run(*RUNS[name])
    # the rates: encoders every period, IMU at 250 Hz, base pose at 100 Hz
    assert {k: v.shape for k, v in run.items()} == {
        "encoders": (200, 24), "imu": (100, 10), "base_pose": (40, 7), "q": (200, 18),
        "qd": (200, 18), "applied_torque": (200, 12)}
    for key, values in GOLDEN_SECOND[name].items():
        assert run[key][1][:len(values)].tolist() == values, key
    assert run["q"][-1][:3].tolist() == GOLDEN_LAST_BASE_XYZ[name]
    digests = {k: hashlib.sha256(v.tobytes()).hexdigest() for k, v in run.items()}
    assert digests == GOLDEN_SHA256[name]


def test_a_reset_replays_the_same_run():
    # the noise generator is rebuilt from the seed at every reset: one Simulation, two runs
    seed, sensors, delay = RUNS["seed 3, biases, delay 2"]
    sim = Simulation(SimConfig(seed=seed), sensors, replace(SCENARIO, command_delay_periods=delay))
    runs = []
    for _ in range(2):
        sim.reset()
        z = []
        for k in range(20):
            m = sim.sample()
            z.append(np.concatenate([v for v in (m.encoders, m.imu, m.base_pose)
                                     if v is not None]))
            sim.step(np.full(12, 0.1 * math.sin(k)))
        runs.append(np.concatenate(z + [sim.plant.q]))
    assert runs[0].tobytes() == runs[1].tobytes()


def test_the_samples_are_the_same_whichever_path_normalizes_the_quaternions(monkeypatch):
    # tripod_sim.kernels normalizes the orientations itself only where numpy's dot of four
    # values is the sequential sum (SEQUENTIAL_DOT, measured at import); elsewhere numpy's
    # dot does, as before. Where both hold (here), the two paths give the very same run.
    from tripod_sim import kernels, sensors
    assert kernels.SEQUENTIAL_DOT == kernels._dot_is_sequential()
    monkeypatch.setattr(sensors, "SEQUENTIAL_DOT", not kernels.SEQUENTIAL_DOT)
    name = "seed 3, biases, delay 2"
    run = golden_run(*RUNS[name])
    digests = {k: hashlib.sha256(v.tobytes()).hexdigest() for k, v in run.items()}
    assert digests == GOLDEN_SHA256[name]
