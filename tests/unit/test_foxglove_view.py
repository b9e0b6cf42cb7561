"""The Foxglove view's pure part (`maisac_ros.viz.foxglove`): the channels the bridge serves, the
port check, and the shipped layout (the live client's test: tests/ros/test_foxglove.py).

* every channel's ``ros2msg`` schema is complete: mcap-ros2-support (an independent parser)
  builds a decoder from it alone, and its fields are the .msg file's;
* a port with a listener is refused in one line naming the field and the port; a free one passes;
* the layout opens the maps (Image panels on the rgb8 maps), the scene (a 3D panel on the
  MarkerArray in frame "map") and the plots (Plot panels), naming only the standard topics fixed
  for the viz node.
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

#: The standard topics of the viz node, as fixed by the lead (issue 22); <label> = an Eve's label.
VIZ_TOPICS = {
    '/maisac/viz/bs/map_db': 'sensor_msgs/msg/Image',
    '/maisac/viz/bs/map_rgb': 'sensor_msgs/msg/Image',
    '/maisac/viz/eve/<label>/map_db': 'sensor_msgs/msg/Image',
    '/maisac/viz/eve/<label>/map_rgb': 'sensor_msgs/msg/Image',
    '/maisac/viz/scene': 'visualization_msgs/msg/MarkerArray',
    '/maisac/viz/dl_sinr_db': 'std_msgs/msg/Float64MultiArray',
    '/maisac/viz/ul_sinr_db': 'std_msgs/msg/Float64MultiArray',
    '/maisac/viz/psi_e': 'std_msgs/msg/Float64',
    '/maisac/viz/eve/<label>/decision': 'std_msgs/msg/Int32',
}


def _viz_name(topic: str) -> str | None:
    """The VIZ_TOPICS entry a topic is (an Eve's label replaced by <label>), or None."""
    name = re.sub(r'^/maisac/viz/eve/\w+/', '/maisac/viz/eve/<label>/', topic)
    return name if name in VIZ_TOPICS else None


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
    # topics the description may not know yet are served when found on the graph: their
    # definitions come from the installed wheels' share/ folders
    from maisac_ros.viz.foxglove import bridge_channel

    for topic, msg_type in VIZ_TOPICS.items():
        channel = bridge_channel(topic.replace('<label>', 'paper'), msg_type)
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
    assert {'/maisac/viz/dl_sinr_db', '/maisac/viz/ul_sinr_db', '/maisac/viz/psi_e'} <= plotted
    assert '/maisac/viz/eve/paper/decision' in plotted
    for topic in layout_topics(layout):
        assert _viz_name(topic) is not None, f'{topic}: not a standard viz topic'
    for topic in images:
        assert VIZ_TOPICS[_viz_name(topic)] == 'sensor_msgs/msg/Image'
    assert layout_topics() == layout_topics(layout)
