"""player: republish a recorded MCAP bag with its original timing (or as fast as consumers ack).

    player --ros-args -p bag:=run.mcap [-p rate:=2.0] [-p topics:="['/maisac/obs/eve']"]
           [-p exclude:="['/maisac/eve/*']"] [-p remap:="['/maisac/obs/eve:=/replay/obs/eve']"]
           [-p loop:=true] [-p wait_for:="['/maisac/obs/eve']"] [-p min_subscribers:=1]

Messages are published as the recorded CDR bytes (no decoding), in log-time order, message i at
``start + (log_time_i - log_time_0) / rate``. Publishers use the recorded
``offered_qos_profiles`` (reliability, durability), so a transient-local design stays latched
for late joiners.

``rate:=0`` plays as fast as the consumers allow, in lockstep with their CpiStatus reports: the
bag's recorded ``/maisac/cpi_status`` messages mark when the consumers had finished CPI k in the
original run; the player publishes everything recorded before that mark, then waits until
``lockstep_count`` live CpiStatus messages for CPI k have arrived (or ``lockstep_timeout_s``:
then lockstep is switched off with a warning and the rest is played flat out). The recorded
CpiStatus topic itself is not replayed in this mode. A bag without CpiStatus is played flat out.
(DDS acknowledgements are no substitute: Fast DDS acknowledges on its heartbeat period, ~3 s.)

Messages of a bag recorded with other .msg definitions than the installed ones (e.g. before
the messages carried a ``run_id``, issue 11) are re-encoded for the installed ones
(`maisac_ros.wire.reencode.Reencoder`: missing fields take their defaults, so such messages
are of run '' and unbound nodes join them); messages of the installed definitions go out as
recorded.

Before starting, the player waits (up to ``wait_timeout_s``) until every topic in ``wait_for``
has at least ``min_subscribers`` subscriptions (default: until any played topic has) and every
node in ``ready_nodes`` has announced itself on /maisac/ready (the emulator's handshake: a node
does so once its input subscriptions are matched, so none of the first messages is lost), then
``settle_s`` more.
"""

from __future__ import annotations

import fnmatch
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rclpy.duration import Duration
from rclpy.publisher import Publisher
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph import topics
from maisac_ros.graph.description import known_topics
from maisac_ros.graph.params import Param
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.node import ParamNode, run_node
from maisac_ros.ros.qos import profile
from maisac_ros.storage.reader import BagMessage, bag_topics, decode_bag, read_bag
from maisac_ros.storage.recovery import recover_bag
from maisac_ros.wire.reencode import Reencoder

__all__ = ['PlayerNode', 'main', 'parse_remaps', 'qos_from_metadata', 'select_topics']

#: Depth of replay publishers on volatile topics (= PULSE_QOS, ≥ any recorded publisher).
PLAY_DEPTH = 1024
#: Without its subscribers after this long, the player says once what it waits for [s].
WAIT_NOTE_AFTER_S = 0.5


def parse_remaps(pairs: Sequence[str]) -> dict[str, str]:
    """['/a:=/b', ...] -> {'/a': '/b'}."""
    out = {}
    for pair in pairs:
        if not pair:
            continue
        src, sep, dst = pair.partition(':=')
        if not sep or not src or not dst:
            raise MaisacInputError('remap', "'FROM:=TO' topic pairs", pair)
        out[src] = dst
    return out


def select_topics(available: Sequence[str], include: Sequence[str], exclude: Sequence[str]) -> list[str]:
    """Topics matching any include pattern (all if none) and no exclude pattern (fnmatch)."""
    include = [p for p in include if p]
    exclude = [p for p in exclude if p]
    out = []
    for t in available:
        if include and not any(fnmatch.fnmatchcase(t, p) for p in include):
            continue
        if any(fnmatch.fnmatchcase(t, p) for p in exclude):
            continue
        out.append(t)
    return out


def qos_from_metadata(metadata: dict[str, str], fallback: QoSProfile | None = None) -> QoSProfile:
    """Replay QoS from rosbag2's ``offered_qos_profiles``: reliable / transient-local if every
    recorded publisher offered it; without the metadata `fallback` (else reliable, volatile)."""
    profiles: list[dict[str, Any]] = []
    text = metadata.get('offered_qos_profiles', '')
    if text:
        try:
            profiles = yaml.safe_load(text) or []
        except yaml.YAMLError:
            profiles = []
    if not profiles and fallback is not None:
        profiles = [
            {
                'reliability': fallback.reliability.name.lower(),
                'durability': fallback.durability.name.lower(),
                'depth': fallback.depth,
            }
        ]
    reliable = all(str(p.get('reliability', 'reliable')) != 'best_effort' for p in profiles)
    durable = bool(profiles) and all(str(p.get('durability')) == 'transient_local' for p in profiles)
    depth = max([int(p.get('depth', 0) or 0) for p in profiles] + [0])
    if not depth:
        depth = 1 if durable else PLAY_DEPTH
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=depth if durable else max(depth, PLAY_DEPTH),
        reliability=QoSReliabilityPolicy.RELIABLE if reliable else QoSReliabilityPolicy.BEST_EFFORT,
        durability=(QoSDurabilityPolicy.TRANSIENT_LOCAL if durable else QoSDurabilityPolicy.VOLATILE),
    )


@dataclass
class _Out:
    topic: str  # as recorded
    name: str  # as published (after remapping)
    publisher: Any
    reliable: bool
    published: int = 0
    convert: Any = None  # Reencoder of a recorded schema that differs from the installed one


def cpi_status_marks(bag: str | Path, topic: str) -> tuple[list[tuple[int, int]], str]:
    """(log time of the first recorded CpiStatus of CPI k, k), by log time, once per CPI; and the
    run of those statuses (the first one's; '' for a bag from before run ids)."""
    first: dict[int, int] = {}
    run_id = None
    for m in decode_bag(bag, topics=[topic]):  # with the bag's own schema
        status_run = str(getattr(m.data, 'run_id', ''))
        run_id = status_run if run_id is None else run_id
        if status_run == run_id:
            first.setdefault(int(m.data.cpi), m.log_time_ns)
    return sorted((t, k) for k, t in first.items()), run_id or ''


PARAMS = (
    Param('bag', '', 'MCAP file or rosbag2 bag folder (metadata.yaml + .mcap files) to play', path='in'),
    Param('rate', 1.0, 'time factor (2 = twice as fast); 0 = as fast as consumers acknowledge', lo=0.0),
    Param('topics', [''], 'topics/patterns to play (all if empty)'),
    Param('exclude', [''], 'topics/patterns not to play'),
    Param('remap', [''], "'FROM:=TO' topic renames"),
    Param('loop', False, 'play again from the start, forever'),
    Param('wait_for', [''], 'topics that need min_subscribers each before starting (empty: any played topic)'),
    Param('min_subscribers', 1, 'subscriptions to wait for', lo=0, hi=10**6),
    Param('wait_timeout_s', 10.0, 'give up waiting after this long and start anyway [s]; 0 = no wait', lo=0.0),
    Param('ready_nodes', [''], 'node names whose /maisac/ready announcement to wait for'),
    Param('settle_s', 0.5, 'extra wait after the condition [s]', lo=0.0, hi=3600.0),
    Param('lockstep_topic', '/maisac/cpi_status', 'rate 0: CpiStatus topic that paces the replay (recorded and live)'),
    Param('lockstep_count', 1, 'rate 0: live CpiStatus messages per CPI to wait for', lo=1, hi=10**6),
    Param('lockstep_timeout_s', 5.0, 'rate 0: give up lockstep when a CPI is not reported within this [s]', lo=0.0),
    Param('recover', False, 'read an unfinalised bag (killed recorder) through recover_bag'),
)


class PlayerNode(ParamNode):
    """Publishes a bag's messages; `run()` (called by `run_node`) plays it and returns."""

    def __init__(self, **kwargs: Any):
        super().__init__('player', PARAMS, **kwargs)
        params = self.params
        self.bag = Path(params.bag)
        if not (self.bag.is_file() or self.bag.is_dir()):
            raise self.invalid('bag', 'an existing .mcap file or rosbag2 bag folder', params.bag)
        if params.recover and self.bag.is_dir():
            raise self.invalid('recover', 'false for a rosbag2 bag folder (recover reads one MCAP file)', True)
        self.rate = params.rate
        self.loop = params.loop
        self.min_subscribers = params.min_subscribers
        self.wait_timeout_s = params.wait_timeout_s
        self.settle_s = params.settle_s
        self.lockstep_topic = params.lockstep_topic
        self.lockstep_count = params.lockstep_count
        self.lockstep_timeout_s = params.lockstep_timeout_s
        self.recover = params.recover
        remaps = parse_remaps(params.remap)

        if self.recover:  # rewrite the complete chunks to a finalised temporary bag
            self._tmp = tempfile.TemporaryDirectory(prefix='maisac_player_')
            fixed = Path(self._tmp.name) / 'recovered.mcap'
            _, rep = recover_bag(self.bag, out_path=fixed)
            self.get_logger().info(str(rep))
            self._source = fixed
        else:
            self._source = self.bag
        info = bag_topics(self._source)
        chosen = select_topics(sorted(info), params.topics, params.exclude)
        self._barriers: list[tuple[int, int]] = []  # (log time of the mark, cpi)
        self._live: dict[int, int] = {}  # cpi -> live CpiStatus received
        self._status_run = ''  # the bag's run: live statuses of others do not pace the replay
        self.foreign_statuses = 0
        if self.rate == 0 and self.lockstep_topic in info:
            self._barriers, self._status_run = cpi_status_marks(self._source, self.lockstep_topic)
            chosen = [t for t in chosen if t != self.lockstep_topic]
            # the graph's CpiStatus (type, reader QoS), under the lockstep topic's name (remapped)
            self.subscription(
                topics.CPI_STATUS, self._on_status, name=remaps.get(self.lockstep_topic, self.lockstep_topic)
            )
        self.outs: dict[str, _Out] = {}
        self._reencoders: dict[tuple[str, str], Reencoder | None] = {}  # by (type, recorded schema)
        known = known_topics()
        for topic in chosen:
            fallback = profile(known[topic].qos('writer')) if topic in known else None
            qos = qos_from_metadata(info[topic]['metadata'], fallback)
            name = remaps.get(topic, topic)
            pub: Publisher = self.create_publisher(msg_class(info[topic]['msg_type']), name, qos)
            self.outs[topic] = _Out(topic, pub.topic_name, pub, qos.reliability == QoSReliabilityPolicy.RELIABLE)
            self.outs[topic].convert = self._reencoder(info[topic])
        self.wait_for = [remaps.get(t, t) for t in params.wait_for if t]
        self.ready_nodes = {n.rsplit('/', 1)[-1] for n in params.ready_nodes if n}
        self._ready_seen: set[str] = set()
        if self.ready_nodes:
            self.subscription(topics.READY, lambda m: self._ready_seen.add(m.data.rsplit('/', 1)[-1]))
        self.get_logger().info(
            f'playing {len(self.outs)} topics of {self.bag} at rate '
            + (
                f'{self.rate:g}'
                if self.rate > 0
                else f'max (lockstep on {len(self._barriers)} CpiStatus marks)'
                if self._barriers
                else 'max'
            )
            + (', looping' if self.loop else '')
        )

    def _reencoder(self, topic_info: dict) -> Reencoder | None:
        """A Reencoder if the topic's recorded schema differs from the installed definition."""
        msg_type, schema = topic_info['msg_type'], topic_info.get('schema', '')
        if not schema or not msg_type.startswith('maisac_msgs/'):
            return None
        key = (msg_type, schema)
        cache = self._reencoders
        if key not in cache:
            conv = Reencoder(msg_type, schema)
            cache[key] = conv if conv.needed else None
            if conv.needed:
                self.get_logger().info(f'recorded with other message definitions, re-encoded: {conv.describe()}')
        return cache[key]

    # --- waiting --------------------------------------------------------------------------

    def wait_for_subscribers(self) -> bool:
        """True when the subscriber condition holds, False on timeout (or nothing to wait for)."""
        if self.wait_timeout_s <= 0 or not self.outs or (self.min_subscribers <= 0 and not self.ready_nodes):
            return True
        by_name = {o.name: o for o in self.outs.values()}
        targets = [by_name[t] for t in self.wait_for if t in by_name]
        missing = [t for t in self.wait_for if t not in by_name]
        if missing:
            self.get_logger().warning(f'wait_for topics not played: {missing}')
        started = time.monotonic()
        deadline = started + self.wait_timeout_s
        said = False
        while self.running:
            counts = [o.publisher.get_subscription_count() for o in (targets or self.outs.values())]
            ok = (
                all(c >= self.min_subscribers for c in counts)
                if targets
                else any(c >= self.min_subscribers for c in counts)
            )
            ok = ok and self.ready_nodes <= self._ready_seen
            if ok:
                time.sleep(self.settle_s)
                return True
            if not said and time.monotonic() - started >= WAIT_NOTE_AFTER_S:
                said = True
                self.get_logger().warning(self.waiting_note(targets))
            if time.monotonic() > deadline:
                missing = sorted(self.ready_nodes - self._ready_seen)
                self.get_logger().warning(
                    f'subscribers/ready nodes missing after {self.wait_timeout_s:g} s'
                    + (f' (not ready: {missing})' if missing else '')
                    + '; starting anyway'
                )
                return False
            if self.ready_nodes:
                self.spin_once(timeout_sec=0.02)
            else:
                time.sleep(0.02)
        return False

    def waiting_note(self, targets: Sequence[_Out]) -> str:
        """The one line that says what the player waits for, and how long at most."""
        if targets:
            what = f'{self.min_subscribers} subscriber(s) on each of {", ".join(o.name for o in targets)}'
        elif self.min_subscribers > 0:
            what = f'a subscriber of any of the {len(self.outs)} played topics'
        else:
            what = ''
        if self.ready_nodes:
            nodes = f'the ready announcement of {", ".join(sorted(self.ready_nodes))}'
            what = f'{what} and {nodes}' if what else nodes
        return (
            f'waiting up to {self.wait_timeout_s:g} s for {what} before playing, then playing anyway '
            '(wait_timeout_s; maisac replay --wait-timeout S, 0 = play at once)'
        )

    # --- playing --------------------------------------------------------------------------

    def _messages(self) -> Iterator[BagMessage]:
        yield from read_bag(self._source)

    def run(self) -> int:
        """`run_node`'s body: play the bag (and loop if asked), then return 0."""
        self.play()
        return 0

    def play(self) -> dict[str, int]:
        """Publish until the bag ends (or forever with loop); returns published counts."""
        self.wait_for_subscribers()
        passes = 0
        while self.running:
            self._play_once()
            passes += 1
            if not self.loop:
                break
        self._drain()
        counts = {o.topic: o.published for o in self.outs.values()}
        self.get_logger().info(f'published {sum(counts.values())} messages in {passes} pass(es)')
        if self.foreign_statuses:
            self.get_logger().warning(
                f"ignored {self.foreign_statuses} live CpiStatus of other runs than the bag's ({self._status_run!r})"
            )
        return counts

    def _on_status(self, msg: Any) -> None:
        """A live CpiStatus: counts for CPI k if it is of the bag's run (the nodes fed by the replay
        join it; another run on the domain reports CPIs of its own)."""
        if msg.run_id != self._status_run:
            self.foreign_statuses += 1
            return
        self._live[int(msg.cpi)] = self._live.get(int(msg.cpi), 0) + 1

    def _await_cpi(self, cpi: int) -> None:
        """Spin until `lockstep_count` live CpiStatus for `cpi` came, or give up lockstep."""
        deadline = time.monotonic() + self.lockstep_timeout_s
        while self.running and self._live.get(cpi, 0) < self.lockstep_count:
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f'no live CpiStatus for CPI {cpi} within {self.lockstep_timeout_s:g} s: '
                    'lockstep off, playing the rest flat out'
                )
                self._barriers = []
                return
            self.spin_once(timeout_sec=0.01)

    def _play_once(self) -> None:
        t0_bag = None
        t0_wall = time.monotonic()
        self._live.clear()
        barriers = list(self._barriers)
        b = 0
        for m in self._messages():
            if not self.running:
                return
            out = self.outs.get(m.topic)
            if out is None:
                continue
            while self._barriers and b < len(barriers) and m.log_time_ns > barriers[b][0]:
                self._await_cpi(barriers[b][1])
                b += 1
            if self.rate > 0:
                if t0_bag is None:
                    t0_bag = m.log_time_ns
                    t0_wall = time.monotonic()
                due = t0_wall + (m.log_time_ns - t0_bag) * 1e-9 / self.rate
                # in short sleeps: a stop (Ctrl-C, SIGTERM) between slow-rate messages is seen at once
                while self.running and (delay := due - time.monotonic()) > 0:
                    time.sleep(min(delay, 0.05))
                if not self.running:
                    return
            out.publisher.publish(m.data if out.convert is None else out.convert(m.data))
            out.published += 1

    def _drain(self, timeout_s: float = 5.0) -> None:
        """Wait until every reliable topic's messages are acknowledged (bounded)."""
        for out in self.outs.values():
            if out.reliable and out.published:
                out.publisher.wait_for_all_acked(Duration(seconds=timeout_s))


def main(argv: list[str] | None = None) -> int:
    return run_node(PlayerNode, argv, 'player')


if __name__ == '__main__':
    sys.exit(main())
