"""Bags recorded before the layout change (tests/data/bag_before_layout.mcap, the nodes of main at
50b1d19) and before the messages carried a run id (tests/data/bag_before_run_id.mcap, main at
95bfb68) replay into today's nodes.

* `wire.reencode.Reencoder`: every message of the old bag, re-encoded for the installed
  definitions, is read by rclpy as the installed type with every field equal to
  mcap-ros2-support's decoding of the old bytes with the bag's own schema, and run_id ''; a
  schema equal to the installed one passes through; a field whose type changed is refused.
* The player re-encodes the old bag's Eve and BS inputs; fresh, unbound eve_detector and
  bs_sensing nodes join run '' and decide CPI by CPI as the nodes that recorded the bag did.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root
from maisac_ros.ros.convert import msg_class
from maisac_ros.storage.reader import bag_topics, decode_bag, read_bag
from maisac_ros.wire.definitions import MsgDefinitions, ros2msg_schema_text
from maisac_ros.wire.reencode import Reencoder

OLD_BAGS = [project_root() / 'tests' / 'data' / name for name in ('bag_before_layout.mcap', 'bag_before_run_id.mcap')]
N_CPIS = 3
old_bags = pytest.mark.parametrize('old_bag', OLD_BAGS, ids=lambda p: p.stem)
STARTS_NODES = (
    'starts nodes and a player as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


def _assert_fields_equal(old, new, defs: MsgDefinitions, msg_type: str, path: str = '') -> None:
    """Every field of the old message (bag schema) equals the new message's; returns nothing."""
    for f in defs.get(msg_type).fields:
        a, b = getattr(old, f.name), getattr(new, f.name)
        where = f'{msg_type}.{path}{f.name}'
        if f.is_message:
            if f.array is None:
                _assert_fields_equal(a, b, defs, f.type, f'{path}{f.name}.')
            else:
                assert len(a) == len(b), where
                for i, (x, y) in enumerate(zip(a, b, strict=True)):
                    _assert_fields_equal(x, y, defs, f.type, f'{path}{f.name}[{i}].')
        elif f.array is not None and f.type != 'string':
            assert np.array_equal(np.asarray(a), np.asarray(b)), where
        else:
            assert a == b, where


@old_bags
def test_every_old_message_reencodes_to_rclpys_bytes_with_an_empty_run_id(old_bag):
    info = bag_topics(old_bag)
    decoded = {m.log_time_ns: m.data for m in decode_bag(old_bag)}  # with the bag's schemas
    converters: dict[str, Reencoder] = {}
    seen: dict[str, int] = {}
    for m in read_bag(old_bag):
        if not m.msg_type.startswith('maisac_msgs/'):
            continue
        conv = converters.setdefault(m.msg_type, Reencoder(m.msg_type, info[m.topic]['schema']))
        assert conv.needed and 'run_id' in conv.added and not conv.removed
        new_bytes = conv(m.data)
        new = deserialize_message(new_bytes, msg_class(m.msg_type))  # rclpy reads it as the installed type
        assert new.run_id == '' and getattr(new, 'foreign_messages', 0) == 0
        if m.msg_type.endswith('/Pulse'):
            assert new.state.run_id == ''
        _assert_fields_equal(decoded[m.log_time_ns], new, conv.source.definitions, m.msg_type)
        seen[m.msg_type] = seen.get(m.msg_type, 0) + 1
    assert seen['maisac_msgs/msg/Pulse'] == 48 and seen['maisac_msgs/msg/CpiStatus'] == 12
    assert len(seen) == 10  # every maisac type the graph publishes
    assert converters['maisac_msgs/msg/Pulse'].added == ['run_id', 'state.run_id']
    assert converters['maisac_msgs/msg/CpiStatus'].added == ['run_id', 'foreign_messages', 'design_held']
    old_status = next(m.data for m in read_bag(old_bag) if m.msg_type.endswith('/CpiStatus'))
    status = deserialize_message(
        converters['maisac_msgs/msg/CpiStatus'](old_status), msg_class('maisac_msgs/msg/CpiStatus')
    )
    assert not status.design_held  # an old status: its CPI had no held design


def test_a_bag_of_the_installed_definitions_passes_as_recorded():
    text = ros2msg_schema_text('maisac_msgs/msg/Observation')
    conv = Reencoder('maisac_msgs/msg/Observation', text)
    assert not conv.needed and conv(b'\x00\x01\x00\x00anything') == b'\x00\x01\x00\x00anything'


def test_a_field_whose_type_changed_is_refused():
    text = ros2msg_schema_text('maisac_msgs/msg/LinkReport').replace('uint32 cpi', 'float64 cpi')
    with pytest.raises(MaisacInputError, match=r'cpi is float64 in the bag, uint32 installed'):
        Reencoder('maisac_msgs/msg/LinkReport', text)


def _detections(messages) -> dict[tuple[str, str], dict[int, tuple]]:
    out: dict[tuple[str, str], dict[int, tuple]] = {}
    for m in messages:
        out.setdefault((m.observer, m.detector), {})[m.cpi] = (
            m.outcome,
            m.delay_index,
            m.doppler_index,
            m.threshold,
            m.peak,
            list(m.detected_cells),
        )
    return out


@pytest.mark.timing_sensitive(reason=STARTS_NODES)
@old_bags
def test_an_old_bag_replays_into_todays_nodes(old_bag, ros_env, rclpy_context, tmp_path):
    import os

    import rclpy
    from maisac_msgs.msg import Detection
    from rclpy.executors import SingleThreadedExecutor

    from maisac_ros.ros.qos import REPORT_QOS

    live = _detections(m.data for m in decode_bag(old_bag) if m.msg_type.endswith('/Detection'))
    assert sorted(live) == [('bs', 'paper'), ('eve', 'paper')]
    rp = f'/old{os.getpid()}'  # topics of the test's own: nothing else on the domain reaches these nodes
    inputs = ('/maisac/obs/eve', '/maisac/obs/bs', '/maisac/probing_reference', '/maisac/cpi_status', '/maisac/ready')
    isolate = [a for t in inputs for a in ('-r', f'{t}:={rp}{t}')]
    node = rclpy.create_node('old_bag_check', context=rclpy_context)
    got: list = []
    node.create_subscription(Detection, f'{rp}/eve/detection', got.append, REPORT_QOS)
    node.create_subscription(Detection, f'{rp}/bs/detection', got.append, REPORT_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    procs, logs = [], []

    def start(name: str, args: list[str]) -> subprocess.Popen:
        log = open(tmp_path / f'{name}.log', 'w')
        logs.append(log)
        proc = subprocess.Popen(
            [sys.executable, '-m', *args],
            env=ros_env,
            cwd=str(project_root()),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        procs.append(proc)
        return proc

    try:
        # today's nodes, unbound (run_id ''): they join the run of the first message, the bag's ''
        start(
            'eve',
            [
                'maisac_ros.nodes.eve_detector',
                '--ros-args',
                '-r',
                '__node:=old_eve',
                *isolate,
                '-r',
                f'/maisac/eve/paper/detection:={rp}/eve/detection',
            ],
        )
        start(
            'bs',
            [
                'maisac_ros.nodes.bs_sensing',
                '--ros-args',
                '-r',
                '__node:=old_bs',
                *isolate,
                '-r',
                f'/maisac/bs/detection:={rp}/bs/detection',
            ],
        )
        player = start(
            'player',
            [
                'maisac_ros.nodes.player',
                '--ros-args',
                '-p',
                f'bag:={old_bag}',
                '-p',
                'rate:=0.0',
                '-p',
                'lockstep_count:=2',
                '-p',
                f'topics:={list(inputs[:4])}',
                '-p',
                'min_subscribers:=2',
                '-p',
                "wait_for:=['/maisac/obs/eve', '/maisac/probing_reference']",
                '-p',
                'wait_timeout_s:=30.0',
                '-p',
                "ready_nodes:=['old_eve', 'old_bs']",
                '-p',
                "remap:=['" + "', '".join(f'{t}:={rp}{t}' for t in inputs[:4]) + "']",
                '-r',
                f'/maisac/ready:={rp}/maisac/ready',
            ],
        )
        deadline = time.monotonic() + 90
        while len(got) < 2 * N_CPIS and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert player.wait(30) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
        for log in logs:
            log.close()
        executor.shutdown()
        node.destroy_node()
    text = '\n'.join(f'--- {f.name}\n' + f.read_text()[-2500:] for f in sorted(tmp_path.glob('*.log')))
    assert 'recorded with other message definitions, re-encoded: maisac_msgs/msg/Observation' in text, text
    assert "joined run ''" in (tmp_path / 'eve.log').read_text(), text
    assert 'lockstep on' in (tmp_path / 'player.log').read_text(), text
    assert all(m.run_id == '' for m in got)
    assert _detections(got) == live, text
