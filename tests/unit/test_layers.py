"""The layout: no module imports from a layer above its own. (Every command that runs no node
works with rclpy and the ROS message packages not importable: tests/proc/test_commands_without_rclpy.py.)"""

from __future__ import annotations

import ast
from pathlib import Path

from maisac_ros.resources import project_root

REPO = project_root()
PACKAGE = REPO / 'maisac_ros'

#: Lowest first; a module may import from its own layer and the ones before it (maisac_ros/__init__.py).
LAYERS = (
    ('config', 'errors', 'paths', 'resources', 'yamlio'),
    ('model',),
    ('detectors',),
    ('simulation',),
    ('optim',),
    ('storage',),
    ('viz',),
    ('studies',),
    ('ros',),
    ('nodes',),
    ('commands',),
)
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _layer(module: str) -> str:
    """'maisac_ros.model.signals' -> 'model'."""
    return module.split('.')[1]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every maisac_ros import of a file, lazy ones inside functions included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith('maisac_ros.'):
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith('maisac_ros.')]
    return out


def test_every_module_is_in_a_layer():
    layers = {p.name if p.is_dir() else p.stem for p in PACKAGE.iterdir() if p.name != '__pycache__'}
    assert layers - {'__init__'} == set(RANK), 'a new folder or top-level module needs a place in LAYERS'


def test_no_import_from_a_higher_layer():
    upward = []
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(REPO).with_suffix('')
        here = '.'.join(rel.parts)
        if path.name == '__init__.py' and path.parent == PACKAGE:
            continue  # the package docstring
        for line, module in _imports(path):
            if RANK[_layer(module)] > RANK[_layer(here)]:
                upward.append(f'{rel}.py:{line} imports {module}')
    assert not upward, '\n'.join(upward)
