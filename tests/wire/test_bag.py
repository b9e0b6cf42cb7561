"""MCAP bag core: schema text, round trip through mcap-ros2-support, and crash recovery."""

from __future__ import annotations

import os
import struct
import sys
import textwrap
from pathlib import Path

from maisac_ros.graph.environment import apply_ros_environment

apply_ros_environment()  # ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST before any rclpy import

import pytest  # noqa: E402
import yaml  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from maisac_ros.errors import MaisacInputError  # noqa: E402
from maisac_ros.resources import project_root  # noqa: E402
from maisac_ros.storage.qos_metadata import qos_profiles_yaml  # noqa: E402
from maisac_ros.storage.reader import bag_topics, decode_bag, read_bag  # noqa: E402
from maisac_ros.storage.recovery import recover_bag  # noqa: E402
from maisac_ros.storage.writer import BagWriter  # noqa: E402
from maisac_ros.wire.definitions import SEPARATOR, ros2msg_schema_text  # noqa: E402

REPO = project_root()


def imu(i: int) -> Imu:
    m = Imu()
    m.header.stamp.sec = i
    m.header.stamp.nanosec = 1000 * i
    m.header.frame_id = f'imu_{i}'
    m.orientation.w = 1.0
    m.linear_acceleration.z = 9.81 + i
    m.angular_velocity_covariance[4] = 0.5 * i
    return m


def write_sample(path: Path, n: int = 30, **kwargs) -> list[tuple[str, bytes, int]]:
    """n String and n Imu messages interleaved; returns [(topic, cdr, log_time_ns)]."""
    sent = []
    with BagWriter(path, **kwargs) as w:
        w.register_topic('/chat', 'std_msgs/msg/String', qos_profiles=[{'depth': 7, 'durability': 'transient_local'}])
        w.register_topic('/imu', 'sensor_msgs/msg/Imu')
        for i in range(n):
            for topic, msg in (('/chat', String(data=f'hello {i}')), ('/imu', imu(i))):
                data = serialize_message(msg)
                t = 1_000_000 * len(sent)
                w.write(topic, data, t, t + 5)
                sent.append((topic, data, t))
        assert w.counts == {'/chat': n, '/imu': n}
    return sent


# --- schema text ------------------------------------------------------------------------------


def test_schema_text_imu():
    text = ros2msg_schema_text('sensor_msgs/msg/Imu')
    share = Path(sys.prefix) / 'share'
    assert text.startswith((share / 'sensor_msgs/msg/Imu.msg').read_text().rstrip('\n') + '\n')
    for dep in ('std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/Quaternion', 'geometry_msgs/Vector3'):
        block = f'{SEPARATOR}\nMSG: {dep}\n'
        assert text.count(block) == 1, dep
        pkg, name = dep.split('/')
        body = (share / pkg / 'msg' / f'{name}.msg').read_text().rstrip('\n') + '\n'
        assert block + body in text
    assert text.count('MSG: ') == 4 and len(SEPARATOR) == 80
    assert ros2msg_schema_text('sensor_msgs/Imu') == text


def test_schema_text_parsing_rules(tmp_path):
    msg = tmp_path / 'share' / 'demo_msgs' / 'msg'
    msg.mkdir(parents=True)
    (msg / 'Thing.msg').write_text(
        textwrap.dedent("""\
        # A thing. Part mentioned in a comment is not a dependency: Fake
        int32 LIMIT=5        # constant
        string NAME="a # b"  # string constant with a hash
        Header header
        Part[] parts
        Part[3] fixed
        demo_msgs/Part[<=2] bounded
        string<=10 label
        uint8[] raw
        other_msgs/msg/Ext ext
        float64 x 1.5  # default value
        """)
    )
    (msg / 'Part.msg').write_text('float32 w\nother_msgs/Ext ext\n')
    other = tmp_path / 'share' / 'other_msgs' / 'msg'
    other.mkdir(parents=True)
    (other / 'Ext.msg').write_text('bool flag\n')
    paths = [tmp_path, sys.prefix]
    text = ros2msg_schema_text('demo_msgs/msg/Thing', paths)
    share = Path(sys.prefix) / 'share'
    header = (share / 'std_msgs/msg/Header.msg').read_text().rstrip('\n')
    time = (share / 'builtin_interfaces/msg/Time.msg').read_text().rstrip('\n')
    expected = (
        (msg / 'Thing.msg').read_text()
        + f'{SEPARATOR}\nMSG: std_msgs/Header\n{header}\n'
        + f'{SEPARATOR}\nMSG: builtin_interfaces/Time\n{time}\n'
        + f'{SEPARATOR}\nMSG: demo_msgs/Part\nfloat32 w\nother_msgs/Ext ext\n'
        + f'{SEPARATOR}\nMSG: other_msgs/Ext\nbool flag\n'
    )
    assert text == expected


def test_schema_text_missing(tmp_path):
    with pytest.raises(MaisacInputError, match='msg_type'):
        ros2msg_schema_text('nope_msgs/msg/Nothing', [tmp_path])
    with pytest.raises(MaisacInputError):
        ros2msg_schema_text('justaname')


def test_schema_search_paths_default(monkeypatch, tmp_path):
    msg = tmp_path / 'share' / 'ament_pkg' / 'msg'
    msg.mkdir(parents=True)
    (msg / 'A.msg').write_text('int8 a\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(['/nonexistent', str(tmp_path)]))
    assert ros2msg_schema_text('ament_pkg/msg/A') == 'int8 a\n'


# --- QoS metadata -----------------------------------------------------------------------------


def test_qos_yaml_like_rosbag2():
    text = qos_profiles_yaml(
        [{'history': 1, 'depth': 3, 'reliability': 'best_effort', 'durability': 1, 'deadline': 1_500_000_000}]
    )
    assert text.startswith('- history: keep_last\n  depth: 3\n  reliability: best_effort\n')
    (entry,) = yaml.safe_load(text)
    assert list(entry) == [
        'history',
        'depth',
        'reliability',
        'durability',
        'deadline',
        'lifespan',
        'liveliness',
        'liveliness_lease_duration',
        'avoid_ros_namespace_conventions',
    ]
    assert entry['durability'] == 'transient_local'
    assert entry['deadline'] == {'sec': 1, 'nsec': 500_000_000}
    assert entry['lifespan'] == {'sec': 0, 'nsec': 0}
    assert entry['avoid_ros_namespace_conventions'] is False
    assert qos_profiles_yaml([]) == ''
    with pytest.raises(MaisacInputError):
        qos_profiles_yaml([{'reliability': 'sometimes'}])
    with pytest.raises(MaisacInputError):
        qos_profiles_yaml([{'colour': 'red'}])


# --- round trip -------------------------------------------------------------------------------


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_round_trip(tmp_path, compression):
    path = tmp_path / 'bag.mcap'
    sent = write_sample(path, compression=compression, chunk_size=2048)
    raw = list(read_bag(path))
    assert [(m.topic, m.data, m.log_time_ns) for m in raw] == sent
    assert all(m.publish_time_ns == m.log_time_ns + 5 for m in raw)
    assert {m.msg_type for m in raw} == {'std_msgs/msg/String', 'sensor_msgs/msg/Imu'}

    decoded = list(decode_bag(path))
    assert len(decoded) == len(sent)
    i_chat = i_imu = 0
    for m in decoded:
        if m.topic == '/chat':
            assert m.data.data == f'hello {i_chat}'
            i_chat += 1
        else:
            ref = imu(i_imu)
            assert (m.data.header.stamp.sec, m.data.header.stamp.nanosec) == (i_imu, 1000 * i_imu)
            assert m.data.header.frame_id == ref.header.frame_id
            assert m.data.linear_acceleration.z == ref.linear_acceleration.z
            assert list(m.data.angular_velocity_covariance) == list(ref.angular_velocity_covariance)
            assert m.data.orientation.w == 1.0
            i_imu += 1
    assert i_chat == i_imu == 30

    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    assert summary.statistics.message_count == 60 and summary.statistics.chunk_count >= 2
    assert {s.name: s.encoding for s in summary.schemas.values()} == {
        'std_msgs/msg/String': 'ros2msg',
        'sensor_msgs/msg/Imu': 'ros2msg',
    }
    imu_schema = next(s for s in summary.schemas.values() if s.name == 'sensor_msgs/msg/Imu')
    assert f'{SEPARATOR}\nMSG: std_msgs/Header\n' in imu_schema.data.decode()
    assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}

    topics = bag_topics(path)
    assert {t: v['count'] for t, v in topics.items()} == {'/chat': 30, '/imu': 30}
    qos = yaml.safe_load(topics['/chat']['metadata']['offered_qos_profiles'])
    assert qos[0]['depth'] == 7 and qos[0]['durability'] == 'transient_local'
    assert topics['/imu']['metadata']['offered_qos_profiles'] == ''


def test_chunk_accounting_when_registering_mid_chunk(tmp_path):
    path = tmp_path / 'late.mcap'
    imu_schema = len(ros2msg_schema_text('sensor_msgs/msg/Imu'))
    with BagWriter(path, chunk_size=imu_schema // 2, sync_chunks=True) as w:
        w.register_topic('/chat', 'std_msgs/msg/String')
        w.write('/chat', serialize_message(String(data='a')), 0)
        assert (w.chunks_written, w.messages_written) == (0, 0)
        w.register_topic('/imu', 'sensor_msgs/msg/Imu')  # big schema: closes the chunk
        assert (w.chunks_written, w.messages_written) == (1, 1)
        w.write('/chat', serialize_message(String(data='b')), 1)
        w.write('/imu', serialize_message(imu(0)), 2)
        assert (w.chunks_written, w.messages_written) == (1, 1)
    assert (w.chunks_written, w.messages_written) == (2, 3)  # close wrote the last chunk
    msgs, report = recover_bag(path)
    assert [m.log_time_ns for m in msgs] == [0, 1, 2] and report.complete_chunks == 2


def test_writer_input_errors(tmp_path):
    with pytest.raises(MaisacInputError, match='compression'):
        BagWriter(tmp_path / 'x.mcap', compression='gzip')
    with BagWriter(tmp_path / 'y.mcap') as w:
        w.register_topic('/a', 'std_msgs/msg/String')
        cid = w.register_topic('/a', 'std_msgs/msg/String')
        assert w.register_topic('/a', 'std_msgs/String') == cid
        with pytest.raises(MaisacInputError, match='/a'):
            w.register_topic('/a', 'sensor_msgs/msg/Imu')
        with pytest.raises(KeyError):
            w.write('/b', b'', 0)
    with pytest.raises(ValueError):
        w.write('/a', serialize_message(String()), 0)


# --- the packed-record fast path against mcap's own Writer ------------------------------------


def _stream(n: int, seed: int = 0) -> list[tuple[str, str, bytes, int, int]]:
    """(topic, type, cdr, log_ns, publish_ns): three topics, two types, jittered log times
    (not monotonic, as reception times of several subscriptions need not be)."""
    import random

    rnd = random.Random(seed)
    out = []
    for i in range(n):
        if i % 3 == 2:
            topic, ty, msg = '/imu', 'sensor_msgs/msg/Imu', imu(i)
        else:
            topic, ty = ('/chat', '/chat2')[i % 3], 'std_msgs/msg/String'
            msg = String(data=f'm{i} ' + 'y' * rnd.randrange(60))
        t = 1_700_000_000_000_000_000 + 1000 * i + rnd.randrange(-3000, 3000)
        out.append((topic, ty, serialize_message(msg), t, t + rnd.randrange(10_000)))
    return out


def _write_both(
    stream,
    lib_path: Path,
    fast_path: Path,
    compression: str,
    chunk_size: int,
    flush_every: int = 0,
    empty_channel: bool = True,
):
    """The same calls through mcap.writer.Writer (as BagWriter used it before) and BagWriter
    (alternating write() and message_writer()); topics registered at their first message."""
    from mcap.writer import CompressionType, Writer

    kind = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}[compression]
    with open(lib_path, 'wb') as f:
        lib = Writer(f, chunk_size=chunk_size, compression=kind)
        lib.start(profile='ros2', library='maisac_ros.storage')
        with BagWriter(fast_path, compression=compression, chunk_size=chunk_size) as w:
            schemas, channels, writers = {}, {}, {}
            for i, (topic, ty, data, t, p) in enumerate(stream):
                if topic not in channels:
                    text = ros2msg_schema_text(ty)
                    if ty not in schemas:
                        schemas[ty] = lib.register_schema(ty, 'ros2msg', text.encode())
                    qos = [{'depth': i + 1}]
                    channels[topic] = lib.register_channel(
                        topic, 'cdr', schemas[ty], {'offered_qos_profiles': qos_profiles_yaml(qos)}
                    )
                    assert w.register_topic(topic, ty, text, qos_profiles=qos) == channels[topic]
                    writers[topic] = w.message_writer(topic)
                lib.add_message(channels[topic], t, data, p)
                if i % 2:
                    w.write(topic, data, t, p)
                else:
                    writers[topic](data, t, p)
                if flush_every and i % flush_every == flush_every - 1:
                    lib.flush()
                    w.flush()
            if empty_channel:  # a channel without messages: only in the summary
                sid = lib.register_schema(
                    'std_msgs/msg/Bool', 'ros2msg', ros2msg_schema_text('std_msgs/msg/Bool').encode()
                )
                lib.register_channel('/never', 'cdr', sid, {'offered_qos_profiles': ''})
                w.register_topic('/never', 'std_msgs/msg/Bool')
        lib.finish()


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
@pytest.mark.parametrize('chunk_size,flush_every', [(1, 0), (700, 0), (4096, 37), (1 << 20, 0)])
def test_fast_path_writes_what_mcap_writer_writes(tmp_path, compression, chunk_size, flush_every):
    """Byte for byte the file of mcap's Writer (mcap 1.6 as pinned): header, schemas and
    channels in the chunks, chunk records and compression, MessageIndex records, DataEnd,
    the summary groups, summary offsets, footer CRC. (A newer mcap that changes its layout
    makes this fail: then the semantic checks below still say whether the file is right.)"""
    stream = _stream(900, seed=chunk_size)
    lib, fast = tmp_path / 'lib.mcap', tmp_path / 'fast.mcap'
    _write_both(stream, lib, fast, compression, chunk_size, flush_every)
    a, b = lib.read_bytes(), fast.read_bytes()
    assert len(a) == len(b) and a == b


def _mcap_view(path: Path):
    """Everything a reader sees: header, messages in file order and log-time order, channels."""
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        in_file = [
            (c.topic, s.name, m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
            for s, c, m in reader.iter_messages(log_time_order=False)
        ]
        by_time = [(c.topic, m.log_time, m.data) for s, c, m in reader.iter_messages()]
        only_imu = [m.log_time for _, _, m in reader.iter_messages(topics=['/imu'])]
    channels = {
        c.id: (c.topic, c.message_encoding, summary.schemas[c.schema_id].name, dict(c.metadata))
        for c in summary.channels.values()
    }
    return header, in_file, by_time, only_imu, channels


def test_fast_path_round_trip_equals_mcap_writer(tmp_path):
    """Read back: the same messages, times, sequence, channels and schemas as mcap's Writer's
    file, and both equal what was written."""
    stream = _stream(2000, seed=3)
    lib, fast = tmp_path / 'lib.mcap', tmp_path / 'fast.mcap'
    _write_both(stream, lib, fast, 'zstd', 2048, flush_every=101)
    got_lib, got_fast = _mcap_view(lib), _mcap_view(fast)
    assert got_fast == got_lib
    header, in_file, by_time, only_imu, channels = got_fast
    assert header.profile == 'ros2' and header.library == 'maisac_ros.storage'
    assert [(t, ty, d, lt, pt) for t, ty, _, _, lt, pt, d in in_file] == stream
    assert [(t, lt, d) for t, lt, d in by_time] == sorted(((t, lt, d) for t, _, d, lt, _ in stream), key=lambda x: x[1])
    assert only_imu == sorted(lt for t, _, _, lt, _ in stream if t == '/imu')
    assert {v[0] for v in channels.values()} == {'/chat', '/chat2', '/imu', '/never'}
    assert all(v[1] == 'cdr' for v in channels.values())
    assert channels[1][3]['offered_qos_profiles'].startswith('- history: keep_last\n  depth: 1\n')
    # our own readers and mcap-ros2-support read it the same way
    assert [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in read_bag(fast)] == [
        (m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in read_bag(lib)
    ]
    decoded = [m.data for m in decode_bag(fast) if m.topic == '/imu']
    assert sorted(d.header.frame_id for d in decoded) == sorted(f'imu_{i}' for i in range(2, 2000, 3))


def test_summary_statistics_and_message_indexes(tmp_path):
    """Statistics, chunk indexes and every MessageIndex entry checked against the data."""
    import zlib

    from mcap.records import MessageIndex
    from mcap.stream_reader import breakup_chunk

    from maisac_ros.storage.recovery import _parse_record

    stream = _stream(1500, seed=7)
    path = tmp_path / 'bag.mcap'
    chunk_calls = []
    with BagWriter(path, chunk_size=3000, on_chunk=lambda: chunk_calls.append(dict(w.chunked_counts))) as w:
        for topic, ty, *_ in stream:
            if topic not in w.counts:
                w.register_topic(topic, ty)
        writers = {t: w.message_writer(t) for t in w.counts}
        for i, (topic, _, data, t, p) in enumerate(stream):
            writers[topic](data, t, p)
            assert w.messages_written + w.pending_messages == i + 1
    assert len(chunk_calls) == w.chunks_written and w.messages_written == len(stream)
    assert chunk_calls[-1] == w.counts == w.chunked_counts  # close wrote the last chunk
    assert all(sum(c.values()) < len(stream) for c in chunk_calls[:-1])
    per_topic = {t: [x for x in stream if x[0] == t] for t in ('/chat', '/chat2', '/imu')}
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    stats = summary.statistics
    ids = {c.topic: c.id for c in summary.channels.values()}
    assert stats.message_count == len(stream) and stats.chunk_count == w.chunks_written > 10
    assert (stats.schema_count, stats.channel_count) == (2, 3)
    assert stats.channel_message_counts == {ids[t]: len(v) for t, v in per_topic.items()}
    assert stats.message_start_time == min(x[3] for x in stream)
    assert stats.message_end_time == max(x[3] for x in stream)

    # walk the file: every chunk against its ChunkIndex, every MessageIndex entry against the
    # Message record at its offset in the uncompressed chunk
    data = path.read_bytes()
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    seen = []
    for ci in indexes:
        records, at = [], ci.chunk_start_offset
        while at < ci.chunk_start_offset + ci.chunk_length + ci.message_index_length:
            (length,) = struct.unpack_from('<Q', data, at + 1)
            records.append(_parse_record(data[at : at + 9], data[at + 9 : at + 9 + length]))
            at += 9 + length
        chunk, msg_indexes = records[0], records[1:]
        assert ci.compression == 'zstd' and ci.compressed_size == len(chunk.data)
        raw = __import__('zstandard').decompress(chunk.data)
        assert len(raw) == ci.uncompressed_size == chunk.uncompressed_size
        assert zlib.crc32(raw) == chunk.uncompressed_crc
        messages = [r for r in breakup_chunk(chunk) if type(r).__name__ == 'Message']
        assert ci.message_start_time == chunk.message_start_time == min(m.log_time for m in messages)
        assert ci.message_end_time == chunk.message_end_time == max(m.log_time for m in messages)
        assert all(isinstance(r, MessageIndex) for r in msg_indexes)
        assert {r.channel_id for r in msg_indexes} == {m.channel_id for m in messages}
        assert set(ci.message_index_offsets) == {r.channel_id for r in msg_indexes}
        at = ci.chunk_start_offset + ci.chunk_length
        for r in msg_indexes:  # offsets in the ChunkIndex point at the MessageIndex records
            assert ci.message_index_offsets[r.channel_id] == at
            at += 9 + 6 + 16 * len(r.records)
        assert at == ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        n = 0
        for r in msg_indexes:
            for log_time, offset in r.records:
                opcode, length = struct.unpack_from('<BQ', raw, offset)
                cid, _, lt, _ = struct.unpack_from('<HIQQ', raw, offset + 9)
                assert (opcode, cid, lt) == (0x05, r.channel_id, log_time)
                seen.append((cid, lt, raw[offset + 31 : offset + 9 + length]))
                n += 1
        assert n == len(messages)
    by_id = {v: k for k, v in ids.items()}
    assert sorted(seen) == sorted((ids[t], lt, d) for t, _, d, lt, _ in stream)
    assert {by_id[c] for c, _, _ in seen} == set(per_topic)


def test_background_fsync(tmp_path, monkeypatch):
    """sync_thread: every chunk is flushed to the kernel before on_chunk (what a SIGKILL
    leaves), fsynced by the background thread, and the file is the same as without it."""
    import threading

    synced_by = []
    real_fsync = os.fsync

    def fsync(fd):
        synced_by.append(threading.current_thread().name)
        real_fsync(fd)

    monkeypatch.setattr(os, 'fsync', fsync)
    stream = _stream(600, seed=11)
    files = {}
    for threaded in (False, True):
        path = tmp_path / f'{threaded}.mcap'
        sizes = []
        w = BagWriter(
            path,
            chunk_size=2000,
            sync_chunks=True,
            sync_thread=threaded,
            on_chunk=lambda: sizes.append(path.stat().st_size),
        )
        for topic, ty, data, t, p in stream:
            if topic not in w.counts:
                w.register_topic(topic, ty)
            w.write(topic, data, t, p)
        w.close()
        chunks = w.chunks_written
        assert len(sizes) == chunks > 5
        # on_chunk came after the chunk and its message indexes were in the file
        with open(path, 'rb') as f:
            ends = sorted(c.chunk_start_offset + c.chunk_length for c in make_reader(f).get_summary().chunk_indexes)
        assert all(size > end for size, end in zip(sizes, ends, strict=True))
        files[threaded] = path.read_bytes()
        if threaded:
            assert 1 <= w.fsyncs <= chunks + 1 and 'bag-fsync' in synced_by
        else:
            assert w.fsyncs == 0 and set(synced_by) == {threading.current_thread().name}
        synced_by.clear()
    assert files[True] == files[False]


def test_fast_path_refuses_bad_input_and_keeps_the_file_valid(tmp_path):
    path = tmp_path / 'bad.mcap'
    w = BagWriter(path, chunk_size=1 << 20)
    w.register_topic('/chat', 'std_msgs/msg/String')
    write = w.message_writer('/chat')
    good = serialize_message(String(data='ok'))
    write(good, 5, 6)
    with pytest.raises(TypeError):
        write('not bytes', 7, 7)  # the record header is taken back
    with pytest.raises(struct.error):
        write(good, -1, 7)  # times are u64
    with pytest.raises(KeyError):
        w.message_writer('/nope')
    write(good, 8, 9)
    assert w.counts == {'/chat': 2} and w.pending_messages == 2
    w.close()
    with pytest.raises(ValueError):
        write(good, 10, 10)
    assert [(m.data, m.log_time_ns, m.publish_time_ns) for m in read_bag(path)] == [(good, 5, 6), (good, 8, 9)]


# --- recovery ---------------------------------------------------------------------------------


def _chunks(path: Path):
    with open(path, 'rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    return sorted(chunks, key=lambda c: c.chunk_start_offset)


def _expected_before(sent, chunks, cut):
    """Messages of the chunks that end at or before byte `cut` (log times identify them)."""
    done = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    keep = [m for m in sent if any(c.message_start_time <= m[2] <= c.message_end_time for c in done)]
    return done, keep


def test_recover_finalised(tmp_path):
    path = tmp_path / 'bag.mcap'
    sent = write_sample(path, chunk_size=1024)
    msgs, report = recover_bag(path)
    assert [(m.topic, m.data, m.log_time_ns) for m in msgs] == sent
    assert report.finalised and report.stop_reason == 'complete' and report.lost_bytes == 0
    assert report.complete_chunks == len(_chunks(path)) and report.messages == 60
    assert report.per_topic == {'/chat': 30, '/imu': 30}


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_recover_truncated(tmp_path, compression):
    full = tmp_path / 'full.mcap'
    sent = write_sample(full, compression=compression, chunk_size=1024)
    chunks = _chunks(full)
    assert len(chunks) >= 4
    data = full.read_bytes()
    c1, c2 = chunks[1], chunks[2]
    cuts = [
        (c2.chunk_start_offset + c2.chunk_length // 2, True),  # torn chunk
        (c2.chunk_start_offset + 5, True),  # torn record header
        (c2.chunk_start_offset + c2.chunk_length, False),  # chunk whole, no indexes
        (c1.chunk_start_offset + c1.chunk_length + 3, True),  # torn message index
        (chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 1, True),
        (len(data) - 3, True),
    ]  # torn trailing magic
    for cut, torn in cuts:
        path = tmp_path / f'cut_{cut}.mcap'
        path.write_bytes(data[:cut])
        done, keep = _expected_before(sent, chunks, cut)
        msgs, report = recover_bag(path)
        assert [(m.topic, m.data, m.log_time_ns) for m in msgs] == keep, cut
        assert report.complete_chunks == len(done) and report.messages == len(keep)
        assert not report.finalised and report.file_bytes == cut
        assert report.stop_reason == ('torn record' if torn else 'end of file')
        assert (0 < report.lost_bytes < c2.chunk_length) if torn else report.lost_bytes == 0
        assert report.recovered_bytes + report.lost_bytes == cut
        assert f'recovered {len(keep)} messages' in str(report)


def test_recover_corrupt_chunk_and_rewrite(tmp_path):
    full = tmp_path / 'full.mcap'
    sent = write_sample(full, compression='none', chunk_size=1024)
    chunks = _chunks(full)
    data = bytearray(full.read_bytes())
    c2 = chunks[2]
    data[c2.chunk_start_offset + c2.chunk_length - 10] ^= 0xFF  # inside the records: bad CRC
    path = tmp_path / 'corrupt.mcap'
    path.write_bytes(bytes(data))
    _done, keep = _expected_before(sent, chunks, c2.chunk_start_offset)
    fixed = tmp_path / 'fixed.mcap'
    msgs, report = recover_bag(path, out_path=fixed)
    assert [(m.topic, m.data, m.log_time_ns) for m in msgs] == keep
    assert report.complete_chunks == 2 and report.stop_reason.startswith('corrupt chunk')
    assert [(m.topic, m.data, m.log_time_ns) for m in read_bag(fixed)] == keep
    assert {m.msg_type for m in read_bag(fixed)} == {'std_msgs/msg/String', 'sensor_msgs/msg/Imu'}
    assert bag_topics(fixed)['/chat']['metadata'] == bag_topics(full)['/chat']['metadata']
