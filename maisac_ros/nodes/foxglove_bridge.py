"""foxglove_bridge: the graph's topics, live, over the Foxglove WebSocket protocol (the official
``foxglove-sdk`` server), for the Foxglove app (``config/foxglove/maisac_layout.json``).

    foxglove_bridge --ros-args -p port:=8765 [-p host:=127.0.0.1] [-p run_id:=ID]

``maisac launch --foxglove [PORT]`` and ``maisac replay BAG --foxglove [PORT]`` start it. Every
topic the graph's description knows (`maisac_ros.graph.description.known_topics`: the fixed
topics, each detector's Eve outputs, and whatever is added there later) is subscribed at start
with raw subscriptions and served on a channel of its own (`maisac_ros.viz.foxglove`: message
encoding ``cdr``, schema encoding ``ros2msg``); other topics under ``prefix`` found on the graph
are added as they appear. Each message's CDR goes out as it came, with its reception time as the
log time. A latched topic's (the design's) last message is sent again when a client subscribes,
as a late-joining ROS reader would get it (to every client subscribed to it then).

With ``run_id`` set (``maisac launch`` sets the run's) another run's messages are not served
(counted, logged at exit), as in the recorder. The server binds ``host`` (``127.0.0.1``: this
host only); a port already in use is one line and exit status 2.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import foxglove  # the official SDK (PyPI foxglove-sdk)
from foxglove.websocket import ServerListener

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.description import known_topics
from maisac_ros.graph.params import Param
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.node import ParamNode, run_node
from maisac_ros.ros.qos import profile, subscription_qos
from maisac_ros.viz.foxglove import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    ChannelSpec,
    bridge_channel,
    bridge_channels,
)
from maisac_ros.wire.messages import run_id_reader

__all__ = ['PARAMS', 'FoxgloveBridgeNode', 'main']

PARAMS = (
    Param('port', DEFAULT_PORT, 'TCP port of the Foxglove WebSocket server', lo=1, hi=65535),
    Param('host', DEFAULT_HOST, "address the server binds ('127.0.0.1': this host only; '0.0.0.0': every interface)"),
    Param('run_id', '', "serve only this run's messages (maisac launch sets the run's); '' = every run"),
    Param('prefix', '/maisac', "namespace served ('/' = every topic)"),
    Param('discovery_period_s', 1.0, 'graph polling period for topics the description does not know [s]', lo=0.01),
)


class FoxgloveBridgeNode(ParamNode):
    """Raw subscriptions -> foxglove-sdk channels; see the module docstring."""

    def __init__(self, **kwargs: Any):
        super().__init__('foxglove_bridge', PARAMS, **kwargs)
        params = self.params
        self.prefix = params.prefix.rstrip('/') or '/'
        self._run = params.run_id.encode()
        self._channels: dict[str, Any] = {}  # topic -> foxglove.Channel
        self._subs: dict[str, Any] = {}
        self._latched: dict[str, bytes] = {}  # topic -> its last message, for a client that subscribes later
        self._lock = threading.Lock()
        self.forwarded = 0
        self.foreign: dict[str, int] = {}
        known = known_topics()
        for channel in bridge_channels(known, self.prefix):
            self._add(channel, profile(known[channel.topic].qos('writer')))
        try:  # subscribed first: once the port listens, every known topic is served
            self.server = foxglove.start_server(
                name='maisac_ros',
                host=params.host,
                port=params.port,
                server_listener=_Listener(self),
                supported_encodings=[MESSAGE_ENCODING],
            )
        except RuntimeError as err:  # FoxgloveError: Failed to bind port: Address already in use
            text = str(err)
            why = 'in use' if 'in use' in text else text
            raise self.invalid(
                'port', f'a free TCP port on {params.host}: port {params.port} is {why}', params.port
            ) from None
        self.create_timer(params.discovery_period_s, self._discover)
        self.get_logger().info(
            f'serving {len(self._channels)} topics at ws://{params.host}:{self.server.port} '
            '(Foxglove: Open connection -> Foxglove WebSocket)'
        )

    def _under_prefix(self, topic: str) -> bool:
        return self.prefix == '/' or topic.startswith(self.prefix + '/')

    def _add(self, spec: ChannelSpec, qos) -> None:
        schema = foxglove.Schema(name=spec.schema_name, encoding=SCHEMA_ENCODING, data=spec.schema_text.encode())
        channel = foxglove.Channel(spec.topic, schema=schema, message_encoding=MESSAGE_ENCODING)
        self._channels[spec.topic] = channel
        read_run = run_id_reader(spec.schema_name) if self._run else None
        log, now, run, latched, topic = channel.log, time.time_ns, self._run, spec.latched, spec.topic

        def on_message(data: bytes) -> None:
            if read_run is not None:
                found = read_run(data)
                if found and found != run:  # another run's ('' = an unbound node's: served)
                    self.foreign[topic] = self.foreign.get(topic, 0) + 1
                    return
            if latched:
                with self._lock:
                    self._latched[topic] = data
            log(data, log_time=now())
            self.forwarded += 1

        self._subs[spec.topic] = self.create_subscription(
            msg_class(spec.schema_name), spec.topic, on_message, qos, raw=True
        )

    def resend_latched(self, channel_id: int) -> None:
        """A client subscribed to ``channel_id``: send a latched topic's last message again."""
        with self._lock:
            for topic, channel in self._channels.items():
                if channel.id() == channel_id and topic in self._latched:
                    channel.log(self._latched[topic], log_time=time.time_ns())

    def _discover(self) -> None:
        """Serve topics under ``prefix`` that the description does not know, as they appear."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not types or not self._under_prefix(topic):
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue
            try:
                spec = bridge_channel(topic, types[0])
            except MaisacInputError:  # no .msg file for its type here: nothing to describe it with
                self.warn_throttled(topic, f'{topic}: not served (no .msg definition of {types[0]} found)', 3600.0)
                continue
            self._add(spec, subscription_qos(offered, None))
            self.get_logger().info(f'serving {topic} [{types[0]}]')

    def shutdown(self) -> None:
        self.server.stop()
        if self.foreign:
            print(
                f'foxglove_bridge: not served, of other runs: {", ".join(f"{t} {n}" for t, n in self.foreign.items())}',
                file=sys.stderr,
            )


class _Listener(ServerListener):
    """The server's callbacks: a subscription brings a latched topic's last message again."""

    def __init__(self, node: FoxgloveBridgeNode) -> None:
        self.node = node

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.node.resend_latched(channel.id)


def main(argv: list[str] | None = None) -> int:
    return run_node(FoxgloveBridgeNode, argv, 'foxglove_bridge')


if __name__ == '__main__':
    sys.exit(main())
