"""The viz node's messages on the wire: `wire.tree_writer.encode_tree` gives the bytes the layout
encoder (`wire.cdr.encode`) gives, and rclpy deserialises them into the standard types
(sensor_msgs/msg/Image, visualization_msgs/msg/MarkerArray, std_msgs) with the values put in."""

from __future__ import annotations

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import Float64, Float64MultiArray, Int32
from visualization_msgs.msg import MarkerArray

from maisac_ros.config import load_config
from maisac_ros.model.geometry import regions_for
from maisac_ros.viz import standard_topics as st
from maisac_ros.wire import cdr
from maisac_ros.wire.messages import installed
from maisac_ros.wire.tree_writer import encode_tree
from tests.helpers.markers import points_as_messages

CONFIG = load_config()
SC = CONFIG.scenario


def _scene() -> dict:
    rng = np.random.default_rng(7)
    frame = st.SceneFrame(
        stamp_s=3.25,
        target=SC.target_m,
        dl_users=SC.dl_users_m,
        ul_users=SC.ul_users_m,
        eve_grid=SC.eve_grid_m,
        eve=SC.eve_grid_m[0],
        tx=rng.normal(0, 0.05, (SC.n_pulses, SC.n_tx, 3)),
        rx=rng.normal(0, 0.05, (SC.n_pulses, SC.n_rx, 3)),
        regions=regions_for(0.5, CONFIG.geometry),
        decisions={'paper': 'dummy'},
    )
    return st.scene_markers(frame)


def test_tree_writer_gives_the_layout_encoders_bytes():
    defs = installed.definitions
    power = np.random.default_rng(1).exponential(size=(7, 7))
    image_db, image_rgb = st.map_images(power, SC, 1.5)
    for msg_type, value, as_layout in (
        (st.IMAGE_TYPE, image_db, image_db),
        (st.IMAGE_TYPE, image_rgb, image_rgb),
        (st.MARKER_ARRAY_TYPE, _scene(), points_as_messages(_scene())),
        ('std_msgs/msg/Float64MultiArray', st.float64_array([1.0, -3.5], 'dl_user'), None),
        ('std_msgs/msg/Float64', st.float64(9.3), None),
        ('std_msgs/msg/Int32', st.int32(-1), None),
    ):
        assert encode_tree(defs, msg_type, value) == cdr.encode(defs, msg_type, as_layout or value), msg_type


def test_rclpy_reads_them_as_the_standard_types():
    power = np.random.default_rng(2).exponential(size=(7, 7))
    image_db, image_rgb = st.map_images(power, SC, 1.5)
    msg = deserialize_message(st.encode(st.IMAGE_TYPE, image_db), Image)
    assert (msg.height, msg.width, msg.encoding, msg.step) == (7, 7, '32FC1', 28)
    assert msg.header.frame_id == 'map' and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert np.array_equal(np.frombuffer(bytes(msg.data), '<f4').reshape(7, 7), st.map_db(power))
    msg = deserialize_message(st.encode(st.IMAGE_TYPE, image_rgb), Image)
    assert msg.encoding == 'rgb8' and bytes(msg.data) == image_rgb['data'].tobytes()
    scene = _scene()
    msg = deserialize_message(st.encode(st.MARKER_ARRAY_TYPE, scene), MarkerArray)
    assert len(msg.markers) == len(scene['markers'])
    for got, want in zip(msg.markers, scene['markers'], strict=True):
        assert (got.ns, got.id, got.type, got.action) == (want['ns'], want['id'], want.get('type', 0), want['action'])
        assert got.header.frame_id == 'map'
        if 'points' in want:
            assert np.array_equal([[p.x, p.y, p.z] for p in got.points], want['points'])
        if 'pose' in want:
            assert got.pose.orientation.w == 1.0 and got.pose.position.x == want['pose']['position']['x']
        assert got.text == want.get('text', '')
    # and rclpy's own bytes of a typed message read back through the project's reader
    typed = Float64MultiArray(data=[4.0, 2.0])
    assert cdr.decode(installed.definitions, serialize_message(typed), 'std_msgs/msg/Float64MultiArray')[
        'data'
    ].tolist() == [4, 2]
    assert deserialize_message(st.encode('std_msgs/msg/Float64', st.float64(-2.5)), Float64).data == -2.5
    assert deserialize_message(st.encode('std_msgs/msg/Int32', st.int32(2)), Int32).data == 2
