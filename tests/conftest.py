"""Shared fixtures: every test keeps DDS on loopback and on a domain of its own."""
import itertools
import os

import pytest

from tripod_description import RobotModel

# Tests never touch the network interface; each test that starts rclpy gets its own domain.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Valid Linux domain ids are 0..101; start from the pid so that two pytest runs side by side
# are unlikely to share a domain.
_domains = itertools.count(os.getpid() % 90)


def next_domain_id() -> int:
    """A domain id in 5..94, a new one for each call of this session (cycling)."""
    return 5 + next(_domains) % 90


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
