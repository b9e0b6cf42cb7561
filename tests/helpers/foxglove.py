"""A real Foxglove WebSocket client for the tests: the official ``@foxglove/ws-protocol`` from the
npm registry, run by Node.js (`tests/helpers/foxglove_client.js`), and what it wrote, read back.

The packages are installed once into a cache folder (``MAISAC_NPM_CACHE``, default
``~/.cache/maisac/npm``), pinned; a test that needs them is skipped, saying why, only when node or
npm is not installed (an install that fails is a failure).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import shutil
import socket
import subprocess
from pathlib import Path
from typing import Any

import pytest

#: The client and the WebSocket implementation it runs on in Node.js 20 (no WebSocket built in).
PACKAGES = ('@foxglove/ws-protocol@0.8.0', 'ws@8.23.4')
CLIENT_SCRIPT = Path(__file__).with_name('foxglove_client.js')


def cache_dir() -> Path:
    root = os.environ.get('MAISAC_NPM_CACHE') or str(Path.home() / '.cache' / 'maisac' / 'npm')
    return Path(root) / ('foxglove-' + '-'.join(p.rsplit('@', 1)[1] for p in PACKAGES))


def ws_protocol_modules() -> Path:
    """The node_modules folder with `PACKAGES` (installed on first use); skips without node/npm."""
    node, npm = shutil.which('node'), shutil.which('npm')
    if node is None or npm is None:
        pytest.skip('node and npm are not installed: the Foxglove protocol-client test runs the npm client')
    target = cache_dir()
    modules = target / 'node_modules'
    target.mkdir(parents=True, exist_ok=True)
    with open(target / '.lock', 'w') as lock:  # one install at a time (pytest -n)
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not all((modules / p.rsplit('@', 1)[0] / 'package.json').is_file() for p in PACKAGES):
            r = subprocess.run(
                [npm, 'install', '--no-audit', '--no-fund', '--no-save', '--prefix', str(target), *PACKAGES],
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert r.returncode == 0, f'npm install {" ".join(PACKAGES)} failed: {r.stderr[-2000:]}'
    return modules


def free_port() -> int:
    """A TCP port nothing listens on now (the kernel's choice)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def start_client(
    modules: Path, port: int, out: Path, stop_topic: str, stop_count: int, timeout_s: float
) -> subprocess.Popen:
    """The npm client on ws://127.0.0.1:PORT, writing `out` (see foxglove_client.js)."""
    return subprocess.Popen(
        ['node', str(CLIENT_SCRIPT), f'ws://127.0.0.1:{port}', str(out), stop_topic, str(stop_count), str(timeout_s)],
        env={**os.environ, 'NODE_PATH': str(modules)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def read_client_output(path: Path) -> tuple[list[dict[str, Any]], list[tuple[str, int, bytes]]]:
    """(the advertised channels, [(topic, timestamp ns, CDR bytes)]) of what the client wrote."""
    channels: list[dict[str, Any]] = []
    messages = []
    for line in path.read_text().splitlines():
        item = json.loads(line)
        if 'channels' in item:
            channels += item['channels']
        else:
            messages.append((item['topic'], int(item['timestamp']), base64.b64decode(item['data'])))
    return channels, messages
