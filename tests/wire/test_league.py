"""Detector league on a recorded-format bag, against the library's reference CPI
(`simulation.cpi.simulate_cpi`) and against each detector run directly on independently formed maps,
for both Eves: the code-aware one and the reference-channel one (docs/model.md §9).

The bag is `tests.helpers.synthetic_run`'s: the recorder's format from the seeded emulation streams.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, decide
from maisac_ros.detectors.registry import available_detectors, make_detector
from maisac_ros.model.ddmap import dd_map, dd_map_with_reference
from maisac_ros.simulation.cpi import channel_cpi, simulate_cpi, transmit_cpi
from tests.helpers.synthetic_run import EVE_ACTUAL, LIVE_DETECTORS, LIVE_DIRECT, synthetic_run

DIRECT = load_config(overrides={'sensing.eve_reference': 'direct'})


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    return synthetic_run(tmp_path_factory.mktemp('league') / 'run.mcap')


def test_maps_match_library_reference(run):
    from maisac_ros.studies.league import eve_maps_from_bag

    maps = eve_maps_from_bag(run.bag, run.config)
    sc = run.config.scenario
    assert maps.maps.shape == (run.n_cpi * sc.n_eve, sc.delay_bins.size, sc.doppler_bins_hz.size)
    assert maps.skipped_incomplete == 0 and maps.skipped_no_code == 0
    for k, (cpi, r) in enumerate(zip(maps.cpis, maps.eve_index, strict=True)):
        ref = simulate_cpi(run.design, run.config, sc.eve_grid_m, run.seed, int(cpi))
        np.testing.assert_allclose(maps.maps[k], ref.eve_map[r], rtol=1e-12, atol=0)


def test_paper_detector_outcomes_equal_simulate_cpi(run):
    from maisac_ros.studies.league import eve_maps_from_bag, run_league

    res = run_league(eve_maps_from_bag(run.bag, run.config), run.config, ['paper'])
    sc = run.config.scenario
    expected = {o: 0 for o in OUTCOMES}
    for cpi in range(run.n_cpi):
        ref = simulate_cpi(run.design, run.config, sc.eve_grid_m, run.seed, cpi)
        for code in ref.eve.outcome:
            expected[OUTCOMES[int(code)]] += 1
    entry = res.entries[0]
    assert entry.counts == expected
    assert entry.trials == run.n_cpi * sc.n_eve
    assert abs(sum(entry.probabilities.values()) - 1) < 1e-12


def test_direct_maps_match_library_reference(run):
    from maisac_ros.studies.league import eve_maps_from_bag

    maps = eve_maps_from_bag(run.bag, run.config)
    sc = run.config.scenario
    assert maps.direct_maps.shape == maps.maps.shape and maps.skipped_no_reference == 0
    np.testing.assert_array_equal(maps.direct_cpis, maps.cpis)
    for k, (cpi, r) in enumerate(zip(maps.direct_cpis, maps.direct_eve_index, strict=True)):
        ref = simulate_cpi(run.design, DIRECT, sc.eve_grid_m, run.seed, int(cpi))
        np.testing.assert_allclose(maps.direct_maps[k], ref.eve_map[r], rtol=1e-12, atol=0)
        assert not np.allclose(maps.direct_maps[k], maps.maps[k])


def test_every_registered_detector_counts_by_hand(run):
    """Each detector, on either Eve's maps formed by an explicit per-CPI loop (no league code)."""
    from maisac_ros.studies.league import eve_maps_from_bag, run_league

    res = run_league(eve_maps_from_bag(run.bag, run.config), run.config)
    names = sorted(available_detectors())
    assert [e.label for e in res.entries] == names + [n + ' (direct)' for n in names]
    assert [e.reference for e in res.entries] == ['code'] * len(names) + ['direct'] * len(names)
    assert res.trials == res.trials_direct == run.n_cpi * run.config.scenario.n_eve
    sc = run.config.scenario
    # independent maps: the double loop over (cpi, point) of the channel's samples
    maps: dict[str, list] = {'code': [], 'direct': []}
    for cpi in range(run.n_cpi):
        _s_dl, x = transmit_cpi(run.design, run.config, run.seed, cpi)
        rx = channel_cpi(x, run.design, run.config, sc.eve_grid_m, run.seed, cpi)
        maps['code'] += [dd_map(rx['z_eve'][r], run.design.code, sc) for r in range(sc.n_eve)]
        maps['direct'] += [dd_map_with_reference(rx['z_eve'][r], rx['r_eve'][r], sc) for r in range(sc.n_eve)]
    for entry in res.entries:
        det = make_detector(entry.detector, run.config)
        expected = {o: 0 for o in OUTCOMES}
        for m in maps[entry.reference]:
            expected[OUTCOMES[int(decide(det, m[None], sc).outcome[0])]] += 1
        assert entry.counts == expected, entry.label


def test_a_bag_without_reference_samples_has_only_the_code_aware_eve(tmp_path):
    from maisac_ros.studies.league import eve_maps_from_bag, league_table, run_league

    r = synthetic_run(tmp_path / 'old.mcap', n_cpi=2, eve_indices=[1, 2], with_reference=False)
    maps = eve_maps_from_bag(r.bag, r.config)
    assert maps.direct_maps.shape[0] == 0 and maps.skipped_no_reference == 4
    res = run_league(maps, r.config, ['paper'])
    assert [e.label for e in res.entries] == ['paper'] and res.trials_direct == 0
    assert 'no reference-channel Eve' in league_table(res)


@pytest.mark.parametrize('eve_index', [None, EVE_ACTUAL])
def test_live_decisions_agree(run, eve_index):
    """Live decisions pair with their map's Eve index (through <ns>/dd_map) and agree."""
    from maisac_ros.studies.league import eve_maps_from_bag, run_league

    res = run_league(eve_maps_from_bag(run.bag, run.config, eve_index=eve_index), run.config)
    by = {(e.detector, e.reference): e for e in res.entries}
    for key in (*((n, 'code') for n in LIVE_DETECTORS), *((n, 'direct') for n in LIVE_DIRECT)):
        assert by[key].live_compared == run.n_cpi, key
        assert by[key].live_agree == run.n_cpi, key
    assert by['os_cfar', 'code'].live_compared == 0 and by['ca_cfar', 'direct'].live_compared == 0
    n_points = 1 if eve_index is not None else run.config.scenario.n_eve
    assert res.trials == run.n_cpi * n_points


def test_incomplete_cpi_is_skipped(tmp_path):
    from maisac_ros.studies.league import eve_maps_from_bag

    r = synthetic_run(tmp_path / 'drop.mcap', n_cpi=2, eve_indices=[1, 2], drop=(1, 2, 7))
    maps = eve_maps_from_bag(r.bag, r.config)
    assert maps.skipped_incomplete == 1
    assert sorted(zip(maps.cpis.tolist(), maps.eve_index.tolist(), strict=True)) == [(0, 1), (0, 2), (1, 1)]


def test_cli_league_writes_table_json_csv_png(run, tmp_path, capsys):
    from maisac_ros.commands.main import main

    assert (
        main(
            [
                'league',
                str(run.bag),
                '-o',
                str(tmp_path),
                '--detectors',
                'paper',
                'ca_cfar',
                '--param',
                'ca_cfar.pfa=0.001',
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert 'paper' in text and 'ca_cfar' in text and 'P(dummy)' in text and 'ca_cfar (direct)' in text
    data = json.loads((tmp_path / 'league.json').read_text())
    assert [d['detector'] for d in data['detectors']] == ['paper', 'ca_cfar', 'paper', 'ca_cfar']
    assert [d['reference'] for d in data['detectors']] == ['code', 'code', 'direct', 'direct']
    for d in data['detectors']:
        trials = data['trials'] if d['reference'] == 'code' else data['trials_direct']
        assert sum(d['counts'].values()) == d['trials'] == trials
        assert abs(sum(d[f'p_{o}'] for o in OUTCOMES) - 1) < 1e-12
    assert (tmp_path / 'league.csv').read_text().startswith('detector,trials,p_true')
    png = (tmp_path / 'league.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'


def test_cli_league_bad_input(tmp_path, run, capsys):
    from maisac_ros.commands.main import main

    assert main(['league', str(tmp_path / 'missing.mcap')]) == 2
    assert main(['league', str(run.bag), '--detectors', 'nope']) == 2
    assert main(['league', str(run.bag), '--param', 'pfa=1']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 3 and 'maisac league: error:' in err
