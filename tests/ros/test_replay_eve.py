"""Record a live run of the emulator graph (`maisac launch --record`), then replay Eve's inputs
from the bag into fresh eve_detector nodes: their decisions equal the live run's, CPI by CPI.
The example custom detector node (examples/custom_detector) runs side by side on the replayed
stream. Also: the bag holds exactly what the graph published (an independent raw listener heard
the same messages). Both transports (docs/ros.md "Transports"): a message per pulse, and one
per CPI (the replayed nodes with ``transport: cpi``; the league rebuilds Eve's maps from either)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from maisac_ros.graph import topics
from maisac_ros.resources import project_root

#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


N_CPIS = 6
DETECTORS = ('paper', 'ca_cfar')
CUSTOM = 'peak_to_median'  # examples/custom_detector/peak_to_median_node.py
#: The replay runs on topics of its own (inputs, CpiStatus, ready), so nothing else on the
#: domain can reach the fresh detector nodes.
RP = f'/replay{os.getpid()}'
TRANSPORTS = ('pulse', 'cpi')


def _inputs(transport: str) -> tuple[str, ...]:
    return (topics.transported(topics.OBS_EVE, transport), '/maisac/probing_reference', '/maisac/cpi_status')


def _isolate(transport: str) -> list[str]:
    return [a for t in (*_inputs(transport), '/maisac/ready') for a in ('-r', f'{t}:={RP}{t}')]


FAST_DESIGN = {'initial_budget': 'init', 'reoptimize': False, 'require_feasible': False}


LISTENER = 'independent_listener'


def _record_live_run(run_dir, transport: str):
    """A recorded live run, plus what an independent raw listener received during it and the
    publishers of the graph as the listener saw them once CPI 0 had started.

    Neither may miss a first message: bs_tx starts CPI 0 only after both the recorder and the
    listener have announced on /maisac/ready, and each announces only once it is matched to
    every publisher of the graph (`graph.build.graph_publishers`), latched, per-pulse and per-CPI.
    """
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import String

    from maisac_ros.graph.build import GraphOptions, build_graph, graph_publishers, graph_subscribers
    from maisac_ros.graph.description import known_topics
    from maisac_ros.graph.supervisor import run_graph
    from maisac_ros.ros.convert import msg_class
    from maisac_ros.ros.matching import unmatched_publishers
    from maisac_ros.ros.qos import READY_QOS, profile, subscription_qos

    run_dir.mkdir(parents=True, exist_ok=True)
    bag = run_dir / 'run.mcap'
    opts = GraphOptions(
        n_cpis=N_CPIS,
        record=bag,
        detectors=list(DETECTORS),
        transport=transport,
        set_params={'optimizer': dict(FAST_DESIGN)},
        extra_ready=[LISTENER],
    )
    specs, params = build_graph(opts)
    expected = graph_publishers(specs, params)
    expected_readers = graph_subscribers(specs, params)  # the readers of the volatile topics
    ready_nodes = params['bs_tx']['ros__parameters']['ready_nodes']  # what bs_tx waits for
    # an independent listener: raw subscriptions to the same topics, in this process
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(LISTENER, context=context)
    heard: dict[str, list[bytes]] = {}
    subs = {
        topic: node.create_subscription(
            msg_class(spec.msg_type),
            topic,
            lambda data, t=topic: heard.setdefault(t, []).append(data),
            subscription_qos(None, profile(spec.qos('writer'))),
            raw=True,
        )
        for topic, spec in known_topics(DETECTORS).items()
    }
    ready_pub = node.create_publisher(String, '/maisac/ready', READY_QOS)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()
    seen = {'ready_after_s': None, 'graph': None, 'readers': None}

    def spin():
        t0 = time.monotonic()
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)
            if seen['ready_after_s'] is None and not unmatched_publishers(node, subs, expected):
                ready_pub.publish(String(data=node.get_fully_qualified_name()))
                seen['ready_after_s'] = time.monotonic() - t0
            if seen['graph'] is None and heard.get(topics.transported(topics.PULSE, transport)):  # CPI 0 started
                seen['graph'] = {
                    t: sorted(
                        i.node_name
                        for i in node.get_publishers_info_by_topic(t)
                        if i.node_name not in (LISTENER, 'recorder')
                    )
                    for t, _ in node.get_topic_names_and_types()
                    if t.startswith('/maisac/')
                }
                seen['readers'] = {
                    t: sorted(i.node_name for i in node.get_subscriptions_info_by_topic(t) if i.node_name != LISTENER)
                    for t in expected_readers
                }

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        with open(run_dir / 'launch.out', 'w') as out:
            rc = run_graph(opts, run_dir, timeout_s=120, out=out)
        assert rc == 0, (run_dir / 'launch.out').read_text()
        time.sleep(0.5)
    finally:
        stop.set()
        thread.join(5)
        node.destroy_node()
        context.try_shutdown()
    assert seen['ready_after_s'] is not None
    # the readers every writer waited for (`graph_subscribers`) are the graph's, node by node:
    # a reader named there that a node does not create would keep that node from ever being ready
    assert seen['readers'] == {t: sorted(v) for t, v in expected_readers.items()}
    return bag, heard, {t: sorted(v) for t, v in expected.items()}, seen['graph'], ready_nodes


@pytest.fixture(params=TRANSPORTS)
def fresh_live(request, tmp_path, ros_env):
    """A run of the test's own, so a retry after a start-up race records a new run."""
    return (*_record_live_run(tmp_path / 'live', request.param), request.param)


def _detections(messages):
    """{detector: {cpi: (outcome, delay_index, doppler_index, threshold, peak, cells)}}"""
    out: dict[str, dict[int, tuple]] = {}
    for m in messages:
        out.setdefault(m.detector, {})[m.cpi] = (
            m.outcome,
            m.delay_index,
            m.doppler_index,
            m.threshold,
            m.peak,
            list(m.detected_cells),
        )
    return out


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_bag_holds_exactly_what_the_graph_published(fresh_live):
    from maisac_ros.storage.reader import read_bag

    bag, heard, expected_publishers, graph, ready_nodes, transport = fresh_live
    assert 'recorder' in ready_nodes and LISTENER in ready_nodes
    # the publishers the recorder and the listener waited for are the graph's, node by node
    assert {t: v for t, v in graph.items() if v} == expected_publishers
    recorded: dict[str, list[bytes]] = {}
    for m in read_bag(bag):
        recorded.setdefault(m.topic, []).append(m.data)
    heard = {t: v for t, v in heard.items() if v}
    assert set(recorded) == set(heard)
    for topic, msgs in heard.items():
        if topic == '/maisac/ready':  # the recorder's own message: no wire padding in its copy
            continue
        assert sorted(recorded[topic]) == sorted(msgs), topic
    per_cpi = 1 if transport == 'cpi' else 16  # messages per CPI of a per-pulse stream
    for topic in (topics.PULSE, topics.MA_STATE, topics.OBS_BS, topics.OBS_EVE):
        assert len(recorded[topics.transported(topic, transport)]) == N_CPIS * per_cpi, topic
        assert topics.transported(topic, 'cpi' if transport == 'pulse' else 'pulse') not in recorded, topic
    assert len(recorded[topics.transported(topics.OBS_UE, transport)]) == N_CPIS * per_cpi * 2
    for topic in (
        '/maisac/bs/dd_map',
        '/maisac/bs/detection',
        '/maisac/link_report',
        '/maisac/probing_reference',
        '/maisac/dl_reference',
    ):
        assert len(recorded[topic]) == N_CPIS, topic
    for d in DETECTORS:
        assert len(recorded[f'/maisac/eve/{d}/detection']) == N_CPIS
        assert len(recorded[f'/maisac/eve/{d}/dd_map']) == N_CPIS
    # the latched design chain from design 0 (published before CPI 0): D_k+1 when CPI k starts
    from maisac_msgs.msg import Design
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    valid = [deserialize_message(d, Design).valid_from_cpi for d in recorded['/maisac/design']]
    assert sorted(valid) == list(range(N_CPIS + 1))
    # the ready announcements bs_tx waited for, the recorder's and the listener's included: the
    # graph's nodes announce in the run (node@run, storage/runs.py), the listener unbound
    from maisac_ros.storage.runs import parse_ready

    ready = {
        t: sorted(parse_ready(deserialize_message(d, String).data) for d in v)
        for t, v in (('bag', recorded['/maisac/ready']), ('listener', heard['/maisac/ready']))
    }
    run_id = deserialize_message(recorded['/maisac/design'][0], Design).run_id
    assert run_id
    assert ready['bag'] == ready['listener'] == sorted((n, '' if n == LISTENER else run_id) for n in ready_nodes)


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_replayed_eve_decisions_equal_live(fresh_live, ros_env, rclpy_context, tmp_path):
    from maisac_msgs.msg import Detection
    from rclpy.executors import SingleThreadedExecutor

    from maisac_ros.ros.qos import REPORT_QOS
    from maisac_ros.storage.reader import decode_bag

    bag, transport = fresh_live[0], fresh_live[-1]
    inputs, isolate = _inputs(transport), _isolate(transport)
    live_dec = _detections(
        m.data for m in decode_bag(bag) if m.msg_type.endswith('/Detection') and m.data.observer == 'eve'
    )
    assert sorted(live_dec) == sorted(DETECTORS)
    assert all(sorted(v) == list(range(N_CPIS)) for v in live_dec.values())

    node = __import__('rclpy').create_node('replay_check', context=rclpy_context)
    got = []
    for d in DETECTORS + (CUSTOM,):
        node.create_subscription(Detection, f'{RP}/{d}/detection', got.append, REPORT_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    procs, logs = [], []
    try:
        for d in DETECTORS:  # fresh detector nodes, outputs remapped away from the live names
            log = open(tmp_path / f'eve_{d}.log', 'w')
            logs.append(log)
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        '-m',
                        'maisac_ros.nodes.eve_detector',
                        '--ros-args',
                        '-r',
                        f'__node:=replay_eve_{d}',
                        '-p',
                        f'detector:={d}',
                        '-p',
                        f'transport:={transport}',
                        *isolate,
                        '-r',
                        f'/maisac/eve/{d}/detection:={RP}/{d}/detection',
                        '-r',
                        f'/maisac/eve/{d}/dd_map:={RP}/{d}/dd_map',
                    ],
                    env=ros_env,
                    cwd=str(project_root()),
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        log = open(tmp_path / 'custom.log', 'w')
        logs.append(log)
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    str(project_root() / 'examples' / 'custom_detector' / 'peak_to_median_node.py'),
                    '--ros-args',
                    '-p',
                    f'transport:={transport}',
                    *isolate,
                    '-r',
                    f'/maisac/eve/{CUSTOM}/detection:={RP}/{CUSTOM}/detection',
                ],
                env=ros_env,
                cwd=str(project_root()),
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        )
        n_nodes = len(DETECTORS) + 1
        player_log = open(tmp_path / 'player.log', 'w')
        logs.append(player_log)
        player = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'maisac_ros.nodes.player',
                '--ros-args',
                '-p',
                f'bag:={bag}',
                '-p',
                'rate:=0.0',
                '-p',
                f'lockstep_count:={n_nodes}',
                '-p',
                f'topics:={list(inputs)}',
                '-p',
                f'wait_for:={list(inputs[:2])}',
                '-p',
                f'min_subscribers:={n_nodes}',
                '-p',
                'wait_timeout_s:=30.0',
                '-p',
                'ready_nodes:=' + str([f'replay_eve_{d}' for d in DETECTORS] + [f'eve_{CUSTOM}']),
                '-p',
                "remap:=['" + "', '".join(f'{t}:={RP}{t}' for t in inputs) + "']",
                '-r',
                f'/maisac/ready:={RP}/maisac/ready',
            ],
            env=ros_env,
            cwd=str(project_root()),
            stdout=player_log,
            stderr=subprocess.STDOUT,
        )
        procs.append(player)
        deadline = time.monotonic() + 60
        while len(got) < N_CPIS * n_nodes and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert player.wait(30) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
        for log in logs:
            log.close()
        executor.shutdown()
        node.destroy_node()
    assert 'lockstep on' in (tmp_path / 'player.log').read_text()
    replayed = _detections(got)
    logs_text = '\n'.join(f'--- {f.name}\n' + f.read_text()[-2000:] for f in sorted(tmp_path.glob('*.log')))
    custom = replayed.pop(CUSTOM, {})
    assert replayed == live_dec, logs_text
    # the custom node decided with its own detector on Eve's maps (rebuilt here from the bag)
    sys.path.insert(0, str(project_root() / 'examples' / 'custom_detector'))
    from example_det import PeakToMedianDetector

    from maisac_ros.config import load_config
    from maisac_ros.detectors.base import OUTCOMES, decide
    from maisac_ros.studies.league import eve_maps_from_bag

    config = load_config()
    maps = eve_maps_from_bag(bag, config)
    dec = decide(PeakToMedianDetector(), maps.maps, config.scenario)
    n_f = config.scenario.doppler_bins_hz.size
    expected = {
        int(c): (OUTCOMES[int(o)], int(cell) // n_f if cell >= 0 else -1, int(cell) % n_f if cell >= 0 else -1)
        for c, o, cell in zip(maps.cpis, dec.outcome, dec.cell, strict=True)
    }
    assert {c: v[:3] for c, v in custom.items()} == expected, logs_text
