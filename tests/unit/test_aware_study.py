"""studies.aware_receiver: the receivers' comparison on the files `reproduce all` writes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import initial_design
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.storage.design_file import load_design, save_design
from maisac_ros.studies.aware_receiver import (
    design_comparison,
    markdown_tables,
    receiver_comparison,
    study_designs,
    with_bs_receiver,
)
from maisac_ros.studies.reproduce import design_path

RHOS = [0.3, 0.5]


def _fake_reproduce(config, out):
    """Designs where `reproduce all` puts them: moving Tx trajectories (so the receivers differ)."""
    rng = np.random.default_rng(1)
    for scheme in ('b1', 'b2', 'b3', 'proposed'):
        for rho in RHOS:
            d = initial_design(config, rho, 3, scheme=scheme)
            walk = np.cumsum(rng.uniform(-1e-3, 1e-3, d.p_tx.shape) * [1, 1, 0], axis=0)
            save_design(design_path(out, scheme, rho), replace(d, p_tx=d.p_tx + walk))


def test_with_bs_receiver_validates_and_changes_only_that_key():
    cfg = load_config()
    aware = with_bs_receiver(cfg, 'aware')
    assert aware.sensing.bs_receiver == 'aware' and cfg.sensing.bs_receiver == 'matched'
    assert aware.sha256 != cfg.sha256 and with_bs_receiver(aware, 'matched').sha256 == cfg.sha256
    with pytest.raises(MaisacInputError, match='sensing.bs_receiver'):
        with_bs_receiver(cfg, 'smart')


def test_receiver_comparison_is_a_paired_monte_carlo(tmp_path):
    cfg = load_config(overrides={'optimizer.rho_list': RHOS})
    _fake_reproduce(cfg, tmp_path)
    assert study_designs(cfg, tmp_path) == [(s, 0.5) for s in ('proposed', 'b1', 'b2', 'b3')] + [('proposed', 0.3)]
    records = receiver_comparison(cfg, tmp_path, trials=3, seed=5, quiet=True)
    assert len(records) == 5 * 2
    for rec in records:
        design = load_design(design_path(tmp_path, rec['scheme'], rec['rho']), cfg)
        want = monte_carlo(design, with_bs_receiver(cfg, rec['receiver']), trials_per_point=3, seed=5).probabilities()
        for key in ('p_bs_detect', 'p_bs_strongest_true', 'p_eve_true', 'p_eve_dummy', 'p_eve_dummy_se'):
            assert rec[key] == want[key], (rec['scheme'], rec['receiver'], key)
    matched = [r for r in records if r['receiver'] == 'matched']
    aware = [r for r in records if r['receiver'] == 'aware']
    assert [r['p_eve_dummy'] for r in matched] == [r['p_eve_dummy'] for r in aware]  # the same trials
    assert [r['sinr_bs_true'] for r in matched] != [r['sinr_bs_true'] for r in aware]
    text = markdown_tables(records, [])
    assert text.count('\n| b1 | 0.5 |') == 1 and text.count('| proposed | 0.3 |') == 1


def test_design_comparison_needs_designs_made_for_each_receiver(tmp_path):
    cfg = load_config(overrides={'optimizer.rho_list': RHOS})
    _fake_reproduce(cfg, tmp_path / 'matched')
    _fake_reproduce(cfg, tmp_path / 'aware')  # made with the matched config: refused
    with pytest.raises(MaisacInputError, match='made with sensing.bs_receiver: aware'):
        design_comparison(cfg, tmp_path / 'matched', tmp_path / 'aware', trials=1, quiet=True)
    _fake_reproduce(with_bs_receiver(cfg, 'aware'), tmp_path / 'aware')
    records = design_comparison(cfg, tmp_path / 'matched', tmp_path / 'aware', trials=2, quiet=True)
    assert sorted({r['designed_for'] for r in records}) == ['aware', 'matched'] and len(records) == 10
    assert '| proposed | 0.3 | aware |' in markdown_tables([], records)


def test_missing_designs_are_named(tmp_path):
    with pytest.raises(MaisacInputError, match='reproduce all'):
        study_designs(load_config(), tmp_path)
