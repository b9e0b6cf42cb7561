"""The viz node takes the DD maps (the graph's largest messages, built only while subscribed) from
the start only when the recorder records their Images; then, and only then, the maps' writers wait
for it before CPI 0, so a recorded run has every CPI's images and an unrecorded one pays nothing
for them. (The node following live viewers: tests/ros/test_viz_topics.py.)"""

from __future__ import annotations

from maisac_ros.graph import topics
from maisac_ros.graph.build import GraphOptions, build_graph
from maisac_ros.graph.endpoints import parse_endpoints

EVE_MAP = topics.eve_dd_map('paper')


def _wiring(**options):
    _, params = build_graph(GraphOptions(detectors=['paper'], n_cpis=3, seed=1, **options))

    def waits_for(node: str, topic: str) -> list[str]:
        entries = params[node]['ros__parameters']['ready_subscribers']
        return parse_endpoints(entries, f'{node}.ready_subscribers').get(topic, [])

    return params['viz']['ros__parameters']['maps_from_start'], waits_for


def test_recorded_images_take_the_maps_from_the_start(tmp_path):
    from_start, waits_for = _wiring(record=tmp_path / 'run.mcap')
    assert from_start
    assert sorted(waits_for('bs_sensing', topics.BS_DD_MAP)) == ['recorder', 'viz']
    assert sorted(waits_for('eve_paper', EVE_MAP)) == ['recorder', 'viz']


def test_unwatched_images_leave_the_maps_to_whoever_watches():
    from_start, waits_for = _wiring()
    assert not from_start
    assert waits_for('bs_sensing', topics.BS_DD_MAP) == [] and waits_for('eve_paper', EVE_MAP) == []
    assert waits_for('eve_paper', topics.eve_detection('paper')) == ['monitor', 'viz']  # the scene needs them


def test_a_recorder_without_the_images_and_the_users_say(tmp_path):
    only_scene = {'recorder': {'topics': [topics.VIZ_SCENE, topics.BS_DD_MAP]}}
    from_start, waits_for = _wiring(record=tmp_path / 'run.mcap', set_params=only_scene)
    assert not from_start and waits_for('bs_sensing', topics.BS_DD_MAP) == ['recorder']
    from_start, waits_for = _wiring(set_params={'viz': {'maps_from_start': True}})
    assert from_start and waits_for('bs_sensing', topics.BS_DD_MAP) == ['viz']
