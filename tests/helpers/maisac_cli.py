"""The `maisac` command as the tests start it: this interpreter's, from the project root, in its
own session (a test stops the whole process group), its output captured as text."""

from __future__ import annotations

import subprocess
import sys

from maisac_ros.resources import project_root

MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']


def start_maisac(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    """``maisac ARGS`` started in the background (its stdout and stderr piped, as text)."""
    return subprocess.Popen(
        MAISAC + list(args),
        env=env,
        cwd=str(project_root()),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
