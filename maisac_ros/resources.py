"""Where the project's shipped files are: the checkout, or an installed share/maisac_ros.

`config/paper.yaml` (the scenario), `config/emulator.yaml` (ROS parameters) and the Fast DDS
profile ship in ``config/`` of a source checkout and in ``<prefix>/share/maisac_ros/config`` of
an install (colcon or pip); on a full ROS 2 install the ament index knows the share directory.
"""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = 'maisac_ros'


def checkout_root() -> Path | None:
    """Repository root when the package is imported from a git checkout, else None."""
    root = Path(__file__).resolve().parents[1]
    if (root / '.git').exists() and (root / PACKAGE).is_dir():
        return root
    return None


def project_root() -> Path:
    """The checkout root if running from one, else the current directory."""
    return checkout_root() or Path.cwd()


def shipped_config(name: str) -> Path | None:
    """``config/<name>`` of the checkout, else of the installed share directory; None if absent."""
    candidates = []
    root = checkout_root()
    if root is not None:
        candidates.append(root / 'config' / name)
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config' / name)
    try:  # on a full ROS 2 install the ament index knows the share directory
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config' / name)
    except Exception:
        pass
    return next((path for path in candidates if path.is_file()), None)


def require_shipped_config(name: str) -> Path:
    """`shipped_config`, or FileNotFoundError naming where it looked."""
    path = shipped_config(name)
    if path is None:
        raise FileNotFoundError(f'config/{name} not found in the checkout or share/{PACKAGE}')
    return path
