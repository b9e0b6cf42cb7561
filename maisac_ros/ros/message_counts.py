"""How many messages a node published and took, per topic: what `benchmarks/bench_graph.py`
turns into messages per CPI and, with rclpy's own cost per message on this host, into the CPU a
node spends on messaging alone (issue 21 §1: is it the messages or the work?).

With ``MAISAC_MESSAGE_COUNTS=1`` in a node's environment (the benchmark sets it),
`ParamNode.publisher` / `ParamNode.subscription` count through these and `run_node` logs the
totals in one line at exit (`log_line`, read back by `parse_log_line`). Off by default: counting
costs ~1 µs of Python per message, ~1 % of a per-pulse CPI.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable
from typing import Any

from rclpy.publisher import Publisher

#: The exit log line's prefix; the rest of the line is JSON.
LOG_PREFIX = 'message counts '
#: The environment variable that switches counting on (``1``).
COUNTS_ENV = 'MAISAC_MESSAGE_COUNTS'


def counting_enabled() -> bool:
    """Whether this process counts its messages (``MAISAC_MESSAGE_COUNTS=1``)."""
    return os.environ.get(COUNTS_ENV) == '1'


class MessageCounts:
    """Per-topic counters of one node: ``published[topic]`` (of them ``published_bytes[topic]``
    as CDR bytes), ``taken[topic]``; ``raw_topics``: the topics it takes as CDR bytes."""

    def __init__(self) -> None:
        self.published: Counter[str] = Counter()
        self.published_bytes: Counter[str] = Counter()
        self.taken: Counter[str] = Counter()
        self.raw_topics: set[str] = set()

    def counting(self, topic: str, callback: Callable[[Any], None], raw: bool = False) -> Callable[[Any], None]:
        """``callback``, counting each message it is given as one taken from ``topic`` (``raw``: as bytes)."""
        taken = self.taken
        if raw:
            self.raw_topics.add(topic)

        def counted(msg: Any) -> None:
            taken[topic] += 1
            callback(msg)

        return counted

    def log_line(self) -> str:
        return LOG_PREFIX + json.dumps(
            {
                'published': dict(self.published),
                'published_bytes': dict(self.published_bytes),
                'taken': dict(self.taken),
                'raw_topics': sorted(self.raw_topics),
            }
        )


def counting_publisher_class(counts: MessageCounts) -> type[Publisher]:
    """A `Publisher` subclass (rclpy's ``publisher_class``) that counts into ``counts``."""

    class CountingPublisher(Publisher):
        def publish(self, msg: Any) -> None:
            counts.published[self.topic] += 1  # not topic_name: a C call per message
            if isinstance(msg, bytes):
                counts.published_bytes[self.topic] += 1
            super().publish(msg)

    return CountingPublisher


def parse_log_line(text: str) -> dict[str, dict[str, int]] | None:
    """The last counts a node logged in ``text`` (its log file), or None."""
    found = None
    for line in text.splitlines():
        at = line.find(LOG_PREFIX)
        if at >= 0:
            found = json.loads(line[at + len(LOG_PREFIX) :])
    return found
