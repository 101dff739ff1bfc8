"""The ROS graph around a node (tripod_runtime.graph): a publisher's subscribers in the node's
namespace (the simulator's start hold reads them) and the second source of an input.

Real rclpy nodes in one context; the middleware's threads update the graph, so a query is
polled until discovery answers (a generous deadline against hangs, no fixed sleep).
"""
from __future__ import annotations

import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tripod_msgs_py import qos, topics
from tripod_runtime import graph, parameters

DISCOVERY_S = 10.0  # wall deadline for the graph to show an endpoint (only against hangs)


@pytest.fixture
def nodes(ros_context):
    made = []

    def make(name, namespace="/"):
        made.append(Node(name, namespace=namespace, context=ros_context))
        return made[-1]
    yield make
    for n in made:
        n.destroy_node()


def test_the_subscribers_of_a_publisher_are_the_nodes_of_its_namespace_and_none_before(nodes):
    sim = nodes("sim", "/run1")
    truth = parameters.contract_publisher(sim, topics.GROUND_TRUTH_STATE)
    assert graph.subscriber_nodes(sim, truth) is None  # nobody matched yet
    name = topics.node_topic(topics.GROUND_TRUTH_STATE)
    nodes("recorder", "/run1").create_subscription(JointState, name, lambda m: None,
                                                   qos.TOPIC_QOS[topics.GROUND_TRUTH_STATE])
    elsewhere = nodes("viewer", "/run2")  # another run's node on this topic: not counted
    elsewhere.create_subscription(JointState, "/run1/" + name, lambda m: None,
                                  qos.TOPIC_QOS[topics.GROUND_TRUTH_STATE])

    def both_named():  # both matched, and the graph knows their nodes' names by now
        infos = sim.get_subscriptions_info_by_topic(truth.topic_name)
        return truth.get_subscription_count() == 2 and len(infos) == 2 and \
            not any(i.node_name.startswith("_NODE_NAME_UNKNOWN") for i in infos)
    assert graph.wait_for_graph(both_named, DISCOVERY_S)
    assert graph.subscriber_nodes(sim, truth) == {"recorder"}


def test_the_second_source_is_said_and_counted_by_the_check_that_found_it(nodes):
    ctrl = nodes("controller")
    check = graph.SourceCheck(ctrl, [topics.CLOCK])
    assert check.second_source() == "" and check.as_counters()["source_conflicts"] == 0
    for sim in (nodes("sim_a"), nodes("sim_b")):
        parameters.contract_publisher(sim, topics.CLOCK)
    ctrl.create_subscription(topics.topic_type(topics.CLOCK), topics.CLOCK, lambda m: None,
                             qos.CLOCK_QOS)
    resolved = ctrl.resolve_topic_name(topics.CLOCK)
    graph.wait_for_graph(lambda: len(graph.publisher_names(ctrl, resolved)) == 2, DISCOVERY_S)
    second = check.second_source()
    assert "/sim_a" in second and "/sim_b" in second
    counters = check.as_counters()  # after the check: its counts
    assert counters[f"publishers {topics.CLOCK}"] == 2 and counters["source_conflicts"] == 1
    assert counters["source_conflict"] == second


def test_the_type_hash_is_that_of_the_nodes_own_subscription_on_the_first_name_it_has(nodes):
    from sensor_msgs.msg import Imu
    rec = nodes("recorder")
    rec.create_subscription(Imu, "imu", lambda m: None, qos.SENSOR_QOS)
    other = nodes("estimator")  # a subscription on joint_states, but not the recorder's
    other.create_subscription(JointState, "joint_states", lambda m: None, qos.SENSOR_QOS)

    def own_imu_seen():
        return any(i.node_name == "recorder" and i.topic_type_hash
                   for i in rec.get_subscriptions_info_by_topic("imu")) and \
            any(i.node_name == "estimator" for i in rec.get_subscriptions_info_by_topic(
                "joint_states"))
    assert graph.wait_for_graph(own_imu_seen, DISCOVERY_S)
    imu_hash = graph.own_type_hash(rec, ["joint_states", "imu"])  # not the estimator's
    [estimator] = rec.get_subscriptions_info_by_topic("joint_states")
    assert imu_hash.startswith("RIHS01_") and imu_hash != str(estimator.topic_type_hash)
    assert graph.own_type_hash(rec, ["clock"]) == ""
