"""rclpy's QoS profiles of the graph, built from the data of `maisac_ros.graph.qos` (what each
profile is and why: there), and the rules that need rclpy's objects: a recorder's subscription
matching whatever publishers it finds (`subscription_qos`) and a bag's record of the QoS they
offered (`qos_to_dict`).

A node does not pick a profile: ``self.publisher(topic)`` / ``self.subscription(topic, ...)``
(`maisac_ros.ros.node.ParamNode`) take the topic's from the graph's table (`profile_for`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from maisac_ros.graph import qos as spec
from maisac_ros.graph.description import topic_spec
from maisac_ros.graph.qos import RECORD_DEPTH, QosSpec

__all__ = [
    'COLLECTOR_QOS',
    'DESIGN_QOS',
    'HEARTBEAT_QOS',
    'LATCHED_READER_QOS',
    'PULSE_QOS',
    'READY_QOS',
    'RECORD_DEPTH',
    'REPORT_QOS',
    'REPORT_WRITER_QOS',
    'profile',
    'profile_for',
    'qos_to_dict',
    'subscription_qos',
]


@cache
def profile(q: QosSpec) -> QoSProfile:
    """rclpy's QoSProfile of ``q``."""
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_ALL if q.history == 'keep_all' else QoSHistoryPolicy.KEEP_LAST,
        depth=q.depth,
        reliability=QoSReliabilityPolicy.RELIABLE if q.reliable else QoSReliabilityPolicy.BEST_EFFORT,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL if q.latched else QoSDurabilityPolicy.VOLATILE,
        liveliness=(
            QoSLivelinessPolicy.AUTOMATIC if q.liveliness == 'automatic' else QoSLivelinessPolicy.SYSTEM_DEFAULT
        ),
    )


def profile_for(topic: str, side: str) -> QoSProfile:
    """The QoS of one side of a topic of the graph (`maisac_ros.graph.description.TopicSpec.qos`)."""
    return profile(topic_spec(topic).qos(side))


# The named profiles, for code that is no node of the graph (tests, benchmarks, tools).
PULSE_QOS = profile(spec.PULSE)
DESIGN_QOS = profile(spec.DESIGN)
LATCHED_READER_QOS = profile(spec.LATCHED_READER)
REPORT_QOS = profile(spec.REPORT)
REPORT_WRITER_QOS = profile(spec.REPORT_WRITER)
COLLECTOR_QOS = profile(spec.COLLECTOR)
READY_QOS = profile(spec.READY)
HEARTBEAT_QOS = profile(spec.HEARTBEAT)


def _duration_dict(duration: Duration) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """One entry of rosbag2's ``offered_qos_profiles`` channel metadata (format version ≥ 9).

    Policies are the rmw short names (``keep_last``, ``reliable``, ``transient_local``, ...),
    durations ``{sec, nsec}``; dump a list of these as YAML for the MCAP channel metadata.
    """
    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def subscription_qos(
    offered: Sequence[QoSProfile] | None, base: QoSProfile | None, keep_all: bool = False
) -> QoSProfile:
    """rosbag2's adaptive rule: reliable / transient-local only if every publisher offers it.

    History KEEP_LAST `RECORD_DEPTH` (default), or KEEP_ALL: then a burst longer than the
    publisher's history is buffered by the reader instead of overwritten, but once the reader's
    resource limits are reached it stops acknowledging, and a reliable KEEP_LAST publisher's
    ``publish()`` blocks and fails ("cannot publish data", seen in bench_record): a recorder must
    not do that to the graph, so KEEP_ALL is opt-in.
    """
    if offered:
        reliable = all(q.reliability == QoSReliabilityPolicy.RELIABLE for q in offered)
        durable = all(q.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    else:
        reliable = base is None or base.reliability == QoSReliabilityPolicy.RELIABLE
        durable = base is not None and base.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_ALL if keep_all else QoSHistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=QoSReliabilityPolicy.RELIABLE if reliable else QoSReliabilityPolicy.BEST_EFFORT,
        durability=(QoSDurabilityPolicy.TRANSIENT_LOCAL if durable else QoSDurabilityPolicy.VOLATILE),
    )
