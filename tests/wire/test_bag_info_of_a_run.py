"""`maisac bag info` / `storage.bag_info` of a maisac run (the synthetic run of tests/helpers, its
typed messages serialised by rclpy): per-topic counts, types, profile and compression are what was
written. (Bags of mcap's own writer, finalised and not: tests/unit/test_bag_info.py.)"""

from __future__ import annotations

from maisac_ros.storage.bag_info import bag_info


def test_a_maisac_run(tmp_path):
    from tests.helpers.synthetic_run import synthetic_run

    run = synthetic_run(tmp_path / 'run.mcap', n_cpi=2)
    info = bag_info(run.bag)
    assert {t.topic: t.count for t in info.topics} == run.counts
    assert {t.topic: t.msg_type for t in info.topics} == {topic: ty for topic, ty, _ in run.published}
    assert info.profile == 'ros2' and info.compression == {'zstd': info.chunks}
