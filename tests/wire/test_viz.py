"""rerun view of a bag (`maisac view`): the .rrd read back with rerun's chunk reader holds the
DD maps, antenna points and scalars of every CPI, with values recomputed from the bag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.helpers.rrd import read_rrd
from tests.helpers.synthetic_run import EVE_ACTUAL, LIVE_DETECTORS, LIVE_DIRECT, synthetic_run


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


def test_view_warns_when_the_bag_has_a_world_its_config_does_not(tmp_path, capsys):
    """A bag with the world's antenna states viewed with a config whose world does not move the
    antennas: one warning line (its world panel is not the run's); with the run's world: none."""
    from maisac_msgs.msg import MAState
    from rclpy.serialization import serialize_message

    from maisac_ros.commands.main import main
    from maisac_ros.config import load_config
    from maisac_ros.graph import topics
    from maisac_ros.ros.convert import header, positions_to_seq
    from maisac_ros.storage.writer import BagWriter

    sc = load_config().scenario
    bag = tmp_path / 'world.mcap'
    with BagWriter(bag) as w:
        w.register_topic(topics.WORLD_MA_STATE, 'maisac_msgs/msg/MAState')
        for l in range(3):
            tx, rx = positions_to_seq(np.zeros((sc.n_tx, 3))), positions_to_seq(np.zeros((sc.n_rx, 3)))
            msg = MAState(header=header(l * sc.pri_s), cpi=0, pulse=l, tx_positions_m=tx, rx_positions_m=rx)
            w.write(topics.WORLD_MA_STATE, serialize_message(msg), 1_000_000 * (l + 1))
    assert main(['view', str(bag), '-o', str(tmp_path / 'a.rrd'), '--quiet']) == 0
    out = capsys.readouterr().out
    assert "warning: the bag holds the world's antenna positions (3 states on /maisac/world/ma_state)" in out
    args = ['--set', 'world.position_jitter_m=0.001', 'view', str(bag), '-o', str(tmp_path / 'b.rrd'), '--quiet']
    assert main(args) == 0
    assert 'warning' not in capsys.readouterr().out
    rows = read_rrd(tmp_path / 'b.rrd')['/antennas/world_tx']
    assert sorted(c for c, cols in rows if 'Points2D:positions' in cols) == [0, 0, 0]
