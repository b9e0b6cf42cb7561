"""The shipped config carries the paper's values; validation names the dotted key of a bad field."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
import yaml

from maisac_ros.config import config_from_dict, default_config_path, load_config
from maisac_ros.errors import MaisacInputError


@pytest.fixture(scope='module')
def cfg():
    return load_config()


def test_shipped_config_has_the_papers_values(cfg):
    sc = cfg.scenario
    assert (sc.n_tx, sc.n_rx, sc.n_pulses) == (6, 6, 16)
    assert sc.pri_s == 1e-4
    assert sc.wavelength_m == 0.01
    assert (sc.p_max, sc.p_sen, sc.noise_power, sc.rho_si) == (1.0, 0.2, 1e-3, 0.002)
    assert (sc.k_dl, sc.k_ul) == (2, 2)
    np.testing.assert_array_equal(sc.target_m, [8, 2, 0])
    np.testing.assert_array_equal(sc.dl_users_m, [[4, 7, 0], [5, -7, 0]])
    np.testing.assert_array_equal(sc.ul_users_m, [[-4.5, 6, 0], [-5, -6, 0]])
    np.testing.assert_array_equal(sc.alpha_dl, [0.18, 0.16])
    np.testing.assert_array_equal(sc.alpha_ul, [0.20, 0.17])
    np.testing.assert_array_equal(sc.ul_power, [5e-5, 5e-5])
    assert sc.true_bin == (5, 0.0) and sc.dummy_bin == (1, 1250.0)
    np.testing.assert_array_equal(sc.delay_bins, np.arange(7))
    np.testing.assert_array_equal(sc.doppler_bins_hz, [-1875, -1250, -625, 0, 625, 1250, 1875])
    # Doppler spacing 1/(L T_r) = 625 Hz (docs/model.md §4)
    np.testing.assert_allclose(np.diff(sc.doppler_bins_hz), 1 / (sc.n_pulses * sc.pri_s))
    assert sc.true_index == (5, 3) and sc.dummy_index == (1, 5)
    assert sc.signals_before_cpi == 'cyclic' and sc.echo_tx_state == 'rx' and sc.code_seed == 42


def test_eve_grid_is_4x4_x_major(cfg):
    eve = cfg.scenario.eve_grid_m
    assert eve.shape == (16, 3)
    xs, ys = np.linspace(12, 16, 4), np.linspace(-4, 4, 4)
    expected = np.array([[x, y, 0.0] for x in xs for y in ys])
    np.testing.assert_allclose(eve, expected)
    assert cfg.scenario.n_eve == 16


def test_other_sections_have_the_papers_values(cfg):
    geo, sen, opt = cfg.geometry, cfg.sensing, cfg.optimizer
    assert (geo.total_area_m2, geo.region_gap_m) == (0.08, 0.02)
    assert (geo.d_min_tx_m, geo.d_min_rx_m, geo.max_step_tx_m, geo.max_step_rx_m) == (0.01, 0.01, 0.012, 0.012)
    assert geo.tolerance_m == 1e-9
    assert sen.sinr_bs_min == 4.0
    np.testing.assert_array_equal(sen.sinr_dl_min, [0.1, 0.1])
    assert (sen.beta_th, sen.guard, sen.ring, sen.omega, sen.epsilon) == (2.0, (1, 1), (2, 2), 0.7, 1e-12)
    assert sen.bs_receiver == 'matched'  # the paper's receiver is the default (docs/model.md §9)
    assert cfg.evaluation.trials_per_point == 50
    assert opt.seed == 42 and opt.random_starts == 2 and opt.n_b == 5 and opt.powell_maxiter == 60
    assert dict(opt.stage_iterations) == {'mws': 4, 'hc': 4, 'edd': 3, 'bcp': 3}
    assert (opt.step_m, opt.min_step_m, opt.mu_bs, opt.mu_dl) == (0.006, 0.001, 1000.0, 500.0)
    assert dict(opt.preserve) == {'margin': 0.85, 'dominance': 0.85, 'threshold': 0.80, 'peak': 0.80}
    np.testing.assert_allclose(opt.rho_list, np.arange(1, 11) / 10)


def test_config_arrays_are_read_only(cfg):
    with pytest.raises(ValueError):
        cfg.scenario.target_m[0] = 1.0


BAD_FIELDS = [
    # (override, dotted key the error must name)
    ({'scenario.p_max': -1.0}, 'scenario.p_max'),
    ({'scenario.noise_power': -1e-3}, 'scenario.noise_power'),
    ({'scenario.ul_power': [5e-5, -5e-5]}, 'scenario.ul_power'),
    ({'scenario.p_sen': 1.0}, 'scenario.p_sen'),  # p_sen == p_max
    ({'scenario.p_sen': 1.5}, 'scenario.p_sen'),  # p_sen > p_max
    ({'scenario.dl_users_m': [[4.0, 7.0], [5.0, -7.0]]}, 'scenario.dl_users_m'),
    ({'scenario.dl_users_m': [4.0, 7.0, 0.0]}, 'scenario.dl_users_m'),
    ({'scenario.alpha_dl': [0.18]}, 'scenario.alpha_dl'),
    ({'scenario.alpha_dl': [0.18, 0.16, 0.1]}, 'scenario.alpha_dl'),
    ({'scenario.n_tx': 6.5}, 'scenario.n_tx'),
    ({'scenario.n_tx': '6'}, 'scenario.n_tx'),
    ({'scenario.n_tx': True}, 'scenario.n_tx'),
    ({'scenario.true_bin': [5, 100.0]}, 'scenario.true_bin'),  # Doppler off the grid
    ({'scenario.true_bin': [9, 0.0]}, 'scenario.true_bin'),  # lag off the grid
    ({'scenario.dummy_bin': [1, 1000.0]}, 'scenario.dummy_bin'),
    ({'scenario.foo': 1}, 'scenario.foo'),  # unknown key
    ({'sensing.bogus': 1}, 'sensing.bogus'),
    ({'scenario.eve_grid.nz': 1}, 'scenario.eve_grid.nz'),
    ({'scenario.signals_before_cpi': 'wrap'}, 'scenario.signals_before_cpi'),
    ({'scenario.echo_tx_state': 'both'}, 'scenario.echo_tx_state'),
    ({'sensing.bs_receiver': 'smart'}, 'sensing.bs_receiver'),
    ({'sensing.bs_receiver': 1}, 'sensing.bs_receiver'),
    ({'sensing.beta_th': 0.0}, 'sensing.beta_th'),
    ({'sensing.beta_th': -2.0}, 'sensing.beta_th'),
    ({'sensing.omega': 1.5}, 'sensing.omega'),
    ({'sensing.omega': -0.1}, 'sensing.omega'),
    ({'optimizer.beam.n_b': 3}, 'optimizer.beam.n_b'),  # < K_dl + 2
    ({'optimizer.beam.n_b': 7}, 'optimizer.beam.n_b'),  # > N_tx
    ({'optimizer.beam.evaluation': 'fast'}, 'optimizer.beam.evaluation'),  # numpy | compiled
    ({'optimizer.gradient.evaluation': 'fast'}, 'optimizer.gradient.evaluation'),  # numpy | compiled
]


@pytest.mark.parametrize('override, key', BAD_FIELDS, ids=[f'{k}={next(iter(o.values()))!r}' for o, k in BAD_FIELDS])
def test_validation_names_the_dotted_key(override, key):
    with pytest.raises(MaisacInputError) as info:
        load_config(overrides=override)
    err = info.value
    assert err.field == key
    msg = str(err)
    assert msg.startswith(key + ':')
    assert 'must be' in msg and '\n' not in msg


def test_unknown_top_level_key_and_section():
    data = yaml.safe_load(default_config_path().read_text())
    bad = copy.deepcopy(data)
    bad['extras'] = {'a': 1}
    with pytest.raises(MaisacInputError) as info:
        config_from_dict(bad)
    assert info.value.field == 'extras'
    with pytest.raises(MaisacInputError) as info:
        load_config(overrides={'nosuch.section.key': 1})
    assert 'nosuch.section.key' in str(info.value)


def test_missing_key_is_named():
    data = yaml.safe_load(default_config_path().read_text())
    del data['sensing']['omega']
    with pytest.raises(MaisacInputError) as info:
        config_from_dict(data)
    assert info.value.field == 'sensing.omega'


def test_valid_overrides_are_applied():
    cfg = load_config(overrides={'scenario.p_sen': 0.3, 'sensing': {'omega': 0.5}})
    assert cfg.scenario.p_sen == 0.3 and cfg.sensing.omega == 0.5
    assert cfg.sensing.beta_th == 2.0  # nested override keeps the rest of the section


def test_sha256_changes_with_an_override_and_is_stable_otherwise(cfg):
    again = load_config()
    assert again.sha256 == cfg.sha256
    assert re.fullmatch('[0-9a-f]{64}', cfg.sha256), cfg.sha256  # a SHA-256 in hex, as the files show it
    assert load_config(overrides={'scenario.p_sen': 0.2}).sha256 == cfg.sha256  # same value, same hash
    changed = {
        load_config(overrides=o).sha256
        for o in ({'scenario.p_sen': 0.3}, {'sensing.omega': 0.6}, {'evaluation.seed': 7}, {'scenario.n_pulses': 32})
    }
    assert cfg.sha256 not in changed and len(changed) == 4


def test_bs_receiver_is_hashed_except_at_its_default(cfg):
    """sensing.bs_receiver changes designs, so 'aware' changes the hash; 'matched' (the default)
    hashes as if the key did not exist, so designs made before the option keep their hash."""
    import hashlib
    import json
    from dataclasses import fields

    from maisac_ros.config import _canonical

    aware = load_config(overrides={'sensing.bs_receiver': 'aware'})
    assert aware.sha256 != cfg.sha256
    # the world changes no design: not hashed either (docs/model.md §11)
    sections = {f.name: _canonical(getattr(cfg, f.name)) for f in fields(cfg) if f.name not in ('raw', 'world')}
    assert 'bs_receiver' not in sections['sensing'] and 'omega' in sections['sensing']
    text = json.dumps(sections, sort_keys=True, separators=(',', ':'))
    assert hashlib.sha256(text.encode()).hexdigest() == cfg.sha256
    assert _canonical(aware.sensing)['bs_receiver'] == 'aware'


def test_extends_merges_a_partial_file_over_its_base(tmp_path):
    from maisac_ros.config import default_config_path

    base = default_config_path()
    child = tmp_path / 'child.yaml'
    child.write_text(f'extends: {base}\nscenario:\n  p_sen: 0.3\n')
    cfg = load_config(child)
    assert cfg.scenario.p_sen == 0.3 and cfg.scenario.n_tx == 6
    assert cfg.sha256 == load_config(overrides={'scenario.p_sen': 0.3}).sha256
    shipped = load_config(base.parent / 'bs_margin.yaml')
    assert shipped.optimizer.weights['lambda_bs_thr'] == 5.0
    # only that weight differs from the paper's settings
    assert shipped.sha256 == load_config(overrides={'optimizer.weights.lambda_bs_thr': 5.0}).sha256


def test_extends_cycle_is_a_clear_error(tmp_path):
    a, b = tmp_path / 'a.yaml', tmp_path / 'b.yaml'
    a.write_text('extends: b.yaml\n')
    b.write_text('extends: a.yaml\n')
    with pytest.raises(MaisacInputError, match='extends'):
        load_config(a)


def test_a_config_file_holds_only_the_keys_it_changes(tmp_path, monkeypatch, capsys):
    """Issue 18: a file with one key, used from a folder outside the project, is laid over the
    shipped config/paper.yaml (before: `scenario.wavelength_m: must be present`); `extends:
    paper.yaml` finds the shipped file from any folder (before: `paper.yaml: No such file or
    directory`). Both are the same config, with the hash of `--set` of that key."""
    from maisac_ros.commands.main import main

    only = tmp_path / 'only.yaml'
    only.write_text('scenario:\n  p_sen: 0.3\n')
    extends = tmp_path / 'extends.yaml'
    extends.write_text('extends: paper.yaml\nscenario:\n  p_sen: 0.3\n')
    margin = tmp_path / 'margin.yaml'
    margin.write_text('extends: bs_margin.yaml\n')
    want = load_config(overrides={'scenario.p_sen': 0.3})
    assert load_config(only).sha256 == load_config(extends).sha256 == want.sha256
    assert load_config(only).scenario.n_tx == 6
    assert load_config(margin).sha256 == load_config(default_config_path().parent / 'bs_margin.yaml').sha256
    empty = tmp_path / 'empty.yaml'
    empty.write_text('# nothing changed\n')
    assert load_config(empty).sha256 == load_config().sha256
    # the CLI, from that folder, with the path as typed
    from maisac_ros.storage.design_file import load_design

    monkeypatch.chdir(tmp_path)
    for name in ('only.yaml', 'extends.yaml'):
        (tmp_path / 'd.npz').unlink(missing_ok=True)
        assert main(['--config', name, 'init-design', '--rho', '0.5', '-o', 'd.npz']) == 0, capsys.readouterr().err
        assert load_design(tmp_path / 'd.npz').config_sha256 == want.sha256
    # a base that is neither beside the file nor shipped, and a typo: one line naming it
    bad = tmp_path / 'bad.yaml'
    bad.write_text('extends: nope.yaml\n')
    with pytest.raises(MaisacInputError, match=r'extends: must be a config file beside it or a shipped one'):
        load_config(bad)
    typo = tmp_path / 'typo.yaml'
    typo.write_text('scenario:\n  p_senn: 0.3\n')
    with pytest.raises(MaisacInputError, match=r'scenario.p_senn: must be a known key of scenario'):
        load_config(typo)


def test_a_missing_key_says_how_to_write_a_partial_file():
    data = yaml.safe_load(default_config_path().read_text())
    del data['scenario']['wavelength_m']
    with pytest.raises(MaisacInputError, match='a config file needs only the keys it changes'):
        config_from_dict(data)
