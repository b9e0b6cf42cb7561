"""`maisac launch` / `maisac demo` and launch/emulator.launch.py.

* Ctrl-C (SIGINT to the launcher) stops the whole graph within 5 s, no process left behind;
* a node failing at start-up or crashing mid-run stops the run, naming the node and status;
* `maisac demo` prints the summary table and writes summary.json;
* build_graph wires consumers / ready nodes / eve_<detector> names; --record adds the recorder;
* the ros2 launch file builds the same graph (run against stand-ins of launch / launch_ros,
  which are not on PyPI).
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import ClassVar

import pytest

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.build import GraphOptions, ProcessSpec, build_graph, plan_cpu_affinity
from maisac_ros.graph.supervisor import STOP_TIMEOUT_S
from maisac_ros.resources import project_root
from tests.helpers.maisac_cli import MAISAC, start_maisac

#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


FAST = ['--budget', 'init', '--rho', '0.2', '--detectors', 'paper']


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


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


def _start(args: list[str], run_dir: Path, env) -> subprocess.Popen:
    return start_maisac(['launch', *args, '--quiet', '--output', str(run_dir)], env)


def _wait_streaming(proc: subprocess.Popen, run_dir: Path, timeout_s: float = 90) -> None:
    deadline = time.monotonic() + timeout_s
    log = run_dir / 'bs_tx.log'
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f'launcher exited early ({proc.returncode}): {proc.stderr.read()[-3000:]}')
        if log.is_file() and 'all ready' in log.read_text():
            time.sleep(1.0)  # CPIs are flowing
            return
        time.sleep(0.1)
    raise AssertionError('the graph never started streaming')


def _kill_all(proc: subprocess.Popen, run_dir: Path) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for pid in _processes_mentioning(str(run_dir)):
        os.kill(pid, signal.SIGKILL)


@pytest.mark.timing_sensitive(
    reason='asserts a wall-clock bound (every process gone within 5 s) on a shared 2-core machine'
)
def test_ctrl_c_stops_everything_within_5_s(tmp_path, ros_env):
    run_dir = tmp_path / 'run'
    proc = _start(['--cpis', '0', *FAST], run_dir, ros_env)
    try:
        _wait_streaming(proc, run_dir)
        children = _children(proc.pid)
        assert len(children) == 8, children  # optimizer bs_tx channel eve bs ue monitor viz
        # every node and its DDS threads run SCHED_BATCH (rosenv.prepare_node_process), and in
        # lockstep cpu_affinity: auto pins nothing
        for pid in children:
            for tid in os.listdir(f'/proc/{pid}/task'):
                assert os.sched_getscheduler(int(tid)) == os.SCHED_BATCH, (pid, tid)
                assert os.sched_getaffinity(int(tid)) == os.sched_getaffinity(0), (pid, tid)
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)  # what Ctrl-C in the terminal sends
        proc.wait(timeout=STOP_TIMEOUT_S + 2)
        took = time.monotonic() - t0
        err = proc.stderr.read()
        assert took <= STOP_TIMEOUT_S, (took, err[-2000:])
        assert proc.returncode == 130, err[-2000:]
        assert 'interrupted' in err and 'stopped in' in err
        assert not [p for p in children if _alive(p)], 'orphan node processes'
        assert not _processes_mentioning(str(run_dir)), 'a process of the run is still alive'
        assert 'escalating' not in err, err  # every node stopped on SIGINT itself
    finally:
        _kill_all(proc, run_dir)


def test_node_failing_at_start_stops_the_run(tmp_path, ros_env):
    """The launcher (not the CLI, which refuses this parameter before starting anything:
    test_launch_refuses_bad_input_before_any_node_starts) stops the run when a node fails."""
    from maisac_ros.graph.supervisor import run_graph

    run_dir = tmp_path / 'run'
    options = GraphOptions(
        n_cpis=3,
        detectors=['paper'],
        set_params={'optimizer': {'initial_budget': 'init', 'rho': 0.2}, 'channel': {'eve_grid_index': 99}},
    )
    out = tmp_path / 'launcher.txt'
    with open(out, 'w') as fh:
        code = run_graph(options, run_dir, timeout_s=60, out=fh)
    err = out.read_text()
    assert code == 1, err[-3000:]
    assert "node 'channel' stopped with exit code 2" in err
    assert 'channel.eve_grid_index: must be -1 or an index in 0 .. 15' in err  # its last log lines
    assert not _processes_mentioning(str(run_dir))


@pytest.mark.timing_sensitive(reason="kills a node mid-run: when 'mid-run' falls depends on start-up time under load")
def test_node_crash_mid_run_stops_the_run(tmp_path, ros_env):
    run_dir = tmp_path / 'run'
    proc = _start(['--cpis', '0', *FAST], run_dir, ros_env)
    try:
        _wait_streaming(proc, run_dir)
        channel = [
            p for p in _children(proc.pid) if b'maisac_ros.nodes.channel' in Path(f'/proc/{p}/cmdline').read_bytes()
        ]
        assert len(channel) == 1
        os.kill(channel[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=STOP_TIMEOUT_S + 10)
        assert proc.returncode == 1
        assert "node 'channel' stopped with signal SIGKILL; stopping the run" in err
        assert not _processes_mentioning(str(run_dir))
    finally:
        _kill_all(proc, run_dir)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_demo_prints_summary(tmp_path, ros_env):
    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    design = tmp_path / 'd.npz'
    save_design(design, initial_design(load_config(), 0.2, 42))
    out = tmp_path / 'demo'
    r = subprocess.run(
        MAISAC + ['demo', '--cpis', '3', '--design', str(design), '--no-reoptimize', '--output', str(out)],
        env=ros_env,
        cwd=str(project_root()),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    needles = ('Eve detector', 'paper', 'ca_cfar', 'BS  P_D =', 'DL SINR over 3 CPIs', 'measured (mean ± se)')
    for needle in (*needles, 'design (mean)', 'pulses lost per consumer'):
        assert needle in r.stdout, (needle, r.stdout)
    summary = json.loads((out / 'summary.json').read_text())
    ue = summary['ue']  # measured beside the design's mean per-pulse SINR (docs/model.md §10)
    assert ue['cpis'] == 3 and len(ue['sinr_dl_mean']) == len(ue['sinr_dl_se']) == len(ue['sinr_dl_design_mean']) == 2
    assert summary['cpis'] == 3 and summary['eve']['paper']['cpis'] == 3
    assert sum(summary['eve']['paper'][o] for o in ('true', 'dummy', 'other', 'none')) == 3
    assert all(v['pulses_lost'] == 0 for v in summary['nodes'].values())
    assert (out / 'summary.txt').read_text().strip() in r.stdout


def test_build_graph_wiring(tmp_path):
    specs, params = build_graph(
        GraphOptions(
            detectors=['paper', 'os_cfar'], n_cpis=7, timing='free', set_params={'channel': {'eve_grid_index': 3}}
        )
    )
    names = [s.name for s in specs]
    assert names == [
        'optimizer', 'bs_tx', 'channel', 'eve_paper', 'eve_os_cfar', 'bs_sensing', 'ue_rx', 'monitor', 'viz'
    ]  # fmt: skip
    bs_tx = params['bs_tx']['ros__parameters']
    assert bs_tx['consumers'] == ['channel', 'eve_paper', 'eve_os_cfar', 'bs_sensing', 'ue_rx']
    assert bs_tx['ready_nodes'] == bs_tx['consumers'] + ['monitor', 'viz'] and bs_tx['n_cpis'] == 7
    viz = params['viz']['ros__parameters']  # the standard topics: every Eve's, the channel's scene
    assert viz['detectors'] == ['paper', 'os_cfar'] and viz['n_cpis'] == 7
    assert viz['eve_position_m'] == params['channel']['ros__parameters']['eve_position_m']
    assert viz['target_velocity_mps'] == params['channel']['ros__parameters']['target_velocity_mps']
    moving = build_graph(GraphOptions(set_params={'channel': {'eve_velocity_mps': [0.0, 1.0, 0.0]}}))[1]
    assert moving['viz']['ros__parameters']['eve_velocity_mps'] == [0.0, 1.0, 0.0]
    # --no-viz (GraphOptions.viz) and the params file's maisac_launch.viz leave it out
    assert 'viz' not in [s.name for s in build_graph(GraphOptions(viz=False))[0]]
    no_viz = tmp_path / 'no_viz.yaml'
    text = (project_root() / 'config' / 'emulator.yaml').read_text()
    no_viz.write_text(text.replace('    viz: true ', '    viz: false '))
    assert 'viz' not in [s.name for s in build_graph(GraphOptions(params_file=no_viz))[0]]
    assert 'viz' in [s.name for s in build_graph(GraphOptions(params_file=no_viz, viz=True))[0]]
    assert params['eve_os_cfar']['ros__parameters']['detector'] == 'os_cfar'
    assert params['monitor']['ros__parameters']['detectors'] == ['paper', 'os_cfar']
    assert params['/**']['ros__parameters']['timing'] == 'free'
    assert params['channel']['ros__parameters']['eve_grid_index'] == 3
    cmd = specs[3].command(Path('/tmp/p.yaml'))
    assert cmd[1:3] == ['-m', 'maisac_ros.nodes.eve_detector'] and '__node:=eve_paper' in cmd
    with pytest.raises(MaisacInputError, match='a node of the graph'):
        build_graph(GraphOptions(set_params={'chanel': {'x': 1}}))


def test_cpu_affinity_plan():
    specs = [
        ProcessSpec(n, m)
        for n, m in (
            ('optimizer', 'optimizer'),
            ('bs_tx', 'bs_tx'),
            ('channel', 'channel'),
            ('eve_paper', 'eve_detector'),
            ('ue_rx', 'ue_rx'),
            ('recorder', 'recorder'),
        )
    ]
    plan = plan_cpu_affinity(specs, 'auto', 'free', available=[0, 1, 2, 3])
    assert plan == {'optimizer': (2, 3), 'bs_tx': (2, 3), 'channel': (0, 1), 'eve_paper': (2, 3), 'ue_rx': (0, 1)}
    assert plan_cpu_affinity(specs, 'auto', 'lockstep', available=[0, 1, 2, 3]) == {}  # one busy node at a time
    # the CPI transport: the monitor joins the channel and ue_rx (the halves' work balanced), the rest stays
    with_monitor = [*specs, ProcessSpec('monitor', 'monitor')]
    assert plan_cpu_affinity(with_monitor, 'auto', 'free', available=[0, 1])['monitor'] == (1,)
    assert plan_cpu_affinity(with_monitor, 'auto', 'free', available=[0, 1], transport='cpi') == {
        'optimizer': (1,),
        'bs_tx': (1,),
        'channel': (0,),
        'eve_paper': (1,),
        'ue_rx': (0,),
        'monitor': (0,),
    }
    if len(os.sched_getaffinity(0)) >= 2:  # build_graph plans with the graph's transport
        for transport, beside_channel in (('pulse', False), ('cpi', True)):
            graph = {s.name: s for s in build_graph(GraphOptions(timing='free', transport=transport))[0]}
            assert (graph['monitor'].cpus == graph['channel'].cpus) is beside_channel, transport
    assert plan_cpu_affinity(specs, 'auto', 'free', available=[5]) == {}  # one CPU: nothing to split
    assert plan_cpu_affinity(specs, 'none', available=[0, 1]) == {}
    assert plan_cpu_affinity(specs, {'channel': [1], 'recorder': [0, 0]}, available=[0, 1]) == {
        'channel': (1,),
        'recorder': (0,),
    }
    with pytest.raises(MaisacInputError, match=r'maisac_launch.cpu_affinity.channel: .*CPU ids among \[0, 1\]'):
        plan_cpu_affinity(specs, {'channel': [7]}, available=[0, 1])
    with pytest.raises(MaisacInputError, match='maisac_launch.cpu_affinity.nobody: .*a node of the graph'):
        plan_cpu_affinity(specs, {'nobody': [0]}, available=[0, 1])
    with pytest.raises(MaisacInputError, match="maisac_launch.cpu_affinity: .*'auto', 'none'"):
        plan_cpu_affinity(specs, 'fast', available=[0, 1])


def test_record_adds_the_recorder(tmp_path):
    if importlib.util.find_spec('maisac_ros.nodes.recorder') is None:
        with pytest.raises(MaisacInputError, match='--record'):
            build_graph(GraphOptions(record=tmp_path / 'out.mcap'))
        return
    specs, params = build_graph(GraphOptions(record=tmp_path / 'out.mcap'))
    rec = specs[-1]
    assert rec.name == 'recorder' and rec.ready
    assert params['recorder']['ros__parameters']['output_file'] == str(tmp_path / 'out.mcap')
    assert 'recorder' in params['bs_tx']['ros__parameters']['ready_nodes']
    # the recorder waits for every publisher of the graph (tests/ros/test_replay_eve.py checks
    # the table against a live graph)
    from maisac_ros.graph.endpoints import parse_endpoints

    wait = parse_endpoints(params['recorder']['ros__parameters']['ready_publishers'], 'recorder.ready_publishers')
    nodes = [s.name for s in specs if s.name != 'recorder']
    assert sorted(wait['/maisac/ready']) == sorted(wait['/maisac/cpi_status']) == sorted(nodes)
    assert wait['/maisac/pulse'] == wait['/maisac/ma_state'] == wait['/maisac/probing_reference'] == ['bs_tx']
    assert wait['/maisac/dl_reference'] == ['bs_tx']
    assert wait['/maisac/obs/eve'] == ['channel'] and wait['/maisac/design'] == ['optimizer']
    assert wait['/maisac/eve/ca_cfar/detection'] == ['eve_ca_cfar'] and wait['/maisac/link_report'] == ['ue_rx']
    assert wait['/maisac/world/ma_state'] == ['channel']  # the world's antenna states (when it moves them)
    viz_topics = [
        '/maisac/viz/bs/map_db', '/maisac/viz/bs/map_rgb', '/maisac/viz/scene', '/maisac/viz/dl_sinr_db',
        '/maisac/viz/psi_e',
        *(f'/maisac/viz/eve/{d}/{leaf}' for d in ('paper', 'ca_cfar') for leaf in ('map_db', 'map_rgb', 'decision')),
    ]  # fmt: skip
    assert all(wait[t] == ['viz'] for t in viz_topics)  # the standard topics are recorded too
    assert len(wait) == 29  # 14 graph topics + 2 x 2 detector topics (paper, ca_cfar) + 5 + 2 x 3 viz topics
    _, only = build_graph(
        GraphOptions(record=tmp_path / 'o.mcap', set_params={'recorder': {'topics': ['/maisac/pulse']}})
    )
    assert only['recorder']['ros__parameters']['ready_publishers'] == ['/maisac/pulse=bs_tx']


def test_every_writer_waits_for_the_subscribers_of_its_volatile_topics(tmp_path):
    """Each ready-gated node (and bs_tx) is told the subscribers its writers of volatile topics
    must reach before it announces ready: the graph's readers and the recorder's (CI once saw a
    recorder matched to Eve's writer that Eve's writer never matched). Latched topics and
    topics nobody reads are left out; a node without such readers gets [''] (no wait)."""
    from maisac_ros.graph.endpoints import parse_endpoints

    def waits(params):
        return {
            n: parse_endpoints(v['ros__parameters']['ready_subscribers'], n)
            for n, v in params.items()
            if 'ready_subscribers' in v['ros__parameters']
        }

    _, params = build_graph(GraphOptions(record=tmp_path / 'o.mcap', detectors=['paper', 'ca_cfar']))
    w = waits(params)
    assert sorted(w) == ['bs_sensing', 'bs_tx', 'channel', 'eve_ca_cfar', 'eve_paper', 'monitor', 'ue_rx', 'viz']
    assert w['bs_tx'] == {
        '/maisac/cpi_status': ['monitor', 'recorder'],  # its own reader is counted, not named
        '/maisac/dl_reference': ['ue_rx', 'recorder'],
        '/maisac/ma_state': ['recorder'],
        '/maisac/pulse': ['channel', 'recorder'],
    }
    assert w['channel']['/maisac/obs/eve'] == ['eve_paper', 'eve_ca_cfar', 'recorder']
    assert w['eve_paper'] == {
        '/maisac/cpi_status': ['bs_tx', 'monitor', 'recorder'],
        '/maisac/eve/paper/dd_map': ['viz', 'recorder'],
        '/maisac/eve/paper/detection': ['monitor', 'viz', 'recorder'],
    }
    assert w['bs_sensing']['/maisac/bs/detection'] == ['monitor', 'recorder']
    assert w['bs_sensing']['/maisac/bs/dd_map'] == ['viz', 'recorder']
    assert w['ue_rx']['/maisac/link_report'] == ['monitor', 'viz', 'recorder']
    assert w['viz']['/maisac/viz/scene'] == ['recorder']
    assert all('/maisac/design' not in v and '/maisac/probing_reference' not in v for v in w.values())

    _, bare = build_graph(GraphOptions(detectors=['paper'], monitor=False, viz=False))  # no recorder, monitor, viz
    w = waits(bare)
    assert w['eve_paper'] == {'/maisac/cpi_status': ['bs_tx']}  # nobody reads its maps or detections
    assert w['bs_tx'] == {'/maisac/dl_reference': ['ue_rx'], '/maisac/pulse': ['channel']}
    # a recorder of some topics only; a value given by hand is kept
    _, some = build_graph(
        GraphOptions(
            record=tmp_path / 'p.mcap',
            detectors=['paper'],
            viz=False,
            set_params={'recorder': {'topics': ['/maisac/pulse']}, 'channel': {'ready_subscribers': ['']}},
        )
    )
    w = waits(some)
    assert w['bs_tx']['/maisac/pulse'] == ['channel', 'recorder'] and '/maisac/ma_state' not in w['bs_tx']
    assert w['channel'] == {} and w['eve_paper']['/maisac/eve/paper/detection'] == ['monitor']


# ------------------------------------------------------------------------------ ros2 launch file
class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch_modules(monkeypatch, share: Path):
    mods = {
        name: types.ModuleType(name)
        for name in (
            'launch',
            'launch.actions',
            'launch.event_handlers',
            'launch.substitutions',
            'launch_ros',
            'launch_ros.actions',
            'ament_index_python',
            'ament_index_python.packages',
        )
    }
    for name in (
        'DeclareLaunchArgument',
        'LogInfo',
        'OpaqueFunction',
        'RegisterEventHandler',
        'SetEnvironmentVariable',
        'Shutdown',
    ):
        setattr(mods['launch.actions'], name, type(name, (_Recorder,), {}))
    mods['launch'].LaunchDescription = type('LaunchDescription', (_Recorder,), {})
    mods['launch.event_handlers'].OnProcessExit = type('OnProcessExit', (_Recorder,), {})

    class LaunchConfiguration:
        values: ClassVar[dict[str, str]] = {}

        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    mods['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    mods['launch_ros.actions'].Node = type('Node', (_Recorder,), {})
    mods['ament_index_python.packages'].get_package_share_directory = lambda pkg: str(share)
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    return mods


def by_name_of(nodes) -> dict:
    return {n.kwargs['name']: n.kwargs['parameters'] for n in nodes}


def test_launch_file_builds_the_graph(monkeypatch, tmp_path):
    mods = _stub_launch_modules(monkeypatch, project_root())
    spec = importlib.util.spec_from_file_location('emulator_launch', project_root() / 'launch' / 'emulator.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    actions = ld.args[0]
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions if type(a).__name__ == 'DeclareLaunchArgument'}
    assert declared['params_file'] == str(project_root() / 'config' / 'emulator.yaml')
    opaque = next(a for a in actions if type(a).__name__ == 'OpaqueFunction')
    context = {
        'params_file': declared['params_file'],
        'n_cpis': '5',
        'timing': 'free',
        'transport': '',
        'detectors': 'paper,argmax',
        'monitor': '',
        'viz': '',
        'foxglove': '',
    }
    out = opaque.kwargs['function'](context)
    nodes = [a for a in out if type(a).__name__ == 'Node']
    names = [n.kwargs['name'] for n in nodes]
    assert names == [
        'optimizer',
        'bs_tx',
        'channel',
        'eve_paper',
        'eve_argmax',
        'bs_sensing',
        'ue_rx',
        'monitor',
        'viz',
    ]
    assert [n.kwargs['executable'] for n in nodes][3:5] == ['eve_detector', 'eve_detector']
    assert by_name_of(nodes)['viz'][0]['detectors'] == ['paper', 'argmax']
    assert by_name_of(nodes)['channel'][0]['transport'] == 'pulse'  # the params file's
    per_cpi = by_name_of(
        [a for a in opaque.kwargs['function']({**context, 'transport': 'cpi'}) if type(a).__name__ == 'Node']
    )
    assert {params[0]['transport'] for params in per_cpi.values()} == {'cpi'}  # transport:=cpi, every node
    without = opaque.kwargs['function']({**context, 'viz': 'false'})  # viz:=false leaves it out
    assert [a.kwargs['name'] for a in without if type(a).__name__ == 'Node'] == names[:-1]
    with socket.socket() as free:  # foxglove:=PORT adds the bridge on that port; a taken one is refused
        free.bind(('127.0.0.1', 0))
        port = free.getsockname()[1]
    served = opaque.kwargs['function']({**context, 'foxglove': str(port)})
    served = [a for a in served if type(a).__name__ == 'Node']
    assert [n.kwargs['name'] for n in served] == [*names, 'foxglove_bridge']
    assert by_name_of(served)['foxglove_bridge'][0]['port'] == port
    for bad in ('0', '70000', 'x'):
        with pytest.raises(MaisacInputError, match=r'^foxglove: must be a TCP port 1\.\.65535 \(got '):
            opaque.kwargs['function']({**context, 'foxglove': bad})
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen(1)
        with pytest.raises(MaisacInputError, match=r'^foxglove: .*is in use on 127\.0\.0\.1'):
            opaque.kwargs['function']({**context, 'foxglove': str(taken.getsockname()[1])})
    by_name = {n.kwargs['name']: n.kwargs['parameters'] for n in nodes}
    bs_tx = by_name['bs_tx'][0]
    assert bs_tx['consumers'] == ['channel', 'eve_paper', 'eve_argmax', 'bs_sensing', 'ue_rx']
    assert bs_tx['n_cpis'] == 5 and bs_tx['timing'] == 'free' and 'monitor' in bs_tx['ready_nodes']
    assert by_name['eve_argmax'][0]['detector'] == 'argmax'
    assert by_name['channel'][0]['eve_grid_index'] == 0  # the params file's section, merged
    # cpu_affinity: auto in free timing, as maisac launch: channel + ue_rx on the first half of the CPUs
    plan = plan_cpu_affinity(
        [
            ProcessSpec(n, m)
            for n, m in zip(
                names,
                [
                    'optimizer',
                    'bs_tx',
                    'channel',
                    'eve_detector',
                    'eve_detector',
                    'bs_sensing',
                    'ue_rx',
                    'monitor',
                    'viz',
                ],
                strict=True,
            )
        ],
        'auto',
        'free',
    )
    prefixes = {n.kwargs['name']: n.kwargs['prefix'] for n in nodes}
    assert prefixes == {n: (f'taskset -c {",".join(map(str, plan[n]))}' if n in plan else None) for n in names}
    if len(os.sched_getaffinity(0)) >= 2:
        assert prefixes['channel'] == prefixes['ue_rx'] != prefixes['bs_tx'] == prefixes['eve_paper']
    handlers = [a for a in out if type(a).__name__ == 'RegisterEventHandler']
    assert len(handlers) == len(nodes)
    # a node exiting non-zero shuts the launch down, naming it
    on_exit = handlers[2].args[0].kwargs['on_exit']
    reply = on_exit(types.SimpleNamespace(returncode=3), None)
    assert any(type(a).__name__ == 'Shutdown' for a in reply)
    assert "'channel' exited with status 3" in reply[0].kwargs['msg']
    # the run completes when bs_tx, the monitor and the viz node have exited 0
    assert handlers[1].args[0].kwargs['on_exit'](types.SimpleNamespace(returncode=0), None) is None
    assert handlers[-2].args[0].kwargs['on_exit'](types.SimpleNamespace(returncode=0), None) is None
    done = handlers[-1].args[0].kwargs['on_exit'](types.SimpleNamespace(returncode=0), None)
    assert any(type(a).__name__ == 'Shutdown' for a in done)
    assert mods['launch'].LaunchDescription is type(ld)
    # the project's discovery range unless the environment already says otherwise (the session's
    # ROS environment sets it: taken away here, then set to another value)
    for exported, want in ((None, 'LOCALHOST'), ('SUBNET', None)):
        if exported is None:
            monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
        else:
            monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', exported)
        actions = module.generate_launch_description().args[0]
        env = {a.args[0]: a.args[1] for a in actions if type(a).__name__ == 'SetEnvironmentVariable'}
        assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == want, exported
