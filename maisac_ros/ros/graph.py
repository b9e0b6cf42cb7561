"""The emulator graph's topics with their message types and QoS classes."""

from __future__ import annotations

from collections.abc import Sequence

from maisac_ros.ros import topics

#: The graph's topics (maisac_ros.ros.topics) with their types and QoS class
#: ('design' = transient-local, 'pulse', 'report'; see maisac_ros.ros.qos).
KNOWN_TOPICS: dict[str, tuple[str, str]] = {
    topics.DESIGN: ('maisac_msgs/msg/Design', 'design'),
    topics.PROBING_REFERENCE: ('maisac_msgs/msg/ProbingReference', 'design'),
    topics.DL_REFERENCE: ('maisac_msgs/msg/DlReference', 'pulse'),
    topics.PULSE: ('maisac_msgs/msg/Pulse', 'pulse'),
    topics.MA_STATE: ('maisac_msgs/msg/MAState', 'pulse'),
    topics.OBS_BS: ('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_EVE: ('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_UE: ('maisac_msgs/msg/Observation', 'pulse'),
    topics.BS_DD_MAP: ('maisac_msgs/msg/DDMap', 'report'),
    topics.BS_DETECTION: ('maisac_msgs/msg/Detection', 'report'),
    topics.LINK_REPORT: ('maisac_msgs/msg/LinkReport', 'report'),
    topics.CPI_STATUS: ('maisac_msgs/msg/CpiStatus', 'report'),
    topics.READY: ('std_msgs/msg/String', 'design'),
}


def known_topics(detectors: Sequence[str] | None = None) -> dict[str, tuple[str, str]]:
    """`KNOWN_TOPICS` plus each detector's ``/maisac/eve/<name>/{dd_map,detection}``."""
    if detectors is None:
        from maisac_ros.detectors.registry import available_detectors

        detectors = sorted(available_detectors())
    out = dict(KNOWN_TOPICS)
    for name in detectors:
        out[topics.eve_dd_map(name)] = ('maisac_msgs/msg/DDMap', 'report')
        out[topics.eve_detection(name)] = ('maisac_msgs/msg/Detection', 'report')
    return out
