"""Host facts of fresh processes (`storage.host_facts`; NumPy and OpenBLAS make their choices at
import): the fingerprint follows the arithmetic (a process with NumPy's top SIMD target disabled,
another OpenBLAS core or glibc's libm without FMA gets another one), not the thread count."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

X86 = platform.machine() in ('x86_64', 'AMD64')


def facts_in(env: dict[str, str]) -> dict:
    """host_facts() of a fresh process with ``env`` added (NumPy's choices are made at import)."""
    code = 'import json; from maisac_ros.storage.host_facts import host_facts; print(json.dumps(host_facts()))'
    out = subprocess.run([sys.executable, '-c', code], env={**os.environ, **env}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.skipif(not X86, reason='x86-64 SIMD targets and OpenBLAS core types')
def test_the_fingerprint_follows_the_arithmetic_not_the_thread_count():
    here = facts_in({'OPENBLAS_NUM_THREADS': '2'})
    assert facts_in({'OPENBLAS_NUM_THREADS': '1'})['fingerprint'] == here['fingerprint']
    assert facts_in({'OPENBLAS_NUM_THREADS': '1'})['blas'][0]['num_threads'] == 1
    nehalem = facts_in({'OPENBLAS_CORETYPE': 'Nehalem'})
    assert {lib['architecture'] for lib in nehalem['blas']} == {'Nehalem'}
    if {lib['architecture'] for lib in here['blas']} != {'Nehalem'}:
        assert nehalem['fingerprint'] != here['fingerprint']
    in_use = here['numpy']['simd_dispatch_in_use']
    if not in_use:
        pytest.skip('NumPy runs its baseline only on this CPU: nothing to disable')
    no_fma = facts_in({'GLIBC_TUNABLES': 'glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4'})  # glibc's libm variants
    assert no_fma['environment']['GLIBC_TUNABLES'].endswith('-FMA4') and no_fma['fingerprint'] != here['fingerprint']
    fewer = facts_in({'NPY_DISABLE_CPU_FEATURES': in_use[-1]})
    assert in_use[-1] not in fewer['numpy']['simd_dispatch_in_use']
    assert fewer['fingerprint'] != here['fingerprint']
    assert fewer['environment']['NPY_DISABLE_CPU_FEATURES'] == in_use[-1]
