"""Named QoS profiles of the project — every publisher and subscriber uses one of these.

Publishers and subscribers of one topic must use the same constant: a reliable subscriber does
not match a best-effort publisher, and a transient-local subscriber gets no latched sample from a
volatile publisher.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

#: Per-pulse streams (pulses, antenna states, observations) and the per-CPI DL reference, whose
#: every sample is needed too. Reliable, because a lost pulse corrupts the whole CPI's DD map;
#: KEEP_LAST 1024 ≥ pulses per CPI times a few CPIs (paper: L = 16, so 64 CPIs; still several
#: CPIs for L up to a few hundred), so a subscriber that falls behind during a full-speed burst
#: keeps every pulse (RECIPES: depth 100 lost ~30 of 140 messages played at full speed).
PULSE_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1024,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
    liveliness=QoSLivelinessPolicy.AUTOMATIC,
)

#: The current design and the probing reference. Transient-local depth 1, latched: a node that
#: starts (or restarts) after the design was published still receives the one in force.
DESIGN_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    liveliness=QoSLivelinessPolicy.AUTOMATIC,
)

#: Reader side of DESIGN_QOS (the nodes' subscriptions to the design and the probing reference):
#: its policies, a deeper queue. A depth-1 reader keeps one sample over *all* writers: with a
#: second run on the domain (or a replay beside a graph) another run's latched sample could
#: overwrite this run's before the node took it (seen: a reference lost that way), and within one
#: run two designs in quick succession would coalesce. Late joiners still get each writer's last
#: sample (the writers keep depth 1).
LATCHED_READER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=64,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    liveliness=QoSLivelinessPolicy.AUTOMATIC,
)

#: Per-CPI reports (DD maps, detections, link reports, CPI status). One message per CPI per
#: producer; reliable depth 100 covers a long burst of CPIs without loss for evaluation.
REPORT_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
    liveliness=QoSLivelinessPolicy.AUTOMATIC,
)


#: /maisac/ready: every node publishes one latched message; a reader must keep one per node, so
#: its depth covers every node of a graph (a depth-1 reader would keep only the latest writer's).
READY_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)

#: Reader side of a collector of per-CPI reports (monitor, tests, benchmarks): REPORT_QOS's
#: policies (compatible with its writers) but a deep queue, so that a burst of CPIs in free mode
#: (5+ reports per CPI) is queued rather than overwritten while the collector catches up.
COLLECTOR_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=100_000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)

#: Writer side of the per-CPI reports (CpiStatus, DDMap, Detection, LinkReport) in the nodes:
#: REPORT_QOS's policies with a deeper history. A consumer that falls behind in free mode closes
#: many CPIs at once (timeouts); a reliable writer keeps only ``depth`` samples for repair, so
#: with depth 100 a burst lost reports on the way (seen: 626 of 800 statuses arrived).
REPORT_WRITER_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)


#: /maisac/activity, the heartbeats of long computations (`maisac_ros.ros.activity`). Best effort:
#: a lost beat is replaced by the next one half a second later, so nobody needs a repair, a writer
#: never waits for a slow reader, and nothing of it enters the ready handshake.
HEARTBEAT_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=QoSReliabilityPolicy.BEST_EFFORT,
    durability=QoSDurabilityPolicy.VOLATILE,
)


def _duration_dict(duration: Duration) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """One entry of rosbag2's ``offered_qos_profiles`` channel metadata (format version ≥ 9).

    Policies are the rmw short names (``keep_last``, ``reliable``, ``transient_local``, ...),
    durations ``{sec, nsec}``; dump a list of these as YAML for the MCAP channel metadata.
    """
    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


#: The QoS class of each topic of the graph (`maisac_ros.ros.graph.TOPICS`).
QOS_CLASSES = {'design': DESIGN_QOS, 'pulse': PULSE_QOS, 'report': REPORT_QOS, 'heartbeat': HEARTBEAT_QOS}

#: Subscriber history depth for every recorded topic: ≥ the deepest publisher (PULSE_QOS).
RECORD_DEPTH = max(PULSE_QOS.depth, 1024)


def subscription_qos(
    offered: Sequence[QoSProfile] | None, base: QoSProfile | None, keep_all: bool = False
) -> QoSProfile:
    """rosbag2's adaptive rule: reliable / transient-local only if every publisher offers it.

    History KEEP_LAST `RECORD_DEPTH` (default), or KEEP_ALL: then a burst longer than the
    publisher's history is buffered by the reader instead of overwritten, but once the reader's
    resource limits are reached it stops acknowledging, and a reliable KEEP_LAST publisher's
    ``publish()`` blocks and fails ("cannot publish data", seen in bench_record): a recorder must
    not do that to the graph, so KEEP_ALL is opt-in.
    """
    if offered:
        reliable = all(q.reliability == QoSReliabilityPolicy.RELIABLE for q in offered)
        durable = all(q.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    else:
        reliable = base is None or base.reliability == QoSReliabilityPolicy.RELIABLE
        durable = base is not None and base.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_ALL if keep_all else QoSHistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=QoSReliabilityPolicy.RELIABLE if reliable else QoSReliabilityPolicy.BEST_EFFORT,
        durability=(QoSDurabilityPolicy.TRANSIENT_LOCAL if durable else QoSDurabilityPolicy.VOLATILE),
    )
