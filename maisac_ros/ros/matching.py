"""Is every expected endpoint matched? Both sides of a DDS match, for the ready handshake.

A reliable sample reaches a reader only if the *writer* has matched it when it publishes: a
volatile writer keeps nothing for a reader it matches later. Discovery is asymmetric, though.
The reader matches when the writer's announcement (SEDP) reaches its participant, the writer
when the reader's reaches its own; either may come seconds after the other (a lost
announcement waits for the next heartbeat). So a node that only checks its subscriptions
(`unmatched_publishers`) can announce ready to a graph whose writers do not know it yet: CI saw
a recorder matched to every publisher, and Eve's and the BS's writers never sent it a
detection. `unmatched_subscribers` is the writer's side of the same check; the launcher gives
each node both lists (`maisac_ros.graph.build.build_graph`), and a node announces ready only once both
are empty.

Each check is by name, then by count: every expected node has an endpoint on the topic in the
ROS graph, and the local endpoint is matched to as many remote endpoints as the graph shows (so
to the expected ones too). Counting what the graph shows is not enough alone while the graph
is still being discovered; names alone would not count a second instance.

The expected endpoints are a parameter of ``['TOPIC=NODE[,NODE...]', ...]`` entries
(`maisac_ros.graph.endpoints`: the launcher writes them, the node reads them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ['unmatched_publishers', 'unmatched_subscribers']


def _names(infos) -> set[str]:
    """Node names of a topic's endpoints, bare and with their namespace."""
    present = set()
    for i in infos:
        present.add(i.node_name)
        present.add(f'{i.node_namespace.rstrip("/")}/{i.node_name}'.lstrip('/'))
    return present


def _unmatched(node: Any, local: Mapping[str, Any], expected: Mapping[str, Sequence[str]], remote: str) -> list[str]:
    """The common check: ``local`` {topic: this node's endpoint}, ``expected`` {topic: node
    names}; ``remote``: ``'publisher'`` (the endpoints are subscriptions) or ``'subscriber'``."""
    graph = node.get_publishers_info_by_topic if remote == 'publisher' else node.get_subscriptions_info_by_topic
    missing = []
    for topic, nodes in expected.items():
        endpoint = local.get(topic)
        if endpoint is None:
            missing.append(f'{topic}: not subscribed yet' if remote == 'publisher' else f'{topic}: no publisher here')
            continue
        infos = graph(topic)
        absent = [n for n in nodes if n not in _names(infos)]
        if absent:
            missing.append(f'{topic}: no {remote} of {", ".join(absent)} discovered yet')
            continue
        matched = endpoint.get_publisher_count() if remote == 'publisher' else endpoint.get_subscription_count()
        if matched < len(infos):
            verb = 'matched' if remote == 'publisher' else 'reaches'
            missing.append(f'{topic}: {verb} {matched} of {len(infos)} {remote}s')
    return missing


def unmatched_publishers(
    node: Any, subscriptions: Mapping[str, Any], expected: Mapping[str, Sequence[str]]
) -> list[str]:
    """What keeps ``node``'s subscriptions from hearing every publisher they expect; [] once
    they hear them all. ``subscriptions``: {topic: rclpy Subscription}; ``expected``: {topic:
    publishing node names}."""
    return _unmatched(node, subscriptions, expected, 'publisher')


def unmatched_subscribers(node: Any, publishers: Mapping[str, Any], expected: Mapping[str, Sequence[str]]) -> list[str]:
    """What keeps ``node``'s publishers from reaching every subscriber they expect; [] once
    each publisher's writer has matched them all. ``publishers``: {topic: rclpy Publisher};
    ``expected``: {topic: subscribing node names}. The node's own subscription on a topic it
    also publishes (bs_tx reads the CpiStatus topic) counts like any other."""
    return _unmatched(node, publishers, expected, 'subscriber')
