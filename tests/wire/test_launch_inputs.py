"""`maisac launch` / `demo` with bad input, in this process: the checks read the nodes' declared
parameters (their modules import rclpy) and start nothing.

Bad input (any argument - the split graph's --nodes, --peers and --run-id too -, any node
parameter, the first design) is refused by the CLI before any
node starts: exit status 2, exactly one stderr line (with 'error'), no node log in the run
directory, and the good files that were there before (params.yaml of an earlier run, a bag, the
demo's summary.json) unchanged. (A run from another folder with relative paths, real processes:
tests/ros/test_launch_relative_paths.py.)
"""

from __future__ import annotations

import re
import socket
import subprocess
from pathlib import Path

import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.storage.design_file import save_design

FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']
GOOD = b'a good file from an earlier run\n'


def _in_process(capsys, args: list[str]) -> subprocess.CompletedProcess:
    """`maisac ARGS` in this process (the checks start no process; nothing to wait for)."""
    code = main(args)
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-3000:])
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert 'error' in line and 'Traceback' not in r.stderr, line
    for needle in needles:
        assert needle in line, (needle, line)
    return line


@pytest.fixture(scope='module')
def files(tmp_path_factory) -> dict[str, Path]:
    """Design files (feasible at rho 0.2, infeasible at 0.5, made with another config), a corrupt
    one, a folder, params files (bad YAML, an unknown parameter)."""
    root = tmp_path_factory.mktemp('inputs')
    config = load_config()
    good = save_design(root / 'good.npz', initial_design(config, 0.2, 42))
    infeasible = save_design(root / 'infeasible.npz', initial_design(config, 0.5, 42))
    other = load_config(overrides={'scenario.p_sen': 0.3})
    assert other.sha256 != config.sha256
    other_config = save_design(root / 'other_config.npz', initial_design(other, 0.2, 42))
    garbage = root / 'garbage.npz'
    garbage.write_bytes(b'not a zip file')
    (root / 'folder.npz').mkdir()
    bad_yaml = root / 'bad.yaml'
    bad_yaml.write_text('bs_tx: {ros__parameters: [1\n')
    unknown = root / 'unknown.yaml'
    unknown.write_text('bs_tx:\n  ros__parameters:\n    n_cpiz: 3\n')
    exponent = root / 'exponent.yaml'  # YAML 1.1 reads 1e-3 as a string: these are numbers here
    exponent.write_text('channel:\n  ros__parameters:\n    cpi_timeout_s: 2e0\n')
    plain = root / 'plain.txt'
    plain.write_text('x')
    return {
        'good': good,
        'infeasible': infeasible,
        'other': other_config,
        'garbage': garbage,
        'folder': root / 'folder.npz',
        'missing': root / 'missing.npz',
        'bad_yaml': bad_yaml,
        'unknown': unknown,
        'exponent': exponent,
        'file': plain,
    }


#: (global options, launch options, what the one line must name)
BAD_LAUNCH = [
    ([], ['--cpis', '-1'], ['--cpis', '>= 0']),
    ([], ['--cpis', 'x'], ['--cpis']),
    ([], ['--timing', 'free', '--rate-factor', 'nan'], ['--rate-factor']),
    ([], ['--timing', 'free', '--rate-factor', '-1'], ['--rate-factor', '>= 0']),
    ([], ['--rate-factor', '2'], ['--rate-factor', '--timing free']),
    ([], ['--timing', 'fast'], ['--timing']),
    ([], ['--seed', '-1'], ['--seed', '[0, ']),
    ([], ['--rho', '0'], ['--rho', '> 0']),
    ([], ['--rho', 'nan'], ['--rho']),
    ([], ['--budget', 'init', '--rho', '0.0005'], ['optimizer.rho', '[0.001, 100]']),
    ([], ['--detectors', 'nope'], ['--detectors', 'paper', "'nope'"]),
    ([], ['--detectors', 'paper', 'paper'], ['distinct']),
    ([], ['--budget', 'init', '--eve-index', '16'], ['--eve-index', '0 .. 15']),
    ([], ['--eve-index', '-2'], ['--eve-index']),
    ([], ['--scheme', 'b1'], ['require_feasible', '--allow-infeasible', 'SINR_BS 3.559 < 4']),
    ([], ['--budget', 'init', '--rho', '0.5'], ['require_feasible', '--allow-infeasible']),
    ([], ['--scheme', 'b9'], ['--scheme']),
    ([], ['--design', '{infeasible}'], ['require_feasible', '--allow-infeasible']),
    ([], ['--design', '{other}'], ['--design', 'another config', '--force']),
    (['--set', 'scenario.p_sen=0.3'], ['--design', '{good}'], ['--design', 'another config']),
    ([], ['--design', '{good}', '--rho', '0.3'], ['--rho', '0.2']),
    ([], ['--design', '{good}', '-p', 'optimizer.rho=0.3'], ['--rho', '0.2']),
    ([], ['--design', '{good}', '--budget', 'init'], ['--budget', '--design']),
    ([], ['--design', '{missing}'], ['--design', 'an existing file']),
    ([], ['--design', '{garbage}'], ['garbage.npz', 'corrupt']),
    ([], ['--design', '{folder}'], ['--design', 'not a folder']),
    ([], ['--params', '{missing}'], ['--params']),
    ([], ['--params', '{bad_yaml}'], ['--params', 'valid YAML']),
    ([], ['--params', '{unknown}'], ['bs_tx', 'unknown parameter n_cpiz']),
    (['--config', '{missing}'], [], ['--config']),
    (['--set', 'scenario.p_sen=1.5'], [], ['scenario.p_sen', '(0, 1)']),
    (['--set', 'scenario.nope=1'], [], ['scenario.nope', 'known key']),
    (['--set', 'scenario.p_sen'], [], ['--set', 'KEY=VALUE']),
    (['--set', 'scenario.p_sen=[1'], [], ['--set', 'valid YAML']),
    (['--set', 'world.position_jitter_m=-1'], [], ['world.position_jitter_m', '[0, 1]']),
    (['--set', 'world.swerling=3'], [], ['world.swerling', '0|1|2']),
    ([], ['-p', 'channel.eve_grid_index=99'], ['channel.eve_grid_index', '0 .. 15']),
    ([], ['-p', 'channel.nope=1'], ['channel: unknown parameter nope']),
    ([], ['-p', 'nobody.x=1'], ['a node of the graph', 'nobody']),
    ([], ['-p', 'bs_tx'], ['-p', 'NODE.PARAM=VALUE']),
    ([], ['-p', 'bs_tx.n_cpis=abc'], ['bs_tx.n_cpis', 'an integer']),
    ([], ['-p', 'bs_tx.rate_factor=-1'], ['bs_tx.rate_factor']),
    ([], ['-p', 'channel.cpi_timeout_s=.nan'], ['channel.cpi_timeout_s']),
    ([], ['-p', 'optimizer.scheme=b7'], ['optimizer.scheme', 'proposed']),
    ([], ['-p', 'optimizer.design_file={missing}'], ['optimizer.design_file', 'an existing file']),
    (
        [],
        ['--detectors', 'ca_cfar', '-p', 'eve_ca_cfar.detector_params={"pfa": 2}'],
        ['eve_ca_cfar.detector_params', 'pfa', '(0, 1)'],
    ),
    ([], ['-p', 'eve_paper.detector_params={"nope": 1}', '--detectors', 'paper'], ['eve_paper.detector_params']),
    ([], ['-p', 'eve_paper.detector_params=[1', '--detectors', 'paper'], ['eve_paper.detector_params', 'JSON']),
    ([], ['--record', '{tmp}/x.rrd'], ['--record', '.mcap']),
    ([], ['--record', '{file}/x.mcap'], ['--record', 'is a file, not a folder']),
    ([], ['--output', '{file}'], ['--output', 'a folder, not a file']),
    ([], ['--timeout', '0'], ['--timeout', '> 0']),
    ([], ['--timeout', '-5'], ['--timeout']),
    ([], ['--bogus'], ['unrecognized arguments: --bogus']),
    ([], ['--foxglove', '0'], ['--foxglove', '[1, 65535]']),
    ([], ['--foxglove', 'x'], ['--foxglove', "'x'"]),
    ([], ['--foxglove', '-p', 'foxglove_bridge.port=70000'], ['foxglove_bridge.port', '70000']),
    ([], ['--foxglove', '-p', 'foxglove_bridge.nope=1'], ['foxglove_bridge: unknown parameter nope']),
]


def _fill(args: list[str], files: dict[str, Path], tmp: Path) -> list[str]:
    """'{good}' -> the path of files['good'], '{tmp}' -> tmp (other braces are kept)."""
    names = {'tmp': tmp, **files}
    return [re.sub(r'\{(\w+)\}', lambda m: str(names.get(m[1], m[0])), a) for a in args]


@pytest.mark.parametrize('pre,args,needles', BAD_LAUNCH, ids=lambda v: ' '.join(v) if isinstance(v, list) else None)
def test_launch_refuses_bad_input_before_any_node_starts(tmp_path, monkeypatch, capsys, files, pre, args, needles):
    run_dir = tmp_path / 'run'
    run_dir.mkdir()
    (run_dir / 'params.yaml').write_bytes(GOOD)  # an earlier run's
    bag = tmp_path / 'good.mcap'
    bag.write_bytes(GOOD)
    extra = [] if '--output' in args else ['--output', str(run_dir)]
    extra += [] if '--record' in args else ['--record', str(bag)]
    monkeypatch.chdir(tmp_path)
    argv = [*_fill(pre, files, tmp_path), 'launch', *_fill(args, files, tmp_path), *extra, '--quiet']
    assert_one_line_error(_in_process(capsys, argv), *needles)
    assert (run_dir / 'params.yaml').read_bytes() == GOOD and bag.read_bytes() == GOOD
    assert not list(run_dir.glob('*.log')), 'a node was started'


def test_launch_refuses_unwritable_outputs(tmp_path, capsys, unwritable_dir):
    for args, needle in (
        (['--record', str(unwritable_dir / 'r.mcap')], '--record'),
        (['--output', str(unwritable_dir / 'run')], '--output'),
        (['-p', f'monitor.summary_file={unwritable_dir / "s.json"}'], 'monitor.summary_file'),
        (['-p', f'bs_tx.timing_log={unwritable_dir / "t.jsonl"}'], 'bs_tx.timing_log'),
    ):
        assert_one_line_error(_in_process(capsys, ['launch', *FAST, *args, '--quiet']), needle, 'not writable')


def test_demo_with_bad_input_keeps_the_last_summary(tmp_path, capsys, files):
    out = tmp_path / 'demo'
    out.mkdir()
    for name in ('summary.json', 'summary.txt'):
        (out / name).write_bytes(GOOD)
    for args, needle in (
        (['--cpis', '0'], '--cpis'),
        (['--scheme', 'b1'], 'require_feasible'),
        (['--detectors', 'nope'], '--detectors'),
        (['--design', str(files['other'])], 'another config'),
    ):
        assert_one_line_error(_in_process(capsys, ['demo', *args, '--output', str(out)]), needle)
        assert (out / 'summary.json').read_bytes() == GOOD and (out / 'summary.txt').read_bytes() == GOOD
        assert not (out / 'logs').exists()


def test_good_input_passes_the_checks(tmp_path, monkeypatch, files):
    """What the checks accept (no process started): both Eves' labels, a typed JSON string
    parameter, --force for another config's design, --allow-infeasible, the design's rho."""
    from maisac_ros.commands.emulator import checked_graph
    from maisac_ros.commands.main import build_parser

    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args(
        [
            'launch',
            '--detectors',
            'paper',
            'ca_cfar_direct',
            '-p',
            'eve_ca_cfar_direct.detector_params={"pfa": 1e-3}',
            '--design',
            str(files['other']),
            '--force',
            '--allow-infeasible',
            '--output',
            'run',
        ]
    )
    specs, params = checked_graph(args)
    assert [s.name for s in specs if s.module == 'eve_detector'] == ['eve_paper', 'eve_ca_cfar_direct']
    assert params['eve_ca_cfar_direct']['ros__parameters']['detector_params'] == '{"pfa": 1e-3}'
    opt = params['optimizer']['ros__parameters']
    assert opt['design_file'] == str(files['other']) and opt['rho'] == 0.2 and opt['require_feasible'] is False
    assert not (tmp_path / 'run').exists()  # nothing written by the checks


@pytest.mark.parametrize(
    ('argv', 'needle'),
    [
        (['--nodes', 'chanel'], '--nodes: must be a comma-separated list of nodes of this graph: optimizer, bs_tx'),
        (['--nodes', 'bs_tx,channel,bs_tx'], "--nodes: must be each node once (got 'bs_tx')"),
        (['--nodes', 'bs_tx', '--peers', '10.213.0.300'], '--peers: must be IPv4 addresses a.b.c.d'),
        (['--peers', 'a;b'], '--peers: must be IPv4 addresses or host names'),
        (['--nodes', 'bs_tx', '--run-id', 'a b'], '--run-id: must be 1 to 64 letters, digits, dots, dashes or'),
        (['--run-id', ''], '--run-id: must be 1 to 64 letters'),
        (['--run-id=-x'], '--run-id: must be 1 to 64 letters'),
        (['--run-id', 'r@1'], "(got 'r@1')"),
        (['--run-id', 'r' * 65], '--run-id: must be 1 to 64 letters'),
    ],
)
def test_launch_refuses_bad_nodes_peers_and_run_id_before_anything_starts(tmp_path, capsys, argv, needle):
    run_dir = tmp_path / 'run'
    code = main(['launch', *argv, '--output', str(run_dir)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and err.startswith('maisac launch: error: ') and 'Traceback' not in err
    assert needle in err, err
    assert not run_dir.exists()  # nothing written, so nothing started (the launcher makes it first)


def test_launch_and_replay_refuse_a_foxglove_port_in_use(tmp_path, capsys, files):
    """A port something listens on (here a plain socket; a second --foxglove in
    tests/ros/test_foxglove.py): one line naming --foxglove and the port, before anything starts."""
    run_dir = tmp_path / 'run'
    bag = Path(__file__).resolve().parents[1] / 'data' / 'bag_before_run_id.mcap'
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        argv = ['launch', *FAST, '--foxglove', str(port), '--output', str(run_dir), '--quiet']
        line = assert_one_line_error(_in_process(capsys, argv), '--foxglove', f'port {port} is in use')
        assert line.startswith('maisac launch: error: --foxglove: '), line
        assert not list(run_dir.glob('*.log')), 'a node was started'
        line = assert_one_line_error(_in_process(capsys, ['replay', str(bag), '--foxglove', str(port)]))
        assert line.startswith('maisac replay: error: --foxglove: ') and f'port {port} is in use' in line, line
