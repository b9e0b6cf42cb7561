"""Warm replan latency per CPI: the paper method's warm start against the gradient method's replan.

Both go through `optim.warm.WarmReplanner.next` - the optimizer node's per-CPI step, including
the `design_report` feasibility check in the new scene and the fallback to the previous design.
Each method replans its own full design (rho = 0.5, seed 42) with the node's default budgets
(paper: one BCP iteration, Powell maxiter 10, one sweep; gradient: 3 L-BFGS iterations) in:

* static   : the scene does not move (the replan only re-polishes)
* moving   : target at (0, 2, 0) m/s, DL users at (0.5, 0, 0) m/s, one CPI = L T_r = 1.6 ms apart
* eve_grid : a new Eve uncertainty grid every CPI (the region drifts 5 mm per CPI in x and y)

Printed per method and scenario: wall-time latency median / p10 / p90 / max [ms], the share of
replans within one CPI (1.6 ms) and within 10 ms, the median CPU time (this process's: the part
the host's other load does not add), fallbacks (previous design kept), and Psi_E and SINR_BS of
the last design. Target (issue 14): gradient replan <= 10 ms median, feasible.
Then the gradient replan with fewer iterations (--also-iterations, default 1 2): how close to
one CPI it gets, and what it costs in fallbacks and Psi_E.
Run: .venv/bin/python benchmarks/bench_replan.py [--cpis 60] [--paper-cpis 15] [--also-iterations 1 2]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.model.scene import SceneMotion
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.warm import WarmBudget, WarmReplanner


def scenes(config, kind: str, n: int):
    """The configs of CPIs 1..n of a scenario."""
    sc = config.scenario
    cpi_s = sc.n_pulses * sc.pri_s
    if kind == 'static':
        return [config] * n
    if kind == 'moving':
        motion = SceneMotion(
            np.array([0.0, 2.0, 0.0]), np.array([[0.5, 0.0, 0.0]] * sc.k_dl), np.zeros((sc.k_ul, 3)), np.zeros(3), cpi_s
        )
        return [motion.config_at(config, k) for k in range(1, n + 1)]
    out = []
    for k in range(1, n + 1):
        grid = sc.eve_grid_m + np.array([0.005, 0.005, 0.0]) * k
        grid.setflags(write=False)
        out.append(replace(config, scenario=replace(sc, eve_grid_m=grid)))
    return out


def run(config, design, kind: str, n: int, iterations: int | None = None) -> dict:
    budget = WarmBudget() if iterations is None else WarmBudget(gradient_iterations=iterations)
    warm = WarmReplanner(config, 'proposed', 0.5, 42, budget)
    previous, seconds, cpu = design, [], []
    for config_k in scenes(config, kind, n):
        step = warm.next(previous, config_k)
        seconds.append(step.seconds)
        cpu.append(step.cpu_seconds)
        previous = step.design
    ms = np.array(seconds) * 1e3
    return {
        'ms': ms,
        'cpu_ms': np.array(cpu) * 1e3,
        'fallbacks': warm.fallbacks,
        'psi': previous.metrics['psi_eve'],
        'sinr_bs': previous.metrics['sinr_bs_true'],
        'feasible': previous.metrics['feasible'],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cpis', type=int, default=60, help='replans per scenario, gradient method')
    parser.add_argument('--paper-cpis', type=int, default=15, help='replans per scenario, paper method')
    parser.add_argument(
        '--also-iterations',
        type=int,
        nargs='*',
        default=[1, 2],
        help='gradient: also these warm_gradient_iterations (how close to one CPI it gets)',
    )
    args = parser.parse_args()
    results = {}
    for method, n in (('paper', args.paper_cpis), ('gradient', args.cpis)):
        config = load_config(overrides={'optimizer.method': method})
        design = optimize(config, 'proposed', 0.5, 42)
        print(
            f'{method}: full design Psi_E {design.metrics["psi_eve"]:.3f}, SINR_BS '
            f'{design.metrics["sinr_bs_true"]:.3f}; {n} warm replans per scenario',
            flush=True,
        )
        for kind in ('static', 'moving', 'eve_grid'):
            r = run(config, design, kind, n)
            results[method, kind] = r
            ms = r['ms']
            print(
                f'  {kind:<9} median {np.median(ms):8.2f} ms  p10 {np.percentile(ms, 10):8.2f}  p90 '
                f'{np.percentile(ms, 90):8.2f}  max {ms.max():8.2f}  <= 1.6 ms {np.mean(ms <= 1.6):4.0%}  '
                f'<= 10 ms {np.mean(ms <= 10):4.0%}  (CPU median {np.median(r["cpu_ms"]):7.2f} ms)  '
                f'fallbacks {r["fallbacks"]}/{ms.size}  '
                f'last: Psi_E {r["psi"]:.3f} SINR_BS {r["sinr_bs"]:.3f} feasible {r["feasible"]}',
                flush=True,
            )
    config = load_config(overrides={'optimizer.method': 'gradient'})
    design = optimize(config, 'proposed', 0.5, 42)
    for its in args.also_iterations:
        print(f'gradient, warm_gradient_iterations = {its}:')
        for kind in ('static', 'moving', 'eve_grid'):
            r = run(config, design, kind, args.cpis, its)
            ms = r['ms']
            print(
                f'  {kind:<9} median {np.median(ms):8.2f} ms  p90 {np.percentile(ms, 90):8.2f}  '
                f'<= 1.6 ms {np.mean(ms <= 1.6):4.0%}  (CPU median {np.median(r["cpu_ms"]):7.2f} ms)  '
                f'fallbacks {r["fallbacks"]}/{ms.size}  last: Psi_E {r["psi"]:.3f} feasible {r["feasible"]}',
                flush=True,
            )
    print('\npaper / gradient median latency:')
    for kind in ('static', 'moving', 'eve_grid'):
        p, g = np.median(results['paper', kind]['ms']), np.median(results['gradient', kind]['ms'])
        print(
            f'  {kind:<9} {p:8.1f} ms / {g:6.2f} ms = {p / g:5.0f}x   gradient vs one CPI (1.6 ms): {g / 1.6:.1f} CPIs'
        )
    kinds = ('static', 'moving', 'eve_grid')
    feasible = all(results['gradient', k]['feasible'] for k in kinds)
    for label, key in (('wall', 'ms'), ('CPU', 'cpu_ms')):
        worst = max(np.median(results['gradient', k][key]) for k in kinds)
        print(
            f'target (gradient warm replan <= 10 ms median, feasible), by {label} time: '
            f'{"met" if worst <= 10 and feasible else "NOT met"} (worst scenario median {worst:.2f} ms)'
        )


if __name__ == '__main__':
    main()
