"""Reading MCAP bags without rclpy: raw records, decoded messages, per-topic counts.

A bag is an MCAP file or a rosbag2 bag folder (``metadata.yaml`` + its ``.mcap`` files, as
``ros2 bag record -s mcap`` writes it): `bag_files` lists the files of either, a folder's in the
order of its ``relative_file_paths``, and every reader here takes both (a folder's messages are
those of its files, merged by log time).

A file that is not a finalised MCAP bag (empty, truncated by a killed recorder, another format,
a corrupt chunk) raises `MaisacInputError` naming the file, never mcap's own exception: an
unfinalised bag's message says that ``maisac recover`` reads its complete chunks.
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

from maisac_ros.errors import MaisacInputError
from maisac_ros.paths import shown
from maisac_ros.storage.writer import MCAP_MAGIC

__all__ = [
    'ROSBAG2_METADATA',
    'BagMessage',
    'bag_files',
    'bag_topics',
    'check_bag',
    'decode_bag',
    'read_bag',
    'recover_hint',
]

#: The file that makes a folder a rosbag2 bag.
ROSBAG2_METADATA = 'metadata.yaml'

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
    data: Any  # CDR bytes (`read_bag`), or the decoded message (`decode_bag`)
    log_time_ns: int
    publish_time_ns: int


def recover_hint(path: str | Path) -> str:
    """How to read an unfinalised bag (the recorder was killed)."""
    return f'`maisac recover {shown(path)} -o FIXED.mcap` reads its complete chunks (or pass --recover)'


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def bag_files(path: str | Path, field: str = 'BAG') -> list[Path]:
    """The MCAP files of a bag: ``[path]`` for a file; for a rosbag2 bag folder the files its
    ``metadata.yaml`` lists (``relative_file_paths``, else ``files[].path``), in that order.

    MaisacInputError naming ``field``: a folder without metadata.yaml (and what it holds), a
    metadata.yaml that is not rosbag2's, a storage other than mcap, a listed file that is missing.
    """
    path = Path(path)
    if not path.is_dir():
        return [path]
    name = f'{field} {shown(path)}'
    meta_path = path / ROSBAG2_METADATA
    if not meta_path.is_file():
        mcaps = sorted(p.name for p in path.glob('*.mcap'))
        if mcaps:
            got = (
                f'a folder with {len(mcaps)} .mcap file{"s" * (len(mcaps) > 1)} ({", ".join(mcaps[:3])}'
                f'{", ..." if len(mcaps) > 3 else ""}) but no {ROSBAG2_METADATA}: pass one file, e.g. '
                f'{shown(path / mcaps[0])}, or restore the metadata (`ros2 bag reindex`)'
            )
        else:
            got = 'a folder without metadata.yaml or .mcap files'
        raise MaisacInputError(name, 'an MCAP file or a rosbag2 bag folder (metadata.yaml + .mcap files)', got)
    import yaml

    try:
        meta = yaml.safe_load(meta_path.read_text())
        info = meta['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, TypeError, KeyError) as exc:
        raise MaisacInputError(
            f'{name}: {ROSBAG2_METADATA}',
            "rosbag2's bag metadata (a rosbag2_bagfile_information mapping)",
            _first_line(exc),
        ) from None
    storage = str(info.get('storage_identifier', ''))
    if storage != 'mcap':
        raise MaisacInputError(
            name, 'a rosbag2 bag of MCAP files (storage_identifier: mcap)', f'{storage or "no"} storage'
        )
    relative = info.get('relative_file_paths') or [f.get('path') for f in info.get('files') or []]
    if not relative or not all(isinstance(r, str) and r for r in relative):
        raise MaisacInputError(f'{name}: {ROSBAG2_METADATA}', 'a list of its files (relative_file_paths)', relative)
    files = []
    for rel in relative:
        file = path / rel
        if not file.is_file():  # rosbag2 lists them relative to the bag folder (older ones with it)
            file = path.parent / rel
        if not file.is_file():
            raise MaisacInputError(name, f'a bag whose files are all there ({ROSBAG2_METADATA} lists them)', rel)
        files.append(file)
    return files


def check_bag(path: str | Path, field: str = 'BAG', finalised: bool = True) -> Path:
    """``path`` if it is an MCAP file (and, with ``finalised``, has its summary and footer) or a
    rosbag2 bag folder whose every file is (`bag_files`).

    Raises MaisacInputError naming ``field`` otherwise: missing, empty, another format, or
    (``finalised``) an unfinalised bag, with the hint to ``maisac recover`` it. Reads only the
    first and last bytes and the summary section.
    """
    path = Path(path)
    if path.is_dir():
        for file in bag_files(path, field):
            check_bag(file, field, finalised)
        return path
    name = f'{field} {shown(path)}'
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


def _merged(path: Path, one_file) -> Iterator[BagMessage]:
    """The messages of every file of a bag (`bag_files`), merged by log time."""
    files = bag_files(path)
    if len(files) == 1:
        yield from one_file(files[0])
        return
    yield from heapq.merge(*(one_file(f) for f in files), key=lambda m: m.log_time_ns)


def read_bag(path: str | Path) -> Iterator[BagMessage]:
    """Messages of a finalised bag, log-time order: (topic, msg_type, cdr, log_ns, publish_ns)."""
    check_bag(path)
    yield from _merged(Path(path), _read_file)


def _read_file(path: Path) -> Iterator[BagMessage]:
    with open(path, 'rb') as f:
        try:
            for schema, channel, message in make_reader(f).iter_messages():
                yield BagMessage(
                    channel.topic, schema.name if schema else '', message.data, message.log_time, message.publish_time
                )
        except _READ_ERRORS as exc:
            raise _corrupt(path, exc) from None


def decode_bag(path: str | Path, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
    """Like `read_bag` with ``data`` decoded with each channel's own schema (the bag's .msg
    definitions, `maisac_ros.wire.dynamic.schema_types`: fields as attributes, arrays as
    lists); ``topics``: only these."""
    check_bag(path)
    yield from _merged(Path(path), lambda file: _decode_file(file, topics))


def _decode_file(path: Path, topics: Sequence[str] | None) -> Iterator[BagMessage]:
    from maisac_ros.wire.dynamic import schema_types

    with open(path, 'rb') as f:
        try:
            for schema, channel, message in make_reader(f).iter_messages(topics=topics):
                if schema is None or schema.encoding != 'ros2msg':
                    raise MaisacInputError(
                        f'BAG {shown(path)}: {channel.topic}',
                        'a channel with a ros2msg schema',
                        'no schema' if schema is None else f'schema encoding {schema.encoding!r}',
                    )
                types = schema_types(schema.name, schema.data.decode('utf-8', errors='replace'))
                yield BagMessage(
                    channel.topic,
                    schema.name,
                    types.decode(message.data, schema.name),
                    message.log_time,
                    message.publish_time,
                )
        except MaisacInputError:
            raise
        except _READ_ERRORS as exc:
            raise _corrupt(path, exc) from None


def bag_topics(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per topic of a finalised bag: msg_type, message count, channel metadata, schema text (of a
    bag folder: counts summed over its files, the rest from the first file that has the topic)."""
    check_bag(path)
    out: dict[str, dict[str, Any]] = {}
    for file in bag_files(path):
        with open(file, 'rb') as f:
            summary = make_reader(f).get_summary()
        assert summary is not None  # check_bag read it
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, ch in summary.channels.items():
            entry = out.setdefault(
                ch.topic,
                {
                    'msg_type': summary.schemas[ch.schema_id].name if ch.schema_id else '',
                    'count': 0,
                    'metadata': dict(ch.metadata),
                    'schema': summary.schemas[ch.schema_id].data.decode('utf-8', errors='replace')
                    if ch.schema_id
                    else '',
                },
            )
            entry['count'] += counts.get(cid, 0)
    return out
