"""Reading MCAP bags without rclpy: raw records, decoded messages, per-topic counts."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import make_reader

from maisac_ros.errors import MaisacInputError


class BagMessage(NamedTuple):
    topic: str
    msg_type: str  # 'pkg/msg/Type'
    data: bytes  # CDR, or the decoded message in `decode_bag`
    log_time_ns: int
    publish_time_ns: int


def read_bag(path: str | Path) -> Iterator[BagMessage]:
    """Messages of a finalised bag, log-time order: (topic, msg_type, cdr, log_ns, publish_ns)."""
    with open(path, 'rb') as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            yield BagMessage(
                channel.topic, schema.name if schema else '', message.data, message.log_time, message.publish_time
            )


def decode_bag(path: str | Path) -> Iterator[BagMessage]:
    """Like `read_bag` with ``data`` decoded by mcap-ros2-support (attribute access by field)."""
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            yield BagMessage(
                channel.topic, schema.name if schema else '', decoded, message.log_time, message.publish_time
            )


def bag_topics(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per topic of a finalised bag: msg_type, message count, channel metadata."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise MaisacInputError('bag', 'a finalised MCAP file (use recover_bag)', str(path))
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    return {
        ch.topic: {
            'msg_type': summary.schemas[ch.schema_id].name if ch.schema_id else '',
            'count': counts.get(cid, 0),
            'metadata': dict(ch.metadata),
        }
        for cid, ch in summary.channels.items()
    }
