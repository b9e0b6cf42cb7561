"""The emulator's nodes as real processes (launcher, test-unique ROS_DOMAIN_ID, loopback only).

* lockstep with a fixed design: every pulse arrives; Eve's DD maps and decisions (two
  detectors, and the paper rule of the reference-channel Eve), the BS map/detection and the UE
  SINRs (estimate, se, per-pulse minimum, floor; a static and a moving design) equal
  `simulation.cpi.simulate_cpi` (1e-9) with the matching `sensing.eve_reference`;
* the optimizer's design arrives before CPI 0 and every later one satisfies the constraints;
* free mode at full speed reports its lost pulses (per CPI, per consumer) and never passes an
  incomplete CPI off as complete;
* malformed pulses/observations (wrong length, NaN, wrong shape) are counted and dropped, the
  nodes stay alive;
* invalid parameters are refused (exit 2 with one line; set-parameter rejected).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from maisac_msgs.msg import (
    CpiStatus,
    DDMap,
    Detection,
    DlReference,
    LinkReport,
    MAState,
    Observation,
    ProbingReference,
    Pulse,
)
from maisac_msgs.msg import Design as DesignMsg
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.detectors.registry import make_detector
from maisac_ros.graph import topics
from maisac_ros.graph.build import GraphOptions, build_graph
from maisac_ros.graph.supervisor import Launcher
from maisac_ros.model.design import design_report, initial_design, matched_beamformer
from maisac_ros.model.geometry import feasible, regions_for
from maisac_ros.model.scene import SceneMotion
from maisac_ros.resources import project_root
from maisac_ros.ros import convert
from maisac_ros.ros.qos import COLLECTOR_QOS, DESIGN_QOS, PULSE_QOS, READY_QOS
from maisac_ros.simulation.cpi import cpi_world, simulate_cpi, transmit_cpi
from maisac_ros.simulation.dl_sinr import dl_stream_gains, measured_dl_sinr
from maisac_ros.storage.design_file import save_design
from maisac_ros.storage.runs import parse_ready
from maisac_ros.wire import messages as wire
from maisac_ros.wire.values import ddmap_arrays, design_from_msg
from maisac_ros.yamlio import load_yaml

#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


CONFIG = load_config()
SC = CONFIG.scenario
L = SC.n_pulses
PROBE = 'test_probe'
#: every published design, in order (transient-local like DESIGN_QOS, deep enough to keep them all)
DESIGN_LOG_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)


@pytest.fixture(scope='module')
def fixed_design(tmp_path_factory):
    """A feasible design (B1 at rho = 0.2) in a file, for runs that must not depend on the AO."""
    design = initial_design(CONFIG, 0.2, 42)
    assert design.metrics['feasible']
    path = tmp_path_factory.mktemp('design') / 'b1_rho0.2.npz'
    save_design(path, design)
    return design, path


class Probe:
    """The test's own node: collects the graph's outputs; announces itself on /maisac/ready."""

    def __init__(self, context, detectors=('paper',), pulses: bool = False, world_states: bool = False):
        self.node = rclpy.create_node(PROBE, context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.got: dict[str, list] = {
            k: [] for k in ('status', 'bs_map', 'bs_det', 'link', 'design', 'pulse', 'ready', 'world_state')
        }
        n = self.node
        subs = []
        for d in detectors:
            self.got[f'map/{d}'], self.got[f'det/{d}'] = [], []
            subs.append(n.create_subscription(DDMap, topics.eve_dd_map(d), self.got[f'map/{d}'].append, COLLECTOR_QOS))
            subs.append(
                n.create_subscription(Detection, topics.eve_detection(d), self.got[f'det/{d}'].append, COLLECTOR_QOS)
            )
        subs.append(n.create_subscription(CpiStatus, topics.CPI_STATUS, self.got['status'].append, COLLECTOR_QOS))
        subs.append(n.create_subscription(DDMap, topics.BS_DD_MAP, self.got['bs_map'].append, COLLECTOR_QOS))
        subs.append(n.create_subscription(Detection, topics.BS_DETECTION, self.got['bs_det'].append, COLLECTOR_QOS))
        subs.append(n.create_subscription(LinkReport, topics.LINK_REPORT, self.got['link'].append, COLLECTOR_QOS))
        n.create_subscription(
            DesignMsg, topics.DESIGN, lambda m: self.got['design'].append((time.monotonic(), m)), DESIGN_LOG_QOS
        )
        n.create_subscription(  # node names ('/channel'), without the run id of the announcement
            String, topics.READY, lambda m: self.got['ready'].append('/' + parse_ready(m.data)[0]), READY_QOS
        )
        if pulses:
            subs.append(
                n.create_subscription(
                    Pulse,
                    topics.PULSE,
                    lambda b: self.got['pulse'].append(
                        (
                            time.monotonic(),
                            wire.decode_pulse(b, n_pulses=L, n_tx=SC.n_tx, n_rx=SC.n_rx, k_dl=SC.k_dl, k_ul=SC.k_ul),
                        )
                    ),
                    COLLECTOR_QOS,
                    raw=True,
                )
            )
        if world_states:  # the world's antenna positions (a world that moves them: the channel publishes)
            subs.append(
                n.create_subscription(MAState, topics.WORLD_MA_STATE, self.got['world_state'].append, COLLECTOR_QOS)
            )
        self.subs = subs
        self.ready_pub = n.create_publisher(String, topics.READY, READY_QOS)
        self.announced = False

    def spin(self, until, timeout_s: float, launcher: Launcher | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if not self.announced and all(s.get_publisher_count() > 0 for s in self.subs):
                self.ready_pub.publish(String(data='/' + PROBE))
                self.announced = True
            if launcher is not None:
                state = launcher.poll()
                assert state != 'failed', launcher.failure + _tails(launcher)
            if until():
                return
        per_node: dict[str, int] = {}
        for st in self.got['status']:
            per_node[st.node] = per_node.get(st.node, 0) + 1
        raise AssertionError(
            f'timed out after {timeout_s} s; got '
            + str({k: len(v) for k, v in self.got.items()})
            + f'; statuses per node {per_node}'
            + (_tails(launcher) if launcher else '')
        )

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def statuses(self) -> dict[str, dict[int, CpiStatus]]:
        out: dict[str, dict[int, CpiStatus]] = {}
        for s in self.got['status']:
            per = out.setdefault(s.node.lstrip('/'), {})
            assert s.cpi not in per, f'{s.node} reported CPI {s.cpi} twice'
            per[s.cpi] = s
        return out

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _tails(launcher: Launcher) -> str:
    return ''.join(f'\n--- {c.spec.name}:\n' + '\n'.join(c.tail) for c in launcher.children)


def _graph(tmp_path, **kw) -> tuple[Launcher, dict]:
    set_params = kw.pop('set_params', {})
    opts = GraphOptions(monitor=False, extra_ready=[PROBE], set_params=set_params, **kw)
    specs, params = build_graph(opts)
    return Launcher(specs, params, tmp_path / 'run'), params


# ---------------------------------------------------------------------------------------- tests
@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_lockstep_graph_equals_core(tmp_path, rclpy_context, fixed_design):
    design, path = fixed_design
    # paper_direct: the paper rule on the reference-channel Eve's maps (docs/model.md §9)
    n_cpis, seed, eve_index, detectors = 4, 7, 5, ['paper', 'ca_cfar', 'paper_direct']
    probe = Probe(rclpy_context, detectors, pulses=True)
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        seed=seed,
        detectors=detectors,
        set_params={
            'optimizer': {'design_file': str(path), 'reoptimize': False},
            'channel': {'eve_grid_index': eve_index},
        },
    )
    consumers = ['channel', 'eve_paper', 'eve_ca_cfar', 'eve_paper_direct', 'bs_sensing', 'ue_rx']
    try:
        launcher.start()
        probe.spin(
            lambda: (
                all(
                    len(probe.got[k]) >= n_cpis
                    for k in (
                        'map/paper',
                        'det/paper',
                        'map/ca_cfar',
                        'det/ca_cfar',
                        'map/paper_direct',
                        'det/paper_direct',
                        'bs_map',
                        'bs_det',
                        'link',
                    )
                )
                and len(probe.got['status']) >= n_cpis * len(consumers)
            ),
            60,
            launcher,
        )
        probe.spin(lambda: launcher.poll() == 'done', 20, launcher)  # bs_tx exits 0 after the last CPI
    finally:
        launcher.stop()
        probe.close()
    # every pulse arrived, everywhere
    pulses = [p for _, p in probe.got['pulse']]
    assert sorted((p.cpi, p.pulse) for p in pulses) == [(k, l) for k in range(n_cpis) for l in range(L)]
    statuses = probe.statuses()
    assert sorted(statuses) == sorted(consumers)
    for node, per in statuses.items():
        assert sorted(per) == list(range(n_cpis)), node
        for s in per.values():
            assert (s.pulses_received, s.pulses_expected, s.complete) == (L, L, True), (node, s)
            assert s.pulses_dropped_malformed == 0 and s.pulses_out_of_order == 0
    # the core's CPI for the same design, seed and Eve position
    eve_m = SC.eve_grid_m[eve_index]
    direct = load_config(overrides={'sensing.eve_reference': 'direct'})
    dets = {
        'paper': (None, CONFIG),
        'ca_cfar': (make_detector('ca_cfar', CONFIG), CONFIG),
        'paper_direct': (None, direct),
    }
    n_f = SC.doppler_bins_hz.size
    code_maps = {m.cpi: m for m in probe.got['map/paper']}
    for name, (det, config) in dets.items():
        maps = {m.cpi: m for m in probe.got[f'map/{name}']}
        decisions = {d.cpi: d for d in probe.got[f'det/{name}']}
        for k in range(n_cpis):
            ref = simulate_cpi(design, config, eve_m, seed, k, eve_detector=det)
            got = ddmap_arrays(maps[k], (SC.delay_bins.size, n_f))
            np.testing.assert_allclose(got.power, ref.eve_map[0], rtol=1e-9, atol=0, err_msg=f'{name} CPI {k}')
            assert maps[k].complete and maps[k].pulses_used == L and maps[k].observer_index == eve_index
            assert maps[k].reference == decisions[k].reference == config.sensing.eve_reference
            if name == 'paper_direct':  # her own map, not the code-aware Eve's
                assert not np.allclose(got.power, ddmap_arrays(code_maps[k]).power)
            d = decisions[k]
            assert d.outcome == OUTCOMES[int(ref.eve.outcome[0])], (name, k)
            cell = int(ref.eve.cell[0])
            assert (d.delay_index * n_f + d.doppler_index if d.delay_index >= 0 else -1) == cell
            assert list(d.detected_cells) == np.argwhere(ref.eve.detected[0]).ravel().tolist()
            np.testing.assert_allclose(d.threshold, ref.eve.threshold[0], rtol=1e-9)
            if name == 'paper':
                bs_map = {m.cpi: m for m in probe.got['bs_map']}[k]
                np.testing.assert_allclose(ddmap_arrays(bs_map).power, ref.bs_map, rtol=1e-9, atol=0)
                bs = {m.cpi: m for m in probe.got['bs_det']}[k]
                assert (bs.outcome == 'true') == ref.bs_detected
                np.testing.assert_allclose(bs.threshold, ref.bs_threshold, rtol=1e-9)
                assert_link_equals_core({m.cpi: m for m in probe.got['link']}[k], ref, design)


def assert_link_equals_core(link, ref, design) -> None:
    """ue_rx's LinkReport of a CPI equals `simulate_cpi`'s estimate (1e-9) and the design's closed form."""
    assert link.complete
    np.testing.assert_allclose(link.sinr_dl_measured, ref.sinr_dl_measured, rtol=1e-9)
    np.testing.assert_allclose(link.sinr_dl_measured_se, ref.sinr_dl_measured_se, rtol=1e-9)
    np.testing.assert_allclose(link.sinr_dl_min_pulse, ref.sinr_dl_min_pulse, rtol=1e-9)
    np.testing.assert_allclose(link.floor_dl_measured_w, ref.dl_floor_w, rtol=1e-9)
    np.testing.assert_allclose(link.sinr_dl_design, np.min(design.metrics['sinr_dl'], axis=0), rtol=1e-9)
    np.testing.assert_allclose(link.sinr_dl_design_mean, np.mean(design.metrics['sinr_dl'], axis=0), rtol=1e-9)


def moving_design(config, rho=0.2, seed=42, step_m=0.7e-3):
    """B1's layout with the Tx antennas on a seeded random walk (every step inside C_t, d_min kept) and
    W matched to its mean DL channels: a trajectory, so the trajectory-aware BS differs from the matched one."""
    d = initial_design(config, rho, seed)
    regions = regions_for(rho, config.geometry)
    rng = np.random.default_rng(seed)
    p_tx = d.p_tx.copy()
    for l in range(1, L):
        p_tx[l] = p_tx[l - 1]
        for n in range(SC.n_tx):
            trial = p_tx.copy()
            trial[l, n, :2] += rng.uniform(-step_m, step_m, 2)
            if feasible(trial[: l + 1], d.p_rx[: l + 1], regions, config.geometry):
                p_tx = trial
    moving = replace(d, p_tx=p_tx, w=matched_beamformer(p_tx, config))
    return moving.with_metrics(design_report(moving, config))


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_lockstep_graph_equals_core_with_the_aware_bs_receiver(tmp_path, rclpy_context):
    """``sensing.bs_receiver: aware`` for every node: bs_sensing takes each design's Tx trajectory
    from /maisac/design and its BS map and detection equal `simulate_cpi`'s (1e-9); Eve's too, and
    ue_rx's link reports of this moving design."""
    aware = load_config(overrides={'sensing.bs_receiver': 'aware'})
    design = moving_design(aware)
    path = save_design(tmp_path / 'moving.npz', design)
    n_cpis, seed, eve_index = 3, 11, 2
    probe = Probe(rclpy_context, ['paper'])
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        seed=seed,
        detectors=['paper'],
        config_overrides='{sensing.bs_receiver: aware}',
        set_params={
            # its SINR_BS is below Gamma_BS: irrelevant here, the graph must reproduce the core either way
            'optimizer': {'design_file': str(path), 'reoptimize': False, 'require_feasible': False},
            'channel': {'eve_grid_index': eve_index},
        },
    )
    try:
        launcher.start()
        probe.spin(
            lambda: all(len(probe.got[k]) >= n_cpis for k in ('map/paper', 'det/paper', 'bs_map', 'bs_det', 'link')),
            60,
            launcher,
        )
        probe.spin(lambda: launcher.poll() == 'done', 20, launcher)
    finally:
        launcher.stop()
        probe.close()
    eve_m = SC.eve_grid_m[eve_index]
    matched = load_config()
    bs_maps = {m.cpi: m for m in probe.got['bs_map']}
    bs_dets = {m.cpi: m for m in probe.got['bs_det']}
    eve_maps = {m.cpi: m for m in probe.got['map/paper']}
    links = {m.cpi: m for m in probe.got['link']}
    for k in range(n_cpis):
        ref = simulate_cpi(design, aware, eve_m, seed, k)
        assert_link_equals_core(links[k], ref, design)
        got = ddmap_arrays(bs_maps[k]).power
        np.testing.assert_allclose(got, ref.bs_map, rtol=1e-9, atol=0)
        assert bs_maps[k].complete and bs_maps[k].pulses_used == L
        assert bs_maps[k].reference == bs_dets[k].reference == 'aware'
        assert (bs_dets[k].outcome == 'true') == ref.bs_detected
        np.testing.assert_allclose(bs_dets[k].threshold, ref.bs_threshold, rtol=1e-9)
        np.testing.assert_allclose(ddmap_arrays(eve_maps[k]).power, ref.eve_map[0], rtol=1e-9, atol=0)
        # the test has power: the matched receiver's map of the same CPI is another map
        assert not np.allclose(got, simulate_cpi(design, matched, eve_m, seed, k).bs_map, rtol=1e-3)


#: A world far from the design's (docs/model.md §11): every kind of draw the channel makes.
WORLD = (
    '{world: {position_jitter_m: 0.001, position_bias_m: 0.0005, csi_error: 0.2, rician_k_db: 6, swerling: 2,'
    ' eve_cfo_hz: 150.0, eve_phase_noise_rad: 0.1, target_offset_m: [0.2, -0.1, 0.0], rho_si: 0.003,'
    ' clutter: [{position_m: [10.0, -3.0, 0.0], reflectivity: 0.5},'
    ' {position_m: [6.0, 3.5, 0.0], reflectivity: [0.1, 0.3]}]}}'
)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_lockstep_graph_equals_core_in_an_impaired_world(tmp_path, rclpy_context):
    """The channel node reads the world from the same config: with jitter, bias, CSI error, Rician
    links, Swerling 2, clutter, a target offset, the world's rho_SI and Eve's CFO and phase noise
    on, every node's maps and decisions equal `simulate_cpi`'s (1e-9) - the code Eve's, the
    reference-channel Eve's (her direct path through the world's jittered Tx array) and the BS's;
    and the world's antenna positions it publishes per pulse are the world's of `cpi_world` (1e-12)."""
    world = load_config(overrides=load_yaml(WORLD))
    assert len(world.world.impairments) >= 10 and world.sha256 == CONFIG.sha256
    design = moving_design(CONFIG)
    path = save_design(tmp_path / 'moving.npz', design)
    n_cpis, seed, eve_index, detectors = 3, 5, 9, ['paper', 'paper_direct']
    probe = Probe(rclpy_context, detectors, world_states=True)
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        seed=seed,
        detectors=detectors,
        config_overrides=WORLD,
        set_params={
            'optimizer': {'design_file': str(path), 'reoptimize': False, 'require_feasible': False},
            'channel': {'eve_grid_index': eve_index},
        },
    )
    try:
        launcher.start()
        probe.spin(
            lambda: (
                all(
                    len(probe.got[k]) >= n_cpis
                    for k in ('map/paper', 'det/paper', 'map/paper_direct', 'bs_map', 'bs_det')
                )
                and len(probe.got['world_state']) >= n_cpis * L
            ),
            60,
            launcher,
        )
        probe.spin(lambda: launcher.poll() == 'done', 20, launcher)
    finally:
        launcher.stop()
        probe.close()
    eve_m = SC.eve_grid_m[eve_index]
    direct = load_config(overrides={**load_yaml(WORLD), 'sensing.eve_reference': 'direct'})
    bs_maps = {m.cpi: m for m in probe.got['bs_map']}
    bs_dets = {m.cpi: m for m in probe.got['bs_det']}
    for name, config in (('paper', world), ('paper_direct', direct)):
        maps = {m.cpi: m for m in probe.got[f'map/{name}']}
        decisions = {d.cpi: d for d in probe.got[f'det/{name}']}
        for k in range(n_cpis):
            ref = simulate_cpi(design, config, eve_m, seed, k)
            got = ddmap_arrays(maps[k]).power
            np.testing.assert_allclose(got, ref.eve_map[0], rtol=1e-9, atol=0, err_msg=f'{name} CPI {k}')
            assert decisions[k].outcome == OUTCOMES[int(ref.eve.outcome[0])], (name, k)
            # the test has power: the ideal world's map of the same CPI is another map
            ideal = simulate_cpi(design, load_config(overrides={'sensing.eve_reference': config.sensing.eve_reference}),
                                 eve_m, seed, k)  # fmt: skip
            assert not np.allclose(got, ideal.eve_map[0], rtol=1e-3)
            if name == 'paper':
                bs = ddmap_arrays(bs_maps[k]).power
                np.testing.assert_allclose(bs, ref.bs_map, rtol=1e-9, atol=0)
                assert (bs_dets[k].outcome == 'true') == ref.bs_detected
                np.testing.assert_allclose(bs_dets[k].threshold, ref.bs_threshold, rtol=1e-9)
                assert not np.allclose(bs, ideal.bs_map, rtol=1e-3)
    states = {(m.cpi, m.pulse): m for m in probe.got['world_state']}
    assert sorted(states) == [(k, l) for k in range(n_cpis) for l in range(L)]
    for k in range(n_cpis):
        real = cpi_world(design.p_tx, design.p_rx, world, eve_m[None], seed, k)
        for l in range(L):
            m = states[(k, l)]
            np.testing.assert_allclose(np.reshape(m.tx_positions_m, (-1, 3)), real.p_tx[0, l], rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.reshape(m.rx_positions_m, (-1, 3)), real.p_rx[0, l], rtol=0, atol=1e-12)
            assert m.design_id == probe.got['design'][-1][1].design_id
        assert np.abs(real.p_tx[0] - design.p_tx).max() > 1e-4  # the world's, not the design's
    log = (tmp_path / 'run').rglob('channel*')
    text = ''.join(p.read_text(errors='replace') for p in log if p.is_file())
    assert 'world: ' in text and 'position_jitter_m=0.001' in text, text[-2000:]
    assert 'world positions breaking the constraints' in text


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_optimizer_design_before_cpi0_and_feasible(tmp_path, rclpy_context):
    """Warm-started designs every CPI (lockstep): design k arrives before CPI k and is feasible."""
    n_cpis = 3
    probe = Probe(rclpy_context, ['paper'], pulses=True)
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        detectors=['paper'],
        set_params={'optimizer': {'initial_budget': 'init', 'rho': 0.2, 'reoptimize': True}},
    )
    try:
        launcher.start()
        probe.spin(lambda: len(probe.got['pulse']) >= n_cpis * L and len(probe.got['design']) >= n_cpis, 90, launcher)
    finally:
        launcher.stop()
        probe.close()
    designs = {m.valid_from_cpi: (t, m) for t, m in probe.got['design']}
    first_pulse = {}
    for t, p in probe.got['pulse']:
        first_pulse.setdefault(p.cpi, t)
        assert p.design_id == designs[p.cpi][1].design_id, f'CPI {p.cpi} sent with another design'
    assert designs[0][0] < first_pulse[0], 'design 0 must arrive before CPI 0'
    for k in range(n_cpis):
        t, msg = designs[k]
        assert msg.feasible and not list(msg.violations), (k, list(msg.violations))
        report = design_report(design_from_msg(msg, CONFIG), CONFIG)  # checked independently here
        assert report['feasible'], (k, {c: v for c, v in report['violations'].items() if v})
        if k:
            assert t < first_pulse[k]
    assert designs[0][1].scheme == 'b1' and designs[1][1].scheme == 'proposed'


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_gradient_optimizer_replans_every_cpi_feasibly(tmp_path, rclpy_context):
    """optimizer.method: gradient in the node: a full gradient design, then a warm replan per CPI
    (lockstep) while the target and the users move; every published design is feasible."""
    n_cpis = 4
    probe = Probe(rclpy_context, ['paper'], pulses=True)
    motion = {'target_velocity_mps': [0.0, 2.0, 0.0], 'dl_users_velocity_mps': [0.5, 0.0, 0.0]}
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        detectors=['paper'],
        config_overrides='{optimizer.method: gradient}',
        set_params={
            'optimizer': {'reoptimize': True, **json.loads(json.dumps(motion))},
            'channel': json.loads(json.dumps(motion)),
        },  # copies: no YAML aliases
    )
    try:
        launcher.start()
        probe.spin(lambda: len(probe.got['pulse']) >= n_cpis * L and len(probe.got['design']) >= n_cpis, 90, launcher)
    finally:
        launcher.stop()
        probe.close()
    designs = {m.valid_from_cpi: m for _, m in probe.got['design']}
    ids = {designs[k].design_id for k in range(n_cpis)}
    assert len(ids) > 1, 'the replans changed nothing'
    for k in range(n_cpis):
        msg = designs[k]
        assert msg.scheme == 'proposed' and msg.feasible, (k, list(msg.violations))
        scene = SceneMotion(
            np.array(motion['target_velocity_mps']),
            np.array([motion['dl_users_velocity_mps']] * 2),
            np.zeros((2, 3)),
            np.zeros(3),
            L * SC.pri_s,
        ).config_at(CONFIG, k)
        report = design_report(design_from_msg(msg, CONFIG), scene)  # in CPI k's scene, checked here
        assert report['feasible'], (k, {c: v for c, v in report['violations'].items() if v})


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_optimizer_full_ao_first_design(tmp_path, rclpy_context):
    """The default first design: the full AO of the proposed scheme, published before CPI 0."""
    probe = Probe(rclpy_context, ['paper'], pulses=True)
    launcher, _ = _graph(tmp_path, n_cpis=1, detectors=['paper'], set_params={'optimizer': {'reoptimize': False}})
    try:
        launcher.start()
        probe.spin(lambda: len(probe.got['pulse']) >= L, 180, launcher)
    finally:
        launcher.stop()
        probe.close()
    t, msg = probe.got['design'][0]
    assert msg.valid_from_cpi == 0 and msg.scheme == 'proposed' and msg.feasible
    assert t < probe.got['pulse'][0][0]
    assert design_report(design_from_msg(msg, CONFIG), CONFIG)['feasible']


@pytest.mark.timing_sensitive(
    reason="a flood in free timing must lose pulses, and how many depends on the machine's load"
)
def test_free_full_speed_reports_lost_pulses(tmp_path, rclpy_context, fixed_design):
    """bs_tx at full speed without flow control outruns the channel (it publishes 4 observations
    per pulse it gets), so reader queues overflow: the losses must show up, per CPI and per consumer."""
    _, path = fixed_design
    n_cpis = 800
    consumers = ['channel', 'eve_paper', 'bs_sensing', 'ue_rx']
    probe = Probe(rclpy_context, ['paper'])
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        timing='free',
        rate_factor=0.0,
        detectors=['paper'],
        set_params={
            'optimizer': {'design_file': str(path), 'reoptimize': False},
            'bs_tx': {'max_cpis_in_flight': 0},
            **{c: {'cpi_timeout_s': 1.0} for c in consumers},
        },
    )

    def all_reported() -> bool:
        per = {}
        for s in probe.got['status']:
            per.setdefault(s.node, set()).add(s.cpi)
        return len(per) == len(consumers) and all(len(v) == n_cpis for v in per.values())

    try:
        launcher.start()
        probe.spin(all_reported, 120, launcher)
        probe.spin(lambda: launcher.poll() == 'done', 30, launcher)
    finally:
        launcher.stop()
        probe.close()
    statuses = probe.statuses()
    lost = {}
    for node, per in statuses.items():
        assert sorted(per) == list(range(n_cpis)), node
        for s in per.values():
            assert s.pulses_expected == L and 0 <= s.pulses_received <= L
            assert s.complete == (s.pulses_received == L), (node, s)
        lost[node] = sum(L - s.pulses_received for s in per.values())
    assert sum(lost.values()) > 0, f'no loss reported at full speed: {lost}'
    print('lost pulses per consumer', lost)
    eve = statuses['eve_paper']
    for m in probe.got['map/paper']:
        assert m.complete == (m.pulses_used == L)
        assert m.pulses_used == eve[m.cpi].pulses_received and m.complete == eve[m.cpi].complete
    for d in probe.got['det/paper']:
        assert d.complete == eve[d.cpi].complete
    # the channel never propagates an incomplete CPI: Eve gets no observation of those
    ch = statuses['channel']
    for m in probe.got['map/paper']:
        assert ch[m.cpi].complete


@pytest.mark.timing_sensitive(reason='free timing at full speed on a shared 2-core machine (back-pressure timing)')
def test_free_full_speed_with_flow_control_loses_nothing(tmp_path, rclpy_context, fixed_design):
    """The default free mode (max_cpis_in_flight 4): as fast as the slowest consumer, every CPI
    complete at every consumer, and bs_tx never more than the window ahead of any of them."""
    _, path = fixed_design
    n_cpis, window = 400, 4
    consumers = ['channel', 'eve_paper', 'bs_sensing', 'ue_rx']
    timing_log = tmp_path / 'timing.jsonl'
    probe = Probe(rclpy_context, ['paper'])
    launcher, _ = _graph(
        tmp_path,
        n_cpis=n_cpis,
        timing='free',
        rate_factor=0.0,
        detectors=['paper'],
        set_params={
            'optimizer': {'design_file': str(path), 'reoptimize': False},
            'bs_tx': {'max_cpis_in_flight': window, 'timing_log': str(timing_log)},
        },
    )
    try:
        launcher.start()
        # free timing: cpu_affinity auto pins channel + ue_rx on the first half of the CPUs
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:
            for c in launcher.children:
                first = c.spec.name in ('channel', 'ue_rx')
                want = cpus[: len(cpus) // 2] if first else cpus[len(cpus) // 2 :]
                assert sorted(os.sched_getaffinity(c.proc.pid)) == want, c.spec.name
        probe.spin(lambda: launcher.poll() == 'done', 120, launcher)
    finally:
        launcher.stop()
        probe.close()
    statuses = probe.statuses()
    assert sorted(statuses) == sorted(consumers)
    for node, per in statuses.items():
        assert sorted(per) == list(range(n_cpis)), node
        assert all(s.complete and s.pulses_received == L for s in per.values()), node
    assert sorted(d.cpi for d in probe.got['det/paper']) == list(range(n_cpis))
    # CPI k left bs_tx only once the slowest consumer had reported CPI k - window or later
    sends = {r['cpi']: r for r in map(json.loads, timing_log.read_text().splitlines())}
    assert sorted(sends) == list(range(n_cpis))
    assert all(k - window <= r['slowest_reported'] < k for k, r in sends.items()), [
        (k, r['slowest_reported']) for k, r in sends.items() if not k - window <= r['slowest_reported'] < k
    ][:5]
    assert max(k - r['slowest_reported'] for k, r in sends.items()) == window  # it did run ahead


def _typed_pulse(design, x, s_dl, k, l, design_id):
    state = MAState(
        header=convert.header((k * L + l) * SC.pri_s),
        cpi=k,
        pulse=l,
        design_id=design_id,
        tx_positions_m=convert.positions_to_seq(design.p_tx[l]),
        rx_positions_m=convert.positions_to_seq(design.p_rx[l]),
        n_tx=SC.n_tx,
        n_rx=SC.n_rx,
    )
    return Pulse(
        header=convert.header((k * L + l) * SC.pri_s),
        cpi=k,
        pulse=l,
        n_pulses=L,
        design_id=design_id,
        x=convert.complex_to_msg(x[l]),
        dl_symbols=convert.complex_to_msg(s_dl[l]),
        ul_symbols=convert.complex_to_msg(np.zeros(0, complex)),
        state=state,
    )


def _channel_and_eve(tmp_path, rclpy_context, seed: int, transport: str = 'pulse') -> tuple[Launcher, Probe]:
    """channel + eve_paper alone, and the probe with which the test plays bs_tx and the rest."""
    # run_id '': the nodes join the run of the first message, the test's (tests/ros/test_run_isolation.py: runs)
    # ready_subscribers ['']: the nodes the graph would have around them are the test's probe
    alone = {'ready_subscribers': ['']}
    options = GraphOptions(
        detectors=['paper'],
        monitor=False,
        seed=seed,
        run_id='',
        transport=transport,
        set_params={'channel': alone, 'eve_paper': alone},
    )
    specs, params = build_graph(options)
    specs = [s for s in specs if s.name in ('channel', 'eve_paper')]
    return Launcher(specs, params, tmp_path / 'run'), Probe(rclpy_context, ['paper'])


def _probing_reference(design, design_id: str, k: int) -> ProbingReference:
    return ProbingReference(
        header=convert.header(k * L * SC.pri_s),
        design_id=design_id,
        cpi=k,
        code=convert.complex_to_msg(design.code),
        sensing_norm=float(np.sqrt(SC.p_sen)),
        pri_s=SC.pri_s,
    )


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_malformed_messages_counted_and_dropped(tmp_path, rclpy_context, fixed_design):
    """The test plays bs_tx for channel + eve_paper and slips in bad pulses and a bad observation."""
    design, _ = fixed_design
    seed, design_id = 11, 'test-design'
    launcher, probe = _channel_and_eve(tmp_path, rclpy_context, seed)
    pub_pulse = probe.node.create_publisher(Pulse, topics.PULSE, PULSE_QOS)
    pub_obs = probe.node.create_publisher(Observation, topics.OBS_EVE, PULSE_QOS)
    pub_ref = probe.node.create_publisher(ProbingReference, topics.PROBING_REFERENCE, DESIGN_QOS)
    try:
        launcher.start()
        probe.spin(lambda: {'/channel', '/eve_paper'} <= set(probe.got['ready']), 60, launcher)
        time.sleep(0.3)
        for k in range(2):
            pub_ref.publish(_probing_reference(design, design_id, k))
            s_dl, x = transmit_cpi(design, CONFIG, seed, k)
            if k == 0:
                bad_obs = Observation(
                    header=convert.header(0.0),
                    cpi=0,
                    pulse=2,
                    n_pulses=L,
                    observer='eve',
                    observer_index=0,
                    observer_position_m=[12.0, -4.0, 0.0],
                    samples=convert.complex_to_msg(np.array([np.nan + 0j])),
                    combined=convert.complex_to_msg(np.array([np.nan + 0j])),
                    design_id=design_id,
                )
                pub_obs.publish(bad_obs)
                probe.pump(0.3)  # the bad observation is in before CPI 0 closes
            for l in range(L):
                if k == 0 and l in (3, 7, 9):
                    bad = _typed_pulse(design, x, s_dl, k, l, design_id)
                    if l == 3:
                        bad.x.re.pop()  # wrong array length
                    elif l == 7:
                        bad.x.im[1] = float('nan')  # NaN
                    else:
                        bad.x = convert.complex_to_msg(np.ones(SC.n_tx + 2, complex))  # wrong shape
                    pub_pulse.publish(bad)
                pub_pulse.publish(_typed_pulse(design, x, s_dl, k, l, design_id))
        probe.spin(lambda: len(probe.got['map/paper']) >= 2 and len(probe.got['status']) >= 4, 30, launcher)
        assert all(c.proc.poll() is None for c in launcher.children), 'a node died'
    finally:
        launcher.stop()
        probe.close()
    st = probe.statuses()
    ch, eve = st['channel'], st['eve_paper']
    assert (ch[0].pulses_received, ch[0].pulses_dropped_malformed, ch[0].complete) == (L, 3, True)
    assert (ch[1].pulses_received, ch[1].pulses_dropped_malformed, ch[1].complete) == (L, 0, True)
    assert (eve[0].pulses_received, eve[0].pulses_dropped_malformed, eve[0].complete) == (L, 1, True)
    assert eve[1].pulses_dropped_malformed == 0
    eve_m = SC.eve_grid_m[0]
    for m in probe.got['map/paper']:
        ref = simulate_cpi(design, CONFIG, eve_m, seed, m.cpi)
        np.testing.assert_allclose(ddmap_arrays(m).power, ref.eve_map[0], rtol=1e-9, atol=0)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_malformed_cpi_batches_counted_and_dropped(tmp_path, rclpy_context, fixed_design):
    """The CPI transport: the test plays bs_tx for channel + eve_paper, a bad PulseCpi (a NaN) and a
    bad ObservationCpi (too short) before the good ones of CPI 0: each is counted against its CPI
    as one malformed message, the CPI still completes, and Eve's maps are the core's."""
    from maisac_msgs.msg import ObservationCpi, PulseCpi

    from tests.helpers import messages

    design, _ = fixed_design
    seed, design_id = 11, 'test-design'
    launcher, probe = _channel_and_eve(tmp_path, rclpy_context, seed, transport='cpi')
    pub_pulse = probe.node.create_publisher(PulseCpi, topics.CPI_TOPICS[topics.PULSE], PULSE_QOS)
    pub_obs = probe.node.create_publisher(ObservationCpi, topics.CPI_TOPICS[topics.OBS_EVE], PULSE_QOS)
    pub_ref = probe.node.create_publisher(ProbingReference, topics.PROBING_REFERENCE, DESIGN_QOS)
    no_ul = np.zeros((L, 0), complex)
    try:
        launcher.start()
        probe.spin(lambda: {'/channel', '/eve_paper'} <= set(probe.got['ready']), 60, launcher)
        time.sleep(0.3)
        for k in range(2):
            t0 = k * L * SC.pri_s
            pub_ref.publish(_probing_reference(design, design_id, k))
            s_dl, x = transmit_cpi(design, CONFIG, seed, k)
            if k == 0:
                z = np.ones(L - 1, complex)  # one pulse short
                pub_obs.publish(
                    messages.observation_cpi_to_msg(0, 'eve', 0, SC.eve_grid_m[0], z[:, None], z, design_id, t0)
                )
                bad_x = x.copy()
                bad_x[4, 1] = np.nan
                pub_pulse.publish(
                    messages.pulse_cpi_to_msg(0, design_id, bad_x, s_dl, no_ul, design.p_tx, design.p_rx, t0)
                )
                probe.pump(0.3)  # the bad batches are in before CPI 0's good ones
            pub_pulse.publish(messages.pulse_cpi_to_msg(k, design_id, x, s_dl, no_ul, design.p_tx, design.p_rx, t0))
        probe.spin(lambda: len(probe.got['map/paper']) >= 2 and len(probe.got['status']) >= 4, 30, launcher)
        assert all(c.proc.poll() is None for c in launcher.children), 'a node died'
    finally:
        launcher.stop()
        probe.close()
    st = probe.statuses()
    ch, eve = st['channel'], st['eve_paper']
    assert [(c.pulses_received, c.pulses_dropped_malformed, c.complete) for c in (ch[0], ch[1])] == [
        (L, 1, True),
        (L, 0, True),
    ]
    assert [(c.pulses_received, c.pulses_dropped_malformed, c.complete) for c in (eve[0], eve[1])] == [
        (L, 1, True),
        (L, 0, True),
    ]
    for m in probe.got['map/paper']:
        ref = simulate_cpi(design, CONFIG, SC.eve_grid_m[0], seed, m.cpi)
        np.testing.assert_allclose(ddmap_arrays(m).power, ref.eve_map[0], rtol=1e-9, atol=0)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_ue_rx_pairs_observations_with_the_cpi_dl_reference(tmp_path, rclpy_context):
    """ue_rx alone; the test plays the optimizer, bs_tx and the channel. CPI 0: a malformed
    DlReference (NaN) is counted and dropped, the good one follows and the CPI completes. CPI 1:
    the reference comes after all the observations. CPI 2: one user's observation of pulse 5 never
    comes. CPI 3: its design was never published: reported after cpi_timeout_s, without a
    measurement. CPI 4: its design comes after its data (a late-matched latched design): it waits
    behind CPI 3 and is measured. The measured SINRs equal
    `simulation.dl_sinr.measured_dl_sinr` on the same arrays, with each CPI's design (its own, a
    static and a moving one) and the users where their observations say they are."""
    # run_id '': ue_rx joins the test's run; ready_subscribers ['']: its readers are the test's probe
    options = GraphOptions(
        detectors=['paper'], monitor=False, run_id='', set_params={'ue_rx': {'ready_subscribers': ['']}}
    )
    specs, params = build_graph(options)
    launcher = Launcher([s for s in specs if s.name == 'ue_rx'], params, tmp_path / 'run')
    probe = Probe(rclpy_context, [])
    pub_ref = probe.node.create_publisher(DlReference, topics.DL_REFERENCE, PULSE_QOS)
    pub_obs = probe.node.create_publisher(Observation, topics.OBS_UE, PULSE_QOS)
    pub_design = probe.node.create_publisher(DesignMsg, topics.DESIGN, DESIGN_QOS)
    rng = np.random.default_rng(5)
    K = SC.k_dl
    designs = {0: initial_design(CONFIG, 0.2, 42), 1: moving_design(CONFIG), 2: initial_design(CONFIG, 0.5, 7)}
    where = {k: SC.dl_users_m + (0.3 * k) * np.array([1.0, -0.5, 0.0]) for k in range(5)}  # the users move
    s = {k: np.exp(0.5j * np.pi * rng.integers(0, 4, (L, K))) for k in range(5)}
    y = {k: 0.2 * s[k] + 0.05 * (rng.normal(size=(L, K)) + 1j * rng.normal(size=(L, K))) for k in range(5)}
    late = initial_design(CONFIG, 0.3, 11)  # CPI 4's, published after its data

    def reference(k, symbols):
        return DlReference(
            header=convert.header(k * L * SC.pri_s), design_id=f'd{k}', cpi=k, symbols=convert.complex_to_msg(symbols)
        )

    def observations(k, skip=()):
        for l in range(L):
            for u in range(K):
                if (l, u) not in skip:
                    pub_obs.publish(
                        wire.encode_observation(
                            stamp=wire.sim_stamp((k * L + l) * SC.pri_s),
                            frame_id='bs',
                            cpi=k,
                            pulse=l,
                            n_pulses=L,
                            observer='ue',
                            observer_index=u,
                            position_m=where[k][u],
                            samples=y[k][l, u : u + 1],
                            combined=y[k][l, u],
                            design_id=f'd{k}',
                        )
                    )

    try:
        launcher.start()
        probe.spin(lambda: '/ue_rx' in probe.got['ready'], 60, launcher)
        for k, d in designs.items():  # one at a time: the writer keeps only the last
            pub_design.publish(convert.design_to_msg(d, valid_from_cpi=k, stamp_s=0.0, design_id=f'd{k}'))
            probe.pump(0.3)
        bad = s[0].copy()
        bad[4, 1] = np.nan
        pub_ref.publish(reference(0, bad))
        probe.pump(0.2)
        pub_ref.publish(reference(0, s[0]))
        observations(0)
        observations(1)
        probe.pump(0.3)
        pub_ref.publish(reference(1, s[1]))
        pub_ref.publish(reference(2, s[2]))
        observations(2, skip={(5, 1)})
        pub_ref.publish(reference(3, s[3]))
        observations(3)
        pub_ref.publish(reference(4, s[4]))
        observations(4)
        probe.pump(0.3)
        pub_design.publish(convert.design_to_msg(late, valid_from_cpi=4, stamp_s=0.0, design_id='d4'))
        probe.spin(lambda: len(probe.got['link']) >= 5 and len(probe.got['status']) >= 5, 30, launcher)
        assert launcher.children[0].proc.poll() is None, 'ue_rx died'
    finally:
        launcher.stop()
        probe.close()
    st = probe.statuses()['ue_rx']
    assert [(st[k].pulses_received, st[k].pulses_dropped_malformed, st[k].complete) for k in range(4)] == [
        (L, 1, True),
        (L, 0, True),
        (L - 1, 0, False),
        (L, 0, True),
    ]
    link = {m.cpi: m for m in probe.got['link']}
    for k, present in ((0, None), (1, None), (2, np.arange(L) != 5)):
        d = designs[k]
        assert link[k].design_id == f'd{k}' and link[k].complete == (k < 2)
        est = measured_dl_sinr(y[k], s[k], d.code, dl_stream_gains(d.w, d.p_tx, SC, where[k]), present)
        np.testing.assert_allclose(link[k].sinr_dl_measured, est.sinr, rtol=1e-12)
        np.testing.assert_allclose(link[k].sinr_dl_measured_se, est.sinr_se, rtol=1e-12)
        np.testing.assert_allclose(link[k].sinr_dl_min_pulse, est.sinr_min_pulse, rtol=1e-12)
        np.testing.assert_allclose(link[k].floor_dl_measured_w, est.floor_w, rtol=1e-12)
        np.testing.assert_allclose(link[k].sinr_dl_design_mean, np.mean(d.metrics['sinr_dl'], axis=0), rtol=1e-12)
    # the users' positions matter: where the config has them, the estimate is another one
    d = designs[1]
    at_config = measured_dl_sinr(y[1], s[1], d.code, dl_stream_gains(d.w, d.p_tx, SC))
    assert not np.allclose(link[1].sinr_dl_measured, at_config.sinr, rtol=1e-3)
    assert link[3].design_id == 'd3' and link[3].complete
    assert list(link[3].sinr_dl_measured) == [] and list(link[3].sinr_dl_design_mean) == []
    order = [m.cpi for m in probe.got['link']]  # as the CPIs closed (CPI 2 incomplete: late)
    assert sorted(order) == [0, 1, 2, 3, 4] and order.index(4) == order.index(3) + 1  # 4 waited behind 3
    est = measured_dl_sinr(y[4], s[4], late.code, dl_stream_gains(late.w, late.p_tx, SC, where[4]))
    np.testing.assert_allclose(link[4].sinr_dl_measured, est.sinr, rtol=1e-12)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_a_node_announces_ready_only_once_its_writers_reach_the_expected_subscribers(tmp_path, rclpy_context):
    """ue_rx with its inputs matched but a named subscriber of its link reports (``late_reader``)
    absent does not announce ready, and its log says what it waits for; once that node
    subscribes, ue_rx's writer matches it and the announcement follows (`ros.matching`)."""
    options = GraphOptions(
        detectors=['paper'],
        monitor=False,
        run_id='',
        set_params={'ue_rx': {'ready_subscribers': [f'{topics.LINK_REPORT}=late_reader']}},
    )
    specs, params = build_graph(options)
    launcher = Launcher([s for s in specs if s.name == 'ue_rx'], params, tmp_path / 'run')
    probe = Probe(rclpy_context, [])
    inputs = [  # ue_rx's inputs, so only the writer's side is missing
        probe.node.create_publisher(DlReference, topics.DL_REFERENCE, PULSE_QOS),
        probe.node.create_publisher(Observation, topics.OBS_UE, PULSE_QOS),
    ]
    late = rclpy.create_node('late_reader', context=rclpy_context)
    try:
        launcher.start()
        probe.pump(6.0)  # > the 5 s after which a waiting node says why
        assert launcher.poll() is None, launcher.failure
        assert all(p.get_subscription_count() == 1 for p in inputs), 'ue_rx never subscribed'
        assert '/ue_rx' not in probe.got['ready']
        log = (tmp_path / 'run' / 'ue_rx.log').read_text()
        assert f'{topics.LINK_REPORT}: no subscriber of late_reader discovered yet' in log, log
        late.create_subscription(LinkReport, topics.LINK_REPORT, lambda m: None, COLLECTOR_QOS)
        probe.executor.add_node(late)
        t0 = time.monotonic()
        probe.spin(lambda: '/ue_rx' in probe.got['ready'], 30, launcher)
        assert '/ue_rx' in probe.got['ready'], (tmp_path / 'run' / 'ue_rx.log').read_text()
        assert time.monotonic() - t0 < 10
    finally:
        launcher.stop()
        probe.close()
        late.destroy_node()
    assert 'ready (inputs and outputs matched)' in (tmp_path / 'run' / 'ue_rx.log').read_text()


def _node(module: str, *ros_args: str, env) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', f'maisac_ros.nodes.{module}', '--ros-args', *ros_args],
        env=env,
        cwd=str(project_root()),
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    'module,args,needle',
    [
        ('bs_tx', ['-p', 'timing:=fast'], 'bs_tx.timing: must be one of lockstep|free'),
        ('bs_tx', ['-p', 'rate_factor:=-1.0'], 'bs_tx.rate_factor: must be a number in [0, 1e+06]'),
        ('bs_tx', ['-p', 'n_cpis:=many'], 'bs_tx.n_cpis: must be an integer'),
        ('bs_tx', ['-p', 'rate_facter:=1.0'], 'bs_tx: unknown parameter rate_facter: must be one of: config_file'),
        ('channel', ['-p', 'eve_grid_index:=99'], 'channel.eve_grid_index: must be -1 or an index in 0 .. 15'),
        ('channel', ['-p', 'target_velocity_mps:=[1.0, 2.0]'], 'channel.target_velocity_mps: must be 3 numbers'),
        ('eve_detector', ['-p', 'detector:=nonesuch'], 'eve_detector.detector: must be one of'),
        (
            'eve_detector',
            ['-p', 'eve_reference:=codebook'],
            'eve_detector.eve_reference: must be one of config|code|direct',
        ),
        (
            'eve_detector',
            ['-p', "config_overrides:='{sensing.eve_reference: both}'"],
            'sensing.eve_reference: must be one of code|direct',
        ),
        ('optimizer', ['-p', 'scheme:=b9'], 'optimizer.scheme: must be one of proposed|b1|b2|b3'),
        (
            'optimizer',
            ['-p', 'design_file:=/nonexistent.npz'],
            'design file /nonexistent.npz: must be an existing file',
        ),
        ('ue_rx', ['-p', "config_overrides:='{scenario.p_sen: -1}'"], 'scenario.p_sen: must be'),
        # the tool nodes: the same declared parameters and one-line errors
        ('recorder', ['-p', 'compression:=gzip'], 'recorder.compression: must be one of zstd|lz4|none'),
        ('recorder', ['-p', 'chunk_size:=0'], 'recorder.chunk_size: must be an integer in [1, 2147483648]'),
        ('recorder', ['-p', "ready_publishers:=['pulse']"], "recorder.ready_publishers: must be 'TOPIC=NODE"),
        ('recorder', ['-p', 'executer:=single'], 'recorder: unknown parameter executer'),
        ('player', ['-p', 'bag:=/nonexistent.mcap'], 'player.bag: must be an existing .mcap file'),
        ('player', ['-p', 'rate:=-2.0'], 'player.rate: must be a number >= 0'),
        ('rerun_viz', ['-p', 'discovery_period_s:=0.0'], 'rerun_viz.discovery_period_s: must be a number in'),
        (
            'bs_sensing',
            ['-p', "config_overrides:='{sensing.bs_receiver: smart}'"],
            'sensing.bs_receiver: must be one of matched|aware',
        ),
        ('bs_sensing', ['-p', 'bs_receiver:=smart'], 'bs_sensing.bs_receiver: must be one of config|matched|aware'),
    ],
)
def test_invalid_parameter_refused_at_start(ros_env, module, args, needle):
    r = _node(module, *args, env=ros_env)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    errors = [line for line in r.stderr.splitlines() if 'error' in line]
    assert len(errors) == 1 and needle in errors[0], r.stderr[-2000:]


def test_infeasible_first_design_says_how_to_run_it_anyway(ros_env, tmp_path):
    """require_feasible (the default) stops the optimizer node, and its error says how to run
    the design anyway; with require_feasible:=false it runs (a warning)."""
    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    design = save_design(tmp_path / 'b1.npz', initial_design(load_config(), 0.5, 42))  # SINR_BS 3.56 < 4
    r = _node('optimizer', '-p', f'design_file:={design}', env=ros_env)
    assert r.returncode == 1, r.stderr[-2000:]
    assert 'breaks constraints' in r.stderr and 'SINR_BS 3.559 < 4' in r.stderr
    assert '--allow-infeasible' in r.stderr and 'require_feasible:=false' in r.stderr


def test_bs_sensing_receiver_parameter_overrides_the_config(rclpy_context):
    """bs_receiver: config (default) = sensing.bs_receiver; matched / aware override it; only the
    aware receiver takes the designs (their Tx trajectories) from /maisac/design."""
    from maisac_ros.nodes.bs_sensing import BsSensing

    cases = [
        ([], 'matched'),
        ([Parameter('bs_receiver', value='aware')], 'aware'),
        ([Parameter('config_overrides', value='{sensing.bs_receiver: aware}')], 'aware'),
        (
            [
                Parameter('config_overrides', value='{sensing.bs_receiver: aware}'),
                Parameter('bs_receiver', value='matched'),
            ],
            'matched',
        ),
    ]
    for overrides, want in cases:
        node = BsSensing(context=rclpy_context, parameter_overrides=overrides)
        try:
            assert node.receiver == want and (node.design_reference is not None) == (want == 'aware')
            subscribed = {name for name, _ in node.get_subscriber_names_and_types_by_node(node.get_name(), '/')}
            assert (topics.DESIGN in subscribed) == (want == 'aware'), subscribed
        finally:
            node.destroy_node()


def test_set_parameter_rejects_invalid(rclpy_context):
    from maisac_ros.nodes.bs_tx import BsTx

    node = BsTx(context=rclpy_context)
    try:
        assert not node.set_parameters([Parameter('rate_factor', value=-2.0)])[0].successful
        assert not node.set_parameters([Parameter('rate_factor', value=float('nan'))])[0].successful
        assert not node.set_parameters([Parameter('seed', value=5)])[0].successful  # read-only
        assert node.set_parameters([Parameter('rate_factor', value=2.0)])[0].successful
        assert node.params.rate_factor == 2.0 and node.params.seed == 2026
    finally:
        node.destroy_node()
