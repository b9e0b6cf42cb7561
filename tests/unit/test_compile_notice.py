"""The one-line notice while numba compiles a module's kernels: once per module, only for a
compilation (a load from numba's cache, or another module's function, says nothing)."""

import logging

import numba

from maisac_ros.optim.compile_notice import notify_compiling


def test_a_compilation_is_told_once_per_module(caplog):
    notify_compiling(__name__, 'the test kernels', '~0 s')

    @numba.njit
    def first(x):
        return x + 1

    @numba.njit
    def second(x):
        return x * 2

    other = numba.njit(lambda x: x - 1)
    other.py_func.__module__ = 'somewhere.else'
    with caplog.at_level(logging.WARNING, logger='maisac_ros.optim.compile_notice'):
        assert other(1) == 0  # another module's function: nothing
        assert not caplog.records
        assert first(1) == 2 and first(2.5) == 3.5 and second(3) == 6  # three compilations, one notice
    assert [r.getMessage() for r in caplog.records] == [
        'numba compiles the test kernels once on this machine (~0 s; later runs load it from its cache)'
    ]
