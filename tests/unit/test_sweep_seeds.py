"""`maisac reproduce --seeds N`: the acceptance list over seeds on hand-made tables, the spread over
seeds against numpy, and a small end-to-end run whose first seed equals single-seed `reproduce`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.studies.over_seeds import acceptance_over_seeds, seed_spread
from maisac_ros.studies.reproduce import reproduce

SMALL_SET = [
    '--set',
    'optimizer.stage_iterations={mws: 1, hc: 1, edd: 1, bcp: 1}',
    '--set',
    'optimizer.random_starts=1',
    '--set',
    'optimizer.beam.powell_maxiter=2',
]
SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
}


def row(scheme, rho, seed, dummy, true=0.0, pd=0.0):
    return {'scheme': scheme, 'rho': rho, 'seed': seed, 'p_eve_dummy': dummy, 'p_eve_true': true, 'p_bs_detect': pd}


def test_acceptance_counts_seeds_and_rhos():
    rhos, seeds = (0.2, 0.3, 0.6), (0, 1, 2)
    rows = []
    for seed in seeds:
        for rho in rhos:
            # seed 1 at rho 0.2: P(dummy) = P(true) (not >); seed 2 at rho 0.6: b2 beats the proposed design
            dummy, true = (0.5, 0.5) if (seed, rho) == (1, 0.2) else (0.9, 0.05)
            rows.append(row('proposed', rho, seed, dummy, true, pd=0.95 if seed != 0 else 0.9 - 1e-12))
            rows.append(row('b1', rho, seed, 0.1))
            rows.append(row('b2', rho, seed, 0.95 if (seed, rho) == (2, 0.6) else 0.01))
            rows.append(row('b3', rho, seed, 0.2))
    acc = acceptance_over_seeds(rows, seeds, rhos)
    c = acc['dummy_over_true']
    assert (c['holds'], c['seeds']) == (2, 3) and c['per_seed'] == {0: True, 1: False, 2: True}
    assert c['per_rho'] == {0.2: 2 / 3, 0.3: 1.0, 0.6: 1.0}
    c = acc['proposed_over_benchmarks']  # rho 0.2 is outside [0.3, 0.6]: not part of it
    assert c['holds'] == 2 and c['per_seed'] == {0: True, 1: True, 2: False}
    assert c['per_rho'] == {0.3: 1.0, 0.6: 2 / 3}
    c = acc['bs_detection']
    assert c['holds'] == 2 and c['per_seed'] == {0: False, 1: True, 2: True}
    none = acceptance_over_seeds([r for r in rows if r['rho'] == 0.2], seeds, (0.2,))
    assert none['proposed_over_benchmarks']['holds'] is None


def test_seed_spread_against_numpy():
    rng = np.random.default_rng(3)
    values = rng.uniform(size=(2, 5))  # (rho, seed)
    rows = [
        {'scheme': 'b1', 'rho': rho, 'seed': s, 'p_eve_dummy': float(values[i, s])}
        for i, rho in enumerate((0.7, 0.3))
        for s in range(5)
    ]
    spread = seed_spread(rows, keys=('p_eve_dummy',))
    assert [r['rho'] for r in spread] == [0.3, 0.7]
    for r, v in zip(spread, values[::-1], strict=True):
        assert r['seeds'] == 5
        assert (r['p_eve_dummy_mean'], r['p_eve_dummy_std'], r['p_eve_dummy_min'], r['p_eve_dummy_max']) == (
            float(v.mean()),
            float(v.std()),
            float(v.min()),
            float(v.max()),
        )


def test_reproduce_seeds_end_to_end(tmp_path, capsys):
    out = tmp_path / 'seeds'
    code = main(
        [
            *SMALL_SET,
            'reproduce',
            'fig3',
            '--seeds',
            '2',
            '--rho-list',
            '0.3',
            '0.5',
            '--trials',
            '3',
            '--jobs',
            '1',
            '--out',
            str(out),
            '--quiet',
        ]
    )
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert 'of 2 seeds' in stdout and '16 tasks' in stdout
    rows = json.loads((out / 'seeds' / 'results.json').read_text())
    assert sorted({(r['scheme'], r['rho'], r['seed']) for r in rows}) == sorted(
        (s, rho, seed) for s in ('proposed', 'b1', 'b2', 'b3') for rho in (0.3, 0.5) for seed in (42, 43)
    )
    acc = json.loads((out / 'acceptance.json').read_text())
    by = {(r['scheme'], r['rho'], r['seed']): r for r in rows}
    holds = sum(
        all(by[('proposed', rho, s)]['p_eve_dummy'] > by[('proposed', rho, s)]['p_eve_true'] for rho in (0.3, 0.5))
        for s in (42, 43)
    )
    assert acc['dummy_over_true']['holds'] == holds and acc['dummy_over_true']['seeds'] == 2
    spread = json.loads((out / 'seeds_summary.json').read_text())
    assert len(spread) == 8
    for rec in spread:
        vals = [by[(rec['scheme'], rec['rho'], s)]['p_bs_detect'] for s in (42, 43)]
        assert rec['p_bs_detect_min'] == min(vals) and rec['p_bs_detect_max'] == max(vals)
    for name in ('fig3a_seeds.png', 'fig3b_seeds.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'holds for' in (out / 'acceptance.md').read_text()
    # the first seed is the paper's (optimizer.seed = 42): its rows are single-seed reproduce's numbers
    single = reproduce(
        load_config(overrides=SMALL), 'fig3', tmp_path / 'single', rho_list=[0.3, 0.5], jobs=1, trials=3, quiet=True
    )
    for rec in single:
        mine = by[(rec['scheme'], rec['rho'], 42)]
        for key in (
            'p_eve_true',
            'p_eve_dummy',
            'p_eve_other',
            'p_eve_none',
            'p_bs_detect',
            'p_eve_dummy_se',
            'sinr_bs_true',
            'psi_eve',
            'delta_dom',
            'min_sinr_dl',
            'feasible',
        ):
            assert mine[key] == rec[key], key


@pytest.mark.parametrize(
    'argv, needles',
    [
        (['fig3', '--seeds', '0'], ('--seeds', '[1, 10000]')),
        (['fig2', '--seeds', '2'], ('--seeds', 'fig3 or all')),
        (['fig3', '--seeds', '2', '--trials', '0'], ('--trials', '>= 1')),
        (['fig3', '--seeds', '2', '--rho-list', '0'], ('--rho-list', '(0, 100]')),
        (['fig3', '--jobs', '0'], ('--jobs', '>= 1')),
        (['fig3', '--jobs', '2', '--scheduler', 'tcp://127.0.0.1:8786'], ('--jobs', '--scheduler')),
        (['fig3', '--scheduler', 'nowhere'], ('--scheduler', 'tcp://HOST:PORT')),
    ],
)
def test_reproduce_option_errors(tmp_path, capsys, argv, needles):
    code = main(['reproduce', '--out', str(tmp_path / 'o'), '--quiet', *argv])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and 'Traceback' not in err, err
    for needle in needles:
        assert needle in err, err
    assert not (tmp_path / 'o').exists()  # refused before anything was written
