"""A rosbag2 bag folder written by an independent writer (the `rosbags` library, as
``ros2 bag record -s mcap`` lays one out: metadata.yaml format version 9 + .mcap files), from the
messages of one of our MCAP bags; split into several files, as rosbag2 splits a long recording
(``--max-bag-size``): each part written by rosbags, the folder's metadata.yaml listing them in
order."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import yaml

from maisac_ros.storage.reader import bag_topics, read_bag


def write_rosbag2_folder(source: Path, folder: Path, parts: int = 2) -> list[int]:
    """The messages of ``source`` (an MCAP file) as a rosbag2 bag folder of ``parts`` .mcap files
    (consecutive, equal numbers of messages); returns the messages per file."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    messages = list(read_bag(source))
    schemas = {t: v['schema'] for t, v in bag_topics(source).items()}
    bounds = [round(i * len(messages) / parts) for i in range(parts + 1)]
    metas, counts = [], []
    folder.mkdir(parents=True)
    for k in range(parts):
        part = folder.parent / f'.{folder.name}_{k}'
        chunk = messages[bounds[k] : bounds[k + 1]]
        with Writer(part, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connections = {}
            for m in chunk:
                if m.topic not in connections:
                    schema = schemas[m.topic]
                    connections[m.topic] = writer.add_connection(
                        m.topic,
                        m.msg_type,
                        msgdef=schema,
                        rihs01='RIHS01_' + hashlib.sha256(schema.encode()).hexdigest(),
                    )
                writer.write(connections[m.topic], m.log_time_ns, m.data)
        metas.append(yaml.safe_load((part / 'metadata.yaml').read_text())['rosbag2_bagfile_information'])
        for mcap in part.glob('*.mcap'):  # rosbags names it after its folder: .NAME_k.mcap
            shutil.move(str(mcap), str(folder / f'{folder.name}_{k}.mcap'))
        metas[-1]['relative_file_paths'] = [f'{folder.name}_{k}.mcap']
        for entry in metas[-1]['files']:
            entry['path'] = f'{folder.name}_{k}.mcap'
        shutil.rmtree(part)
        counts.append(len(chunk))
    info = dict(metas[0])
    info['relative_file_paths'] = [p for m in metas for p in m['relative_file_paths']]
    info['files'] = [f for m in metas for f in m['files']]
    info['message_count'] = sum(m['message_count'] for m in metas)
    topics: dict[str, dict] = {}
    for m in metas:
        for entry in m['topics_with_message_count']:
            name = entry['topic_metadata']['name']
            if name in topics:
                topics[name]['message_count'] += entry['message_count']
            else:
                topics[name] = dict(entry)
    info['topics_with_message_count'] = list(topics.values())
    start = min(m['starting_time']['nanoseconds_since_epoch'] for m in metas)
    end = max(m['starting_time']['nanoseconds_since_epoch'] + m['duration']['nanoseconds'] for m in metas)
    info['starting_time'] = {'nanoseconds_since_epoch': start}
    info['duration'] = {'nanoseconds': end - start}
    (folder / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
    return counts
