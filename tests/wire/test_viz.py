"""rerun view of a bag (`maisac view`): the .rrd read back with rerun's chunk reader holds the
DD maps, antenna points and scalars of every CPI, with values recomputed from the bag."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
from test_league import EVE_ACTUAL, LIVE_DETECTORS, LIVE_DIRECT, synthetic_run


def read_rrd(path):
    """{entity path: [(cpi or None, {column: value}), ...]} with rerun.chunk.RrdReader."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        rb = chunk.to_record_batch()
        cols = [n for n in rb.schema.names if ':' in n]
        cpis = rb.column('cpi').to_pylist() if 'cpi' in rb.schema.names else [None] * rb.num_rows
        data = {c: rb.column(c).to_pylist() for c in cols}
        for i in range(rb.num_rows):
            out.setdefault(chunk.entity_path, []).append(
                (cpis[i], {c: data[c][i] for c in cols if data[c][i] is not None})
            )
    return out


@pytest.fixture(scope='module')
def viewed(tmp_path_factory):
    from maisac_ros.commands.main import main

    tmp = tmp_path_factory.mktemp('viz')
    run = synthetic_run(tmp / 'run.mcap', n_cpi=4)
    assert main(['view', str(run.bag), '-o', str(tmp / 'run.rrd'), '--quiet']) == 0
    return run, read_rrd(tmp / 'run.rrd')


def _by_cpi(rows, column):
    return {cpi: cols[column] for cpi, cols in rows if cpi is not None and column in cols}


def test_maps_every_cpi_in_db(viewed):
    from maisac_ros.storage.reader import decode_bag

    run, rrd = viewed
    sent = {}
    for m in decode_bag(run.bag):
        if m.msg_type.endswith('/DDMap'):
            key = 'bs' if m.data.observer == 'bs' else 'eve_direct' if m.data.reference == 'direct' else 'eve'
            sent.setdefault(key, {})[m.data.cpi] = np.array(m.data.power).reshape(7, 7)
    assert not np.allclose(sent['eve'][0], sent['eve_direct'][0])  # the two Eves' maps of one CPI
    for observer in ('bs', 'eve', 'eve_direct'):
        tensors = _by_cpi(rrd[f'/maps/{observer}/power_db'], 'Tensor:data')
        assert sorted(tensors) == list(range(run.n_cpi))
        for cpi, t in tensors.items():
            t = t[0]
            assert t['shape'] == [7, 7] and t['names'] == ['delay', 'doppler']
            np.testing.assert_allclose(np.reshape(t['buffer'], (7, 7)), 10 * np.log10(sent[observer][cpi]), rtol=1e-12)
        images = _by_cpi(rrd[f'/maps/{observer}/image'], 'Image:buffer')
        assert sorted(images) == list(range(run.n_cpi))


def test_antenna_points_every_pulse_inside_regions(viewed):
    from maisac_ros.model.geometry import regions_for

    run, rrd = viewed
    L = run.config.scenario.n_pulses
    regions = regions_for(run.design.rho, run.config.geometry)
    for key, traj, region in (('tx', run.design.p_tx, regions.tx), ('rx', run.design.p_rx, regions.rx)):
        rows = [(c, cols['Points2D:positions']) for c, cols in rrd[f'/antennas/{key}'] if 'Points2D:positions' in cols]
        assert len(rows) == run.n_cpi * L
        assert sorted({c for c, _ in rows}) == list(range(run.n_cpi))
        for i, (_, pos) in enumerate(rows):
            np.testing.assert_allclose(np.array(pos), traj[i % L][:, :2], rtol=1e-6)
            p = np.array(pos)
            assert np.all((p[:, 0] >= region.x_lo - 1e-6) & (p[:, 0] <= region.x_hi + 1e-6))
            assert np.all((p[:, 1] >= region.y_lo - 1e-6) & (p[:, 1] <= region.y_hi + 1e-6))
    assert '/antennas/region_tx' in rrd and '/antennas/region_rx' in rrd


def test_scalars_every_cpi(viewed):
    from maisac_ros.detectors.base import OUTCOMES
    from maisac_ros.storage.reader import decode_bag

    run, rrd = viewed
    every = list(range(run.n_cpi))
    for det in LIVE_DETECTORS:
        assert sorted(_by_cpi(rrd[f'/decisions/eve/{det}'], 'Scalars:scalars')) == every
        assert sorted(_by_cpi(rrd[f'/maps/eve/decision/{det}'], 'Points2D:positions')) == every
    for det in LIVE_DIRECT:  # the reference-channel Eve's decisions, on her own map
        assert sorted(_by_cpi(rrd[f'/decisions/eve_direct/{det}'], 'Scalars:scalars')) == every
        assert sorted(_by_cpi(rrd[f'/maps/eve_direct/decision/{det}'], 'Points2D:positions')) == every
    # Eve's direct-path reference power, every pulse of every CPI, per grid index
    L = run.config.scenario.n_pulses
    sent_ref = [
        10 * math.log10(m.data.reference.re[0] ** 2 + m.data.reference.im[0] ** 2)
        for m in decode_bag(run.bag)
        if m.topic == '/maisac/obs/eve' and m.data.observer_index == EVE_ACTUAL
    ]
    logged_ref = [cols['Scalars:scalars'][0] for _, cols in rrd[f'/observations/eve/reference_db/{EVE_ACTUAL}']]
    assert len(sent_ref) == run.n_cpi * L and logged_ref == pytest.approx(sent_ref)
    for path in (
        '/decisions/bs',
        '/decisions/bs_detected',
        '/link/sinr_db/measured/k0',
        '/link/sinr_db/measured/k1',
        '/link/sinr_db/design/k0',
        '/link/sinr_db/design_mean/k1',
        '/optimizer/psi_eve',
        '/optimizer/sinr_bs',
        '/optimizer/objective',
    ):
        assert sorted(_by_cpi(rrd[path], 'Scalars:scalars')) == every, path
    decisions = {
        m.data.cpi: OUTCOMES.index(m.data.outcome)
        for m in decode_bag(run.bag)
        if m.topic == '/maisac/eve/paper/detection'
    }
    logged = _by_cpi(rrd['/decisions/eve/paper'], 'Scalars:scalars')
    assert {c: v[0] for c, v in logged.items()} == decisions
    sinr = {
        m.data.cpi: 10 * math.log10(m.data.sinr_dl_measured[0])
        for m in decode_bag(run.bag)
        if m.topic == '/maisac/link_report'
    }
    got = _by_cpi(rrd['/link/sinr_db/measured/k0'], 'Scalars:scalars')
    assert {c: pytest.approx(v[0]) for c, v in got.items()} == sinr
    psi = _by_cpi(rrd['/optimizer/psi_eve'], 'Scalars:scalars')
    assert all(v[0] == pytest.approx(run.design.metrics['psi_eve']) for v in psi.values())


def test_scene_static_and_actual_eve(viewed):
    run, rrd = viewed
    sc = run.config.scenario
    for path in (
        '/scene/bs',
        '/scene/target',
        '/scene/dl_users',
        '/scene/ul_users',
        '/scene/eve_grid',
        '/maps/bs/bins/true',
        '/maps/eve/bins/dummy',
    ):
        assert path in rrd and rrd[path][0][0] is None, path  # static: no timeline
    grid = [cols['Points2D:positions'] for _, cols in rrd['/scene/eve_grid'] if 'Points2D:positions' in cols]
    np.testing.assert_allclose(grid[0], sc.eve_grid_m[:, :2], rtol=1e-6)
    for path in ('/scene/bs', '/antennas/tx'):  # y up: a static mirror transform
        mats = [cols for c, cols in rrd[path] if c is None and 'Transform3D:mat3x3' in cols]
        assert mats and mats[0]['Transform3D:mat3x3'] == [[1, 0, 0, 0, -1, 0, 0, 0, 1]]
    eve = [(c, cols) for c, cols in rrd['/scene/eve'] if 'Points2D:positions' in cols]
    assert len(eve) == 1  # one actual Eve, logged once
    np.testing.assert_allclose(eve[0][1]['Points2D:positions'], [sc.eve_grid_m[EVE_ACTUAL, :2]], rtol=1e-6)


def test_rrd_has_default_blueprint(viewed, tmp_path):
    from rerun.chunk import RrdReader

    from maisac_ros.config import load_config
    from maisac_ros.viz.rerun import view_bag

    run, _ = viewed
    stats, _ = view_bag(run.bag, tmp_path / 'again.rrd', load_config())
    every = set(range(run.n_cpi))
    assert stats.ignored == 0 and stats.maps == {'eve': every, 'eve_direct': every, 'bs': every}
    reader = RrdReader(str(tmp_path / 'again.rrd'))
    assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1


def test_logger_accepts_rclpy_style_arrays():
    """rclpy gives array.array / numpy fields, mcap-ros2 gives lists: both are logged."""
    import array

    from maisac_ros.config import load_config
    from maisac_ros.viz.rerun import RerunLogger, make_recording

    hdr = NS(stamp=NS(sec=0, nanosec=1600))
    rec = make_recording(recording_id='mem')
    viz = RerunLogger(load_config(), rec)
    msg = NS(
        header=hdr,
        cpi=0,
        observer='bs',
        observer_index=0,
        delays=array.array('i', range(7)),
        dopplers_hz=np.linspace(-1875, 1875, 7),
        power=array.array('d', np.ones(49)),
    )
    assert viz.log_message('maisac_msgs/msg/DDMap', msg)
    assert not viz.log_message('std_msgs/msg/String', NS(data='x'))
    assert viz.stats.ignored == 1 and viz.stats.maps == {'bs': {0}}


def test_objective_recomputed_from_design_surrogates():
    """No 'objective' in metrics_json: Phi_BCP from the surrogates (the paper's BCP weights)."""
    import json

    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.viz.rerun import RerunLogger, make_recording

    config = load_config()
    design = initial_design(config, rho=1.0, seed=3)
    m = design.metrics
    w = config.optimizer.weights
    by_hand = (
        w['lambda_wc'] * m['psi_eve']
        + w['lambda_bs_dom'] * m['xi_bs']
        - w['lambda_bs_peak'] * m['pi_bs']
        + w['lambda_bs_thr'] * m['theta_bs']
    )
    viz = RerunLogger(config, make_recording(recording_id='objective'))
    msg = NS(
        header=NS(stamp=NS(sec=0, nanosec=0)),
        valid_from_cpi=0,
        scheme='proposed',
        rho=1.0,
        metrics_json=json.dumps(m, default=float),
        n_pulses=0,
        n_tx=0,
        n_rx=0,
        tx_trajectory_m=[],
        rx_trajectory_m=[],
    )
    assert viz.log_message('maisac_msgs/msg/Design', msg)
    assert viz._design_metrics['objective'] == pytest.approx(by_hand, rel=1e-12)
    assert viz._design_metrics['psi_eve'] == pytest.approx(m['psi_eve'])
    msg.scheme = 'b1'  # no AO: no objective
    viz.log_message('maisac_msgs/msg/Design', msg)
    assert 'objective' not in viz._design_metrics


def test_view_prints_a_readable_summary_and_how_to_open_the_rrd(tmp_path, capsys, monkeypatch):
    """Issue 18: `view` printed Python dicts (`maps {'bs': 3, ...}`) and did not say how to open
    the .rrd. Now: words, and the viewer command (this venv's rerun, which rerun-sdk installs)."""
    import sys
    from pathlib import Path

    from maisac_ros.commands.main import main
    from maisac_ros.resources import project_root
    from maisac_ros.storage.reader import bag_topics

    bag = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'
    monkeypatch.chdir(tmp_path)
    assert main(['view', str(bag), '-o', 'run.rrd', '--quiet']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert not any('{' in line or '}' in line for line in lines), lines
    counts = bag_topics(bag)
    n_eve = counts['/maisac/eve/paper/dd_map']['count']
    assert lines[1] == f'  DD maps: BS {counts["/maisac/bs/dd_map"]["count"]}, Eve {n_eve}; decisions: ' + (
        f'BS {counts["/maisac/bs/detection"]["count"]}, Eve paper {counts["/maisac/eve/paper/detection"]["count"]}'
    )
    viewer = Path(sys.executable).parent / 'rerun'
    assert viewer.is_file()
    assert lines[-1] == f'wrote run.rrd; open it with: {viewer} run.rrd'
