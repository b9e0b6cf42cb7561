"""The layout: no module imports from a layer above its own; no module below `ros` (the graph's
description and building, the messages on the wire, the core) imports rclpy or a ROS package.
(Each of them imports, and every command that runs no node works, with them unimportable:
tests/proc/test_commands_without_rclpy.py.)"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.helpers.layers import PACKAGE, RANK, RCLPY_FREE, REPO, rclpy_free_modules, ros_package_names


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


def test_the_rclpy_free_layers_are_the_lower_ones():
    assert {'wire', 'graph', 'storage', 'config'} <= set(RCLPY_FREE)
    assert not {'ros', 'nodes', 'commands'} & set(RCLPY_FREE)
    folders = {p.relative_to(PACKAGE).parts[0] for p in rclpy_free_modules()}
    assert {'wire', 'graph'} <= folders  # every module of those folders, not an empty glob
    assert len(rclpy_free_modules()) > 60
    assert {'rclpy', 'std_msgs', 'builtin_interfaces', 'maisac_msgs', 'rcl_interfaces'} <= set(ros_package_names())


def _optional_imports(tree: ast.AST) -> set[int]:
    """ids of the import statements in the body of a ``try`` that goes on without them (a handler
    of ImportError, ModuleNotFoundError or Exception): optional uses, e.g. the ament index."""
    optional = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Try):
            continue
        caught = [h.type for h in node.handlers]
        names = {n.id for t in caught if t is not None for n in ast.walk(t) if isinstance(n, ast.Name)}
        if None in caught or names & {'ImportError', 'ModuleNotFoundError', 'Exception'}:
            optional |= {
                id(n) for stmt in node.body for n in ast.walk(stmt) if isinstance(n, ast.Import | ast.ImportFrom)
            }
    return optional


def _ros_imports(path: Path, ros: set[str]) -> list[str]:
    """'file:line imports name' of every import of a ROS package in a file, lazy ones included
    (optional ones, in a ``try`` that goes on without them, not)."""
    tree = ast.parse(path.read_text())
    optional = _optional_imports(tree)
    found = []
    for node in ast.walk(tree):
        if id(node) in optional:
            continue
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        found += [f'{path}:{node.lineno} imports {n}' for n in names if n.split('.')[0] in ros]
    return found


def test_no_rclpy_below_ros():
    """No import of rclpy or a ROS package (lazy ones inside functions included; an optional one,
    which goes on without it, aside) in wire/, graph/ or any other layer below `ros`."""
    ros = set(ros_package_names())
    found = [f for path in rclpy_free_modules() for f in _ros_imports(path, ros)]
    assert not found, '\n'.join(found)


def test_the_rclpy_check_sees_a_lazy_import_but_not_an_optional_one(tmp_path):
    module = tmp_path / 'm.py'
    module.write_text(
        'import numpy\n\n\ndef f():\n    from rclpy.node import Node\n    import std_msgs.msg\n'
        'try:\n    import ament_index_python\nexcept ImportError:\n    pass\n'
        'try:\n    import rclpy\nfinally:\n    pass\n'
    )
    assert _ros_imports(module, set(ros_package_names())) == [
        f'{module}:5 imports rclpy.node',
        f'{module}:6 imports std_msgs.msg',
        f'{module}:12 imports rclpy',
    ]
