"""`maisac launch --nodes / --peers` without starting a node: one part of a graph keeps the whole
graph's wiring, the discovery environment of ``--peers``, and bad input refused on one line with
exit status 2 before anything is started or written. (`maisac launch` refusing bad --nodes,
--peers and --run-id, which reads the nodes' parameters: tests/wire/test_launch_inputs.py; the
split graph itself runs over two network namespaces in tests/ros/test_multihost.py.)"""

from __future__ import annotations

import socket

import pytest

from maisac_ros.commands.emulator import graph_options, part_notes
from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.build import GraphOptions, build_graph
from maisac_ros.graph.environment import parse_static_peers, peers_environment, ros_environment
from maisac_ros.graph.supervisor import Launcher

DETECTORS = ['paper', 'ca_cfar']
CONSUMERS = ['channel', 'eve_paper', 'eve_ca_cfar', 'bs_sensing', 'ue_rx']


def test_a_part_keeps_the_whole_graphs_wiring(tmp_path):
    bag = tmp_path / 'run.mcap'
    same = {'detectors': DETECTORS, 'record': bag, 'n_cpis': 5, 'seed': 3, 'run_id': 'split-1'}
    whole_specs, whole = build_graph(GraphOptions(**same))
    tx_specs, tx = build_graph(GraphOptions(**same, nodes=['recorder', 'bs_tx', 'optimizer']))
    rx_specs, rx = build_graph(GraphOptions(**same, nodes=[*CONSUMERS, 'monitor', 'viz']))
    assert tx['/**']['ros__parameters']['run_id'] == rx['/**']['ros__parameters']['run_id'] == 'split-1'
    # the graph's start order, whatever order --nodes gave
    assert [s.name for s in tx_specs] == ['optimizer', 'bs_tx', 'recorder']
    assert [s.name for s in rx_specs] == [*CONSUMERS, 'monitor', 'viz']
    # each part's params file: the shared block and its own nodes' sections, as in the whole graph
    assert list(tx) == ['/**', 'optimizer', 'bs_tx', 'recorder']
    assert list(rx) == ['/**', *CONSUMERS, 'monitor', 'viz']
    for part in (tx, rx):
        for name, section in part.items():
            assert section == whole[name], name
    # bs_tx waits for the consumers and ready nodes of the other part; the recorder for its publishers
    bs_tx = tx['bs_tx']['ros__parameters']
    assert bs_tx['consumers'] == CONSUMERS
    assert bs_tx['ready_nodes'] == [*CONSUMERS, 'monitor', 'viz', 'recorder']
    pubs = dict(e.split('=') for e in tx['recorder']['ros__parameters']['ready_publishers'])
    assert pubs['/maisac/obs/eve'] == 'channel' and pubs['/maisac/eve/ca_cfar/detection'] == 'eve_ca_cfar'
    # what ends each part: bs_tx on one side, the monitor on the other
    assert [s.name for s in tx_specs if s.completes] == ['bs_tx']
    assert [s.name for s in rx_specs if s.completes] == ['monitor', 'viz']
    assert {s.name for s in whole_specs} == {s.name for s in tx_specs} | {s.name for s in rx_specs}


def test_parts_without_a_run_id_are_two_runs():
    """Without --run-id each part gets a fresh run id of its own: the parts differ in it (so their
    nodes keep each other's messages apart, tests/ros/test_multihost.py), and in nothing else."""
    _, tx = build_graph(GraphOptions(seed=3, nodes=['bs_tx']))
    _, rx = build_graph(GraphOptions(seed=3, nodes=['channel']))
    tx_common, rx_common = tx['/**']['ros__parameters'], rx['/**']['ros__parameters']
    assert tx_common['run_id'] and rx_common['run_id'] and tx_common['run_id'] != rx_common['run_id']
    assert {**tx_common, 'run_id': ''} == {**rx_common, 'run_id': ''}


def test_part_notes():
    specs, _ = build_graph(GraphOptions(nodes=['optimizer', 'bs_tx']))
    notes = part_notes(specs, 'R7', given_run_id=False)
    assert notes[0].startswith('start every other part of this graph with --run-id R7: ')
    assert notes[1].startswith('no monitor in this part: the progress line')
    assert len(notes) == 2  # bs_tx ends this part
    specs, _ = build_graph(GraphOptions(nodes=['channel', 'ue_rx']))
    assert part_notes(specs, 'R7', given_run_id=True) == [
        'this part runs neither bs_tx nor the monitor: it runs until Ctrl-C (or --timeout)',
        notes[1],
    ]
    specs, _ = build_graph(GraphOptions(nodes=['channel', 'monitor']))
    assert part_notes(specs, 'R7', given_run_id=True) == []


def test_a_part_with_the_monitor_knows_bs_txs_pace():
    """The stall watch of the monitor's part allows a paced free CPI's period, though bs_tx (whose
    rate_factor sets it) runs on another host: the watch reads the whole graph's params."""
    from maisac_ros.commands.emulator import watch_settings, whole_graph_params
    from maisac_ros.commands.main import build_parser

    config = load_config()
    args = build_parser().parse_args(
        ['launch', '--timing', 'free', '--rate-factor', '0.5', '--nodes', 'channel,monitor']
    )
    part = build_graph(graph_options(args)[0])[1]
    assert 'bs_tx' not in part and watch_settings(args, part).quiet_s == 0  # the part alone cannot know it
    whole = whole_graph_params(args)
    assert whole['bs_tx']['ros__parameters']['rate_factor'] == 0.5
    quiet = watch_settings(args, whole).quiet_s
    assert quiet == pytest.approx(2 * config.scenario.n_pulses * config.scenario.pri_s / 0.5)


def test_nodes_of_the_other_part_take_parameters():
    """-p for a node another host runs is accepted (every host gets the same settings) and not written."""
    _, part = build_graph(GraphOptions(nodes=['bs_tx'], set_params={'monitor': {'timeout_s': 3.0}}))
    assert list(part) == ['/**', 'bs_tx']


@pytest.mark.parametrize(
    ('nodes', 'needle'),
    [
        (['chanel'], "(got 'chanel')"),
        (['bs_tx', 'bs_tx'], "each node once (got 'bs_tx')"),
        ([], "(got '')"),
        (['recorder'], '(recorder: with --record)'),
        (['eve_argmax'], 'eve_paper'),  # a detector this graph does not run
    ],
)
def test_bad_node_selection(nodes, needle):
    with pytest.raises(MaisacInputError, match='^--nodes: ') as err:
        build_graph(GraphOptions(detectors=['paper'], nodes=nodes))
    assert needle in str(err.value)


def test_peers_environment_is_loopback_plus_exactly_the_peers(tmp_path):
    assert peers_environment(['10.1.0.2', 'hostb']) == {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_STATIC_PEERS': '10.1.0.2;hostb',
    }
    exported = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': '10.9.9.9', 'ROS_DOMAIN_ID': '7'}
    env = ros_environment(exported, ['10.1.0.2'])
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and env['ROS_STATIC_PEERS'] == '10.1.0.2'
    assert env['ROS_DOMAIN_ID'] == '7'
    # the multi-host Fast DDS profile replaces the project's default one, not a profile of the user's own
    default = ros_environment({})['FASTDDS_DEFAULT_PROFILES_FILE']
    assert default.endswith('config/fastdds_fast_discovery.xml')
    multihost = ros_environment({'FASTDDS_DEFAULT_PROFILES_FILE': default}, ['10.1.0.2'])
    assert multihost['FASTDDS_DEFAULT_PROFILES_FILE'].endswith('config/fastdds_multihost.xml')
    own = ros_environment({'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/my_dds.xml'}, ['10.1.0.2'])
    assert own['FASTDDS_DEFAULT_PROFILES_FILE'] == '/etc/my_dds.xml'
    # no peers: the project's defaults under what the user exported, as before
    assert ros_environment({})['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in ros_environment({})
    # the launcher hands it to every node (--peers without --nodes: the whole graph here, reachable)
    specs, params = build_graph(GraphOptions(peers=['10.1.0.2']))
    launcher = Launcher(specs, params, tmp_path / 'run', env={}, peers=['10.1.0.2'])
    assert launcher.env['ROS_STATIC_PEERS'] == '10.1.0.2'
    assert launcher.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in Launcher(specs, params, tmp_path / 'run2', env={}).env


def test_peer_parsing():
    assert parse_static_peers('10.213.0.2') == ['10.213.0.2']
    assert parse_static_peers(' 10.0.0.1 , localhost') == ['10.0.0.1', 'localhost']


@pytest.mark.parametrize(
    ('text', 'needle'),
    [
        ('', 'comma-separated list'),
        ('10.0.0.1,,10.0.0.2', 'an empty entry'),
        ('10.0.0.300', 'each part in 0..255'),
        ('10.0.0', 'each part in 0..255'),
        ('10.0.0.1;10.0.0.2', 'host names (letters'),
        ('host_b', 'host names (letters'),
        ('-hostb', 'host names (letters'),
        ('fe80::1', 'IPv4 addresses'),
        ('239.255.0.1', 'not multicast'),
        ('0.0.0.0', 'not unspecified'),
        ('255.255.255.255', 'not broadcast'),
        ('10.0.0.1,10.0.0.1', "each peer once (got '10.0.0.1')"),
    ],
)
def test_bad_peers(text, needle):
    with pytest.raises(MaisacInputError, match='^--peers: ') as err:
        parse_static_peers(text)
    assert needle in str(err.value)


def test_a_peer_name_that_does_not_resolve(monkeypatch):
    def no_such_host(host, *args, **kwargs):
        raise socket.gaierror(socket.EAI_NONAME, 'Name or service not known')

    monkeypatch.setattr(socket, 'getaddrinfo', no_such_host)
    with pytest.raises(MaisacInputError, match="resolve to an IPv4 address .got 'hostb: "):
        parse_static_peers('hostb')


def test_a_peer_name_that_resolves_to_multicast(monkeypatch):
    monkeypatch.setattr(socket, 'getaddrinfo', lambda *a, **k: [(2, 1, 6, '', ('239.1.2.3', 0))])
    with pytest.raises(MaisacInputError, match="not multicast .got 'group = 239.1.2.3'"):
        parse_static_peers('group')
