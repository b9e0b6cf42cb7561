"""`maisac launch --foxglove PORT` and `maisac replay BAG --foxglove PORT` seen by a real Foxglove
client: the official `@foxglove/ws-protocol` from npm (tests/helpers/foxglove.py), run by Node.js.

The client connects, lists the advertised channels (every topic the graph's description knows,
with its ROS type as the schema name, ``cdr`` / ``ros2msg``), subscribes to all of them and
writes what arrives. Its messages are decoded with mcap-ros2-support's dynamic decoder from the
schema text the server advertised (not the project's codec) and compared field by field with the
message of the same run, topic and CPI/pulse in the bag recorded by the same run (decoded from the
bag's own schema). A second ``--foxglove`` on the same port is refused in one line, exit 2,
before any node starts.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic

from maisac_ros.graph.description import known_topics, topic_spec
from maisac_ros.resources import project_root
from tests.helpers.foxglove import free_port, read_client_output, start_client, ws_protocol_modules
from tests.helpers.maisac_cli import MAISAC, start_maisac

FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']

#: The fields that name one message of a run (the first of them a message has, in this order,
#: make its key): the same key in the client's stream and in the bag is the same message.
KEY_FIELDS = ('run_id', 'cpi', 'pulse', 'observer', 'observer_index', 'node', 'detector', 'design_id')

#: What a client that saw a few CPIs must have had (each matched in the bag).
MUST_SEE = (
    '/maisac/pulse',
    '/maisac/ma_state',
    '/maisac/obs/bs',
    '/maisac/obs/eve',
    '/maisac/obs/ue',
    '/maisac/probing_reference',
    '/maisac/dl_reference',
    '/maisac/bs/dd_map',
    '/maisac/bs/detection',
    '/maisac/eve/paper/dd_map',
    '/maisac/eve/paper/detection',
    '/maisac/link_report',
    '/maisac/cpi_status',
    '/maisac/design',
)

STARTS_GRAPH = (
    'starts the graph as separate processes and a Node.js client: discovery of late joiners on a loaded '
    "2-core machine can exceed the test's wait"
)


@pytest.fixture(scope='module')
def ws_modules() -> Path:
    return ws_protocol_modules()


def plain(value: Any) -> Any:
    """A decoded message as nested dicts / lists of numbers and strings (NaN as a string, so that
    equal messages compare equal)."""
    slots = getattr(type(value), '__slots__', None)
    if slots:
        return {name: plain(getattr(value, name)) for name in slots}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, bytes | bytearray):
        return list(value)
    if isinstance(value, float) and math.isnan(value):
        return 'nan'
    return value


def same_cdr(a: bytes, b: bytes) -> bool:
    """The same CDR bytes, up to the zero padding DDS may add after the last field (to a multiple
    of 4: a replayed message arrives padded, the recorder kept it as it came)."""
    n = min(len(a), len(b))
    return a[:n] == b[:n] and abs(len(a) - len(b)) < 4 and not (a[n:] + b[n:]).strip(b'\0')


def message_key(msg: Any) -> tuple | None:
    """(field values of `KEY_FIELDS` it has) if it has a cpi or a design id, else None."""
    names = set(getattr(type(msg), '__slots__', ()))
    if not names & {'cpi', 'design_id'}:
        return None
    if 'cpi' not in names:  # a design: its id and the CPI it is valid from (a replan may find the same design)
        return (msg.run_id, msg.design_id, msg.valid_from_cpi)
    return tuple(getattr(msg, f) for f in KEY_FIELDS if f in names)


def read_bag_messages(path: Path) -> dict[str, list[tuple[bytes, Any]]]:
    """{topic: [(CDR bytes, decoded)]} of an MCAP bag, decoded by mcap-ros2-support from the bag's schemas."""
    out: dict[str, list[tuple[bytes, Any]]] = {}
    decoders: dict[int, Any] = {}
    with open(path, 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.id not in decoders:
                decoders[schema.id] = generate_dynamic(schema.name, schema.data.decode())[schema.name]
            out.setdefault(channel.topic, []).append((message.data, decoders[schema.id](message.data)))
    return out


def _reliable(topic: str) -> bool:
    try:
        return topic_spec(topic).qos('writer').reliable
    except KeyError:  # a topic the description does not know: its writers' QoS is theirs
        return True


def compare_with_bag(channels: list[dict], received: list[tuple[str, int, bytes]], bag: Path) -> dict[str, int]:
    """Every received message of a reliable topic decoded with the advertised schema equals, field
    by field and byte for byte (`same_cdr`), the bag's message of the same key; returns the
    matched count per topic."""
    by_topic = {c['topic']: c for c in channels}
    decoders = {t: generate_dynamic(c['schemaName'], c['schema'])[c['schemaName']] for t, c in by_topic.items()}
    recorded = read_bag_messages(bag)
    index: dict[str, dict[tuple, list[tuple[bytes, Any]]]] = {}
    for topic, items in recorded.items():
        for data, msg in items:
            key = message_key(msg)
            if key is not None:
                index.setdefault(topic, {}).setdefault(key, []).append((data, msg))
    matched: dict[str, int] = {}
    for topic, _, data in received:
        if not _reliable(topic):
            continue  # heartbeats: best effort, the recorder may not have had every one the client got
        assert topic in recorded, f'{topic}: served but not in the bag of the same run'
        msg = decoders[topic](data)
        key = message_key(msg)
        if key is None:  # a ready announcement, a heartbeat: the same message is in the bag
            assert any(plain(msg) == plain(m) for _, m in recorded[topic]), topic
        else:
            candidates = index.get(topic, {}).get(key, [])
            assert candidates, (topic, key, 'not in the bag')
            assert len(candidates) == 1, (topic, key, len(candidates))
            bag_data, bag_msg = candidates[0]
            assert plain(msg) == plain(bag_msg), (topic, key)
            assert same_cdr(data, bag_data), (topic, key)
        matched[topic] = matched.get(topic, 0) + 1
    return matched


def check_channels(channels: list[dict], bag: Path) -> None:
    """Every topic the description knows and every topic of the bag is advertised, as its ROS type."""
    by_topic = {c['topic']: c for c in channels}
    assert len(by_topic) == len(channels), 'a topic advertised twice'
    for c in channels:
        assert (c['encoding'], c['schemaEncoding']) == ('cdr', 'ros2msg'), c['topic']
    for topic, spec in known_topics().items():
        assert topic in by_topic, f'{topic} not advertised'
        assert by_topic[topic]['schemaName'] == spec.msg_type, topic
    with open(bag, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        assert by_topic[channel.topic]['schemaName'] == summary.schemas[channel.schema_id].name


def _wait_for_log(path: Path, text: str, proc: subprocess.Popen, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(
                f'exited early ({proc.returncode}): {proc.stderr.read()[-3000:] if proc.stderr else ""}'
            )
        if path.is_file() and text in path.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f'{path.name} never said {text!r}')


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_foxglove_client_gets_the_messages_the_bag_holds(tmp_path, ros_env, ws_modules):
    port, bag, run_dir = free_port(), tmp_path / 'run.mcap', tmp_path / 'run'
    launch = start_maisac(
        ['launch', *FAST, '--cpis', '0', '--foxglove', str(port), '--record', str(bag)]
        + ['--quiet', '--output', str(run_dir)],
        ros_env,
    )
    client = None
    try:
        _wait_for_log(run_dir / 'foxglove_bridge.log', f'at ws://127.0.0.1:{port}', launch)
        out = tmp_path / 'client.jsonl'
        client = start_client(ws_modules, port, out, '/maisac/bs/detection', 6, 150)

        # a second --foxglove on the same port: one line, exit 2, no node started
        second = subprocess.run(
            MAISAC + ['launch', *FAST, '--foxglove', str(port), '--quiet', '--output', str(tmp_path / 'second')],
            env=ros_env,
            cwd=str(project_root()),
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = [line for line in second.stderr.splitlines() if line.strip()]
        assert second.returncode == 2 and len(lines) == 1, second.stderr[-3000:]
        assert lines[0].startswith('maisac launch: error: --foxglove: ') and f'port {port} is in use' in lines[0]
        assert not list((tmp_path / 'second').glob('*.log')), 'a node of the second run was started'

        assert client.wait(timeout=180) == 0, client.stderr.read() if client.stderr else ''
        os.kill(launch.pid, signal.SIGINT)
        launch.wait(timeout=60)
        err = launch.stderr.read() if launch.stderr else ''
        assert launch.returncode == 130, err[-3000:]
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        _stop(launch)
    channels, received = read_client_output(out)
    check_channels(channels, bag)
    matched = compare_with_bag(channels, received, bag)
    # the bridge is no ready node: the graph does not wait for its subscriptions to match, and
    # under load a late one may miss the first CPIs; by the sixth it has every topic
    for topic in MUST_SEE:
        assert matched.get(topic, 0) >= 1, (topic, sorted(matched.items()))
    assert matched['/maisac/bs/detection'] >= 6
    assert matched['/maisac/pulse'] >= 16, matched  # at least one whole CPI of pulses (L = 16)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_replay_serves_a_recorded_run_to_a_foxglove_client(tmp_path, ros_env, ws_modules):
    bag, run_dir = tmp_path / 'run.mcap', tmp_path / 'run'
    r = subprocess.run(
        MAISAC + ['launch', *FAST, '--cpis', '3', '--record', str(bag), '--quiet', '--output', str(run_dir)],
        env=ros_env,
        cwd=str(project_root()),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    port, out = free_port(), tmp_path / 'client.jsonl'
    replay = start_maisac(['replay', str(bag), '--rate', '1', '--foxglove', str(port), '--wait-timeout', '60'], ros_env)
    client = None
    try:
        # the player waits (up to --wait-timeout) for the bridge's subscriptions, the client
        # connects as soon as the server listens
        deadline = time.monotonic() + 60
        while client is None:
            assert time.monotonic() < deadline and replay.poll() is None, 'the bridge never served'
            try:
                with socket.create_connection(('127.0.0.1', port), timeout=0.2):
                    pass
                client = start_client(ws_modules, port, out, '/maisac/bs/detection', 2, 120)
            except OSError:
                time.sleep(0.05)
        assert replay.wait(timeout=180) == 0, replay.stderr.read() if replay.stderr else ''
        assert client.wait(timeout=60) == 0, client.stderr.read() if client.stderr else ''
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        _stop(replay)
    channels, received = read_client_output(out)
    check_channels(channels, bag)
    matched = compare_with_bag(channels, received, bag)
    # the client may join after the first pulses of CPI 0 went out; CPIs 1 and 2 it sees whole
    assert matched['/maisac/bs/detection'] >= 2 and matched['/maisac/pulse'] >= 2 * 16, matched
