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

import io
import logging
import os
import re
import struct
import sys
import threading
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Schema,
                          Statistics, SummaryOffset)
from mcap.stream_reader import StreamReader, breakup_chunk

try:                      # the compressions mcap's own reader and writer use
    import zstandard
except ImportError:       # pragma: no cover - zstandard is in requirements.lock
    zstandard = None
try:
    import lz4.frame
except ImportError:       # pragma: no cover
    lz4 = None

from .errors import MaisacInputError

__all__ = ['BagWriter', 'BagMessage', 'RecoveryReport', 'ros2msg_schema_text', 'qos_profiles_yaml',
           'default_search_paths', 'read_bag', 'decode_bag', 'bag_topics', 'recover_bag',
           'COMPRESSIONS']

_log = logging.getLogger(__name__)

MCAP_MAGIC = b'\x89MCAP0\r\n'
SEPARATOR = '=' * 80
#: BagWriter's compression names -> the Chunk record's compression field.
COMPRESSIONS = {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}
DEFAULT_CHUNK_SIZE = 1024 * 1024   # bytes of uncompressed records per chunk (mcap's default)


class BagMessage(NamedTuple):
    topic: str
    msg_type: str          # 'pkg/msg/Type'
    data: bytes            # CDR, or the decoded message in `decode_bag`
    log_time_ns: int
    publish_time_ns: int


# --- schema text ------------------------------------------------------------------------------

#: Primitive field types of ROS 2 .msg files (plus ROS 1's time/duration, which need no .msg).
BUILTIN_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'})

_TYPE_RE = re.compile(r'^(?P<base>[A-Za-z][\w/]*)(?:<=\d+)?(?:\[(?:<=)?\d*\])?$')


def default_search_paths() -> list[str]:
    """Prefixes searched for ``share/<pkg>/msg/<Type>.msg``: sys.prefix, AMENT_PREFIX_PATH."""
    ament = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    paths = [sys.prefix] + [p for p in ament if p]
    return list(dict.fromkeys(paths))


def _split_type(msg_type: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = msg_type.split('/')
    if len(parts) == 3 and parts[1] == 'msg' and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise MaisacInputError('msg_type', "'pkg/msg/Type' or 'pkg/Type'", msg_type)


def _msg_file(pkg: str, name: str, search_paths: Sequence[str | Path]) -> Path:
    for prefix in search_paths:
        path = Path(prefix) / 'share' / pkg / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise MaisacInputError('msg_type', 'a type whose .msg is under <prefix>/share/<pkg>/msg/ for '
                           f'a prefix in {[str(p) for p in search_paths]}', f'{pkg}/msg/{name}')


def msg_dependencies(text: str, pkg: str) -> list[str]:
    """Non-builtin field types of a .msg text as 'pkg/Type', in order of first use."""
    deps: list[str] = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()    # the type token comes first and has no '#'
        if not line:
            continue
        token = line.split()[0]
        m = _TYPE_RE.match(token)
        if m is None:
            raise ValueError(f'cannot parse field type {token!r} in {pkg} .msg line {line!r}')
        base = m.group('base')
        if base in BUILTIN_TYPES:
            continue
        if '/' in base:
            dep_pkg, dep_name = _split_type(base)
        elif base == 'Header':
            dep_pkg, dep_name = 'std_msgs', 'Header'
        else:
            dep_pkg, dep_name = pkg, base
        full = f'{dep_pkg}/{dep_name}'
        if full not in deps:
            deps.append(full)
    return deps


def ros2msg_schema_text(msg_type: str, search_paths: Sequence[str | Path] | None = None) -> str:
    """The ``ros2msg`` schema of `msg_type`: its .msg text, then each dependency (recursive,
    once each, depth-first in order of use) as a line of 80 '=', ``MSG: pkg/Type`` and its text.

    Raises MaisacInputError if a .msg file is not found under the search paths (default
    `default_search_paths()`).
    """
    paths = default_search_paths() if search_paths is None else list(search_paths)
    pkg, name = _split_type(msg_type)
    texts: dict[str, str] = {}
    order: list[str] = []

    def visit(p: str, n: str, root: bool) -> None:
        key = f'{p}/{n}'
        if key in texts:
            return
        text = _msg_file(p, n, paths).read_text(encoding='utf-8')
        texts[key] = text
        if not root:
            order.append(key)
        for dep in msg_dependencies(text, p):
            visit(*dep.split('/'), root=False)

    visit(pkg, name, root=True)
    parts = [texts[f'{pkg}/{name}'].rstrip('\n') + '\n']
    for key in order:
        parts.append(f'{SEPARATOR}\nMSG: {key}\n{texts[key].rstrip(chr(10))}\n')
    return ''.join(parts)


# --- QoS metadata -----------------------------------------------------------------------------

_QOS_ENUMS = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}
_QOS_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
#: rclpy's default publisher profile (depth 10, reliable, volatile); durations 0 = unspecified.
DEFAULT_QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
               'durability': 'volatile', 'deadline': 0, 'lifespan': 0, 'liveliness': 'automatic',
               'liveliness_lease_duration': 0, 'avoid_ros_namespace_conventions': False}


def _qos_entry(profile: Mapping[str, Any]) -> dict[str, Any]:
    unknown = set(profile) - set(DEFAULT_QOS)
    if unknown:
        raise MaisacInputError('qos_profiles', f'keys among {sorted(DEFAULT_QOS)}',
                               sorted(unknown))
    p = {**DEFAULT_QOS, **profile}
    out: dict[str, Any] = {}
    for key in DEFAULT_QOS:        # rosbag2's key order
        value = p[key]
        if key in _QOS_ENUMS:
            names = _QOS_ENUMS[key]
            if hasattr(value, 'value') and not isinstance(value, str):   # an rclpy enum
                value = value.value
            if isinstance(value, str):
                value = value.lower()
            elif int(value) in names:
                value = names[int(value)]
            if value not in names.values():
                raise MaisacInputError(f'qos_profiles.{key}', f'one of {sorted(names.values())}',
                                       p[key])
        elif key in _QOS_DURATIONS:
            if isinstance(value, Mapping):
                value = {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
            else:
                ns = int(value)   # nanoseconds
                value = {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
        elif key == 'depth':
            value = int(value)
        else:
            value = bool(value)
        out[key] = value
    return out


def qos_profiles_yaml(profiles: Iterable[Mapping[str, Any]]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for a list of QoS dicts.

    Keys: history, depth, reliability, durability, deadline, lifespan, liveliness,
    liveliness_lease_duration, avoid_ros_namespace_conventions (missing ones take rclpy's
    defaults). Policies as rmw strings ('keep_last', 'reliable', 'transient_local', ...) or
    their rmw integer values; durations as ``{'sec', 'nsec'}`` or integer nanoseconds.
    """
    entries = [_qos_entry(p) for p in profiles]
    if not entries:
        return ''
    return yaml.safe_dump(entries, sort_keys=False, default_flow_style=False)


# --- writing ----------------------------------------------------------------------------------

#: A Message record's header: opcode 0x05, record length (u64), then the record's own fields
#: channel id (u16), sequence (u32), log time (u64), publish time (u64); the data follows.
_MESSAGE_HEADER = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS = 2 + 4 + 8 + 8       # bytes of the record before its data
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

    def __init__(self, path: str | Path, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, sync_chunks: bool = False,
                 on_chunk: Callable[[], None] | None = None, sync_thread: bool = False):
        if compression not in COMPRESSIONS:
            raise MaisacInputError('compression', "one of 'zstd', 'lz4', 'none'", compression)
        if int(chunk_size) < 1:
            raise MaisacInputError('chunk_size', 'an integer >= 1 (bytes)', chunk_size)
        if compression == 'zstd' and zstandard is None or compression == 'lz4' and lz4 is None:
            raise MaisacInputError('compression', 'a compression whose Python package is installed',
                                   compression)
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.sync_chunks = bool(sync_chunks)
        self.on_chunk = on_chunk
        self._schemas: dict[str, int] = {}                 # 'pkg/msg/Type' -> schema id
        self._channels: dict[str, tuple[int, str]] = {}    # topic -> (channel id, type)
        self._schema_records: list[Schema] = []
        self._channel_records: list[Channel] = []
        # the open chunk: its records, and per channel [log, offset, log, offset, ...]
        self._buf = bytearray()
        self._index: dict[int, list[int]] = {}
        # the file so far
        self._chunk_indexes: list[ChunkIndex] = []
        self._message_counts: dict[int, int] = {}          # per channel, closed chunks (statistics)
        self._start_time = 0
        self._end_time = 0
        self.chunks_written = 0
        self.messages_written = 0     # messages in chunks already handed to the file
        self.closed = False
        self._file = open(self.path, 'wb')
        self._syncer: _BackgroundSync | None = None
        self._fsyncs_closed = 0
        try:
            self._file.write(MCAP_MAGIC + _record(Header(profile='ros2', library='maisac_ros.bag')))
            self._pos = self._file.tell()
            self._sync()
            if self.sync_chunks and sync_thread:
                self._syncer = _BackgroundSync(self._file.fileno())
        except Exception:
            self._file.close()
            raise

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (including those of the chunk still in memory)."""
        return {topic: self._message_counts.get(cid, 0) + len(self._index[cid]) // 2
                for topic, (cid, _) in self._channels.items()}

    @property
    def chunked_counts(self) -> dict[str, int]:
        """Messages per topic in the chunks already handed to the file."""
        return {topic: self._message_counts.get(cid, 0)
                for topic, (cid, _) in self._channels.items()}

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def pending_messages(self) -> int:
        """Messages in the chunk still in memory."""
        return sum(len(flat) for flat in self._index.values()) // 2

    def register_topic(self, topic: str, msg_type: str, schema_text: str | None = None,
                       qos_profiles: list[dict] | None = None,
                       search_paths: Sequence[str | Path] | None = None,
                       metadata: Mapping[str, str] | None = None) -> int:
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
        pkg, name = _split_type(msg_type)
        full_type = f'{pkg}/msg/{name}'
        if topic in self._channels:
            cid, known = self._channels[topic]
            if known != full_type:
                raise MaisacInputError(f'topic {topic}', f'of type {known}', full_type)
            return cid
        meta = {'offered_qos_profiles': qos_profiles_yaml(qos_profiles or []), **(metadata or {})}
        if full_type not in self._schemas:
            text = (ros2msg_schema_text(full_type, search_paths) if schema_text is None
                    else schema_text)
            schema = Schema(id=len(self._schema_records) + 1, data=text.encode('utf-8'),
                            encoding='ros2msg', name=full_type)
            self._schema_records.append(schema)
            self._schemas[full_type] = schema.id
            self._buf += _record(schema)
            self._maybe_finish_chunk()
        channel = Channel(id=len(self._channel_records) + 1, topic=topic, message_encoding='cdr',
                          metadata=meta, schema_id=self._schemas[full_type])
        self._channel_records.append(channel)
        self._channels[topic] = (channel.id, full_type)
        self._index[channel.id] = []
        self._buf += _record(channel)
        self._maybe_finish_chunk()
        return channel.id

    def write(self, topic: str, cdr_bytes: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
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
        record = _MESSAGE_HEADER.pack(_OP_MESSAGE, _MESSAGE_FIELDS + len(data), cid,
                                      int(sequence), log_time_ns, publish_time_ns)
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
            except TypeError:            # not a buffer: take the record header back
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
        indexed = sorted(((cid, flat) for cid, flat in self._index.items() if flat),
                         key=lambda item: item[1][1])
        if not indexed:
            return
        data = self._buf
        n_messages = sum(len(flat) for _, flat in indexed) // 2
        start = min(min(flat[0::2]) for _, flat in indexed)
        end = max(max(flat[0::2]) for _, flat in indexed)
        compressed = _compress(self.compression, data)
        chunk = _record(Chunk(compression=COMPRESSIONS[self.compression], data=compressed, message_start_time=start, message_end_time=end,
                              uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)))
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
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=len(chunk), message_index_offsets=offsets,
            message_index_length=at - chunk_start - len(chunk),
            compression=COMPRESSIONS[self.compression], compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._start_time = start if self.chunks_written == 0 else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        for cid, flat in indexed:
            self._message_counts[cid] = self._message_counts.get(cid, 0) + len(flat) // 2
            flat.clear()
        data.clear()                 # in place: message_writer closures hold this buffer
        self.chunks_written += 1
        self.messages_written += n_messages
        if self.sync_chunks:
            self._sync()
        if self.on_chunk is not None:
            self.on_chunk()

    def _sync(self) -> None:
        """Flush to the kernel, then fsync (here, or by the background thread)."""
        self._file.flush()
        if self._syncer is not None:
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
                self._syncer.close()          # its last fsync done (an fsync error is raised)
                self._fsyncs_closed, self._syncer = self._syncer.done, None
            self._sync()
        finally:
            self.closed = True
            if self._syncer is not None:
                self._syncer.close(raise_error=False)
            self._file.close()

    def _summary_and_footer(self, summary_start: int) -> bytes:
        """Summary section (groups and offsets as mcap's Writer.finish), footer, magic."""
        stats = Statistics(
            attachment_count=0, channel_count=len(self._channel_records),
            channel_message_counts=dict(self._message_counts), chunk_count=self.chunks_written,
            message_count=sum(self._message_counts.values()), metadata_count=0,
            message_start_time=self._start_time, message_end_time=self._end_time,
            schema_count=len(self._schema_records))
        groups = [(Opcode.SCHEMA, self._schema_records), (Opcode.CHANNEL, self._channel_records),
                  (Opcode.STATISTICS, [stats]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX, [])]
        parts: list[bytes] = []
        offsets: list[SummaryOffset] = []
        at = summary_start
        for opcode, records in groups:
            group = b''.join(_record(r) for r in records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at,
                                         group_length=len(group)))
            parts.append(group)
            at += len(group)
        offset_start = at
        parts.extend(_record(o) for o in offsets)
        summary = b''.join(parts)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offset_start), crc)
        footer = _record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                summary_crc=crc))
        return summary + footer + MCAP_MAGIC


# --- reading ----------------------------------------------------------------------------------

def read_bag(path: str | Path) -> Iterator[BagMessage]:
    """Messages of a finalised bag, log-time order: (topic, msg_type, cdr, log_ns, publish_ns)."""
    with open(path, 'rb') as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            yield BagMessage(channel.topic, schema.name if schema else '', message.data,
                             message.log_time, message.publish_time)


def decode_bag(path: str | Path) -> Iterator[BagMessage]:
    """Like `read_bag` with ``data`` decoded by mcap-ros2-support (attribute access by field)."""
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            yield BagMessage(channel.topic, schema.name if schema else '', decoded,
                             message.log_time, message.publish_time)


def bag_topics(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per topic of a finalised bag: msg_type, message count, channel metadata."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise MaisacInputError('bag', 'a finalised MCAP file (use recover_bag)', str(path))
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    return {ch.topic: {'msg_type': summary.schemas[ch.schema_id].name if ch.schema_id else '',
                       'count': counts.get(cid, 0), 'metadata': dict(ch.metadata)}
            for cid, ch in summary.channels.items()}


# --- recovery ---------------------------------------------------------------------------------

@dataclass
class RecoveryReport:
    """What `recover_bag` found in a (possibly unfinalised) MCAP file."""
    path: str
    file_bytes: int
    recovered_bytes: int = 0       # offset just after the last complete, valid record
    complete_chunks: int = 0
    messages: int = 0
    finalised: bool = False        # footer and trailing magic present
    stop_reason: str = ''          # 'complete', 'end of file', 'torn record', 'corrupt chunk', ...
    torn_opcode: int | None = None  # opcode of the incomplete/corrupt record, if any
    orphan_messages: int = 0       # messages whose channel was never seen (skipped)
    per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last usable record (a torn chunk, partial indexes, ...)."""
        return self.file_bytes - self.recovered_bytes

    def __str__(self) -> str:
        state = 'finalised' if self.finalised else 'not finalised'
        return (f'{self.path}: {state}; recovered {self.messages} messages in '
                f'{self.complete_chunks} complete chunks ({self.recovered_bytes}/'
                f'{self.file_bytes} bytes, {self.lost_bytes} lost; stop: {self.stop_reason})')


def _parse_record(header: bytes, body: bytes):
    """One top-level record from its exact bytes (chunks are not broken up)."""
    reader = StreamReader(io.BytesIO(header + body), skip_magic=True, emit_chunks=True)
    return next(iter(reader.records))


def recover_bag(path: str | Path, out_path: str | Path | None = None,
                compression: str = 'zstd') -> tuple[list[BagMessage], RecoveryReport]:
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
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    report.orphan_messages += 1
                    continue
                sc = schemas.get(ch.schema_id)
                messages.append(BagMessage(ch.topic, sc.name if sc else '', rec.data,
                                           rec.log_time, rec.publish_time))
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
            except Exception as err:   # garbage where a record should be: stop here
                kind = 'chunk' if opcode == Opcode.CHUNK else 'record'
                report.stop_reason, report.torn_opcode = f'corrupt {kind} ({err})', opcode
                break
            if isinstance(record, Chunk):
                report.complete_chunks += 1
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
                take([record])      # unchunked schema / channel / message records
            report.recovered_bytes = f.tell()
    report.messages = len(messages)
    _log.info('%s', report)

    if out_path is not None:
        _rewrite(messages, schemas, channels, Path(out_path), compression)
    return messages, report


def _rewrite(messages: list[BagMessage], schemas: dict[int, Schema], channels: dict[int, Channel],
             out_path: Path, compression: str) -> None:
    with BagWriter(out_path, compression=compression) as w:
        for ch in channels.values():
            sc = schemas.get(ch.schema_id)
            if sc is not None and ch.topic not in w.counts:
                w.register_topic(ch.topic, sc.name, sc.data.decode('utf-8'),
                                 metadata=dict(ch.metadata))
        for m in messages:
            if m.topic in w.counts:
                w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
