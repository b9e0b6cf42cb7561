"""Start the emulator graph as separate processes and stop it cleanly (``maisac launch`` / ``demo``).

Each node runs as ``python -m maisac_ros.nodes.<module> --ros-args -r __node:=<name>
--params-file <run>/params.yaml`` in its own process group (``setsid``), with the project's ROS
environment (``ros.environment.ros_environment()``: LOCALHOST discovery, project log dir). The launcher

* writes one effective params file per run (config/emulator.yaml + options; one section per
  actual node name — rcl params files have no partial-name wildcards);
* forwards Ctrl-C / SIGTERM to every group, then SIGTERM, then SIGKILL: all gone within
  ``STOP_TIMEOUT_S`` (5 s); every signal comes with a SIGCONT, so a stopped (SIGSTOP) node
  shuts down cleanly too (a stopped recorder still finalises its bag); children also get
  SIGKILL if the launcher itself dies (``PR_SET_PDEATHSIG``), so no orphan survives;
* stops the whole run, naming the node and its exit status, when any node exits non-zero (or
  a node that should keep running exits at all);
* finishes when the nodes marked ``completes`` (bs_tx, the monitor) exit 0;
* calls ``on_tick`` every 0.1 s (`maisac_ros.ros.watch.RunWatch`: the progress line and the stall
  watch); a reason it returns stops the run like a failed node.

Other processes join through ``extra`` specs (e.g. the recorder for ``--record``).

A graph split over hosts (``maisac launch --nodes``, docs/multihost.md): every host builds the
whole graph from the same settings, so bs_tx's ``consumers`` / ``ready_nodes``, the recorder's
``ready_publishers`` and every node's ``ready_subscribers`` name the nodes of every host, and
starts only its own part of it (`select_nodes`); ``--peers`` gives its processes the discovery environment of
`maisac_ros.ros.environment.peers_environment`. A part finishes when the ``completes`` nodes it
runs exit 0; a part that runs neither bs_tx nor the monitor runs until it is stopped.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root, require_shipped_config
from maisac_ros.ros import topics
from maisac_ros.ros.environment import ros_environment
from maisac_ros.ros.graph import EVE_OUTPUTS, GRAPH_NODES, TOPICS, node_spec
from maisac_ros.ros.matching import endpoints_param
from maisac_ros.ros.watch import read_process
from maisac_ros.storage.runs import new_run_id
from maisac_ros.yamlio import dump_ros_params, load_yaml

__all__ = [
    'STOP_TIMEOUT_S',
    'GraphOptions',
    'Launcher',
    'ProcessSpec',
    'build_graph',
    'default_params_path',
    'graph_publishers',
    'graph_subscribers',
    'launch_section',
    'recorder_spec',
    'run_graph',
    'select_nodes',
]

STOP_TIMEOUT_S = 5.0
_SIGINT_GRACE_S = 3.0  # SIGINT -> SIGTERM
_SIGTERM_GRACE_S = 1.5  # SIGTERM -> SIGKILL
_REAP_TIMEOUT_S = 10.0  # after SIGKILL: the longest the launcher waits for every process to be gone
#: A process that finalises its output (ProcessSpec.finalises) and still works may take this long
#: from SIGINT on (then SIGTERM, SIGKILL as for the others).
FINALISE_LIMIT_S = 30.0
LAUNCH_SECTION = 'maisac_launch'
ROS_PARAMS = 'ros__parameters'


#: Modules of the emulator graph's nodes (processes of other modules are extras: the recorder, ...).
_GRAPH_MODULES = frozenset(node.name for node in GRAPH_NODES)


def default_params_path() -> Path:
    """config/emulator.yaml of the checkout, else of the installed share directory."""
    return require_shipped_config('emulator.yaml')


@dataclass
class ProcessSpec:
    """One process of the graph.

    name: node name (``__node:=``) and log name; module: under ``maisac_ros.nodes`` (or a full
    dotted module if it contains a dot); params: this node's parameters (merged over the params
    file's section ``section`` or ``name``); ready: bs_tx waits for its /maisac/ready before CPI 0;
    completes: the run is done when every such process has exited 0; cpus: the CPUs the
    process may run on (None = any; set by `build_graph` from ``maisac_launch.cpu_affinity``);
    finalises: it writes a file when it stops (the recorder's bag): after SIGINT it gets more
    time while it still works (its CPU time advances), up to `FINALISE_LIMIT_S`.
    """

    name: str
    module: str
    params: dict[str, Any] = field(default_factory=dict)
    section: str | None = None
    ready: bool = False
    completes: bool = False
    args: list[str] = field(default_factory=list)
    cpus: tuple[int, ...] | None = None
    finalises: bool = False

    def command(self, params_file: Path) -> list[str]:
        module = self.module if '.' in self.module else f'maisac_ros.nodes.{self.module}'
        return [
            sys.executable,
            '-m',
            module,
            *self.args,
            '--ros-args',
            '-r',
            f'__node:={self.name}',
            '--params-file',
            str(params_file),
        ]


@dataclass
class GraphOptions:
    """What `maisac launch` / `demo` set on top of the params file (None = keep the file's value)."""

    params_file: Path | None = None
    n_cpis: int | None = None
    timing: str | None = None
    rate_factor: float | None = None
    seed: int | None = None
    detectors: list[str] | None = None
    monitor: bool | None = None
    summary_file: Path | None = None
    config_file: str | None = None
    config_overrides: str | None = None
    set_params: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> {param: value}
    record: Path | None = None
    extra_ready: list[str] = field(default_factory=list)  # more /maisac/ready names bs_tx waits for
    cpu_affinity: str | dict[str, list[int]] | None = None  # 'auto' | 'none' | {node: [cpu, ...]}
    #: the run's id (storage/runs.py); None = the params file's ``run_id``, or a fresh one if that
    #: is '' (the default); '' = unbound nodes (each joins the first run it hears)
    run_id: str | None = None
    progress_file: Path | None = None  # the monitor's progress JSON (`maisac_ros.ros.watch`)
    #: the part of the graph this host runs (node names as `build_graph` names them); None = all
    nodes: list[str] | None = None
    #: DDS static peers of this host's processes (checked: `environment.parse_static_peers`);
    #: empty = loopback only
    peers: list[str] = field(default_factory=list)


#: ``cpu_affinity: auto`` in free timing: these nodes share the first half of the CPUs, every other
#: node of the graph the second half (extra processes such as the recorder are not pinned). The
#: channel and ue_rx exchange the most messages (two UE observations per pulse) and together weigh
#: about what the other nodes weigh, and a wake-up on the same core is far cheaper than one across
#: cores. In lockstep one node at a time is busy and runs best on whichever core is idle, so
#: ``auto`` pins nothing there. (The measurements behind the split: docs/ros.md, Performance.)
AUTO_FIRST_HALF = ('channel', 'ue_rx')


def plan_cpu_affinity(
    specs: Sequence[ProcessSpec], setting: Any, timing: str = 'free', available: Sequence[int] | None = None
) -> dict[str, tuple[int, ...]]:
    """{node name: CPUs} for ``maisac_launch.cpu_affinity`` (see AUTO_FIRST_HALF for ``auto``).

    ``setting``: ``'auto'`` (pins in ``timing == 'free'`` only), ``'none'`` (no pinning) or a
    mapping node name -> list of CPU ids (nodes not listed are not pinned). ``available``: the
    CPUs this process may use (default ``os.sched_getaffinity(0)``). Raises MaisacInputError for
    an unknown node or CPU.
    """
    cpus = sorted(os.sched_getaffinity(0) if available is None else available)
    field_name = f'{LAUNCH_SECTION}.cpu_affinity'
    graph = [s.name for s in specs if s.module in _GRAPH_MODULES]
    if setting in (None, 'auto'):
        if len(cpus) < 2 or timing != 'free':
            return {}
        first, second = tuple(cpus[: len(cpus) // 2]), tuple(cpus[len(cpus) // 2 :])
        return {n: first if n in AUTO_FIRST_HALF else second for n in graph}
    if setting == 'none':
        return {}
    if not isinstance(setting, dict):
        raise MaisacInputError(field_name, "'auto', 'none' or a mapping node -> list of CPU ids", setting)
    names = {s.name for s in specs}
    plan = {}
    for node, ids in setting.items():
        if node not in names:
            raise MaisacInputError(f'{field_name}.{node}', 'a node of the graph: ' + ', '.join(sorted(names)), node)
        if not isinstance(ids, list) or not ids or not all(isinstance(i, int) and i in cpus for i in ids):
            raise MaisacInputError(f'{field_name}.{node}', f'a non-empty list of CPU ids among {cpus}', ids)
        plan[node] = tuple(sorted(set(ids)))
    return plan


def recorder_spec(path: Path) -> ProcessSpec:
    """The recorder node for ``--record`` (maisac_ros.nodes.recorder, when that feature exists).

    ``ready=True``: bs_tx waits for its /maisac/ready before CPI 0; `build_graph` sets its
    ``ready_publishers`` to every publisher of the graph (`graph_publishers`), so it announces
    only once it is matched to all of them.
    """
    if importlib.util.find_spec('maisac_ros.nodes.recorder') is None:
        raise MaisacInputError(
            '--record', 'available once the recorder node (maisac_ros.nodes.recorder) is installed', str(path)
        )
    return ProcessSpec('recorder', 'recorder', params={'output_file': str(path)}, ready=True, finalises=True)


def _published(spec: ProcessSpec, params: dict | None) -> list[str]:
    """The topics an emulator node of ``spec`` publishes (an Eve detector: its own outputs too)."""
    node = node_spec(spec.module)
    published = list(node.publishes)
    if node.per_detector:
        node_params = (params or {}).get(spec.name, {}).get(ROS_PARAMS) or spec.params
        label = topics.eve_label(str(node_params.get('detector', 'paper')), str(node_params.get('eve_reference')))
        namespace = topics.eve_namespace(label)
        published += [f'{namespace}/{leaf}' for leaf in EVE_OUTPUTS]
    return published


def graph_publishers(specs: Sequence[ProcessSpec], params: dict | None = None) -> dict[str, list[str]]:
    """{topic: [node names]}: who publishes what in a graph of emulator nodes (`graph.GRAPH_NODES`).

    `params` is the effective params dict of `build_graph` (for each Eve detector node's
    ``detector``; default: the spec's own params). Processes of other modules (the recorder,
    extra specs) are not emulator nodes and are left out.
    """
    out: dict[str, list[str]] = {}
    for s in specs:
        if s.module in _GRAPH_MODULES:
            for topic in _published(s, params):
                out.setdefault(topic, []).append(s.name)
    return out


def _qos_class(topic: str) -> str | None:
    spec = TOPICS.get(topic) or EVE_OUTPUTS.get(topic.rsplit('/', 1)[-1])
    return None if spec is None else spec.qos


def _volatile(topic: str) -> bool:
    """A topic whose reliable writers keep nothing for a reader matched late (QoS class pulse /
    report): its writers must reach their readers before CPI 0. Heartbeats (best effort) are not:
    a beat lost before the match matters to nobody."""
    return _qos_class(topic) in ('pulse', 'report')


def graph_subscribers(specs: Sequence[ProcessSpec], params: dict) -> dict[str, list[str]]:
    """{topic: [node names]}: who subscribes to the volatile topics the graph publishes — the
    emulator nodes (`graph.GRAPH_NODES`; the monitor: each of its ``detectors``' detections)
    and the recorder (its ``topics``, else every one under its ``prefix``). ``params``: the
    effective params of `build_graph`. Latched topics (QoS class ``design``) are left out: a
    reader matched late still gets their last sample."""
    published = graph_publishers(specs, params)
    out: dict[str, list[str]] = {}
    for s in specs:
        node_params = params.get(s.name, {}).get(ROS_PARAMS, {})
        if s.module in _GRAPH_MODULES:
            subscribed = list(node_spec(s.module).subscribes)
            if s.module == 'monitor':
                subscribed += [topics.eve_detection(str(d)) for d in node_params.get('detectors', [])]
        elif s.module == 'recorder':
            only = [t for t in node_params.get('topics', []) if t]
            prefix = str(node_params.get('prefix', topics.PREFIX)).rstrip('/')
            subscribed = only or [t for t in published if not prefix or t.startswith(prefix + '/')]
        else:
            continue
        for topic in subscribed:
            if topic in published and _volatile(topic):
                out.setdefault(topic, []).append(s.name)
    return out


def graph_config(common: dict):
    """The scenario config the graph's nodes will load (their shared config_file / config_overrides)."""
    from maisac_ros.config import load_config

    text = str(common.get('config_overrides') or '')
    try:
        overrides = load_yaml(text) if text.strip() else None
    except yaml.YAMLError as exc:
        raise MaisacInputError('config_overrides', 'a YAML mapping', str(exc).splitlines()[0]) from None
    if overrides is not None and not isinstance(overrides, dict):
        raise MaisacInputError('config_overrides', 'a YAML mapping', text)
    return load_config(common.get('config_file') or None, overrides)


def _params_file(options: GraphOptions) -> tuple[Path, dict]:
    """(path, contents) of the run's params file (config/emulator.yaml unless given)."""
    path = Path(options.params_file) if options.params_file else default_params_path()
    try:
        data = load_yaml(path.read_text()) or {}
    except OSError as exc:
        raise MaisacInputError('--params', 'a readable ROS 2 params YAML file', f'{path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise MaisacInputError('--params', 'valid YAML', f'{path}: {str(exc).splitlines()[0]}') from None
    if not isinstance(data, dict):
        raise MaisacInputError('--params', 'a mapping of node names to ros__parameters', path)
    return path, data


def launch_section(options: GraphOptions) -> dict:
    """The params file's ``maisac_launch`` settings (what the launchers read, no node does)."""
    path, data = _params_file(options)
    sec = (data.get(LAUNCH_SECTION) or {}).get(ROS_PARAMS, {}) if isinstance(data.get(LAUNCH_SECTION), dict) else {}
    if not isinstance(sec, dict):
        raise MaisacInputError(f'--params {path}: {LAUNCH_SECTION}', 'a mapping with ros__parameters', sec)
    return dict(sec)


def build_graph(options: GraphOptions, extra: Sequence[ProcessSpec] = ()) -> tuple[list[ProcessSpec], dict]:
    """The processes of one run and the effective params file (as a dict, one section per node)."""
    path, data = _params_file(options)

    def section(name: str) -> dict:
        sec = data.get(name) or {}
        if not isinstance(sec, dict) or not isinstance(sec.get(ROS_PARAMS, {}), dict):
            raise MaisacInputError(f'--params {path}: {name}', 'a mapping with ros__parameters', sec)
        return copy.deepcopy(sec.get(ROS_PARAMS, {}) or {})

    launch = section(LAUNCH_SECTION)
    common = section('/**')
    for key, value in (
        ('timing', options.timing),
        ('seed', options.seed),
        ('config_file', options.config_file),
        ('config_overrides', options.config_overrides),
        ('run_id', options.run_id),
    ):
        if value is not None:
            common[key] = value
    if options.run_id is None and not common.get('run_id'):
        common['run_id'] = new_run_id()
    requested = list(options.detectors if options.detectors is not None else launch.get('detectors', ['paper']))
    # Eve labels: 'paper' is the paper rule on the config's Eve (sensing.eve_reference), 'paper_direct'
    # the paper rule of the reference-channel Eve whatever the config says (docs/model.md §9)
    default_reference = graph_config(common).sensing.eve_reference
    eves = []
    for label in requested:
        detector, reference = topics.split_eve_label(str(label))
        eves.append((detector, reference or default_reference))
    detectors = [topics.eve_label(d, r) for d, r in eves]
    if not detectors or len(set(detectors)) != len(detectors):
        raise MaisacInputError('detectors', 'a non-empty list of distinct detector names', requested)
    with_monitor = options.monitor if options.monitor is not None else bool(launch.get('monitor', True))

    specs: list[ProcessSpec] = []
    for node in GRAPH_NODES:
        if node.optional and not with_monitor:
            continue
        if node.per_detector:
            specs += [
                ProcessSpec(
                    f'eve_{topics.eve_label(d, r)}',
                    node.name,
                    params={'detector': d, 'eve_reference': r},
                    section=node.name,
                    ready=node.ready,
                )
                for d, r in eves
            ]
        else:
            specs.append(ProcessSpec(node.name, node.name, ready=node.ready, completes=node.completes))
    if options.record is not None:
        specs.append(recorder_spec(Path(options.record)))
    specs += list(extra)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise MaisacInputError('graph', 'distinct node names', names)
    affinity = options.cpu_affinity if options.cpu_affinity is not None else launch.get('cpu_affinity', 'auto')
    plan = plan_cpu_affinity(specs, affinity, common.get('timing', 'lockstep'))
    for s in specs:
        if s.cpus is None and s.name in plan:
            s.cpus = plan[s.name]

    consumers = [s.name for s in specs if s.module in _GRAPH_MODULES and node_spec(s.module).consumer]
    ready = [s.name for s in specs if s.ready] + list(options.extra_ready)
    out: dict[str, Any] = {'/**': {ROS_PARAMS: common}}
    for s in specs:
        params = section(s.section or s.name)
        params.update(s.params)
        if s.name == 'bs_tx':
            params['consumers'] = consumers
            params['ready_nodes'] = ready
            if options.n_cpis is not None:
                params['n_cpis'] = options.n_cpis
            if options.rate_factor is not None:
                params['rate_factor'] = float(options.rate_factor)
        if s.name == 'monitor':
            params['detectors'] = list(detectors)
            params['consumers'] = list(consumers)
            if options.n_cpis is not None:
                params['n_cpis'] = options.n_cpis
            if options.summary_file is not None:
                params['summary_file'] = str(options.summary_file)
            if options.progress_file is not None:
                params['progress_file'] = str(options.progress_file)
        params.update(options.set_params.get(s.name, {}))
        out[s.name] = {ROS_PARAMS: params}
    pubs, subs = graph_publishers(specs, out), graph_subscribers(specs, out)
    for s in specs:
        node_params = out[s.name][ROS_PARAMS]
        if s.module == 'recorder' and 'ready_publishers' not in node_params:  # every publisher it records
            only = [t for t in node_params.get('topics', []) if t]
            node_params['ready_publishers'] = endpoints_param(
                {t: n for t, n in pubs.items() if (not only or t in only) and _qos_class(t) != 'heartbeat'}
            )
        if (
            s.module in _GRAPH_MODULES
            and (node_spec(s.module).ready or s.module == 'bs_tx')  # bs_tx starts CPI 0 itself
            and 'ready_subscribers' not in node_params
        ):  # before it announces ready, its writers reach every subscriber of the graph
            reached = {t: [n for n in subs.get(t, []) if n != s.name] for t in _published(s, out)}
            node_params['ready_subscribers'] = endpoints_param(reached) or ['']
    unknown = sorted(set(options.set_params) - set(names))
    if unknown:
        raise MaisacInputError('-p NODE.PARAM=VALUE', 'a node of the graph: ' + ', '.join(names), ', '.join(unknown))
    if options.nodes is not None:  # last: the wiring above is the whole graph's, on every host
        specs, out = select_nodes(specs, out, options.nodes)
    return specs, out


def select_nodes(specs: Sequence[ProcessSpec], params: dict, names: Sequence[str]) -> tuple[list[ProcessSpec], dict]:
    """The part of a graph one host runs (``maisac launch --nodes``): the specs named, in the
    graph's start order, and the params file cut to their sections and the shared ``/**``.

    The params are the whole graph's (`build_graph`), so bs_tx still waits for the consumers and
    ready nodes of every host. Raises MaisacInputError for no name, a name that is not a node of
    the graph (the recorder is one with ``--record``), or a name given twice.
    """
    known = [s.name for s in specs]
    hint = '' if 'recorder' in known else ' (recorder: with --record)'
    allowed = 'a comma-separated list of nodes of this graph: ' + ', '.join(known) + hint
    if not names:
        raise MaisacInputError('--nodes', allowed, '')
    seen: set[str] = set()
    for name in names:
        if name not in known:
            raise MaisacInputError('--nodes', allowed, name)
        if name in seen:
            raise MaisacInputError('--nodes', 'each node once', name)
        seen.add(name)
    chosen = [s for s in specs if s.name in seen]
    cut = {key: section for key, section in params.items() if key == '/**' or key in seen}
    return chosen, cut


# ------------------------------------------------------------------------------------ processes
def _child_setup(cpus: tuple[int, ...] | None) -> Callable[[], None]:
    """preexec_fn: the child gets SIGKILL if the launcher dies (Linux PR_SET_PDEATHSIG) and runs
    on ``cpus`` (None = any)."""

    def setup() -> None:
        try:
            libc = ctypes.CDLL('libc.so.6', use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
        if cpus:
            os.sched_setaffinity(0, cpus)

    return setup


def _describe(code: int) -> str:
    if code < 0:
        try:
            return f'signal {signal.Signals(-code).name}'
        except ValueError:
            return f'signal {-code}'
    return f'exit code {code}'


class _Child:
    def __init__(
        self, spec: ProcessSpec, proc: subprocess.Popen, log: TextIO, echo: TextIO | None, status: Any = None
    ) -> None:
        self.spec = spec
        self.proc = proc
        self.tail: deque[str] = deque(maxlen=12)
        self.status = status  # a watch.StatusLine: echoed lines go above the progress line
        self.thread = threading.Thread(target=self._pump, args=(log, echo), daemon=True)
        self.thread.start()

    def _pump(self, log: TextIO, echo: TextIO | None) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            log.write(line)
            log.flush()
            self.tail.append(line.rstrip())
            if echo is not None:
                if self.status is not None:
                    self.status.write(f'[{self.spec.name}] {line}', echo)
                else:
                    echo.write(f'[{self.spec.name}] {line}')
                    echo.flush()
        log.close()


class Launcher:
    """Runs a list of ProcessSpecs; ``run()`` blocks until done, a failure, or Ctrl-C.

    Returns 0 (the ``completes`` processes exited 0), 1 (a node failed) or 130 (interrupted).
    """

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        params: dict,
        run_dir: Path,
        echo: bool = False,
        env: dict[str, str] | None = None,
        out: TextIO = sys.stderr,
        status: Any = None,
        peers: Sequence[str] = (),
    ) -> None:
        self.specs = list(specs)
        self.status = status  # a watch.StatusLine (the progress line), or None
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.params_file = self.run_dir / 'params.yaml'
        self.params_file.write_text(dump_ros_params(params))
        self.env = ros_environment(env, peers)
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.echo = echo
        self.out = out
        self.children: list[_Child] = []
        self.failure: str | None = None
        self._interrupted = False

    def message(self, text: str) -> None:
        if self.status is not None:
            self.status.write(f'maisac launch: {text}\n', self.out)
            return
        self.out.write(f'maisac launch: {text}\n')
        self.out.flush()

    def processes(self) -> list[tuple[str, int]]:
        """(node name, pid) of every process started."""
        return [(c.spec.name, c.proc.pid) for c in self.children]

    def start(self) -> None:
        layout: dict[tuple[int, ...], list[str]] = {}
        for spec in self.specs:
            if spec.cpus:
                layout.setdefault(spec.cpus, []).append(spec.name)
        if layout:
            self.message(
                'pinned: ' + '; '.join(f'CPU {",".join(map(str, c))}: {" ".join(n)}' for c, n in layout.items())
            )
        for spec in self.specs:
            log = open(self.run_dir / f'{spec.name}.log', 'w')
            proc = subprocess.Popen(
                spec.command(self.params_file),
                env=self.env,
                cwd=str(project_root()),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                start_new_session=True,
                preexec_fn=_child_setup(spec.cpus),  # noqa: PLW1509 - prctl + affinity only, no locks taken
            )
            self.children.append(_Child(spec, proc, log, sys.stdout if self.echo else None, self.status))

    def poll(self) -> str | None:
        """'done', 'failed' or None (still running); sets ``failure`` with the reason."""
        completes = [c for c in self.children if c.spec.completes]
        for c in self.children:
            code = c.proc.poll()
            if code is None:
                continue
            if code != 0:
                self.failure = f'node {c.spec.name!r} stopped with {_describe(code)}'
                return 'failed'
            if not c.spec.completes:
                self.failure = f'node {c.spec.name!r} exited on its own (status 0) before the run was complete'
                return 'failed'
        if completes and all(c.proc.poll() == 0 for c in completes):
            return 'done'
        return None

    def stop(self) -> float:
        """SIGINT every group, then SIGTERM, then SIGKILL; returns the seconds it took (<= 5)."""
        t0 = time.monotonic()
        for sig, grace in (
            (signal.SIGINT, _SIGINT_GRACE_S),
            (signal.SIGTERM, _SIGTERM_GRACE_S),
            (signal.SIGKILL, STOP_TIMEOUT_S - _SIGINT_GRACE_S - _SIGTERM_GRACE_S - 0.2),
        ):
            alive = [c for c in self.children if c.proc.poll() is None]
            if not alive:
                break
            for c in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(c.proc.pid, sig)
                    if sig != signal.SIGKILL:
                        os.killpg(c.proc.pid, signal.SIGCONT)  # a stopped node gets it too
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in alive):
                time.sleep(0.02)
            if sig == signal.SIGINT:
                self._let_finish(alive, t0)
            if sig != signal.SIGKILL and any(c.proc.poll() is None for c in alive):
                names = [c.spec.name for c in alive if c.proc.poll() is None]
                self.message(f'{names} still running after {signal.Signals(sig).name}: escalating')
        # Nothing of the run outlives the launcher: every process group gets a SIGKILL (a node's
        # leader may have exited while a process it started lives on), and the launcher returns
        # only once each group is empty - a SIGKILLed process of a throttled or busy host can take
        # longer than the grace to be gone.
        alive_groups = {c.spec.name: c.proc.pid for c in self.children}
        for name in self.survivors():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(alive_groups[name], signal.SIGKILL)
        deadline = time.monotonic() + _REAP_TIMEOUT_S
        for c in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        while time.monotonic() < deadline and self.survivors():
            time.sleep(0.02)
        left = self.survivors()
        if left:
            self.message(f'processes of the run still alive after SIGKILL: {left}')
        for c in self.children:
            c.thread.join(timeout=0.5)
        return time.monotonic() - t0

    def _let_finish(self, alive: Sequence[_Child], t0: float) -> None:
        """After SIGINT's grace: a process that finalises a file (the recorder's bag: its index and
        summary, which a slow disk or host can stretch over seconds) and still works - its CPU time
        advanced in the last half second - gets more time, up to FINALISE_LIMIT_S since the stop
        began. Cutting it short would leave the user an unfinalised bag (`maisac recover`)."""
        finishing = [c for c in alive if c.spec.finalises and c.proc.poll() is None]
        if not finishing:
            return
        told = False
        last = {c.spec.name: read_process(c.proc.pid) for c in finishing}
        while time.monotonic() - t0 < FINALISE_LIMIT_S:
            time.sleep(0.5)
            working = []
            for c in finishing:
                if c.proc.poll() is not None:
                    continue
                now, before = read_process(c.proc.pid), last.get(c.spec.name)
                if now is not None and before is not None and now.cpu_s > before.cpu_s:
                    working.append(c.spec.name)
                last[c.spec.name] = now
            if not working:
                return
            if not told:
                self.message(
                    f'{", ".join(working)} still finalising its output: waiting (at most {FINALISE_LIMIT_S:g} s)'
                )
                told = True

    def survivors(self) -> dict[str, list[int]]:
        """{node: pids} of the processes still alive in each node's process group (not zombies)."""
        groups = {c.proc.pid: c.spec.name for c in self.children}
        found: dict[str, list[int]] = {}
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:
                fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            state, pgid = fields[0], int(fields[2])
            if pgid in groups and state not in ('Z', 'X'):
                found.setdefault(groups[pgid], []).append(int(entry.name))
        return found

    def _on_signal(self, signum, frame) -> None:
        self._interrupted = True

    def run(self, timeout_s: float | None = None, on_tick: Callable[[], str | None] | None = None) -> int:
        main_thread = threading.current_thread() is threading.main_thread()
        saved = {}
        if main_thread:
            for sig in (signal.SIGINT, signal.SIGTERM):
                saved[sig] = signal.signal(sig, self._on_signal)
        try:
            self.start()
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            state = None
            while state is None and not self._interrupted:
                state = self.poll()
                if state is None and deadline is not None and time.monotonic() > deadline:
                    self.failure = f'the run did not finish within {timeout_s:g} s'
                    state = 'failed'
                if state is None:
                    problem = on_tick() if on_tick is not None else None
                    if problem:
                        self.failure = problem
                        state = 'failed'
                        break
                    time.sleep(0.1)
            if self.status is not None:
                self.status.clear()
            if self._interrupted:
                self.message('interrupted: stopping every node')
                took = self.stop()
                self.message(f'stopped in {took:.1f} s')
                return 130
            if state == 'failed':
                self.message(f'{self.failure}; stopping the run')
                bad = next((c for c in self.children if c.proc.poll() not in (None, 0)), None)
                self.stop()
                if bad is not None:
                    time.sleep(0.05)
                    lines = list(bad.tail)
                    if lines:
                        self.message(f'last lines of {bad.spec.name} ({self.run_dir / (bad.spec.name + ".log")}):')
                        for line in lines:
                            self.out.write(f'  | {line}\n')
                return 1
            self.stop()
            return 0
        finally:
            if self.children and any(c.proc.poll() is None for c in self.children):
                self.stop()
            for sig, handler in saved.items():
                signal.signal(sig, handler)


def run_graph(
    options: GraphOptions,
    run_dir: Path,
    extra: Sequence[ProcessSpec] = (),
    echo: bool = False,
    timeout_s: float | None = None,
    on_tick: Callable[[], str | None] | None = None,
    out: TextIO = sys.stderr,
) -> int:
    """Build and run the graph; the exit status of `maisac launch`."""
    specs, params = build_graph(options, extra)
    launcher = Launcher(specs, params, run_dir, echo=echo, out=out, peers=options.peers)
    launcher.message(f'{len(specs)} nodes ({", ".join(s.name for s in specs)}); logs in {run_dir}')
    return launcher.run(timeout_s=timeout_s, on_tick=on_tick)
