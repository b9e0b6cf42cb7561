"""The facts of the host that change the numbers, recorded next to the config hash of a result.

The same seed and config give the same design to the last digit only with the same
floating-point code: NumPy picks its SIMD loops at import from the CPU's instruction sets
(``NPY_DISABLE_CPU_FEATURES`` removes some), OpenBLAS its kernels (``OPENBLAS_CORETYPE`` forces one),
glibc's libm - which NumPy's float64 exp, log, sin, cos outside its AVX-512 loops and complex exp
call - its FMA or plain variants (``GLIBC_TUNABLES=glibc.cpu.hwcaps=...``), and a last-digit
difference is amplified by the optimiser's path (`benchmarks/bench_pinning.py`:
Psi_E 8.62 .. 9.48 at rho = 0.5 on one machine, by instruction set alone). `host_facts` is what
`reproduce`, `sweep` and `evaluate --json` write beside their results: the CPU (model, SIMD
flags, cores), the NumPy SIMD targets in use, the BLAS libraries loaded (version, kernel
architecture, threads), NumPy / SciPy / Python / C library versions and the environment variables
that steer them. ``fingerprint`` hashes the parts that decide the arithmetic (not the CPU model,
the thread or core counts), so two results with one fingerprint were computed with the same code.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import sys
from functools import cache
from typing import Any

from maisac_ros.model.design import Design

__all__ = ['STEERING_VARIABLES', 'host_facts', 'with_host']

#: Environment variables that change which floating-point code runs, or how many threads run it.
STEERING_VARIABLES = (
    'NPY_DISABLE_CPU_FEATURES',
    'NPY_ENABLE_CPU_FEATURES',
    'OMP_NUM_THREADS',
    'MKL_NUM_THREADS',
    'MKL_CBWR',
    'GLIBC_TUNABLES',
)
#: CPU flags by which glibc's libm picks its variants (FMA / FMA4 / plain SSE2).
_LIBM_FLAGS = ('avx2', 'fma', 'fma4')
_SIMD_FLAG = re.compile(r'^(sse|ssse|avx|fma|f16c|amx|neon|asimd|sve)')


def _cpu() -> dict[str, Any]:
    """Model and SIMD flags from /proc/cpuinfo (Linux), else what `platform` says."""
    model: str = platform.processor() or platform.machine()
    flags: list[str] = []
    try:
        with open('/proc/cpuinfo') as fh:
            for line in fh:
                key, _, value = line.partition(':')
                key = key.strip()
                if key in ('model name', 'Model') and model in ('', platform.machine(), platform.processor()):
                    model = value.strip()
                elif key in ('flags', 'Features') and not flags:
                    flags = sorted(f for f in value.split() if _SIMD_FLAG.match(f))
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        usable = os.cpu_count() or 0
    return {
        'model': model,
        'machine': platform.machine(),
        'cores': os.cpu_count(),
        'usable_cores': usable,
        'simd_flags': flags,
    }


def _numpy() -> dict[str, Any]:
    import numpy as np

    info: dict[str, Any] = {'version': np.__version__}
    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    except ImportError:  # another NumPy layout: the version says enough
        return info
    info['simd_baseline'] = list(__cpu_baseline__)
    info['simd_dispatch_in_use'] = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    info['simd_dispatch_not_in_use'] = [t for t in __cpu_dispatch__ if not __cpu_features__.get(t)]
    try:
        blas = np.show_config(mode='dicts')['Build Dependencies']['blas']
        info['blas_build'] = blas.get('openblas configuration') or f'{blas.get("name")} {blas.get("version")}'
    except (KeyError, TypeError, ValueError):
        pass
    return info


def _blas() -> list[dict[str, Any]]:
    """Every BLAS/OpenMP library loaded (NumPy's and SciPy's own OpenBLAS), via threadpoolctl."""
    import scipy.linalg  # noqa: F401  (loads SciPy's BLAS, so it is listed too)
    from threadpoolctl import threadpool_info

    keys = ('internal_api', 'version', 'architecture', 'threading_layer', 'num_threads', 'prefix')
    libs = [{k: lib.get(k) for k in keys if k in lib} for lib in threadpool_info()]
    return sorted(libs, key=lambda lib: json.dumps(lib, sort_keys=True))  # the order they were loaded in: no fact


@cache
def _static_facts() -> dict[str, Any]:
    import scipy

    return {
        'python': f'{platform.python_implementation()} {platform.python_version()}',
        'platform': platform.platform(),
        'libc': ' '.join(platform.libc_ver()).strip(),
        'cpu': _cpu(),
        'numpy': _numpy(),
        'scipy': {'version': scipy.__version__},
    }


def host_facts() -> dict[str, Any]:
    """This process's host facts (a JSON-able dict; see the module's docstring).

    Returns
    -------
    dict with ``fingerprint`` (12 hex digits), ``python``, ``platform``, ``libc``, ``cpu`` (model, machine,
    cores, usable_cores, simd_flags), ``numpy`` (version, simd_baseline, simd_dispatch_in_use /
    _not_in_use, blas_build), ``scipy`` (version), ``blas`` (per library: internal_api, version,
    architecture, threading_layer, num_threads, prefix) and ``environment`` (the steering
    variables that are set: OPENBLAS_*, NPY_*_CPU_FEATURES, GLIBC_TUNABLES, OMP/MKL threads).
    """
    facts = dict(_static_facts())
    facts['blas'] = _blas()  # thread counts can change at run time (threadpoolctl)
    facts['environment'] = {
        k: v for k, v in sorted(os.environ.items()) if k in STEERING_VARIABLES or k.startswith('OPENBLAS_')
    }
    arithmetic = {
        'python': facts['python'],
        'libc': facts['libc'],
        'libm_flags': [f for f in _LIBM_FLAGS if f in facts['cpu']['simd_flags']],
        'glibc_tunables': facts['environment'].get('GLIBC_TUNABLES', ''),
        'machine': facts['cpu']['machine'],
        'numpy': facts['numpy'],
        'scipy': facts['scipy'],
        'blas': [
            {k: v for k, v in lib.items() if k in ('internal_api', 'version', 'architecture')} for lib in facts['blas']
        ],
    }
    facts['fingerprint'] = hashlib.sha256(json.dumps(arithmetic, sort_keys=True).encode()).hexdigest()[:12]
    return {'fingerprint': facts.pop('fingerprint'), **facts}


def with_host(design: Design, facts: dict[str, Any] | None = None) -> Design:
    """The design with ``metrics['host']`` = the fingerprint of the host that computed it (this
    one unless ``facts`` are given): a design file says where it came from, also when it is reused."""
    facts = host_facts() if facts is None else facts
    return design.with_metrics({**design.metrics, 'host': facts['fingerprint']})


if __name__ == '__main__':  # python -m maisac_ros.storage.host_facts: this host's facts
    json.dump(host_facts(), sys.stdout, indent=1)
    print()
