"""The launcher's watch on a run (maisac_ros/graph/watch.py) without ROS: which node a stall names
and why, the progress line, the refreshing terminal line, and the bag's account after a run. (The
/proc states of a real process stopped with SIGSTOP: tests/proc/test_watch_processes.py.)"""

from __future__ import annotations

import io
import json

from maisac_ros.commands.emulator import bag_account
from maisac_ros.graph.watch import RunWatch, StatusLine, WatchSettings, progress_text, stall_reason
from tests.helpers.progress import CONSUMERS, NOW
from tests.helpers.progress import progress as _progress

S = WatchSettings(stall_timeout_s=5.0)


def test_a_stopped_node_is_named_once_the_timeout_has_passed():
    p = _progress({c: 11 for c in CONSUMERS}, started=12, design=12)
    assert stall_reason(p, NOW, {'channel': 4.9}, {}, 0.0, S) is None
    why = stall_reason(p, NOW, {'channel': 5.2, 'ue_rx': 1.0}, {}, 0.0, S)
    assert why == (
        "node 'channel' has been stopped (SIGSTOP or SIGTSTP: process state T) for 5.2 s; "
        'it last reported CPI 11 (6.0 s ago)'
    )
    # before any CPI, too (a stopped node keeps the graph from starting), and the monitor itself
    assert "node 'monitor' has been stopped" in stall_reason(None, NOW, {'monitor': 9.0}, {}, 0.0, S)
    assert 'announced ready 30.0 s ago, nothing since' in stall_reason(
        _progress({c: -1 for c in CONSUMERS}), NOW, {'eve_paper': 6.0}, {}, 0.0, S
    )
    assert stall_reason(p, NOW, {'channel': 60.0}, {}, 60.0, WatchSettings(stall_timeout_s=0)) is None  # off
    # quiet for the timeout while a node has been stopped for less (the last progress came before
    # the stop): the stopped node is named, not the node the graph waits for
    lockstep = _progress({c: 11 for c in CONSUMERS}, started=11, design=11)
    why = stall_reason(lockstep, NOW, {'optimizer': 4.6}, {}, 5.1, S)
    assert why.startswith("node 'optimizer' has been stopped (SIGSTOP or SIGTSTP: process state T) for 4.6 s")


def test_lockstep_stall_names_the_node_the_run_waits_for():
    # CPI 12 started; the channel finished CPI 11 only: it is the one (upstream of the others)
    p = _progress({'channel': 11, 'eve_paper': 11, 'bs_sensing': 11, 'ue_rx': 11}, started=12, design=12)
    assert stall_reason(p, NOW, {}, {}, 4.0, S) is None  # quiet, but not for long enough
    why = stall_reason(p, NOW, {}, {'optimizer': 0.01}, 6.0, S)
    assert why.startswith("no progress for 6.0 s: waiting for 'channel' (CPI 12 not finished)")
    assert 'every node idle' in why
    # the channel is done, eve_paper is not
    p = _progress({'channel': 12, 'eve_paper': 11, 'bs_sensing': 12, 'ue_rx': 12}, started=12, design=12)
    why = stall_reason(p, NOW, {}, {'eve_paper': 0.97}, 6.0, S)
    assert "waiting for 'eve_paper' (CPI 12 not finished); it last reported CPI 11" in why
    assert 'CPU use over the last seconds: eve_paper 97 %' in why
    # everyone finished CPI 11, CPI 12 never started: no design 12 -> the optimizer
    p = _progress({c: 11 for c in CONSUMERS}, started=11, design=11)
    why = stall_reason(p, NOW, {}, {}, 6.0, S)
    assert "waiting for 'optimizer' (no design for CPI 12 (lockstep waits for it)); it last sent the design" in why
    assert why.endswith(' (--stall-timeout S waits longer, 0 never stops a run)')
    # a busy process is no proof of work (a spinning wait would be busy too): its heartbeats are
    assert stall_reason(p, NOW, {}, {'optimizer': 0.95}, 60.0, S) == (
        "no progress for 60.0 s: waiting for 'optimizer' (no design for CPI 12 (lockstep waits for it)); it last sent "
        'the design for CPI 11 (6.5 s ago); CPU use over the last seconds: optimizer 95 % '
        '(--stall-timeout S waits longer, 0 never stops a run)'
    )
    # design 12 is in but bs_tx did not start CPI 12
    p = _progress({c: 11 for c in CONSUMERS}, started=11, design=12)
    assert "waiting for 'bs_tx' (CPI 12 not started though its design is in); it last started CPI 11" in (
        stall_reason(p, NOW, {}, {}, 6.0, S)
    )


def _beat(what: str, advanced_ago: float, elapsed_s: float = 30.0, done: bool = False, detail: str = '') -> dict:
    """A heartbeat of a long computation in the monitor's progress file, its CPU time last
    advancing ``advanced_ago`` s ago."""
    return {
        'what': what,
        'detail': detail,
        'cpi': 12,
        'elapsed_s': elapsed_s,
        'cpu_s': elapsed_s * 0.4,
        'done': done,
        't': NOW - min(advanced_ago, 0.4),
        'advanced': NOW - advanced_ago,
    }


def test_a_node_whose_heartbeats_advance_is_busy_not_stalled():
    """The optimizer in a replan far longer than the timeout, at 40 % of a CPU (a busy host): not a
    stall while its heartbeats' CPU time advances; once it stops advancing for the timeout (stuck,
    or its thread waits), the stall names it with what it last did."""
    p = _progress({c: 11 for c in CONSUMERS}, started=11, design=11)
    p['activity'] = {'optimizer': _beat('replan of the design for CPI 12 (paper)', 0.6, detail='stage bcp 1')}
    assert stall_reason(p, NOW, {}, {'optimizer': 0.4}, 60.0, S) is None
    p['activity'] = {'optimizer': _beat('replan of the design for CPI 12 (paper)', 5.5, detail='stage bcp 1')}
    why = stall_reason(p, NOW, {}, {}, 60.0, S)
    assert "waiting for 'optimizer' (no design for CPI 12 (lockstep waits for it))" in why
    last = 'its last heartbeat (0.4 s ago): replan of the design for CPI 12 (paper), stage bcp 1 (30 s, CPU 12 s)'
    assert last in why
    # an activity that ended is not a computation; another node's beats do not excuse the optimizer
    p['activity'] = {'optimizer': _beat('replan', 0.5, done=True), 'eve_paper': _beat('map of CPI 12', 0.3)}
    assert stall_reason(p, NOW, {}, {}, 60.0, S) == (
        "no progress for 60.0 s: waiting for 'optimizer' (no design for CPI 12 (lockstep waits for it)); it last sent "
        'the design for CPI 11 (6.5 s ago); every node idle (--stall-timeout S waits longer, 0 never stops a run)'
    )
    # a consumer behind that is computing (a slow plug-in detector) is busy too
    p = _progress({'channel': 12, 'eve_paper': 11, 'bs_sensing': 12, 'ue_rx': 12}, started=12, design=12)
    p['activity'] = {'eve_paper': _beat('map and detection of CPI 12', 0.2)}
    assert stall_reason(p, NOW, {}, {}, 60.0, S) is None
    # a stopped node is named whatever its last beat said
    assert "node 'eve_paper' has been stopped" in stall_reason(p, NOW, {'eve_paper': 5.5}, {}, 60.0, S)


def test_free_mode_stall_names_the_consumer_behind():
    p = _progress({'channel': 40, 'eve_paper': 36, 'bs_sensing': 40, 'ue_rx': 40}, timing='free')
    assert "waiting for 'eve_paper' (behind the others at CPI 36)" in stall_reason(p, NOW, {}, {}, 6.0, S)
    p = _progress({c: 40 for c in CONSUMERS}, timing='free')
    assert "waiting for 'bs_tx' (no new CPI after CPI 40)" in stall_reason(p, NOW, {}, {}, 6.0, S)
    # a paced run's CPI period is added to the timeout
    assert stall_reason(p, NOW, {}, {}, 6.0, WatchSettings(5.0, quiet_s=3.0)) is None


def test_a_part_of_a_split_graph_judges_the_nodes_of_other_hosts_by_the_progress_only():
    """The monitor's host of a graph split over hosts (maisac launch --nodes) cannot see the
    processes of the other host, but their heartbeats cross: an optimizer computing over there is
    busy; one that sends no advancing beat is a stall after the timeout; a node of another host the
    run waits for is named as such."""
    here = [*CONSUMERS, 'monitor']
    p = _progress({c: 11 for c in CONSUMERS}, started=11, design=11)
    p['activity'] = {'optimizer': _beat('replan of the design for CPI 12 (gradient)', 0.5)}
    assert stall_reason(p, NOW, {}, {}, 61.0, S, local=here) is None  # computing over there
    del p['activity']
    why = stall_reason(p, NOW, {}, {}, 6.0, S, local=here)
    assert why.startswith("no progress for 6.0 s: waiting for 'optimizer' on another host (no design for CPI 12")
    assert '; every node of this host idle' in why
    assert stall_reason(p, NOW, {}, {}, 6.0, S, local=[*here, 'optimizer']) == (  # here: idle = stuck
        "no progress for 6.0 s: waiting for 'optimizer' (no design for CPI 12 (lockstep waits for it)); it last sent "
        'the design for CPI 11 (6.5 s ago); every node idle (--stall-timeout S waits longer, 0 never stops a run)'
    )
    p = _progress({c: 11 for c in CONSUMERS}, started=11, design=12)
    why = stall_reason(p, NOW, {}, {'channel': 0.2}, 6.0, S, local=here)
    assert "waiting for 'bs_tx' on another host (CPI 12 not started though its design is in)" in why
    assert 'CPU use over the last seconds: channel 20 %' in why
    # the other part (no monitor): no progress file, only its own stopped nodes
    assert stall_reason(None, NOW, {}, {}, 600.0, S, local=['optimizer', 'bs_tx']) is None
    assert "node 'bs_tx' has been stopped" in stall_reason(None, NOW, {'bs_tx': 6.0}, {}, 6.0, S, local=['bs_tx'])


def test_no_stall_before_cpis_flow_or_once_finished():
    waiting = {**_progress({c: -1 for c in CONSUMERS}), 'reported': {}, 'cpis_done': 0}
    assert stall_reason(waiting, NOW, {}, {}, 100.0, S) is None  # design 0 may take a full AO
    done = _progress({c: 19 for c in CONSUMERS}, started=19, design=20, finished=True)
    assert stall_reason(done, NOW, {}, {}, 100.0, S) is None


def test_progress_line():
    p = _progress({'channel': 11, 'eve_paper': 11, 'bs_sensing': 11, 'ue_rx': 10})
    p['reported']['ue_rx']['lost'] = 3
    p['latest'] = {'cpi': 11, 'eve': {'paper': 'dummy', 'ca_cfar': 'none'}, 'bs': True, 'sinr_dl': [0.31, 0.11]}
    p['foreign_total'] = 640
    assert progress_text(p, 8.04) == (
        'CPI 11/20 | 8.0 CPI/s | lost ue_rx 3 pulses | CPI 11: Eve ca_cfar=none paper=dummy, BS det, '
        'SINR 0.31 0.11 | 640 msgs of other runs dropped'
    )
    p.update(n_cpis=0, latest=None, foreign_total=0)
    p['reported']['ue_rx']['lost'] = 0
    assert progress_text(p, None) == 'CPI 11 | lost 0 pulses'
    starting = {**p, 'cpis_done': 0, 'reported': {}, 'ready': {'channel': 1.0, 'ue_rx': 2.0}}
    assert progress_text(starting, None) == (
        'starting: 2 nodes ready (channel, ue_rx); CPI 0 waits for them and design 0'
    )
    # the first design's full AO, while its heartbeats advance (not once they stopped, nor a short one)
    ao = _beat('first design: full AO of proposed at rho=0.5', 0.3, 41.6, detail='AO iteration 7 of at most 18')
    starting['activity'] = {'optimizer': ao, 'eve_paper': _beat('map', 0.2, elapsed_s=0.6)}
    assert progress_text(starting, None) == (
        'starting: 2 nodes ready (channel, ue_rx); CPI 0 waits for them and design 0 | optimizer: first design: '
        'full AO of proposed at rho=0.5, AO iteration 7 of at most 18 (42 s, CPU 17 s)'
    )
    starting['activity'] = {'optimizer': {**ao, 'advanced': NOW - 3.0}}
    assert progress_text(starting, None).endswith('waits for them and design 0')
    # held designs are counted in the line
    assert progress_text({**p, 'held': 3}, None) == 'CPI 11 | lost 0 pulses | 3 CPIs with a held design (late replans)'


def test_watch_logs_progress_every_n_cpis_and_tells_of_another_run(tmp_path):
    progress = tmp_path / 'progress.json'
    messages: list[str] = []
    watch = RunWatch(progress, WatchSettings(progress_every=5), StatusLine(io.StringIO(), tty=False), messages.append)
    watch.domain = '95'
    for done in range(13):
        p = _progress({c: done - 1 for c in CONSUMERS})
        if done == 7:
            p['other_runs'] = {'OTHER': ['channel', 'eve_paper']}
        progress.write_text(json.dumps(p))
        watch.tick([], 100.0 + done)
    lines = [m for m in messages if m.startswith('CPI')]
    assert [m.split(' |')[0] for m in lines] == ['CPI 5/20', 'CPI 10/20']
    assert '1.0 CPI/s' in lines[-1]
    told = [m for m in messages if 'another maisac run' in m]
    assert len(told) == 1 and 'ROS_DOMAIN_ID 95 (run OTHER: channel, eve_paper)' in told[0]


def test_status_line_keeps_other_output_above_it():
    out = io.StringIO()
    line = StatusLine(out, tty=True)
    line.show('CPI 3/20')
    line.write('[channel] hello\n')
    line.clear()
    line.write('after\n')
    assert out.getvalue() == '\r\x1b[KCPI 3/20' + '\r\x1b[K[channel] hello\nCPI 3/20' + '\r\x1b[K' + 'after\n'
    plain = io.StringIO()
    quiet = StatusLine(plain, tty=False)
    quiet.show('CPI 3/20')
    quiet.write('a line\n')
    assert plain.getvalue() == 'a line\n'


def test_bag_account(tmp_path):
    bag = tmp_path / 'run.mcap'
    assert bag_account(bag, None) == [f'no bag at {bag}: the recorder wrote nothing']
    bag.write_bytes(b'x')
    (tmp_path / 'run.mcap.counts').write_bytes(b'x')
    assert 'is not finalised' in bag_account(bag, None)[0] and f'maisac recover {bag}' in bag_account(bag, None)[0]
    report = {
        'run_id': 'R',
        'received': 300,
        'written': 300,
        'foreign': 25,
        'topics': {'/maisac/pulse': {'written': 150}},
    }
    (tmp_path / 'run.mcap.report.json').write_text(json.dumps(report))
    summary = {'nodes': {'channel': {'pulses_expected': 160}}}
    assert bag_account(bag, summary) == [
        f'bag {bag}: 300 messages of run R written of 300 received; 25 of other runs dropped',
        'the bag holds 150 of the 160 pulses the channel accounted for: 10 missing',
    ]
    summary['nodes']['channel']['pulses_expected'] = 150
    assert len(bag_account(bag, summary)) == 1
    # a recorder that never matched a publisher: the monitor received what the bag lacks
    summary.update(eve={'paper': {'cpis': 6}}, bs={'cpis': 6})
    summary['nodes']['channel']['cpis'] = 6
    report['topics'].update({'/maisac/bs/detection': {'written': 6}, '/maisac/cpi_status': {'written': 6}})
    (tmp_path / 'run.mcap.report.json').write_text(json.dumps(report))
    assert bag_account(bag, summary)[1:] == [
        'the bag holds 0 of the 6 /maisac/eve/paper/detection messages the monitor received: 6 missing'
    ]
