"""A one-line notice when numba compiles a module's kernels (the first process on a machine).

numba compiles a ``cache=True`` function once and then loads it from disk; the compilation is
tens of seconds in which a progress bar would stand still with no reason given. `notify_compiling`
listens to numba's compile events (``numba.core.event``: they fire for a compilation, not for a
load from the cache) and logs, once per process and module, what is being compiled and that it
happens once.
"""

from __future__ import annotations

import logging

from numba.core import event

__all__ = ['notify_compiling']

_log = logging.getLogger(__name__)


class _Notice(event.Listener):
    def __init__(self, module: str, what: str, seconds: str):
        self.module, self.what, self.seconds = module, what, seconds
        self.told = False

    def on_start(self, ev: event.Event) -> None:
        dispatcher = ev.data.get('dispatcher') if isinstance(ev.data, dict) else None
        func = getattr(dispatcher, 'py_func', None)
        if not self.told and getattr(func, '__module__', None) == self.module:
            self.told = True
            _log.warning(
                'numba compiles %s once on this machine (%s; later runs load it from its cache)',
                self.what,
                self.seconds,
            )

    def on_end(self, ev: event.Event) -> None:
        pass


def notify_compiling(module: str, what: str, seconds: str) -> None:
    """Log once when numba starts compiling a function of `module` (its ``__name__``)."""
    event.register('numba:compile', _Notice(module, what, seconds))
