"""The graph split over two hosts: two network namespaces joined by a veth pair (made here, with
private addresses inside them only, removed at the end even on failure), one part of the graph
launched in each (`maisac launch --nodes ... --peers ...`), recorded on one side.

* The split run equals the single-host run of the same settings and seed: the same messages on
  every recorded topic (every field equal: the same designs, decisions, maps, link reports and
  pulse accounting), the same monitor results, nothing lost.
* The graph's traffic really crossed the veth (at least every Pulse's bytes from the bs_tx side,
  every DD map's bytes back) and not one multicast packet did.
* The discovery environments as Kilted's Fast DDS applies them, seen on the wire: the project's
  default (loopback) sends nothing to the other namespace; ``--peers`` sends unicast to the
  peer's participant ports only; ``SUBNET`` (the control) multicasts; ``OFF`` ignores the peers.

Runs as root (``ip netns`` and a raw socket); skipped only when the kernel refuses to create a
network namespace.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

from maisac_ros.graph.environment import ros_environment
from maisac_ros.resources import project_root
from maisac_ros.storage.ledger import report_path
from maisac_ros.storage.reader import decode_bag, read_bag

HERE = Path(__file__).resolve().parent
MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']
COUNTER = [sys.executable, str(HERE / 'packet_counter.py')]
ADDRESSES = ('10.213.0.1', '10.213.0.2')
N_CPIS = 6
#: the run id every part of the split run is launched with (and the single-host run, so that the
#: messages compare field by field: each carries its run id)
RUN_ID = 'multihost-test'
SEED = 7
DETECTORS = ('paper', 'ca_cfar')
#: the two parts: the BS transmitter side records, the other side senses and monitors
PART_TX = ('optimizer', 'bs_tx', 'recorder')
PART_RX = ('channel', 'eve_paper', 'eve_ca_cfar', 'bs_sensing', 'ue_rx', 'monitor', 'viz')
#: every setting both parts and the single-host run share (the same command line but --nodes,
#: --peers, --output): an instant first design, kept, in lockstep
SETTINGS = [
    'launch',
    '--cpis',
    str(N_CPIS),
    '--seed',
    str(SEED),
    '--detectors',
    *DETECTORS,
    '-p',
    'optimizer.initial_budget=init',
    '-p',
    'optimizer.reoptimize=false',
    '-p',
    'optimizer.require_feasible=false',
    '--quiet',
    '--timeout',
    '150',
]
#: Why the tests that start processes in the namespaces may be retried (tests/ros/conftest.py).
DISCOVERY_TIMING = (
    'static-peer discovery between the namespaces and the start-up of 11 processes on a loaded 2-core '
    "machine can exceed bs_tx's ready timeout or the run's --timeout"
)


class NamespacesRefused(Exception):
    """The kernel refused to create a network namespace."""


class VethPair:
    """Two emulated hosts: two network namespaces joined by a veth pair, ``ADDRESSES`` on its ends,
    loopback up in both and IPv6 off on the link (so the only packets on it are the ones the
    test's processes send).

    Every command runs in its namespace with a machine id of its own (``/etc/netns/NAME/machine-id``,
    which ``ip netns exec`` mounts over /etc/machine-id) and a private /dev/shm: Fast DDS takes a
    host's identity from /etc/machine-id and uses shared memory between participants of one host,
    so without both the two namespaces would be one host to it, and the graph's data could pass
    through the shared /dev/shm instead of the veth. ``close`` kills what still runs in them and
    deletes both namespaces (and with them the veth) and their /etc/netns entries.
    """

    ETC = Path('/etc/netns')
    #: ``ip netns exec NAME`` runs COMMAND in a mount namespace of its own: a tmpfs there is private
    PRIVATE_SHM = ('sh', '-c', 'mount -t tmpfs -o size=512m,mode=1777 maisac_test_shm /dev/shm && exec "$0" "$@"')

    def __init__(self, tag: str) -> None:
        self.names = (f'{tag}a', f'{tag}b')
        self.links = (f'{tag}a0', f'{tag}b0')
        self.made: list[str] = []
        self.made_etc = False

    @staticmethod
    def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
        done = subprocess.run(['ip', *args], capture_output=True, text=True)
        if check and done.returncode != 0:
            raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')
        return done

    def open(self) -> None:
        for name in self.names:
            self._ip('netns', 'del', name, check=False)  # a namespace a killed run left behind
            done = self._ip('netns', 'add', name, check=False)
            if done.returncode != 0:
                raise NamespacesRefused(done.stderr.strip())
            self.made.append(name)
        self.made_etc = not self.ETC.exists()
        for name in self.names:
            (self.ETC / name).mkdir(parents=True, exist_ok=True)
            (self.ETC / name / 'machine-id').write_text(uuid.uuid4().hex + '\n')
        a, b = self.names
        self._ip('link', 'add', self.links[0], 'netns', a, 'type', 'veth', 'peer', 'name', self.links[1], 'netns', b)
        for name, link, address in zip(self.names, self.links, ADDRESSES, strict=True):
            for key in ('all', 'default'):
                self.exec(name, ['sysctl', '-qw', f'net.ipv6.conf.{key}.disable_ipv6=1'], check=False)
            self._ip('-n', name, 'addr', 'add', f'{address}/24', 'dev', link)
            self._ip('-n', name, 'link', 'set', 'lo', 'up')
            self._ip('-n', name, 'link', 'set', link, 'up')

    def command(self, name: str, command: list[str]) -> list[str]:
        return ['ip', 'netns', 'exec', name, *self.PRIVATE_SHM, *command]

    def exec(self, name: str, command: list[str], check: bool = True, **kwargs) -> subprocess.CompletedProcess:
        kwargs.setdefault('capture_output', True)
        return subprocess.run(self.command(name, command), check=check, text=True, **kwargs)

    def popen(self, name: str, command: list[str], **kwargs) -> subprocess.Popen:
        return subprocess.Popen(self.command(name, command), **kwargs)

    def close(self) -> None:
        for name in self.made:
            for pid in self._ip('netns', 'pids', name, check=False).stdout.split():
                with contextlib.suppress(ProcessLookupError):  # only this test's processes live in them
                    os.kill(int(pid), signal.SIGKILL)
            self._ip('netns', 'del', name, check=False)
            shutil.rmtree(self.ETC / name, ignore_errors=True)
        if self.made_etc:
            with contextlib.suppress(OSError):
                self.ETC.rmdir()
        self.made = []


@pytest.fixture(scope='module')
def veth():
    pair = VethPair(f'mh{os.getpid() % 100000}')
    try:
        try:
            pair.open()
        except NamespacesRefused as refused:
            pytest.skip(f'the kernel refused to create a network namespace: {refused}')
        yield pair
    finally:
        pair.close()
    leftover = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert not any(name in leftover.split() for name in pair.names), leftover
    assert not any((VethPair.ETC / name).exists() for name in pair.names)


class Capture:
    """packet_counter.py on one end of the veth pair, from `start` until `stop` (its counts)."""

    def __init__(self, veth: VethPair, side: int, out: Path) -> None:
        self.out = out
        self.proc = veth.popen(veth.names[side], [*COUNTER, veth.links[side], str(out)])
        ready = Path(str(out) + '.ready')
        deadline = time.monotonic() + 10
        while not ready.exists():
            assert self.proc.poll() is None and time.monotonic() < deadline, 'the packet counter did not start'
            time.sleep(0.05)

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(10)
        return json.loads(self.out.read_text())


def metatraffic_ports(domain: int) -> set[int]:
    """The RTPS unicast discovery ports of a domain: 7400 + 250 d + 10 + 2 i, participants i = 0 .. 31."""
    return {7400 + 250 * domain + 10 + 2 * i for i in range(32)}


def user_data_ports(domain: int) -> set[int]:
    """The RTPS unicast user-data ports of a domain: 7400 + 250 d + 11 + 2 i, i = 0 .. 31."""
    return {port + 1 for port in metatraffic_ports(domain)}


def graph_info_ports() -> set[int]:
    """Where the participants' ROS graph information (/ros_discovery_info: node names and GIDs, the
    first writer of every participant) is sent, observed with Kilted's Fast DDS 3.2: UDP 7000 + i,
    whatever the domain (docs/multihost.md, Firewall)."""
    return set(range(7000, 7032))


def udp_ports(seen: dict[str, int]) -> set[int]:
    """The UDP destination ports of a packet counter's ``unicast`` entries (``a.b.c.d:port``)."""
    return {int(d.split(':')[1]) for d in seen if ':' in d}


# --------------------------------------------------------------------------- discovery settings
PROBE = (
    'import time, rclpy; from std_msgs.msg import String; rclpy.init(); '
    "n = rclpy.create_node('probe'); n.create_publisher(String, '/probe', 10); time.sleep(2.5)"
)


def _probe(veth: VethPair, tmp_path: Path, env: dict) -> dict:
    """One rclpy participant in namespace a for 2.5 s; what crossed to namespace b."""
    capture = Capture(veth, 1, tmp_path / 'probe.json')
    try:
        done = veth.exec(veth.names[0], [sys.executable, '-c', PROBE], env=env, check=False, timeout=60)
    finally:
        seen = capture.stop()
    assert done.returncode == 0, done.stderr
    return seen


def _env(ros_env: dict, **variables: str) -> dict:
    env = {k: v for k, v in ros_env.items() if k not in ('ROS_STATIC_PEERS', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    return {**env, **variables}


@pytest.mark.timing_sensitive(reason='one participant must send its discovery announcements within 2.5 s')
def test_discovery_settings_on_the_wire(veth, tmp_path, ros_env):
    domain = int(ros_env['ROS_DOMAIN_ID'])
    peer = ADDRESSES[1]
    # the project's default: loopback only - nothing reaches the other namespace
    default = _probe(veth, tmp_path, ros_environment(_env(ros_env)))
    assert default['multicast'] == {} and default['unicast'] == {} and default['broadcast'] == {}, default
    # --peers: unicast to the peer's discovery ports, no multicast
    peers = _probe(veth, tmp_path, ros_environment(_env(ros_env), peers=[peer]))
    assert peers['multicast'] == {} and peers['broadcast'] == {}, peers
    to_peer = {int(d.split(':')[1]) for d in peers['unicast'] if d.startswith(peer + ':')}
    assert to_peer and to_peer <= metatraffic_ports(domain), peers['unicast']
    # OFF ignores the static peers: nothing at all
    off = _probe(veth, tmp_path, _env(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE='OFF', ROS_STATIC_PEERS=peer))
    assert off['multicast'] == {} and off['unicast'] == {}, off
    # the control, last (its IGMP reports of leaving the group trail the process by up to a
    # second): SUBNET multicasts, even with the same static peer - so the counter sees multicast
    subnet = _probe(veth, tmp_path, _env(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_STATIC_PEERS=peer))
    assert subnet['multicast'].get(f'239.255.0.1:{7400 + 250 * domain}', 0) > 0, subnet
    assert {int(d.split(':')[1]) for d in subnet['unicast'] if d.startswith(peer + ':')} <= metatraffic_ports(domain)


# --------------------------------------------------------------------------- the split graph
def _launch(settings: list[str], run_dir: Path, bag: Path, summary: Path, *host: str) -> list[str]:
    return [
        *MAISAC,
        *settings,
        '--record',
        str(bag),
        '-p',
        f'monitor.summary_file={summary}',
        '--output',
        str(run_dir),
        *host,
    ]


def _wait(procs: dict[str, subprocess.Popen], logs: dict[str, Path], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for name, proc in procs.items():
        try:
            code = proc.wait(max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
            code = 'timeout'
        assert code == 0, f'{name}: {code}\n' + logs[name].read_text()[-4000:]


def _fields(value):
    """A decoded message as nested tuples of (field, value), lists as tuples: compared by value.
    (Not the CDR bytes: rclpy's serialiser leaves alignment padding uninitialised, so two equal
    typed messages can differ in their padding bytes.)"""
    if hasattr(value, '__slots__'):
        return tuple((name, _fields(getattr(value, name))) for name in value.__slots__)
    if isinstance(value, (list, tuple)):
        return tuple(_fields(v) for v in value)
    return value


def _by_topic(bag: Path) -> dict[str, list[tuple]]:
    """{topic: the decoded messages, sorted}: the order across publishers on a topic is not the graph's."""
    out: dict[str, list[tuple]] = defaultdict(list)
    for m in decode_bag(bag):
        out[m.topic].append(_fields(m.data))
    return {topic: sorted(data, key=repr) for topic, data in out.items()}


def _payload_bytes(bag: Path, topic_ends: tuple[str, ...]) -> int:
    """The CDR bytes of every message of the topics ending in one of ``topic_ends``."""
    return sum(len(m.data) for m in read_bag(bag) if m.topic.endswith(topic_ends))


def _comparable(summary: dict) -> dict:
    """The monitor's results without wall-clock arrival times and without its per-node pulse
    accounting: the monitor ends once every *result* of the last CPI is in, and the last CPI's
    CpiStatus reports may arrive after that on one host as on two (the bag holds them all: they
    are compared there)."""
    rows = [
        {**row, 'eve': {d: {k: v for k, v in e.items() if k != 'received_monotonic'} for d, e in row['eve'].items()}}
        for row in summary['per_cpi']
    ]
    return {**{k: v for k, v in summary.items() if k != 'nodes'}, 'per_cpi': rows}


@pytest.mark.timing_sensitive(reason=DISCOVERY_TIMING)
def test_split_graph_equals_single_host_run(veth, tmp_path, ros_env):
    cwd = str(project_root())
    # the single-host run: the whole graph on one host's loopback - namespace a's, where no other
    # process on this machine (another test session on the same domain) can reach it
    single = tmp_path / 'single'
    single.mkdir()
    log = single / 'launch.out'
    with open(log, 'w') as out:
        proc = veth.popen(
            veth.names[0],
            _launch(SETTINGS, single / 'run', single / 'run.mcap', single / 'summary.json', '--run-id', RUN_ID),
            env=ros_env,
            cwd=cwd,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        _wait({'single host': proc}, {'single host': log}, 180)

    # the split run: the sensing part in namespace b (started first), the transmitter part in a
    split = tmp_path / 'split'
    split.mkdir()
    bag, summary = split / 'run.mcap', split / 'summary.json'
    capture = Capture(veth, 1, split / 'wire.json')
    procs, logs, files = {}, {}, []
    try:
        for side, part in ((1, PART_RX), (0, PART_TX)):
            name = veth.names[side]
            logs[name] = split / f'{name}.out'
            files.append(open(logs[name], 'w'))
            host = ('--nodes', ','.join(part), '--peers', ADDRESSES[1 - side], '--run-id', RUN_ID)
            procs[name] = veth.popen(
                name,
                _launch(SETTINGS, split / f'run_{name}', bag, summary, *host),
                env=ros_env,
                cwd=cwd,
                stdout=files[-1],
                stderr=subprocess.STDOUT,
            )
        _wait(procs, logs, 180)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        for f in files:
            f.close()
        wire = capture.stop()

    # each part ran its nodes only, and bs_tx waited for the consumers and ready nodes of both
    for side, part in ((0, PART_TX), (1, PART_RX)):
        run_dir = split / f'run_{veth.names[side]}'
        assert sorted(p.stem for p in run_dir.glob('*.log')) == sorted(part)
        assert set(yaml.safe_load((run_dir / 'params.yaml').read_text())) == {'/**', *part}
    tx = yaml.safe_load((split / f'run_{veth.names[0]}' / 'params.yaml').read_text())['bs_tx']['ros__parameters']
    consumers = ['channel', *(f'eve_{d}' for d in DETECTORS), 'bs_sensing', 'ue_rx']
    assert tx['consumers'] == consumers and tx['ready_nodes'] == [*consumers, 'monitor', 'viz', 'recorder']

    # what each part said: the run, where the progress is, the summary on the monitor's host
    tx_out, rx_out = logs[veth.names[0]].read_text(), logs[veth.names[1]].read_text()
    for out in (tx_out, rx_out):
        assert f'run {RUN_ID};' in out and 'start every other part' not in out, out
    assert 'no monitor in this part' in tx_out and 'no monitor in this part' not in rx_out
    assert 'no progress' not in tx_out + rx_out and 'another maisac run' not in tx_out + rx_out
    assert f'bag {bag}: ' in tx_out and f'messages of run {RUN_ID} written' in tx_out, tx_out
    # the summary table, of the whole graph's settings (the optimizer's are the other host's)
    assert 'design: the B1 initialisation, then kept for every CPI' in rx_out and 'run complete' in rx_out, rx_out

    # the same messages on every topic (every field equal), nothing lost
    reference, got = _by_topic(single / 'run.mcap'), _by_topic(bag)
    assert sorted(got) == sorted(reference)
    for topic in reference:
        assert len(got[topic]) == len(reference[topic]), topic
        assert got[topic] == reference[topic], topic
    assert len(reference['/maisac/pulse']) == N_CPIS * 16
    assert len(reference['/maisac/cpi_status']) == N_CPIS * (3 + len(DETECTORS))  # 5 consumers

    # the same summary: decisions, BS detections, SINRs, pulse accounting with nothing lost
    ref_summary = json.loads((single / 'summary.json').read_text())
    split_summary = json.loads(summary.read_text())
    assert _comparable(split_summary) == _comparable(ref_summary)
    assert split_summary['cpis'] == N_CPIS
    assert all(node['pulses_lost'] == 0 and node['incomplete'] == 0 for node in split_summary['nodes'].values())
    statuses = defaultdict(set)
    for m in decode_bag(bag):
        if m.topic == '/maisac/cpi_status':
            assert m.data.complete and m.data.pulses_received == m.data.pulses_expected == 16, m.data
            statuses[m.data.node.lstrip('/')].add(m.data.cpi)
    assert statuses == {c: set(range(N_CPIS)) for c in consumers}

    # the graph's data crossed the veth (not a shared memory of one host), unicast only: every
    # message one part publishes and the other subscribes to, counted on the RTPS user-data ports
    assert wire['capture_drops'] == 0, 'the packet counter lost frames: its counts are not exact'
    assert wire['multicast'] == {} and wire['broadcast'] == {}, wire
    assert all(d.split(':')[0] in ADDRESSES for d in wire['unicast']), wire['unicast']
    domain = int(ros_env['ROS_DOMAIN_ID'])  # the ports docs/multihost.md tells a firewall to open

    def user_data_towards(address: str) -> int:
        return sum(
            n
            for dst, n in wire['bytes'].items()
            if dst.startswith(address + ':') and int(dst.split(':')[1]) in user_data_ports(domain)
        )

    to_sensing = _payload_bytes(bag, ('/maisac/pulse', '/maisac/dl_reference'))
    to_tx = _payload_bytes(bag, ('/maisac/obs/eve', '/maisac/obs/bs', '/maisac/obs/ue', '/dd_map', '/detection'))
    assert user_data_towards(ADDRESSES[1]) >= to_sensing, (wire['bytes'], to_sensing)
    assert user_data_towards(ADDRESSES[0]) >= to_tx, (wire['bytes'], to_tx)
    allowed = metatraffic_ports(domain) | user_data_ports(domain) | graph_info_ports()
    assert udp_ports(wire['unicast']) <= allowed, wire['unicast']


@pytest.mark.timing_sensitive(reason=DISCOVERY_TIMING)
def test_parts_of_different_run_ids_do_not_mix(veth, tmp_path, ros_env):
    """The two parts launched with different run ids are two runs: bs_tx hears the other part's
    nodes announce ready in another run, names them and gives up (exit 1) instead of starting;
    the monitor's part tells of the other run and is stopped by its --timeout; the bag holds
    only its run's messages and counts the other run's."""
    cwd = str(project_root())
    bag, summary = tmp_path / 'run.mcap', tmp_path / 'summary.json'
    procs, logs, files = {}, {}, []
    settings = [*SETTINGS[:-1], '25', '-p', 'bs_tx.ready_timeout_s=12']  # --timeout 25 (last of SETTINGS)
    try:
        for side, part, run_id in ((1, PART_RX, 'part-b'), (0, PART_TX, 'part-a')):
            name = veth.names[side]
            logs[name] = tmp_path / f'{name}.out'
            files.append(open(logs[name], 'w'))
            host = ('--nodes', ','.join(part), '--peers', ADDRESSES[1 - side], '--run-id', run_id)
            procs[name] = veth.popen(
                name,
                _launch(settings, tmp_path / f'run_{name}', bag, summary, *host),
                env=ros_env,
                cwd=cwd,
                stdout=files[-1],
                stderr=subprocess.STDOUT,
            )
        codes = {name: proc.wait(120) for name, proc in procs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        for f in files:
            f.close()
    tx_name, rx_name = veth.names
    tx_out, rx_out = logs[tx_name].read_text(), logs[rx_name].read_text()
    assert codes == {rx_name: 1, tx_name: 1}, (tx_out[-3000:], rx_out[-3000:])
    assert "'channel' announced ready in run 'part-b', not in this run 'part-a'" in tx_out, tx_out
    assert "never announced ready in this run 'part-a' (" in tx_out and "channel in run 'part-b'" in tx_out
    assert 'run part-b' in rx_out and 'another maisac run is on ROS_DOMAIN_ID' in rx_out, rx_out
    told = rx_out.split('another maisac run', 1)[1].splitlines()[0]
    assert '(run part-a: ' in told and told.endswith(
        'a part of this graph on another host, launch it with --run-id part-b'
    )
    assert 'recording to' not in rx_out.splitlines()[0] and 'recording to' in tx_out.splitlines()[0]
    report = json.loads(report_path(bag).read_text())
    assert report['run_id'] == 'part-a' and report['foreign'] > 0, report
    runs = {m.data.run_id if hasattr(m.data, 'run_id') else m.data.data.partition('@')[2] for m in decode_bag(bag)}
    assert runs == {'part-a'}  # maisac messages and /maisac/ready announcements (node@run)
