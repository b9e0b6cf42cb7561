"""Sweeps on Dask: serial == local cluster == external scheduler + 2 workers, byte for byte; a worker
killed mid-task loses and duplicates nothing; `reproduce` on the external scheduler; `maisac sweep`
as a user types it (a local cluster) shows each task's grid values and says which designs are
infeasible.

The external cluster is the venv's own `dask scheduler` and `dask worker` commands, started here as
subprocesses on 127.0.0.1 and torn down after.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from maisac_ros.config import load_config
from maisac_ros.studies.executor import ExecutionSpec, SubprocessCluster
from maisac_ros.studies.sweep import SweepStore, parse_grid, plan_sweep, run_sweep

SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
    'evaluation.trials_per_point': 4,
}


@pytest.fixture(scope='module')
def cluster(tmp_path_factory):
    with SubprocessCluster(2, tmp_path_factory.mktemp('dask')) as c:
        yield c


def small_plan(seeds=(0, 1), schemes=('proposed', 'b2', 'b1')):
    base = load_config(overrides=SMALL)
    return plan_sweep(base, parse_grid(['scenario.p_sen=0.15,0.2', 'rho=0.5'], base), seeds, schemes)


@pytest.fixture(scope='module')
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp('serial')
    summary = run_sweep(small_plan(), out, ExecutionSpec(workers=1), quiet=True)
    assert summary.computed == 12
    return out


def task_results(out: Path) -> dict:
    return {p.name: json.loads(p.read_text())['result'] for p in sorted((out / 'tasks').iterdir())}


def test_local_cluster_equals_serial_to_the_byte(serial, tmp_path):
    summary = run_sweep(small_plan(), tmp_path, ExecutionSpec(workers=2), quiet=True)
    assert summary.computed == 12 and summary.executor == 'local cluster, 2 workers'
    for name in ('results.json', 'results.csv'):
        assert (tmp_path / name).read_bytes() == (serial / name).read_bytes(), name
    assert task_results(tmp_path) == task_results(serial)


def test_external_scheduler_equals_serial_to_the_byte(serial, cluster, tmp_path):
    summary = run_sweep(small_plan(), tmp_path, ExecutionSpec(scheduler=cluster.address), quiet=True)
    assert summary.computed == 12 and summary.executor == f'{cluster.address}, 2 workers'
    for name in ('results.json', 'results.csv'):
        assert (tmp_path / name).read_bytes() == (serial / name).read_bytes(), name
    assert task_results(tmp_path) == task_results(serial)
    # both workers took part
    workers = {json.loads(p.read_text())['worker'] for p in (tmp_path / 'tasks').iterdir()}
    assert len(workers) == 2


def test_a_worker_killed_mid_task_loses_and_duplicates_nothing(serial, cluster, tmp_path):
    killed: dict = {}

    def kill_a_busy_worker(task, outcome):
        if killed:
            return
        # the scheduler's view: which worker runs which task right now; kill one that is busy
        processing = {w: keys for w, keys in cluster.client.processing().items() if keys}
        pids = cluster.worker_pids()
        worker = sorted(processing)[0]
        killed.update(worker=worker, pid=pids[worker], keys=set(processing[worker]))
        os.kill(pids[worker], signal.SIGKILL)

    plan = small_plan()
    summary = run_sweep(
        plan, tmp_path, ExecutionSpec(scheduler=cluster.address), quiet=True, on_outcome=kill_a_busy_worker
    )
    assert killed, 'no worker was killed'
    assert summary.computed == len(plan.tasks) == 12
    # every task once, nothing more: one record file per key, one row per task, the serial table
    assert sorted(p.name for p in (tmp_path / 'tasks').iterdir()) == sorted(f'{t.key}.json' for t in plan.tasks)
    for name in ('results.json', 'results.csv'):
        assert (tmp_path / name).read_bytes() == (serial / name).read_bytes(), name
    # the tasks the dead worker held were finished by another process
    store = SweepStore(tmp_path)
    lost = [t for t in plan.tasks if f'maisac-sweep-{t.key}' in killed['keys']]
    assert lost
    for t in lost:
        assert not json.loads(store.record_path(t.key).read_text())['worker'].endswith(f':{killed["pid"]}')
    # the nanny restarts the worker: the cluster is whole again for the next test
    cluster.client.wait_for_workers(2, timeout=120)


def test_reproduce_runs_on_the_external_scheduler(cluster, tmp_path):
    from maisac_ros.studies.reproduce import reproduce

    config = load_config(overrides=SMALL)
    remote = reproduce(
        config, 'fig3', tmp_path / 'remote', rho_list=[0.4], trials=4, quiet=True, scheduler=cluster.address
    )
    local = reproduce(config, 'fig3', tmp_path / 'serial', rho_list=[0.4], jobs=1, trials=4, quiet=True)
    drop = {'seconds', 'design'}
    assert [{k: v for k, v in r.items() if k not in drop} for r in remote] == [
        {k: v for k, v in r.items() if k not in drop} for r in local
    ]
    assert json.loads((tmp_path / 'remote' / 'run.json').read_text())['executor'] == f'{cluster.address}, 2 workers'


#: Run on a worker: (is its statistical profiler scheduled, its event loop's health-check period
#: [s]), read off the worker's periodic callbacks. Lambdas: cloudpickle sends them by value (the
#: workers cannot import this test module).
_settings = lambda dask_worker: (  # noqa: E731
    'profile' in dask_worker.periodic_callbacks,
    dask_worker.periodic_callbacks['tick'].callback_time / 1000,
)


def test_the_workers_this_project_starts_skip_the_frequent_bookkeeping(cluster, tmp_path):
    """`WORKER_CONFIG` reaches the worker processes: the local cluster's (through the nannies) and
    the `dask worker` subprocesses' (environment): no statistical profiler, a 1 s loop check. With
    ``worker_config={}`` Dask's defaults are back (profiler on, 20 ms), so the check tells them apart."""
    from maisac_ros.studies.executor import TaskRunner, dask_environment

    assert dask_environment({'distributed.worker.profile.enabled': False, 'distributed.admin.tick.interval': '1s'}) == {
        'DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED': 'False',
        'DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL': "'1s'",
    }
    assert set(cluster.client.run(_settings).values()) == {(False, 1.0)}
    for config, settings in ((None, (False, 1.0)), ({}, (True, 0.02))):
        with TaskRunner(ExecutionSpec(workers=2), worker_config=config) as runner:
            assert runner._client is not None
            assert set(runner._client.run(_settings).values()) == {settings}, config


def test_an_external_cluster_with_dask_defaults_gets_a_hint(tmp_path, caplog):
    """Workers started with Dask's defaults are used as they are, with one warning that says how
    to start them without the profiler."""
    import logging

    from maisac_ros.studies.executor import TaskRunner

    with SubprocessCluster(1, tmp_path / 'dask', worker_config={}) as defaults:
        assert set(defaults.client.run(_settings).values()) == {(True, 0.02)}
        with (
            caplog.at_level(logging.WARNING, logger='maisac_ros.studies.executor'),
            TaskRunner(ExecutionSpec(scheduler=defaults.address)) as runner,
        ):
            assert [r for _, r in runner.run(abs, [('a', -3)])] == [3]
    hints = [r.getMessage() for r in caplog.records if 'bookkeeping' in r.getMessage()]
    assert hints == [
        "1 of 1 workers run Dask's default bookkeeping (a stack sample every 10 ms, a loop check every 20 ms), "
        'which slows CPU-bound tasks by up to ~25 % on a host whose cores are all busy: start them as '
        "`DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL='1s' "
        'dask worker ...`'
    ], hints


def test_progress_shows_the_grid_values_and_infeasible_designs_are_said(tmp_path, capsys):
    """Issue 18: the progress showed scheme, rho and seed but not the grid point's values, and an
    infeasible design passed without a word. B1 at rho = 0.5 (seed 42) has SINR_BS 3.56 < 4."""
    from maisac_ros.commands.main import main
    from maisac_ros.studies.sweep import task_label

    code = main(
        ['--set', 'evaluation.trials_per_point=2', 'sweep', '--out', str(tmp_path / 'sw'), '--grid',
         'scenario.p_sen=0.2,0.25', '--grid', 'rho=0.2,0.5', '--schemes', 'b1', '--quiet']
    )  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    rows = json.loads((tmp_path / 'sw' / 'results.json').read_text())
    bad = [r for r in rows if not r['feasible']]
    assert bad and len(bad) < len(rows)
    warnings = [line for line in err.splitlines() if line.startswith('maisac sweep: warning: infeasible design')]
    assert len(warnings) == len(bad)
    for r in bad:
        label = f'b1 rho={r["rho"]:g} seed=42 scenario.p_sen={r["scenario.p_sen"]:g}'
        assert any(f'({label}): SINR_BS ' in w and w.endswith('its row has feasible=False') for w in warnings), warnings
    assert f'{len(bad)} of {len(rows)} designs are infeasible (feasible=False in the table): b1 rho=0.5' in out
    cfg = load_config(overrides={'scenario.p_sen': 0.25})
    from maisac_ros.studies.sweep import GridAxis, plan_sweep

    plan = plan_sweep(cfg, [GridAxis('scenario.p_sen', (0.25,)), GridAxis('rho', (0.5,))], (7,), ('b2',))
    assert task_label(plan.tasks[0]) == 'b2 rho=0.5 seed=7 scenario.p_sen=0.25'
