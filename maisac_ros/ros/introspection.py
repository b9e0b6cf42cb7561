"""Looking at a running graph without the ``ros2`` CLI: topics, messages as text, message rates.

* `graph_topics`: every topic a node sees, with its types and publisher / subscriber counts.
* `message_text`: a message as indented YAML-like text (``ros2 topic echo``), long arrays cut.
* `RateMeter`: arrival times in a sliding window -> rate and the period's min / max / std
  (``ros2 topic hz``). Pure Python and numpy, tested against straightforward formulas.
* `echo_qos`: the subscription QoS that matches a topic's publishers (reliable /
  transient-local only if every publisher offers it: `maisac_ros.ros.qos.subscription_qos`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    'STREAM_STOP_FACTOR',
    'STREAM_STOP_MIN_S',
    'RateMeter',
    'RateStats',
    'TopicEntry',
    'echo_qos',
    'format_rate',
    'graph_topics',
    'message_text',
]


@dataclass(frozen=True)
class TopicEntry:
    topic: str
    types: tuple[str, ...]
    publishers: int
    subscribers: int


def graph_topics(node: Any, exclude_node: bool = True) -> list[TopicEntry]:
    """Every topic ``node`` has discovered, sorted, with publisher / subscriber counts.

    With ``exclude_node`` the node's own endpoints are not counted (it has none unless it
    echoes), and the ROS-internal ``/rosout`` and ``/parameter_events`` are kept, as ros2 does.
    """
    own = node.get_name(), node.get_namespace()
    out = []
    for topic, types in sorted(node.get_topic_names_and_types()):
        pubs = node.get_publishers_info_by_topic(topic)
        subs = node.get_subscriptions_info_by_topic(topic)
        if exclude_node:
            pubs = [p for p in pubs if (p.node_name, p.node_namespace) != own]
            subs = [s for s in subs if (s.node_name, s.node_namespace) != own]
        out.append(TopicEntry(topic, tuple(types), len(pubs), len(subs)))
    return out


def echo_qos(node: Any, topic: str) -> Any:
    """A subscription QoS compatible with every publisher of ``topic`` (and its latched samples)."""
    from maisac_ros.ros.qos import subscription_qos

    offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
    return subscription_qos(offered or None, None)


# --------------------------------------------------------------------------------- text
def _scalar(value: Any) -> str:
    if isinstance(value, str):
        return repr(value) if (value == '' or value != value.strip() or ':' in value) else value
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bytes):
        return value.hex()
    return str(value)


def _is_message(value: Any) -> bool:
    return hasattr(value, 'get_fields_and_field_types')


def _lines(value: Any, indent: int, max_items: int) -> list[str]:
    pad = '  ' * indent
    out = []
    for name in value.get_fields_and_field_types():
        field = getattr(value, name)
        if _is_message(field):
            out.append(f'{pad}{name}:')
            out += _lines(field, indent + 1, max_items)
            continue
        if isinstance(field, (list, tuple, np.ndarray, bytes)) or type(field).__name__ == 'array':
            items = list(field)
            if items and _is_message(items[0]):
                out.append(f'{pad}{name}:')
                for item in items[:max_items]:
                    sub = _lines(item, indent + 2, max_items) or ['{}']
                    out.append(f'{pad}- ' + sub[0].lstrip())
                    out += sub[1:]
                if len(items) > max_items:
                    out.append(f'{pad}- ... ({len(items) - max_items} more, {len(items)} in all)')
                continue
            parts = [_scalar(v.item() if hasattr(v, 'item') else v) for v in items[:max_items]]
            if len(items) > max_items:
                parts.append(f'... ({len(items)} in all)')
            out.append(f'{pad}{name}: [{", ".join(parts)}]')
            continue
        out.append(f'{pad}{name}: {_scalar(field)}')
    return out


def message_text(msg: Any, max_items: int = 8) -> str:
    """A ROS message as YAML-like text; arrays show their first ``max_items`` items (0 = none)."""
    return '\n'.join(_lines(msg, 0, max_items))


# --------------------------------------------------------------------------------- rates
@dataclass(frozen=True)
class RateStats:
    """Of the last ``window`` messages: mean rate [Hz], period min / max / std [s]."""

    rate_hz: float
    min_s: float
    max_s: float
    std_s: float
    window: int  # messages in the window (periods = window - 1)
    total: int  # messages seen since the start


#: `RateMeter`: a silence longer than max(STREAM_STOP_MIN_S, STREAM_STOP_FACTOR x the longest
#: period seen within a stream) ends a stream: it is reported as stopped, and the next message
#: starts a new one (the silence is no period of either). The factor keeps the bursts of a lockstep
#: graph (one CPI, then the wait for the next design) one stream once one such wait was seen.
STREAM_STOP_MIN_S = 3.0
STREAM_STOP_FACTOR = 3.0


class RateMeter:
    """Arrival times in a sliding window of ``window`` messages (``ros2 topic hz --window``).

    rate = 1 / mean(period) over the window's ``window - 1`` periods; min, max and the
    (population) standard deviation of the periods. ``window=None`` keeps every arrival. Only
    periods between messages of one stream count: a silence longer than `stop_threshold_s`
    ends the stream (`stopped`), and a message after it starts a new one.
    """

    def __init__(
        self, window: int | None = 10000, stop_min_s: float = STREAM_STOP_MIN_S, stop_factor: float = STREAM_STOP_FACTOR
    ) -> None:
        if window is not None and window < 2:
            raise ValueError('a window needs at least 2 messages')
        self.times: deque[float] = deque(maxlen=window)
        self.total = 0
        self.stop_min_s = float(stop_min_s)
        self.stop_factor = float(stop_factor)
        self.longest_s = 0.0  # the longest period within a stream so far (stops excluded)
        self.streams = 0  # streams begun (a new one after each stop)

    def stop_threshold_s(self) -> float:
        """A silence longer than this ends the current stream [s]."""
        return max(self.stop_min_s, self.stop_factor * self.longest_s)

    def add(self, t: float) -> None:
        t = float(t)
        if self.times and t - self.times[-1] > self.stop_threshold_s():
            self.times.clear()  # the stream had stopped: this message starts a new one
        if not self.times:
            self.streams += 1
        else:
            self.longest_s = max(self.longest_s, t - self.times[-1])
        self.times.append(t)
        self.total += 1

    def silent_s(self, now: float) -> float | None:
        """Time since the last message [s] (None before the first)."""
        return now - self.times[-1] if self.times else None

    def stopped(self, now: float) -> bool:
        """The current stream has been silent longer than `stop_threshold_s`."""
        silent = self.silent_s(now)
        return silent is not None and silent > self.stop_threshold_s()

    def stats(self) -> RateStats | None:
        """Of the current stream's window; None until it holds two messages."""
        if len(self.times) < 2:
            return None
        periods = np.diff(np.asarray(self.times))
        mean = float(np.mean(periods))
        return RateStats(
            rate_hz=1.0 / mean if mean > 0 else float('inf'),
            min_s=float(np.min(periods)),
            max_s=float(np.max(periods)),
            std_s=float(np.std(periods)),
            window=len(self.times),
            total=self.total,
        )


def format_rate(stats: RateStats | None, topic: str) -> str:
    """One ``ros2 topic hz`` style line."""
    if stats is None:
        return f'{topic}: fewer than 2 messages so far'
    return (
        f'{topic}: average rate {stats.rate_hz:.3f} Hz  min {stats.min_s:.6f} s  max {stats.max_s:.6f} s  '
        f'std dev {stats.std_s:.6f} s  window {stats.window}  (messages {stats.total})'
    )
