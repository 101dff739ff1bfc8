"""Every topic of the contract with its message type (DESIGN.md section 6, issue 7).

One string constant per topic; `TOPIC_TYPES` maps name -> message class (the recorder's table).

Namespaces (issue 18): the constants are the contract's names as seen from the run's
namespace, written absolute as DESIGN.md writes them (and as recordings, the analysis and the
Foxglove layout name the channels). A node creates its endpoints with `node_topic`: relative
names, which ROS resolves under the node's namespace (``-r __ns:=/run1``: /run1/joint_states).
/clock stays absolute, because rclpy's TimeSource subscribes to "/clock" itself; every node
maps it into its namespace with the rule ``/clock:=clock``
(tripod_runtime.parameters.node_options), so that a user's own rule for /clock still moves
every clock endpoint of the node together.
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, TimeReference
from visualization_msgs.msg import MarkerArray

CLOCK = "/clock"  # sim: simulation time
SIM_RUN = "/sim/run"  # sim: when the current run started (latched); a reset announces a new one
JOINT_STATES = "/joint_states"  # sim: 12 actuated joints, noisy q, q̇; applied τ
IMU = "/imu"  # sim: noisy base IMU, covariances filled
BASE_POSE = "/base_pose"  # sim: optional base position sensor
# the topic of each sensor of the registry (tripod_scenario.sensors.REGISTRY), by its name:
# the simulator publishes it, with the sensors' QoS (qos.SENSOR_QOS)
SENSOR_TOPICS: Mapping[str, str] = MappingProxyType(
    {"encoders": JOINT_STATES, "imu": IMU, "base_pose": BASE_POSE})
GROUND_TRUTH_STATE = "/ground_truth/state"  # sim: 18 coordinates, exact (analysis only)
DISTURBANCE = "/disturbance"  # sim: applied disturbance per coordinate (effort)
ESTIMATOR_STATE = "/estimator/state"  # estimator: 18 coordinates, q and q̇
ESTIMATOR_ODOM = "/estimator/odom"  # estimator: base with covariance
CONTROLLER_REFERENCE = "/controller/reference"  # controller: q_d, q̇_d (18)
CONTROLLER_EFFORT_COMMANDS = "/controller/effort_commands"  # controller: 12 efforts, stamp echoed
CONTROLLER_SLIDING_SURFACE = "/controller/sliding_surface"  # controller: s (18, position field)
DIAGNOSTICS = "/diagnostics"  # every node: counters (issue 7)
ROBOT_MARKERS = "/robot/markers"  # sim (truth), estimator (estimate): 3D view (issue 13)

TOPIC_TYPES: Mapping[str, type] = MappingProxyType({
    CLOCK: Clock,
    SIM_RUN: TimeReference,
    JOINT_STATES: JointState,
    IMU: Imu,
    BASE_POSE: PoseWithCovarianceStamped,
    GROUND_TRUTH_STATE: JointState,
    DISTURBANCE: JointState,
    ESTIMATOR_STATE: JointState,
    ESTIMATOR_ODOM: Odometry,
    CONTROLLER_REFERENCE: JointState,
    CONTROLLER_EFFORT_COMMANDS: JointState,
    CONTROLLER_SLIDING_SURFACE: JointState,
    DIAGNOSTICS: DiagnosticArray,
    ROBOT_MARKERS: MarkerArray,
})

ALL_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)

# Who alone publishes each input of the control loop in a run (DESIGN.md section 6, "from"):
# a second publisher on one of them is a second run in the same namespace (issue 18).
PRODUCERS: Mapping[str, str] = MappingProxyType({
    CLOCK: "simulator", **dict.fromkeys(SENSOR_TOPICS.values(), "simulator"),
    ESTIMATOR_STATE: "estimator", CONTROLLER_EFFORT_COMMANDS: "controller",
})


def topic_type(name: str) -> type:
    """Message class of topic ``name``; KeyError listing the known topics otherwise."""
    try:
        return TOPIC_TYPES[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; the contract has {ALL_TOPICS}") from None


def node_topic(name: str) -> str:
    """The name a node creates its publisher or subscription of topic ``name`` with: relative
    (resolved under the node's namespace), /clock absolute (see the module docstring)."""
    return name if name == CLOCK else name.lstrip("/")


def in_namespace(namespace: str, name: str) -> str:
    """Fully qualified name of contract topic ``name`` in ``namespace``: ("/run1",
    "/joint_states") -> "/run1/joint_states"; the root namespace "/" leaves it as it is."""
    return name if namespace == "/" else namespace.rstrip("/") + name


_LONGEST_FIRST = sorted(ALL_TOPICS, key=len, reverse=True)


def split_namespace(name: str) -> tuple[str, str] | None:
    """(namespace, contract topic) of a fully qualified ``name`` that ends in a contract topic:
    "/run1/joint_states" -> ("/run1", "/joint_states"), "/joint_states" -> ("/",
    "/joint_states"); None for a name outside the contract."""
    for topic in _LONGEST_FIRST:
        if name == topic:
            return "/", topic
        if name.endswith(topic) and len(name) > len(topic) + 1 and name.startswith("/"):
            return name[:-len(topic)], topic
    return None
