"""What a design means (issue 18): `Config.problem_sha256` hashes the scenario, geometry and
sensing settings, not the optimiser's or the evaluation's; design files carry it beside the full
`config_sha256` (docs/model.md §8); compatibility checks (`design_matches`: `launch --design`,
`evaluate`, `plot-maps`, the optimizer node) use it, and old files without it are judged by the
full hash as before. `reproduce` still reuses a design only if every setting matches."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import PROBLEM_SECTIONS, _canonical, load_config
from maisac_ros.model.design import design_matches, initial_design
from maisac_ros.storage.design_file import load_design, save_design


@pytest.fixture(scope='module')
def cfg():
    return load_config()


def test_problem_hash_covers_scenario_geometry_sensing_only(cfg):
    same = [
        {'optimizer.method': 'gradient'},
        {'optimizer.weights.lambda_bs_thr': 5.0},
        {'optimizer.stage_iterations.hc': 1},
        {'optimizer.seed': 7},
        {'evaluation.seed': 9},
        {'evaluation.trials_per_point': 3},
        {'sensing.eve_reference': 'direct'},  # changes no design (unhashed in both)
    ]
    for o in same:
        other = load_config(overrides=o)
        assert other.problem_sha256 == cfg.problem_sha256, o
        assert (other.sha256 == cfg.sha256) == ('eve_reference' in str(o)), o  # the full hash does change
    for o in (
        {'scenario.p_sen': 0.3},
        {'scenario.target_m': [2.0, 10.0, 0.0]},
        {'geometry.d_min_tx_m': 0.004},
        {'sensing.sinr_bs_min': 5.0},
        {'sensing.bs_receiver': 'aware'},
    ):
        assert load_config(overrides=o).problem_sha256 != cfg.problem_sha256, o
    # an independent computation: sha256 of the canonical JSON of the three sections
    text = json.dumps({n: _canonical(getattr(cfg, n)) for n in ('scenario', 'geometry', 'sensing')}, sort_keys=True,
                      separators=(',', ':'))  # fmt: skip
    assert PROBLEM_SECTIONS == ('scenario', 'geometry', 'sensing')
    assert cfg.problem_sha256 == hashlib.sha256(text.encode()).hexdigest()


def test_design_files_carry_both_hashes_and_old_files_still_load(cfg, tmp_path):
    gradient = load_config(overrides={'optimizer.method': 'gradient'})
    design = initial_design(gradient, 0.2, 42)
    path = save_design(tmp_path / 'g.npz', design)
    back = load_design(path, cfg)
    assert back.config_sha256 == gradient.sha256 != cfg.sha256
    assert back.problem_sha256 == cfg.problem_sha256
    assert design_matches(back, cfg) and design_matches(back, gradient)
    assert not design_matches(back, load_config(overrides={'scenario.p_sen': 0.3}))
    # numbers unchanged: the same arrays and metrics as the design made with the paper config
    paper = initial_design(cfg, 0.2, 42)
    for a, b in ((back.w, paper.w), (back.p_tx, paper.p_tx), (back.p_rx, paper.p_rx), (back.code, paper.code)):
        np.testing.assert_array_equal(a, b)
    assert back.metrics == json.loads(json.dumps(paper.metrics))
    # a file from before problem_sha256: it loads, and the full hash decides as before
    old = tmp_path / 'old.npz'
    with np.load(path) as data:
        np.savez(old, **{k: data[k] for k in data.files if k != 'problem_sha256'})
    before = load_design(old, cfg)
    assert before.problem_sha256 == ''
    assert not design_matches(before, cfg) and design_matches(before, gradient)


def test_evaluate_warns_only_for_another_problem(cfg, tmp_path, monkeypatch, capsys):
    """Before: a design made with --set optimizer.method=gradient was 'made with another config'."""
    monkeypatch.chdir(tmp_path)
    assert main(['--set', 'optimizer.method=gradient', 'init-design', '--rho', '0.2', '-o', 'g.npz']) == 0
    assert main(['--set', 'scenario.p_sen=0.3', 'init-design', '--rho', '0.2', '-o', 'p.npz']) == 0
    capsys.readouterr()
    assert main(['evaluate', 'g.npz', '--json', 'g.json']) == 0
    out, err = capsys.readouterr()
    assert err == '' and '(made with a different config)' not in out
    report = json.loads((tmp_path / 'g.json').read_text())
    assert report['problem_matches'] is True and report['config_matches'] is False
    assert main(['evaluate', 'p.npz']) == 0
    _, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert line.startswith('maisac evaluate: warning: design p.npz was made with another config')
    assert 'scenario, geometry or sensing settings differ' in line
