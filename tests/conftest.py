"""Fixtures shared by the core and the ROS tests."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

# The tests' own cache folder (design times the optimizer records, maisac_ros.storage.design_times):
# a test run neither reads nor writes the user's ~/.cache, and every process it starts inherits this.
os.environ['XDG_CACHE_HOME'] = tempfile.mkdtemp(prefix='maisac-test-cache-')


def _can_create_in(folder: Path) -> bool:
    probe = folder / f'.probe-{os.getpid()}'
    try:
        probe.touch()
    except OSError:
        return False
    probe.unlink()
    return True


@pytest.fixture()
def unwritable_dir(tmp_path):
    """A folder in which files cannot be created: a mode-0500 folder, or for root (whom modes do
    not stop) /sys, which refuses new files to everyone. Skips if neither is unwritable here."""
    folder = tmp_path / 'read_only'
    folder.mkdir()
    folder.chmod(0o500)
    try:
        if not _can_create_in(folder):
            yield folder
        elif Path('/sys').is_dir() and not _can_create_in(Path('/sys')):
            yield Path('/sys')
        else:
            pytest.skip('no unwritable folder on this machine (root without a read-only /sys)')
    finally:
        folder.chmod(0o700)
