"""Detector plug-ins 'installed' into a folder without pip: a module and a dist-info with its
entry points, as the registry finds them (importlib.metadata on sys.path)."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

from maisac_ros.detectors.registry import ENTRY_POINT_GROUP
from maisac_ros.resources import project_root

EXAMPLE = project_root() / 'examples' / 'custom_detector'


def fake_dist(root: Path, dist: str, entry_points: dict[str, str]) -> None:
    """A dist-info for ``dist`` in ``root`` declaring ``entry_points`` (name -> module:object)."""
    info = root / f'{dist}-0.0.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {dist}\nVersion: 0.0\n')
    lines = [f'[{ENTRY_POINT_GROUP}]'] + [f'{k} = {v}' for k, v in entry_points.items()]
    (info / 'entry_points.txt').write_text('\n'.join(lines) + '\n')


def install_example(root: Path) -> Path:
    """examples/custom_detector 'installed' into ``root`` (its module and a dist-info from its
    pyproject); put ``root`` on sys.path (or PYTHONPATH) to use it."""
    project = tomllib.loads((EXAMPLE / 'pyproject.toml').read_text())['project']
    shutil.copy(EXAMPLE / 'example_det.py', root / 'example_det.py')
    fake_dist(root, project['name'].replace('-', '_'), project['entry-points'][ENTRY_POINT_GROUP])
    return root
