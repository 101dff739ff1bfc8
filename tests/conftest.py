"""Shared fixtures: every test keeps DDS on loopback and on a domain of its own."""
import itertools
import os

import pytest

from tripod_description import RobotModel

# Tests never touch the network interface; each test that starts rclpy gets its own domain.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
_BASE_DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "61")) % 100
_domains = itertools.count()


def next_domain_id() -> int:
    """A domain id unused by earlier tests of this session (0..100 cycles, skipping ours)."""
    return 101 + (_BASE_DOMAIN + next(_domains)) % 100


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    return RobotModel.load()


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
