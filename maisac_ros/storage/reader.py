"""Reading MCAP bags without rclpy: raw records, decoded messages, per-topic counts.

A file that is not a finalised MCAP bag (empty, truncated by a killed recorder, another format,
a corrupt chunk) raises `MaisacInputError` naming the file, never mcap's own exception: an
unfinalised bag's message says that ``maisac recover`` reads its complete chunks.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

from maisac_ros.errors import MaisacInputError
from maisac_ros.paths import shown
from maisac_ros.storage.writer import MCAP_MAGIC

__all__ = ['BagMessage', 'bag_topics', 'check_bag', 'decode_bag', 'read_bag', 'recover_hint']

#: What mcap and its decompressors raise on a file that is not what it should be (a bad record,
#: a CRC mismatch, a torn or corrupt chunk: zstandard.ZstdError, lz4's RuntimeError).
_READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    EOFError,
    ValueError,
    KeyError,
    zlib.error,
    zstandard.ZstdError,
    RuntimeError,
)


class BagMessage(NamedTuple):
    topic: str
    msg_type: str  # 'pkg/msg/Type'
    data: bytes  # CDR, or the decoded message in `decode_bag`
    log_time_ns: int
    publish_time_ns: int


def recover_hint(path: str | Path) -> str:
    """How to read an unfinalised bag (the recorder was killed)."""
    return f'`maisac recover {shown(path)} -o FIXED.mcap` reads its complete chunks (or pass --recover)'


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def check_bag(path: str | Path, field: str = 'BAG', finalised: bool = True) -> Path:
    """``path`` if it is an MCAP file (and, with ``finalised``, has its summary and footer).

    Raises MaisacInputError naming ``field`` otherwise: missing, a folder, empty, another format,
    or (``finalised``) an unfinalised bag, with the hint to ``maisac recover`` it. Reads only the
    first and last bytes and the summary section.
    """
    path = Path(path)
    name = f'{field} {shown(path)}'
    if path.is_dir():
        raise MaisacInputError(name, 'an MCAP file, not a folder')
    if not path.is_file():
        raise MaisacInputError(name, 'an existing MCAP file', 'not found')
    size = path.stat().st_size
    with open(path, 'rb') as f:
        head = f.read(len(MCAP_MAGIC))
        if size == 0:
            raise MaisacInputError(name, 'an MCAP file', 'empty: 0 bytes')
        if head != MCAP_MAGIC:
            raise MaisacInputError(name, 'an MCAP file', f'another format: it starts with bytes {head.hex(" ")}')
        if not finalised:
            return path
        f.seek(max(size - len(MCAP_MAGIC), 0))
        finished = size >= 2 * len(MCAP_MAGIC) and f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
        summary = None
        if finished:
            f.seek(0)
            try:
                summary = make_reader(f).get_summary()
            except _READ_ERRORS as exc:
                raise MaisacInputError(
                    name, 'a readable MCAP bag', f'corrupt summary ({_first_line(exc)}); {recover_hint(path)}'
                ) from None
    if summary is None:
        raise MaisacInputError(
            name, 'a finalised MCAP bag', f'not finalised (no summary: was the recorder killed?); {recover_hint(path)}'
        )
    return path


def _corrupt(path: str | Path, exc: BaseException) -> MaisacInputError:
    return MaisacInputError(
        f'BAG {shown(path)}', 'a readable MCAP bag', f'corrupt data ({_first_line(exc)}); {recover_hint(path)}'
    )


def read_bag(path: str | Path) -> Iterator[BagMessage]:
    """Messages of a finalised bag, log-time order: (topic, msg_type, cdr, log_ns, publish_ns)."""
    check_bag(path)
    with open(path, 'rb') as f:
        try:
            for schema, channel, message in make_reader(f).iter_messages():
                yield BagMessage(
                    channel.topic, schema.name if schema else '', message.data, message.log_time, message.publish_time
                )
        except _READ_ERRORS as exc:
            raise _corrupt(path, exc) from None


def decode_bag(path: str | Path) -> Iterator[BagMessage]:
    """Like `read_bag` with ``data`` decoded by mcap-ros2-support (attribute access by field)."""
    from mcap_ros2.decoder import DecoderFactory

    check_bag(path)
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        try:
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                yield BagMessage(
                    channel.topic, schema.name if schema else '', decoded, message.log_time, message.publish_time
                )
        except _READ_ERRORS as exc:
            raise _corrupt(path, exc) from None


def bag_topics(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per topic of a finalised bag: msg_type, message count, channel metadata, schema text."""
    check_bag(path)
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None  # check_bag read it
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    return {
        ch.topic: {
            'msg_type': summary.schemas[ch.schema_id].name if ch.schema_id else '',
            'count': counts.get(cid, 0),
            'metadata': dict(ch.metadata),
            'schema': summary.schemas[ch.schema_id].data.decode('utf-8', errors='replace') if ch.schema_id else '',
        }
        for cid, ch in summary.channels.items()
    }
