"""The CPI transport (one PulseCpi / MAStateCpi / ObservationCpi per CPI per topic) against the
per-pulse one, in live graphs of the same seed and design: every DD map, detection, CPI status
and link report is the same field by field (floats to 1e-12; only the run id differs), each bag
holds its own transport's streams and none of the other's, and the readers of a recorded run
see the same run in either bag: `maisac view` logs the same recording, `maisac league` gives the
same table, `maisac bag info` counts the CPI streams (docs/ros.md "Transports"). Replaying a
bag of either transport into fresh Eve detector nodes: tests/ros/test_replay_eve.py."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from maisac_ros.config import load_config
from maisac_ros.graph import topics
from maisac_ros.resources import project_root
from maisac_ros.ros.message_counts import COUNTS_ENV
from tests.helpers.maisac_cli import MAISAC

STARTS_GRAPH = 'starts the graph as separate processes: discovery on a loaded 2-core machine can exceed its waits'
N_CPIS = 4
#: The per-CPI results, keyed by what names one message of a run.
RESULTS = ('dd_map', 'detection', 'cpi_status', 'link_report')


def _run(tmp: Path, env, transport: str, design: Path) -> Path:
    bag = tmp / f'{transport}.mcap'
    args = ['launch', '--cpis', str(N_CPIS), '--design', str(design), '--no-reoptimize', '--seed', '11']
    args += ['--detectors', 'paper', 'paper_direct', '--transport', transport, '--record', str(bag)]
    args += ['--output', str(tmp / transport), '--quiet', '--no-viz']
    env = {**env, COUNTS_ENV: '1'}  # the nodes log their message counts at exit
    r = subprocess.run(MAISAC + args, env=env, cwd=str(project_root()), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return bag


def _read(bag: Path) -> dict[str, list[tuple[str, object]]]:
    out: dict[str, list[tuple[str, object]]] = {}
    with open(bag, 'rb') as f:
        for schema, channel, _, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, decoded))
    return out


def _fields(msg) -> dict:
    """A decoded message as plain values, the run id left out (each run has its own)."""
    out = {}
    for name in msg.__slots__:
        if name == 'run_id':
            continue
        value = getattr(msg, name)
        if hasattr(value, '__slots__'):
            out[name] = _fields(value)
        elif isinstance(value, (list, tuple, bytes, np.ndarray)) or type(value).__name__ == 'array':
            out[name] = list(value)
        else:
            out[name] = value
    return out


def _same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _same(a[key], b[key], f'{where}.{key}')
    elif isinstance(a, list):
        assert len(a) == len(b), where
        if a and isinstance(a[0], float):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=where)
        else:
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                _same(x, y, f'{where}[{i}]')
    elif isinstance(a, float):
        assert abs(a - b) <= 1e-12, (where, a, b)
    else:
        assert a == b, (where, a, b)


def _key(topic: str, msg) -> tuple:
    return (topic, int(msg.cpi), getattr(msg, 'node', ''), getattr(msg, 'detector', ''))


@pytest.fixture(scope='module')
def bags(tmp_path_factory, ros_env) -> dict[str, Path]:
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    tmp = tmp_path_factory.mktemp('transports')
    design = tmp / 'd.npz'
    save_design(design, initial_design(load_config(), 0.2, 42))
    return {t: _run(tmp, ros_env, t, design) for t in ('pulse', 'cpi')}


def _maisac(*args: str, env) -> str:
    r = subprocess.run(
        MAISAC + list(args), env=env, cwd=str(project_root()), capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r.stdout


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_both_transports_give_the_same_results(bags):
    pulse, cpi = _read(bags['pulse']), _read(bags['cpi'])
    L = load_config().scenario.n_pulses
    # each bag carries its own transport's streams
    for per_pulse, per_cpi in topics.CPI_TOPICS.items():
        if per_pulse == topics.WORLD_MA_STATE:  # the paper's ideal world moves no antenna
            continue
        assert per_cpi not in pulse and per_pulse not in cpi, per_pulse
        n_streams = 2 if per_pulse == topics.OBS_UE else 1  # a message per DL user
        assert len(cpi[per_cpi]) == N_CPIS * n_streams, per_cpi
        assert len(pulse[per_pulse]) == N_CPIS * n_streams * L, per_pulse
    # the same results, field by field
    compared = 0
    for results in (pulse, cpi):
        assert {t for t in results if t.rsplit('/', 1)[-1] in RESULTS} == {
            t for t in pulse if t.rsplit('/', 1)[-1] in RESULTS
        }
    for topic in sorted(t for t in pulse if t.rsplit('/', 1)[-1] in RESULTS):
        a = {_key(topic, m): m for _, m in pulse[topic]}
        b = {_key(topic, m): m for _, m in cpi[topic]}
        assert a.keys() == b.keys(), topic
        for key in a:
            _same(_fields(a[key]), _fields(b[key]), f'{key}')
            compared += 1
    # 4 CPIs: the BS's and two Eves' maps and detections, 5 consumers' statuses, the link report
    assert compared == N_CPIS * (3 * 2 + 5 + 1), compared


def _rows(rows: list) -> list[str]:
    return sorted(repr((cpi, {k: v for k, v in values.items() if not k.endswith(':colors')})) for cpi, values in rows)


def test_view_and_league_see_the_same_run_in_either_bag(bags, ros_env, tmp_path):
    from tests.helpers.rrd import read_rrd

    views = {}
    for transport, bag in bags.items():
        rrd = tmp_path / f'{transport}.rrd'
        _maisac('view', str(bag), '-o', str(rrd), '--quiet', env=ros_env)
        views[transport] = read_rrd(rrd)
    shown = [e for e in views['pulse'] if e.startswith(('/antennas', '/maps', '/decisions', '/observations'))]
    assert '/antennas/tx' in shown and '/maps/bs/image' in shown, sorted(views['pulse'])
    assert sorted(views['cpi']) == sorted(views['pulse'])
    for entity in shown:  # row order and series colours follow which node's report came first
        assert _rows(views['cpi'][entity]) == _rows(views['pulse'][entity]), entity
    tables = {}
    for transport, bag in bags.items():
        out = tmp_path / f'league_{transport}'
        _maisac('league', str(bag), '-o', str(out), '--detectors', 'paper', 'ca_cfar', env=ros_env)
        tables[transport] = (out / 'league.csv').read_text()
    assert tables['cpi'] == tables['pulse'] and tables['pulse'].count('\n') > 1


def test_bag_info_counts_the_cpi_streams(bags, ros_env):
    info = _maisac('bag', 'info', str(bags['cpi']), env=ros_env)
    rows = {line.split('|')[0].split('Topic:')[-1].strip(): line for line in info.splitlines() if 'Topic:' in line}
    assert 'maisac_msgs/msg/PulseCpi' in rows['/maisac/cpi/pulse'] and 'Count:  4' in rows['/maisac/cpi/pulse']
    assert 'maisac_msgs/msg/ObservationCpi' in rows['/maisac/cpi/obs/ue'] and 'Count:  8' in rows['/maisac/cpi/obs/ue']
    assert '/maisac/pulse' not in rows


def test_each_node_logs_the_messages_it_sent_and_took(bags):
    """The exit line `benchmarks/bench_graph.py` reads (messages per CPI, messaging's CPU): in
    either transport the counts are the streams' own, bytes where the node sends CDR bytes."""
    from maisac_ros.ros.message_counts import parse_log_line

    L = load_config().scenario.n_pulses
    for transport, per_cpi in (('pulse', L), ('cpi', 1)):
        logs = bags[transport].parent / transport
        counts = {n: parse_log_line((logs / f'{n}.log').read_text()) for n in ('bs_tx', 'channel', 'ue_rx')}
        pulse, obs_ue = topics.transported(topics.PULSE, transport), topics.transported(topics.OBS_UE, transport)
        assert counts['bs_tx']['published'][pulse] == N_CPIS * per_cpi, transport
        assert counts['channel']['taken'][pulse] == N_CPIS * per_cpi, transport
        assert counts['channel']['published'][obs_ue] == 2 * N_CPIS * per_cpi, transport  # two DL users
        assert counts['ue_rx']['taken'][obs_ue] == 2 * N_CPIS * per_cpi, transport
        # in either transport the nodes send and take CDR bytes (the fast path, wire.messages)
        assert counts['bs_tx']['published_bytes'][pulse] == N_CPIS * per_cpi, transport
        assert counts['channel']['published_bytes'][obs_ue] == 2 * N_CPIS * per_cpi, transport
        assert pulse in counts['channel']['raw_topics'] and obs_ue in counts['ue_rx']['raw_topics'], transport
        assert counts['bs_tx']['published'][topics.PROBING_REFERENCE] == N_CPIS


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_replan_runs_beside_the_cpi_stream_in_free_timing(tmp_path, ros_env):
    """Free timing, the CPI transport, a moving target: the optimizer replans beside the stream and
    the design in force changes whenever a replan is ready (the summary counts the changes from
    the link reports' design ids), with nothing lost."""
    moving = ['-p', 'channel.target_velocity_mps=[0,2,0]', '-p', 'optimizer.target_velocity_mps=[0,2,0]']
    args = ['launch', '--cpis', '60', '--timing', 'free', '--rate-factor', '0.05', '--transport', 'cpi']
    args += ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper', *moving]
    out = _maisac(*args, '--output', str(tmp_path / 'run'), '--quiet', '--no-viz', env=ros_env)
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    designs = summary['designs']
    assert summary['cpis'] == 60 and all(v['pulses_lost'] == 0 for v in summary['nodes'].values())
    assert designs['changes'] >= 10 and designs['in_force'] >= designs['changes'] // 2, designs
    assert f'the design changed {designs["changes"]} times between CPIs' in out
