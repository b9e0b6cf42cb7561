"""The processes of one run and their parameters, built from the graph's table
(`maisac_ros.graph.description`) and the params file (``maisac launch`` / ``demo``, the launch
file); running them is `maisac_ros.graph.supervisor`.

`build_graph`

* writes one effective params file per run (config/emulator.yaml + options; one section per
  actual node name - rcl params files have no partial-name wildcards);
* wires the nodes: each node's ``wired`` parameters (`NodeSpec.wired`: the pacer's
  ``consumers`` and ``ready_nodes``, the reporter's ``detectors``, ...), the recorder's
  ``ready_publishers`` (every publisher it records) and every ready node's
  ``ready_subscribers`` (every subscriber of its volatile topics), from who publishes and who
  subscribes what (`graph_publishers`, `graph_subscribers`; the ready handshake's endpoints,
  `maisac_ros.graph.endpoints`);
* pins processes to CPUs for ``maisac_launch.cpu_affinity`` (`plan_cpu_affinity`).

Other processes join through ``extra`` specs (e.g. a player in the tests); ``--record`` adds the
recorder (`recorder_spec`), ``--foxglove`` the Foxglove bridge (`foxglove_spec`).

A graph split over hosts (``maisac launch --nodes``, docs/multihost.md): every host builds the
whole graph from the same settings, so the pacer's ``consumers`` / ``ready_nodes``, the recorder's
``ready_publishers`` and every node's ``ready_subscribers`` name the nodes of every host, and
starts only its own part of it (`select_nodes`).
"""

from __future__ import annotations

import copy
import importlib.util
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from maisac_ros.errors import MaisacInputError
from maisac_ros.graph import topics
from maisac_ros.graph.description import (
    EVE_OUTPUTS,
    GRAPH_NODES,
    RECORDER,
    VIZ_EVE_OUTPUTS,
    NodeSpec,
    node_spec,
    topic_spec,
)
from maisac_ros.graph.endpoints import endpoints_param
from maisac_ros.resources import require_shipped_config
from maisac_ros.storage.runs import new_run_id
from maisac_ros.yamlio import load_yaml

__all__ = [
    'LAUNCH_SECTION',
    'ROS_PARAMS',
    'GraphOptions',
    'ProcessSpec',
    'build_graph',
    'default_params_path',
    'foxglove_spec',
    'graph_config',
    'graph_publishers',
    'graph_subscribers',
    'launch_section',
    'plan_cpu_affinity',
    'recorder_spec',
    'select_nodes',
]

LAUNCH_SECTION = 'maisac_launch'
ROS_PARAMS = 'ros__parameters'


def default_params_path() -> Path:
    """config/emulator.yaml of the checkout, else of the installed share directory."""
    return require_shipped_config('emulator.yaml')


@dataclass
class ProcessSpec:
    """One process of the graph.

    name: node name (``__node:=``) and log name; module: under ``maisac_ros.nodes`` (or a full
    dotted module if it contains a dot); params: this node's parameters (merged over the params
    file's section ``section`` or ``name``); ready: the pacer waits for its /maisac/ready before
    CPI 0; completes: the run is done when every such process has exited 0; cpus: the CPUs the
    process may run on (None = any; set by `build_graph` from ``maisac_launch.cpu_affinity``);
    finalises: it writes a file when it stops (the recorder's bag): after SIGINT it gets more
    time while it still works (its CPU time advances), up to
    `maisac_ros.graph.supervisor.FINALISE_LIMIT_S`.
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

    @property
    def node(self) -> NodeSpec | None:
        """Its NodeSpec if it runs a node of the graph's table (an extra may run anything)."""
        try:
            return node_spec(self.module)
        except KeyError:
            return None

    @property
    def emulator(self) -> NodeSpec | None:
        """Its NodeSpec if it runs an emulator node (`graph.description.GRAPH_NODES`), else None."""
        node = self.node
        return node if node is not None and node in GRAPH_NODES else None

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
    #: ``pulse`` | ``cpi`` (`maisac_ros.graph.topics.transported`); None = the params file's
    transport: str | None = None
    rate_factor: float | None = None
    seed: int | None = None
    detectors: list[str] | None = None
    monitor: bool | None = None
    #: start the viz node (standard topics; None = the params file's ``maisac_launch.viz``)
    viz: bool | None = None
    summary_file: Path | None = None
    config_file: str | None = None
    config_overrides: str | None = None
    set_params: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> {param: value}
    record: Path | None = None
    extra_ready: list[str] = field(default_factory=list)  # more /maisac/ready names the pacer waits for
    cpu_affinity: str | dict[str, list[int]] | None = None  # 'auto' | 'none' | {node: [cpu, ...]}
    #: the run's id (storage/runs.py); None = the params file's ``run_id``, or a fresh one if that
    #: is '' (the default); '' = unbound nodes (each joins the first run it hears)
    run_id: str | None = None
    progress_file: Path | None = None  # the monitor's progress JSON (`maisac_ros.graph.watch`)
    #: the part of the graph this host runs (node names as `build_graph` names them); None = all
    nodes: list[str] | None = None
    #: DDS static peers of this host's processes (checked: `environment.parse_static_peers`);
    #: empty = loopback only
    peers: list[str] = field(default_factory=list)
    #: serve the graph's topics to Foxglove on this port (`foxglove_spec`); None = no bridge
    foxglove: int | None = None


def plan_cpu_affinity(
    specs: Sequence[ProcessSpec],
    setting: Any,
    timing: str = 'free',
    available: Sequence[int] | None = None,
    transport: str = 'pulse',
) -> dict[str, tuple[int, ...]]:
    """{node name: CPUs} for ``maisac_launch.cpu_affinity``.

    ``setting``: ``'auto'`` (pins in ``timing == 'free'`` only: each emulator node on the half of
    the CPUs its `NodeSpec.cpu_half` names - the channel and ue_rx exchange the most messages and
    share the first half, the others the second; with ``transport`` ``cpi`` its ``cpu_half_cpi``
    where it has one - the monitor joins them, for the halves' work; extra processes such as the recorder are not
    pinned; in lockstep one node at a time is busy and runs best on whichever core is idle, so
    nothing is pinned there; the measurements behind the split: docs/ros.md, Performance),
    ``'none'`` (no pinning) or a mapping node name -> list of CPU ids (nodes not listed are not
    pinned). ``available``: the CPUs this process may use (default ``os.sched_getaffinity(0)``).
    Raises MaisacInputError for an unknown node or CPU.
    """
    cpus = sorted(os.sched_getaffinity(0) if available is None else available)
    field_name = f'{LAUNCH_SECTION}.cpu_affinity'
    if setting in (None, 'auto'):
        if len(cpus) < 2 or timing != 'free':
            return {}
        halves = (tuple(cpus[: len(cpus) // 2]), tuple(cpus[len(cpus) // 2 :]))

        def half(node: NodeSpec) -> int:
            return node.cpu_half if transport != 'cpi' or node.cpu_half_cpi is None else node.cpu_half_cpi

        return {s.name: halves[half(node)] for s in specs if (node := s.emulator) is not None}
    if setting == 'none':
        return {}
    if not isinstance(setting, dict):
        raise MaisacInputError(field_name, "'auto', 'none' or a mapping node -> list of CPU ids", setting)
    names = {s.name for s in specs}
    plan = {}
    for node_name, ids in setting.items():
        if node_name not in names:
            raise MaisacInputError(
                f'{field_name}.{node_name}', 'a node of the graph: ' + ', '.join(sorted(names)), node_name
            )
        if not isinstance(ids, list) or not ids or not all(isinstance(i, int) and i in cpus for i in ids):
            raise MaisacInputError(f'{field_name}.{node_name}', f'a non-empty list of CPU ids among {cpus}', ids)
        plan[node_name] = tuple(sorted(set(ids)))
    return plan


def recorder_spec(path: Path) -> ProcessSpec:
    """The recorder (`graph.description.RECORDER`) for ``--record``.

    ``ready``: the pacer waits for its /maisac/ready before CPI 0; `build_graph` sets its
    ``ready_publishers`` to every publisher of the graph (`graph_publishers`), so it announces
    only once it is matched to all of them.
    """
    node = node_spec(RECORDER)
    if importlib.util.find_spec(node.module) is None:
        raise MaisacInputError('--record', f'available once the recorder node ({node.module}) is installed', str(path))
    return ProcessSpec(
        node.instance(), node.name, params={'output_file': str(path)}, ready=node.ready, finalises=node.finalises
    )


def foxglove_spec(port: int) -> ProcessSpec:
    """The Foxglove bridge (``maisac launch --foxglove PORT``): a tool node beside the graph, not
    waited for (a live view never holds the emulator back), serving on 127.0.0.1:``port``."""
    node = node_spec('foxglove_bridge')
    return ProcessSpec(node.instance(), node.name, params={'port': int(port)})


def _params_of(spec: ProcessSpec, params: dict | None) -> dict:
    return (params or {}).get(spec.name, {}).get(ROS_PARAMS) or spec.params


def _transport(params: dict | None) -> str:
    """The graph's transport (``pulse`` | ``cpi``) in its effective params."""
    return str(((params or {}).get('/**') or {}).get(ROS_PARAMS, {}).get('transport', 'pulse'))


def _published(spec: ProcessSpec, node: NodeSpec, params: dict | None) -> list[str]:
    """The topics an emulator node of ``spec`` publishes (an Eve detector: its own outputs too;
    the per-pulse streams on the topics of the graph's transport)."""
    transport = _transport(params)
    published = [topics.transported(t, transport) for t in node.publishes]
    if node.per_detector:
        node_params = _params_of(spec, params)
        label = topics.eve_label(str(node_params.get('detector', 'paper')), str(node_params.get('eve_reference')))
        namespace = topics.eve_namespace(label)
        published += [f'{namespace}/{leaf}' for leaf in EVE_OUTPUTS]
    if node.shows:  # the viz node: its topics of each Eve it shows
        for label in _params_of(spec, params).get('detectors', []):
            published += [f'{topics.viz_eve_namespace(str(label))}/{leaf}' for leaf in VIZ_EVE_OUTPUTS]
    return published


def graph_publishers(specs: Sequence[ProcessSpec], params: dict | None = None) -> dict[str, list[str]]:
    """{topic: [node names]}: who publishes what in a graph of emulator nodes (`graph.GRAPH_NODES`).

    `params` is the effective params dict of `build_graph` (for each Eve detector node's
    ``detector``; default: the spec's own params). Processes of other modules (the recorder,
    extra specs) are not emulator nodes and are left out.
    """
    out: dict[str, list[str]] = {}
    for s in specs:
        node = s.emulator
        if node is not None:
            for topic in _published(s, node, params):
                out.setdefault(topic, []).append(s.name)
    return out


def _volatile(topic: str) -> bool:
    try:
        return topic_spec(topic).volatile
    except KeyError:
        return False


def graph_subscribers(specs: Sequence[ProcessSpec], params: dict) -> dict[str, list[str]]:
    """{topic: [node names]}: who subscribes to the volatile topics the graph publishes
    (`TopicSpec.volatile`) - the emulator nodes (`graph.GRAPH_NODES`; the reporter: each of its
    ``detectors``' detections) and the recorder (its ``topics``, else every one under its
    ``prefix``). ``params``: the effective params of `build_graph`. Latched topics are left out: a
    reader matched late still gets their last sample; best-effort ones too: nobody waits for them."""
    published = graph_publishers(specs, params)
    transport = _transport(params)
    out: dict[str, list[str]] = {}
    for s in specs:
        node, node_params = s.node, params.get(s.name, {}).get(ROS_PARAMS, {})
        if node is None:
            continue
        if s.emulator is not None:
            subscribed = [topics.transported(t, transport) for t in node.subscribes]
            if node.reports:
                subscribed += [topics.eve_detection(str(d)) for d in node_params.get('detectors', [])]
            leaves = list(node.eve_inputs)
            if node_params.get('maps_from_start'):  # else taken only while watched: nobody waits for it
                subscribed += [t for t in node.on_demand if t.startswith('/')]
                leaves += [leaf for leaf in node.on_demand if not leaf.startswith('/')]
            for d in node_params.get('detectors', []) if leaves else ():
                subscribed += [f'{topics.eve_namespace(str(d))}/{leaf}' for leaf in leaves]
        elif node.records:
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
        ('transport', options.transport),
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
    with_optional = options.monitor if options.monitor is not None else bool(launch.get('monitor', True))
    with_viz = options.viz if options.viz is not None else bool(launch.get('viz', True))

    specs: list[ProcessSpec] = []
    for node in GRAPH_NODES:
        if (node.optional and not with_optional) or (node.shows and not with_viz):
            continue
        if node.per_detector:
            specs += [
                ProcessSpec(
                    node.instance(topics.eve_label(d, r)),
                    node.name,
                    params={'detector': d, 'eve_reference': r},
                    section=node.name,
                    ready=node.ready,
                )
                for d, r in eves
            ]
        else:
            specs.append(ProcessSpec(node.instance(), node.name, ready=node.ready, completes=node.completes))
    if options.record is not None:
        specs.append(recorder_spec(Path(options.record)))
    if options.foxglove is not None:
        specs.append(foxglove_spec(options.foxglove))
    specs += list(extra)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise MaisacInputError('graph', 'distinct node names', names)
    affinity = options.cpu_affinity if options.cpu_affinity is not None else launch.get('cpu_affinity', 'auto')
    plan = plan_cpu_affinity(
        specs, affinity, common.get('timing', 'lockstep'), transport=common.get('transport', 'pulse')
    )
    for s in specs:
        if s.cpus is None and s.name in plan:
            s.cpus = plan[s.name]

    consumers = [s.name for s in specs if (emulator := s.emulator) is not None and emulator.consumer]
    wiring: dict[str, Any] = {
        'consumers': consumers,
        'ready_nodes': [s.name for s in specs if s.ready] + list(options.extra_ready),
        'detectors': list(detectors),
        'n_cpis': options.n_cpis,
        'rate_factor': None if options.rate_factor is None else float(options.rate_factor),
        'summary_file': None if options.summary_file is None else str(options.summary_file),
        'progress_file': None if options.progress_file is None else str(options.progress_file),
    }
    out: dict[str, Any] = {'/**': {ROS_PARAMS: common}}
    for s in specs:
        params = section(s.section or s.name)
        params.update(s.params)
        emulator = s.emulator
        for key in emulator.wired if emulator is not None else ():
            if wiring[key] is not None:
                params[key] = copy.copy(wiring[key])
        params.update(options.set_params.get(s.name, {}))
        out[s.name] = {ROS_PARAMS: params}
    _wire_scene(specs, out, options)
    _wire_maps(specs, out, options)
    pubs, subs = graph_publishers(specs, out), graph_subscribers(specs, out)
    for s in specs:
        node_params, spec = out[s.name][ROS_PARAMS], s.node
        if spec is not None and spec.records and _transport(out) == 'cpi':  # it waits for the CPI stream
            waits = node_params.get('ready_topics', [topics.PULSE])
            node_params['ready_topics'] = [topics.transported(t, 'cpi') for t in waits]
        if spec is not None and spec.records and 'ready_publishers' not in node_params:  # every publisher it records
            only = [t for t in node_params.get('topics', []) if t]
            node_params['ready_publishers'] = endpoints_param(
                {t: n for t, n in pubs.items() if (not only or t in only) and _reliable(t)}
            )
        emulator = s.emulator
        if (
            emulator is not None
            and (emulator.ready or emulator.paces)  # the pacer starts CPI 0 itself
            and 'ready_subscribers' not in node_params
        ):  # before it announces ready, its writers reach every subscriber of the graph
            reached = {t: [n for n in subs.get(t, []) if n != s.name] for t in _published(s, emulator, out)}
            node_params['ready_subscribers'] = endpoints_param(reached) or ['']
    unknown = sorted(set(options.set_params) - set(names))
    if unknown:
        raise MaisacInputError('-p NODE.PARAM=VALUE', 'a node of the graph: ' + ', '.join(names), ', '.join(unknown))
    if options.nodes is not None:  # last: the wiring above is the whole graph's, on every host
        specs, out = select_nodes(specs, out, options.nodes)
    return specs, out


#: The channel's parameters that say where the scene is (`NodeSpec.shows`: the viz node draws it).
SCENE_PARAMS = (
    'eve_grid_index',
    'eve_position_m',
    'target_velocity_mps',
    'dl_users_velocity_mps',
    'ul_users_velocity_mps',
    'eve_velocity_mps',
    'cpi_period_s',
)


def _wire_scene(specs: Sequence[ProcessSpec], out: dict, options: GraphOptions) -> None:
    """The viz node draws the scene the channel moves: it gets the channel's `SCENE_PARAMS`
    (unless ``-p viz.<param>`` sets one)."""
    channel = next((out[s.name][ROS_PARAMS] for s in specs if (e := s.emulator) is not None and e.propagates), None)
    for s in specs:
        if channel is None or (e := s.emulator) is None or not e.shows:
            continue
        own = options.set_params.get(s.name, {})
        for key in SCENE_PARAMS:
            if key in channel and key not in own:
                out[s.name][ROS_PARAMS][key] = copy.copy(channel[key])


def _wire_maps(specs: Sequence[ProcessSpec], out: dict, options: GraphOptions) -> None:
    """A node with `NodeSpec.on_demand` inputs (the viz node) takes them from the start when the
    recorder records what it makes of them (`NodeSpec.on_demand_for`; unless ``-p
    viz.maps_from_start`` says): so the bag has every CPI's images."""
    subscribers = graph_subscribers(specs, out)
    for s in specs:
        if (e := s.emulator) is None or not e.on_demand or 'maps_from_start' in options.set_params.get(s.name, {}):
            continue
        made = [t for t in _published(s, e, out) if t.rsplit('/', 1)[-1] in e.on_demand_for]
        out[s.name][ROS_PARAMS]['maps_from_start'] = any(t in subscribers for t in made)


def _reliable(topic: str) -> bool:
    """A reliable topic: the recorder waits for its publishers (not for best-effort heartbeats)."""
    try:
        return topic_spec(topic).qos('writer').reliable
    except KeyError:
        return False


def select_nodes(specs: Sequence[ProcessSpec], params: dict, names: Sequence[str]) -> tuple[list[ProcessSpec], dict]:
    """The part of a graph one host runs (``maisac launch --nodes``): the specs named, in the
    graph's start order, and the params file cut to their sections and the shared ``/**``.

    The params are the whole graph's (`build_graph`), so the pacer still waits for the consumers
    and ready nodes of every host. Raises MaisacInputError for no name, a name that is not a node
    of the graph (the recorder is one with ``--record``), or a name given twice.
    """
    known = [s.name for s in specs]
    recorder = node_spec(RECORDER).instance()
    hint = '' if recorder in known else f' ({recorder}: with --record)'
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
