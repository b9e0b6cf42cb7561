"""Bags recorded before the layout change (tests/data/bag_before_layout.mcap, the nodes of main at
50b1d19) and before the messages carried a run id (tests/data/bag_before_run_id.mcap, main at
95bfb68) still view and league: both decode with the bag's own schemas and read as run ''.
(Their replay into today's nodes: tests/ros/test_old_bag_replay.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.resources import project_root
from maisac_ros.storage.reader import bag_topics, decode_bag
from tests.helpers.rrd import read_rrd

OLD_BAGS = [project_root() / 'tests' / 'data' / name for name in ('bag_before_layout.mcap', 'bag_before_run_id.mcap')]
N_CPIS = 3
old_bags = pytest.mark.parametrize('old_bag', OLD_BAGS, ids=lambda p: p.stem)


@old_bags
def test_the_fixture_is_from_before_run_ids(old_bag):
    info = bag_topics(old_bag)
    assert 'run_id' not in info['/maisac/pulse']['schema']
    assert info['/maisac/pulse']['count'] == 48 and info['/maisac/eve/paper/detection']['count'] == N_CPIS


@old_bags
def test_league_of_an_old_bag_equals_its_live_decisions(old_bag):
    from maisac_ros.studies.league import eve_maps_from_bag, league_table, run_league

    config = load_config()
    maps = eve_maps_from_bag(old_bag, config)
    assert maps.run_id == '' and maps.other_runs == {}
    assert sorted(maps.cpis.tolist()) == list(range(N_CPIS)) and maps.skipped_incomplete == 0
    result = run_league(maps, config, ['paper', 'ca_cfar'])
    paper = next(e for e in result.entries if e.detector == 'paper')
    # the paper detector on the rebuilt maps decides as the live node did, CPI by CPI
    assert paper.trials == N_CPIS and paper.live_compared == N_CPIS and paper.live_agree == N_CPIS
    live = [m.data.outcome for m in decode_bag(old_bag) if m.topic == '/maisac/eve/paper/detection']
    assert sum(paper.counts.values()) == N_CPIS
    assert sorted(o for o, n in paper.counts.items() for _ in range(n)) == sorted(live)
    assert 'runs' not in league_table(result)


@old_bags
def test_view_of_an_old_bag(old_bag, tmp_path):
    from maisac_ros.viz.rerun import view_bag

    stats, _ = view_bag(old_bag, tmp_path / 'old.rrd', load_config())
    s = stats.summary()
    assert s['run_id'] == '' and s['other_runs'] == {}
    assert s['cpis'] >= N_CPIS and s['maps'] == {'bs': N_CPIS, 'eve': N_CPIS}
    assert s['detections'] == {'bs': N_CPIS, 'paper': N_CPIS}
    # the recording read back: each CPI's BS and Eve map, in dB, as the bag holds it
    sent = {
        (m.data.observer, int(m.data.cpi)): np.asarray(m.data.power).reshape(7, 7)
        for m in decode_bag(old_bag)
        if m.msg_type == 'maisac_msgs/msg/DDMap'
    }
    rrd = read_rrd(tmp_path / 'old.rrd')
    for observer in ('bs', 'eve'):
        tensors = {c: cols['Tensor:data'][0] for c, cols in rrd[f'/maps/{observer}/power_db'] if c is not None}
        assert sorted(tensors) == list(range(N_CPIS)), observer
        for cpi, t in tensors.items():
            np.testing.assert_allclose(
                np.reshape(t['buffer'], (7, 7)), 10 * np.log10(sent[observer, cpi]), rtol=1e-12, err_msg=observer
            )
