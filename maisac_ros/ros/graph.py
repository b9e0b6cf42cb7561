"""The emulator graph, described once: its topics (type, QoS class) and its nodes (module, role,
what each publishes and subscribes).

Everything else is derived from these two tables: the console scripts (`setup.py`), the
processes and parameters `maisac launch` starts (`maisac_ros.ros.launcher.build_graph`), the
launch file (`launch/emulator.launch.py` calls `build_graph`), the publishers the recorder waits
for (`ros.launcher.graph_publishers`), the subscribers each node's writers wait for
(`ros.launcher.graph_subscribers`), and the topics the recorder, the player and the rerun view
know (`known_topics`). Pure Python (no rclpy): `setup.py` imports it.

Topic names are the constants of `maisac_ros.ros.topics`; an Eve detector's outputs live under
``/maisac/eve/<detector>/`` (`EVE_OUTPUTS`, one set per detector node).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from maisac_ros.ros import topics

__all__ = [
    'EVE_OUTPUTS',
    'GRAPH_NODES',
    'NODES',
    'TOOL_NODES',
    'TOPICS',
    'NodeSpec',
    'TopicSpec',
    'console_scripts',
    'known_topics',
    'node_spec',
]


@dataclass(frozen=True)
class TopicSpec:
    """msg_type: ``pkg/msg/Type``; qos: the QoS class of `maisac_ros.ros.qos.QOS_CLASSES`
    (``design`` = reliable transient-local depth 1, ``pulse`` = reliable deep keep-last,
    ``report`` = reliable volatile, ``heartbeat`` = best-effort volatile: left out of the ready
    handshake, a lost sample matters to nobody)."""

    msg_type: str
    qos: str


#: Every fixed topic of the graph.
TOPICS: dict[str, TopicSpec] = {
    topics.DESIGN: TopicSpec('maisac_msgs/msg/Design', 'design'),
    topics.PROBING_REFERENCE: TopicSpec('maisac_msgs/msg/ProbingReference', 'design'),
    topics.DL_REFERENCE: TopicSpec('maisac_msgs/msg/DlReference', 'pulse'),
    topics.PULSE: TopicSpec('maisac_msgs/msg/Pulse', 'pulse'),
    topics.MA_STATE: TopicSpec('maisac_msgs/msg/MAState', 'pulse'),
    topics.OBS_BS: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_EVE: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),
    topics.OBS_UE: TopicSpec('maisac_msgs/msg/Observation', 'pulse'),
    topics.BS_DD_MAP: TopicSpec('maisac_msgs/msg/DDMap', 'report'),
    topics.BS_DETECTION: TopicSpec('maisac_msgs/msg/Detection', 'report'),
    topics.LINK_REPORT: TopicSpec('maisac_msgs/msg/LinkReport', 'report'),
    topics.CPI_STATUS: TopicSpec('maisac_msgs/msg/CpiStatus', 'report'),
    topics.READY: TopicSpec('std_msgs/msg/String', 'design'),
    topics.ACTIVITY: TopicSpec('maisac_msgs/msg/NodeActivity', 'heartbeat'),
}

#: What one Eve detector node publishes, by the topic's leaf under its namespace.
EVE_OUTPUTS: dict[str, TopicSpec] = {
    'dd_map': TopicSpec('maisac_msgs/msg/DDMap', 'report'),
    'detection': TopicSpec('maisac_msgs/msg/Detection', 'report'),
}


@dataclass(frozen=True)
class NodeSpec:
    """One node of the emulator (or a tool node beside it).

    name : console script, module under ``maisac_ros.nodes`` and default node name
    role : ``graph`` (an emulator node) or ``tool`` (recorder, player, rerun view)
    publishes, subscribes : maisac topics (an Eve detector also publishes `EVE_OUTPUTS`); the
        volatile ones must be exact: a writer waits for each subscriber named here before its
        node announces ready (tests/ros/test_replay_eve.py checks them against a live graph)
    consumer : reports a CpiStatus per CPI (bs_tx's lockstep and flow control wait for it)
    ready : bs_tx waits for its /maisac/ready before CPI 0
    completes : the run is done when every such node has exited 0
    per_detector : one instance per Eve detector, named ``eve_<detector>``
    optional : the launchers may leave it out (``monitor: false``)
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

    @property
    def module(self) -> str:
        return f'maisac_ros.nodes.{self.name}'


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
    ),
    NodeSpec(
        'bs_tx',
        'graph',
        publishes=(topics.PROBING_REFERENCE, topics.DL_REFERENCE, topics.PULSE, topics.MA_STATE, *_EVERY_NODE),
        subscribes=(topics.DESIGN, topics.CPI_STATUS, topics.READY, topics.ACTIVITY),
        completes=True,
    ),
    NodeSpec(
        'channel',
        'graph',
        publishes=(topics.OBS_BS, topics.OBS_EVE, topics.OBS_UE, *_EVERY_NODE),
        subscribes=(topics.PULSE, topics.PROBING_REFERENCE),
        consumer=True,
        ready=True,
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
    ),
    NodeSpec(
        'monitor',
        'graph',
        publishes=_EVERY_NODE,
        subscribes=(topics.BS_DETECTION, topics.LINK_REPORT, topics.CPI_STATUS, topics.ACTIVITY),
        ready=True,
        completes=True,
        optional=True,
    ),
)

#: Nodes beside the graph: they record, replay or show it.
TOOL_NODES: tuple[NodeSpec, ...] = (
    NodeSpec('recorder', 'tool', publishes=(topics.READY,)),
    NodeSpec('player', 'tool'),
    NodeSpec('rerun_viz', 'tool'),
)

NODES: tuple[NodeSpec, ...] = GRAPH_NODES + TOOL_NODES


def node_spec(name: str) -> NodeSpec:
    """The NodeSpec of a console script / module name."""
    for spec in NODES:
        if spec.name == name:
            return spec
    raise KeyError(name)


def console_scripts() -> list[str]:
    """``name = module:main`` entry points: every node, for ``ros2 run maisac_ros <name>``."""
    return [f'{spec.name} = {spec.module}:main' for spec in NODES]


def known_topics(detectors: Sequence[str] | None = None) -> dict[str, tuple[str, str]]:
    """{topic: (msg_type, QoS class)}: `TOPICS` plus each detector's ``/maisac/eve/<label>/...``
    for both Eves (labels ``<name>`` and ``<name>_direct``, `topics.eve_label`; default: every
    registered detector). A name that is already a ``_direct`` label stands for itself."""
    if detectors is None:
        from maisac_ros.detectors.registry import available_detectors

        detectors = sorted(available_detectors())
    out = {name: (t.msg_type, t.qos) for name, t in TOPICS.items()}
    for name in detectors:
        labels = [name] if topics.split_eve_label(name)[1] else [name, topics.eve_label(name, 'direct')]
        for label in labels:
            for leaf, t in EVE_OUTPUTS.items():
                out[f'{topics.eve_namespace(label)}/{leaf}'] = (t.msg_type, t.qos)
    return out
