"""MCAP writer only (no ROS): messages/s of `BagWriter` against mcap's own ``Writer``.

The same message stream for each writer: the graph's per-pulse mix of bench_record.py (Pulse,
MAState, BS/Eve/UE Observations, real maisac_msgs CDR, ~290 B a message), log time = a counter,
the recorder's settings (zstd or --compression, 1 MiB chunks, fsync per chunk). Writers:

* ``mcap``   : ``mcap.writer.Writer.add_message`` (what BagWriter wrapped before: record objects
               and a MessageIndex entry per message);
* ``write``  : ``BagWriter.write(topic, cdr, log_ns, publish_ns)`` (topic lookup, conversions);
* ``fast``   : ``BagWriter.message_writer(topic)`` (one bound call), fsync in the writing thread;
* ``fastbg`` : the same with ``sync_thread=True`` (the recorder's settings: fsync in a
               background thread, the writer only flushes each chunk to the kernel).

Each writer runs --repeats times (interleaved); the median rate is reported with the ratio to
``mcap``. The files are checked to be byte-identical (same stream, same settings).
Run: .venv/bin/python benchmarks/bench_bag_writer.py [--messages 200000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from maisac_ros.graph.environment import apply_ros_environment

apply_ros_environment()  # before rclpy (serialisation of the sample messages) is imported


def stream(n: int) -> list[tuple[str, bytes]]:
    from bench_record import pulse_messages

    pulses = [m for k in range(64) for m in pulse_messages(k // 16, k % 16)]
    return [pulses[i % len(pulses)] for i in range(n)]


def run(kind: str, messages: list[tuple[str, bytes]], path: Path, compression: str) -> float:
    """Seconds to register the topics, write every message and close the file."""
    from bench_record import TOPICS

    from maisac_ros.storage.writer import BagWriter
    from maisac_ros.wire.definitions import ros2msg_schema_text

    t0 = time.perf_counter()
    if kind == 'mcap':
        from mcap.writer import CompressionType, Writer

        f = open(path, 'wb')
        w = Writer(
            f,
            compression={'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}[
                compression
            ],
        )
        w.start(profile='ros2', library='maisac_ros.storage')
        schemas: dict[str, int] = {}
        ids = {}
        for topic, (ty, _) in TOPICS.items():
            if ty not in schemas:
                schemas[ty] = w.register_schema(ty, 'ros2msg', ros2msg_schema_text(ty).encode())
            ids[topic] = w.register_channel(topic, 'cdr', schemas[ty], {'offered_qos_profiles': ''})
        add = w.add_message
        pos = f.tell()
        import os

        for i, (topic, data) in enumerate(messages):
            add(channel_id=ids[topic], log_time=i, data=data, publish_time=i)
            if f.tell() != pos:  # a chunk went out: fsync it, as the recorder does
                f.flush()
                os.fsync(f.fileno())
                pos = f.tell()
        w.finish()
        f.close()
    else:
        w = BagWriter(path, compression=compression, sync_chunks=True, sync_thread=kind == 'fastbg')
        for topic, (ty, _) in TOPICS.items():
            w.register_topic(topic, ty)
        if kind == 'write':
            write = w.write
            for i, (topic, data) in enumerate(messages):
                write(topic, data, i, i)
        else:
            writers = {topic: w.message_writer(topic) for topic in TOPICS}
            for i, (topic, data) in enumerate(messages):
                writers[topic](data, i, i)
        w.close()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=200_000)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--compression', choices=['zstd', 'lz4', 'none'], default='zstd')
    args = parser.parse_args()
    messages = stream(args.messages)
    kinds = ('mcap', 'write', 'fast', 'fastbg')
    seconds: dict[str, list[float]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory(prefix='bench_bag_writer_') as tmp:
        files = {k: Path(tmp) / f'{k}.mcap' for k in kinds}
        for _ in range(args.repeats):
            for k in kinds:
                seconds[k].append(run(k, messages, files[k], args.compression))
        same = len({files[k].read_bytes() for k in kinds}) == 1
    rate = {k: args.messages / statistics.median(v) for k, v in seconds.items()}
    mb = sum(len(d) for _, d in messages) / 1e6
    print(
        f'{args.messages} messages ({mb:.1f} MB CDR), {args.compression}, 1 MiB chunks, fsync '
        f'per chunk; median of {args.repeats}'
    )
    for k in kinds:
        print(
            f'  {k:<6} {rate[k]:9.0f} msg/s  {1e6 / rate[k]:5.2f} µs/msg  x{rate[k] / rate["mcap"]:.2f} vs mcap Writer'
        )
    print(f'  files byte-identical: {same}')
    if not same:
        raise SystemExit('the writers wrote different files')


if __name__ == '__main__':
    main()
