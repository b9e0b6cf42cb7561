"""Fault injection with real processes: what the user gets from `maisac launch`.

* SIGKILL and SIGSTOP of each node kind (optimizer, bs_tx, channel, an Eve detector,
  bs_sensing, ue_rx, monitor) and of the recorder, once CPIs flow: the run stops with status 1
  and a message naming the node (a killed node: its signal; a stopped one: after
  ``--stall-timeout``, 3 s here), no process is left, the summary of what came in is printed
  (unless the monitor is the one gone), and the bag is finalised with only this run's messages
  — or, when the recorder itself was killed, the user is told it is not and `maisac recover`
  keeps its complete chunks.
* Two runs on one ROS domain at once (different seeds): both complete (status 0), each says
  another run is on the domain, each bag holds its own run only, 20 CPIs of 16 pulses, and its
  Eve maps equal `simulation.cpi.simulate_cpi` of its own designs and seed; the messages of the
  other run are counted in the summary.
* A run started from another folder with relative paths: ``--output`` and ``--record`` land
  where the user is.

With ``MAISAC_FAULT_TABLE=<file>`` the measured outcome of every case is written there as a
Markdown table (docs/faults.md holds one such table).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from maisac_ros.resources import project_root

STARTS_GRAPH = (
    'starts the graph as separate processes and injects a fault once CPIs flow: start-up and the CPI rate '
    'depend on the load of a shared 2-core machine'
)
MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']
FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']
STALL_S = 3.0
L = 16
NODES = ('optimizer', 'bs_tx', 'channel', 'eve_paper', 'bs_sensing', 'ue_rx', 'monitor', 'recorder')
CONSUMERS = ('channel', 'eve_paper', 'bs_sensing', 'ue_rx')
#: the measured outcome of each case, for the table (MAISAC_FAULT_TABLE)
RESULTS: list[dict] = []


@pytest.fixture(scope='module', autouse=True)
def fault_table():
    yield
    target = os.environ.get('MAISAC_FAULT_TABLE')
    if target and RESULTS:
        Path(target).write_text(_table(RESULTS))


def _table(rows: list[dict]) -> str:
    head = (
        '| fault | exit | stopped after [s] | the user is told | summary printed | bag '
        '| lost, and how it is reported |\n'
        '|---|---|---|---|---|---|---|\n'
    )
    return head + ''.join(
        f'| {r["fault"]} | {r["exit"]} | {r["stop_s"]} | {r["message"]} | {r["summary"]} | {r["bag"]} | {r["lost"]} |\n'
        for r in rows
    )


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def _processes_mentioning(text: str) -> list[int]:
    out = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if text.encode() in (entry / 'cmdline').read_bytes() and _alive(int(entry.name)):
                    out.append(int(entry.name))
            except OSError:
                pass
    return out


def _node_pid(run_dir: Path, name: str) -> int:
    """The pid of node ``name`` of the run in ``run_dir`` (its command line names both)."""
    for pid in _processes_mentioning(str(run_dir / 'params.yaml')):
        args = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        if f'__node:={name}'.encode() in args:
            return pid
    raise AssertionError(f'no process of node {name} in {run_dir}')


def _launch(args: list[str], run_dir: Path, env, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        MAISAC + ['launch', *args, '--quiet', '--output', str(run_dir), '--stall-timeout', str(STALL_S)],
        env=env,
        cwd=str(cwd or project_root()),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _progress(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / 'progress.json').read_text())
    except (OSError, ValueError):
        return {}


def _wait_for_cpis(proc: subprocess.Popen, run_dir: Path, n: int, timeout_s: float = 150) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f'launcher exited early ({proc.returncode}): {proc.stderr.read()[-3000:]}')
        if _progress(run_dir).get('cpis_done', 0) >= n:
            return
        time.sleep(0.1)
    raise AssertionError(f'fewer than {n} CPIs after {timeout_s} s: {_progress(run_dir)}')


def _kill_all(proc: subprocess.Popen, run_dir: Path) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for pid in _processes_mentioning(str(run_dir)):
        os.kill(pid, signal.SIGCONT)
        os.kill(pid, signal.SIGKILL)


_RUN_ID = re.compile(r'\b\d{8}-\d{6}-[0-9a-f]{6}\b')
_TMP = re.compile(r'/\S*/(run\.mcap|[ab]\.mcap)')


def _short(text: str, limit: int = 150) -> str:
    """One table cell: bag paths by their file name, run ids as <run>, no '|', at most ``limit``."""
    text = _RUN_ID.sub('<run>', _TMP.sub(r'\1', ' '.join(text.split()))).replace('|', '/')
    text = text.replace('pulses lost per consumer: bs_sensing 0, channel 0, eve_paper 0, ue_rx 0', 'no pulse lost')
    return text if len(text) <= limit else text[: limit - 1] + '…'


def _told_of_losses(out: str, err: str) -> str:
    """What the launcher printed about losses: the summary's line and its account of the bag."""
    said = [
        line
        for line in out.splitlines()
        if line.startswith(('pulses lost per consumer', 'run ', 'another run on this ROS domain'))
    ]
    said += [
        line.removeprefix('maisac launch: ')
        for line in err.splitlines()
        if line.startswith('maisac launch: ') and ('bag' in line or 'no summary' in line)
    ]
    return '; '.join(said)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
@pytest.mark.parametrize('sig', ['SIGKILL', 'SIGSTOP'])
@pytest.mark.parametrize('node', NODES)
def test_fault(node, sig, tmp_path, ros_env):
    run_dir, bag = tmp_path / 'run', tmp_path / 'run.mcap'
    proc = _launch(['--cpis', '0', *FAST, '--record', str(bag)], run_dir, ros_env)
    try:
        _wait_for_cpis(proc, run_dir, 3)
        pid = _node_pid(run_dir, node)
        t0 = time.monotonic()
        os.kill(pid, getattr(signal, sig))
        out, err = proc.communicate(timeout=STALL_S + 30)
        took = time.monotonic() - t0
        assert proc.returncode == 1, err[-3000:]
        if sig == 'SIGKILL':
            told = f"node '{node}' stopped with signal SIGKILL; stopping the run"
            assert took < 12, (took, err[-2000:])
        else:
            told = f"node '{node}' has been stopped (SIGSTOP or SIGTSTP: process state T) for "
            # the stall clock runs from the run's last progress, which can come up to a CPI before the stop
            assert STALL_S - 1.0 <= took < STALL_S + 15, (took, err[-2000:])
        assert told in err, err[-3000:]
        message = next(line for line in err.splitlines() if told in line).removeprefix('maisac launch: ')
        time.sleep(0.3)
        assert not _processes_mentioning(str(run_dir)), 'a process of the run is still alive'
    finally:
        _kill_all(proc, run_dir)
    summary_file = run_dir / 'summary.json'
    summary = json.loads(summary_file.read_text()) if summary_file.is_file() else None
    if node == 'monitor' and sig == 'SIGKILL':
        assert summary is None and 'no summary' in err
    else:
        # the monitor writes what came in when it is stopped; the launcher prints the table
        assert summary is not None and summary['cpis'] >= 3, err[-2000:]
        assert 'the run stopped early; what came in:' in out and 'pulses lost per consumer' in out
    report = Path(str(bag) + '.report.json')
    if node == 'recorder' and sig == 'SIGKILL':
        # not finalised: the user is told, and `maisac recover` keeps the complete chunks
        assert not report.is_file()
        assert f'the bag {bag} is not finalised' in err and f'maisac recover {bag}' in err
        from maisac_ros.storage.ledger import recovery_report

        rec = recovery_report(bag, tmp_path / 'recovered.mcap')
        bag_text = (
            f'not finalised; `maisac recover`: {rec["recovered"]} of the {rec["received"]} messages received are '
            f'in complete chunks, {rec["lost"]} lost'
        )
        # what `recover` kept is in the recovered bag; what it says was lost is the rest of the received
        from maisac_ros.storage.reader import read_bag

        assert 0 < rec['recovered'] == sum(1 for _ in read_bag(tmp_path / 'recovered.mcap')) <= rec['received']
        assert rec['lost'] == rec['received'] - rec['recovered']
    else:
        rep = json.loads(report.read_text())
        assert rep['written'] == rep['received'] > 0 and rep['foreign'] == 0
        assert f'bag {bag}: {rep["written"]} messages of run {rep["run_id"]} written' in err
        from maisac_ros.storage.reader import read_bag
        from maisac_ros.wire.messages import run_id_reader

        runs = {run_id_reader(m.msg_type)(m.data) for m in read_bag(bag) if m.msg_type.startswith('maisac_msgs')}
        assert runs == {rep['run_id'].encode()}  # this run's messages only
        pulses = rep['topics']['/maisac/pulse']['written']
        sent = (summary or {}).get('nodes', {}).get('channel', {}).get('pulses_expected')
        if sent is not None and pulses < sent:  # the recorder missed pulses the run sent: said so
            assert f'the bag holds {pulses} of the {sent} pulses the channel accounted for' in err, err[-2000:]
        bag_text = f'finalised, {rep["written"]} messages, {pulses} pulses'
        if sent is not None:
            bag_text += f' (the channel accounted for {sent})'
    RESULTS.append(
        {
            'fault': f'{sig} {node}',
            'exit': proc.returncode,
            'stop_s': f'{took:.1f}',
            'message': _short(message),
            'summary': 'no (monitor gone)' if summary is None else f'yes, {summary["cpis"]} CPIs',
            'bag': bag_text,
            'lost': _short(_told_of_losses(out, err), 260),
        }
    )


def _eve_maps_equal_core(bag: Path, seed: int) -> int:
    """Every Eve map in ``bag`` equals simulate_cpi of the bag's own design for its CPI; returns
    how many were checked."""
    from maisac_ros.config import load_config
    from maisac_ros.simulation.cpi import simulate_cpi
    from maisac_ros.storage.reader import decode_bag
    from maisac_ros.wire.values import design_from_msg

    config = load_config()
    designs, maps = {}, {}
    for m in decode_bag(bag):
        if m.topic == '/maisac/design':
            designs[int(m.data.valid_from_cpi)] = m.data
        elif m.topic == '/maisac/eve/paper/dd_map':
            maps[int(m.data.cpi)] = np.asarray(m.data.power).reshape(len(m.data.delays), len(m.data.dopplers_hz))
    for k, power in maps.items():
        design = design_from_msg(designs[max(v for v in designs if v <= k)], config)
        ref = simulate_cpi(design, config, config.scenario.eve_grid_m[0], seed, k)
        np.testing.assert_allclose(power, ref.eve_map[0], rtol=1e-9, atol=0)
    return len(maps)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_two_runs_on_one_domain(tmp_path, ros_env):
    n = 20
    # paced at one CPI a second (free timing, the first design kept), so the runs overlap for
    # ~20 s however long the second takes to start on a busy host (at full speed the first was
    # done before the second's nodes were up)
    paced = ['--timing', 'free', '--rate-factor', str(L * 1e-4), '--no-reoptimize']
    procs = {}
    try:
        for name, seed in (('a', 2026), ('b', 7)):
            procs[name] = _launch(
                ['--cpis', str(n), *FAST, *paced, '--seed', str(seed), '--record', str(tmp_path / f'{name}.mcap')],
                tmp_path / name,
                ros_env,
            )
            if name == 'a':
                _wait_for_cpis(procs['a'], tmp_path / 'a', 1)  # b starts while a streams
        t0 = time.monotonic()
        outs = {name: p.communicate(timeout=300) for name, p in procs.items()}
        took = time.monotonic() - t0
    finally:
        for name, p in procs.items():
            _kill_all(p, tmp_path / name)
    foreign = {}
    for name, seed in (('a', 2026), ('b', 7)):
        out, err = outs[name]
        assert 'pulses lost per consumer' in out  # the summary table
        assert procs[name].returncode == 0, err[-3000:]
        summary = json.loads((tmp_path / name / 'summary.json').read_text())
        assert summary['cpis'] == n and summary['eve']['paper']['cpis'] == n
        assert all(v['pulses_lost'] == 0 and v['incomplete'] == 0 for v in summary['nodes'].values())
        rep = json.loads((tmp_path / f'{name}.mcap.report.json').read_text())
        assert rep['run_id'] == summary['runs']['run_id']
        for topic, count in (('/maisac/pulse', n * L), ('/maisac/obs/eve', n * L), ('/maisac/eve/paper/detection', n)):
            assert rep['topics'][topic]['written'] == count, (name, topic)
        assert _eve_maps_equal_core(tmp_path / f'{name}.mcap', seed) == n
        foreign[name] = (summary['runs']['foreign_total'], rep['foreign'], summary['runs']['other_runs'])
    # they overlapped: each dropped messages of the other, knows the other's run and says so
    run_ids = {n: json.loads((tmp_path / f'{n}.mcap.report.json').read_text())['run_id'] for n in ('a', 'b')}
    assert all(f[0] > 0 and f[1] > 0 for f in foreign.values()), foreign
    for name, other in (('a', 'b'), ('b', 'a')):
        assert set(foreign[name][2]) == {run_ids[other]}, (name, foreign[name][2])
        said = (
            f'maisac launch: another maisac run is on ROS_DOMAIN_ID {ros_env["ROS_DOMAIN_ID"]} (run {run_ids[other]}: '
        )
        assert [ln for ln in outs[name][1].splitlines() if 'another maisac run' in ln and ln.startswith(said)], (
            name,
            outs[name][1][-2000:],
        )
    told = next(ln for ln in outs['b'][1].splitlines() if 'another maisac run' in ln).removeprefix('maisac launch: ')
    RESULTS.append(
        {
            'fault': 'two runs on one ROS domain (free timing at 1 CPI/s, 20 CPIs each, different seeds)',
            'exit': '0 and 0',
            'stop_s': f'{took:.1f} (both)',
            'message': _short(told, 260),
            'summary': 'yes, 20 CPIs each',
            'bag': 'finalised, own run only (320 pulses each; Eve maps = simulate_cpi of its own designs)',
            'lost': _short(
                f"nothing lost; the other run's messages dropped: a {foreign['a'][0]} (summary), {foreign['a'][1]} "
                f'(recorder); b {foreign["b"][0]}, {foreign["b"][1]}; e.g. '
                + _told_of_losses(outs['b'][0], outs['b'][1]),
                300,
            ),
        }
    )


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_relative_paths_from_another_folder(tmp_path, ros_env):
    """`cd /tmp/x && maisac launch --cpis 2 --output out --record run.mcap`: out/ and run.mcap in /tmp/x."""
    here = tmp_path / 'x'
    here.mkdir()
    proc = subprocess.Popen(
        [*MAISAC, 'launch', '--cpis', '2', *FAST, '--output', 'out', '--record', 'run.mcap', '--quiet'],
        env=ros_env,
        cwd=str(here),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=180)
    finally:
        _kill_all(proc, here / 'out')
    assert 'pulses lost per consumer' in out, out
    assert proc.returncode == 0, err[-3000:]
    assert (here / 'out' / 'params.yaml').is_file() and (here / 'out' / 'summary.json').is_file()
    assert (here / 'run.mcap').is_file() and (here / 'run.mcap.report.json').is_file()
    summary = json.loads((here / 'out' / 'summary.json').read_text())
    assert summary['cpis'] == 2
    RESULTS.append(
        {
            'fault': 'run started from another folder, relative --output and --record',
            'exit': proc.returncode,
            'stop_s': '-',
            'message': 'run complete',
            'summary': 'yes, 2 CPIs',
            'bag': "finalised, in the caller's folder",
            'lost': 'nothing',
        }
    )
