"""ros2msg schemas for MCAP (issue 6): the definitions we produce decode what rclpy serializes.

Two independent readers check each topic type of the contract: mcap-ros2-support (encode with
its dynamic serializer built from our text, decode with rclpy) and rosbags (parse our text,
decode rclpy's bytes).
"""
import array

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from tripod_msgs_py import conversions as conv
from tripod_msgs_py import mcap_schema, topics
from tripod_msgs_py.names import ACTUATED_JOINTS

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def sample_messages():
    """One fully populated message per topic type (non-trivial values everywhere)."""
    rng = np.random.default_rng(7)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    stamp = conv.ns_to_stamp(1_234_567_891)
    cov3, cov6 = rng.normal(size=(3, 3)), rng.normal(size=(6, 6))
    return {
        "rosgraph_msgs/msg/Clock": conv.clock_to_msg(stamp),
        "sensor_msgs/msg/JointState": conv.encoders_to_msg(stamp, *rng.normal(size=(3, 12))),
        "sensor_msgs/msg/Imu": conv.imu_to_msg(
            stamp, q, rng.normal(size=3), rng.normal(size=3), orientation_cov=cov3,
            angular_velocity_cov=2 * cov3, linear_acceleration_cov=3 * cov3),
        "geometry_msgs/msg/PoseWithCovarianceStamped": conv.pose_to_msg(
            stamp, rng.normal(size=3), q, cov6),
        "nav_msgs/msg/Odometry": conv.odom_to_msg(
            stamp, rng.normal(size=3), q, rng.normal(size=3), rng.normal(size=3),
            pose_cov=cov6, twist_cov=2 * cov6),
        "diagnostic_msgs/msg/DiagnosticArray": conv.counters_to_msg(
            stamp, "estimator_node", {"rejected": 4, "recoveries": 1, "rtf": 0.5},
            level=conv.DIAG_WARN, message="covariance repaired", hardware_id="sim"),
        "visualization_msgs/msg/MarkerArray": _markers(stamp),
        "sensor_msgs/msg/TimeReference": conv.run_start_to_msg(1_797_000_000_123_456_789,
                                                               start=stamp),
    }


def _markers(stamp):
    """The simulator's MarkerArray at the stance: every marker type we use, points included."""
    from tripod_description import RobotModel
    from tripod_msgs_py.markers import MarkersConfig, truth_markers
    robot = RobotModel.load()
    markers = truth_markers(robot, MarkersConfig(), square_xy=np.ones((4, 2)))
    return markers.to_msg(stamp, robot.stance_q())


SAMPLES = sample_messages()
TYPES = sorted({mcap_schema.type_name(t) for t in topics.TOPIC_TYPES.values()})


def test_every_topic_type_has_a_sample():
    assert set(TYPES) == set(SAMPLES)


def fields_equal(a, b) -> bool:
    """Deep equality of an rclpy message and anything with the same attribute names."""
    if hasattr(a, "get_fields_and_field_types"):
        return all(fields_equal(getattr(a, f), getattr(b, f))
                   for f in a.get_fields_and_field_types())
    if isinstance(a, (list, tuple, array.array, np.ndarray)):
        return len(a) == len(b) and all(fields_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, bytes) and not isinstance(b, bytes):  # a `byte` field decoded as int
        return a == bytes([int(b)])
    return bool(a == b)


def to_plain(value):
    """An rclpy message as plain Python (dicts, lists, ints for `byte`) for mcap-ros2's encoder."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        return [to_plain(v) for v in value]
    if isinstance(value, bytes) and len(value) == 1:
        return value[0]
    if isinstance(value, np.generic):
        return value.item()
    return value


@pytest.mark.parametrize("name", TYPES)
def test_schema_structure(name):
    schema = mcap_schema.ros2msg_schema(name)
    assert schema.name == name and schema.encoding == "ros2msg"
    text = schema.data.decode()
    assert not text.startswith("=")  # the root type's own text comes first, undelimited
    blocks = text.split("=" * 80 + "\n")
    dep_names = [b.splitlines()[0] for b in blocks[1:]]
    assert all(d.startswith("MSG: ") for d in dep_names)
    assert len(dep_names) == len(set(dep_names))  # every dependency once
    assert all("=" * 81 not in line for line in text.splitlines())
    # Closed under dependencies: every non-primitive field type has its block.
    defined = {name.replace("/msg/", "/")} | {d[len("MSG: "):] for d in dep_names}
    pkg = name.split("/")[0]
    bodies = [blocks[0]] + [b.split("\n", 1)[1] for b in blocks[1:]]  # drop "MSG: ..." lines
    for body, body_pkg in zip(bodies, [pkg] + [d[5:].split("/")[0] for d in dep_names]):
        for dep in mcap_schema.msg_dependencies(body_pkg, body):
            assert dep in defined, f"{name}: {dep} used but not defined"


def test_known_dependency_list_of_odometry():
    text = mcap_schema.message_definition(topics.TOPIC_TYPES[topics.ESTIMATOR_ODOM])
    deps = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert deps == ["std_msgs/Header", "builtin_interfaces/Time",
                    "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                    "geometry_msgs/Point", "geometry_msgs/Quaternion",
                    "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                    "geometry_msgs/Vector3"]


@pytest.mark.parametrize("name", TYPES)
def test_mcap_ros2_encodes_what_rclpy_decodes(name):
    msg = SAMPLES[name]
    text = mcap_schema.message_definition(type(msg))
    encoded = serialize_dynamic(name, text)[name](to_plain(msg))
    decoded = deserialize_message(encoded, type(msg))
    assert decoded == msg
    # and the other way: rclpy's bytes through mcap-ros2's decoder built from our text
    back = generate_dynamic(name, text)[name](serialize_message(msg))
    assert fields_equal(msg, back)


@pytest.mark.parametrize("name", TYPES)
def test_rosbags_decodes_rclpy_bytes_with_our_definition(name):
    msg = SAMPLES[name]
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(mcap_schema.message_definition(name), name))
    back = store.deserialize_cdr(serialize_message(msg), name)
    assert fields_equal(msg, back)


def test_type_name_and_errors():
    assert mcap_schema.type_name(JointState) == "sensor_msgs/msg/JointState"
    assert mcap_schema.type_name(JointState()) == "sensor_msgs/msg/JointState"
    with pytest.raises(ValueError, match="not a generated ROS 2 message class"):
        mcap_schema.type_name(dict)
    with pytest.raises(ValueError, match="'pkg/msg/Name' or 'pkg/Name'"):
        mcap_schema.find_msg_file("JointState")
    with pytest.raises(mcap_schema.MessageDefinitionNotFound,
                       match="sensor_msgs/msg/NoSuchMsg.msg not found"):
        mcap_schema.message_definition("sensor_msgs/msg/NoSuchMsg")
    with pytest.raises(mcap_schema.MessageDefinitionNotFound, match="is the package"):
        mcap_schema.find_msg_file("no_such_pkg/msg/Foo")


def test_msg_file_found_in_installed_share():
    path = mcap_schema.find_msg_file("sensor_msgs/msg/JointState")
    assert path.parts[-3:] == ("sensor_msgs", "msg", "JointState.msg")
    assert "float64[] position" in path.read_text()


def test_dependency_parser_cases():
    text = ("# comment line with geometry_msgs/Point\n"
            "uint8 OK=0\n"
            "string<=10 label\n"
            "Header header\n"
            "Vector3[] vs  # same package, unbounded array\n"
            "geometry_msgs/msg/Point[<=4] points\n"
            "std_msgs/Header again\n"
            "float64[36] covariance\n")
    assert mcap_schema.msg_dependencies("geometry_msgs", text) == [
        "std_msgs/Header", "geometry_msgs/Vector3", "geometry_msgs/Point"]


def test_actuated_joint_names_survive_mcap_ros2_decode():
    msg = conv.encoders_to_msg(0.5, np.arange(12.0), np.zeros(12), np.ones(12))
    text = mcap_schema.message_definition(JointState)
    back = generate_dynamic("sensor_msgs/msg/JointState", text)[
        "sensor_msgs/msg/JointState"](serialize_message(msg))
    assert list(back.name) == list(ACTUATED_JOINTS)
    np.testing.assert_array_equal(back.position, np.arange(12.0))
