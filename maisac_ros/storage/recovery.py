"""Recovering an unfinalised MCAP bag (a killed recorder): every complete chunk, and what was lost."""

from __future__ import annotations

import io
import logging
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.atomic import atomic_output
from maisac_ros.storage.reader import BagMessage
from maisac_ros.storage.writer import MCAP_MAGIC, BagWriter

_log = logging.getLogger(__name__)


@dataclass
class RecoveryReport:
    """What `recover_bag` found in a (possibly unfinalised) MCAP file."""

    path: str
    file_bytes: int
    recovered_bytes: int = 0  # offset just after the last complete, valid record
    complete_chunks: int = 0
    messages: int = 0
    finalised: bool = False  # footer and trailing magic present
    stop_reason: str = ''  # 'complete', 'end of file', 'torn record', 'corrupt chunk', ...
    torn_opcode: int | None = None  # opcode of the incomplete/corrupt record, if any
    orphan_messages: int = 0  # messages whose channel was never seen (skipped)
    per_topic: dict[str, int] = field(default_factory=dict)
    compressions: dict[str, int] = field(default_factory=dict)  # complete chunks per compression ('' = none)
    encodings: dict[str, str] = field(default_factory=dict)  # topic -> its channel's message encoding

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last usable record (a torn chunk, partial indexes, ...)."""
        return self.file_bytes - self.recovered_bytes

    def __str__(self) -> str:
        state = 'finalised' if self.finalised else 'not finalised'
        return (
            f'{self.path}: {state}; recovered {self.messages} messages in '
            f'{self.complete_chunks} complete chunks ({self.recovered_bytes}/'
            f'{self.file_bytes} bytes, {self.lost_bytes} lost; stop: {self.stop_reason})'
        )


def _parse_record(header: bytes, body: bytes):
    """One top-level record from its exact bytes (chunks are not broken up)."""
    reader = StreamReader(io.BytesIO(header + body), skip_magic=True, emit_chunks=True)
    return next(iter(reader.records))


def recover_bag(
    path: str | Path, out_path: str | Path | None = None, compression: str = 'zstd'
) -> tuple[list[BagMessage], RecoveryReport]:
    """Messages of the complete records of an MCAP file, finalised or not.

    Reads records sequentially from the start and stops at the first incomplete record (a
    SIGKILL mid-write: no summary/footer, a torn last chunk) or at a chunk that fails to
    decompress or its CRC. Chunks' schemas and channels are collected as they come. Messages are
    returned in file order. With `out_path`, the recovered messages are also written to a new
    finalised bag (same schemas and channel metadata).
    """
    path = Path(path)
    size = path.stat().st_size
    report = RecoveryReport(str(path), size)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[BagMessage] = []

    def take(records: Iterable[Any]) -> int:
        n = 0
        for rec in records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                report.encodings[rec.topic] = rec.message_encoding
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    report.orphan_messages += 1
                    continue
                sc = schemas.get(ch.schema_id)
                messages.append(BagMessage(ch.topic, sc.name if sc else '', rec.data, rec.log_time, rec.publish_time))
                report.per_topic[ch.topic] = report.per_topic.get(ch.topic, 0) + 1
                n += 1
        return n

    with open(path, 'rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise MaisacInputError('bag', 'an MCAP file (magic bytes)', str(path))
        report.recovered_bytes = 8
        in_summary = False
        while True:
            header = f.read(9)
            if len(header) == 0:
                report.stop_reason = 'end of file'
                break
            if len(header) < 9:
                report.stop_reason = 'torn record'
                break
            opcode, length = struct.unpack('<BQ', header)
            if length > size - f.tell():
                report.stop_reason, report.torn_opcode = 'torn record', opcode
                break
            body = f.read(length)
            try:
                record = _parse_record(header, body)
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)
            except Exception as err:  # garbage where a record should be: stop here
                kind = 'chunk' if opcode == Opcode.CHUNK else 'record'
                report.stop_reason, report.torn_opcode = f'corrupt {kind} ({err})', opcode
                break
            if isinstance(record, Chunk):
                report.complete_chunks += 1
                report.compressions[record.compression] = report.compressions.get(record.compression, 0) + 1
                take(inner)
            elif isinstance(record, DataEnd):
                in_summary = True
            elif isinstance(record, Footer):
                report.recovered_bytes = f.tell()
                report.finalised = f.read(8) == MCAP_MAGIC
                if report.finalised:
                    report.recovered_bytes += 8
                report.stop_reason = 'complete' if report.finalised else 'torn record'
                break
            elif not in_summary:
                take([record])  # unchunked schema / channel / message records
            report.recovered_bytes = f.tell()
    report.messages = len(messages)
    _log.info('%s', report)

    if out_path is not None:
        _rewrite(messages, schemas, channels, Path(out_path), compression)
    return messages, report


def _rewrite(
    messages: list[BagMessage],
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    out_path: Path,
    compression: str,
) -> None:
    """The recovered messages as a finalised bag, written atomically (a failure leaves no bag)."""
    with atomic_output(out_path) as tmp, BagWriter(tmp, compression=compression) as w:
        for ch in channels.values():
            sc = schemas.get(ch.schema_id)
            if sc is not None and ch.topic not in w.counts:
                w.register_topic(ch.topic, sc.name, sc.data.decode('utf-8'), metadata=dict(ch.metadata))
        for m in messages:
            if m.topic in w.counts:
                w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
