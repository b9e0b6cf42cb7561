"""player node / maisac replay: original timing at a rate factor, remapping, topic selection,
loop, waiting for subscribers, and rate 0 in lockstep with the consumers' CpiStatus."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from maisac_ros.resources import project_root

T0 = 1_700_000_000_000_000_000
#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


L = 16


def _obs(cpi: int, pulse: int):
    from maisac_msgs.msg import Observation

    from maisac_ros.ros.convert import complex_to_msg, header

    z = complex_to_msg(complex(cpi, pulse))
    return Observation(
        header=header(cpi * 0.0016 + pulse * 1e-4),
        cpi=cpi,
        pulse=pulse,
        n_pulses=L,
        observer='eve',
        observer_index=5,
        samples=z,
        combined=z,
        design_id='d0',
    )


def write_bag(path: Path, n_cpi: int, spacing_ns: int, with_status: bool = True) -> Path:
    """n_cpi CPIs of L Eve observations `spacing_ns` apart, a latched design, and per CPI the
    CpiStatus a consumer published after the CPI's last pulse."""
    from maisac_msgs.msg import CpiStatus, Design
    from rclpy.serialization import serialize_message

    from maisac_ros.ros.convert import header
    from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS, REPORT_QOS, qos_to_dict
    from maisac_ros.storage.writer import BagWriter

    with BagWriter(path) as w:
        w.register_topic('/maisac/design', 'maisac_msgs/msg/Design', qos_profiles=[qos_to_dict(DESIGN_QOS)])
        w.register_topic('/maisac/obs/eve', 'maisac_msgs/msg/Observation', qos_profiles=[qos_to_dict(PULSE_QOS)])
        w.register_topic('/maisac/cpi_status', 'maisac_msgs/msg/CpiStatus', qos_profiles=[qos_to_dict(REPORT_QOS)])
        w.write('/maisac/design', serialize_message(Design(design_id='d0')), T0)
        t = T0
        for cpi in range(n_cpi):
            for pulse in range(L):
                t += spacing_ns
                w.write('/maisac/obs/eve', serialize_message(_obs(cpi, pulse)), t)
            if with_status:
                w.write(
                    '/maisac/cpi_status',
                    serialize_message(
                        CpiStatus(
                            header=header(cpi * 0.0016),
                            cpi=cpi,
                            node='/eve',
                            pulses_expected=L,
                            pulses_received=L,
                            complete=True,
                        )
                    ),
                    t + spacing_ns // 2,
                )
    return path


class Player:
    def __init__(self, env, log: Path, *params: str):
        args = [sys.executable, '-m', 'maisac_ros.nodes.player', '--ros-args']
        for p in params:
            args += ['-p', p]
        self.log_path = log
        self.log = open(log, 'w')
        self.proc = subprocess.Popen(args, env=env, cwd=str(project_root()), stdout=self.log, stderr=subprocess.STDOUT)

    def wait(self, timeout=30.0) -> int:
        try:
            return self.proc.wait(timeout)
        finally:
            self.close()

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.log.close()

    def output(self) -> str:
        return self.log_path.read_text()


class Listener:
    """In-process subscriber recording (arrival time, message) per topic."""

    def __init__(self, context, topics: dict[str, type], name='replay_listener'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS

        self.node = rclpy.create_node(name, context=context)
        self.got: dict[str, list] = {t: [] for t in topics}
        for topic, cls in topics.items():
            qos = DESIGN_QOS if topic.endswith('design') else PULSE_QOS
            self.node.create_subscription(cls, topic, lambda m, t=topic: self.got[t].append((time.monotonic(), m)), qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.mark.timing_sensitive(reason="checks the replay's timing (rate) against wall time on a shared machine")
def test_rate_remap_selection_waits_for_subscriber(ros_env, rclpy_context, tmp_path):
    """Rate 2 halves the recorded 1.0 s; the player waits for the (late) subscriber."""
    from maisac_msgs.msg import Design, Observation

    bag = write_bag(tmp_path / 'b.mcap', n_cpi=3, spacing_ns=1_000_000_000 // 48)
    player = Player(
        ros_env,
        tmp_path / 'player.log',
        f'bag:={bag}',
        'rate:=2.0',
        "remap:=['/maisac/obs/eve:=/replay/obs/eve']",
        "exclude:=['/maisac/cpi_status']",
        "wait_for:=['/replay/obs/eve']",
        'wait_timeout_s:=30.0',
        'settle_s:=0.3',
    )
    try:
        time.sleep(2.0)  # the player is up and waiting: nobody listens yet
        assert player.proc.poll() is None
        lst = Listener(
            rclpy_context, {'/replay/obs/eve': Observation, '/maisac/design': Design, '/maisac/obs/eve': Observation}
        )
        try:
            assert lst.spin_until(lambda: len(lst.got['/replay/obs/eve']) == 3 * L)
            lst.spin_until(lambda: False, timeout=0.5)
        finally:
            lst.close()
        assert player.wait() == 0, player.output()
    finally:
        player.close()
    arrivals = lst.got['/replay/obs/eve']
    assert [(m.cpi, m.pulse) for _, m in arrivals] == [(c, p) for c in range(3) for p in range(L)]
    span = arrivals[-1][0] - arrivals[0][0]
    recorded = (3 * L - 1) / 48
    assert 0.8 * recorded / 2 < span < 1.3 * recorded / 2, span
    assert [m.design_id for _, m in lst.got['/maisac/design']] == ['d0']  # latched, not remapped
    assert lst.got['/maisac/obs/eve'] == []


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_loop_plays_again(ros_env, rclpy_context, tmp_path):
    from maisac_msgs.msg import Observation

    bag = write_bag(tmp_path / 'b.mcap', n_cpi=1, spacing_ns=5_000_000, with_status=False)
    lst = Listener(rclpy_context, {'/maisac/obs/eve': Observation})
    player = Player(
        ros_env,
        tmp_path / 'player.log',
        f'bag:={bag}',
        'rate:=1.0',
        'loop:=true',
        "topics:=['/maisac/obs/*']",
        'settle_s:=0.3',
    )
    try:
        assert lst.spin_until(lambda: len(lst.got['/maisac/obs/eve']) >= 3 * L)
        assert player.proc.poll() is None  # still looping
    finally:
        player.close()
        lst.close()
    pulses = [m.pulse for _, m in lst.got['/maisac/obs/eve']][: 3 * L]
    assert pulses == list(range(L)) * 3


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_rate0_lockstep_on_cpi_status(ros_env, rclpy_context, tmp_path):
    """Rate 0: CPI k+1 is sent only after the consumer reported CPI k (recorded marks)."""
    from maisac_msgs.msg import CpiStatus, Observation

    from maisac_ros.ros.qos import REPORT_QOS

    n_cpi = 5
    bag = write_bag(tmp_path / 'b.mcap', n_cpi=n_cpi, spacing_ns=50_000_000)  # 4 s recorded
    lst = Listener(rclpy_context, {'/maisac/obs/eve': Observation}, name='lockstep_consumer')
    status_pub = lst.node.create_publisher(CpiStatus, '/maisac/cpi_status', REPORT_QOS)
    reported: list[tuple[float, int]] = []

    def consume():
        """Report CPI k once all its pulses came, 0.2 s later (a slow consumer)."""
        per_cpi: dict[int, int] = {}
        for _, m in lst.got['/maisac/obs/eve']:
            per_cpi[m.cpi] = per_cpi.get(m.cpi, 0) + 1
        for cpi in sorted(per_cpi):
            if per_cpi[cpi] == L and cpi not in [c for _, c in reported]:
                time.sleep(0.2)
                status_pub.publish(
                    CpiStatus(cpi=cpi, node='/lockstep_consumer', pulses_expected=L, pulses_received=L, complete=True)
                )
                reported.append((time.monotonic(), cpi))
        return len(reported) == n_cpi

    player = Player(
        ros_env,
        tmp_path / 'player.log',
        f'bag:={bag}',
        'rate:=0.0',
        "wait_for:=['/maisac/obs/eve']",
        'settle_s:=0.5',
        'lockstep_timeout_s:=10.0',
    )
    try:
        assert lst.spin_until(consume, timeout=30)
        assert player.wait() == 0, player.output()
    finally:
        player.close()
        lst.close()
    assert 'lockstep on 5 CpiStatus marks' in player.output()
    arrivals = lst.got['/maisac/obs/eve']
    assert [(m.cpi, m.pulse) for _, m in arrivals] == [(c, p) for c in range(n_cpi) for p in range(L)]
    done = dict((c, t) for t, c in reported)
    for t, m in arrivals:  # nothing of CPI k+1 before CPI k was reported
        if m.cpi > 0:
            assert t > done[m.cpi - 1]
    # not timed: a CPI's 16 pulses, recorded 50 ms apart (0.75 s from first to last), come in a burst
    spans = [
        max(t for t, m in arrivals if m.cpi == c) - min(t for t, m in arrivals if m.cpi == c) for c in range(n_cpi)
    ]
    assert sorted(spans)[n_cpi // 2] < 0.75 / 2, spans


def test_cli_replay_rejects_bad_input(tmp_path, capsys):
    from maisac_ros.commands.main import main

    assert main(['replay', str(tmp_path / 'missing.mcap')]) == 2
    bag = write_bag(tmp_path / 'b.mcap', 1, 1000)
    assert main(['replay', str(bag), '--remap', 'nonsense']) == 2
    assert main(['replay', str(bag), '--rate', '-1']) == 2
    assert capsys.readouterr().err.count('maisac replay: error:') == 3


def test_replay_qos_from_metadata_and_fallback():
    from rclpy.qos import QoSDurabilityPolicy as D
    from rclpy.qos import QoSReliabilityPolicy as R

    from maisac_ros.nodes.player import qos_from_metadata
    from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS, qos_to_dict
    from maisac_ros.storage.qos_metadata import qos_profiles_yaml

    latched = qos_from_metadata({'offered_qos_profiles': qos_profiles_yaml([qos_to_dict(DESIGN_QOS)])})
    assert latched.durability == D.TRANSIENT_LOCAL and latched.depth == 1
    stream = qos_from_metadata({'offered_qos_profiles': qos_profiles_yaml([qos_to_dict(PULSE_QOS)])})
    assert stream.durability == D.VOLATILE and stream.depth >= 1024
    mixed = qos_from_metadata(
        {'offered_qos_profiles': qos_profiles_yaml([qos_to_dict(DESIGN_QOS), {'reliability': 'best_effort'}])}
    )
    assert mixed.reliability == R.BEST_EFFORT and mixed.durability == D.VOLATILE
    assert qos_from_metadata({}, DESIGN_QOS).durability == D.TRANSIENT_LOCAL  # no metadata
    assert qos_from_metadata({}).reliability == R.RELIABLE


def test_replay_says_at_once_what_it_waits_for_and_how_long(ros_env):
    """Issue 18: with nobody listening, `maisac replay` waited 10 s in silence before it sent
    (about 15 s in all). Now it says within a second what it waits for, for how long and the
    option; `--wait-timeout 0` plays at once."""
    bag = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'
    cmd = [sys.executable, '-m', 'maisac_ros.commands.main', 'replay', str(bag), '--rate', '20']
    proc = subprocess.Popen(cmd + ['--wait-timeout', '4'], env=ros_env, stderr=subprocess.PIPE, text=True)
    try:
        said = None
        for line in proc.stderr:
            if 'waiting up to' in line:
                said = line
                break
        said_at = time.monotonic()
        proc.communicate(timeout=60)
        ended_at = time.monotonic()
    finally:
        proc.kill()
    assert said is not None and 'waiting up to 4 s for a subscriber of any of the ' in said, said
    assert '(wait_timeout_s; maisac replay --wait-timeout S, 0 = play at once)' in said
    # said early in the wait (after ~0.5 s of it), not after it: most of the 4 s were still ahead
    # (measured from the line on, so a slow start-up of the process does not count)
    assert ended_at - said_at > 2.5, ended_at - said_at
    r = subprocess.run(cmd + ['--wait-timeout', '0'], env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and 'waiting up to' not in r.stderr and 'replayed ' in r.stdout, r.stderr


@pytest.mark.timing_sensitive(reason='asserts a wall-clock bound (stopped within 2.5 s of the signal)')
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_stopped_replay_says_what_it_replayed_and_exits_with_the_signal(ros_env, tmp_path, sig):
    """Ctrl-C or SIGTERM mid-replay: no traceback (rclpy's handler invalidated the context under a
    publish), no silent death (SIGTERM had no handler), no "replayed" success line; one line with
    what was replayed, the exit status 128 + the signal, and at once, even between two messages
    3 s apart at rate 1."""
    bag = write_bag(tmp_path / 'slow.mcap', n_cpi=1, spacing_ns=3_000_000_000, with_status=False)
    cmd = [sys.executable, '-m', 'maisac_ros.commands.main', 'replay', str(bag), '--wait-timeout', '0']
    proc = subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if '[player]: playing ' in line:
                break
        time.sleep(1.0)  # the design is out; the first observation is 3 s after it
        proc.send_signal(sig)
        signalled = time.monotonic()
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - signalled
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    assert 'Traceback' not in err and 'replayed' not in out, err
    last = err.strip().splitlines()[-1]
    name = signal.Signals(sig).name
    # the design, of the bag's 3 topics
    assert last == f'maisac replay: stopped by {name} after replaying 1 messages on 3 topics from {bag}', err
    assert took < 2.5, took
