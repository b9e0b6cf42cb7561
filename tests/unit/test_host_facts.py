"""Host facts (`storage.host_facts`): what they say is this process's (NumPy's version and SIMD
targets, the loaded BLAS, the C library, the steering environment), the fingerprint follows the
arithmetic (a process with NumPy's top SIMD target disabled, another OpenBLAS core or glibc's libm
without FMA gets another one, a different thread count the same), and `evaluate --json`,
`reproduce` and `sweep` record them next to the config hash."""

from __future__ import annotations

import json
import os
import platform

import numpy as np
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.storage.design_file import load_design, save_design
from maisac_ros.storage.host_facts import host_facts
from maisac_ros.studies.executor import ExecutionSpec
from maisac_ros.studies.sweep import GridAxis, plan_sweep, run_sweep

X86 = platform.machine() in ('x86_64', 'AMD64')
SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
    'evaluation.trials_per_point': 2,
}


def test_the_facts_are_this_process():
    f = host_facts()
    assert f['numpy']['version'] == np.__version__ and len(f['fingerprint']) == 12
    assert f['numpy']['simd_dispatch_in_use'] == [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    assert f['python'].endswith(platform.python_version()) and f['cpu']['cores'] == os.cpu_count()
    assert f['libc'] == ' '.join(platform.libc_ver()).strip()
    assert any(lib.get('internal_api') == 'openblas' and lib.get('architecture') for lib in f['blas'])
    steering = {
        k: v
        for k, v in os.environ.items()
        if k.startswith('OPENBLAS_') or k in ('NPY_DISABLE_CPU_FEATURES', 'GLIBC_TUNABLES')
    }
    assert steering.items() <= f['environment'].items()
    assert json.loads(json.dumps(f)) == f  # what the JSON reports hold: all of it, unchanged
    assert host_facts()['fingerprint'] == f['fingerprint']  # stable in one process


def test_evaluate_json_records_the_host_next_to_the_config_hash(tmp_path, capsys):
    config = load_config()
    design_file = tmp_path / 'b1.npz'
    save_design(design_file, initial_design(config, 0.5, 42))
    assert main(['evaluate', str(design_file), '--json', str(tmp_path / 'r.json')]) == 0
    report = json.loads((tmp_path / 'r.json').read_text())
    assert report['config_sha256'] == config.sha256
    assert report['host']['fingerprint'] == host_facts()['fingerprint'] and report['design_host'] == ''


def test_reproduce_records_where_its_designs_and_tables_were_computed(tmp_path, capsys):
    out = tmp_path / 'r'
    overrides = [arg for k, v in SMALL.items() for arg in ('--set', f'{k}={json.dumps(v)}')]
    assert main([*overrides, 'reproduce', 'fig2', '--out', str(out), '--jobs', '1', '--trials', '2', '--quiet']) == 0
    run = json.loads((out / 'run.json').read_text())
    here = host_facts()['fingerprint']
    assert run['host']['fingerprint'] == here and list(run['design_hosts']) == [here]
    assert run['config_sha256'] == load_config(overrides=SMALL).sha256
    for rec in json.loads((out / 'results.json').read_text()):
        assert rec['host'] == here and load_design(out / rec['design']).metrics['host'] == here
    assert 'host' in (out / 'results.csv').read_text().splitlines()[0].split(',')


def test_sweep_records_each_task_host_and_each_run_hosts(tmp_path):
    base = load_config(overrides=SMALL)
    plan = plan_sweep(base, [GridAxis('rho', (0.5,))], (0, 1), ('b1',))
    run_sweep(plan, tmp_path, ExecutionSpec(workers=1), quiet=True)
    here = host_facts()['fingerprint']
    manifest = json.loads((tmp_path / 'sweep.json').read_text())
    assert list(manifest['runs'][-1]['hosts']) == [here] and manifest['base_config_sha256'] == base.sha256
    for task in plan.tasks:
        assert json.loads((tmp_path / 'tasks' / f'{task.key}.json').read_text())['host'] == here
    run_sweep(plan, tmp_path, ExecutionSpec(workers=1), quiet=True)  # all reused: computed nowhere
    assert json.loads((tmp_path / 'sweep.json').read_text())['runs'][-1]['hosts'] == {}
