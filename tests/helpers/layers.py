"""The package's layers (maisac_ros/__init__.py) as data: which folder is in which layer, which
layers must work without rclpy, and the ROS packages they may not import."""

from __future__ import annotations

from pathlib import Path

from maisac_ros.resources import project_root
from tests.helpers.tiers import ros_packages

REPO = project_root()
PACKAGE = REPO / 'maisac_ros'

#: Lowest first; a module may import from its own layer and the ones before it (maisac_ros/__init__.py).
LAYERS = (
    ('config', 'errors', 'paths', 'resources', 'yamlio'),
    ('model',),
    ('detectors',),
    ('simulation',),
    ('optim',),
    ('wire',),
    ('storage',),
    ('graph',),
    ('viz',),
    ('studies',),
    ('ros',),
    ('nodes',),
    ('commands',),
)
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}

#: The layers that must work without rclpy: every one below `ros`.
RCLPY_FREE = tuple(name for names in LAYERS[: RANK['ros']] for name in names)


def ros_package_names() -> list[str]:
    """The top-level import names of rclpy, the ROS message packages and every other package of
    the ROS wheels (tests/helpers/tiers.py), sorted."""
    return sorted(ros_packages())


def rclpy_free_modules() -> list[Path]:
    """Every source file of the rclpy-free layers."""
    out = []
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] in RCLPY_FREE or (len(rel.parts) == 1 and path.stem in RCLPY_FREE):
            out.append(path)
    return out
