"""Run identity: which run a message belongs to, and what a run does with another run's messages.

Every maisac message carries ``string run_id`` right after its header (msg_defs/README.md).
`maisac launch`, `maisac demo` and the ros2 launch file give every node of one run the same
fresh id (`new_run_id`, the graph's shared ``run_id`` parameter), so two runs on one ROS domain
cannot mix: each node admits only messages of its own run and counts the others per run and
topic (`RunGate`); the consumers report the count in their CpiStatus (``foreign_messages``),
the monitor in its summary, the recorder in its report, and the launcher prints them.

A node started with ``run_id: ''`` (by hand, e.g. one more Eve detector) is *unbound*: it joins
the run of the first message it admits and from then on drops every other run's. A bag's
messages keep the id of the run that published them (bags recorded before run ids existed
read as run ``''``); the bag readers (`one_run`) take one run of a bag and count what they
skip.

The /maisac/ready announcement is a std_msgs/String: ``<node>@<run_id>`` (`ready_text`), or
the node name alone for an unbound node (ready to join any run).

Pure Python (no rclpy): nodes, the recorder, the bag readers and the launcher share it.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    'READY_SEPARATOR',
    'RUN_ID_FORM',
    'RunGate',
    'RunSelection',
    'is_run_id',
    'new_run_id',
    'one_run',
    'parse_ready',
    'ready_text',
]

#: Separates the node name from the run id in a /maisac/ready announcement ('@' is not valid in
#: a ROS name, so the split is unambiguous).
READY_SEPARATOR = '@'


def new_run_id(now: float | None = None) -> str:
    """A fresh run id: UTC start time and 6 random hex digits, e.g. ``20261215-004312-3fa2c1``.

    The random part comes from the OS (``os.urandom``), not from a seeded generator: it is an
    identity, not part of any result, and two runs started in the same second must differ.
    """
    stamp = time.strftime('%Y%m%d-%H%M%S', time.gmtime(time.time() if now is None else now))
    return f'{stamp}-{os.urandom(3).hex()}'


#: What a run id given by hand (``maisac launch --run-id``) may be: what `new_run_id` makes, or
#: any other short word a host's shell, a file name and a /maisac/ready text carry unchanged.
RUN_ID_FORM = '1 to 64 letters, digits, dots, dashes or underscores, starting with a letter or digit'
_RUN_ID = re.compile(r'[A-Za-z0-9][A-Za-z0-9._-]{0,63}')


def is_run_id(text: str) -> bool:
    """True if ``text`` has the form of `RUN_ID_FORM`."""
    return _RUN_ID.fullmatch(text) is not None


def ready_text(node: str, run_id: str) -> str:
    """The /maisac/ready payload of ``node`` (its fully-qualified name) in run ``run_id``."""
    return f'{node}{READY_SEPARATOR}{run_id}' if run_id else node


def parse_ready(text: str) -> tuple[str, str]:
    """A /maisac/ready payload -> (node name without the leading '/', run id or '')."""
    node, _, run_id = text.partition(READY_SEPARATOR)
    return node.strip().lstrip('/'), run_id.strip()


@dataclass
class RunGate:
    """The run a node belongs to, and the messages of other runs it dropped.

    ``run_id`` is the configured id; '' = unbound: the first admitted message binds the gate
    to its run. ``admit(run_id, topic)`` is True for a message of this run (the hot path: one
    string comparison) and counts it as foreign otherwise.
    """

    run_id: str = ''
    bound: bool = False
    foreign: int = 0  # messages of other runs dropped
    foreign_by_run: dict[str, int] = field(default_factory=dict)
    foreign_by_topic: dict[str, int] = field(default_factory=dict)
    joined: bool = False  # bound by a message (unbound at start), not by configuration

    def __post_init__(self) -> None:
        self.bound = bool(self.run_id)

    def admit(self, run_id: str, topic: str = '') -> bool:
        """True if a message of ``run_id`` belongs to this run (binding an unbound gate)."""
        if run_id == self.run_id and self.bound:
            return True
        if not self.bound:
            self.run_id, self.bound, self.joined = run_id, True, True
            return True
        self.foreign += 1
        self.foreign_by_run[run_id] = self.foreign_by_run.get(run_id, 0) + 1
        if topic:
            self.foreign_by_topic[topic] = self.foreign_by_topic.get(topic, 0) + 1
        return False

    def admits_ready(self, run_id: str) -> bool:
        """A /maisac/ready of ``run_id`` counts for this run: the same run, or an unbound node
        (ready to join any run). Does not bind the gate."""
        return not run_id or not self.bound or run_id == self.run_id

    def describe_foreign(self) -> str:
        """'' if nothing was dropped, else e.g. ``640 messages of run 2026...-3fa2c1 (/maisac/pulse 320, ...)``."""
        if not self.foreign:
            return ''
        runs = ', '.join(f'{_label(r)} {n}' for r, n in sorted(self.foreign_by_run.items()))
        topics = ', '.join(f'{t} {n}' for t, n in sorted(self.foreign_by_topic.items()))
        return f'{self.foreign} messages of other runs ({runs})' + (f'; by topic: {topics}' if topics else '')


def _label(run_id: str) -> str:
    return run_id or repr(run_id)


@dataclass
class RunSelection:
    """What `one_run` kept and skipped of a message stream."""

    run_id: str | None = None  # the run kept (None: no message carried a run id)
    kept: int = 0
    skipped: dict[str, int] = field(default_factory=dict)  # other run -> messages skipped

    @property
    def skipped_total(self) -> int:
        return sum(self.skipped.values())

    def describe(self) -> str:
        """'' for a single-run stream, else which run was kept and what was skipped."""
        if not self.skipped:
            return ''
        others = ', '.join(f'{_label(r)} ({n} messages)' for r, n in sorted(self.skipped.items()))
        return f'the bag holds {len(self.skipped) + 1} runs: used run {_label(self.run_id or "")}, skipped {others}'


def message_run_id(topic: str, msg: Any) -> str | None:
    """The run id of a decoded message (a ``run_id`` attribute, or a /maisac/ready text), or
    None if it carries none (another package's message)."""
    run_id = getattr(msg, 'run_id', None)
    if run_id is not None:
        return str(run_id)
    if topic.endswith('/ready') and isinstance(getattr(msg, 'data', None), str):
        return parse_ready(msg.data)[1] or None
    return None


def one_run(
    messages: Iterable[tuple[str, str, Any]], selection: RunSelection, run_id: str | None = None
) -> Iterator[tuple[str, str, Any]]:
    """The (topic, msg_type, message) triples of one run: ``run_id``, or the run of the first
    message that has one. Messages of maisac types recorded before run ids existed decode
    without the field: they form run ''. Messages that carry no run id (other packages, an
    unbound node's ready) pass. What is skipped is counted in ``selection``."""
    if run_id is not None:
        selection.run_id = run_id
    for topic, msg_type, msg in messages:
        found = message_run_id(topic, msg)
        if found is None and msg_type.startswith('maisac_msgs/'):
            found = ''  # a bag from before run ids
        if found is not None:
            if selection.run_id is None:
                selection.run_id = found
            elif found != selection.run_id:
                selection.skipped[found] = selection.skipped.get(found, 0) + 1
                continue
        selection.kept += 1
        yield topic, msg_type, msg
