"""The graph's QoS profiles as data (no rclpy): which history, depth, reliability and durability
each side of each topic uses. `maisac_ros.ros.qos` builds rclpy's ``QoSProfile`` from these;
the table of topics (`maisac_ros.graph.description.TOPICS`) names one per side of a topic.

Publishers and subscribers of one topic must be compatible: a reliable subscriber does not
match a best-effort publisher, and a transient-local subscriber gets no latched sample from a
volatile publisher. The reader sides below keep their writers' policies and differ only in depth.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    'COLLECTOR',
    'DESIGN',
    'HEARTBEAT',
    'LATCHED_READER',
    'PULSE',
    'READY',
    'RECORD_DEPTH',
    'REPORT',
    'REPORT_WRITER',
    'QosSpec',
]


@dataclass(frozen=True)
class QosSpec:
    """One QoS profile. history: ``keep_last`` | ``keep_all``; reliability: ``reliable`` |
    ``best_effort``; durability: ``volatile`` | ``transient_local``; liveliness: ``automatic`` |
    ``system_default`` (rmw's short names, as a bag's ``offered_qos_profiles`` write them)."""

    depth: int
    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    liveliness: str = 'system_default'

    @property
    def reliable(self) -> bool:
        return self.reliability == 'reliable'

    @property
    def latched(self) -> bool:
        """Transient-local: a reader that joins late still gets the last ``depth`` samples."""
        return self.durability == 'transient_local'


#: Per-pulse streams (pulses, antenna states, observations) and the per-CPI DL reference, whose
#: every sample is needed too. Reliable, because a lost pulse corrupts the whole CPI's DD map;
#: KEEP_LAST 1024 ≥ pulses per CPI times a few CPIs (paper: L = 16, so 64 CPIs; still several
#: CPIs for L up to a few hundred), so a subscriber that falls behind during a full-speed burst
#: keeps every pulse (RECIPES: depth 100 lost ~30 of 140 messages played at full speed).
PULSE = QosSpec(1024, liveliness='automatic')

#: The current design and the probing reference. Transient-local depth 1, latched: a node that
#: starts (or restarts) after the design was published still receives the one in force.
DESIGN = QosSpec(1, durability='transient_local', liveliness='automatic')

#: Reader side of DESIGN (the nodes' subscriptions to the design and the probing reference): its
#: policies, a deeper queue. A depth-1 reader keeps one sample over *all* writers: with a second
#: run on the domain (or a replay beside a graph) another run's latched sample could overwrite
#: this run's before the node took it (seen: a reference lost that way), and within one run two
#: designs in quick succession would coalesce. Late joiners still get each writer's last sample
#: (the writers keep depth 1).
LATCHED_READER = QosSpec(64, durability='transient_local', liveliness='automatic')

#: Per-CPI reports (DD maps, detections, link reports, CPI status): one message per CPI per
#: producer; a reader's depth 100 covers a long burst of CPIs without loss for evaluation.
REPORT = QosSpec(100, liveliness='automatic')

#: Writer side of the per-CPI reports in the nodes: REPORT's policies with a deeper history. A
#: consumer that falls behind in free mode closes many CPIs at once (timeouts); a reliable writer
#: keeps only ``depth`` samples for repair, so with depth 100 a burst lost reports on the way
#: (seen: 626 of 800 statuses arrived).
REPORT_WRITER = QosSpec(5000)

#: Reader side of a collector of per-CPI reports (monitor, bs_tx's statuses, tests, benchmarks):
#: REPORT's policies (compatible with its writers) but a deep queue, so that a burst of CPIs in
#: free mode (5+ reports per CPI) is queued rather than overwritten while the collector catches up.
COLLECTOR = QosSpec(100_000)

#: /maisac/ready: every node publishes one latched message; a reader must keep one per node, so
#: its depth covers every node of a graph (a depth-1 reader would keep only the latest writer's).
READY = QosSpec(100, durability='transient_local')

#: /maisac/activity, the heartbeats of long computations (`maisac_ros.ros.activity`). Best effort:
#: a lost beat is replaced by the next one half a second later, so nobody needs a repair, a writer
#: never waits for a slow reader, and nothing of it enters the ready handshake.
HEARTBEAT = QosSpec(10, reliability='best_effort')

#: Subscriber history depth for every recorded topic: ≥ the deepest per-pulse publisher (PULSE).
RECORD_DEPTH = max(PULSE.depth, 1024)
