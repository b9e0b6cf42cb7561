"""Two runs on one ROS domain cannot mix (real node processes; storage/runs.py).

The test plays the bs_tx of two runs at once, A and B, with different designs and seeds, for
the same CPI and pulse indices, interleaved pulse by pulse, into a channel, an Eve detector and
a recorder of run A:

* run A's Eve maps equal `simulation.cpi.simulate_cpi` of A's design and seed to 1e-9 (nothing
  of B entered them), and every CPI is complete, with nothing counted malformed or out of order;
* every message of B a node heard was counted, in its CpiStatus (``foreign_messages``, so far)
  and its exit report (the total, per topic) — a malformed pulse of B as B's, a malformed pulse
  of A as malformed;
* the recorder of run A wrote only A's messages and reports B's as foreign.
"""

from __future__ import annotations

import json
import re
import signal
import time

import numpy as np
import pytest
import rclpy
from maisac_msgs.msg import CpiStatus, DDMap, ProbingReference, Pulse
from rclpy.experimental import EventsExecutor
from std_msgs.msg import String

from maisac_ros.config import load_config
from maisac_ros.graph import topics
from maisac_ros.graph.build import GraphOptions, build_graph
from maisac_ros.graph.supervisor import Launcher
from maisac_ros.model.design import initial_design
from maisac_ros.ros import convert
from maisac_ros.ros.qos import COLLECTOR_QOS, DESIGN_QOS, PULSE_QOS, READY_QOS
from maisac_ros.simulation.cpi import simulate_cpi, transmit_cpi
from maisac_ros.storage.reader import read_bag
from maisac_ros.storage.runs import parse_ready
from maisac_ros.wire import messages as codec
from maisac_ros.wire.values import ddmap_arrays

STARTS_NODES = (
    'starts nodes as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)
CONFIG = load_config()
SC = CONFIG.scenario
L = SC.n_pulses
N_CPIS = 2


class _Run:
    """One run the test plays bs_tx for: its design, seed, id and message bytes per CPI."""

    def __init__(self, run_id: str, rho: float, design_seed: int, seed: int) -> None:
        self.run_id, self.seed = run_id, seed
        self.design = initial_design(CONFIG, rho, design_seed)
        self.design_id = f'{run_id}-design'

    def reference(self, k: int) -> ProbingReference:
        return ProbingReference(
            header=convert.header(k * L * SC.pri_s),
            run_id=self.run_id,
            design_id=self.design_id,
            cpi=k,
            code=convert.complex_to_msg(self.design.code),
            sensing_norm=float(np.sqrt(SC.p_sen)),
            pri_s=SC.pri_s,
        )

    def pulses(self, k: int) -> list[bytes]:
        s_dl, x = transmit_cpi(self.design, CONFIG, self.seed, k)
        pulses = np.arange(L)
        return codec.encode_pulses(
            stamps=codec.sim_stamps((k * L + pulses) * SC.pri_s),
            frame_id=codec.FRAME_ID,
            cpi=k,
            pulses=pulses,
            n_pulses=L,
            design_id=self.design_id,
            x=x,
            dl_symbols=s_dl,
            ul_symbols=np.zeros((L, 0), complex),
            tx=self.design.p_tx,
            rx=self.design.p_rx,
            run_id=self.run_id,
        )


def _truncated(data: bytes) -> bytes:
    """A Pulse whose last bytes are lost: malformed, but its run id (after the header) readable."""
    return data[: len(data) - 40]


@pytest.mark.timing_sensitive(reason=STARTS_NODES)
def test_two_runs_interleaved_on_one_domain_do_not_mix(tmp_path, rclpy_context):
    a = _Run('run-A', 0.2, 42, seed=11)
    b = _Run('run-B', 0.3, 7, seed=12)
    bag = tmp_path / 'a.mcap'
    recorded = ['/maisac/pulse', '/maisac/probing_reference', '/maisac/obs/eve', '/maisac/cpi_status']
    specs, params = build_graph(
        GraphOptions(
            detectors=['paper'],
            monitor=False,
            record=bag,
            run_id=a.run_id,
            seed=a.seed,  # the channel's noise stream: simulate_cpi uses one seed for both
            set_params={
                'recorder': {'topics': recorded, 'ready_publishers': [''], 'ready_topics': ['/maisac/pulse']},
                # the rest of the graph is the test's two bs_tx: no wait for bs_sensing, ue_rx, ...
                'channel': {'ready_subscribers': ['']},
                'eve_paper': {'ready_subscribers': ['']},
            },
        )
    )
    specs = [s for s in specs if s.name in ('channel', 'eve_paper', 'recorder')]
    launcher = Launcher(specs, params, tmp_path / 'run')
    node = rclpy.create_node('two_bs_tx', context=rclpy_context)
    executor = EventsExecutor(context=rclpy_context)
    executor.add_node(node)
    statuses: list[CpiStatus] = []
    maps: list[DDMap] = []
    ready: list[tuple[str, str]] = []
    subs = [
        node.create_subscription(CpiStatus, topics.CPI_STATUS, statuses.append, COLLECTOR_QOS),
        node.create_subscription(DDMap, topics.eve_dd_map('paper'), maps.append, COLLECTOR_QOS),
    ]
    node.create_subscription(String, topics.READY, lambda m: ready.append(parse_ready(m.data)), READY_QOS)
    # one publisher per run, as two bs_tx would have: both latched references reach every reader
    ref_pub = {r.run_id: node.create_publisher(ProbingReference, topics.PROBING_REFERENCE, DESIGN_QOS) for r in (a, b)}
    pulse_pub = {r.run_id: node.create_publisher(Pulse, topics.PULSE, PULSE_QOS) for r in (a, b)}

    def spin_until(cond, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            state = launcher.poll()
            assert state != 'failed', launcher.failure
            if cond():
                return
        tails = ''.join(f'\n--- {c.spec.name}:\n' + '\n'.join(c.tail) for c in launcher.children)
        raise AssertionError(f'timed out; statuses {len(statuses)}, maps {len(maps)}, ready {ready}{tails}')

    try:
        launcher.start()
        want = {('channel', a.run_id), ('eve_paper', a.run_id), ('recorder', a.run_id)}
        spin_until(lambda: want <= set(ready) and all(s.get_publisher_count() for s in subs), 90)
        time.sleep(0.5)
        sent_b = 0
        for k in range(N_CPIS):
            for run in (b, a):  # B's reference first: a node that took it would use B's code
                ref_pub[run.run_id].publish(run.reference(k))
            sent_b += 1
            pa, pb = a.pulses(k), b.pulses(k)
            for l in range(L):
                if k == 0 and l == 4:
                    pulse_pub[b.run_id].publish(_truncated(pb[l]))  # B's, malformed: still B's
                    pulse_pub[a.run_id].publish(_truncated(pa[l]))  # A's, malformed: counted as such
                    sent_b += 1
                pulse_pub[b.run_id].publish(pb[l])
                pulse_pub[a.run_id].publish(pa[l])
                sent_b += 1
            executor.spin_once(timeout_sec=0.01)
        spin_until(lambda: len(maps) >= N_CPIS and len(statuses) >= 2 * N_CPIS, 60)
        time.sleep(0.5)
        assert all(c.proc.poll() is None for c in launcher.children), 'a node died'
        recorder = next(c for c in launcher.children if c.spec.name == 'recorder')
        recorder.proc.send_signal(signal.SIGINT)  # finalises the bag and writes the report
        recorder.proc.wait(15)
    finally:
        launcher.stop()
        executor.shutdown()
        node.destroy_node()

    by_node: dict[str, dict[int, CpiStatus]] = {}
    for s in statuses:
        by_node.setdefault(s.node.lstrip('/'), {})[s.cpi] = s
    ch, eve = by_node['channel'], by_node['eve_paper']
    for k in range(N_CPIS):
        assert ch[k].run_id == eve[k].run_id == a.run_id
        assert (ch[k].pulses_received, ch[k].complete, ch[k].pulses_out_of_order) == (L, True, 0)
        assert ch[k].pulses_dropped_malformed == (1 if k == 0 else 0)  # A's own malformed pulse only
        assert (eve[k].pulses_received, eve[k].complete, eve[k].pulses_dropped_malformed) == (L, True, 0)
    # every one of B's messages was counted: the statuses say how many so far (B's writers are
    # not ordered with A's, so the last status may come before B's last pulse), the node's exit
    # report the total. B's pulses (reliable, deep queue) all reach the channel, the malformed one
    # too; of B's latched references (depth 1) a reader may see only the latest.
    assert ch[N_CPIS - 1].foreign_messages <= sent_b and eve[N_CPIS - 1].foreign_messages <= N_CPIS
    pulses_b = sent_b - N_CPIS
    found = {}
    for name in ('channel', 'eve_paper'):
        log = (tmp_path / 'run' / f'{name}.log').read_text()
        m = re.search(r"run 'run-A': dropped (\d+) messages of other runs \(run-B (\d+)\); by topic: (.*)", log)
        assert m is not None, log
        found[name] = dict(t.rsplit(' ', 1) for t in m.group(3).split(', '))
        assert m.group(1) == m.group(2)
    assert int(found['channel']['/maisac/pulse']) == pulses_b
    assert 1 <= int(found['channel']['/maisac/probing_reference']) <= N_CPIS
    assert set(found['eve_paper']) == {'/maisac/probing_reference'}  # the channel sent B nothing
    assert 1 <= int(found['eve_paper']['/maisac/probing_reference']) <= N_CPIS
    # run A's maps are run A's alone: equal to the core for A's design and seed
    for m in maps:
        assert m.run_id == a.run_id and m.design_id == a.design_id
        ref = simulate_cpi(a.design, CONFIG, SC.eve_grid_m[0], a.seed, m.cpi)
        np.testing.assert_allclose(ddmap_arrays(m).power, ref.eve_map[0], rtol=1e-9, atol=0)
    # the recorder of run A: only A's messages in the bag, B's counted per topic
    # (read raw: the bag holds A's truncated pulse, which no decoder reads)
    runs_in_bag = {codec.run_id_reader(m.msg_type)(m.data) for m in read_bag(bag) if m.msg_type.startswith('maisac')}
    assert runs_in_bag == {a.run_id.encode()}
    report = json.loads((tmp_path / 'a.mcap.report.json').read_text())
    assert report['run_id'] == a.run_id
    assert report['topics']['/maisac/pulse']['foreign'] == N_CPIS * L + 1
    assert report['topics']['/maisac/pulse']['written'] == N_CPIS * L + 1  # A's malformed pulse is A's
    assert 1 <= report['topics']['/maisac/probing_reference']['foreign'] <= N_CPIS
    assert report['foreign'] == N_CPIS * L + 1 + report['topics']['/maisac/probing_reference']['foreign']
