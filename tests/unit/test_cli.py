"""`maisac init-design | evaluate | plot-maps` end to end, and one-line errors with exit status 2."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse
from maisac_ros.model.geometry import check_constraints, regions_for
from maisac_ros.model.surrogates import dl_sinr
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.storage.design_file import load_design, save_design

CONSTRAINT_KEYS = ('1a', '1b', '1c', '1d', '1e', 'power', 'sinr_bs', 'sinr_dl')


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert 'Traceback' not in err and lines[0].startswith('maisac ') and 'error:' in lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture()
def design_file(tmp_path, capsys):
    path = tmp_path / 'b1.npz'
    code, out, err = run(capsys, 'init-design', '--rho', '0.5', '--seed', '7', '-o', str(path))
    assert code == 0 and err == '' and path.is_file()
    # the line names the file and the design's figures, as a fresh analysis of the file gives them
    config = load_config()
    d = load_design(path, config)
    s = analyse(d.w, d.p_tx, d.p_rx, config, DDKernel.build(d.code, config.scenario)).surrogates
    feasible = (
        not check_constraints(d.p_tx, d.p_rx, regions_for(0.5, config.geometry), config.geometry)
        and bool(s.sinr_bs_true >= config.sensing.sinr_bs_min)
        and bool(np.all(dl_sinr(d.w, d.p_tx, config.scenario) >= config.sensing.sinr_dl_min))
    )
    assert out == (
        f'wrote {path}: scheme b1, rho=0.5, seed=7, SINR_BS={float(s.sinr_bs_true):.3f}, '
        f'Psi_E={float(s.psi_eve):.3f}, feasible={feasible}\n'
    )
    return path


def test_init_design_then_evaluate_json_round_trip(tmp_path, capsys, design_file):
    cfg = load_config()
    out_json = tmp_path / 'report.json'
    code, out, err = run(capsys, 'evaluate', str(design_file), '--json', str(out_json))
    assert code == 0 and err == ''
    assert 'SINR_BS' in out
    r = json.loads(out_json.read_text())

    assert np.shape(r['expected_map_bs']) == (7, 7)
    assert np.shape(r['expected_map_eve']) == (16, 7, 7)
    for key in ('sinr_eve_true', 'sinr_eve_dummy'):
        assert np.shape(r[key]) == (16,)
    for key in ('sinr_bs_true', 'psi_eve', 'delta_dom', 'delta_thr', 'delta_pk', 'xi_bs', 'pi_bs', 'theta_bs'):
        assert isinstance(r[key], float), key
    assert np.shape(r['sinr_dl']) == (16, 2)
    assert set(CONSTRAINT_KEYS) <= set(r['violations'])
    assert r['scheme'] == 'b1' and r['rho'] == 0.5 and r['seed'] == 7 and r['config_matches'] is True
    assert not any(k.startswith('p_eve') for k in r)

    # the numbers are those of a fresh analysis of the loaded design
    d = load_design(design_file, cfg)
    a = analyse(d.w, d.p_tx, d.p_rx, cfg, DDKernel.build(d.code, cfg.scenario))
    s = a.surrogates
    np.testing.assert_allclose(r['expected_map_bs'], a.bs_map, rtol=1e-12)
    np.testing.assert_allclose(r['expected_map_eve'], a.eve_maps, rtol=1e-12)
    for key in (
        'sinr_bs_true',
        'sinr_eve_true',
        'sinr_eve_dummy',
        'psi_eve',
        'delta_dom',
        'delta_thr',
        'delta_pk',
        'xi_bs',
        'pi_bs',
        'theta_bs',
    ):
        np.testing.assert_allclose(r[key], getattr(s, key), rtol=1e-12, err_msg=key)
    np.testing.assert_allclose(r['sinr_dl'], dl_sinr(d.w, d.p_tx, cfg.scenario), rtol=1e-12)
    np.testing.assert_allclose(r['power'], np.sum(np.abs(d.w) ** 2) + cfg.scenario.p_sen, rtol=1e-12)
    np.testing.assert_allclose(r['power'], cfg.scenario.p_max, rtol=1e-12)  # matched W at full power
    geometric = check_constraints(d.p_tx, d.p_rx, regions_for(d.rho, cfg.geometry), cfg.geometry)
    assert geometric == [] and all(r['violations'][k] == [] for k in ('1a', '1b', '1c', '1d', '1e'))
    assert bool(r['violations']['sinr_bs']) == bool(s.sinr_bs_true < cfg.sensing.sinr_bs_min)
    # the design file carries the same metrics it was saved with
    np.testing.assert_allclose(d.metrics['psi_eve'], r['psi_eve'], rtol=1e-12)


def test_evaluate_with_trials_reports_probabilities(tmp_path, capsys, design_file):
    cfg = load_config()
    out_json = tmp_path / 'mc.json'
    code, out, err = run(capsys, 'evaluate', str(design_file), '--trials', '5', '--seed', '11', '--json', str(out_json))
    assert code == 0 and err == '' and 'Monte Carlo' in out
    r = json.loads(out_json.read_text())
    for name in ('true', 'dummy', 'other', 'none'):
        assert f'p_eve_{name}' in r and f'p_eve_{name}_se' in r
    assert 'p_bs_detect' in r and 'p_bs_detect_se' in r and r['trials'] == 80
    expected = monte_carlo(load_design(design_file, cfg), cfg, trials_per_point=5, seed=11).probabilities()
    for key, value in expected.items():
        assert r[key] == value, key
    assert len(r['per_point']) == 16


def test_plot_maps_writes_a_png(tmp_path, capsys, design_file):
    png = tmp_path / 'figs' / 'maps.png'
    code, _out, err = run(capsys, 'plot-maps', str(design_file), '-o', str(png))
    assert code == 0 and err == ''
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 1000


def test_corrupt_files_exit_2_with_one_line(tmp_path, capsys, design_file):
    garbage = tmp_path / 'garbage.npz'
    garbage.write_bytes(b'this is not a zip file at all')
    assert_one_line_error(*run(capsys, 'evaluate', str(garbage))[::2], 'garbage.npz')
    truncated = tmp_path / 'truncated.npz'
    truncated.write_bytes(design_file.read_bytes()[:300])
    assert_one_line_error(*run(capsys, 'evaluate', str(truncated))[::2], 'truncated.npz')
    assert_one_line_error(*run(capsys, 'evaluate', str(tmp_path / 'missing.npz'))[::2], 'missing.npz')
    assert_one_line_error(*run(capsys, 'plot-maps', str(garbage), '-o', str(tmp_path / 'x.png'))[::2])
    partial = tmp_path / 'partial.npz'
    with np.load(design_file) as data:
        np.savez(partial, **{k: data[k] for k in data.files if k != 'code_re'})
    assert_one_line_error(*run(capsys, 'evaluate', str(partial))[::2], 'code_re')


def _rewrite(src: Path, dst: Path, **changes) -> Path:
    with np.load(src) as data:
        arrays = {k: data[k] for k in data.files}
    arrays.update(changes)
    np.savez(dst, **arrays)
    return dst


def test_wrong_shape_design_exits_2(tmp_path, capsys, design_file):
    with np.load(design_file) as data:
        p_tx, w_re, w_im = data['P_tx'], data['W_re'], data['W_im']
    five = _rewrite(design_file, tmp_path / 'n5.npz', P_tx=p_tx[:, :5])  # P_tx with N = 5, W with 6 rows
    assert_one_line_error(*run(capsys, 'evaluate', str(five))[::2], 'n5.npz')
    both = _rewrite(design_file, tmp_path / 'n5b.npz', P_tx=p_tx[:, :5], W_re=w_re[:5], W_im=w_im[:5])
    code, _, err = run(capsys, 'evaluate', str(both))  # consistent, but not the config's N
    assert_one_line_error(code, err, 'W', '(6, 2)')
    flat = _rewrite(design_file, tmp_path / 'flat.npz', P_tx=p_tx.reshape(16, -1))
    assert_one_line_error(*run(capsys, 'evaluate', str(flat))[::2], 'P_tx')
    nan = p_tx.copy()
    nan[0, 0, 0] = np.nan
    assert_one_line_error(
        *run(capsys, 'evaluate', str(_rewrite(design_file, tmp_path / 'nan.npz', P_tx=nan)))[::2], 'finite'
    )


@pytest.mark.parametrize('rho', ['-1', '0', 'nan', 'inf', '101'])
def test_bad_rho_exits_2(tmp_path, capsys, rho):
    out = tmp_path / 'd.npz'
    assert_one_line_error(*run(capsys, 'init-design', f'--rho={rho}', '-o', str(out))[::2], 'rho')
    assert not out.exists()


def test_rho_not_a_number_exits_2_without_traceback(tmp_path, capsys):
    code, _, err = run(capsys, 'init-design', '--rho', 'abc', '-o', str(tmp_path / 'd.npz'))  # a usage error
    assert_one_line_error(code, err, 'argument --rho', '(0, 100]', "'abc'")


def test_region_too_small_exits_2(tmp_path, capsys):
    code, _, err = run(
        capsys, '--set', 'geometry.d_min_rx_m=0.05', 'init-design', '--rho', '0.1', '-o', str(tmp_path / 'd.npz')
    )
    assert_one_line_error(code, err, 'C_r', 'd_min')


def test_bad_config_override_exits_2(tmp_path, capsys):
    code, _, err = run(capsys, '--set', 'sensing.omega=2', 'init-design', '--rho', '0.5', '-o', str(tmp_path / 'd.npz'))
    assert_one_line_error(code, err, 'sensing.omega')


def test_design_breaking_1a_is_evaluated_and_reported(tmp_path, capsys, design_file):
    cfg = load_config()
    d = load_design(design_file, cfg)
    reg = regions_for(d.rho, cfg.geometry)
    p_tx = d.p_tx.copy()
    p_tx[:, 0, 0] = reg.tx.x_hi + 0.003  # antenna 0 parked 3 mm outside C_t at every pulse
    bad = save_design(tmp_path / 'outside.npz', replace(d, p_tx=p_tx))
    out_json = tmp_path / 'outside.json'
    code, out, err = run(capsys, 'evaluate', str(bad), '--json', str(out_json))
    assert code == 0 and err == ''
    assert 'VIOLATED' in out and '1a' in out
    r = json.loads(out_json.read_text())
    assert len(r['violations']['1a']) == 16 and r['feasible'] is False
    assert all('tx antenna(s) (0,)' in v for v in r['violations']['1a'])


def test_bad_bs_receiver_exits_2(capsys, design_file):
    code, _, err = run(capsys, '--set', 'sensing.bs_receiver=smart', 'evaluate', str(design_file))
    assert_one_line_error(code, err, 'sensing.bs_receiver', 'matched|aware')


def test_evaluate_with_the_aware_receiver_keeps_its_keys(tmp_path, capsys, design_file):
    """`--set sensing.bs_receiver=aware`: the same JSON keys, describing that receiver."""
    cfg = load_config(overrides={'sensing.bs_receiver': 'aware'})
    d = load_design(design_file, cfg)
    rng = np.random.default_rng(4)  # a moving Tx array, so the two receivers differ
    moving = save_design(
        tmp_path / 'moving.npz', replace(d, p_tx=d.p_tx + rng.uniform(-1e-3, 1e-3, d.p_tx.shape) * [1, 1, 0])
    )
    reports = {}
    for receiver in ('matched', 'aware'):
        out_json = tmp_path / f'{receiver}.json'
        code, _out, err = run(
            capsys,
            '--set',
            f'sensing.bs_receiver={receiver}',
            'evaluate',
            str(moving),
            '--trials',
            '5',
            '--json',
            str(out_json),
        )
        assert code == 0, err
        # the design was made under the default (matched) config: under the aware one it is
        # evaluated with a one-line warning that its config differs
        warning = (
            f'maisac evaluate: warning: design {moving} was made with another config (its scenario, geometry or '
            f'sensing settings differ: problem_sha256 {load_design(moving).problem_sha256[:12]}, the loaded config '
            f'has {cfg.problem_sha256[:12]}); evaluating it under the loaded config\n'
        )
        assert err == ('' if receiver == 'matched' else warning), err
        reports[receiver] = json.loads(out_json.read_text())
    assert reports['matched'].keys() == reports['aware'].keys()
    r = reports['aware']
    expected = monte_carlo(load_design(moving, cfg), cfg, trials_per_point=5).probabilities()
    for key, value in expected.items():
        assert r[key] == value, key
    a = analyse(d.w, load_design(moving, cfg).p_tx, d.p_rx, cfg, DDKernel.build(d.code, cfg.scenario))
    np.testing.assert_allclose(r['expected_map_bs'], a.bs_map, rtol=1e-12)
    np.testing.assert_allclose(r['sinr_bs_true'], a.surrogates.sinr_bs_true, rtol=1e-12)
    assert r['sinr_bs_true'] != reports['matched']['sinr_bs_true']
    assert r['psi_eve'] == reports['matched']['psi_eve']  # Eve is the same
