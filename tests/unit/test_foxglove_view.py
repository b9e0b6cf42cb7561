"""The Foxglove view's pure part (`maisac_ros.viz.foxglove`): the channels the bridge serves, the
port check, and the shipped layout (the live client's test: tests/ros/test_foxglove.py).

* every channel's ``ros2msg`` schema is complete: mcap-ros2-support (an independent parser)
  builds a decoder from it alone, and its fields are the .msg file's;
* a port with a listener is refused in one line naming the field and the port; a free one passes;
* the layout opens the maps (Image panels on the rgb8 maps), the scene (a 3D panel on the
  MarkerArray in frame "map") and the plots (Plot panels), naming only standard topics the viz
  node publishes (the graph's table, `known_topics`), with the types its panels draw.
"""

from __future__ import annotations

import json
import re
import socket

import pytest
from mcap_ros2._dynamic import generate_dynamic

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.description import known_topics
from maisac_ros.viz.foxglove import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    bridge_channels,
    check_port_free,
    layout_path,
    layout_topics,
)
from maisac_ros.wire.definitions import MsgDefinitions

#: The Eves of the default graph (config/emulator.yaml): the layout's Eve panels name these.
DEFAULT_EVES = ['paper', 'ca_cfar']


def test_every_known_topic_is_a_channel_with_a_complete_schema():
    known = known_topics(['paper', 'ca_cfar'])
    channels = bridge_channels(known)
    assert [c.topic for c in channels] == sorted(known)
    definitions = MsgDefinitions()
    for channel in channels:
        assert channel.schema_name == known[channel.topic].msg_type
        decoders = generate_dynamic(channel.schema_name, channel.schema_text)  # the schema alone
        assert channel.schema_name in decoders, channel.topic
        declared = [f.name for f in definitions.get(channel.schema_name).fields]
        for name in declared:
            assert re.search(rf'^\S+\s+{name}\b', channel.schema_text, re.M), (channel.topic, name)
    latched = {c.topic for c in channels if c.latched}
    assert latched == {'/maisac/design', '/maisac/probing_reference', '/maisac/ready'}  # transient-local writers


def test_the_standard_types_of_the_viz_topics_have_schemas():
    # topics the description may not know are served when found on the graph: their definitions
    # come from the installed wheels' share/ folders, found by the type alone
    from maisac_ros.viz.foxglove import bridge_channel

    viz = {t: spec.msg_type for t, spec in known_topics(DEFAULT_EVES).items() if t.startswith('/maisac/viz/')}
    assert {'sensor_msgs/msg/Image', 'visualization_msgs/msg/MarkerArray', 'std_msgs/msg/Int32'} <= set(viz.values())
    for topic, msg_type in viz.items():
        channel = bridge_channel(topic, msg_type)
        assert msg_type in generate_dynamic(msg_type, channel.schema_text)


def test_a_prefix_selects_the_channels():
    known = known_topics(['paper'])
    assert {c.topic for c in bridge_channels(known, '/maisac/eve')} == {
        t for t in known if t.startswith('/maisac/eve/')
    }
    assert len(bridge_channels(known, '/')) == len(known)


def test_a_port_in_use_is_refused_in_one_line():
    with socket.socket() as taken:
        taken.bind((DEFAULT_HOST, 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        with pytest.raises(MaisacInputError) as err:
            check_port_free(port)
        text = str(err.value)
        assert text.startswith('--foxglove: ') and f'port {port} is in use on 127.0.0.1' in text
        assert '\n' not in text
        with pytest.raises(MaisacInputError, match=r'^foxglove_bridge\.port: '):
            check_port_free(port, field='foxglove_bridge.port')
    check_port_free(port)  # closed: free again
    assert DEFAULT_PORT == 8765


def test_the_layout_opens_the_maps_the_scene_and_the_plots():
    layout = json.loads(layout_path().read_text())
    panels = layout['configById']
    kinds = {key: key.split('!', 1)[0] for key in panels}

    def leaves(node) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(panels), 'every panel placed once'
    images = [panels[k]['imageMode']['imageTopic'] for k, kind in kinds.items() if kind == 'Image']
    assert '/maisac/viz/bs/map_rgb' in images
    assert {'/maisac/viz/eve/paper/map_rgb', '/maisac/viz/eve/ca_cfar/map_rgb'} <= set(images)  # the default Eves
    scenes = [panels[k] for k, kind in kinds.items() if kind == '3D']
    assert len(scenes) == 1 and scenes[0]['followTf'] == 'map'
    assert scenes[0]['topics']['/maisac/viz/scene']['visible']
    plotted = {p['value'].split('.', 1)[0] for k, kind in kinds.items() if kind == 'Plot' for p in panels[k]['paths']}
    assert {'/maisac/viz/dl_sinr_db', '/maisac/viz/psi_e'} <= plotted
    assert '/maisac/viz/eve/paper/decision' in plotted
    known = known_topics(DEFAULT_EVES)
    for topic in layout_topics(layout):
        assert topic.startswith('/maisac/viz/') and topic in known, f'{topic}: not a topic the viz node publishes'
    for topic in images:
        assert known[topic].msg_type == 'sensor_msgs/msg/Image'
    assert known['/maisac/viz/scene'].msg_type == 'visualization_msgs/msg/MarkerArray'
    assert layout_topics() == layout_topics(layout)
