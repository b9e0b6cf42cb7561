"""`maisac reproduce` on a reduced budget, its designs on a local Dask cluster (2 jobs): files, record
keys, each record's probabilities against the Monte Carlo of its design, reuse on re-run."""

import json

import pytest

from maisac_ros.config import load_config
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.storage.design_file import load_design
from maisac_ros.studies.reproduce import RESULT_KEYS, reproduce

SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
}


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('repro')
    config = load_config(overrides=SMALL)
    records = reproduce(config, 'all', out, rho_list=[0.3], jobs=2, trials=4, quiet=True)
    return config, out, records


def test_outputs_and_records(run):
    config, out, records = run
    # 'all' adds rho = 0.5 for Fig. 2
    assert sorted({(r['scheme'], r['rho']) for r in records}) == sorted(
        (s, rho) for s in ('proposed', 'b1', 'b2', 'b3') for rho in (0.3, 0.5)
    )
    saved = json.loads((out / 'results.json').read_text())
    assert saved == records
    header = (out / 'results.csv').read_text().splitlines()[0].split(',')
    assert header == list(RESULT_KEYS)
    for rec in records:
        d = load_design(out / rec['design'], config)
        assert d.scheme == rec['scheme'] and d.rho == rec['rho'] and d.config_sha256 == config.sha256
        # the record's probabilities and standard errors are the Monte Carlo of its design, here
        want = monte_carlo(d, config, trials_per_point=4).probabilities()
        for key in ('p_eve_true', 'p_eve_dummy', 'p_eve_other', 'p_eve_none', 'p_bs_detect'):
            assert (rec[key], rec[key + '_se']) == (want[key], want[key + '_se']), (rec['scheme'], rec['rho'], key)
        assert abs(sum(rec[k] for k in ('p_eve_true', 'p_eve_dummy', 'p_eve_other', 'p_eve_none')) - 1) < 1e-12
    for name in ('fig2.png', 'fig3a.png', 'fig3b.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_rerun_reuses_designs_with_the_same_config_hash(run):
    config, out, records = run
    again = reproduce(config, 'all', out, rho_list=[0.3], jobs=1, trials=4, quiet=True)
    assert all(r['reused'] for r in again)
    assert [r['p_eve_dummy'] for r in again] == [r['p_eve_dummy'] for r in records]
    changed = load_config(overrides={**SMALL, 'scenario.p_sen': 0.25})
    third = reproduce(changed, 'fig2', out, jobs=1, trials=4, quiet=True)
    assert not any(r['reused'] for r in third)
