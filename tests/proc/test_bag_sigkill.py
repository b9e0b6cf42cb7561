"""A bag writer killed with SIGKILL in a child process: `recover_bag` keeps the messages of its
complete chunks, exactly, and the ordinary reader refuses the unfinalised file. (The writer and
recovery of cut files: tests/wire/test_bag.py.)"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys

import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root
from maisac_ros.storage.reader import read_bag
from maisac_ros.storage.recovery import recover_bag

REPO = project_root()

CHILD = """
import pickle, sys, time
from maisac_ros.storage.writer import BagWriter
out, payloads, fast = sys.argv[1], pickle.load(open(sys.argv[2], 'rb')), sys.argv[3] == 'fast'
w = BagWriter(out, compression='zstd', chunk_size=600, sync_chunks=True, sync_thread=fast)
w.register_topic('/chat', 'std_msgs/msg/String')
write = w.message_writer('/chat') if fast else lambda data, t, _: w.write('/chat', data, t)
i = 0
while w.chunks_written < 3:
    write(payloads[i], i, i); i += 1
for _ in range(2):                        # these stay in the chunk in memory
    write(payloads[i], i, i); i += 1
assert w.chunks_written == 3 and w.pending_messages >= 2
print('READY', w.messages_written, w.chunks_written, i, flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize('path', ['write', 'fast'])
def test_recover_after_sigkill(tmp_path, path):
    payloads = [serialize_message(String(data=f'message number {i:04d} ' + 'x' * 40)) for i in range(200)]
    pfile = tmp_path / 'payloads.pkl'
    pfile.write_bytes(pickle.dumps(payloads))
    out = tmp_path / 'killed.mcap'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]))
    proc = subprocess.Popen(
        [sys.executable, '-c', CHILD, str(out), str(pfile), path],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        if not line.startswith('READY'):
            proc.wait(timeout=30)
            pytest.fail(f'writer child failed ({proc.returncode}): {proc.stderr.read()}')
        _, synced, chunks, written = line.split()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    synced, chunks, written = int(synced), int(chunks), int(written)
    assert 0 < synced < written
    msgs, report = recover_bag(out)
    assert [m.data for m in msgs] == payloads[:synced]
    assert [m.log_time_ns for m in msgs] == list(range(synced))
    assert {(m.topic, m.msg_type) for m in msgs} == {('/chat', 'std_msgs/msg/String')}
    assert report.complete_chunks == chunks and report.messages == synced
    assert not report.finalised and report.stop_reason == 'end of file'
    with pytest.raises(MaisacInputError, match='not finalised.*maisac recover'):
        list(read_bag(out))  # not finalised: the ordinary reader refuses it, and says what to do
