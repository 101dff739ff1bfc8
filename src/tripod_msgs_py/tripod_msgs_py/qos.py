"""QoS profiles of the contract (DESIGN.md sections 5, 6) and their rosbag2 YAML form (issue 6).

Sensor, state and command topics are RELIABLE (lock-step must not lose the measurement or the
command that answers it), KEEP_LAST with a small depth (a flood cannot queue without bound,
issue 7) and VOLATILE (late joiners do not get stale data); /sim/run alone is latched. /clock
keeps only the latest value; RELIABLE offers are compatible with rclpy's BEST_EFFORT /clock
subscription.

This is the only module of the package that imports rclpy (``rclpy.qos``, no node code, no
``rclpy.init`` needed).
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Iterable, Mapping

import yaml
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from tripod_common.stamps import NS_PER_S
from tripod_msgs_py import topics

SENSOR_DEPTH = 10
STATE_DEPTH = 10
COMMAND_DEPTH = 10
DIAGNOSTICS_DEPTH = 10
MARKERS_DEPTH = 5  # a view wants the latest frames, not a backlog

SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SENSOR_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=STATE_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=COMMAND_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=DIAGNOSTICS_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Latched (TRANSIENT_LOCAL, the newest only): a node that joins a running simulation learns
# which run it is in, so that only a later announcement makes a clock going back a reset.
RUN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# RELIABLE so that the recorder keeps every frame at 30 Hz (a frame is ~8 kB).
MARKERS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=MARKERS_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

WRITER_DEPTH = 1000  # samples a publisher keeps for a reliable reader that fell behind (2 s)


def offered(profile: QoSProfile) -> QoSProfile:
    """The profile a publisher offers: ``profile`` with a history of WRITER_DEPTH (2 s at
    500 Hz) unless it is latched (TRANSIENT_LOCAL, /sim/run: a late joiner gets the newest
    announcement only). A RELIABLE KEEP_LAST writer drops what its history no longer holds:
    a reader held up for more than its depth (the recorder, on a busy machine) would lose
    messages. /clock too: its readers keep only the newest sample (depth 1, rclpy's
    TimeSource subscribes BEST_EFFORT, so no writer resends to them), but with a writer
    history of one the recorder lost 858 clocks of a loaded 10 s run. The small depth of the
    readers (the nodes' input queues, bounded against floods) stays as it is."""
    if profile.history != HistoryPolicy.KEEP_LAST or \
            profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return profile
    return QoSProfile(history=profile.history, depth=max(profile.depth, WRITER_DEPTH),
                      reliability=profile.reliability, durability=profile.durability)


TOPIC_QOS: Mapping[str, QoSProfile] = MappingProxyType({
    topics.CLOCK: CLOCK_QOS,
    topics.SIM_RUN: RUN_QOS,
    **dict.fromkeys(topics.SENSOR_TOPICS.values(), SENSOR_QOS),  # every sensor's
    topics.GROUND_TRUTH_STATE: STATE_QOS,
    topics.DISTURBANCE: STATE_QOS,
    topics.ESTIMATOR_STATE: STATE_QOS,
    topics.ESTIMATOR_ODOM: STATE_QOS,
    topics.CONTROLLER_REFERENCE: STATE_QOS,
    topics.CONTROLLER_EFFORT_COMMANDS: COMMAND_QOS,
    topics.CONTROLLER_SLIDING_SURFACE: STATE_QOS,
    topics.DIAGNOSTICS: DIAGNOSTICS_QOS,
    topics.ROBOT_MARKERS: MARKERS_QOS,
})

_RMW_POLICY_STRINGS = frozenset({
    "system_default", "keep_last", "keep_all", "reliable", "best_effort", "best_available",
    "transient_local", "volatile", "automatic", "manual_by_topic", "unknown"})


def _policy_string(policy) -> str:
    """rmw's name of a policy (rmw/qos_string_conversions.h), as rosbag2 writes it from
    metadata version 9 (Jazzy) on: the lower-cased enum member name."""
    text = policy.name.lower()
    if text not in _RMW_POLICY_STRINGS:
        raise ValueError(f"QoS policy {policy!r} has no rosbag2 string")
    return text


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {"sec": ns // NS_PER_S, "nsec": ns % NS_PER_S}


def qos_to_dict(profile: QoSProfile) -> dict:
    """One rosbag2 QoS entry (rosbag2_storage/qos.cpp, metadata version 9) as a plain dict."""
    return {
        "history": _policy_string(profile.history),
        "depth": int(profile.depth),
        "reliability": _policy_string(profile.reliability),
        "durability": _policy_string(profile.durability),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": _policy_string(profile.liveliness),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def offered_qos_profiles_yaml(profiles: QoSProfile | Iterable[QoSProfile]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (ros2 profile): a YAML list."""
    if isinstance(profiles, QoSProfile):
        profiles = [profiles]
    return yaml.safe_dump([qos_to_dict(p) for p in profiles], sort_keys=False)


def topic_offered_qos_yaml(topic: str) -> str:
    """`offered_qos_profiles_yaml` of the profile the contract's publishers of ``topic``
    offer (`offered`)."""
    try:
        profile = TOPIC_QOS[topic]
    except KeyError:
        raise KeyError(f"no QoS profile for topic {topic!r}; known: {tuple(TOPIC_QOS)}") from None
    return offered_qos_profiles_yaml(offered(profile))
