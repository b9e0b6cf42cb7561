"""Wall time of one proposed design (rho = 0.5, Table I budgets) with and without fast evaluation.

* incremental : position sweeps as one batch, only the moved pulse's contribution recomputed
* batched     : position sweeps as one batch, every candidate's per-pulse model recomputed
* loop        : incremental and batched evaluation switched off - one candidate at a time
The first run uses two processes for the independent warm starts (as `maisac optimize` does on
this machine); the others one, so they compare the evaluation modes alone.
Target (issue 3): one proposed design <= 10 s on this 2-core machine.
Run: .venv/bin/python benchmarks/bench_design.py [--skip-loop]
"""

from __future__ import annotations

import argparse
import time

from maisac_ros.config import load_config
from maisac_ros.optim.optimizer import OptimizerOptions, optimize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--skip-loop', action='store_true', help='leave out the slow one-at-a-time run')
    parser.add_argument('--rho', type=float, default=0.5)
    args = parser.parse_args()
    config = load_config()
    runs = [('incremental', 2), ('incremental', 1), ('batched', 1)] + ([] if args.skip_loop else [('loop', 1)])
    rows = []
    for mode, workers in runs:
        started = time.perf_counter()
        design = optimize(config, 'proposed', args.rho, opts=OptimizerOptions(evaluation=mode, workers=workers))
        seconds = time.perf_counter() - started
        m = design.metrics
        label = f'{mode}, {workers} proc'
        rows.append((label, seconds, m['evaluations'], m['psi_eve'], m['sinr_bs_true'], m['feasible']))
        print(
            f'  {label:<20} {seconds:7.2f} s  {m["evaluations"]:7d} evaluations  Psi_E={m["psi_eve"]:.4f}  '
            f'SINR_BS={m["sinr_bs_true"]:.3f}  feasible={m["feasible"]}',
            flush=True,
        )
    base = rows[0][1]
    print(
        f'one proposed design at rho={args.rho:g} (Table I budgets): {base:.2f} s '
        f'(`maisac optimize` default: the R = {config.optimizer.random_starts} warm starts in parallel; '
        f'target <= 10 s: {"met" if base <= 10 else "NOT met"})'
    )
    one = rows[1][1]
    for label, seconds, *_ in rows[2:]:
        print(f'  {label} / incremental, 1 proc = {seconds / one:.1f}x slower')


if __name__ == '__main__':
    main()
