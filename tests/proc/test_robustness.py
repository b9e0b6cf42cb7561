"""`maisac robustness`: its records against direct design + Monte-Carlo calls, the world's DL SINR
against a double loop over eq. (5), resume (a re-run computes nothing, an interrupted run
finishes the rest), the outputs, and bad input as one line with exit status 2 before any work."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config, with_overrides
from maisac_ros.model import channels as ch
from maisac_ros.model.world import IMPAIRMENT_STREAMS, world_positions
from maisac_ros.optim.optimizer import optimize
from maisac_ros.simulation.monte_carlo import PROBABILITY_KEYS, WORLD_STREAM, monte_carlo
from maisac_ros.studies.executor import ExecutionSpec
from maisac_ros.studies.impairments import IMPAIRMENTS, parse_impairments, world_config
from maisac_ros.studies.robustness import (
    SUMMARY_KEYS,
    plan_robustness,
    run_robustness,
)
from maisac_ros.studies.seed_mean import mean_and_se
from maisac_ros.studies.world_dl_sinr import world_dl_sinr

SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
}
SMALL_SET = [
    '--set',
    'optimizer.stage_iterations={mws: 1, hc: 1, edd: 1, bcp: 1}',
    '--set',
    'optimizer.random_starts=1',
    '--set',
    'optimizer.beam.powell_maxiter=2',
]
SERIAL = ExecutionSpec(workers=1)
STRENGTHS = {'position_jitter': (0.0, 0.001, 0.002), 'csi_error': (0.0, 0.5), 'swerling': (0.0, 1.0, 2.0)}
TRIALS = 3


def small_plan(seeds=(0, 1), schemes=('proposed', 'b1')):
    base = load_config(overrides=SMALL)
    imps = parse_impairments(','.join(STRENGTHS))
    return plan_robustness(base, imps, STRENGTHS, schemes, seeds, 0.5, TRIALS)


@pytest.fixture(scope='module')
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp('robustness')
    plan = small_plan()
    summary = run_robustness(plan, out, SERIAL, quiet=True)
    return plan, out, summary


def test_the_plan_shares_designs_and_the_ideal_world():
    plan = small_plan()
    # one design per (scheme, seed), keyed as the sweep keys them
    assert [(t.scheme, t.seed) for t in plan.designs.tasks] == [(s, k) for k in (0, 1) for s in ('proposed', 'b1')]
    assert len(plan.cells) == 8 * 4  # (3 + 2 + 3) strengths x 2 schemes x 2 seeds
    keys = {c.key for c in plan.cells}
    assert len(keys) == (1 + 2 + 1 + 2) * 4  # the ideal point of the three impairments is one world
    for cell in plan.cells:
        assert cell.config.sha256 == cell.design.config.sha256  # the world changes no design
        assert cell.mc_seed == plan.base.evaluation.seed + cell.design.seed
        assert cell.config.world.ideal == (cell.strength == 0)


def test_records_equal_direct_design_and_monte_carlo_calls(study):
    plan, out, summary = study
    assert (summary.designs_computed, summary.cells_computed, summary.cells_reused) == (4, 24, 0)
    rows = json.loads((out / 'robustness.json').read_text())['rows']
    assert len(rows) == len(plan.cells)
    cfg = load_config(overrides={**SMALL, 'optimizer.rho_list': [0.5]})
    checked = 0
    for scheme, seed, world, strength, impairment in (
        ('proposed', 1, {'world.position_jitter_m': 0.002}, 0.002, 'position_jitter'),
        ('b1', 0, {'world.csi_error': 0.5}, 0.5, 'csi_error'),
        ('proposed', 0, {'world.swerling': 1}, 1.0, 'swerling'),
        ('proposed', 0, {}, 0.0, 'swerling'),
    ):
        design = optimize(cfg, scheme, 0.5, seed)
        world_cfg = with_overrides(cfg, world)
        mc = monte_carlo(design, world_cfg, trials_per_point=TRIALS, seed=cfg.evaluation.seed + seed).probabilities()
        (row,) = [
            r
            for r in rows
            if (r['impairment'], r['strength'], r['scheme'], r['seed']) == (impairment, strength, scheme, seed)
        ]
        for key in PROBABILITY_KEYS:
            assert row[key] == mc[key], key
        assert row['trials'] == TRIALS * 16 and row['mc_seed'] == 2026 + seed
        assert row['world_sha256'] == world_cfg.world_sha256
        if not world:  # the ideal world: every trial's SINR is the design's closed form (eq. (5), surrogates)
            assert row['min_sinr_dl'] == pytest.approx(np.min(design.metrics['sinr_dl']), rel=1e-12)
        checked += 1
    assert checked == 4


def test_the_worlds_dl_sinr_against_a_double_loop_over_jittered_positions():
    """The world's SINR = eq. (5) at the jittered positions (`world_positions`, the Monte Carlo's
    streams) fed to the ideal channel model, by loops over trials, pulses, users and streams."""
    cfg = load_config(overrides={**SMALL, 'optimizer.rho_list': [0.5], 'world.position_jitter_m': 0.0015})
    sc = cfg.scenario
    design = optimize(cfg, 'b1', 0.5, 3)
    trials, seed = 2, 99
    got = world_dl_sinr(design, cfg, trials, seed)
    n = trials * 16
    p_tx, _ = world_positions(
        design.p_tx, design.p_rx, cfg.world, lambda i: np.random.default_rng([seed, WORLD_STREAM, 0, i]), n
    )
    assert IMPAIRMENT_STREAMS['position_jitter'] == 2
    streams = np.column_stack([design.w, np.full(sc.n_tx, np.sqrt(sc.p_sen / sc.n_tx))])  # [W, s_sen]
    want = np.empty(n)
    for t in range(n):
        worst = np.inf
        for l in range(sc.n_pulses):
            h = ch.dl_channels(p_tx[t, l], sc)  # (K, N_tx) at this trial's and pulse's positions
            for k in range(sc.k_dl):
                powers = [abs(np.vdot(h[k], streams[:, m])) ** 2 for m in range(sc.k_dl + 1)]
                floor = sum(sc.ul_power[j] * abs(ch.ul_to_dl_user_gains(sc)[k, j]) ** 2 for j in range(sc.k_ul))
                sinr = powers[k] / (sum(powers) - powers[k] + floor + sc.noise_power)
                worst = min(worst, sinr)
        want[t] = worst
    np.testing.assert_allclose(got.min_sinr, want, rtol=1e-10)
    assert got.summary()['min_sinr_dl'] == pytest.approx(want.mean(), rel=1e-10)
    gamma = min(cfg.sensing.sinr_dl_min)
    assert got.summary()['p_dl_met'] == pytest.approx(np.mean(want >= gamma))


def test_summary_is_the_mean_over_seeds(study):
    _plan, out, _ = study
    data = json.loads((out / 'robustness.json').read_text())
    rows, summary = data['rows'], data['summary']
    assert len(summary) == 8 * 2
    for rec in summary:
        group = [
            r
            for r in rows
            if (r['impairment'], r['strength'], r['scheme']) == (rec['impairment'], rec['strength'], rec['scheme'])
        ]
        assert len(group) == rec['seeds'] == 2
        for key in SUMMARY_KEYS:
            values = np.array([g[key] for g in group])
            trial = np.array([g[key + '_se'] for g in group])
            assert rec[key] == pytest.approx(values.mean())
            spread = values.std(ddof=1) / np.sqrt(2)
            assert rec[key + '_se'] == pytest.approx(max(spread, np.sqrt(np.sum(trial**2)) / 2))
            assert (rec[key + '_min'], rec[key + '_max']) == (values.min(), values.max())
    with open(out / 'robustness.csv', newline='') as fh:
        table = list(csv.DictReader(fh))
    assert [(r['impairment'], float(r['strength']), r['scheme']) for r in table] == [
        (r['impairment'], r['strength'], r['scheme']) for r in summary
    ]
    assert all(float(t['p_eve_dummy']) == s['p_eve_dummy'] for t, s in zip(table, summary, strict=True))
    for name in STRENGTHS:
        assert (out / f'robustness_{name}.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert set(data['break_points']) == set(STRENGTHS)
    assert 'position_jitter' in (out / 'breakpoints.md').read_text()


def test_a_rerun_computes_nothing_and_an_interrupted_run_finishes_the_rest(study, tmp_path):
    plan, out, _ = study
    table = (out / 'robustness.csv').read_bytes()
    cells = (out / 'cells.csv').read_bytes()
    again = run_robustness(plan, out, SERIAL, quiet=True)
    assert (again.designs_computed, again.cells_computed, again.cells_reused) == (0, 0, 24)
    assert (out / 'robustness.csv').read_bytes() == table and (out / 'cells.csv').read_bytes() == cells
    runs = json.loads((out / 'robustness.json').read_text())['runs']
    assert [(r['designs_computed'], r['cells_computed']) for r in runs] == [(4, 24), (0, 0)]

    # a fresh study interrupted after two tasks: those tasks' cells are on disk, the rest is computed next time
    fresh = tmp_path / 'fresh'
    done: list = []

    def interrupt(task, outcome):
        done.append(len(outcome.cells))
        if len(done) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_robustness(plan, fresh, SERIAL, quiet=True, on_task=interrupt)
    assert len(list((fresh / 'worlds').iterdir())) == sum(done)
    assert not (fresh / 'robustness.json').exists()  # no table over missing cells
    resumed = run_robustness(plan, fresh, SERIAL, quiet=True)
    assert (resumed.designs_computed, resumed.designs_reused) == (0, 4)
    assert (resumed.cells_computed, resumed.cells_reused) == (24 - sum(done), sum(done))
    assert (fresh / 'robustness.csv').read_bytes() == table
    assert (fresh / 'cells.csv').read_bytes() == cells


def test_impairment_worlds_and_their_ideal_points():
    cfg = load_config()
    for imp in IMPAIRMENTS.values():
        assert imp.grid[0] == imp.ideal and list(imp.grid) == sorted(set(imp.grid))
        assert world_config(cfg, imp, imp.ideal).world.ideal, imp.name
        # one ideal world, computed once per design: its hash is the config's own
        assert world_config(cfg, imp, imp.ideal).world_sha256 == cfg.world_sha256, imp.name
        assert not world_config(cfg, imp, imp.grid[1]).world.ideal, imp.name
    across = world_config(cfg, IMPAIRMENTS['target_cross'], 0.2).world.target_offset_m
    along = world_config(cfg, IMPAIRMENTS['target_range'], 2.0).world.target_offset_m
    u = np.array([8.0, 2.0, 0.0]) / np.hypot(8, 2)
    np.testing.assert_allclose(along, 2.0 * u)
    assert abs(np.dot(across, u)) < 1e-12 and np.linalg.norm(across) == pytest.approx(0.2) and across[1] > 0
    assert world_config(cfg, IMPAIRMENTS['rician'], 0.5).world.rician_k_db == pytest.approx(0.0)
    assert world_config(cfg, IMPAIRMENTS['rho_si'], 10).world.rho_si == pytest.approx(10 * cfg.scenario.rho_si)
    scene = world_config(cfg, IMPAIRMENTS['clutter'], 2).world.clutter
    assert [s.reflectivity for s in scene] == [0.6, 1.0, 1.0, 1.0]  # config/world_clutter.yaml x 2


def test_seed_mean_rules():
    assert mean_and_se([0.2], [0.01]) == (0.2, 0.01)
    m, se = mean_and_se([0.1, 0.3], [0.01, 0.01])
    assert m == pytest.approx(0.2) and se == pytest.approx(0.1)  # the seeds' spread
    m, se = mean_and_se([0.2, 0.2], [0.03, 0.04])
    assert se == pytest.approx(0.025)  # agreeing seeds: the trials' noise, independent streams
    assert mean_and_se([0.2, 0.2], [0.03, 0.04], independent=False)[1] == pytest.approx(0.035)
    assert np.isnan(mean_and_se([1.0])[1])


# ----------------------------------------------------------------------------- the command
def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_runs_resumes_and_prints_the_time(tmp_path, capsys):
    out = tmp_path / 'cli'
    argv = [
        *SMALL_SET,
        'robustness',
        '--out',
        str(out),
        '--impairments',
        'eve_cfo',
        '--strengths',
        'eve_cfo=300,625',
        '--schemes',
        'proposed,b1',
        '--seeds',
        '0,1',
        '--trials',
        '2',
        '--workers',
        '1',
        '--quiet',
    ]
    code, stdout, err = run(capsys, *argv)
    assert code == 0, err
    assert 'designs 4 computed, 0 reused; world evaluations 12 computed, 0 reused' in stdout
    assert 'eve_cfo: proposed Eve P(dummy) < 0.5:' in stdout and 'elapsed' in stdout
    code, stdout, err = run(capsys, *argv)
    assert code == 0 and 'designs 0 computed, 4 reused; world evaluations 0 computed, 12 reused' in stdout
    study = json.loads((out / 'robustness.json').read_text())
    assert study['impairments'][0]['strengths'] == [0.0, 300.0, 625.0]
    assert (out / 'robustness_eve_cfo.png').is_file()


@pytest.mark.parametrize(
    'args,needles',
    [
        (['--impairments', 'jitter'], ['--impairments', 'position_jitter']),
        (['--strengths', 'position_jitter=-0.001'], ['--strengths position_jitter', '[0, 0.05] m']),
        (['--strengths', 'swerling=3'], ['--strengths swerling', '0,1,2', "'3'"]),
        (['--strengths', 'rician=1'], ['--strengths rician', '[0, 0.99]']),
        # K < 0: a scattered share f = 1 / (K + 1) above 1
        (['--strengths', 'rician=1.5'], ['--strengths rician', '[0, 0.99]', "'1.5'"]),
        (['--strengths', 'port_pitch=-0.001'], ['--strengths port_pitch', '[0, 0.05] m']),
        (['--impairments', 'csi_error,nosuch'], ['--impairments', 'distinct names out of', "'csi_error,nosuch'"]),
        (['--strengths', 'csi_error=0.1,0.1'], ['distinct']),
        (['--impairments', 'csi_error', '--strengths', 'clutter=1'], ['an impairment of --impairments']),
        (['--schemes', 'b1,b2'], ['--schemes', 'proposed']),
        (['--seeds', '2-1'], ['--seeds']),
        (['--trials', '0'], ['--trials', '>= 1']),
        (['--rho', '0'], ['--rho', '(0, 100]']),
        (['--workers', '2', '--scheduler', 'tcp://127.0.0.1:1'], ['--workers', '--scheduler']),
    ],
)
def test_cli_bad_input_is_one_line_before_any_work(tmp_path, capsys, args, needles):
    out = tmp_path / 'never'
    code, _stdout, err = run(capsys, 'robustness', '--out', str(out), *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('maisac robustness: error:'), err
    assert 'Traceback' not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not out.exists()


@pytest.mark.parametrize(
    'setting,needles',
    [
        ('world.position_jitter_m=-0.001', ['world.position_jitter_m', '[0, 1]', '-0.001']),
        ('world.port_pitch_m=-0.002', ['world.port_pitch_m', '[0, 1]']),
        ('world.swerling=3', ['world.swerling', '0|1|2', '3']),
        ('world.rician_k_db=high', ['world.rician_k_db', 'inf']),
    ],
)
def test_cli_bad_background_world_is_one_line_before_any_work(tmp_path, capsys, setting, needles):
    """The config's own world (``--set`` before the verb) is checked before the designs start."""
    out = tmp_path / 'never'
    code, _stdout, err = run(capsys, '--set', setting, 'robustness', '--out', str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('maisac robustness: error:'), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not out.exists()
