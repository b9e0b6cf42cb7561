"""`maisac bag info | view | league` take a rosbag2 bag folder (metadata.yaml + .mcap files, in
the order of its relative_file_paths), as ``ros2 bag`` does (issue 18; before: 'must be an
existing file'). The folder is written by the `rosbags` library (tests/helpers/rosbag2_folders.py), and
read back by rosbags' own reader as a check of the folder; every figure equals the one of the
single MCAP file it was made from. A folder of .mcap files without metadata.yaml is one line."""

from __future__ import annotations

import json

import pytest

from maisac_ros.commands.main import main
from maisac_ros.resources import project_root
from maisac_ros.storage.bag_info import bag_info
from maisac_ros.storage.reader import bag_files, bag_topics, read_bag
from tests.helpers.rosbag2_folders import write_rosbag2_folder

SOURCE = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'


@pytest.fixture(scope='module')
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp('bags') / 'run_bag'
    counts = write_rosbag2_folder(SOURCE, out, parts=3)
    assert len(counts) == 3 and all(counts)
    return out


def test_the_folder_is_a_rosbag2_bag(folder):
    from rosbags.rosbag2 import Reader

    with Reader(folder) as reader:  # rosbags' own reader of the three files
        assert reader.message_count == sum(1 for _ in read_bag(SOURCE))
        assert [raw for _, _, raw in reader.messages()] == [m.data for m in read_bag(SOURCE)]


def test_messages_come_from_every_file_in_order(folder):
    files = bag_files(folder)
    assert [f.name for f in files] == [f'run_bag_{k}.mcap' for k in range(3)]
    ours = [(m.topic, m.data, m.log_time_ns) for m in read_bag(folder)]
    want = [(m.topic, m.data, m.log_time_ns) for m in read_bag(SOURCE)]
    assert ours == want
    assert {t: v['count'] for t, v in bag_topics(folder).items()} == {
        t: v['count'] for t, v in bag_topics(SOURCE).items()
    }


def test_bag_info_of_a_folder(folder, capsys, tmp_path):
    info, single = bag_info(folder), bag_info(SOURCE)
    assert info.messages == single.messages and info.start_ns == single.start_ns and info.end_ns == single.end_ns
    assert [(t.topic, t.msg_type, t.count) for t in info.topics] == [
        (t.topic, t.msg_type, t.count) for t in single.topics
    ]
    assert info.finalised and len(info.files) == 3
    assert main(['bag', 'info', str(folder), '--json', str(tmp_path / 'i.json')]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f'Bag folder:        {folder}\nFiles:             run_bag_0.mcap\n')
    assert f'Messages:          {single.messages}\n' in out
    assert json.loads((tmp_path / 'i.json').read_text())['messages'] == single.messages


def test_league_and_view_of_a_folder_equal_the_single_file(folder, tmp_path, capsys):
    for bag, name in ((SOURCE, 'single'), (folder, 'folder')):
        assert main(['league', str(bag), '-o', str(tmp_path / name), '--detectors', 'paper', 'ca_cfar']) == 0
    capsys.readouterr()
    single = json.loads((tmp_path / 'single' / 'league.json').read_text())
    ours = json.loads((tmp_path / 'folder' / 'league.json').read_text())
    single.pop('bag'), ours.pop('bag')
    assert ours == single
    assert main(['view', str(folder), '-o', str(tmp_path / 'f.rrd'), '--quiet']) == 0
    out = capsys.readouterr().out
    assert main(['view', str(SOURCE), '-o', str(tmp_path / 's.rrd'), '--quiet']) == 0
    out_single = capsys.readouterr().out
    assert out.splitlines()[0].split(': ', 1)[1] == out_single.splitlines()[0].split(': ', 1)[1]


def test_a_folder_without_metadata_is_one_line(folder, tmp_path, capsys):
    bare = tmp_path / 'bare'
    bare.mkdir()
    for f in bag_files(folder):
        (bare / f.name).write_bytes(f.read_bytes())
    for args in (['bag', 'info', str(bare)], ['view', str(bare), '-o', str(tmp_path / 'v.rrd')], ['league', str(bare)]):
        assert main(args) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert (
            'a folder with 3 .mcap files (run_bag_0.mcap, run_bag_1.mcap, run_bag_2.mcap) but no metadata.yaml' in line
        )
        assert 'pass one file, e.g.' in line
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert main(['bag', 'info', str(empty)]) == 2
    assert 'a folder without metadata.yaml or .mcap files' in capsys.readouterr().err
    assert not (tmp_path / 'v.rrd').exists() and not (tmp_path / 'bare_league').exists()
    # a listed file that is missing, and --recover with a folder
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text((folder / 'metadata.yaml').read_text())
    assert main(['bag', 'info', str(broken)]) == 2
    assert "metadata.yaml lists them) (got 'run_bag_0.mcap')" in capsys.readouterr().err
    assert main(['view', str(folder), '--recover', '-o', str(tmp_path / 'v.rrd')]) == 2
    assert '--recover: must be given with one MCAP file' in capsys.readouterr().err


def test_a_sqlite3_rosbag2_folder_is_one_line(tmp_path, capsys):
    """rosbag2's other storage (rosbags writes it too): named, with what is allowed."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    String = store.types['std_msgs/msg/String']
    bag = tmp_path / 'sqlite_bag'
    with Writer(bag, version=9) as writer:
        conn = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        writer.write(conn, 1, store.serialize_cdr(String(data='x'), 'std_msgs/msg/String'))
    assert main(['bag', 'info', str(bag)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (
        f'maisac bag info: error: BAG {bag}: must be a rosbag2 bag of MCAP files (storage_identifier: mcap) '
        "(got 'sqlite3 storage')"
    )
