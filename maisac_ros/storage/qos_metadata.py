"""rosbag2's ``offered_qos_profiles`` channel metadata (YAML) from QoS dicts."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import yaml

from maisac_ros.errors import MaisacInputError

_QOS_ENUMS = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown', 4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown', 4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown', 5: 'best_available'},
}


_QOS_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


#: rclpy's default publisher profile (depth 10, reliable, volatile); durations 0 = unspecified.
DEFAULT_QOS = {
    'history': 'keep_last',
    'depth': 10,
    'reliability': 'reliable',
    'durability': 'volatile',
    'deadline': 0,
    'lifespan': 0,
    'liveliness': 'automatic',
    'liveliness_lease_duration': 0,
    'avoid_ros_namespace_conventions': False,
}


def _qos_entry(profile: Mapping[str, Any]) -> dict[str, Any]:
    unknown = set(profile) - set(DEFAULT_QOS)
    if unknown:
        raise MaisacInputError('qos_profiles', f'keys among {sorted(DEFAULT_QOS)}', sorted(unknown))
    p = {**DEFAULT_QOS, **profile}
    out: dict[str, Any] = {}
    for key in DEFAULT_QOS:  # rosbag2's key order
        value = p[key]
        if key in _QOS_ENUMS:
            names = _QOS_ENUMS[key]
            if hasattr(value, 'value') and not isinstance(value, str):  # an rclpy enum
                value = value.value
            if isinstance(value, str):
                value = value.lower()
            elif int(value) in names:
                value = names[int(value)]
            if value not in names.values():
                raise MaisacInputError(f'qos_profiles.{key}', f'one of {sorted(names.values())}', p[key])
        elif key in _QOS_DURATIONS:
            if isinstance(value, Mapping):
                value = {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
            else:
                ns = int(value)  # nanoseconds
                value = {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
        elif key == 'depth':
            value = int(value)
        else:
            value = bool(value)
        out[key] = value
    return out


def qos_profiles_yaml(profiles: Iterable[Mapping[str, Any]]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML for a list of QoS dicts.

    Keys: history, depth, reliability, durability, deadline, lifespan, liveliness,
    liveliness_lease_duration, avoid_ros_namespace_conventions (missing ones take rclpy's
    defaults). Policies as rmw strings ('keep_last', 'reliable', 'transient_local', ...) or
    their rmw integer values; durations as ``{'sec', 'nsec'}`` or integer nanoseconds.
    """
    entries = [_qos_entry(p) for p in profiles]
    if not entries:
        return ''
    return yaml.safe_dump(entries, sort_keys=False, default_flow_style=False)
