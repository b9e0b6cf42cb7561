"""The emulator graph, described once: its topics (type, QoS of each side) and its nodes (module,
role, what each publishes and subscribes, what the launchers wire into it).

Everything else is derived from these tables: the console scripts (`setup.py`), the processes
and parameters `maisac launch` starts (`maisac_ros.graph.build.build_graph`), the launch file
(`launch/emulator.launch.py` calls `build_graph`), the publishers the recorder waits for and the
subscribers each node's writers wait for (`graph.build.graph_publishers`,
`graph.build.graph_subscribers`), the type and QoS every publisher and subscription of a node
gets (``self.publisher(topic)``, ``self.subscription(topic, ...)``: `maisac_ros.ros.node`), the
node the stall watch names (`maisac_ros.graph.watch`), and the topics the recorder, the player,
the rerun view and the Foxglove bridge know (`known_topics`). Pure Python (no rclpy): `setup.py` imports it.

Topic names are the constants of `maisac_ros.graph.topics`; an Eve detector's outputs live under
``/maisac/eve/<detector>/`` (`EVE_OUTPUTS`, one set per detector node). The QoS profiles are
the data of `maisac_ros.graph.qos`.

The nodes with a part no other node plays are found by their role, never by their name:
`PACER` (starts every CPI), `DESIGNER` (publishes the design), `PROPAGATOR` (the channel),
`REPORTER` (collects the results), `RECORDER` (records the run).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from maisac_ros.graph import qos, topics
from maisac_ros.graph.qos import QosSpec

__all__ = [
    'DESIGNER',
    'EVE_OUTPUTS',
    'GRAPH_NODES',
    'NODES',
    'PACER',
    'PER_DETECTOR_PREFIX',
    'PROPAGATOR',
    'QOS_CLASSES',
    'RECORDER',
    'REPORTER',
    'SIDES',
    'TOOL_NODES',
    'TOPICS',
    'VIZ_EVE_OUTPUTS',
    'NodeSpec',
    'TopicQos',
    'TopicSpec',
    'console_scripts',
    'consumers',
    'feeds_consumers',
    'known_topics',
    'node_spec',
    'spec_of',
    'topic_spec',
]

#: The name of a per-detector node's instance is this and the Eve's label (`topics.eve_label`).
PER_DETECTOR_PREFIX = 'eve_'

#: The sides of a topic: its publishers (``writer``), the graph's subscriptions (``reader``) and
#: a subscription that must queue a burst of reports rather than overwrite it (``collector``).
SIDES = ('writer', 'reader', 'collector')


@dataclass(frozen=True)
class TopicQos:
    """The QoS of one kind of topic, per side (`maisac_ros.graph.qos`); a collector reads like a
    reader unless the kind says otherwise."""

    writer: QosSpec
    reader: QosSpec
    collector: QosSpec | None = None

    def side(self, side: str) -> QosSpec:
        if side not in SIDES:
            raise ValueError(f'QoS side {side!r}: one of {", ".join(SIDES)}')
        if side == 'collector':
            return self.collector or self.reader
        return self.writer if side == 'writer' else self.reader


#: The kinds of topics. ``design``: latched (a node that starts late still gets the one in force);
#: ``pulse``: every sample of a deep reliable stream; ``report``: one per CPI per producer;
#: ``ready``: one latched announcement per node; ``heartbeat``: best effort, left out of the ready
#: handshake (a lost beat matters to nobody).
QOS_CLASSES: dict[str, TopicQos] = {
    'design': TopicQos(qos.DESIGN, qos.LATCHED_READER),
    'pulse': TopicQos(qos.PULSE, qos.PULSE),
    'report': TopicQos(qos.REPORT_WRITER, qos.REPORT, qos.COLLECTOR),
    'ready': TopicQos(qos.READY, qos.READY),
    'heartbeat': TopicQos(qos.HEARTBEAT, qos.HEARTBEAT),
}


@dataclass(frozen=True)
class TopicSpec:
    """msg_type: ``pkg/msg/Type``; qos_class: a key of `QOS_CLASSES`."""

    msg_type: str
    qos_class: str

    def qos(self, side: str) -> QosSpec:
        """The QoS of ``side`` (one of `SIDES`)."""
        return QOS_CLASSES[self.qos_class].side(side)

    @property
    def volatile(self) -> bool:
        """Its reliable writers keep nothing for a reader matched late: they must reach their
        readers before CPI 0 (the ready handshake). Latched and best-effort topics need not."""
        writer = self.qos('writer')
        return writer.reliable and not writer.latched


#: Every fixed topic of the graph.
TOPICS: dict[str, TopicSpec] = {
    topics.DESIGN: TopicSpec('maisac_msgs/msg/Design', 'design'),
    topics.PROBING_REFERENCE: TopicSpec('maisac_msgs/msg/ProbingReference', 'design'),  # one per CPI
    topics.DL_REFERENCE: TopicSpec('maisac_msgs/msg/DlReference', 'pulse'),  # one per CPI
    topics.PULSE: TopicSpec('maisac_msgs/msg/Pulse', 'pulse'),
    topics.MA_STATE: TopicSpec('maisac_msgs/msg/MAState', 'pulse'),
    topics.WORLD_MA_STATE: TopicSpec('maisac_msgs/msg/MAState', 'pulse'),  # only with a world that moves them
    topics.OBS_BS: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_EVE: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_UE: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),  # observer_index = k
    # the CPI transport's (transport: cpi): one message per CPI, the same values
    topics.CPI_TOPICS[topics.PULSE]: TopicSpec('maisac_msgs/msg/PulseCpi', 'pulse'),
    topics.CPI_TOPICS[topics.MA_STATE]: TopicSpec('maisac_msgs/msg/MAStateCpi', 'pulse'),
    topics.CPI_TOPICS[topics.WORLD_MA_STATE]: TopicSpec('maisac_msgs/msg/MAStateCpi', 'pulse'),
    topics.CPI_TOPICS[topics.OBS_BS]: TopicSpec('maisac_msgs/msg/ObservationCpi', 'pulse'),
    topics.CPI_TOPICS[topics.OBS_EVE]: TopicSpec('maisac_msgs/msg/ObservationCpi', 'pulse'),
    topics.CPI_TOPICS[topics.OBS_UE]: TopicSpec('maisac_msgs/msg/ObservationCpi', 'pulse'),
    topics.BS_DD_MAP: TopicSpec('maisac_msgs/msg/DDMap', 'report'),
    topics.BS_DETECTION: TopicSpec('maisac_msgs/msg/Detection', 'report'),
    topics.LINK_REPORT: TopicSpec('maisac_msgs/msg/LinkReport', 'report'),
    topics.CPI_STATUS: TopicSpec('maisac_msgs/msg/CpiStatus', 'report'),  # one per consumer per CPI
    topics.READY: TopicSpec('std_msgs/msg/String', 'ready'),  # one per node
    topics.ACTIVITY: TopicSpec('maisac_msgs/msg/NodeActivity', 'heartbeat'),  # ~2/s per computing node
    # the viz node's standard topics, one per CPI each (maisac_ros.viz.standard_topics)
    topics.VIZ_BS_MAP_DB: TopicSpec('sensor_msgs/msg/Image', 'report'),  # 32FC1
    topics.VIZ_BS_MAP_RGB: TopicSpec('sensor_msgs/msg/Image', 'report'),  # rgb8
    topics.VIZ_SCENE: TopicSpec('visualization_msgs/msg/MarkerArray', 'report'),
    topics.VIZ_DL_SINR_DB: TopicSpec('std_msgs/msg/Float64MultiArray', 'report'),
    topics.VIZ_PSI_E: TopicSpec('std_msgs/msg/Float64', 'report'),
}

#: What one Eve detector node publishes, by the topic's leaf under its namespace.
EVE_OUTPUTS: dict[str, TopicSpec] = {
    'dd_map': TopicSpec('maisac_msgs/msg/DDMap', 'report'),
    'detection': TopicSpec('maisac_msgs/msg/Detection', 'report'),
}


#: What the viz node publishes of each Eve (`topics.viz_eve_namespace`), by the topic's leaf.
VIZ_EVE_OUTPUTS: dict[str, TopicSpec] = {
    'map_db': TopicSpec('sensor_msgs/msg/Image', 'report'),  # 32FC1
    'map_rgb': TopicSpec('sensor_msgs/msg/Image', 'report'),  # rgb8
    'decision': TopicSpec('std_msgs/msg/Int32', 'report'),
}


def topic_spec(topic: str) -> TopicSpec:
    """The TopicSpec of a topic of the graph: `TOPICS`, an Eve detector's output
    (``/maisac/eve/<label>/<leaf>``, `EVE_OUTPUTS`) or the viz node's of one Eve
    (``/maisac/viz/eve/<label>/<leaf>``, `VIZ_EVE_OUTPUTS`); KeyError naming it otherwise."""
    found = TOPICS.get(topic)
    if found is None:
        namespace, _, leaf = topic.rpartition('/')
        if namespace.startswith(topics.PREFIX + '/eve/') and leaf in EVE_OUTPUTS:
            found = EVE_OUTPUTS[leaf]
        elif namespace.startswith(topics.VIZ_PREFIX + '/eve/') and leaf in VIZ_EVE_OUTPUTS:
            found = VIZ_EVE_OUTPUTS[leaf]
    if found is None:
        raise KeyError(f'{topic} is no topic of the graph (graph.description.TOPICS, EVE_OUTPUTS, VIZ_EVE_OUTPUTS)')
    return found


@dataclass(frozen=True)
class NodeSpec:
    """One node of the emulator (or a tool node beside it).

    name : console script, module under ``maisac_ros.nodes`` and default node name
    role : ``graph`` (an emulator node) or ``tool`` (recorder, player, rerun view)
    publishes, subscribes : maisac topics (an Eve detector also publishes `EVE_OUTPUTS`); the
        volatile ones must be exact: a writer waits for each subscriber named here before its
        node announces ready (tests/ros/test_replay_eve.py checks them against a live graph)
    consumer : reports a CpiStatus per CPI (bs_tx's lockstep and flow control wait for it)
    ready : the pacer waits for its /maisac/ready before CPI 0
    completes : the run is done when every such node has exited 0
    per_detector : one instance per Eve detector, named ``eve_<detector>`` (`instance`)
    optional : the launchers may leave it out (``monitor: false``)
    shows : the viz node (standard topics for RViz, Foxglove, PlotJuggler): the launchers leave
        it out with ``--no-viz`` / ``viz: false``; it subscribes the `eve_inputs` of each of its
        ``detectors`` and publishes `VIZ_EVE_OUTPUTS` for each
    eve_inputs : leaves of `EVE_OUTPUTS` it subscribes for each Eve of its ``detectors``
    on_demand : inputs (topics, or `EVE_OUTPUTS` leaves for each of its ``detectors``) it subscribes
        only while someone watches what it makes of them (the viz node: the DD maps, while their
        Images are watched), unless its ``maps_from_start`` parameter is true (the launchers set it
        when the recorder records one of its ``on_demand_for`` outputs): only then do their writers
        wait for it
    on_demand_for : the leaves of its published topics made of the ``on_demand`` inputs
    paces : starts every CPI (`PACER`): its writers reach their subscribers before CPI 0 as a
        ready node's do
    designs : publishes the design (`DESIGNER`): the command line's design options are its
    propagates : the channel (`PROPAGATOR`): places Eve, accounts for every pulse sent
    reports : collects the results (`REPORTER`): the progress file and the summary; subscribes
        the detections of each detector it is given
    records : records the run (`RECORDER`): subscribes what it records, waits for its publishers
    finalises : writes a file when it stops (the recorder's bag): the launcher gives it more time
    wired : parameters the launchers compute for it from the graph and the command line
        (``consumers``, ``ready_nodes``, ``detectors``, ``n_cpis``, ``rate_factor``,
        ``summary_file``, ``progress_file``; `maisac_ros.graph.build.build_graph`)
    cpu_half : ``cpu_affinity: auto`` in free timing runs it on the first (0) or the second (1)
        half of the CPUs (`maisac_ros.graph.build.plan_cpu_affinity`)
    cpu_half_cpi : the same with ``transport: cpi``, where it differs (None = ``cpu_half``): a
        CPI's few messages weigh less than each node's own work, so the halves balance that
    """

    name: str
    role: str
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    consumer: bool = False
    ready: bool = False
    completes: bool = False
    per_detector: bool = False
    optional: bool = False
    shows: bool = False
    eve_inputs: tuple[str, ...] = ()
    on_demand: tuple[str, ...] = ()
    on_demand_for: tuple[str, ...] = ()
    paces: bool = False
    designs: bool = False
    propagates: bool = False
    reports: bool = False
    records: bool = False
    finalises: bool = False
    wired: tuple[str, ...] = ()
    cpu_half: int = 1
    cpu_half_cpi: int | None = None

    @property
    def module(self) -> str:
        return f'maisac_ros.nodes.{self.name}'

    def instance(self, label: str | None = None) -> str:
        """The node name of one instance: the spec's name, or ``eve_<label>`` of a per-detector node."""
        if self.per_detector:
            if not label:
                raise ValueError(f'{self.name}: one instance per detector, named by its label')
            return PER_DETECTOR_PREFIX + label
        return self.name


#: Every emulator node (`maisac_ros.ros.node.EmulatorNode`) has a /maisac/ready (latched), a
#: /maisac/cpi_status and a /maisac/activity (heartbeats of long work) publisher; the consumers are
#: the ones that report on every CPI.
_EVERY_NODE = (topics.READY, topics.CPI_STATUS, topics.ACTIVITY)

#: The emulator graph, in start order.
GRAPH_NODES: tuple[NodeSpec, ...] = (
    NodeSpec(
        'optimizer',
        'graph',
        publishes=(topics.DESIGN, *_EVERY_NODE),
        subscribes=(topics.PROBING_REFERENCE,),
        designs=True,
    ),
    NodeSpec(
        'bs_tx',
        'graph',
        publishes=(topics.PROBING_REFERENCE, topics.DL_REFERENCE, topics.PULSE, topics.MA_STATE, *_EVERY_NODE),
        subscribes=(topics.DESIGN, topics.CPI_STATUS, topics.READY, topics.ACTIVITY),
        completes=True,
        paces=True,
        wired=('consumers', 'ready_nodes', 'n_cpis', 'rate_factor'),
    ),
    NodeSpec(
        'channel',
        'graph',
        publishes=(topics.OBS_BS, topics.OBS_EVE, topics.OBS_UE, topics.WORLD_MA_STATE, *_EVERY_NODE),
        subscribes=(topics.PULSE, topics.PROBING_REFERENCE),
        consumer=True,
        ready=True,
        propagates=True,
        # with ue_rx, the most messages (two UE observations per pulse); together they weigh about
        # what the other nodes weigh, and a wake-up on the same core is far cheaper than one across
        cpu_half=0,
    ),
    NodeSpec(
        'eve_detector',
        'graph',
        publishes=_EVERY_NODE,
        subscribes=(topics.OBS_EVE, topics.PROBING_REFERENCE),
        consumer=True,
        ready=True,
        per_detector=True,
    ),
    NodeSpec(
        'bs_sensing',
        'graph',
        publishes=(topics.BS_DD_MAP, topics.BS_DETECTION, *_EVERY_NODE),
        # /maisac/design only with sensing.bs_receiver: aware (the Tx trajectory of each design)
        subscribes=(topics.OBS_BS, topics.PROBING_REFERENCE, topics.DESIGN),
        consumer=True,
        ready=True,
    ),
    NodeSpec(
        'ue_rx',
        'graph',
        publishes=(topics.LINK_REPORT, *_EVERY_NODE),
        subscribes=(topics.OBS_UE, topics.DL_REFERENCE, topics.DESIGN),
        consumer=True,
        ready=True,
        cpu_half=0,
    ),
    NodeSpec(
        'monitor',
        'graph',
        publishes=_EVERY_NODE,
        subscribes=(topics.BS_DETECTION, topics.LINK_REPORT, topics.CPI_STATUS, topics.ACTIVITY),
        ready=True,
        completes=True,
        optional=True,
        reports=True,
        wired=('detectors', 'consumers', 'n_cpis', 'summary_file', 'progress_file'),
        cpu_half_cpi=0,  # beside the channel and ue_rx (docs/ros.md, Performance: the CPI transport)
    ),
    NodeSpec(
        'viz',
        'graph',
        publishes=(
            topics.VIZ_BS_MAP_DB,
            topics.VIZ_BS_MAP_RGB,
            topics.VIZ_SCENE,
            topics.VIZ_DL_SINR_DB,
            topics.VIZ_PSI_E,
            *_EVERY_NODE,
        ),
        subscribes=(topics.DESIGN, topics.LINK_REPORT),
        eve_inputs=('detection',),
        on_demand=(topics.BS_DD_MAP, 'dd_map'),
        on_demand_for=('map_db', 'map_rgb'),  # the maps' Images
        ready=True,  # the maps go out only while subscribed: it must be there before CPI 0
        completes=True,  # done once it has shown every CPI (the recorder gets the last ones)
        shows=True,
        wired=('detectors', 'n_cpis'),
    ),
)

#: Nodes beside the graph: they record, replay or show it (``foxglove_bridge``: every known topic
#: over the Foxglove WebSocket protocol, ``maisac launch --foxglove``).
TOOL_NODES: tuple[NodeSpec, ...] = (
    NodeSpec('recorder', 'tool', publishes=(topics.READY,), ready=True, records=True, finalises=True),
    NodeSpec('player', 'tool'),
    NodeSpec('rerun_viz', 'tool'),
    NodeSpec('foxglove_bridge', 'tool'),
)

NODES: tuple[NodeSpec, ...] = GRAPH_NODES + TOOL_NODES


def node_spec(name: str) -> NodeSpec:
    """The NodeSpec of a console script / module name."""
    for spec in NODES:
        if spec.name == name:
            return spec
    raise KeyError(name)


def spec_of(node: str) -> NodeSpec | None:
    """The NodeSpec of a node instance by its name (an Eve detector's ``eve_<label>`` too), or None."""
    for spec in NODES:
        if node == spec.name or (spec.per_detector and node.startswith(PER_DETECTOR_PREFIX)):
            return spec
    return None


def _only(flag: str) -> NodeSpec:
    found = [spec for spec in NODES if getattr(spec, flag)]
    if len(found) != 1:
        raise RuntimeError(f'graph.description: {len(found)} nodes with {flag}, the graph has one')
    return found[0]


PACER, DESIGNER, PROPAGATOR, REPORTER, RECORDER = (
    _only(flag).name for flag in ('paces', 'designs', 'propagates', 'reports', 'records')
)


def consumers() -> list[str]:
    """The consumers' module names, in start order (each reports a CpiStatus per CPI)."""
    return [spec.name for spec in GRAPH_NODES if spec.consumer]


def feeds_consumers(node: str) -> bool:
    """True if the node instance ``node`` publishes what another consumer subscribes to (the
    channel: every other consumer's input), so a stall behind it is its own, not theirs."""
    spec = spec_of(node)
    if spec is None:
        return False
    inputs = {t for other in GRAPH_NODES if other.consumer and other is not spec for t in other.subscribes}
    return bool(inputs & set(spec.publishes))


def console_scripts() -> list[str]:
    """``name = module:main`` entry points: every node, for ``ros2 run maisac_ros <name>``."""
    return [f'{spec.name} = {spec.module}:main' for spec in NODES]


def known_topics(detectors: Sequence[str] | None = None) -> dict[str, TopicSpec]:
    """{topic: TopicSpec}: `TOPICS` plus each detector's ``/maisac/eve/<label>/...`` and
    ``/maisac/viz/eve/<label>/...`` for both Eves
    (labels ``<name>`` and ``<name>_direct``, `topics.eve_label`; default: every registered
    detector). A name that is already a ``_direct`` label stands for itself."""
    if detectors is None:
        from maisac_ros.detectors.registry import available_detectors

        detectors = sorted(available_detectors())
    out = dict(TOPICS)
    for name in detectors:
        labels = [name] if topics.split_eve_label(name)[1] else [name, topics.eve_label(name, 'direct')]
        for label in labels:
            for leaf, t in EVE_OUTPUTS.items():
                out[f'{topics.eve_namespace(label)}/{leaf}'] = t
            for leaf, t in VIZ_EVE_OUTPUTS.items():
                out[f'{topics.viz_eve_namespace(label)}/{leaf}'] = t
    return out
