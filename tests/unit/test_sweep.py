"""`maisac sweep` serially: the plan, the table against direct optimize + monte_carlo calls, resume,
the writer's idempotency, global options before the verb, and one-line errors checked up front."""

from __future__ import annotations

import csv
import json
import socket
import time

import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.optim.optimizer import optimize
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.studies.executor import ExecutionSpec, execution_spec, parse_scheduler_address
from maisac_ros.studies.sweep import (
    METRIC_KEYS,
    PROBABILITY_KEYS,
    GridAxis,
    SweepStore,
    parse_grid,
    parse_schemes,
    parse_seeds,
    plan_sweep,
    run_sweep,
)

# ~1 s per proposed task, ~0.5 s per b2, instant b1
SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
    'evaluation.trials_per_point': 4,
}
SMALL_SET = [
    '--set',
    'optimizer.stage_iterations={mws: 1, hc: 1, edd: 1, bcp: 1}',
    '--set',
    'optimizer.random_starts=1',
    '--set',
    'optimizer.beam.powell_maxiter=2',
    '--set',
    'evaluation.trials_per_point=4',
]
SERIAL = ExecutionSpec(workers=1)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert 'Traceback' not in err and lines[0].startswith('maisac sweep: error:'), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


# ----------------------------------------------------------------------------- parsing
def test_parse_seeds():
    assert parse_seeds('0-3') == (0, 1, 2, 3)
    assert parse_seeds('7') == (7,)
    assert parse_seeds('0-2,10,12-13') == (0, 1, 2, 10, 12, 13)
    for bad in ('5-2', 'a', '1,1', '0-3,2', '-1', '', '1.5', '3-'):
        with pytest.raises(MaisacInputError, match='--seeds'):
            parse_seeds(bad)


def test_parse_schemes():
    assert parse_schemes('proposed,b1') == ('proposed', 'b1')
    for bad in ('b9', 'proposed,proposed', ''):
        with pytest.raises(MaisacInputError, match='--schemes'):
            parse_schemes(bad)


def test_parse_grid_values_keys_and_the_rho_axis():
    base = load_config()
    axes = parse_grid(['sensing.guard=[1,1],[2, 2]', 'scenario.p_sen=0.1,0.2', 'optimizer.rho_list=0.3,0.5'], base)
    assert axes == [
        GridAxis('sensing.guard', ([1, 1], [2, 2])),
        GridAxis('scenario.p_sen', (0.1, 0.2)),
        GridAxis('rho', (0.3, 0.5)),
    ]
    assert parse_grid(['rho=1'], base) == [GridAxis('rho', (1.0,))]
    assert parse_grid(['optimizer.stage_iterations={mws: 1, hc: 1, edd: 1, bcp: 1}'], base)[0].values == (
        {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    )
    for bad, needle in (
        ('scenario.p_senn=0.1', 'unknown key'),
        ('scenario.eve_grid.nz=2', 'unknown key'),
        ('p_sen', 'KEY=V1,V2'),
        ('scenario.p_sen=', 'KEY=V1,V2'),
        ('scenario.p_sen=0.1,,0.2', 'none empty'),
        ('rho=0,0.5', '(0, 100]'),
        ('rho=abc', '(0, 100]'),
        ('optimizer.seed=1,2', '--seeds'),
        ('scenario.p_sen=[1', 'YAML'),
    ):
        with pytest.raises(MaisacInputError, match='--grid') as info:
            parse_grid([bad], base)
        assert needle in str(info.value), str(info.value)
    with pytest.raises(MaisacInputError, match='given once'):
        parse_grid(['rho=0.3', 'optimizer.rho_list=0.5'], base)


def test_executor_options():
    assert parse_scheduler_address('127.0.0.1:8786') == 'tcp://127.0.0.1:8786'
    assert parse_scheduler_address('tls://node-1.lab:9000') == 'tls://node-1.lab:9000'
    for bad in ('tcp://host', 'http://host:1', 'tcp://host:0', 'tcp://host:70000', 'host:port'):
        with pytest.raises(MaisacInputError, match='--scheduler'):
            parse_scheduler_address(bad)
    assert execution_spec(None, 1).serial and not execution_spec(None, None).serial
    assert ExecutionSpec(workers=4).for_tasks(3) == ExecutionSpec(workers=3)
    assert ExecutionSpec(workers=4).for_tasks(1).serial
    assert ExecutionSpec(scheduler='tcp://h:1').for_tasks(1) == ExecutionSpec(scheduler='tcp://h:1')
    for workers in (0, -2):
        with pytest.raises(MaisacInputError, match='--workers'):
            execution_spec(None, workers)
    with pytest.raises(MaisacInputError, match='--workers'):
        execution_spec('tcp://127.0.0.1:8786', 2)


# ----------------------------------------------------------------------------- plan
def test_plan_order_configs_and_keys():
    base = load_config(overrides=SMALL)
    axes = parse_grid(['scenario.p_sen=0.15,0.2', 'rho=0.3,0.5'], base)
    plan = plan_sweep(base, axes, (3, 1), ('b1', 'proposed'))
    expected = [(p, r, s, sch) for p in (0.15, 0.2) for r in (0.3, 0.5) for s in (3, 1) for sch in ('b1', 'proposed')]
    assert [(dict(t.overrides)['scenario.p_sen'], t.rho, t.seed, t.scheme) for t in plan.tasks] == expected
    for t in plan.tasks:
        direct = load_config(
            overrides={**SMALL, 'scenario.p_sen': dict(t.overrides)['scenario.p_sen'], 'optimizer.rho_list': [t.rho]}
        )
        assert t.config.sha256 == direct.sha256
        assert t.key == f'{direct.sha256[:16]}-{t.scheme}-s{t.seed}'
    assert len({t.key for t in plan.tasks}) == len(plan.tasks)
    assert plan.columns[:5] == ('scheme', 'seed', 'rho', 'scenario.p_sen', 'config_sha256')
    # no rho axis: the config's rho list is the last axis
    plan = plan_sweep(
        load_config(overrides={**SMALL, 'optimizer.rho_list': [0.4, 0.7]}),
        [GridAxis('scenario.p_sen', (0.1, 0.3))],
        (0,),
        ('b1',),
    )
    assert [(dict(t.overrides)['scenario.p_sen'], t.rho) for t in plan.tasks] == [
        (0.1, 0.4),
        (0.1, 0.7),
        (0.3, 0.4),
        (0.3, 0.7),
    ]


def test_plan_refuses_bad_points_naming_the_grid_key():
    base = load_config()
    with pytest.raises(MaisacInputError, match=r'--grid scenario.p_sen: must be in \(0, 1\) \(got 1.5\)'):
        plan_sweep(base, [GridAxis('scenario.p_sen', (0.1, 1.5))], (0,), ('b1',))
    # a value that breaks another key's range names the point and that key
    with pytest.raises(MaisacInputError, match=r'--grid point \(scenario.n_tx=3, rho=0.5\) -> optimizer.beam.n_b'):
        plan_sweep(base, [GridAxis('scenario.n_tx', (6, 3)), GridAxis('rho', (0.5,))], (0,), ('b1',))
    with pytest.raises(MaisacInputError, match='distinct configs'):
        plan_sweep(base, [GridAxis('scenario.p_sen', (0.2, 0.20000000000000001))], (0,), ('b1',))


# ----------------------------------------------------------------------------- running
@pytest.fixture(scope='module')
def serial_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp('sweep_serial')
    base = load_config(overrides=SMALL)
    plan = plan_sweep(base, parse_grid(['scenario.p_sen=0.15,0.2', 'rho=0.5'], base), (0, 1), ('proposed', 'b1'))
    summary = run_sweep(plan, out, SERIAL, quiet=True)
    return plan, out, summary


def test_table_equals_direct_design_and_monte_carlo_calls(serial_sweep):
    plan, out, summary = serial_sweep
    assert summary.computed == 8 and summary.reused == 0
    rows = json.loads((out / 'results.json').read_text())
    assert rows == summary.rows
    expected = []
    for p_sen in (0.15, 0.2):
        for seed in (0, 1):
            for scheme in ('proposed', 'b1'):
                cfg = load_config(overrides={**SMALL, 'scenario.p_sen': p_sen, 'optimizer.rho_list': [0.5]})
                design = optimize(cfg, scheme, 0.5, seed)
                mc = monte_carlo(design, cfg).probabilities()
                expected.append((scheme, seed, p_sen, cfg.sha256, design, mc))
    assert len(rows) == len(expected)
    for row, (scheme, seed, p_sen, sha, design, mc) in zip(rows, expected, strict=True):
        assert list(row) == list(plan.columns)
        assert (row['scheme'], row['seed'], row['rho'], row['scenario.p_sen'], row['config_sha256']) == (
            scheme,
            seed,
            0.5,
            p_sen,
            sha,
        )
        for key in PROBABILITY_KEYS:
            assert row[key] == mc[key], key
        assert row['trials'] == 4 * 16
        m = design.metrics
        for key in ('psi_eve', 'sinr_bs_true', 'delta_dom', 'theta_bs', 'power', 'feasible'):
            assert row[key] == m[key], key
        assert row['min_sinr_dl'] == min(min(r) for r in m['sinr_dl'])
        assert row['evaluations'] == m.get('evaluations', 0)
        assert (out / row['design']).is_file()
    # the CSV holds the same table at full precision
    with open(out / 'results.csv', newline='') as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [list(r) for r in csv_rows] == [list(plan.columns)] * len(rows)
    for c, row in zip(csv_rows, rows, strict=True):
        for key in PROBABILITY_KEYS + METRIC_KEYS:
            want = row[key]
            got = c[key]
            assert (got == str(want)) if isinstance(want, bool) else (type(want)(got) == want), key


def test_rerun_computes_only_what_is_missing(serial_sweep, tmp_path):
    plan, out, _ = serial_sweep
    store = SweepStore(out)
    before = {t.key: store.record_path(t.key).stat().st_mtime_ns for t in plan.tasks}
    table = (out / 'results.json').read_bytes()
    again = run_sweep(plan, out, SERIAL, quiet=True)
    assert (again.computed, again.reused) == (0, 8)
    assert (out / 'results.json').read_bytes() == table
    assert {k: store.record_path(k).stat().st_mtime_ns for k in before} == before
    # a lost record, a corrupt record and a lost design: exactly those three are computed again
    lost, corrupt, no_design = plan.tasks[0], plan.tasks[3], plan.tasks[6]
    store.record_path(lost.key).unlink()
    store.record_path(corrupt.key).write_text('{"key": "trunc')
    store.design_path(no_design.key).unlink()
    third = run_sweep(plan, out, SERIAL, quiet=True)
    assert (third.computed, third.reused) == (3, 5)
    assert (out / 'results.json').read_bytes() == table
    changed = {k for k in before if store.record_path(k).stat().st_mtime_ns != before[k]}
    assert changed == {lost.key, corrupt.key, no_design.key}
    # a larger plan (one more seed) computes the new seed only; the table equals a fresh run's
    base = load_config(overrides=SMALL)
    bigger = plan_sweep(base, parse_grid(['scenario.p_sen=0.15,0.2', 'rho=0.5'], base), (0, 1, 2), ('proposed', 'b1'))
    grown = run_sweep(bigger, out, SERIAL, quiet=True)
    assert (grown.computed, grown.reused) == (4, 8)
    fresh = run_sweep(bigger, tmp_path / 'fresh', SERIAL, quiet=True)
    assert fresh.computed == 12
    assert (tmp_path / 'fresh' / 'results.json').read_bytes() == (out / 'results.json').read_bytes()
    assert (tmp_path / 'fresh' / 'results.csv').read_bytes() == (out / 'results.csv').read_bytes()
    runs = json.loads((out / 'sweep.json').read_text())['runs']
    assert [(r['computed'], r['reused']) for r in runs] == [(8, 0), (0, 8), (3, 5), (4, 8)]


def test_a_task_delivered_twice_leaves_one_record(tmp_path):
    base = load_config(overrides=SMALL)
    plan = plan_sweep(base, [GridAxis('rho', (0.5,))], (0, 1), ('b1',))
    seen = []

    def deliver_again(task, outcome):
        # what a retried task amounts to at the writer: the same key written once more
        if not seen:
            seen.append(SweepStore(tmp_path).record_path(task.key).read_bytes())
            SweepStore(tmp_path).save(task, outcome)
            assert SweepStore(tmp_path).record_path(task.key).read_bytes() == seen[0]

    summary = run_sweep(plan, tmp_path, SERIAL, quiet=True, on_outcome=deliver_again)
    rows = json.loads((tmp_path / 'results.json').read_text())
    assert [(r['scheme'], r['seed']) for r in rows] == [('b1', 0), ('b1', 1)] and summary.computed == 2
    assert sorted(p.name for p in (tmp_path / 'tasks').iterdir()) == sorted(f'{t.key}.json' for t in plan.tasks)


# ----------------------------------------------------------------------------- CLI
def test_cli_sweep_with_global_options_before_the_verb(tmp_path, capsys):
    out = tmp_path / 'cli'
    code, stdout, err = run(
        capsys,
        *SMALL_SET,
        '--set',
        'evaluation.trials_per_point=3',
        'sweep',
        '--grid',
        'rho=0.4,0.6',
        '--seeds',
        '5',
        '--schemes',
        'b1',
        '--out',
        str(out),
        '--workers',
        '1',
        '--quiet',
    )
    assert code == 0, err
    assert '2 tasks' in stdout and '2 computed' in stdout
    rows = json.loads((out / 'results.json').read_text())
    assert [(r['rho'], r['seed'], r['trials']) for r in rows] == [(0.4, 5, 48), (0.6, 5, 48)]
    cfg = load_config(overrides={**SMALL, 'evaluation.trials_per_point': 3, 'optimizer.rho_list': [0.4]})
    assert rows[0]['config_sha256'] == cfg.sha256
    assert json.loads((out / 'sweep.json').read_text())['set']['evaluation.trials_per_point'] == 3


def test_cli_out_is_relative_to_the_working_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(
        capsys,
        *SMALL_SET,
        'sweep',
        '--grid',
        'rho=0.4',
        '--seeds',
        '5',
        '--schemes',
        'b1',
        '--out',
        'rel/dir',
        '--workers',
        '1',
        '--quiet',
    )
    assert code == 0, err
    assert (tmp_path / 'rel' / 'dir' / 'results.json').is_file()


@pytest.mark.parametrize(
    'argv, needles',
    [
        (['--seeds', '5-2'], ('--seeds', 'A <= B')),
        (['--seeds', '1,x'], ('--seeds',)),
        (['--grid', 'scenario.nope=1'], ('--grid scenario.nope', 'unknown key')),
        (['--grid', 'scenario.p_sen=0.2,1.5'], ('--grid scenario.p_sen', '(0, 1)', '1.5')),
        (['--grid', 'rho=-1'], ('--grid rho', '(0, 100]')),
        (['--schemes', 'proposed,b7'], ('--schemes',)),
        (['--workers', '0'], ('--workers', '>= 1')),
        (['--workers', '2', '--scheduler', 'tcp://127.0.0.1:8786'], ('--workers', '--scheduler')),
        (['--scheduler', 'localhost'], ('--scheduler', 'tcp://HOST:PORT')),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, argv, needles):
    code, _, err = run(capsys, 'sweep', '--out', str(tmp_path / 'o'), '--quiet', *argv)
    assert_one_line_error(code, err, *needles)
    assert not (tmp_path / 'o').exists()  # refused before anything was written


def test_cli_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    code, _, err = run(
        capsys,
        'sweep',
        '--grid',
        'rho=0.5',
        '--schemes',
        'b1',
        '--out',
        str(blocker / 'sub'),
        '--workers',
        '1',
        '--quiet',
    )
    assert_one_line_error(code, err, '--out', str(blocker / 'sub'))


def test_cli_grid_is_checked_before_the_scheduler_and_an_unreachable_scheduler_is_one_line(
    tmp_path, capsys, monkeypatch
):
    # the connection is refused at once: a 1 s wait for it says the same as the 10 s one, sooner
    monkeypatch.setattr('maisac_ros.studies.executor.CONNECT_TIMEOUT_S', 1.0)
    address = f'tcp://127.0.0.1:{closed_port()}'
    started = time.perf_counter()
    code, _, err = run(
        capsys, 'sweep', '--grid', 'scenario.p_sen=7', '--scheduler', address, '--out', str(tmp_path / 'o'), '--quiet'
    )
    assert_one_line_error(code, err, '--grid scenario.p_sen')
    assert time.perf_counter() - started < 5  # no connection attempted
    code, _, err = run(
        capsys,
        *SMALL_SET,
        'sweep',
        '--grid',
        'rho=0.5',
        '--schemes',
        'b1',
        '--scheduler',
        address,
        '--out',
        str(tmp_path / 'o'),
        '--quiet',
    )
    assert_one_line_error(code, err, '--scheduler', address)
    assert not (tmp_path / 'o' / 'results.json').exists()


def test_a_world_key_is_a_sweep_axis(tmp_path):
    """world.* changes the Monte Carlo, not the design (docs/model.md §11): its values are distinct
    tasks (their own keys and records) with the same design hash; each row is the Monte Carlo in
    its world; the paper's world keeps the key it always had."""
    base = load_config(overrides=SMALL)
    axes = parse_grid(['world.position_jitter_m=0,0.002', 'rho=0.5'], base)
    plan = plan_sweep(base, axes, (0,), ('b1',))
    ideal, jittered = plan.tasks
    assert ideal.config.sha256 == jittered.config.sha256
    assert ideal.key == f'{ideal.config.sha256[:16]}-b1-s0' and jittered.key.startswith(ideal.key + '-w')
    summary = run_sweep(plan, tmp_path, SERIAL, quiet=True)
    assert summary.computed == 2
    rows = json.loads((tmp_path / 'results.json').read_text())
    for row, jitter in zip(rows, (0.0, 0.002), strict=True):
        cfg = load_config(overrides={**SMALL, 'world.position_jitter_m': jitter, 'optimizer.rho_list': [0.5]})
        mc = monte_carlo(optimize(cfg, 'b1', 0.5, 0), cfg).probabilities()
        assert row['world.position_jitter_m'] == jitter
        assert all(row[k] == mc[k] for k in PROBABILITY_KEYS)
    assert rows[0]['p_bs_detect'] != rows[1]['p_bs_detect']
    again = run_sweep(plan, tmp_path, SERIAL, quiet=True)
    assert (again.computed, again.reused) == (0, 2)
