"""Bad input to every command that runs no node: exit status 2, exactly one stderr line (with
'error'), before any work, and nothing written: every file of the working folder - good outputs
of earlier runs among them - is byte for byte what it was, and no file is added.

(`launch` / `demo`: tests/wire/test_launch_inputs.py; the shared argument types: test_inputs.py.)
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.storage.design_file import save_design

QUICK = [
    '--set',
    'optimizer.stage_iterations={mws: 1, hc: 1, edd: 0, bcp: 0}',
    '--set',
    'optimizer.beam.powell_maxiter=2',
    '--set',
    'optimizer.random_starts=1',
]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Path:
    """A folder with the good outputs of earlier runs, and bad inputs beside them."""
    from tests.helpers.synthetic_run import synthetic_run

    root = tmp_path_factory.mktemp('work')
    config = load_config()
    save_design(root / 'd.npz', initial_design(config, 0.2, 42))
    save_design(root / 'other.npz', initial_design(load_config(overrides={'scenario.p_sen': 0.3}), 0.2, 42))
    bag = synthetic_run(root / 'run.mcap', n_cpi=2).bag
    (root / 'trunc.mcap').write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    (root / 'empty.mcap').write_bytes(b'')
    (root / 'foreign.mcap').write_bytes((root / 'd.npz').read_bytes())
    (root / 'folder.mcap').mkdir()
    (root / 'folder.npz').mkdir()
    (root / 'garbage.npz').write_bytes(b'not a zip file')
    (root / 'bad.yaml').write_text('scenario: [1\n')
    (root / 'file').write_text('a file')
    for name in ('e.json', 'maps.png', 'v.rrd', 'recover.json', 'info.json', 'fixed.mcap'):
        (root / name).write_text(f'good {name} of an earlier run')
    for name in ('lg/league.json', 'lg/league.csv', 'r/results.json', 'r/run.json', 'sw/results.json'):
        (root / name).parent.mkdir(exist_ok=True)
        (root / name).write_text(f'good {name} of an earlier run')
    return root


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob('*'))}


#: (arguments, what the one line must name); '{unwritable}' is a folder nobody can write to.
BAD = [
    # global options
    (['--set', 'scenario.p_sen', 'evaluate', 'd.npz'], ['--set', 'KEY=VALUE']),
    (['--set', '=3', 'evaluate', 'd.npz'], ['--set']),
    (['--set', 'scenario.p_sen=[1', 'evaluate', 'd.npz'], ['--set', 'valid YAML']),
    (['--set', 'scenario.p_sen=1.5', 'evaluate', 'd.npz'], ['scenario.p_sen', '(0, 1)']),
    (['--set', 'scenario.p_sen=nan', 'evaluate', 'd.npz'], ['scenario.p_sen']),
    (['--set', 'scenario.nope=1', 'evaluate', 'd.npz'], ['scenario.nope', 'known key']),
    (['--set', 'nope.deeper=1', 'evaluate', 'd.npz'], ['nope.deeper']),
    (['--set', 'optimizer.convergence_rtol=1e-3x', 'evaluate', 'd.npz'], ['optimizer.convergence_rtol']),
    (['--config', 'missing.yaml', 'evaluate', 'd.npz'], ['--config', 'an existing file']),
    (['--config', 'folder.npz', 'evaluate', 'd.npz'], ['--config', 'not a folder']),
    (['--config', 'bad.yaml', 'evaluate', 'd.npz'], ['config', 'valid YAML']),
    (['nope'], ['invalid choice']),
    ([], ['required']),
    # the world (docs/model.md §11): checked before the Monte Carlo starts
    (
        ['--set', 'world.position_jitter_m=-0.001', 'evaluate', 'd.npz', '--trials', '2'],
        ['world.position_jitter_m', '[0, 1]'],
    ),
    (['--set', 'world.port_pitch_m=-1e-3', 'evaluate', 'd.npz', '--trials', '2'], ['world.port_pitch_m']),
    (['--set', 'world.rician_k_db=K', 'evaluate', 'd.npz', '--trials', '2'], ['world.rician_k_db', 'inf']),
    (['--set', 'world.swerling=3', 'evaluate', 'd.npz', '--trials', '2'], ['world.swerling', '0|1|2']),
    (['--set', 'world.multipath=1', 'evaluate', 'd.npz', '--trials', '2'], ['world.multipath', 'known key']),
    # a design that expects the world (docs/model.md §12): checked before the design starts
    (
        ['--set', 'optimizer.robust.position_jitter_m=-0.001', 'optimize', '--rho', '0.5', '-o', 'r.npz'],
        ['optimizer.robust.position_jitter_m', '[0, 1]'],
    ),
    (
        ['--set', 'optimizer.robust.aggregate=median', 'optimize', '--rho', '0.5', '-o', 'r.npz'],
        ['optimizer.robust.aggregate', 'mean|cvar'],
    ),
    (
        ['--set', 'optimizer.robust.cvar_alpha=0', 'optimize', '--rho', '0.5', '-o', 'r.npz'],
        ['optimizer.robust.cvar_alpha', '(0, 1]'],
    ),
    (['--set', 'world.eve_positions=dense:0x4', 'evaluate', 'd.npz', '--trials', '2'], ['world.eve_positions']),
    (
        ['--set', 'world.clutter=[{position_m: [1, 2, 0], reflectivity: x}]', 'evaluate', 'd.npz', '--trials', '2'],
        ['world.clutter[0].reflectivity'],
    ),
    ([*QUICK, '--set', 'world.csi_error=-1', 'reproduce', 'fig3', '--out', 'r'], ['world.csi_error']),
    # init-design
    (['init-design', '-o', 'x.npz'], ['--rho']),
    (['init-design', '--rho', '0', '-o', 'x.npz'], ['--rho', '(0, 100]']),
    (['init-design', '--rho', 'inf', '-o', 'x.npz'], ['--rho']),
    (['init-design', '--rho', '0.5', '--seed', '-1', '-o', 'x.npz'], ['--seed', '[0, ']),
    (['init-design', '--rho', '0.5', '--seed', '1.5', '-o', 'x.npz'], ['--seed']),
    (['init-design', '--rho', '0.5', '-o', 'x.png'], ['-o', '.npz']),
    (['init-design', '--rho', '0.5', '-o', 'folder.npz'], ['-o', 'not a folder']),
    (['init-design', '--rho', '0.5', '-o', 'file/x.npz'], ['-o', 'is a file, not a folder']),
    (['init-design', '--rho', '0.5', '-o', '{unwritable}/x.npz'], ['-o', 'not writable']),
    (['--set', 'geometry.d_min_rx_m=0.05', 'init-design', '--rho', '0.1', '-o', 'x.npz'], ['C_r']),
    # evaluate
    (['evaluate', 'missing.npz'], ['D.npz', 'an existing file']),
    (['evaluate', 'folder.npz'], ['not a folder']),
    (['evaluate', 'garbage.npz'], ['garbage.npz', 'corrupt']),
    (['evaluate', 'run.mcap'], ['run.mcap']),
    (['evaluate', 'd.npz', '--trials', '0'], ['--trials', '>= 1']),
    (['evaluate', 'd.npz', '--trials', '-5'], ['--trials', '>= 1']),
    (['evaluate', 'd.npz', '--trials', 'nan'], ['--trials']),
    (['evaluate', 'd.npz', '--trials', '2', '--seed', '-1'], ['--seed']),
    (['evaluate', 'd.npz', '--seed', '3'], ['--seed', '--trials']),
    (['evaluate', 'd.npz', '--json', 'e.txt'], ['--json', '.json']),
    (['evaluate', 'd.npz', '--trials', '1', '--json', '{unwritable}/e.json'], ['--json', 'not writable']),
    # plot-maps
    (['plot-maps', 'd.npz', '-o', 'maps.xyz'], ['-o', '.png']),
    (['plot-maps', 'd.npz', '-o', 'maps'], ['-o', '.png']),
    (['plot-maps', 'd.npz', '-o', '{unwritable}/maps.png'], ['-o', 'not writable']),
    (['plot-maps', 'garbage.npz', '-o', 'maps.png'], ['garbage.npz']),
    # optimize
    (['optimize', '--rho', '0', '-o', 'x.npz'], ['--rho']),
    (['optimize', '--rho', '0.5', '--seed', '-1', '-o', 'x.npz'], ['--seed']),
    (['optimize', '--rho', '0.5', '--jobs', '0', '-o', 'x.npz'], ['--jobs', '>= 1']),
    (['optimize', '--rho', '0.5', '--scheme', 'b9', '-o', 'x.npz'], ['--scheme']),
    (['optimize', '--rho', '0.5', '-o', 'x.json'], ['-o', '.npz']),
    (['optimize', '--rho', '0.5', '-o', '{unwritable}/x.npz'], ['-o', 'not writable']),
    # reproduce
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--trials', '-5'], ['--trials', '>= 1']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--trials', '0'], ['--trials', '>= 1']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--jobs', '0'], ['--jobs', '>= 1']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--seed', '-1'], ['--seed']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--rho-list', '0.5', '0'], ['--rho-list', '(0, 100]']),
    ([*QUICK, 'reproduce', 'fig2', '--out', 'r', '--rho-list', '0.3'], ['--rho-list', 'fig2']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--seeds', '0'], ['--seeds']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--scheduler', 'nowhere'], ['--scheduler']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'r', '--scheduler', 'tcp://h:1', '--jobs', '2'], ['--jobs']),
    ([*QUICK, 'reproduce', 'fig9', '--out', 'r'], ['invalid choice']),
    ([*QUICK, 'reproduce', 'fig3', '--out', 'file'], ['--out', 'a folder, not a file']),
    ([*QUICK, 'reproduce', 'fig3', '--out', '{unwritable}/r'], ['--out', 'not writable']),
    # sweep
    ([*QUICK, 'sweep', '--out', 'sw', '--workers', '0'], ['--workers', '>= 1']),
    ([*QUICK, 'sweep', '--out', 'file'], ['--out', 'a folder, not a file']),
    ([*QUICK, 'sweep', '--out', 'sw', '--grid', 'scenario.nope=1,2'], ['--grid scenario.nope']),
    ([*QUICK, 'sweep', '--out', 'sw', '--grid', 'rho=0,1'], ['rho']),
    ([*QUICK, 'sweep', '--out', 'sw', '--seeds', '5-1'], ['--seeds']),
    ([*QUICK, 'sweep', '--out', 'sw', '--schemes', 'b9'], ['--schemes']),
    # view
    (['view', 'run.mcap'], ['-o RUN.rrd', '--spawn']),
    (['view', 'run.mcap', '-o', 'v.png'], ['-o', '.rrd']),
    (['view', 'run.mcap', '-o', '{unwritable}/v.rrd'], ['-o', 'not writable']),
    (['view', 'missing.mcap', '-o', 'v.rrd'], ['BAG', 'an existing MCAP file or rosbag2 bag folder']),
    (['view', 'folder.mcap', '-o', 'v.rrd'], ['BAG', 'a folder without metadata.yaml or .mcap files']),
    (['view', 'empty.mcap', '-o', 'v.rrd'], ['empty.mcap', 'empty']),
    (['view', 'foreign.mcap', '-o', 'v.rrd'], ['foreign.mcap', 'another format']),
    (['view', 'trunc.mcap', '-o', 'v.rrd'], ['trunc.mcap', 'not finalised', 'maisac recover']),
    # league
    (['league', 'trunc.mcap', '-o', 'lg'], ['trunc.mcap', 'not finalised', 'maisac recover', '--recover']),
    (['league', 'empty.mcap', '-o', 'lg'], ['empty.mcap']),
    (['league', 'foreign.mcap', '-o', 'lg'], ['foreign.mcap']),
    (['league', 'run.mcap', '-o', 'lg', '--detectors', 'nope'], ['--detectors', 'ca_cfar']),
    (['league', 'run.mcap', '-o', 'lg', '--detectors', 'paper', 'paper'], ['--detectors', 'distinct']),
    (['league', 'run.mcap', '-o', 'lg', '--eve-index', '16'], ['--eve-index', '0 .. 15']),
    (['league', 'run.mcap', '-o', 'lg', '--eve-index', '-1'], ['--eve-index']),
    (['league', 'run.mcap', '-o', 'lg', '--param', 'nope.x=1'], ['--param', 'nope']),
    (['league', 'run.mcap', '-o', 'lg', '--param', 'ca_cfar.pfa=2'], ['ca_cfar.pfa', '(0, 1)']),
    (['league', 'run.mcap', '-o', 'lg', '--param', 'ca_cfar.nope=1'], ['ca_cfar', 'nope']),
    (['league', 'run.mcap', '-o', 'lg', '--param', 'ca_cfar'], ['--param', 'DETECTOR.KEY=VALUE']),
    (['league', 'run.mcap', '-o', 'file'], ['-o', 'a folder, not a file']),
    (['league', 'run.mcap', '-o', '{unwritable}/lg'], ['-o', 'not writable']),
    # replay (the bag and the options are checked before ROS starts)
    (['replay', 'trunc.mcap'], ['trunc.mcap', 'maisac recover']),
    (['replay', 'empty.mcap'], ['empty.mcap']),
    (['replay', 'missing.mcap'], ['an existing MCAP file or rosbag2 bag folder']),
    (['replay', 'run.mcap', '--rate', '-1'], ['--rate', '>= 0']),
    (['replay', 'run.mcap', '--rate', 'nan'], ['--rate']),
    (['replay', 'run.mcap', '--min-subscribers', '-1'], ['--min-subscribers']),
    (['replay', 'run.mcap', '--wait-timeout', '-1'], ['--wait-timeout']),
    (['replay', 'run.mcap', '--topics', '/nope/*'], ['--topics', '/maisac/design']),
    (['replay', 'run.mcap', '--remap', '/maisac/design'], ['remap', 'FROM:=TO']),
    (['replay', 'run.mcap', '--remap', '/nope:=/x'], ['--remap', '/nope']),
    # recover
    (['recover', 'empty.mcap'], ['empty.mcap']),
    (['recover', 'foreign.mcap'], ['foreign.mcap', 'another format']),
    (['recover', 'folder.mcap'], ['not a folder']),
    (['recover', 'trunc.mcap', '-o', 'trunc.mcap'], ['-o', 'another file than the bag']),
    (['recover', 'trunc.mcap', '-o', 'fixed.txt'], ['-o', '.mcap']),
    (['recover', 'trunc.mcap', '-o', '{unwritable}/f.mcap'], ['-o', 'not writable']),
    (['recover', 'trunc.mcap', '--json', '{unwritable}/r.json'], ['--json', 'not writable']),
    # bag info, topic (checked before ROS starts)
    (['bag', 'info', 'empty.mcap'], ['bag info', 'empty.mcap']),
    (['bag', 'info', 'foreign.mcap'], ['foreign.mcap']),
    (['bag', 'info', 'folder.mcap'], ['a folder without metadata.yaml or .mcap files']),
    (['bag', 'info', 'missing.mcap'], ['an existing MCAP file or rosbag2 bag folder']),
    (['bag', 'info', 'run.mcap', '--json', 'i.txt'], ['--json', '.json']),
    (['bag'], ['required']),
    (['topic', 'echo', '/a b'], ['topic echo', 'TOPIC', 'a valid ROS topic name']),
    (['topic', 'echo', '/maisac/pulse', '--count', '0'], ['--count', '>= 1']),
    (['topic', 'echo', '/maisac/pulse', '--once', '--count', '2'], ['--once', '--count']),
    (['topic', 'echo', '/maisac/pulse', '--timeout', '0'], ['--timeout']),
    (['topic', 'hz', '/maisac/pulse', '--window', '1'], ['--window', '>= 2']),
    (['topic', 'hz', '/maisac/pulse', '--duration', '-1'], ['--duration']),
    (['topic', 'list', '--wait', '0'], ['--wait']),
    (['topic', 'pub', '/x'], ['invalid choice']),
]


def _ids(value):
    return ' '.join(value) if isinstance(value, list) and value and isinstance(value[0], str) and value[0] else None


@pytest.mark.parametrize('args,needles', BAD, ids=_ids)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(workspace, unwritable_dir, monkeypatch, capsys, args, needles):
    monkeypatch.chdir(workspace)
    args = [re.sub(r'\{unwritable\}', str(unwritable_dir), a) for a in args]
    before = _snapshot(workspace)
    code = main(args)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err[-2000:])
    assert len(lines) == 1 and 'error' in lines[0] and 'Traceback' not in err, err
    assert lines[0].startswith('maisac'), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert _snapshot(workspace) == before, 'a file was written, changed or removed'


def test_warnings_are_one_line_and_the_work_goes_on(workspace, monkeypatch, capsys, tmp_path):
    """A design of another config is evaluated (a warning line), the JSON says so."""
    monkeypatch.chdir(workspace)
    out_json = tmp_path / 'o.json'
    code = main(['evaluate', 'other.npz', '--json', str(out_json)])
    _, err = capsys.readouterr()
    assert code == 0
    (line,) = err.strip().splitlines()
    assert line.startswith('maisac evaluate: warning:') and 'another config' in line and 'other.npz' in line
    assert json.loads(out_json.read_text())['config_matches'] is False


def test_exponent_numbers_on_the_command_line(workspace, monkeypatch, capsys, tmp_path):
    """`--set KEY=1e-3` and `--param det.pfa=1e-3`: numbers (YAML 1.1 reads strings)."""
    monkeypatch.chdir(workspace)
    code = main(['--set', 'scenario.noise_power=1e-3', 'evaluate', 'd.npz'])
    out, err = capsys.readouterr()
    assert code == 0 and err == '', err
    assert '(made with a different config)' not in out  # 1e-3 is the shipped 1.0e-3: the same config
    code = main(
        ['league', 'run.mcap', '-o', str(tmp_path / 'lg'), '--detectors', 'ca_cfar', '--param', 'ca_cfar.pfa=1e-3']
    )
    assert code == 0, capsys.readouterr().err
    assert json.loads((tmp_path / 'lg' / 'league.json').read_text())['detectors'][0]['detector'] == 'ca_cfar'


def test_relative_outputs_land_in_the_working_folder(workspace, tmp_path, monkeypatch, capsys):
    """Paths mean what the user typed from where they typed it; messages show them as typed."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'sub').mkdir()
    monkeypatch.chdir(tmp_path / 'sub')
    code = main(['init-design', '--rho', '0.2', '-o', '../made/d.npz'])
    out, _ = capsys.readouterr()
    assert code == 0 and (tmp_path / 'made' / 'd.npz').is_file()
    assert out.startswith(f'wrote {tmp_path / "made" / "d.npz"}:')  # outside the folder: absolute
    code = main(['evaluate', '../made/d.npz', '--json', 'e.json'])
    out, _ = capsys.readouterr()
    assert code == 0 and (tmp_path / 'sub' / 'e.json').is_file() and 'wrote e.json' in out
