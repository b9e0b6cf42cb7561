"""Do the numbers depend on the CPU's instruction sets, and would pinning them make them identical?

NumPy picks its SIMD loops at import (X86_V2 baseline .. X86_V4 / AVX512_ICL here) and OpenBLAS its
kernels (``OPENBLAS_CORETYPE``: Nehalem .. Haswell .. SkylakeX); both change results in the last
digits, and the optimiser's path amplifies that. This script emulates hosts of several x86-64
levels on this one - each a child process with NumPy's higher targets disabled
(``NPY_DISABLE_CPU_FEATURES``) and the BLAS core that host would pick - and runs in each:

1. identity (one run each: the work is deterministic): one paper-method proposed design at
   rho = 0.5 (Table I budgets): Psi_E, a hash of (W, P_tx, P_rx), evaluations; and the analysis
   of benchmark 1 (maps and surrogates of a fixed design), hashed;
2. cost (``--rounds`` interleaved rounds on this host, medians of the per-round ratios against no
   pin): fixed work - `design.analyse` of one design and the batched 768-candidate sweep
   (bench_objective.py's figures) and the 800-trial Monte Carlo of benchmark 1 (`evaluate
   --trials 50`), single-threaded BLAS, per CPU second of the process (best of 5: on a shared
   host wall time measures the neighbours).

NumPy's float64 exp, log, sin, cos (outside its AVX-512 loops) and complex exp call glibc's libm,
which picks its own variants by CPU too (FMA or not: ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4``
emulates a CPU without FMA). A *pin* forces one level on every host that has it: ``v3`` = NumPy at
most X86_V3 (AVX2) + OpenBLAS Haswell (every AVX2 host has FMA, so libm agrees by itself),
``v2`` = NumPy at its X86_V2 baseline + OpenBLAS Nehalem + libm without FMA; ``v2 without the
libm pin`` shows what the last part is for. The script says, per pin, whether the results are
identical across the emulated hosts that support it, and its cost. The machine's own
``OPENBLAS_CORETYPE`` / ``NPY_DISABLE_CPU_FEATURES`` / ``GLIBC_TUNABLES`` are removed first ("auto").
Run: .venv/bin/python benchmarks/bench_pinning.py [--rounds 7]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time

NO_FMA = 'glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4'  # glibc's libm without its FMA variants (exp, log, sin, ...)
HOSTS = {  # what each kind of host would pick on its own: NumPy's targets, OpenBLAS's core, glibc's libm
    'this host (AVX512_ICL, OpenBLAS auto)': {},
    'Intel AVX-512 (AVX512_SKX, SkylakeX)': {'NPY_DISABLE_CPU_FEATURES': 'AVX512_ICL', 'OPENBLAS_CORETYPE': 'SkylakeX'},
    'AVX2 + FMA (X86_V3, Haswell)': {'NPY_DISABLE_CPU_FEATURES': 'X86_V4 AVX512_ICL', 'OPENBLAS_CORETYPE': 'Haswell'},
    'SSE4.2 (X86_V2, Nehalem, no FMA)': {
        'NPY_DISABLE_CPU_FEATURES': 'X86_V3 X86_V4 AVX512_ICL',
        'OPENBLAS_CORETYPE': 'Nehalem',
        'GLIBC_TUNABLES': NO_FMA,
    },
}
PINS = {  # the variables a pin sets, and the host levels that can run it
    'none': ({}, tuple(HOSTS)),
    'v3': (
        {'NPY_DISABLE_CPU_FEATURES': 'X86_V4 AVX512_ICL AVX512_SPR', 'OPENBLAS_CORETYPE': 'Haswell'},
        tuple(HOSTS)[:3],
    ),
    'v2': (
        {
            'NPY_DISABLE_CPU_FEATURES': 'X86_V3 X86_V4 AVX512_ICL AVX512_SPR',
            'OPENBLAS_CORETYPE': 'Nehalem',
            'GLIBC_TUNABLES': NO_FMA,
        },
        tuple(HOSTS),
    ),
    'v2 without the libm pin': (
        {'NPY_DISABLE_CPU_FEATURES': 'X86_V3 X86_V4 AVX512_ICL AVX512_SPR', 'OPENBLAS_CORETYPE': 'Nehalem'},
        tuple(HOSTS),
    ),
}
STEERING = ('NPY_DISABLE_CPU_FEATURES', 'OPENBLAS_CORETYPE', 'GLIBC_TUNABLES')


def environment(host: str, pin: str) -> dict[str, str]:
    """The child's environment: this one without its own steering variables ("auto"), then the
    host's, then the pin's (NumPy's disabled features are the union of both)."""
    env = {k: v for k, v in os.environ.items() if k not in STEERING}
    env.update(HOSTS[host])
    forced = PINS[pin][0]
    features = set(env.get('NPY_DISABLE_CPU_FEATURES', '').split()) | set(
        forced.get('NPY_DISABLE_CPU_FEATURES', '').split()
    )
    env.update(forced)
    if features:
        env['NPY_DISABLE_CPU_FEATURES'] = ' '.join(sorted(features))
    return env


def cpu_rate(fn, n_items: int, repeats: int, min_seconds: float = 0.3) -> float:
    """Items per CPU second of this process, best of `repeats` runs (each >= min_seconds of CPU):
    CPU time, not wall time, so that other work on a shared host weighs less."""
    rates = []
    for _ in range(repeats):
        count, start = 0, time.process_time()
        while time.process_time() - start < min_seconds:
            fn()
            count += 1
        rates.append(count * n_items / (time.process_time() - start))
    return max(rates)


def child(work: str) -> None:
    """The work (identity | cost), in this process's instruction sets; one JSON line."""
    import numpy as np
    import threadpoolctl

    from maisac_ros.config import load_config
    from maisac_ros.model.ddmap import DDKernel
    from maisac_ros.model.design import analyse, initial_design
    from maisac_ros.optim.evaluator import Evaluator, single_threaded_blas
    from maisac_ros.optim.optimizer import optimize
    from maisac_ros.optim.positions import all_moves
    from maisac_ros.optim.stages import make_state, stage_spec
    from maisac_ros.simulation.monte_carlo import monte_carlo

    def digest(*arrays) -> str:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:12]

    config = load_config()
    b1 = initial_design(config, 0.5, config.optimizer.seed)
    kernel = DDKernel.build(b1.code, config.scenario)
    out: dict = {'blas': sorted({i.get('architecture', '?') for i in threadpoolctl.threadpool_info()})}
    if work == 'identity':
        a = analyse(b1.w, b1.p_tx, b1.p_rx, config, kernel)
        d = optimize(config, 'proposed', 0.5)
        out.update(
            psi=float(d.metrics['psi_eve']),
            design=digest(d.w, d.p_tx, d.p_rx),
            evaluations=int(d.metrics['evaluations']),
            b1_analysis=digest(a.bs_map, a.eve_maps, a.surrogates.sinr_dl, a.surrogates.psi_eve),
            p_dummy=monte_carlo(d, config).probabilities()['p_eve_dummy'],
        )
    else:
        with single_threaded_blas():
            ev = Evaluator(config, b1.code, 0.5)
            state = make_state(ev, stage_spec('hc'), b1.w, b1.p_tx, b1.p_rx)
            moves = all_moves(state, config.optimizer.step_m)
            out['single_per_s'] = cpu_rate(lambda: analyse(b1.w, b1.p_tx, b1.p_rx, config, kernel), 1, 5)
            out['batch_per_s'] = cpu_rate(lambda: ev.sweep(state.pc, b1.w, b1.p_tx, b1.p_rx, moves), len(moves), 5)
            trials = config.evaluation.trials_per_point * config.scenario.n_eve
            out['monte_carlo_per_s'] = cpu_rate(lambda: monte_carlo(b1, config), trials, 5)
    print(json.dumps(out))


def run_child(work: str, env: dict[str, str]) -> dict:
    done = subprocess.run(
        [sys.executable, __file__, '--child', work], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


RATES = ('single_per_s', 'batch_per_s', 'monte_carlo_per_s')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=7, help='interleaved cost rounds (default 7)')
    parser.add_argument('--cost-only', action='store_true', help='skip the identity runs')
    parser.add_argument('--child', choices=('identity', 'cost'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return
    cases = [(pin, host) for pin, (_, hosts) in PINS.items() for host in hosts]
    ident: dict[tuple[str, str], dict] = {}
    for pin, host in [] if args.cost_only else cases:
        started = time.perf_counter()
        ident[(pin, host)] = res = run_child('identity', environment(host, pin))
        print(
            f'identity: pin {pin:<24} host {host:<38} Psi_E {res["psi"]!r:<20} design {res["design"]} '
            f'({time.perf_counter() - started:.0f} s)',
            flush=True,
        )
    here = next(iter(HOSTS))
    cost: dict[str, list[dict]] = {pin: [] for pin in PINS}
    for r in range(args.rounds):
        for pin in PINS:
            cost[pin].append(run_child('cost', environment(here, pin)))
        print(
            f'cost round {r + 1}/{args.rounds}: '
            + ', '.join(f'{pin} {cost[pin][-1]["batch_per_s"]:.0f}' for pin in PINS)
            + ' batched evaluations/s',
            flush=True,
        )
    print()
    if not args.cost_only:
        print(
            f'{"pin":<24}{"emulated host":<40}{"BLAS":<10}{"Psi_E":<21}{"design":<14}{"B1 analysis":<14}'
            f'{"evaluations":>12}{"P(dummy)":>10}'
        )
        for pin, host in cases:
            x = ident[(pin, host)]
            print(
                f'{pin:<24}{host:<40}{",".join(x["blas"]):<10}{x["psi"]!r:<21}{x["design"]:<14}'
                f'{x["b1_analysis"]:<14}{x["evaluations"]:>12}{x["p_dummy"]:>10.4f}'
            )
        print()
    base = cost['none']
    for pin, (_, hosts) in PINS.items():
        ratios = {k: [p[k] / b[k] for p, b in zip(cost[pin], base, strict=True)] for k in RATES}
        speed = ', '.join(
            f'{name} {statistics.median(ratios[k]):.2f}x ({min(ratios[k]):.2f}-{max(ratios[k]):.2f})'
            for name, k in zip(('single design', 'batched sweep', 'Monte Carlo'), RATES, strict=True)
        )
        same = ''
        if not args.cost_only:
            distinct = {
                (ident[(pin, h)]['psi'], ident[(pin, h)]['design'], ident[(pin, h)]['b1_analysis']) for h in hosts
            }
            same = (
                f'{"identical" if len(distinct) == 1 else "NOT identical"} across its {len(hosts)} emulated hosts '
                f'({len(distinct)} distinct results); '
            )
        print(f'pin {pin}: {same}speed on this host against no pin (median of {args.rounds} rounds, range): {speed}')


if __name__ == '__main__':
    main()
