"""recorder: every maisac topic (or a list) as raw CDR into one MCAP file (`maisac_ros.storage.writer`).

    recorder --ros-args -p output_file:=run.mcap [-p topics:="['/maisac/pulse']"] [-p compression:=lz4]

The file follows rosbag2's MCAP ``ros2`` profile (schema ``ros2msg`` with dependencies, ``cdr``
messages, log and publish times, channel metadata ``offered_qos_profiles``), so ``ros2 bag
play``, rerun and Foxglove open it. Chunks are zstd- (or lz4-) compressed and written when full
and at least every ``flush_period_s`` (flushed to the kernel at once, fsynced by a background
thread); SIGINT/SIGTERM finalise the file (summary, statistics, footer), once no message has
come for ``drain_s`` (the repairs of writers on another host). After a SIGKILL every
complete chunk is still readable with ``maisac_ros.storage.recovery.recover_bag``; the side file
``<output_file>.counts`` (updated in place for every message, so it survives the kill in the page
cache) tells how many messages were received,
so `recovery_report` says how many were lost. On a clean stop the counts go to
``<output_file>.report.json`` (received vs written per topic) and the side file is removed.

A write that fails (the disk is full: ENOSPC, a quota, a file size limit) stops the recording at
once: one error line names the file and the filesystem (its mount point, type, size and free
space, `maisac_ros.storage.disk`), the bag is left unfinalised with its complete chunks readable
by ``maisac recover`` (and the side file kept, so it can say how many messages were lost), no
report is written, and the node exits with status 1, so `maisac launch` stops the run with
status 1 and shows that line.

Ready handshake (``maisac launch --record``): the recorder publishes its name on /maisac/ready
once (1) each ``ready_publishers`` entry ``TOPIC=NODE,...`` is met: the named nodes' publishers
on TOPIC are discovered and the subscription is matched to every publisher the graph shows on
it, (2) every publisher the graph shows on any recorded topic is matched, and (3) each of
``ready_topics`` has a matched publisher. The launcher lists every publisher of its graph in
``ready_publishers`` (`maisac_ros.graph.build.graph_publishers`: per-pulse, latched and per-CPI
topics) and puts the recorder into bs_tx's ready_nodes, so CPI 0 starts only once the recorder
is matched to all of them: (2) alone is not enough, as a publisher the recorder has not
discovered yet is not counted. Until ready it logs every 5 s what it still waits for.

Topics: the known maisac topics (`maisac_ros.graph.description.TOPICS`, plus ``/maisac/eve/<detector>/{dd_map,
detection}`` for every registered detector) are subscribed at start with the project's QoS, so
nothing published after the recorder is up is missed; other topics under ``prefix`` are found by
polling the graph and subscribed with the offered QoS (rosbag2's adaptive rule).

Runs (storage/runs.py): with ``run_id`` set (`maisac launch --record` sets the run's) only that
run's messages are written; another run's (its ``run_id`` read at its offset after the header,
~0.3 µs, `codec.run_id_reader`; its /maisac/ready by the announcement's run) are counted per
topic (``foreign`` in the report) and dropped. ``run_id: ''`` records every run.

Executors: ``executor:=events`` (default, rclpy's EventsExecutor, ~5x faster) cannot pass
MessageInfo to a callback in rclpy 9.1 (SystemError), so publish time = log time = reception
time; ``executor:=single`` records the DDS source timestamp as publish time, at lower rates.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

from maisac_ros.graph import topics
from maisac_ros.graph.description import known_topics
from maisac_ros.graph.endpoints import parse_endpoints
from maisac_ros.graph.params import Param
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.matching import unmatched_publishers
from maisac_ros.ros.node import ParamNode, run_node
from maisac_ros.ros.qos import profile, qos_to_dict, subscription_qos
from maisac_ros.storage.ledger import CountLedger, ledger_path, report_path
from maisac_ros.storage.runs import parse_ready, ready_text
from maisac_ros.storage.writer import COMPRESSIONS, BagWriter
from maisac_ros.wire.messages import run_id_reader


@dataclass
class _Topic:
    name: str
    msg_type: str
    qos: QoSProfile
    subscription: Any = None
    slot: int = 0
    received: int = 0  # snapshot at close (live: the ledger's counter)
    synced: int = 0  # in complete chunks on disk
    registered: bool = False
    offered: list[dict] = field(default_factory=list)
    n_publishers: int = -1
    foreign: int = 0  # messages of other runs dropped (with run_id set)


def _ready_run_id(data: bytes) -> bytes | None:
    """The run id of a /maisac/ready announcement's CDR (std_msgs/String), b'' for an unbound
    node's; None if unreadable."""
    if len(data) < 9:
        return None
    n = int.from_bytes(data[4:8], 'little')
    text = bytes(data[8 : 7 + n])
    return parse_ready(text.decode('utf-8', errors='replace'))[1].encode()


PARAMS = (
    Param('output_file', '', 'MCAP file to write (default bags/maisac_<UTC time>.mcap)', path='out'),
    Param(
        'run_id',
        '',
        "record only this run's messages and count the others (maisac launch --record sets the run's); '' = every run",
    ),
    Param('topics', [''], 'topics to record; empty = every topic under prefix'),
    Param('prefix', '/maisac', 'namespace recorded by default'),
    Param('compression', 'zstd', 'chunk compression', choices=tuple(COMPRESSIONS)),
    Param('chunk_size', 1024 * 1024, 'uncompressed bytes per chunk [B]', lo=1, hi=2**31),
    Param('flush_period_s', 1.0, 'write and fsync the open chunk at least this often [s]; 0 = when full', lo=0.0),
    Param('discovery_period_s', 0.5, 'graph polling period for new topics [s]', lo=0.01, hi=3600.0),
    Param(
        'ready_topics',
        ['/maisac/pulse'],
        'announce /maisac/ready once each of these has a matched publisher '
        '(and every publisher of a recorded topic is matched); [] = at once',
    ),
    Param(
        'ready_publishers',
        [''],
        "'TOPIC=NODE[,NODE...]' entries: also wait until each named node's publisher on TOPIC is discovered "
        'and every publisher of TOPIC is matched (maisac launch --record lists the whole graph); [] = none',
    ),
    Param(
        'history',
        'keep_last',
        "subscriber history: 'keep_last' (depth 1024; never slows a publisher) or 'keep_all' (a burst is "
        "buffered; but a full reader stops acknowledging and a reliable publisher's publish() can then fail)",
        choices=('keep_last', 'keep_all'),
    ),
    Param(
        'drain_s',
        0.5,
        'when stopped: keep recording until no message has come for this long (at most 4 times it) [s], '
        'for the repairs a writer on another host still sends; 0 = close at once',
        lo=0.0,
        hi=0.7,
    ),
    Param(
        'executor',
        'events',
        "'events' (fast; publish time = reception time) or 'single' (publish time = DDS source timestamp)",
        choices=('events', 'single'),
    ),
)


class RecorderNode(ParamNode):
    """Raw subscriptions -> BagWriter; see the module docstring. `shutdown` finalises the bag."""

    def __init__(self, **kwargs: Any):
        super().__init__('recorder', PARAMS, **kwargs)
        params = self.params
        output = params.output_file or time.strftime('bags/maisac_%Y%m%d_%H%M%S.mcap', time.gmtime())
        self.output = Path(output)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        self.executor_kind = params.executor
        self.prefix = params.prefix.rstrip('/') or '/'
        self.keep_all = params.history == 'keep_all'
        self.explicit = [t for t in params.topics if t]
        self.ready_publishers = parse_endpoints(params.ready_publishers, 'recorder.ready_publishers')
        self.run_id = params.run_id
        self._run_raw = params.run_id.encode()
        period = params.flush_period_s
        self._topics: dict[str, _Topic] = {}
        self._closed = False
        self.write_error: str | None = None  # why the recording stopped (`_write_failed`)
        # every chunk flushed to the kernel when complete (survives a SIGKILL), fsynced by a
        # background thread, so the callbacks never sleep in fsync (under SCHED_BATCH a thread
        # that sleeps waits for its next slice: ~8 ms per chunk lost in a flood)
        try:
            self.writer = BagWriter(
                self.output,
                compression=params.compression,
                chunk_size=params.chunk_size,
                sync_chunks=True,
                sync_thread=True,
                on_chunk=self._chunk_done,
            )
            self.ledger = CountLedger(ledger_path(self.output))
        except OSError as err:  # e.g. a disk already full: one line, exit 2
            from maisac_ros.storage.disk import write_failure

            raise self.invalid('output_file', 'a file that can be written', write_failure(self.output, err)) from None
        self._last_flush = time.monotonic()

        known = known_topics()
        wanted = self.explicit or [t for t in known if self._under_prefix(t)]
        for topic in wanted:
            if topic in known:
                spec = known[topic]
                self._subscribe(
                    topic, spec.msg_type, subscription_qos(None, profile(spec.qos('writer')), self.keep_all)
                )
        unrecorded = sorted(t for t in self.ready_publishers if not self._wanted(t))
        if unrecorded:
            raise self.invalid('ready_publishers', 'topics that are recorded', unrecorded)
        self.create_timer(params.discovery_period_s, self._discover)
        if period > 0:
            self.create_timer(min(period, 0.25), lambda: self._maybe_flush(period))
        self.ready_topics = [t for t in params.ready_topics if t]
        self._ready_pub = self.publisher(topics.READY)
        self._ready_sent = False
        self._ready_since = time.monotonic()
        self._ready_logged = self._ready_since
        self._ready_timer = self.create_timer(0.05, self._check_ready)
        self._discover()
        self.get_logger().info(
            f'recording {len(self._topics)} topics to {self.output} '
            f'({self.writer.compression}, executor {self.executor_kind})'
        )

    # --- subscriptions ------------------------------------------------------------------

    def _under_prefix(self, topic: str) -> bool:
        return self.prefix == '/' or topic == self.prefix or topic.startswith(self.prefix + '/')

    def _wanted(self, topic: str) -> bool:
        return topic in self.explicit if self.explicit else self._under_prefix(topic)

    def _subscribe(self, topic: str, msg_type: str, qos: QoSProfile) -> None:
        st = self._topics.get(topic)
        if st is None:
            st = _Topic(topic, msg_type, qos, slot=self.ledger.slot(topic))
            self._topics[topic] = st
        elif st.subscription is not None:
            self.destroy_subscription(st.subscription)
        st.qos = qos
        st.subscription = self.create_subscription(msg_class(msg_type), topic, self._callback(st), qos, raw=True)

    def _callback(self, st: _Topic):
        """The subscription callback of one topic: count (in the ledger), then hand the CDR to
        the writer's bound fast path (`BagWriter.message_writer`); the channel is registered at
        the first message, when the publishers' offered QoS is known."""
        counters, i = self.ledger.counters, self.ledger.received_index(st.slot)
        time_ns = time.time_ns
        write = self.writer.message_writer(st.name) if st.registered else None
        run = self._run_raw
        read_run = None
        if run:
            read_run = _ready_run_id if st.msg_type == 'std_msgs/msg/String' else run_id_reader(st.msg_type)

        def foreign(data: bytes) -> bool:
            """Another run's message (not one of this run, an unbound node's ready or unreadable)."""
            found = read_run(data)  # type: ignore[misc]
            if found is None or found == run or (not found and st.msg_type == 'std_msgs/msg/String'):
                return False
            st.foreign += 1
            return True

        def first_message() -> Any:
            if self._closed:
                return None
            try:
                self._register(st)
            except OSError as err:
                self._write_failed(err)
                return None
            return self.writer.message_writer(st.name)

        def on_message(data: bytes) -> None:
            nonlocal write
            t = time_ns()
            if read_run is not None and foreign(data):
                return
            counters[i] += 1
            if write is None:
                write = first_message()
                if write is None:
                    return
            if not self._closed:
                try:
                    write(data, t, t)
                except OSError as err:
                    self._write_failed(err)

        def on_message_info(data: bytes, info: Mapping[str, Any]) -> None:
            nonlocal write
            if read_run is not None and foreign(data):
                return
            counters[i] += 1
            if write is None:
                write = first_message()
                if write is None:
                    return
            if not self._closed:
                t = int(info.get('received_timestamp') or time_ns())
                try:
                    write(data, t, int(info.get('source_timestamp') or 0) or t)
                except OSError as err:
                    self._write_failed(err)

        return on_message if self.executor_kind == 'events' else on_message_info

    def _register(self, st: _Topic) -> None:
        """Add the channel at the first message, with the publishers' offered QoS."""
        try:
            infos = self.get_publishers_info_by_topic(st.name)
        except Exception:  # graph query failure must not lose the message
            infos = []
        st.offered = [qos_to_dict(i.qos_profile) for i in infos] or [qos_to_dict(st.qos)]
        self.writer.register_topic(st.name, st.msg_type, qos_profiles=st.offered)
        st.registered = True

    def _chunk_done(self) -> None:
        """BagWriter.on_chunk: a chunk is on disk (fsynced); update the ledger's counts."""
        self._last_flush = time.monotonic()
        for topic, n in self.writer.chunked_counts.items():
            st = self._topics.get(topic)
            if st is not None and n != st.synced:
                st.synced = n
                self.ledger.set_synced(st.slot, n)

    def _maybe_flush(self, period_s: float) -> None:
        if time.monotonic() - self._last_flush >= period_s:
            if not self._closed and self.writer.pending_messages:
                try:
                    self.writer.flush()
                except OSError as err:
                    self._write_failed(err)
            self._last_flush = time.monotonic()

    def _write_failed(self, err: OSError) -> None:
        """A write of the bag failed (a full disk): stop recording, say why in one line, leave the
        bag unfinalised (its complete chunks: `maisac recover`) and exit with status 1."""
        if self.write_error is not None:
            return
        from maisac_ros.storage.disk import write_failure

        self._closed = True
        for st in self._topics.values():
            st.received = self.ledger.received(st.slot)
        self.writer.abandon()
        self.write_error = write_failure(self.output, err)
        complete = self.writer.messages_written
        self.get_logger().error(
            f'recording stopped: {self.write_error}; the bag is not finalised: its complete chunks '
            f'({complete} messages) are readable with `maisac recover {self.output} -o FIXED.mcap`'
        )
        self.exit_code = 1

    def _discover(self) -> None:
        """Subscribe to new topics; adapt a subscription whose QoS the publishers cannot serve."""
        for topic, types in self.get_topic_names_and_types():
            if not types or not self._wanted(topic):
                continue
            st = self._topics.get(topic)
            if st is None:
                if len(types) > 1:
                    self.get_logger().warning(f'{topic} has several types {types}: {types[0]}')
                offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
                if not offered:
                    continue  # a subscriber-only topic: nothing to record yet
                self._subscribe(topic, types[0], subscription_qos(offered, None, self.keep_all))
                self.get_logger().info(f'recording {topic} [{types[0]}]')
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if len(infos) == st.n_publishers:
                continue
            st.n_publishers = len(infos)
            if not infos:
                continue
            offered = [i.qos_profile for i in infos]
            matching_qos = subscription_qos(offered, None, self.keep_all)
            too_strict = (
                st.qos.reliability == QoSReliabilityPolicy.RELIABLE
                and matching_qos.reliability != QoSReliabilityPolicy.RELIABLE
            ) or (
                st.qos.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
                and matching_qos.durability != QoSDurabilityPolicy.TRANSIENT_LOCAL
            )
            if too_strict:
                self.get_logger().warning(
                    f'{topic}: publishers offer less than the subscribed QoS; resubscribing with the offered one'
                )
                self._subscribe(topic, st.msg_type, matching_qos)

    def not_ready(self) -> list[str]:
        """Why the recorder may not announce ready yet ([] = it hears every publisher)."""
        missing = [
            f'{t}: no matched publisher'
            for t in self.ready_topics
            if (st := self._topics.get(t)) is None or st.subscription.get_publisher_count() == 0
        ]
        subs = {t: st.subscription for t, st in self._topics.items()}
        missing += unmatched_publishers(self, subs, self.ready_publishers)
        for topic, st in self._topics.items():
            if topic in self.ready_publishers:
                continue
            matched, graph = st.subscription.get_publisher_count(), self.count_publishers(topic)
            if matched < graph:
                missing.append(f'{topic}: matched {matched} of {graph} publishers')
        return missing

    def _check_ready(self) -> None:
        """Announce on /maisac/ready once the recorder is matched to every publisher it expects
        (``ready_publishers``), every publisher it sees, and one of each ``ready_topics``."""
        if self._ready_sent:
            return
        missing = self.not_ready()
        if missing:
            now = time.monotonic()
            if now - self._ready_logged >= 5.0:
                self._ready_logged = now
                self.get_logger().info(f'not ready after {now - self._ready_since:.0f} s: ' + '; '.join(missing))
            return
        self._ready_pub.publish(String(data=ready_text(self.get_fully_qualified_name(), self.run_id)))
        self._ready_sent = True
        self._ready_timer.cancel()
        n = sum(len(v) for v in self.ready_publishers.values())
        self.get_logger().info(
            f'ready after {time.monotonic() - self._ready_since:.2f} s (every '
            f'publisher of the recorded topics matched; {n} expected ones)'
        )

    # --- report and shutdown ----------------------------------------------------------------

    def _received(self, st: _Topic) -> int:
        return st.received if self._closed else self.ledger.received(st.slot)

    def report(self) -> dict[str, Any]:
        """Messages received vs written per topic (written = in the bag)."""
        written = self.writer.counts
        topics = {}
        for t, st in sorted(self._topics.items()):
            received = self._received(st)
            topics[t] = {
                'msg_type': st.msg_type,
                'received': received,
                'written': written.get(t, 0),
                'dropped': received - written.get(t, 0),
                'foreign': st.foreign,
                'qos': st.offered,
            }
        return {
            'bag': str(self.output),
            'run_id': self.run_id,
            'received': sum(v['received'] for v in topics.values()),
            'written': sum(v['written'] for v in topics.values()),
            'foreign': sum(v['foreign'] for v in topics.values()),
            'chunks': self.writer.chunks_written,
            'topics': topics,
        }

    def shutdown(self) -> None:
        if self.write_error is None:
            self.drain(self.params.drain_s)
        self.close()

    def drain(self, quiet_s: float) -> None:
        """Before closing: take messages until none has come for ``quiet_s`` (at most 4 ``quiet_s``).

        The launcher stops the recorder once its own part of the graph is done; a reliable writer
        on another host may still be repairing a datagram the recorder's socket dropped (its
        heartbeat, 50 ms in config/fastdds_multihost.xml, triggers the resend), and the samples
        behind the gap wait for it. On one host nothing comes and this costs ``quiet_s``. The
        bound (4 x 0.7 s at most) stays within the launcher's 3 s between SIGINT and SIGTERM.
        """
        if quiet_s <= 0 or self._closed or not self.context.ok():
            return
        start = last_change = time.monotonic()
        seen = sum(self.ledger.received(st.slot) for st in self._topics.values())
        while (now := time.monotonic()) - last_change < quiet_s and now - start < 4 * quiet_s:
            self.spin_once(timeout_sec=0.05)
            count = sum(self.ledger.received(st.slot) for st in self._topics.values())
            if count != seen:
                seen, last_change = count, time.monotonic()

    def close(self) -> dict[str, Any]:
        """Finalise the bag, write the report, remove the counts side file; idempotent. After a
        failed write (`_write_failed`) the bag stays unfinalised and the side file stays."""
        if self.write_error is not None:
            self.ledger.close(remove=False)
            return self.report()
        if self._closed:
            return self.report()
        for st in self._topics.values():
            st.received = self.ledger.received(st.slot)
        self._closed = True
        try:
            self.writer.close()
        except OSError as err:
            self._closed = False
            self._write_failed(err)
            self.ledger.close(remove=False)
            return self.report()
        rep = self.report()
        report_path(self.output).write_text(json.dumps(rep, indent=1))
        self.ledger.close(remove=True)
        # after SIGINT/SIGTERM the context is already shut down: log without /rosout
        log = self.get_logger() if self.context.ok() else rclpy.logging.get_logger(self.get_name() + '.report')
        log.info(f'closed {self.output}: {rep["written"]}/{rep["received"]} messages written in {rep["chunks"]} chunks')
        if rep['foreign']:
            log.warning(
                f'dropped {rep["foreign"]} messages of other runs (this is run {self.run_id!r}): '
                + ', '.join(f'{t} {v["foreign"]}' for t, v in rep['topics'].items() if v['foreign'])
            )
        for t, v in rep['topics'].items():
            if v['received']:
                log.info(f'  {t}: received {v["received"]}, written {v["written"]}')
        return rep


def main(argv: list[str] | None = None) -> int:
    return run_node(RecorderNode, argv, 'recorder')


if __name__ == '__main__':
    sys.exit(main())
