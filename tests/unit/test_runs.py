"""Run identity without ROS (storage/runs.py): run ids, the /maisac/ready text, the gate every
node puts in front of its inputs, and the bag readers' choice of one run."""

from __future__ import annotations

import re
import time
from types import SimpleNamespace

from maisac_ros.storage.runs import RunGate, RunSelection, new_run_id, one_run, parse_ready, ready_text


def test_run_ids_are_fresh_and_say_when():
    a, b = new_run_id(0.0), new_run_id(0.0)
    assert re.fullmatch(r'19700101-000000-[0-9a-f]{6}', a), a
    assert a != b  # the same second: the random part tells them apart
    before = time.time()
    now = new_run_id()
    after = time.time()
    # its date and time are now's (UTC, to the second)
    assert now[:15] in {time.strftime('%Y%m%d-%H%M%S', time.gmtime(t)) for t in (before, after)}, now


def test_ready_text_round_trip():
    assert ready_text('/channel', 'r1') == '/channel@r1'
    assert parse_ready('/channel@r1') == ('channel', 'r1')
    assert ready_text('/eve_paper', '') == '/eve_paper'  # an unbound node: its name alone
    assert parse_ready('/eve_paper') == ('eve_paper', '')
    assert parse_ready('/ns/recorder@2026-x') == ('ns/recorder', '2026-x')


def test_gate_admits_its_run_and_counts_the_others():
    gate = RunGate('A')
    assert gate.bound and not gate.joined
    assert gate.admit('A', '/maisac/pulse')
    assert not gate.admit('B', '/maisac/pulse')
    assert not gate.admit('B', '/maisac/obs/eve')
    assert not gate.admit('', '/maisac/pulse')  # an unbound publisher's message is not this run's
    assert gate.admit('A', '/maisac/pulse')
    assert gate.foreign == 3
    assert gate.foreign_by_run == {'B': 2, '': 1}
    assert gate.foreign_by_topic == {'/maisac/pulse': 2, '/maisac/obs/eve': 1}
    text = gate.describe_foreign()
    assert text.startswith('3 messages of other runs') and "'' 1" in text and 'B 2' in text
    assert RunGate('A').describe_foreign() == ''


def test_unbound_gate_joins_the_first_run():
    gate = RunGate('')
    assert not gate.bound
    assert gate.admits_ready('X') and gate.admits_ready('')  # ready does not bind
    assert not gate.bound
    assert gate.admit('X', '/maisac/probing_reference')
    assert gate.bound and gate.joined and gate.run_id == 'X'
    assert gate.admit('X', '/maisac/pulse') and not gate.admit('Y', '/maisac/pulse')
    assert gate.foreign_by_run == {'Y': 1}
    # a bag from before run ids: its messages are of run '', which an unbound gate joins too
    old = RunGate('')
    assert old.admit('', '/maisac/pulse') and old.bound and not old.admit('X', '/maisac/pulse')


def test_ready_counts_for_the_run_or_an_unbound_node():
    gate = RunGate('A')
    assert gate.admits_ready('A') and gate.admits_ready('')
    assert not gate.admits_ready('B')


def _msg(**fields):
    return SimpleNamespace(**fields)


def test_one_run_keeps_the_first_run_and_counts_the_rest():
    stream = [
        ('/maisac/ready', 'std_msgs/msg/String', _msg(data='/channel@B')),
        ('/maisac/pulse', 'maisac_msgs/msg/Pulse', _msg(run_id='B', cpi=0)),
        ('/maisac/pulse', 'maisac_msgs/msg/Pulse', _msg(run_id='A', cpi=0)),
        ('/maisac/ready', 'std_msgs/msg/String', _msg(data='/listener')),  # unbound: no run, kept
        ('/other', 'geometry_msgs/msg/Point', _msg(x=1.0)),  # another package: no run, kept
        ('/maisac/pulse', 'maisac_msgs/msg/Pulse', _msg(run_id='B', cpi=1)),
        ('/maisac/ready', 'std_msgs/msg/String', _msg(data='/channel@A')),
    ]
    sel = RunSelection()
    kept = list(one_run(stream, sel))
    assert [m[2] for m in kept] == [stream[0][2], stream[1][2], stream[3][2], stream[4][2], stream[5][2]]
    assert sel.run_id == 'B' and sel.kept == 5 and sel.skipped == {'A': 2}
    assert sel.describe() == 'the bag holds 2 runs: used run B, skipped A (2 messages)'
    sel_a = RunSelection()
    assert [m[2].cpi for m in one_run(stream, sel_a, run_id='A') if m[1].endswith('Pulse')] == [0]
    assert sel_a.skipped == {'B': 3}


def test_one_run_reads_a_bag_from_before_run_ids_as_run_empty():
    old = [('/maisac/pulse', 'maisac_msgs/msg/Pulse', _msg(cpi=k)) for k in range(3)]  # no run_id field
    sel = RunSelection()
    assert len(list(one_run(old, sel))) == 3
    assert sel.run_id == '' and not sel.skipped and sel.describe() == ''
    mixed = [*old, ('/maisac/pulse', 'maisac_msgs/msg/Pulse', _msg(run_id='new', cpi=9))]
    sel = RunSelection()
    assert len(list(one_run(mixed, sel))) == 3 and sel.skipped == {'new': 1}
    assert "used run ''" in sel.describe()
