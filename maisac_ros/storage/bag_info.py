"""What is in an MCAP bag, as ``ros2 bag info`` says it (no rclpy): `bag_info`, `format_bag_info`.

A rosbag2 bag folder (metadata.yaml + .mcap files) is described as the sum of its files
(`maisac_ros.storage.reader.bag_files`), each named.

A finalised bag is described from its summary section alone (statistics, chunk indexes,
channels, schemas): nothing is decompressed. An unfinalised bag (a killed recorder: no summary,
maybe a torn last chunk) is scanned with `maisac_ros.storage.recovery.recover_bag`, so the figures
are those of its complete chunks, and the report says so and how to recover it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Header
from mcap.stream_reader import StreamReader

from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.reader import bag_files, check_bag, recover_hint

__all__ = ['BagInfo', 'TopicInfo', 'bag_info', 'format_bag_info']


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msg_type: str  # 'pkg/msg/Type'
    count: int
    serialization: str  # the channel's message encoding, 'cdr' for ROS 2


@dataclass
class BagInfo:
    """One bag: times in ns since the epoch (log time); sizes in bytes."""

    path: str
    size_bytes: int
    finalised: bool
    profile: str = ''
    library: str = ''
    messages: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: int = 0
    compression: dict[str, int] = field(default_factory=dict)  # chunk compression -> chunks ('' = none)
    compressed_bytes: int | None = None  # chunk data on disk (finalised bags: from the chunk indexes)
    uncompressed_bytes: int | None = None
    topics: list[TopicInfo] = field(default_factory=list)  # sorted by topic
    stop_reason: str = ''  # unfinalised bags: where the scan stopped (`RecoveryReport.stop_reason`)
    lost_bytes: int = 0  # unfinalised bags: bytes after the last complete record
    files: list[str] = field(default_factory=list)  # the MCAP files (a rosbag2 bag folder: in its order)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def _header(path: Path) -> Header | None:
    with open(path, 'rb') as f:
        try:
            first = next(iter(StreamReader(f).records), None)
        except Exception:  # a file whose first record is torn: no header to show
            return None
    return first if isinstance(first, Header) else None


def bag_info(path: str | Path) -> BagInfo:
    """Describe a bag (finalised: its summary; unfinalised: a scan of its complete chunks).

    Raises MaisacInputError for a file that is not MCAP at all (`check_bag`). A rosbag2 bag
    folder: the sum of its files.
    """
    if Path(path).is_dir():
        return _folder_info(Path(path), [bag_info(f) for f in bag_files(path)])
    path = check_bag(path, finalised=False)
    size = path.stat().st_size
    try:
        check_bag(path)
        finalised = True
    except MaisacInputError:
        finalised = False
    header = _header(path)
    info = BagInfo(
        str(path),
        size,
        finalised,
        profile=header.profile if header else '',
        library=header.library if header else '',
        files=[str(path)],
    )
    if finalised:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        assert summary is not None  # check_bag read it
        stats = summary.statistics
        counts = stats.channel_message_counts if stats else {}
        info.messages = stats.message_count if stats else sum(counts.values())
        if stats and info.messages:
            info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
        info.chunks = stats.chunk_count if stats else len(summary.chunk_indexes)
        for ci in summary.chunk_indexes:
            info.compression[ci.compression] = info.compression.get(ci.compression, 0) + 1
        if summary.chunk_indexes:
            info.compressed_bytes = sum(ci.compressed_size for ci in summary.chunk_indexes)
            info.uncompressed_bytes = sum(ci.uncompressed_size for ci in summary.chunk_indexes)
        per_topic: dict[str, TopicInfo] = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            old = per_topic.get(ch.topic)
            count = counts.get(cid, 0) + (old.count if old else 0)
            per_topic[ch.topic] = TopicInfo(ch.topic, schema.name if schema else '', count, ch.message_encoding)
        info.topics = [per_topic[t] for t in sorted(per_topic)]
        return info

    from maisac_ros.storage.recovery import recover_bag

    messages, report = recover_bag(path)
    info.messages = len(messages)
    if messages:
        times = [m.log_time_ns for m in messages]
        info.start_ns, info.end_ns = min(times), max(times)
    info.chunks = report.complete_chunks
    info.compression = dict(report.compressions)
    info.stop_reason = report.stop_reason
    info.lost_bytes = report.lost_bytes
    types: dict[str, str] = {}
    for m in messages:
        types.setdefault(m.topic, m.msg_type)
    info.topics = [
        TopicInfo(t, types.get(t, ''), n, report.encodings.get(t, '')) for t, n in sorted(report.per_topic.items())
    ]
    return info


def _folder_info(folder: Path, parts: list[BagInfo]) -> BagInfo:
    """A rosbag2 bag folder's figures: those of its files added up (times: the outer ones)."""
    info = BagInfo(
        str(folder),
        sum(p.size_bytes for p in parts),
        all(p.finalised for p in parts),
        profile=parts[0].profile,
        library=parts[0].library,
        files=[f for p in parts for f in p.files],
    )
    info.messages = sum(p.messages for p in parts)
    starts = [p.start_ns for p in parts if p.start_ns is not None]
    ends = [p.end_ns for p in parts if p.end_ns is not None]
    info.start_ns, info.end_ns = (min(starts), max(ends)) if starts and ends else (None, None)
    info.chunks = sum(p.chunks for p in parts)
    for p in parts:
        for kind, n in p.compression.items():
            info.compression[kind] = info.compression.get(kind, 0) + n
    if all(p.compressed_bytes is not None for p in parts):
        info.compressed_bytes = sum(p.compressed_bytes or 0 for p in parts)
        info.uncompressed_bytes = sum(p.uncompressed_bytes or 0 for p in parts)
    topics: dict[str, TopicInfo] = {}
    for p in parts:
        for t in p.topics:
            old = topics.get(t.topic)
            topics[t.topic] = (
                t if old is None else TopicInfo(t.topic, old.msg_type, old.count + t.count, old.serialization)
            )
    info.topics = [topics[t] for t in sorted(topics)]
    info.stop_reason = '; '.join(f'{Path(p.path).name}: {p.stop_reason}' for p in parts if not p.finalised)
    info.lost_bytes = sum(p.lost_bytes for p in parts)
    return info


def _size(n: int) -> str:
    value = float(n)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.0f} {unit}' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    raise AssertionError('unreachable')


def _stamp(ns: int) -> str:
    seconds, rest = divmod(ns, 1_000_000_000)
    return f'{time.strftime("%b %e %Y %H:%M:%S", time.localtime(seconds))}.{rest:09d} ({seconds}.{rest:09d})'


def format_bag_info(info: BagInfo, shown_path: str | None = None) -> str:
    """The ``ros2 bag info`` style text of a `BagInfo` (``shown_path``: the name to print)."""
    name = shown_path or info.path
    label = 19
    if len(info.files) > 1 or (info.files and Path(info.files[0]) != Path(info.path)):  # a bag folder
        lines = [f'{"Bag folder:":<{label}}{name}']
        lines += [f'{"Files:" if i == 0 else "":<{label}}{Path(f).name}' for i, f in enumerate(info.files)]
    else:
        lines = [f'{"Files:":<{label}}{name}']
    lines.append(f'{"Bag size:":<{label}}{_size(info.size_bytes)}')
    storage = 'mcap'
    if info.profile or info.library:
        storage += f' (profile {info.profile or "-"}, library {info.library or "-"})'
    lines.append(f'{"Storage id:":<{label}}{storage}')
    if info.finalised:
        lines.append(f'{"Status:":<{label}}finalised')
    else:
        lines.append(
            f'{"Status:":<{label}}NOT finalised (a killed recorder?): the figures are those of its complete chunks; '
            f'{info.lost_bytes} bytes after them (stop: {info.stop_reason}); {recover_hint(name)}'
        )
    lines.append(f'{"Duration:":<{label}}{info.duration_s:.9f}s')
    if info.start_ns is not None and info.end_ns is not None:
        lines.append(f'{"Start:":<{label}}{_stamp(info.start_ns)}')
        lines.append(f'{"End:":<{label}}{_stamp(info.end_ns)}')
    lines.append(f'{"Messages:":<{label}}{info.messages}')
    chunk_text = str(info.chunks)
    if info.compressed_bytes is not None and info.uncompressed_bytes is not None:
        chunk_text += f' ({_size(info.compressed_bytes)} on disk, {_size(info.uncompressed_bytes)} uncompressed)'
    lines.append(f'{"Chunks:":<{label}}{chunk_text}')
    if len(info.compression) == 1:
        kinds = next(iter(info.compression)) or 'none'
    else:
        kinds = ', '.join(f'{k or "none"} ({n} chunks)' for k, n in sorted(info.compression.items())) or '-'
    lines.append(f'{"Compression:":<{label}}{kinds}')
    if not info.topics:
        lines.append(f'{"Topic information:":<{label}}(none)')
    width = max((len(t.topic) for t in info.topics), default=0)
    type_width = max((len(t.msg_type) for t in info.topics), default=0)
    count_width = max((len(str(t.count)) for t in info.topics), default=0)
    for i, t in enumerate(info.topics):
        head = 'Topic information:' if i == 0 else ''
        lines.append(
            f'{head:<{label}}Topic: {t.topic:<{width}} | Type: {t.msg_type:<{type_width}} | '
            f'Count: {t.count:>{count_width}} | Serialization Format: {t.serialization or "-"}'
        )
    return '\n'.join(lines)
