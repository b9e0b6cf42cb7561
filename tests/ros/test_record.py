"""recorder node: a run published over ROS is recorded exactly (counts and content), in rosbag2's
MCAP layout, finalised on SIGINT/SIGTERM; after SIGKILL the complete chunks are recovered and the
lost messages counted."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from maisac_ros.resources import project_root
from tests.helpers.synthetic_run import EVE_ACTUAL, synthetic_run

#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


SEP = '=' * 80


def same_cdr(received: bytes, sent: bytes) -> bool:
    """Equal CDR up to the zero padding Fast DDS appends to a 4-byte boundary on the wire."""
    pad = received[len(sent) :]
    return received[: len(sent)] == sent and len(pad) < 4 and not any(pad)


class Recorder:
    """The recorder node in a subprocess (own stdout/stderr files), always cleaned up."""

    def __init__(self, env, bag: Path, *params: str):
        self.bag = bag
        self.log = open(bag.with_suffix('.log'), 'w')
        args = [sys.executable, '-m', 'maisac_ros.nodes.recorder', '--ros-args', '-p', f'output_file:={bag}']
        for p in params:
            args += ['-p', p]
        self.proc = subprocess.Popen(args, env=env, cwd=str(project_root()), stdout=self.log, stderr=subprocess.STDOUT)

    def stop(self, sig=signal.SIGINT, timeout=20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        finally:
            self.close()

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()

    def output(self) -> str:
        return self.bag.with_suffix('.log').read_text()


class Publishers:
    """One publisher per topic with the recorder's idea of the project QoS for it."""

    def __init__(self, context, topics):
        import rclpy

        from maisac_ros.graph.description import known_topics
        from maisac_ros.ros.convert import msg_class
        from maisac_ros.ros.qos import REPORT_QOS, profile

        known = known_topics()
        self.node = rclpy.create_node('record_test_pub', context=context)
        self.pubs = {}
        for topic, msg_type in topics.items():
            qos = profile(known[topic].qos('writer')) if topic in known else REPORT_QOS
            self.pubs[topic] = self.node.create_publisher(msg_class(msg_type), topic, qos)

    def wait_matched(self, timeout=15.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                return
            time.sleep(0.05)
        missing = [t for t, p in self.pubs.items() if p.get_subscription_count() == 0]
        raise AssertionError(f'recorder did not subscribe to {missing}')

    def close(self):
        self.node.destroy_node()


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """A short seeded run (3 CPIs, the actual Eve only) as published CDR messages."""
    return synthetic_run(tmp_path_factory.mktemp('record_src') / 'src.mcap', n_cpi=3, eve_indices=[EVE_ACTUAL])


def _publish_run(run, context, pace_s=0.0):
    topics = {t: ty for t, ty, _ in run.published}
    pubs = Publishers(context, topics)
    try:
        pubs.wait_matched()
        for topic, _, cdr in run.published:
            pubs.pubs[topic].publish(cdr)
            if pace_s:
                time.sleep(pace_s)
        time.sleep(1.0)  # let the last messages arrive
    finally:
        pubs.close()


def _expected(run):
    out: dict[str, list[bytes]] = {}
    for topic, _, cdr in run.published:
        out.setdefault(topic, []).append(cdr)
    return out


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_record_exact_and_rosbag2_layout(ros_env, rclpy_context, run, tmp_path, sig):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message

    from maisac_ros.ros.convert import msg_class

    bag = tmp_path / 'rec.mcap'
    compression = 'zstd' if sig == signal.SIGINT else 'lz4'
    rec = Recorder(ros_env, bag, f'compression:={compression}', 'chunk_size:=32768')
    try:
        _publish_run(run, rclpy_context)
        assert rec.stop(sig) == 0, rec.output()
    finally:
        rec.close()
    expected = _expected(run)

    # decode with mcap-ros2-support: per topic exactly the published messages, in order
    got: dict[str, list[bytes]] = {}
    with open(bag, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append(message.data)
            assert message.log_time > 1.6e18 and message.publish_time > 1.6e18
            original = deserialize_message(message.data, msg_class(schema.name))
            if schema.name.endswith('/Observation'):
                assert decoded.cpi == original.cpi and decoded.pulse == original.pulse
                assert list(decoded.combined.re) == list(original.combined.re)
            if schema.name.endswith('/DDMap'):
                np.testing.assert_array_equal(decoded.power, original.power)
    assert {t: len(v) for t, v in got.items()} == {t: len(v) for t, v in expected.items()}
    types = {t: ty for t, ty, _ in run.published}
    for topic in expected:
        assert all(same_cdr(a, b) for a, b in zip(got[topic], expected[topic], strict=True)), topic
        cls = msg_class(types[topic])
        assert [deserialize_message(a, cls) for a in got[topic]] == [
            deserialize_message(b, cls) for b in expected[topic]
        ], topic

    # rosbag2's MCAP layout
    assert header.profile == 'ros2'
    assert summary.statistics.message_count == len(run.published)
    assert {c.compression for c in summary.chunk_indexes} == {compression}
    assert len(summary.chunk_indexes) >= 2
    schemas = {s.name: s for s in summary.schemas.values()}
    assert all(s.encoding == 'ros2msg' for s in schemas.values())
    obs = schemas['maisac_msgs/msg/Observation'].data.decode()
    for dep in ('maisac_msgs/ComplexArray', 'std_msgs/Header', 'builtin_interfaces/Time'):
        assert f'{SEP}\nMSG: {dep}\n' in obs
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
        assert len(qos) == 1 and qos[0]['reliability'] == 'reliable'
        want = 'transient_local' if ch.topic in ('/maisac/design', '/maisac/probing_reference') else 'volatile'
        assert qos[0]['durability'] == want, ch.topic

    # the report: received vs written per topic
    report = json.loads(Path(str(bag) + '.report.json').read_text())
    for topic, msgs in expected.items():
        assert report['topics'][topic]['received'] == len(msgs)
        assert report['topics'][topic]['written'] == len(msgs)
    assert report['received'] == report['written'] == len(run.published)
    assert not Path(str(bag) + '.counts').exists()  # removed on a clean stop
    assert f'{len(run.published)}/{len(run.published)} messages written' in rec.output()


@pytest.mark.timing_sensitive(
    reason='SIGKILL at a moment chosen by wall time: the chunks complete by then depend on the load'
)
def test_kill9_recovers_complete_chunks_and_counts_lost(ros_env, rclpy_context, run, tmp_path):
    """SIGKILL with an open chunk: the complete chunks are recovered, the rest counted lost."""
    from maisac_ros.commands.main import main as cli
    from maisac_ros.storage.ledger import read_ledger, recovery_report

    bag = tmp_path / 'killed.mcap'
    rec = Recorder(ros_env, bag, 'chunk_size:=8192', 'flush_period_s:=0.0')
    obs = [cdr for t, _, cdr in run.published if t == '/maisac/obs/eve']
    stream = [obs[i % len(obs)] for i in range(600)]
    try:
        pubs = Publishers(rclpy_context, {'/maisac/obs/eve': 'maisac_msgs/msg/Observation'})
        pubs.wait_matched()
        sent = 0

        def counts():
            return read_ledger(Path(str(bag) + '.counts')).get(
                '/maisac/obs/eve', {'received': 0, 'in_complete_chunks': 0}
            )

        for cdr in stream:
            pubs.pubs['/maisac/obs/eve'].publish(cdr)
            sent += 1
            if sent % 50 == 0:
                time.sleep(0.01)
        deadline = time.monotonic() + 10
        while counts()['received'] < sent and time.monotonic() < deadline:
            time.sleep(0.05)
        while counts()['in_complete_chunks'] == counts()['received']:  # open chunk non-empty
            pubs.pubs['/maisac/obs/eve'].publish(stream[sent % len(stream)])
            stream.append(stream[sent % len(stream)])
            sent += 1
            time.sleep(0.05)
        c = counts()
        assert c['received'] == sent and 0 < c['in_complete_chunks'] < sent
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(10)
        pubs.close()
    finally:
        rec.close()

    rep = recovery_report(bag, out_path=tmp_path / 'fixed.mcap')
    assert not rep['finalised'] and rep['complete_chunks'] >= 1
    assert rep['received'] == sent
    assert rep['recovered'] == c['in_complete_chunks']
    assert rep['lost'] == sent - rep['recovered'] > 0
    from maisac_ros.storage.reader import read_bag

    recovered = [m.data for m in read_bag(tmp_path / 'fixed.mcap') if m.topic == '/maisac/obs/eve']
    assert len(recovered) == rep['recovered']  # a prefix: nothing missing in between
    assert all(same_cdr(a, b) for a, b in zip(recovered, stream, strict=False))
    assert cli(['recover', str(bag)]) == 0


@pytest.mark.timing_sensitive(reason='the recorder polls the graph for new topics: discovery time under load')
def test_recorder_discovers_unknown_topic(ros_env, rclpy_context, tmp_path):
    """A topic under the prefix that is not in the known list is found on the graph."""
    from std_msgs.msg import String

    bag = tmp_path / 'disc.mcap'
    rec = Recorder(ros_env, bag, 'discovery_period_s:=0.2')
    try:
        import rclpy

        node = rclpy.create_node('disc_pub', context=rclpy_context)
        pub = node.create_publisher(String, '/maisac/extra/chatter', 10)
        deadline = time.monotonic() + 15
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() == 1
        for i in range(20):
            pub.publish(String(data=f'm{i}'))
        time.sleep(1.0)
        node.destroy_node()
        assert rec.stop() == 0
    finally:
        rec.close()
    from maisac_ros.storage.reader import decode_bag

    msgs = [m.data.data for m in decode_bag(bag) if m.topic == '/maisac/extra/chatter']
    assert msgs == [f'm{i}' for i in range(20)]
