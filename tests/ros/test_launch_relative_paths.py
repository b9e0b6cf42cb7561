"""`maisac launch` with real processes: a run started from another folder with relative paths reads
and writes where the caller means; integers given for float parameters reach the nodes as floats.
(Bad input refused before any node starts: tests/wire/test_launch_inputs.py.)"""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.resources import project_root
from maisac_ros.storage.bag_info import bag_info
from maisac_ros.storage.design_file import save_design

MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']


def _maisac(args: list[str], cwd: Path, env: dict, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(MAISAC + args, cwd=str(cwd), env=env, capture_output=True, text=True, timeout=timeout)


def test_launch_from_another_folder_with_relative_paths(tmp_path, ros_env):
    """cd elsewhere && maisac launch with a relative --output, --record, --params, --design and
    a relative path parameter: everything lands in (and is read from) the caller's folder, and
    a stale run directory of the same name in the project root is not touched."""
    here = tmp_path / 'elsewhere'
    here.mkdir()
    (here / 'designs').mkdir()
    save_design(here / 'designs' / 'infeasible.npz', initial_design(load_config(), 0.5, 42))  # SINR_BS < 4
    # a params file with 2e0 (YAML 1.1 reads 1e-3 as a string: these are numbers here)
    (here / 'p.yaml').write_text('channel:\n  ros__parameters:\n    cpi_timeout_s: 2e0\n')
    name = f'out-{uuid.uuid4().hex[:8]}'
    decoy = project_root() / name  # what a relative --output meant for the nodes before
    decoy.mkdir()
    (decoy / 'params.yaml').write_text('garbage: [\n')
    try:
        r = _maisac(
            [
                '--set',
                'optimizer.convergence_rtol=1e-6',  # = the shipped 1.0e-6 (YAML 1.1 would read a string)
                'launch',
                '--cpis',
                '2',
                '--detectors',
                'paper',
                '--design',
                'designs/infeasible.npz',
                '--allow-infeasible',  # the b1 layout at rho 0.5 misses SINR_BS >= 4: run it anyway
                '--no-reoptimize',
                '--params',
                'p.yaml',
                '--output',
                name,
                '--record',
                'bags/run.mcap',
                '-p',
                'bs_tx.timing_log=timing.jsonl',
                '--timeout',
                '90',
                '--quiet',
            ],
            here,
            ros_env,
        )
        assert r.returncode == 0, r.stderr[-3000:]
        assert (decoy / 'params.yaml').read_text() == 'garbage: [\n'
        assert sorted(p.name for p in decoy.iterdir()) == ['params.yaml']
    finally:
        for p in decoy.iterdir():
            p.unlink()
        decoy.rmdir()
    run_dir = here / name
    assert f'params and logs in {run_dir}' in r.stderr
    assert f'recording to {here / "bags" / "run.mcap"}' in r.stderr  # the log names where it lands
    import yaml

    params = yaml.safe_load((run_dir / 'params.yaml').read_text())
    assert params['optimizer']['ros__parameters']['design_file'] == str(here / 'designs' / 'infeasible.npz')
    assert params['optimizer']['ros__parameters']['rho'] == 0.5  # the design's
    assert params['recorder']['ros__parameters']['output_file'] == str(here / 'bags' / 'run.mcap')
    assert params['bs_tx']['ros__parameters']['timing_log'] == str(here / 'timing.jsonl')
    assert params['channel']['ros__parameters']['cpi_timeout_s'] == 2.0
    assert params['/**']['ros__parameters']['config_overrides'] == '{optimizer.convergence_rtol: 1.0e-06}'
    log = (run_dir / 'optimizer.log').read_text()
    assert 'breaks constraints' in log and 'infeasible.npz' in log  # warned, not refused
    info = bag_info(here / 'bags' / 'run.mcap')
    counts = {t.topic: t.count for t in info.topics}
    sc = load_config().scenario
    assert info.finalised and counts['/maisac/pulse'] == 2 * sc.n_pulses
    assert counts['/maisac/eve/paper/detection'] == 2
    timing = [json.loads(line) for line in (here / 'timing.jsonl').read_text().splitlines()]
    assert [t['cpi'] for t in timing] == [0, 1]


def test_integers_for_float_parameters_reach_the_nodes_as_floats(tmp_path, monkeypatch, ros_env):
    """`-p channel.target_velocity_mps=[0,2,0]` (integers, or mixed with floats) for a float-array
    parameter: rcl parses the params file by its YAML types and refused a mixed list before the
    node started (seen: the channel exited 2 after the launch's checks had passed). The checks
    write the coerced floats, and the run goes through."""
    from maisac_ros.commands.emulator import checked_graph
    from maisac_ros.commands.main import build_parser

    monkeypatch.chdir(tmp_path)
    motion = ['-p', 'channel.target_velocity_mps=[0,2,0]', '-p', 'channel.dl_users_velocity_mps=[0.5,0,0]']
    _, params = checked_graph(build_parser().parse_args(['launch', *motion, '--output', 'run']))
    ch = params['channel']['ros__parameters']
    assert ch['target_velocity_mps'] == [0.0, 2.0, 0.0] and all(type(v) is float for v in ch['target_velocity_mps'])
    assert ch['dl_users_velocity_mps'] == [0.5, 0.0, 0.0]
    r = _maisac(
        ['launch', '--cpis', '2', '--budget', 'init', '--rho', '0.2', '--quiet', *motion, '--output', 'run'],
        tmp_path,
        ros_env,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert 'run complete' in r.stderr
