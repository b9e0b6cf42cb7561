"""The ready handshake's expected endpoints as a node parameter: ``['TOPIC=NODE[,NODE...]', ...]``.

`maisac_ros.graph.build.build_graph` gives every node the publishers its subscriptions must hear
(the recorder's ``ready_publishers``) and the subscribers its writers must reach
(``ready_subscribers``) before it announces ready; the node checks them against the live graph
(`maisac_ros.ros.matching`). A ROS string-array parameter cannot be empty: its default is ``['']``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from maisac_ros.errors import ParameterError

__all__ = ['endpoints_param', 'parse_endpoints']


def endpoints_param(endpoints: Mapping[str, Sequence[str]]) -> list[str]:
    """{topic: [node names]} -> ``['TOPIC=NODE,NODE', ...]`` (sorted by topic)."""
    return [f'{topic}={",".join(nodes)}' for topic, nodes in sorted(endpoints.items()) if nodes]


def parse_endpoints(entries: Sequence[str], field: str) -> dict[str, list[str]]:
    """``['TOPIC=NODE[,NODE...]', ...]`` -> {topic: nodes}; ``field`` (``node.parameter``) names
    the parameter in the error of a malformed entry. Empty entries are skipped (a ROS string
    array parameter cannot be empty, so its default is ``['']``)."""
    out: dict[str, list[str]] = {}
    for entry in entries:
        if not entry:
            continue
        topic, sep, nodes = entry.partition('=')
        names = [n.strip().lstrip('/') for n in nodes.split(',') if n.strip()]
        if not sep or not topic.startswith('/') or not names:
            raise ParameterError(field, "'TOPIC=NODE[,NODE...]' entries", entry)
        known = out.setdefault(topic.strip(), [])
        known.extend(n for n in names if n not in known)
    return out
