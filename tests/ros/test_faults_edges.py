"""The rough edges of issue 18, part 4, with real processes: what the user gets.

* ROS_DOMAIN_ID outside what DDS allows (above 232, negative, not a decimal integer): every
  command that starts rclpy processes (launch, demo, replay, topic list/echo/hz) and a node
  started by hand refuse it in one line, exit 2, before any process starts and with nothing
  written (before: the graph started and failed with ~190 lines of Fast DDS errors, or -1
  silently ran on domain 0).
* a config file with only the keys a user changes, from another folder: `maisac launch --config`
  hands it to every node (their config_file), which lay it over config/paper.yaml: the run's
  designs carry the config hash of `--set` of those keys.
* `maisac replay` of a rosbag2 bag folder (metadata.yaml + .mcap files, written by the rosbags
  library): every message is played, in the order of the folder's files, into live listeners.
* recording when the disk fills (a 320 KiB tmpfs mounted for the test; skipped only if the kernel
  refuses the mount): the run stops with status 1 and a line naming the disk and the file, the bag
  is left unfinalised with its complete chunks readable by `maisac recover`, and nothing says the
  run is complete.
* `launch --design` of a design made with another optimiser setting (`--set
  optimizer.method=gradient`): runs without `--force` (same problem_sha256); one made for another
  scenario is refused, and an old file without problem_sha256 is judged by config_sha256 as before.

With ``MAISAC_FAULT_TABLE=<file>`` the measured outcome of every case is written there as a
Markdown table (docs/faults.md, "Rough edges").
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.resources import project_root

MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']
FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']
STARTS_GRAPH = (
    'starts the graph as separate processes: start-up and the CPI rate depend on the load of a shared 2-core machine'
)
OLD_BAG = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'
#: the measured outcome of each case, for the table (MAISAC_FAULT_TABLE)
RESULTS: list[dict] = []


@pytest.fixture(scope='module', autouse=True)
def fault_table():
    yield
    target = os.environ.get('MAISAC_FAULT_TABLE')
    if target and RESULTS:
        head = '| case | exit | took [s] | the user is told |\n|---|---|---|---|\n'
        Path(target).write_text(
            head + ''.join(f'| {r["case"]} | {r["exit"]} | {r["took"]} | {r["told"]} |\n' for r in RESULTS)
        )


def _maisac(args, env, cwd=None, timeout=240) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    r = subprocess.run(
        MAISAC + list(args), env=env, cwd=str(cwd or project_root()), capture_output=True, text=True, timeout=timeout
    )
    return r, time.monotonic() - t0


def _processes_mentioning(text: str) -> set[int]:
    """Pids of live processes whose command line mentions ``text`` (this test's folder)."""
    out = set()
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                if text.encode() in (entry / 'cmdline').read_bytes():
                    out.add(int(entry.name))
            except OSError:
                continue
    return out


def _cell(text: str, limit: int = 230) -> str:
    """One table cell: the test's temporary folders as <tmp>/, ROS log stamps cut, no '|'."""
    import re

    text = re.sub(r'/tmp/pytest-of-[^/]+/pytest-\d+/[^/ ]+/', '<tmp>/', text)
    text = re.sub(r'^\[\w+\] \[[0-9.]+\] ', '', text.strip())
    text = ' '.join(text.split()).replace('|', '/')
    return text if len(text) <= limit else text[: limit - 1] + '…'


@pytest.mark.parametrize('domain', ['233', '-1', '12abc'])
def test_a_domain_id_dds_cannot_use_is_refused_before_anything_starts(domain, ros_env, tmp_path):
    env = dict(ros_env, ROS_DOMAIN_ID=domain)
    commands = {
        'launch': [
            'launch',
            '--cpis',
            '2',
            *FAST,
            '--output',
            str(tmp_path / 'run'),
            '--record',
            str(tmp_path / 'r.mcap'),
        ],
        'demo': ['demo', '--output', str(tmp_path / 'demo')],
        'replay': ['replay', str(OLD_BAG)],
        'topic list': ['topic', 'list'],
        'topic echo': ['topic', 'echo', '/maisac/pulse'],
        'topic hz': ['topic', 'hz', '/maisac/pulse'],
    }
    for name, args in commands.items():
        r, took = _maisac(args, env, timeout=60)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, (name, r.returncode, r.stderr[-2000:])
        assert lines[0] == (
            f'maisac {name}: error: ROS_DOMAIN_ID: must be a decimal integer in 0..232 (DDS derives its UDP ports '
            f"from it: 7400 + 250 * id + offsets must stay below 65536), or unset for 0 (got '{domain}')"
        ), lines[0]
        assert r.stdout == ''
        if name == 'launch':
            RESULTS.append(
                {'case': f'ROS_DOMAIN_ID={domain}: maisac launch (also demo, replay, topic, a node)', 'exit': 2,
                 'took': f'{took:.1f}', 'told': _cell(lines[0])}
            )  # fmt: skip
    assert not list(tmp_path.iterdir()), 'something was written'
    assert not _processes_mentioning(str(tmp_path)), 'a process of the run is alive'
    # a node started by hand (ros2 run / the launch file) says the same in one line
    r = subprocess.run(
        [sys.executable, '-m', 'maisac_ros.nodes.channel'], env=env, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and r.stderr.strip().startswith('channel: error: ROS_DOMAIN_ID: must be'), r.stderr


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_config_file_with_one_key_reaches_every_node(ros_env, tmp_path):
    """From a folder outside the project: `--config mine.yaml` with one key (before: the nodes
    and the CLI refused it, `scenario.wavelength_m: must be present`)."""
    (tmp_path / 'mine.yaml').write_text('scenario:\n  p_sen: 0.25\n')
    r, took = _maisac(
        ['--config', 'mine.yaml', 'launch', '--cpis', '2', *FAST, '--output', 'out', '--record', 'run.mcap', '--quiet'],
        ros_env,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    from maisac_ros.simulation.cpi import simulate_cpi
    from maisac_ros.storage.reader import decode_bag
    from maisac_ros.wire.values import design_from_msg

    want = load_config(overrides={'scenario.p_sen': 0.25})
    designs, maps = {}, {}
    for m in decode_bag(tmp_path / 'run.mcap'):
        if m.topic == '/maisac/design':
            designs[int(m.data.valid_from_cpi)] = m.data
        elif m.topic == '/maisac/eve/paper/dd_map':
            maps[int(m.data.cpi)] = np.asarray(m.data.power).reshape(len(m.data.delays), len(m.data.dopplers_hz))
    assert str(designs[0].config_sha256) == want.sha256  # the optimizer node read it
    assert sorted(maps) == [0, 1]
    for k, power in maps.items():  # bs_tx, the channel and Eve read it: the maps of p_sen = 0.25
        design = design_from_msg(designs[max(v for v in designs if v <= k)], want)
        ref = simulate_cpi(design, want, want.scenario.eve_grid_m[0], 2026, k)
        np.testing.assert_allclose(power, ref.eve_map[0], rtol=1e-9, atol=0)
    params = (tmp_path / 'out' / 'params.yaml').read_text()
    assert f'config_file: {tmp_path / "mine.yaml"}' in params
    RESULTS.append(
        {'case': 'a config file with one key (`scenario: {p_sen: 0.25}`), from another folder: launch --config',
         'exit': 0, 'took': f'{took:.1f}',
         'told': 'run complete; every node read it over config/paper.yaml (the designs carry the hash of --set '
                 'scenario.p_sen=0.25)'}
    )  # fmt: skip


@pytest.mark.timing_sensitive(reason='discovery of the replaying process by the listener on a shared 2-core machine')
def test_replay_of_a_rosbag2_bag_folder(ros_env, tmp_path):
    from maisac_ros.storage.reader import bag_topics
    from tests.helpers.rosbag2_folders import write_rosbag2_folder

    folder = tmp_path / 'bag'
    write_rosbag2_folder(OLD_BAG, folder, parts=2)
    n_detections = bag_topics(OLD_BAG)['/maisac/eve/paper/detection']['count']
    listener = subprocess.Popen(
        MAISAC + ['topic', 'echo', '/maisac/eve/paper/detection', '--count', str(n_detections), '--timeout', '60',
                  '--max-items', '0'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(2.0)
        r, took = _maisac(['replay', str(folder), '--rate', '4'], ros_env, timeout=120)
        out, err = listener.communicate(timeout=90)
    finally:
        listener.kill()
    assert r.returncode == 0, r.stderr[-2000:]
    total = sum(v['count'] for v in bag_topics(OLD_BAG).values())
    assert f'replayed {total} messages on ' in r.stdout, r.stdout
    assert listener.returncode == 0, err
    cpis = [int(line.split(': ')[1]) for line in out.splitlines() if line.startswith('cpi: ')]
    assert cpis == sorted(cpis) and len(cpis) == n_detections, out  # every file, in order
    RESULTS.append(
        {'case': 'maisac replay of a rosbag2 bag folder (2 .mcap files + metadata.yaml, written by rosbags)',
         'exit': 0, 'took': f'{took:.1f}',
         'told': _cell(r.stdout.strip().splitlines()[-1].replace(str(folder), '<tmp>/bag'))
                 + f'; a live listener got its {n_detections} detections in order'}
    )  # fmt: skip


@pytest.fixture
def small_disk(tmp_path):
    """A 320 KiB tmpfs mounted for the test (the bag's disk); skipped only if the kernel refuses."""
    mount = tmp_path / 'small'
    mount.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=320k', 'tmpfs', str(mount)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs here: {r.stderr.strip() or r.returncode}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], check=False)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_recording_stops_when_the_disk_fills(ros_env, tmp_path, small_disk):
    bag = small_disk / 'run.mcap'
    r, took = _maisac(
        ['launch', '--cpis', '0', *FAST, '--record', str(bag), '--output', str(tmp_path / 'run'), '--quiet',
         '--stall-timeout', '5', '--timeout', '200',
         # chunks of 64 KiB (not 1 MiB): complete chunks before the disk fills on a fast host too - with
         # 1 MiB a host that records 190 KiB within the first 1 s flush period kept no complete chunk
         '-p', 'recorder.chunk_size=65536'],
        ros_env,
    )  # fmt: skip
    assert r.returncode == 1, r.stderr[-3000:]
    assert "node 'recorder' stopped with exit code 1; stopping the run" in r.stderr
    told = next(line for line in r.stderr.splitlines() if 'recording stopped: the disk is full' in line)
    assert f'writing {bag} on the filesystem at {small_disk} (tmpfs, 320.0 KiB,' in told, told
    assert f'`maisac recover {bag} -o FIXED.mcap`' in told
    assert 'run complete' not in r.stderr and f'the bag {bag} is not finalised' in r.stderr
    assert not Path(str(bag) + '.report.json').exists()
    # its complete prefix: recover reads it, and says how many messages the full disk cost
    from maisac_ros.storage.ledger import recovery_report
    from maisac_ros.storage.reader import decode_bag

    rec = recovery_report(bag, tmp_path / 'fixed.mcap')
    assert (
        rec['recovered'] > 0
        and rec['received'] >= rec['recovered']
        and rec['lost'] == rec['received'] - rec['recovered']
    )
    cpis = sorted(
        {int(m.data.cpi) for m in decode_bag(tmp_path / 'fixed.mcap') if m.topic == '/maisac/eve/paper/detection'}
    )
    assert cpis == list(range(len(cpis))) and cpis, cpis
    r2, _ = _maisac(['recover', str(bag), '-o', str(tmp_path / 'fixed2.mcap')], ros_env)
    assert r2.returncode == 0 and f'recovered {rec["recovered"]} messages' in r2.stdout, r2.stdout
    RESULTS.append(
        {'case': 'recording onto a disk that fills (a 320 KiB tmpfs; launch --cpis 0 --record)', 'exit': 1,
         'took': f'{took:.1f}',
         'told': _cell(told.strip().removeprefix('| ').strip(), 300)
                 + f'; `maisac recover`: {rec["recovered"]} of {rec["received"]} messages '
                 f'({len(cpis)} CPIs complete), {rec["lost"]} lost; no "run complete"'}
    )  # fmt: skip


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_design_of_another_optimiser_setting_runs_without_force(ros_env, tmp_path):
    r, _ = _maisac(['--set', 'optimizer.method=gradient', 'init-design', '--rho', '0.2', '-o', str(tmp_path / 'g.npz')],
                   ros_env)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r, _ = _maisac(
        ['--set', 'scenario.p_sen=0.3', 'init-design', '--rho', '0.2', '-o', str(tmp_path / 'p.npz')], ros_env
    )
    assert r.returncode == 0, r.stderr
    old = tmp_path / 'old.npz'  # the gradient design as a file from before problem_sha256
    with np.load(tmp_path / 'g.npz') as data:
        np.savez(old, **{k: data[k] for k in data.files if k != 'problem_sha256'})
    run = ['launch', '--cpis', '2', '--detectors', 'paper', '--quiet']
    r, took = _maisac([*run, '--design', str(tmp_path / 'g.npz'), '--output', str(tmp_path / 'g')], ros_env)
    assert r.returncode == 0 and 'run complete' in r.stderr, r.stderr[-3000:]
    assert 'another config' not in r.stderr
    assert json.loads((tmp_path / 'g' / 'summary.json').read_text())['cpis'] == 2
    RESULTS.append(
        {'case': 'launch --design of a design made with --set optimizer.method=gradient (no --force)', 'exit': 0,
         'took': f'{took:.1f}', 'told': 'run complete (same problem_sha256; before: refused without --force)'}
    )  # fmt: skip
    for design, hash_name in (('p.npz', 'problem_sha256'), ('old.npz', 'config_sha256')):
        r, took = _maisac([*run, '--design', str(tmp_path / design), '--output', str(tmp_path / 'x')], ros_env)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
        assert 'was made with another config' in lines[0] and hash_name in lines[0], lines[0]
        assert not (tmp_path / 'x').exists()
        what = 'another scenario' if design == 'p.npz' else 'an old file (no problem_sha256)'
        RESULTS.append(
            {'case': f'launch --design of {what}', 'exit': 2, 'took': f'{took:.1f}',
             'told': _cell(lines[0].replace(str(tmp_path) + '/', ''))}
        )  # fmt: skip
