"""`maisac bag info` and `maisac topic list | echo | hz`: the everyday inspection verbs of the
``ros2`` CLI, which this project's venv does not have.

* ``bag info BAG``  topics, types, message counts, duration, start / end, compression, chunks,
  size (``ros2 bag info``); no rclpy; an unfinalised bag is scanned and the hint to
  ``maisac recover`` it given.
* ``topic list``  the topics of the running graph (this ROS_DOMAIN_ID, LOCALHOST discovery) with
  their types and publisher / subscriber counts.
* ``topic echo TOPIC``  its messages as YAML-like text (``--once``, ``--count N``).
* ``topic hz TOPIC``  its rate and the min / max / std of the period over a window.

The topic verbs run in this process with the project's ROS environment
(`maisac_ros.graph.environment.apply_ros_environment`): ROS_DOMAIN_ID as exported, LOCALHOST
discovery.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from maisac_ros.commands.options import (
    existing_bag,
    integer,
    non_negative_int,
    output_file,
    positive_float,
    positive_int,
    shown,
)
from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.atomic import write_json_atomic

#: How often `topic hz` prints its line [s] (as ros2 topic hz).
HZ_PRINT_PERIOD_S = 1.0

#: `topic echo` / `topic hz`: after this long without a message, one line says they wait [s].
WAITING_NOTE_AFTER_S = 1.0

#: `topic hz --window`: at least 2 messages (one period).
window_size = integer(2)


def register(sub: argparse._SubParsersAction) -> None:
    bag = sub.add_parser('bag', help='inspect a recorded bag (bag info)')
    verbs = bag.add_subparsers(dest='verb', required=True, metavar='VERB')
    p = verbs.add_parser('info', help='topics, types, counts, duration, compression, chunks (like ros2 bag info)')
    p.add_argument('bag', type=existing_bag, metavar='BAG', help='an MCAP file or a rosbag2 bag folder')
    p.add_argument('--json', type=output_file('.json'), metavar='OUT.json', help='also write the figures as JSON')
    p.set_defaults(func=cmd_bag_info)

    topic = sub.add_parser('topic', help='inspect the running graph (topic list | echo | hz)')
    verbs = topic.add_subparsers(dest='verb', required=True, metavar='VERB')
    p = verbs.add_parser('list', help='topics with types and publisher / subscriber counts')
    p.add_argument(
        '--wait', type=positive_float, default=2.0, metavar='S', help='discovery time before listing [s] (default 2)'
    )
    p.set_defaults(func=cmd_topic_list, starts_ros=True)

    p = verbs.add_parser('echo', help='print the messages of a topic as text')
    p.add_argument('topic', metavar='TOPIC')
    p.add_argument('--once', action='store_true', help='print one message and exit')
    p.add_argument('--count', type=positive_int, metavar='N', help='print N messages and exit')
    p.add_argument(
        '--max-items',
        type=non_negative_int,
        default=8,
        metavar='N',
        help='items shown per array (default 8; the length is given)',
    )
    p.add_argument(
        '--timeout', type=positive_float, metavar='S', help='exit 1 if no message came within S seconds (default: wait)'
    )
    p.set_defaults(func=cmd_topic_echo, starts_ros=True)

    p = verbs.add_parser('hz', help='message rate of a topic, min / max / std of the period')
    p.add_argument('topic', metavar='TOPIC')
    p.add_argument(
        '--window', type=window_size, default=10000, metavar='N', help='messages in the window (default 10000)'
    )
    p.add_argument('--duration', type=positive_float, metavar='S', help='stop after S seconds (default: Ctrl-C)')
    p.add_argument(
        '--timeout', type=positive_float, metavar='S', help='exit 1 if no message came within S seconds (default: wait)'
    )
    p.set_defaults(func=cmd_topic_hz, starts_ros=True)


# ------------------------------------------------------------------------------------ bag info
def cmd_bag_info(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from maisac_ros.storage.bag_info import bag_info, format_bag_info

    info = bag_info(args.bag)
    print(format_bag_info(info, shown(args.bag)))
    if args.json:
        write_json_atomic(args.json, {**asdict(info), 'duration_s': info.duration_s})
        print(f'wrote {shown(args.json)}')
    return 0


# ------------------------------------------------------------------------------------ topics
def topic_name(text: str) -> str:
    """``/maisac/pulse`` (a name without the leading slash is taken from the root)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name

    name = text if text.startswith('/') else '/' + text
    try:
        validate_full_topic_name(name)
    except InvalidTopicNameException as exc:
        raise MaisacInputError('TOPIC', 'a valid ROS topic name, e.g. /maisac/pulse', f'{text}: {exc}') from None
    return name


@contextmanager
def ros_node(name: str) -> Iterator[Any]:
    """rclpy in this process with the project's ROS environment, and one node; Ctrl-C ends it."""
    from maisac_ros.graph.environment import apply_ros_environment

    apply_ros_environment()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    with rclpy.init(args=['maisac-topic'], signal_handler_options=SignalHandlerOptions.NO):
        node = rclpy.create_node(f'{name}_{os.getpid()}', start_parameter_services=False)
        try:
            yield node
        finally:
            node.destroy_node()


def _spin_until(node: Any, done: Callable[[], bool], timeout_s: float | None, period_s: float = 0.05) -> bool:
    """Spin ``node`` until ``done()`` or ``timeout_s``; True if done."""
    import rclpy

    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while not done():
        if deadline is not None and time.monotonic() >= deadline:
            return False
        rclpy.spin_once(node, timeout_sec=period_s)
    return True


def _domain() -> str:
    return os.environ.get('ROS_DOMAIN_ID', '0')


def cmd_topic_list(args: argparse.Namespace) -> int:
    from maisac_ros.ros.introspection import graph_topics

    with ros_node('maisac_topic_list') as node:
        _spin_until(node, lambda: False, args.wait)
        entries = graph_topics(node)
    if not entries:
        print(f'no topics on ROS_DOMAIN_ID={_domain()} (is a graph running on this domain?)', file=sys.stderr)
        return 1
    width = max(len(e.topic) for e in entries)
    type_width = max(len(', '.join(e.types)) for e in entries)
    for e in entries:
        pubs = f'{e.publishers} publisher' + 's' * (e.publishers != 1)
        subs = f'{e.subscribers} subscriber' + 's' * (e.subscribers != 1)
        print(f'{e.topic:<{width}}  {", ".join(e.types):<{type_width}}  {pubs}, {subs}')
    return 0


def waiting_note(verb: str, topic: str, publishers: int, timeout_s: float | None) -> str:
    """The one line `topic echo` / `topic hz` print while nothing has come yet."""
    who = 'no publisher yet' if publishers == 0 else f'{publishers} publisher(s), no message yet'
    end = f'giving up after {timeout_s:g} s' if timeout_s is not None else '--timeout S gives up, Ctrl-C stops'
    return f'maisac topic {verb}: waiting for messages on {topic} ({who} on ROS_DOMAIN_ID={_domain()}); {end}'


def _wait_for_type(node: Any, topic: str, timeout_s: float | None, verb: str) -> tuple[str | None, bool]:
    """The topic's type: from the graph's catalogue, else from its discovered publishers (after
    `WAITING_NOTE_AFTER_S` without one, the waiting line on stderr); and whether it was printed."""
    from maisac_ros.graph.description import known_topics

    known = known_topics().get(topic)
    if known is not None:
        return known.msg_type, False
    found: list[str] = []

    def discovered() -> bool:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                found.append(types[0])
                return True
        return False

    first = WAITING_NOTE_AFTER_S if timeout_s is None else min(WAITING_NOTE_AFTER_S, timeout_s)
    if _spin_until(node, discovered, first):
        return found[0], False
    noted = timeout_s is None or timeout_s > first
    if noted:
        print(waiting_note(verb, topic, 0, timeout_s), file=sys.stderr, flush=True)
        _spin_until(node, discovered, None if timeout_s is None else timeout_s - first)
    return (found[0] if found else None), noted


def _topic_class(node: Any, topic: str, timeout_s: float | None, verb: str) -> tuple[Any, bool]:
    """The message class of ``topic`` (`_wait_for_type`), or None after saying on stderr that no
    publisher came within ``timeout_s``; a type not installed here is a MaisacInputError. And
    whether the waiting line was printed."""
    from maisac_ros.ros.convert import msg_class

    msg_type, noted = _wait_for_type(node, topic, timeout_s, verb)
    if msg_type is None:
        print(
            f'maisac topic {verb}: no publisher of {topic} within {timeout_s:g} s (ROS_DOMAIN_ID={_domain()})',
            file=sys.stderr,
        )
        return None, noted
    try:
        return msg_class(msg_type), noted
    except (ImportError, AttributeError, ValueError):
        raise MaisacInputError('TOPIC', 'a topic of a message type installed here', f'{topic}: {msg_type}') from None


def _subscription_qos(node: Any, topic: str, settle_s: float = 1.0) -> Any:
    """Match the publishers' QoS (waiting up to ``settle_s`` for one), else what the graph's table
    says its writers offer."""
    from maisac_ros.graph.description import known_topics
    from maisac_ros.ros.introspection import echo_qos
    from maisac_ros.ros.qos import profile, subscription_qos

    if _spin_until(node, lambda: node.count_publishers(topic) > 0, settle_s):
        return echo_qos(node, topic)
    known = known_topics().get(topic)
    return subscription_qos(None, profile(known.qos('writer')) if known else None)


def cmd_topic_echo(args: argparse.Namespace) -> int:
    from maisac_ros.ros.introspection import message_text

    topic = topic_name(args.topic)
    if args.once and args.count is not None and args.count != 1:
        raise MaisacInputError('--once', 'left out with --count N (it means --count 1)', args.count)
    wanted = 1 if args.once else args.count
    with ros_node('maisac_topic_echo') as node:
        cls, noted = _topic_class(node, topic, args.timeout, 'echo')
        if cls is None:
            return 1
        received: list[int] = []

        def on_message(msg: Any) -> None:
            if wanted is not None and len(received) >= wanted:
                return
            received.append(1)
            print(message_text(msg, args.max_items))
            print('---', flush=True)

        node.create_subscription(cls, topic, on_message, _subscription_qos(node, topic))
        started = time.monotonic()
        try:
            while wanted is None or len(received) < wanted:
                if not received and not noted and time.monotonic() - started >= WAITING_NOTE_AFTER_S:
                    print(waiting_note('echo', topic, node.count_publishers(topic), args.timeout), file=sys.stderr)
                    noted = True
                timeout = None if args.timeout is None else args.timeout - (time.monotonic() - started)
                if timeout is not None and timeout <= 0 and not received:
                    print(
                        f'maisac topic echo: no message on {topic} within {args.timeout:g} s '
                        f'(ROS_DOMAIN_ID={_domain()})',
                        file=sys.stderr,
                    )
                    return 1
                _spin_until(node, lambda: wanted is not None and len(received) >= wanted, 0.2)
        except KeyboardInterrupt:
            return 0
    return 0


def cmd_topic_hz(args: argparse.Namespace) -> int:
    """The rate line every `HZ_PRINT_PERIOD_S` while messages come; one waiting line before the
    first; one line when the stream stops (`RateMeter.stopped`: the rate over its messages, not
    the silence), then nothing until it starts again."""
    from maisac_ros.ros.introspection import RateMeter, format_rate

    topic = topic_name(args.topic)
    meter = RateMeter(args.window)
    limit = args.timeout if args.timeout is not None else args.duration
    with ros_node('maisac_topic_hz') as node:
        cls, noted = _topic_class(node, topic, limit, 'hz')
        if cls is None:
            return 1
        node.create_subscription(
            cls, topic, lambda _: meter.add(time.monotonic()), _subscription_qos(node, topic), raw=True
        )
        started = time.monotonic()
        last_print = started
        stopped_streams = 0  # streams whose stop was reported
        try:
            while args.duration is None or time.monotonic() - started < args.duration:
                _spin_until(node, lambda: False, 0.1, period_s=0.02)
                now = time.monotonic()
                if meter.total == 0:
                    if args.timeout is not None and now - started >= args.timeout:
                        print(
                            f'maisac topic hz: no message on {topic} within {args.timeout:g} s '
                            f'(ROS_DOMAIN_ID={_domain()})',
                            file=sys.stderr,
                        )
                        return 1
                    if not noted and now - started >= WAITING_NOTE_AFTER_S:
                        print(waiting_note('hz', topic, node.count_publishers(topic), args.timeout), file=sys.stderr)
                        noted = True
                    continue
                if meter.stopped(now):
                    if stopped_streams < meter.streams:
                        stopped_streams = meter.streams
                        print(stopped_line(meter, topic, now), flush=True)
                    continue
                if now - last_print >= HZ_PRINT_PERIOD_S:
                    last_print = now
                    print(format_rate(meter.stats(), topic), flush=True)
        except KeyboardInterrupt:
            pass
    stats = meter.stats()
    if meter.total == 0:
        print(f'maisac topic hz: no message on {topic} (ROS_DOMAIN_ID={_domain()})', file=sys.stderr)
        return 1
    print(format_rate(stats, topic), flush=True)
    return 0 if stats is not None else 1


def stopped_line(meter: Any, topic: str, now: float) -> str:
    """``TOPIC: no message for 6.2 s: the stream stopped; over its N messages: <rate line>``."""
    from maisac_ros.ros.introspection import format_rate

    stats = meter.stats()
    over = format_rate(stats, topic).removeprefix(f'{topic}: ') if stats else 'a single message'
    return f'{topic}: no message for {meter.silent_s(now):.1f} s: the stream stopped; over its messages: {over}'
