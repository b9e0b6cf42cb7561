"""Busy is not stalled, replans keep up, nothing outlives the launcher: real processes.

* Heartbeats (`maisac_ros.ros.activity`): a node busy for longer than a beat period sends beats
  whose CPU time advances, then a last one marked done; short work sends none.
* A replan far longer than ``--stall-timeout`` (the paper's AO with a heavy per-CPI budget and no
  deadline) does not stop the run: the optimizer's heartbeats show it computing.
* A replan that misses ``optimizer.replan_deadline_s``: the CPI goes out with the design in force,
  held - in the Design, the CPI's references, every consumer's CpiStatus, the summary - and the
  late design is used from a later CPI; in lockstep and in free timing.
* The default `maisac demo` on a host 5x slower than a 2-core machine (its processes in a cgroup
  with 0.4 CPU): it completes.
* SIGINT, SIGTERM or ``--timeout`` with a node stopped (SIGSTOP): when the launcher returns, no
  process of the run is alive.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
import time
import uuid
from pathlib import Path

import pytest

from maisac_ros.resources import project_root
from tests.helpers.maisac_cli import MAISAC, start_maisac

STARTS_GRAPH = (
    'starts the graph as separate processes: start-up and CPI rate depend on the load of a shared 2-core machine'
)
FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']
#: a paper-method replan of several seconds on any host of today (~3-8 s on a 2-core one)
#: Paper replans of several seconds each on a quiet 2-core host (6 AO iterations took ~1.8 s once
#: the beam block was made 2.5x faster: no longer twice the stall timeout).
HEAVY_REPLAN = [
    '-p',
    'optimizer.replan_method=paper',
    '-p',
    'optimizer.warm_stage=mws',
    '-p',
    'optimizer.warm_iterations=16',
    '-p',
    'optimizer.warm_max_sweeps=8',
    '-p',
    'optimizer.warm_powell_maxiter=200',
]
_REPLANS = re.compile(r'replan median ([\d.]+) ms, p90 [\d.]+ ms, max ([\d.]+) ms')
#: the measured outcome of each case, for docs/faults.md (MAISAC_BUSY_TABLE=<file> writes it)
RESULTS: list[dict] = []


@pytest.fixture(scope='module', autouse=True)
def busy_table():
    yield
    target = os.environ.get('MAISAC_BUSY_TABLE')
    if target and RESULTS:
        head = '| case | exit | took [s] | what happened |\n|---|---|---|---|\n'
        Path(target).write_text(
            head + ''.join(f'| {r["case"]} | {r["exit"]} | {r["took"]} | {r["what"]} |\n' for r in RESULTS)
        )


def _run(args: list[str], run_dir: Path, env, timeout_s: float = 600, preexec=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        MAISAC + [*args, '--output', str(run_dir)],
        env=env,
        cwd=str(project_root()),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        preexec_fn=preexec,  # writes the child's pid to a cgroup file, takes no lock
    )


def _replan_ms(log: Path) -> tuple[float, float]:
    """(median, max) replan time [ms] of the optimizer's shutdown line."""
    found = _REPLANS.search(log.read_text())
    assert found, log.read_text()[-2000:]
    return float(found.group(1)), float(found.group(2))


# ------------------------------------------------------------------------------------ heartbeats
def test_a_long_computation_beats_with_advancing_cpu_and_a_short_one_not(rclpy_context):
    from maisac_msgs.msg import NodeActivity
    from rclpy.executors import SingleThreadedExecutor

    from maisac_ros.graph import topics
    from maisac_ros.ros.activity import BEAT_PERIOD_S
    from maisac_ros.ros.node import EmulatorNode
    from maisac_ros.ros.qos import HEARTBEAT_QOS

    node = EmulatorNode('busy_probe', context=rclpy_context)
    listener = EmulatorNode('beat_listener', context=rclpy_context)
    beats: list = []
    listener.create_subscription(NodeActivity, topics.ACTIVITY, beats.append, HEARTBEAT_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(listener)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        deadline = time.monotonic() + 10
        while node.activity._pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        with node.activity.busy('short', cpi=1):
            time.sleep(BEAT_PERIOD_S / 4)
        with node.activity.busy('a long sum', cpi=7) as activity:
            end = time.monotonic() + 4 * BEAT_PERIOD_S
            total = 0
            while time.monotonic() < end:  # computing: this thread's CPU time advances
                total += sum(range(1000))
                activity.detail = f'{total}'
        time.sleep(0.5)
    finally:
        stop.set()
        spinner.join()
        node.destroy_node()
        listener.destroy_node()
    assert beats, 'no heartbeat arrived'
    assert all(b.activity == 'a long sum' and b.cpi == 7 and b.node == '/busy_probe' for b in beats)
    running, last = beats[:-1], beats[-1]
    assert last.done and not any(b.done for b in running)
    assert len(running) >= 2
    cpu = [b.cpu_s for b in beats]
    assert cpu == sorted(cpu) and cpu[-1] > cpu[0] > 0.0
    assert all(b.elapsed_s >= BEAT_PERIOD_S for b in running)
    assert running[-1].detail.isdigit()


# ------------------------------------------------------------------------------------ replans
@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_replan_longer_than_the_stall_timeout_does_not_stop_the_run(tmp_path, ros_env):
    run_dir = tmp_path / 'run'
    stall_s = 1.0
    args = ['launch', '--cpis', '3', *FAST, *HEAVY_REPLAN, '-p', 'optimizer.replan_deadline_s=0', '--quiet']
    t0 = time.monotonic()
    proc = start_maisac([*args, '--stall-timeout', str(stall_s), '--output', str(run_dir)], ros_env)
    seen_busy = []
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            progress = json.loads((run_dir / 'progress.json').read_text())
        except (OSError, ValueError):
            progress = {}
        beat = (progress.get('activity') or {}).get('optimizer')
        if beat and not beat['done'] and beat['what'].startswith('replan'):
            seen_busy.append(beat['cpu_s'])
        time.sleep(0.2)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    median_ms, max_ms = _replan_ms(run_dir / 'optimizer.log')
    # the run waited for replans several times the stall timeout (else this proves nothing)
    assert max_ms > 2000 * stall_s, (median_ms, max_ms)
    assert 'no progress for' not in err
    assert len(seen_busy) >= 2 and max(seen_busy) > min(seen_busy), seen_busy
    RESULTS.append(
        {
            'case': f'paper replans with a heavy budget, no deadline, `--stall-timeout {stall_s:g}`, 3 CPIs',
            'exit': proc.returncode,
            'took': f'{time.monotonic() - t0:.1f}',
            'what': f'run complete; replans median {median_ms / 1e3:.1f} s, max {max_ms / 1e3:.1f} s '
            f'({max_ms / 1e3 / stall_s:.0f}x the stall timeout); the progress file showed the optimizer '
            f'busy in {len(seen_busy)} reads, its CPU time rising to {max(seen_busy):.1f} s',
        }
    )


def _bag_messages(bag: Path) -> dict[str, list]:
    """{topic: decoded messages} of a bag, by mcap-ros2-support's own decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(bag, 'rb') as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
@pytest.mark.parametrize('timing', ['lockstep', 'free'])
def test_a_late_replan_holds_the_design_in_force_and_is_counted(timing, tmp_path, ros_env):
    run_dir, bag = tmp_path / 'run', tmp_path / 'run.mcap'
    n = 20 if timing == 'lockstep' else 150
    pace = [] if timing == 'lockstep' else ['--timing', 'free', '--rate-factor', '0.02']  # a CPI per 80 ms
    # the paper's warm replan (0.3 s on a quiet host, seconds on a busy one) against a 0.1 s deadline:
    # every replan is late, and each is in a few CPIs later
    late = ['-p', 'optimizer.replan_method=paper', '-p', 'optimizer.replan_deadline_s=0.1']
    args = ['demo', '--cpis', str(n), *FAST, *pace, *late]
    t0 = time.monotonic()
    done = _run([*args, '--record', str(bag)], run_dir, ros_env)
    took = time.monotonic() - t0
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((run_dir / 'summary.json').read_text())
    held = summary['designs']['held_cpis']
    assert held, summary['designs']
    assert f'replans late (missed their deadline): {len(held)} CPIs went out with the design in force' in done.stdout
    log = (run_dir / 'logs' / 'optimizer.log').read_text()
    assert 'missed its 0.1 s deadline' in log and 'the late replan is in: used from CPI' in log
    msgs = _bag_messages(bag)
    refs = {m.cpi: m for m in msgs['/maisac/probing_reference']}
    assert sorted(refs) == list(range(n))
    assert sorted(k for k, m in refs.items() if m.design_held) == held
    dl_refs = {m.cpi: m.design_held for m in msgs['/maisac/dl_reference']}
    assert sorted(k for k, h in dl_refs.items() if h) == held
    for node in ('channel', 'eve_paper', 'bs_sensing', 'ue_rx'):
        flagged = sorted(m.cpi for m in msgs['/maisac/cpi_status'] if m.node == f'/{node}' and m.design_held)
        assert flagged == held, node
    assert 0 not in held  # CPI 0 waits for the first design: there is none in force to hold
    for k in held:  # a held CPI goes out with the design of the CPI before
        assert refs[k].design_id == refs[k - 1].design_id, k
    assert any(m.held for m in msgs['/maisac/design'])
    # the late designs were used: the chain of designs went on
    designs = len({m.design_id for m in refs.values()})
    assert designs >= 2
    RESULTS.append(
        {
            'case': f'{timing}: paper replans against `replan_deadline_s` 0.1 s, {n} CPIs, recorded',
            'exit': done.returncode,
            'took': f'{took:.1f}',
            'what': f'run complete; {len(held)} of {n} CPIs held (ProbingReference, DlReference and the 4 '
            f"consumers' CpiStatus `design_held` agree, the demo says `replans late ...: {len(held)} CPIs`); "
            f'{designs} designs in force over the run',
        }
    )


@pytest.fixture
def slow_host(tmp_path):
    """A cgroup (v1 cpu controller) holding 0.4 CPU: a host 5x slower than a 2-core machine.
    Returns a preexec function that moves the child into it."""
    base = Path('/sys/fs/cgroup/cpu')
    group = base / f'maisac-test-{uuid.uuid4().hex[:8]}'
    try:
        group.mkdir()
        (group / 'cpu.cfs_period_us').write_text('100000')
        (group / 'cpu.cfs_quota_us').write_text('40000')
    except OSError as exc:
        pytest.skip(f'no writable cgroup cpu controller here ({exc}): cannot make a slow host')
    procs = str(group / 'cgroup.procs')

    def enter() -> None:
        with open(procs, 'w') as f:
            f.write(str(os.getpid()))

    try:
        yield enter
    finally:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                group.rmdir()
                break
            except OSError:  # processes still leaving
                time.sleep(0.2)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_the_default_demo_completes_on_a_five_times_slower_host(tmp_path, ros_env, slow_host):
    run_dir = tmp_path / 'demo'
    done = _run(['demo', '--cpis', '10'], run_dir, ros_env, timeout_s=900, preexec=slow_host)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert summary['cpis'] == 10 and all(v['pulses_lost'] == 0 for v in summary['nodes'].values())
    assert 'replans late (missed their deadline):' in done.stdout
    log = (run_dir / 'logs' / 'optimizer.log').read_text()
    ao = re.search(r'design 0 \S+: full AO of proposed, ([\d.]+) s', log)
    assert ao and float(ao.group(1)) > 5.0  # the host was slow: the full AO took many stall timeouts
    median_ms, max_ms = _replan_ms(run_dir / 'logs' / 'optimizer.log')
    RESULTS.append(
        {
            'case': 'the default `maisac demo --cpis 10` in a cgroup of 0.4 CPU (5x less than 2 cores)',
            'exit': done.returncode,
            'took': '-',
            'what': f'run complete, nothing lost; full AO {float(ao.group(1)):.0f} s, gradient replans median '
            f'{median_ms:.0f} ms, max {max_ms:.0f} ms; {summary["designs"]["held"]} CPIs held',
        }
    )


# ------------------------------------------------------------------------------------ nothing outlives it
def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state not in ('Z', 'X')


def _processes_of(run_dir: Path) -> list[int]:
    """Live processes whose command line names the run's params file (the nodes of the run)."""
    needle = str(run_dir / 'params.yaml').encode()
    out = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if needle in (entry / 'cmdline').read_bytes() and _alive(int(entry.name)):
                    out.append(int(entry.name))
            except OSError:
                pass
    return out


def _node_pid(run_dir: Path, name: str) -> int:
    for pid in _processes_of(run_dir):
        if f'__node:={name}'.encode() in Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0'):
            return pid
    raise AssertionError(f'no process of node {name}')


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
@pytest.mark.parametrize('how', ['SIGINT', 'SIGTERM', 'timeout'])
def test_no_process_of_the_run_outlives_the_launcher(how, tmp_path, ros_env):
    run_dir = tmp_path / 'run'
    extra = ['--timeout', '25'] if how == 'timeout' else []
    proc = start_maisac(
        ['launch', '--cpis', '0', *FAST, '--quiet', '--stall-timeout', '0', *extra, '--output', str(run_dir)], ros_env
    )
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            try:
                if json.loads((run_dir / 'progress.json').read_text()).get('cpis_done', 0) >= 2:
                    break
            except (OSError, ValueError):
                pass
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            time.sleep(0.1)
        nodes = _processes_of(run_dir)
        assert len(nodes) >= 6
        for name in ('channel', 'monitor'):
            os.kill(_node_pid(run_dir, name), signal.SIGSTOP)  # stopped: ignores SIGINT/SIGTERM until SIGCONT
        if how != 'timeout':
            os.kill(proc.pid, getattr(signal, how))
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == (1 if how == 'timeout' else 130), err[-2000:]
        left = [pid for pid in nodes if _alive(pid)] + _processes_of(run_dir)
        assert not left, f'alive after the launcher returned: {sorted(set(left))}'
        RESULTS.append(
            {
                'case': f'{"`--timeout 25`" if how == "timeout" else how + " to the launcher"} with channel and '
                'monitor stopped (SIGSTOP)',
                'exit': proc.returncode,
                'took': '-',
                'what': f'no process of the {len(nodes)} left when the launcher returned',
            }
        )
    finally:
        for pid in _processes_of(run_dir):
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
