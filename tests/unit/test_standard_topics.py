"""The viz node's core: DD maps as Images, the scene as markers, the numbers, and what goes out
per CPI (`maisac_ros.viz.standard_topics`, `maisac_ros.viz.standard_feed`)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.graph import topics
from maisac_ros.model.geometry import regions_for
from maisac_ros.model.scene import SceneMotion
from maisac_ros.viz import standard_topics as st
from maisac_ros.viz.colour_scale import COLOUR_MAP, DB_RANGE, to_db
from maisac_ros.viz.figures import draw_dd_map
from maisac_ros.viz.standard_feed import StandardFeed
from maisac_ros.wire import cdr
from maisac_ros.wire.messages import installed
from tests.helpers.markers import points_as_messages

CONFIG = load_config()
SC = CONFIG.scenario


def _power(seed: int = 0) -> np.ndarray:
    """A map with a 45 dB spread (cells below the scale's floor too) and an exact zero."""
    rng = np.random.default_rng(seed)
    p = 10 ** rng.uniform(-4.5, 0.0, (SC.delay_bins.size, SC.doppler_bins_hz.size)) * 3e-7
    p[2, 3] = 0.0
    return p


def test_32fc1_is_the_maps_db_to_1e6():
    p = _power()
    image, _ = st.map_images(p, SC, 12.5)
    assert image['encoding'] == '32FC1' and image['is_bigendian'] == 0
    assert (image['height'], image['width']) == p.shape and image['step'] == 4 * p.shape[1]
    values = np.frombuffer(image['data'].tobytes(), '<f4').reshape(p.shape)
    peak = max(max(row) for row in p.tolist())
    for d in range(p.shape[0]):  # plot-maps' normalisation, written out: own peak, floor at -31 dB
        for f in range(p.shape[1]):
            want = -31.0 if p[d, f] == 0 else max(10 * math.log10(p[d, f] / peak), -31.0)
            assert abs(values[d, f] - want) <= 1e-6, (d, f)
    assert image['header'] == {'stamp': {'sec': 12, 'nanosec': 500_000_000}, 'frame_id': 'map'}


def test_rgb8_is_plot_maps_colouring_with_the_bins_marked():
    """Each cell's block has the colour plot-maps' own image gives it (its AxesImage, the colour
    map and limits of `maisac plot-maps`), the true bin a red frame, the dummy bin a white one."""
    p = _power(1)
    _, image = st.map_images(p, SC, 0.0)
    c = st.CELL_PX
    assert image['encoding'] == 'rgb8' and (image['height'], image['width']) == (7 * c, 7 * c)
    rgb = image['data'].reshape(image['height'], image['width'], 3)
    fig, ax = plt.subplots()
    try:
        drawn = draw_dd_map(ax, p, SC, float(p.max()), 'x')
        assert drawn.get_cmap().name == COLOUR_MAP and drawn.get_clim() == DB_RANGE
        want = drawn.to_rgba(to_db(p, float(p.max())), bytes=True)[..., :3]
    finally:
        plt.close(fig)
    marks = {SC.true_index: (255, 0, 0), SC.dummy_index: (255, 255, 255)}
    for d in range(7):
        for f in range(7):
            block = rgb[d * c : (d + 1) * c, f * c : (f + 1) * c]
            inner = block[st.MARK_PX : -st.MARK_PX, st.MARK_PX : -st.MARK_PX]
            assert (inner == want[d, f]).all(), (d, f)
            edge = np.concatenate([block[0], block[-1], block[:, 0], block[:, -1]])
            assert (edge == marks.get((d, f), want[d, f])).all(), (d, f)


def test_decision_codes_and_numbers():
    assert [st.decision_code(o) for o in ('other', 'true', 'dummy', 'none', 'nonsense')] == [0, 1, 2, -1, 0]
    arr = st.float64_array([1.5, -2.0], 'dl_user')
    assert arr['layout']['dim'] == [{'label': 'dl_user', 'size': 2, 'stride': 2}] and arr['data'].tolist() == [1.5, -2]


def _design_positions(seed: int = 3):
    rng = np.random.default_rng(seed)
    L = SC.n_pulses
    return rng.normal(0, 0.05, (L, SC.n_tx, 3)), rng.normal(0, 0.05, (L, SC.n_rx, 3))


def test_scene_markers_stand_where_the_scene_and_the_design_are():
    tx, rx = _design_positions()
    regions = regions_for(0.5, CONFIG.geometry)
    eve = SC.eve_grid_m[5]
    frame = st.SceneFrame(
        stamp_s=0.0,
        target=SC.target_m,
        dl_users=SC.dl_users_m,
        ul_users=SC.ul_users_m,
        eve_grid=SC.eve_grid_m,
        eve=eve,
        tx=tx,
        rx=rx,
        regions=regions,
        decisions={'paper': 'dummy', 'ca_cfar': 'true'},
    )
    markers = st.scene_markers(frame)['markers']
    assert markers[0]['action'] == st.DELETEALL  # the previous CPI's go
    assert all(m['header']['frame_id'] == 'map' for m in markers)
    by = {(m['ns'], m['id']): m for m in markers}

    def position(m):
        p = m['pose']['position']
        return [p['x'], p['y'], p['z']]

    assert position(by['bs', 0]) == [0.0, 0.0, 0.0]
    assert position(by['target', 0]) == SC.target_m.tolist()
    assert position(by['eve', 0]) == eve.tolist()
    assert np.array_equal(by['dl_users', 0]['points'], SC.dl_users_m)
    assert np.array_equal(by['ul_users', 0]['points'], SC.ul_users_m)
    assert np.array_equal(by['eve_grid', 0]['points'], SC.eve_grid_m)
    for n in range(SC.n_tx):  # each antenna: its L positions, one per pulse, and the line through them
        assert np.array_equal(by['antenna_tx', n]['points'], tx[:, n])
        assert np.array_equal(by['trajectory_tx', n]['points'], tx[:, n])
        assert by['antenna_tx', n]['type'] == st.SPHERE_LIST and by['trajectory_tx', n]['type'] == st.LINE_STRIP
    for n in range(SC.n_rx):
        assert np.array_equal(by['antenna_rx', n]['points'], rx[:, n])
    for key, reg in (('tx', regions.tx), ('rx', regions.rx)):
        corners = by[f'region_{key}', 0]['points']
        assert corners[:, 0].min() == reg.x_lo and corners[:, 0].max() == reg.x_hi
        assert corners[:, 1].min() == reg.y_lo and corners[:, 1].max() == reg.y_hi
    # the decisions, sorted by label, stacked above Eve, coloured by outcome
    colour = {i: tuple(by['eve_decision', i]['color'].values()) for i in (0, 1)}
    assert colour[0] == pytest.approx(st.DECISION_COLOURS['true'])  # ca_cfar
    assert colour[1] == pytest.approx(st.DECISION_COLOURS['dummy'])  # paper
    assert by['eve_decision_label', 1]['text'] == 'paper: dummy'
    assert position(by['eve_decision', 0])[:2] == eve[:2].tolist()


def _decode(item):
    topic, msg_type, data = item
    return topic, cdr.decode(installed.definitions, data, msg_type)


def _feed(labels=('paper', 'paper_direct'), motion=None):
    motion = motion or SceneMotion.from_params(
        CONFIG,
        type(
            'P',
            (),
            dict(
                target_velocity_mps=[0.0] * 3,
                dl_users_velocity_mps=[0.0] * 3,
                ul_users_velocity_mps=[0.0] * 3,
                eve_velocity_mps=[0.0] * 3,
                cpi_period_s=0.0,
            ),
        ),
        'viz',
    )
    return StandardFeed(CONFIG, list(labels), motion, SC.eve_grid_m[4])


def test_a_cpi_without_a_dl_estimate_shows_nan_and_still_completes():
    """An empty measured list is no estimate (LinkReport.msg), not a malformed report: the CPI's
    dl_sinr_db goes out with NaN for every user (a gap in a plot), its design name still lets the
    scene out, and the CPI counts as shown."""
    feed = _feed(labels=('paper',))
    tx, rx = _design_positions()
    feed.design('d1', tx, rx, 0.5, {'psi_eve': 1.0})
    feed.detection('paper', 0, 'dummy')
    out = feed.link_report(0, np.zeros(0), 'd1')
    assert {topics.VIZ_DL_SINR_DB, topics.VIZ_SCENE} <= {t for t, _, _ in out}
    _, sinr = _decode(next(item for item in out if item[0] == topics.VIZ_DL_SINR_DB))
    assert len(sinr['data']) == SC.k_dl and all(math.isnan(v) for v in sinr['data'])
    assert feed.complete_through(1, images=False)


def test_feed_sends_each_cpis_messages_once_and_the_scene_when_all_is_in():
    feed = _feed()
    tx, rx = _design_positions()
    out = feed.bs_map(0, _power(0), 0.1, 'd1')
    assert [t for t, _, _ in out] == [topics.VIZ_BS_MAP_DB, topics.VIZ_BS_MAP_RGB]
    out = feed.eve_map('paper', 0, _power(1), 0.1, 'd1') + feed.detection('paper', 0, 'dummy')
    assert [t for t, _, _ in out] == [
        '/maisac/viz/eve/paper/map_db', '/maisac/viz/eve/paper/map_rgb', '/maisac/viz/eve/paper/decision'
    ]  # fmt: skip
    assert _decode(out[2])[1] == {'data': 2}
    out = feed.eve_map('paper_direct', 0, _power(2), 0.1, 'd1') + feed.detection('paper_direct', 0, 'true')
    assert topics.VIZ_SCENE not in [t for t, _, _ in out]  # the design is not in yet
    out = feed.design('d1', tx, rx, 0.5, {'psi_eve': 9.25})
    assert [t for t, _, _ in out] == [topics.VIZ_SCENE, topics.VIZ_PSI_E]
    _, scene = _decode(out[0])
    by = {(m['ns'], m['id']): m for m in scene['markers']}
    eve = by['eve', 0]['pose']['position']
    assert [eve['x'], eve['y'], eve['z']] == SC.eve_grid_m[4].tolist()  # where the channel put her
    assert np.array_equal(np.array([[q['x'], q['y'], q['z']] for q in by['antenna_rx', 2]['points']]), rx[:, 2])
    assert _decode(out[1])[1] == {'data': 9.25}
    assert feed.design('d1', tx, rx, 0.5, {}) == []  # a design once
    out = feed.link_report(0, np.array([4.0, 0.5]), 'd1')
    _, sinr = _decode(out[0])
    assert sinr['data'] == pytest.approx([10 * math.log10(4.0), 10 * math.log10(0.5)], abs=1e-12)
    assert feed.complete_through(1) and not feed.complete_through(2)
    # CPI 1: the scene waits for every Eve's decision and the design's name (no map needed)
    assert topics.VIZ_SCENE not in [t for t, _, _ in feed.detection('paper', 1, 'dummy')]
    assert topics.VIZ_SCENE not in [t for t, _, _ in feed.detection('paper_direct', 1, 'true')]
    again = feed.link_report(1, np.array([1.0, 1.0]), 'd1')
    scene_1 = _decode(next(item for item in again if item[0] == topics.VIZ_SCENE))[1]
    labels = sorted(m['text'] for m in scene_1['markers'] if m['ns'] == 'eve_decision_label')
    assert labels == ['paper: dummy', 'paper_direct: true']
    assert feed.complete_through(2, images=False) and not feed.complete_through(2)  # CPI 1 has no images
    feed.bs_map(1, _power(3), 0.2, 'd1')
    feed.eve_map('paper', 1, _power(4), 0.2, 'd1')
    assert not feed.complete_through(2)
    assert topics.VIZ_SCENE not in [t for t, _, _ in feed.eve_map('paper_direct', 1, _power(5), 0.2, 'd1')]
    assert feed.complete_through(2)  # the scene once, the images when they came
    assert feed.shown[topics.VIZ_SCENE] == 2 and feed.shown['/maisac/viz/eve/paper_direct/map_rgb'] == 2


def test_scene_encoder_gives_the_whole_messages_bytes():
    """The part before Eve written once per key, Eve's markers after it: the bytes of the whole
    MarkerArray encoded at once, for other decisions, another Eve and another design."""
    tx, rx = _design_positions()
    encoder = st.SceneEncoder()
    base = dict(target=SC.target_m, dl_users=SC.dl_users_m, ul_users=SC.ul_users_m, eve_grid=SC.eve_grid_m)
    regions = regions_for(0.5, CONFIG.geometry)
    for key, eve, decisions, p_tx in (
        ('a', SC.eve_grid_m[0], {'paper': 'dummy'}, tx),
        ('a', SC.eve_grid_m[0], {'paper': 'true', 'x': 'none'}, tx),
        ('a', SC.eve_grid_m[3], {}, tx),
        ('b', None, {'paper': 'other'}, tx * 2),
    ):
        frame = st.SceneFrame(0.0, eve=eve, tx=p_tx, rx=rx, regions=regions, decisions=decisions, **base)
        whole = cdr.encode(installed.definitions, st.MARKER_ARRAY_TYPE, points_as_messages(st.scene_markers(frame)))
        assert encoder.encode(frame, key) == whole, (key, decisions)


def test_feed_moves_eve_and_the_target_with_the_scene():
    params = type(
        'P',
        (),
        dict(
            target_velocity_mps=[1.0, 0.0, 0.0],
            dl_users_velocity_mps=[0.0] * 3,
            ul_users_velocity_mps=[0.0] * 3,
            eve_velocity_mps=[0.0, 2.0, 0.0],
            cpi_period_s=0.5,
        ),
    )
    motion = SceneMotion.from_params(CONFIG, params, 'viz')
    feed = StandardFeed(CONFIG, ['paper'], motion, [14.0, 0.0, 0.0])  # off the grid
    tx, rx = _design_positions()
    feed.design('d', tx, rx, 0.5, {'psi_eve': 1.0})
    feed.link_report(4, np.array([1.0, 1.0]), 'd')
    scene = next(item for item in feed.detection('paper', 4, 'other') if item[0] == topics.VIZ_SCENE)
    by = {(m['ns'], m['id']): m for m in _decode(scene)[1]['markers']}
    eve, target = by['eve', 0]['pose']['position'], by['target', 0]['pose']['position']
    assert [eve['x'], eve['y']] == pytest.approx([14.0, 2.0 * 4 * 0.5])
    assert [target['x'], target['y']] == pytest.approx([SC.target_m[0] + 4 * 0.5, SC.target_m[1]])


def test_feed_builds_nothing_nobody_watches_and_counts_it():
    """A topic without a subscriber gets nothing built (as the DD maps), and is not a CPI lost."""
    watched = {'/maisac/viz/eve/paper/map_db', topics.VIZ_PSI_E}
    feed = StandardFeed(CONFIG, ['paper'], _feed().motion, [14.0, 0.0, 0.0], watched=watched.__contains__)
    tx, rx = _design_positions()
    out = feed.design('d', tx, rx, 0.5, {'psi_eve': 2.0})
    out += feed.bs_map(0, _power(), 0.1, 'd') + feed.link_report(0, np.array([1.0, 2.0]), 'd')
    out += feed.eve_map('paper', 0, _power(1), 0.1, 'd') + feed.detection('paper', 0, 'dummy')
    assert sorted(t for t, _, _ in out) == sorted(watched)
    assert feed.complete_through(1)
