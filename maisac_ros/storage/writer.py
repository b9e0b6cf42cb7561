"""MCAP bags of ROS 2 messages without rclpy: writing raw CDR, reading, and recovering.

The recorder node subscribes with ``raw=True`` and hands the CDR bytes to `BagWriter`; this module
never imports rclpy. Files follow the MCAP ``ros2`` profile as rosbag2 writes it: schema
``name='pkg/msg/Type'``, ``encoding='ros2msg'``, data = the `.msg` text followed by its
dependencies (`ros2msg_schema_text`); channel ``message_encoding='cdr'`` with metadata
``offered_qos_profiles`` (YAML, rosbag2's format), and the summary with a Statistics record,
which ``ros2 bag play`` needs. `BagWriter` packs the Message records itself (the recorder's hot
path) and writes, for the same calls, the bytes mcap's own ``Writer`` would write.

Crash safety: with ``sync_chunks=True`` the writer hands every complete chunk to the kernel
(flush) at once, so a killed recorder leaves all complete chunks in the file, and fsyncs it
(in the writing thread, or with ``sync_thread=True`` in a background thread, so that the writer
does not sleep in fsync), so they are on disk; `recover_bag` reads such an unfinalised file (no
summary/footer, maybe a torn last record) record by record and returns the messages of the
complete chunks.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
import threading
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import lz4.frame  # the compressions of mcap's own reader and writer (mcap depends on both)
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics, SummaryOffset

from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.qos_metadata import qos_profiles_yaml
from maisac_ros.wire.definitions import ros2msg_schema_text, split_type

_log = logging.getLogger(__name__)


MCAP_MAGIC = b'\x89MCAP0\r\n'


#: BagWriter's compression names -> the Chunk record's compression field.
COMPRESSIONS = {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}


DEFAULT_CHUNK_SIZE = 1024 * 1024  # bytes of uncompressed records per chunk (mcap's default)


#: A Message record's header: opcode 0x05, record length (u64), then the record's own fields
#: channel id (u16), sequence (u32), log time (u64), publish time (u64); the data follows.
_MESSAGE_HEADER = struct.Struct('<BQHIQQ')


_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # bytes of the record before its data


_OP_MESSAGE = int(Opcode.MESSAGE)


_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)


def _record(record: Any) -> bytes:
    """The bytes of one mcap record (the library's own serialisation)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _message_index(channel_id: int, flat: list[int]) -> bytes:
    """A MessageIndex record from a flat [log_time, offset, log_time, offset, ...] list."""
    n = len(flat)
    return struct.pack(f'<BQHI{n}Q', _OP_MESSAGE_INDEX, 6 + 8 * n, channel_id, 8 * n, *flat)


def _compress(kind: str, data: bytearray) -> bytes | bytearray:
    """What mcap's Writer does per chunk (the same calls, so the same bytes)."""
    if kind == 'zstd':
        return zstandard.compress(data)
    if kind == 'lz4':
        return lz4.frame.compress(data)
    return data


class _BackgroundSync:
    """fsync of one file descriptor in a daemon thread, on request (`BagWriter` sync_thread).

    Requests while an fsync runs coalesce into one more fsync; `close` waits for the last one.
    os.fsync releases the GIL, so the requesting thread keeps running meanwhile.
    """

    def __init__(self, fd: int):
        self._fd = fd
        self._cond = threading.Condition()
        self.requested = 0
        self.done = 0
        self.error: OSError | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, name='bag-fsync', daemon=True)
        self._thread.start()

    def request(self) -> None:
        with self._cond:
            self.requested += 1
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self.done == self.requested and not self._stop:
                    self._cond.wait()
                if self.done == self.requested:
                    return
                target = self.requested
            try:
                os.fsync(self._fd)
            except OSError as err:
                self.error = err
            with self._cond:
                self.done = target
                self._cond.notify_all()

    def close(self, raise_error: bool = True) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join()
        if raise_error and self.error is not None:
            raise self.error


class BagWriter:
    """Writes raw CDR messages to an MCAP file (ros2 profile).

    Parameters
    ----------
    path : str | Path              output .mcap file (overwritten)
    compression : str              'zstd', 'lz4' or 'none' (per chunk)
    chunk_size : int               uncompressed bytes per chunk before it is written
    sync_chunks : bool             flush and fsync after every complete chunk, so a killed
                                   process leaves every complete chunk on disk
    sync_thread : bool             with sync_chunks: fsync in a background thread (the chunk is
                                   flushed to the kernel at once, which is what survives a
                                   SIGKILL; the fsync for a power cut follows within ~1 ms) so
                                   the writing thread never sleeps in fsync; close() waits for it
    on_chunk : callable | None     called after every chunk handed to the file (flushed to the
                                   kernel with sync_chunks; fsynced too unless sync_thread)

    The file is what mcap's own ``Writer`` (mcap 1.6, default options: chunked, CRCs, every
    index, statistics, summary offsets, schemas and channels repeated in the summary) writes
    for the same calls, byte for byte (tests/test_bag.py checks it). Only the hot path is ours:
    a message is one ``struct.pack`` of its record header appended with its data to the open
    chunk's buffer, and its (log time, offset) to its channel's flat index list; chunk start/end
    times, per-channel counts and statistics are computed when the chunk closes, and the
    MessageIndex records are packed in one call per channel. Every other record (header,
    schemas, channels, chunks, chunk indexes, statistics, summary offsets, data end, footer) is
    serialised by the mcap library's record classes. mcap's ``Writer.add_message`` spends about
    5 µs per message building a record object and its index entry; this path about 1 µs.
    """

    def __init__(
        self,
        path: str | Path,
        compression: str = 'zstd',
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        sync_chunks: bool = False,
        on_chunk: Callable[[], None] | None = None,
        sync_thread: bool = False,
    ):
        if compression not in COMPRESSIONS:
            raise MaisacInputError('compression', "one of 'zstd', 'lz4', 'none'", compression)
        if int(chunk_size) < 1:
            raise MaisacInputError('chunk_size', 'an integer >= 1 (bytes)', chunk_size)
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.sync_chunks = bool(sync_chunks)
        self.on_chunk = on_chunk
        self._schemas: dict[str, int] = {}  # 'pkg/msg/Type' -> schema id
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type)
        self._schema_records: list[Schema] = []
        self._channel_records: list[Channel] = []
        # the open chunk: its records, and per channel [log, offset, log, offset, ...]
        self._buf = bytearray()
        self._index: dict[int, list[int]] = {}
        # the file so far
        self._chunk_indexes: list[ChunkIndex] = []
        self._message_counts: dict[int, int] = {}  # per channel, closed chunks (statistics)
        self._start_time = 0
        self._end_time = 0
        self.chunks_written = 0
        self.messages_written = 0  # messages in chunks already handed to the file
        self.closed = False
        self._file = open(self.path, 'wb')
        self._syncer: _BackgroundSync | None = None
        self._fsyncs_closed = 0
        try:
            self._file.write(MCAP_MAGIC + _record(Header(profile='ros2', library='maisac_ros.storage')))
            self._pos = self._file.tell()
            self._sync()
            if self.sync_chunks and sync_thread:
                self._syncer = _BackgroundSync(self._file.fileno())
        except Exception:
            self._file.close()
            raise

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (including those of the chunk still in memory)."""
        return {
            topic: self._message_counts.get(cid, 0) + len(self._index[cid]) // 2
            for topic, (cid, _) in self._channels.items()
        }

    @property
    def chunked_counts(self) -> dict[str, int]:
        """Messages per topic in the chunks already handed to the file."""
        return {topic: self._message_counts.get(cid, 0) for topic, (cid, _) in self._channels.items()}

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def pending_messages(self) -> int:
        """Messages in the chunk still in memory."""
        return sum(len(flat) for flat in self._index.values()) // 2

    def register_topic(
        self,
        topic: str,
        msg_type: str,
        schema_text: str | None = None,
        qos_profiles: list[dict] | None = None,
        search_paths: Sequence[str | Path] | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Add a topic (schema shared per type); returns its channel id.

        schema_text defaults to `ros2msg_schema_text(msg_type, search_paths)`; qos_profiles
        (the publishers' offered QoS, see `qos_profiles_yaml`) become the channel metadata
        ``offered_qos_profiles``; `metadata` adds or overrides channel metadata entries.
        Registering a topic again with the same type returns its id; with another type is an
        input error. The Schema and Channel records go into the open chunk (as mcap's Writer
        puts them), which they can close if it is full.
        """
        if self.closed:
            raise ValueError('register_topic on a closed BagWriter')
        pkg, name = split_type(msg_type)
        full_type = f'{pkg}/msg/{name}'
        if topic in self._channels:
            cid, known = self._channels[topic]
            if known != full_type:
                raise MaisacInputError(f'topic {topic}', f'of type {known}', full_type)
            return cid
        meta = {'offered_qos_profiles': qos_profiles_yaml(qos_profiles or []), **(metadata or {})}
        if full_type not in self._schemas:
            text = ros2msg_schema_text(full_type, search_paths) if schema_text is None else schema_text
            schema = Schema(
                id=len(self._schema_records) + 1, data=text.encode('utf-8'), encoding='ros2msg', name=full_type
            )
            self._schema_records.append(schema)
            self._schemas[full_type] = schema.id
            self._buf += _record(schema)
            self._maybe_finish_chunk()
        channel = Channel(
            id=len(self._channel_records) + 1,
            topic=topic,
            message_encoding='cdr',
            metadata=meta,
            schema_id=self._schemas[full_type],
        )
        self._channel_records.append(channel)
        self._channels[topic] = (channel.id, full_type)
        self._index[channel.id] = []
        self._buf += _record(channel)
        self._maybe_finish_chunk()
        return channel.id

    def write(
        self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None, sequence: int = 0
    ) -> None:
        """Append one serialised message; publish time defaults to the log time."""
        if self.closed:
            raise ValueError('write to a closed BagWriter')
        entry = self._channels.get(topic)
        if entry is None:
            raise KeyError(f'topic {topic!r} is not registered')
        cid = entry[0]
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        data = bytes(cdr_bytes)
        buf = self._buf
        record = _MESSAGE_HEADER.pack(
            _OP_MESSAGE, _MESSAGE_FIELDS + len(data), cid, int(sequence), log_time_ns, publish_time_ns
        )
        flat = self._index[cid]
        flat.append(log_time_ns)
        flat.append(len(buf))
        buf += record
        buf += data
        if len(buf) > self.chunk_size:
            self._finish_chunk()

    def message_writer(self, topic: str) -> Callable[[bytes, int, int], None]:
        """The fast path for one registered topic: ``write(cdr, log_time_ns, publish_time_ns)``.

        The same record as `write` (sequence 0), with the channel, buffers and packer bound once:
        no topic lookup, no conversions. `cdr` must be bytes (what a raw subscription gives) and
        the times non-negative integers below 2**64 (else struct.error before anything is
        appended). Raises ValueError once the writer is closed.
        """
        entry = self._channels.get(topic)
        if entry is None:
            raise KeyError(f'topic {topic!r} is not registered')
        cid = entry[0]
        buf, flat = self._buf, self._index[cid]
        pack, op, fields, limit = _MESSAGE_HEADER.pack, _OP_MESSAGE, _MESSAGE_FIELDS, self.chunk_size
        extend, append, finish = buf.extend, flat.append, self._finish_chunk

        def write(data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
            if self.closed:
                raise ValueError('write to a closed BagWriter')
            offset = len(buf)
            extend(pack(op, fields + len(data), cid, 0, log_time_ns, publish_time_ns))
            try:
                extend(data)
            except TypeError:  # not a buffer: take the record header back
                del buf[offset:]
                raise
            append(log_time_ns)
            append(offset)
            if len(buf) > limit:
                finish()

        return write

    # --- chunks ---------------------------------------------------------------------

    def _maybe_finish_chunk(self) -> None:
        if len(self._buf) > self.chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Compress the open chunk and write it with its MessageIndex records (if it holds
        messages: a chunk of schema/channel records only stays open, as in mcap's Writer)."""
        # channels in the order of their first message in the chunk (as mcap's Writer)
        indexed = sorted(((cid, flat) for cid, flat in self._index.items() if flat), key=lambda item: item[1][1])
        if not indexed:
            return
        data = self._buf
        n_messages = sum(len(flat) for _, flat in indexed) // 2
        start = min(min(flat[0::2]) for _, flat in indexed)
        end = max(max(flat[0::2]) for _, flat in indexed)
        compressed = _compress(self.compression, data)
        chunk = _record(
            Chunk(
                compression=COMPRESSIONS[self.compression],
                data=compressed if isinstance(compressed, bytes) else bytes(compressed),
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
        )
        chunk_start = self._pos
        indexes, offsets, at = [], {}, chunk_start + len(chunk)
        for cid, flat in indexed:
            record = _message_index(cid, flat)
            offsets[cid] = at
            at += len(record)
            indexes.append(record)
        self._file.write(chunk)
        self._file.write(b''.join(indexes))
        self._pos = at
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk),
                message_index_offsets=offsets,
                message_index_length=at - chunk_start - len(chunk),
                compression=COMPRESSIONS[self.compression],
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._start_time = start if self.chunks_written == 0 else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        for cid, flat in indexed:
            self._message_counts[cid] = self._message_counts.get(cid, 0) + len(flat) // 2
            flat.clear()
        data.clear()  # in place: message_writer closures hold this buffer
        self.chunks_written += 1
        self.messages_written += n_messages
        if self.sync_chunks:
            self._sync()
        if self.on_chunk is not None:
            self.on_chunk()

    def _sync(self) -> None:
        """Flush to the kernel, then fsync (here, or by the background thread; an error of its
        last fsync is raised here)."""
        self._file.flush()
        if self._syncer is not None:
            if self._syncer.error is not None:
                raise self._syncer.error
            self._syncer.request()
        else:
            os.fsync(self._file.fileno())

    @property
    def fsyncs(self) -> int:
        """fsyncs completed by the background thread (0 without sync_thread)."""
        return self._syncer.done if self._syncer is not None else self._fsyncs_closed

    def flush(self) -> None:
        """Write the chunk in progress (if it holds messages) now, flush and fsync."""
        if self.closed:
            return
        self._finish_chunk()
        self._sync()

    def close(self) -> None:
        """Write the last chunk, the summary (with Statistics) and the footer; idempotent."""
        if self.closed:
            return
        try:
            self._finish_chunk()
            self.closed = True
            self._file.write(_record(DataEnd(data_section_crc=0)))
            self._file.write(self._summary_and_footer(self._file.tell()))
            if self._syncer is not None:
                self._syncer.close()  # its last fsync done (an fsync error is raised)
                self._fsyncs_closed, self._syncer = self._syncer.done, None
            self._sync()
        finally:
            self.closed = True
            if self._syncer is not None:
                self._syncer.close(raise_error=False)
            self._file.close()

    def abandon(self) -> None:
        """After a write error (a full disk): close the file without finalising it. What it
        holds up to its last complete chunk stays readable (`maisac_ros.storage.recovery`)."""
        self.closed = True
        if self._syncer is not None:
            self._syncer.close(raise_error=False)
            self._syncer = None
        with contextlib.suppress(OSError):  # the buffered rest cannot be written either
            self._file.close()

    def _summary_and_footer(self, summary_start: int) -> bytes:
        """Summary section (groups and offsets as mcap's Writer.finish), footer, magic."""
        stats = Statistics(
            attachment_count=0,
            channel_count=len(self._channel_records),
            channel_message_counts=dict(self._message_counts),
            chunk_count=self.chunks_written,
            message_count=sum(self._message_counts.values()),
            metadata_count=0,
            message_start_time=self._start_time,
            message_end_time=self._end_time,
            schema_count=len(self._schema_records),
        )
        groups: list[tuple[Opcode, Sequence[Any]]] = [
            (Opcode.SCHEMA, self._schema_records),
            (Opcode.CHANNEL, self._channel_records),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, []),
        ]
        parts: list[bytes] = []
        offsets: list[SummaryOffset] = []
        at = summary_start
        for opcode, records in groups:
            group = b''.join(_record(r) for r in records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at, group_length=len(group)))
            parts.append(group)
            at += len(group)
        offset_start = at
        parts.extend(_record(o) for o in offsets)
        summary = b''.join(parts)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start), crc)
        footer = _record(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc))
        return summary + footer + MCAP_MAGIC
