"""Which disk a file is on, for the one line that says a write failed because it is full."""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ['FULL_ERRNOS', 'describe_disk', 'write_failure']

#: Write errors that mean "no room": the filesystem is full, a quota is exhausted, the file is
#: larger than the filesystem or RLIMIT_FSIZE allow.
FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def _size(n: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB', 'TiB'):
        if n < 1024 or unit == 'TiB':
            return f'{n:.0f} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    raise AssertionError('unreachable')


def _mount_point(path: Path) -> Path:
    path = path.absolute()
    while not os.path.ismount(path) and path != path.parent:
        path = path.parent
    return path


def describe_disk(path: str | os.PathLike) -> str:
    """``the filesystem at /mnt/x (tmpfs, 256.0 KiB, 0 B free)``: the mount point holding
    ``path``, its type and device (from /proc/self/mounts), its size and free space (statvfs)."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    mount = _mount_point(folder)
    kind = ''
    try:
        for line in Path('/proc/self/mounts').read_text().splitlines():
            device, point, fstype = (line.split() + ['', '', ''])[:3]
            if point == str(mount):
                kind = fstype if device in (fstype, 'none') else f'{fstype} on {device}'
    except OSError:
        pass
    try:
        st = os.statvfs(folder)
        figures = f'{_size(st.f_blocks * st.f_frsize)}, {_size(st.f_bavail * st.f_frsize)} free'
    except OSError:
        figures = 'size unknown'
    return f'the filesystem at {mount} ({kind + ", " if kind else ""}{figures})'


def write_failure(path: str | os.PathLike, err: OSError) -> str:
    """What a failed write of ``path`` means, in one clause: a full disk named by
    `describe_disk`, or the OS error."""
    if err.errno in FULL_ERRNOS:
        reason = 'the disk is full' if err.errno != errno.EFBIG else 'the file is larger than allowed'
        return f'{reason} ({err.strerror}): writing {path} on {describe_disk(path)}'
    return f'writing {path} failed: {err.strerror or err}'
