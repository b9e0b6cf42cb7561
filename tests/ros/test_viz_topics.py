"""The viz node in a live graph: a recorded run's bag holds its standard topics (sensor_msgs Image,
visualization_msgs MarkerArray, std_msgs), one per CPI each (nothing it must show is dropped);
the mcap-ros2-support reader (with the bag's schemas) and rosbags (with its own ROS 2 Kilted
standard definitions, not the bag's) decode them to the same values, and those are the recorded
DD maps' dB, their colours and the scene; ``--no-viz`` leaves the topics out."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from matplotlib import colormaps
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from maisac_ros.config import load_config
from maisac_ros.resources import project_root
from tests.helpers.maisac_cli import MAISAC, start_maisac

STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)
N_CPIS = 6
EVE_INDEX = 5
LABELS = ('paper', 'paper_direct', 'ca_cfar')
STANDARD = {
    'map_db': 'sensor_msgs/msg/Image',
    'map_rgb': 'sensor_msgs/msg/Image',
    'decision': 'std_msgs/msg/Int32',
    'scene': 'visualization_msgs/msg/MarkerArray',
    'dl_sinr_db': 'std_msgs/msg/Float64MultiArray',
    'psi_e': 'std_msgs/msg/Float64',
}


def _launch(tmp: Path, env, *extra: str, cpis: int = N_CPIS) -> Path:
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    design = tmp / 'd.npz'
    save_design(design, initial_design(load_config(), 0.2, 42))
    bag = tmp / 'run.mcap'
    args = ['launch', '--cpis', str(cpis), '--design', str(design), '--no-reoptimize', '--record', str(bag)]
    args += ['--output', str(tmp / 'run'), '--quiet', '--eve-index', str(EVE_INDEX), *extra]
    r = subprocess.run(MAISAC + args, env=env, cwd=str(project_root()), capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return bag


def _read(bag: Path):
    """{topic: [(schema name, raw CDR, mcap-ros2 decoded)]} in log-time order."""
    out = defaultdict(list)
    with open(bag, 'rb') as f:
        for schema, channel, message, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            out[channel.topic].append((schema.name, bytes(message.data), decoded))
    return out


@pytest.fixture(scope='module')
def recorded(tmp_path_factory, ros_env):
    tmp = tmp_path_factory.mktemp('viz')
    return _read(_launch(tmp, ros_env, '--detectors', *LABELS))


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_every_standard_topic_once_per_cpi_with_standard_types(recorded):
    wanted = ['/maisac/viz/bs/map_db', '/maisac/viz/bs/map_rgb', '/maisac/viz/scene', '/maisac/viz/dl_sinr_db']
    wanted += ['/maisac/viz/psi_e']
    wanted += [f'/maisac/viz/eve/{label}/{leaf}' for label in LABELS for leaf in ('map_db', 'map_rgb', 'decision')]
    assert sorted(t for t in recorded if t.startswith('/maisac/viz/')) == sorted(wanted)
    kilted = get_typestore(Stores.ROS2_KILTED)  # the standard definitions, not the bag's
    for topic in wanted:
        rows = recorded[topic]
        assert len(rows) == N_CPIS, (topic, len(rows))  # nothing dropped, nothing twice
        want_type = STANDARD[topic.rsplit('/', 1)[-1]]
        for schema, raw, decoded in rows:
            assert schema == want_type
            theirs = kilted.deserialize_cdr(raw, want_type)
            if want_type == 'sensor_msgs/msg/Image':
                assert (theirs.height, theirs.width, theirs.encoding) == (
                    decoded.height,
                    decoded.width,
                    decoded.encoding,
                )
                assert bytes(theirs.data) == bytes(decoded.data) and theirs.header.frame_id == 'map'
            elif want_type == 'visualization_msgs/msg/MarkerArray':
                assert [(m.ns, m.id) for m in theirs.markers] == [(m.ns, m.id) for m in decoded.markers]
                assert all(m.header.frame_id == 'map' for m in theirs.markers)
            else:
                assert np.array_equal(np.asarray(theirs.data), np.asarray(decoded.data))
    # one image pair per map per CPI: the stamps are the CPIs' ends, each once
    for topic in wanted:
        if 'map_' in topic:
            assert len({_stamp(d) for _, _, d in recorded[topic]}) == N_CPIS, topic


def _db_of(power: np.ndarray) -> np.ndarray:
    peak = max(power.ravel().tolist())
    out = np.empty(power.shape)
    for d in range(power.shape[0]):
        for f in range(power.shape[1]):
            out[d, f] = -31.0 if power[d, f] <= 0 else max(10 * math.log10(power[d, f] / peak), -31.0)
    return out


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_images_are_the_recorded_maps(recorded):
    config = load_config()
    sc = config.scenario
    cmap = colormaps['viridis']  # plot-maps' colour map on [-30, 0] dB, applied here on its own
    maps = {'/maisac/bs/dd_map': '/maisac/viz/bs'}
    maps.update({f'/maisac/eve/{label}/dd_map': f'/maisac/viz/eve/{label}' for label in LABELS})
    for source, viz in maps.items():
        by_stamp = {
            _stamp(d): np.asarray(d.power).reshape(len(d.delays), len(d.dopplers_hz)) for _, _, d in recorded[source]
        }
        assert len(by_stamp) == N_CPIS
        images = {_stamp(d): d for _, _, d in recorded[viz + '/map_db']}
        colours = {_stamp(d): d for _, _, d in recorded[viz + '/map_rgb']}
        assert set(images) == set(colours) == set(by_stamp)
        for t, power in by_stamp.items():
            db = _db_of(power)
            values = np.frombuffer(bytes(images[t].data), '<f4').reshape(power.shape)
            assert np.max(np.abs(values - db)) <= 1e-6, (viz, t)
            rgb = np.frombuffer(bytes(colours[t].data), np.uint8).reshape(colours[t].height, colours[t].width, 3)
            c = colours[t].height // power.shape[0]
            centres = rgb[c // 2 :: c, c // 2 :: c]
            x = np.clip((db + 30.0) / 30.0, 0.0, 1.0)
            want = cmap(x, bytes=True)[..., :3]
            assert np.array_equal(centres, want), (viz, t)
            ti, di = sc.true_index, sc.dummy_index
            assert tuple(rgb[ti[0] * c, ti[1] * c + c // 2]) == (255, 0, 0)  # the true bin's frame
            assert tuple(rgb[di[0] * c, di[1] * c + c // 2]) == (255, 255, 255)  # the dummy bin's


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_scene_and_numbers_are_the_runs(recorded):
    config = load_config()
    sc = config.scenario
    design = recorded['/maisac/design'][0][2]
    tx = np.asarray(design.tx_trajectory_m).reshape(sc.n_pulses, sc.n_tx, 3)
    rx = np.asarray(design.rx_trajectory_m).reshape(sc.n_pulses, sc.n_rx, 3)
    decisions = {label: [d.outcome for _, _, d in recorded[f'/maisac/eve/{label}/detection']] for label in LABELS}
    codes = {'other': 0, 'true': 1, 'dummy': 2, 'none': -1}
    for label in LABELS:
        got = [d.data for _, _, d in recorded[f'/maisac/viz/eve/{label}/decision']]
        assert sorted(got) == sorted(codes[o] for o in decisions[label])
    for _, _, scene in recorded['/maisac/viz/scene']:
        by = {(m.ns, m.id): m for m in scene.markers}
        position = lambda m: [m.pose.position.x, m.pose.position.y, m.pose.position.z]  # noqa: E731
        assert position(by['target', 0]) == pytest.approx(sc.target_m.tolist())
        assert position(by['eve', 0]) == pytest.approx(sc.eve_grid_m[EVE_INDEX].tolist())  # --eve-index
        assert position(by['bs', 0]) == [0.0, 0.0, 0.0]
        for n in range(sc.n_tx):
            assert np.allclose([[p.x, p.y, p.z] for p in by['antenna_tx', n].points], tx[:, n], atol=0, rtol=0)
        for n in range(sc.n_rx):
            assert np.allclose([[p.x, p.y, p.z] for p in by['trajectory_rx', n].points], rx[:, n], atol=0, rtol=0)
        assert {by['eve_decision_label', i].text.split(':')[0] for i in range(len(LABELS))} == set(LABELS)
    sinr = [np.asarray(d.sinr_dl_measured) for _, _, d in recorded['/maisac/link_report']]
    got = [np.asarray(d.data) for _, _, d in recorded['/maisac/viz/dl_sinr_db']]
    assert np.allclose(sorted(map(tuple, got)), sorted(tuple(10 * np.log10(s)) for s in sinr), rtol=0, atol=1e-12)
    psi = json.loads(design.metrics_json)['psi_eve']
    assert all(d.data == pytest.approx(psi) for _, _, d in recorded['/maisac/viz/psi_e'])


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_unrecorded_images_follow_a_viewer(tmp_path, ros_env):
    """Nobody records the Images: the viz node takes the DD maps only while someone watches them.
    A viewer joining the running graph (`maisac topic echo`) gets the BS map's 32FC1 Image, the
    viz node leaves the maps again once it has gone, and the run still shows every CPI's scene,
    decisions and numbers (its viz log counts them)."""
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    design, run_dir, n_cpis = tmp_path / 'd.npz', tmp_path / 'run', 100
    save_design(design, initial_design(load_config(), 0.2, 42))
    args = ['launch', '--cpis', str(n_cpis), '--design', str(design), '--no-reoptimize', '--detectors', 'paper']
    args += ['--timing', 'free', '--rate-factor', '0.02', '--quiet', '--output', str(run_dir)]  # ~12 CPIs/s
    launch = start_maisac(args, ros_env)
    try:
        echo = subprocess.run(
            MAISAC + ['topic', 'echo', '/maisac/viz/bs/map_db', '--count', '2', '--timeout', '120'],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert echo.returncode == 0, echo.stderr[-2000:]
        images = echo.stdout.split('---')[:2]
        sc = load_config().scenario
        for image in images:
            assert 'encoding: 32FC1' in image and f'height: {sc.delay_bins.size}' in image
            assert f'width: {sc.doppler_bins_hz.size}' in image
        out, err = launch.communicate(timeout=240)
        assert launch.returncode == 0, out[-2000:] + err[-3000:]
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait()
    shown = (run_dir / 'viz.log').read_text()
    counts = dict(re.findall(r'(/maisac/viz/\S+) (\d+)', shown.splitlines()[-1]))
    for topic in ('scene', 'psi_e', 'dl_sinr_db', 'eve/paper/decision'):
        assert int(counts[f'/maisac/viz/{topic}']) == n_cpis, topic
    assert 2 <= int(counts['/maisac/viz/bs/map_db']) < n_cpis  # while the viewer was there


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_no_viz_leaves_the_topics_out(tmp_path, ros_env):
    bag = _launch(tmp_path, ros_env, '--detectors', 'paper', '--no-viz', cpis=2)
    topics = _read(bag)
    assert len(topics['/maisac/eve/paper/detection']) == 2
    assert not [t for t in topics if t.startswith('/maisac/viz/')]
