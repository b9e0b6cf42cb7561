"""`maisac bag info` / `storage.bag_info`: the figures against what was written (mcap's own
writer, and the synthetic maisac run), finalised and unfinalised bags; the text and JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from maisac_ros.commands.main import main
from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.bag_info import bag_info, format_bag_info

T0 = 1_700_000_000_000_000_000  # ns

#: topic -> (type, messages, period [ns])
STREAMS = {
    '/a/fast': ('pkg/msg/Fast', 30, 1_000_000),
    '/b/slow': ('pkg/msg/Slow', 4, 7_000_000),
    '/c/once': ('pkg/msg/Once', 1, 0),
}


def _write(path: Path, compression=CompressionType.LZ4, chunk_size: int = 200, finish: bool = True):
    """Interleaved messages of STREAMS by log time (message i of a topic at T0 + offset + i period).

    Returns [(topic, log_time)] in write order and the writer's file size after each message.
    """
    events = []
    for k, (topic, (_, n, period)) in enumerate(STREAMS.items()):
        events += [(T0 + 500 * k + i * period, topic) for i in range(n)]
    events.sort()
    f = open(path, 'wb')
    w = Writer(f, chunk_size=chunk_size, compression=compression)
    w.start(profile='ros2', library='test-writer')
    ids = {}
    for topic, (msg_type, _, _) in STREAMS.items():
        schema = w.register_schema(msg_type, 'ros2msg', b'int32 x')
        ids[topic] = w.register_channel(topic, 'cdr', schema)
    written = []
    for t, topic in events:
        w.add_message(ids[topic], log_time=t, publish_time=t, data=b'\x00\x01\x00\x00' + b'x' * 40)
        f.flush()
        written.append((topic, t, path.stat().st_size))
    if finish:
        w.finish()
    f.close()
    return written


def test_finalised_bag_figures_are_what_was_written(tmp_path):
    path = tmp_path / 'three.mcap'
    written = _write(path)
    info = bag_info(path)
    assert info.finalised and info.profile == 'ros2' and info.library == 'test-writer'
    assert info.size_bytes == path.stat().st_size
    assert info.messages == len(written) == sum(n for _, n, _ in STREAMS.values())
    assert {t.topic: (t.msg_type, t.count, t.serialization) for t in info.topics} == {
        topic: (msg_type, n, 'cdr') for topic, (msg_type, n, _) in STREAMS.items()
    }
    times = [t for _, t, _ in written]
    assert info.start_ns == min(times) and info.end_ns == max(times)
    assert info.duration_s == pytest.approx((max(times) - min(times)) / 1e9, abs=1e-12)
    assert info.chunks > 3 and info.compression == {'lz4': info.chunks}  # 200-byte chunks: many
    # the chunk records of the file itself (mcap's stream reader, not the summary's indexes)
    with open(path, 'rb') as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == info.chunks
    assert info.compressed_bytes == sum(len(c.data) for c in chunks)
    assert info.uncompressed_bytes == sum(c.uncompressed_size for c in chunks)


def test_unfinalised_bag_is_described_from_its_complete_chunks(tmp_path):
    """A writer killed mid-run: one message per chunk (chunk_size 1), the file cut inside the
    last chunk. The figures are exactly those of the messages before it."""
    path = tmp_path / 'killed.mcap'
    written = _write(path, compression=CompressionType.ZSTD, chunk_size=1, finish=False)
    cut = (written[-2][2] + written[-1][2]) // 2  # inside the last message's chunk
    path.write_bytes(path.read_bytes()[:cut])
    info = bag_info(path)
    kept = written[:-1]
    assert not info.finalised and info.stop_reason == 'torn record' and info.lost_bytes > 0
    assert info.messages == len(kept) and info.chunks == len(kept) and info.compression == {'zstd': len(kept)}
    counts = {}
    for topic, _, _ in kept:
        counts[topic] = counts.get(topic, 0) + 1
    assert {t.topic: t.count for t in info.topics} == counts
    assert info.start_ns == min(t for _, t, _ in kept) and info.end_ns == max(t for _, t, _ in kept)
    text = format_bag_info(info, 'killed.mcap')
    assert 'NOT finalised' in text and 'maisac recover killed.mcap -o FIXED.mcap' in text


def test_not_a_bag(tmp_path):
    for name, data in (('empty.mcap', b''), ('other.mcap', b'PK\x03\x04 a zip file')):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(MaisacInputError, match=name):
            bag_info(tmp_path / name)


def test_command_text_and_json(tmp_path, monkeypatch, capsys):
    path = tmp_path / 'three.mcap'
    written = _write(path)
    monkeypatch.chdir(tmp_path)
    assert main(['bag', 'info', 'three.mcap', '--json', 'info.json']) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == 'Files:             three.mcap'
    assert f'Messages:          {len(written)}' in lines
    assert 'Status:            finalised' in lines and 'Compression:       lz4' in lines
    topic_lines = [line for line in lines if 'Topic: ' in line]
    assert len(topic_lines) == len(STREAMS) and topic_lines[0].startswith('Topic information: Topic: /a/fast')
    for line, (topic, (msg_type, n, _)) in zip(topic_lines, STREAMS.items(), strict=True):
        fields = [' '.join(f.split()) for f in line.split('Topic: ', 1)[1].split('|')]  # columns padded
        assert fields == [topic, f'Type: {msg_type}', f'Count: {n}', 'Serialization Format: cdr']
    data = json.loads((tmp_path / 'info.json').read_text())
    assert data['messages'] == len(written) and data['finalised'] is True
    assert {t['topic']: t['count'] for t in data['topics']} == {k: v[1] for k, v in STREAMS.items()}
    assert data['duration_s'] == pytest.approx(bag_info(path).duration_s)
