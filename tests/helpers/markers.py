"""MarkerArray values as `maisac_ros.wire.cdr.encode` takes them (pure Python: any tier)."""

from __future__ import annotations


def points_as_messages(value: dict) -> dict:
    """The same MarkerArray value (`viz.standard_topics.scene_markers`) with every point, an (n, 3)
    array there, a list of ``{'x', 'y', 'z'}`` mappings (geometry_msgs/Point messages)."""
    markers = []
    for m in value['markers']:
        m = dict(m)
        if 'points' in m:
            m['points'] = [{'x': p[0], 'y': p[1], 'z': p[2]} for p in m['points'].tolist()]
        markers.append(m)
    return {'markers': markers}
