"""The Foxglove live view without rclpy: the channels the `foxglove_bridge` node serves (every
topic the graph knows, its CDR as it is on the wire, its ``ros2msg`` schema), the check that its
port is free, and the layout file the project ships (``config/foxglove/maisac_layout.json``).

The bridge forwards each message's CDR bytes unchanged on a channel with message encoding
``cdr`` and schema encoding ``ros2msg`` (the schema text rosbag2 writes into an MCAP bag:
`maisac_ros.wire.definitions.ros2msg_schema_text`, so the definitions are those of
``msg_defs/`` and of the installed wheels' ``share/``), which is what Foxglove's own ROS 2 bridge
serves and what its panels decode. The server is the official ``foxglove-sdk`` (the node imports
it; nothing here does).
"""

from __future__ import annotations

import errno
import json
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.description import TopicSpec
from maisac_ros.resources import require_shipped_config
from maisac_ros.wire.definitions import ros2msg_schema_text

__all__ = [
    'DEFAULT_HOST',
    'DEFAULT_PORT',
    'MESSAGE_ENCODING',
    'SCHEMA_ENCODING',
    'ChannelSpec',
    'bridge_channel',
    'bridge_channels',
    'check_port_free',
    'layout_path',
    'layout_topics',
]

#: Foxglove's own default port (its app's "Open connection" dialog proposes ws://localhost:8765).
DEFAULT_PORT = 8765
#: This host only: nothing of a run is served to the network unless the user asks
#: (``-p foxglove_bridge.host:=0.0.0.0``).
DEFAULT_HOST = '127.0.0.1'
MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'


@dataclass(frozen=True)
class ChannelSpec:
    """One channel of the bridge: a topic, its ROS type as the schema name (``pkg/msg/Type``), the
    ``ros2msg`` schema text, and whether its writers latch (transient-local: the bridge keeps the
    last message and sends it again when a client subscribes, as a late-joining ROS reader gets it)."""

    topic: str
    schema_name: str
    schema_text: str
    latched: bool = False


@cache
def _schema_text(msg_type: str) -> str:
    return ros2msg_schema_text(msg_type)


def bridge_channel(topic: str, msg_type: str, latched: bool = False) -> ChannelSpec:
    """The channel of one topic of type ``msg_type`` (``pkg/msg/Type``); MaisacInputError if its
    ``.msg`` file is not found (`maisac_ros.wire.definitions.find_msg_file`)."""
    return ChannelSpec(topic, msg_type, _schema_text(msg_type), latched)


def bridge_channels(known: Mapping[str, TopicSpec], prefix: str = '/maisac') -> list[ChannelSpec]:
    """The channels of every topic of ``known`` (`maisac_ros.graph.description.known_topics`)
    under ``prefix`` ('/' = all), sorted by topic."""
    prefix = prefix.rstrip('/') or '/'
    return [
        bridge_channel(topic, spec.msg_type, spec.qos('writer').latched)
        for topic, spec in sorted(known.items())
        if prefix == '/' or topic.startswith(prefix + '/')
    ]


def check_port_free(port: int, host: str = DEFAULT_HOST, field: str = '--foxglove') -> None:
    """MaisacInputError naming ``field`` if a TCP server cannot listen on ``host:port`` because
    something already does (another ``--foxglove``, a Foxglove bridge); checked before the graph
    starts. SO_REUSEADDR as the server sets it: a port held only by closed connections of an
    earlier server (TIME_WAIT) is free, one with a listener is not."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
            sock.listen(1)
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                raise MaisacInputError(
                    field,
                    f'a free TCP port: port {port} is in use on {host} (another --foxglove or Foxglove bridge?); '
                    'give another port',
                    port,
                ) from None
            raise MaisacInputError(
                field, f'a TCP port this host can listen on ({host}: {err.strerror})', port
            ) from None


def layout_path() -> Path:
    """The Foxglove layout the project ships: ``config/foxglove/maisac_layout.json`` of the
    checkout, else of the installed share directory."""
    return require_shipped_config('foxglove/maisac_layout.json')


def layout_topics(layout: Mapping | None = None) -> list[str]:
    """Every topic a Foxglove layout's panels name (Image panels' ``imageTopic``, Plot panels'
    ``paths`` up to the first ``.``, the 3D panels' ``topics``), sorted; default: the shipped
    layout."""
    data = json.loads(layout_path().read_text()) if layout is None else layout
    found: set[str] = set()
    for config in (data.get('configById') or {}).values():
        if not isinstance(config, dict):
            continue
        image = config.get('imageMode', {}).get('imageTopic') or config.get('cameraTopic')
        if image:
            found.add(image)
        for path in config.get('paths') or ():
            value = path.get('value', '') if isinstance(path, dict) else ''
            if value.startswith('/'):
                found.add(value.split('.', 1)[0])
        for topic, settings in (config.get('topics') or {}).items():
            if isinstance(settings, dict) and settings.get('visible', True):
                found.add(topic)
    return sorted(found)
