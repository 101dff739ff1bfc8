"""Shared fixtures: every test keeps DDS on loopback and on a domain of its own."""
import collections
import fcntl
import itertools
import os
import tempfile
from pathlib import Path

import pytest

from tripod_description import RobotModel

# Tests never touch the network interface; each test that starts rclpy gets its own domain.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Valid Linux domain ids are 0..101. Two pytest runs side by side (a developer's and a
# benchmark's) must never share one: each id in use is held with a lock file that every
# session on this machine honours; a session keeps its last HELD_DOMAINS ids locked (a test
# uses at most a few, for as long as it runs) and skips ids another session holds.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "tripod-test-domains"
HELD_DOMAINS = 8
_domains = itertools.count(os.getpid() % 90)
_held: collections.deque = collections.deque()


def next_domain_id() -> int:
    """A domain id in 5..94 that no other test session on this machine is using, a new one
    for each call of this session (cycling)."""
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    for _ in range(90):
        domain = 5 + next(_domains) % 90
        fh = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # another session's
            fh.close()
            continue
        _held.append(fh)
        while len(_held) > HELD_DOMAINS:
            _held.popleft().close()  # closing releases the lock
        return domain
    raise RuntimeError(f"every test domain id is held by other sessions ({DOMAIN_LOCK_DIR})")


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    return RobotModel.load()


@pytest.fixture(scope="module")
def standing_plant(robot):
    """A plant settled for 0.2 s on its soft contacts under ID at the stance (the inverse
    dynamics tests' standing state)."""
    from tripod_controller.controller import make_controller
    from tripod_scenario.scenario import ScenarioConfig
    from tripod_sim.plant import Plant
    plant = Plant(robot)
    ctrl = make_controller("id", robot, ScenarioConfig(start_hold_s=5.0, to_corner_s=0.1,
                                                       side_s=0.1, back_s=0.1))
    for _ in range(100):
        plant.step(ctrl.compute(0.0, plant.q, plant.qd).tau)
    return plant


@pytest.fixture
def ros_context():
    """A fresh rclpy Context on a fresh domain id, shut down after the test."""
    import rclpy
    ctx = rclpy.Context()
    domain = next_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    rclpy.init(context=ctx, domain_id=domain)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
