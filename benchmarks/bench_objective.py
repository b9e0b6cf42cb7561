"""Objective-ingredient throughput: one design, a 768-candidate position sweep, and a plain loop.

"Ingredients" = the expected BS map, Eve's maps at every grid point, and every surrogate
(SINR_BS, SINR_E per point, Psi_E, Delta's, Xi/Pi/Theta, DL SINR per pulse and user).

* single  : `design.analyse` of one design from its trajectories (all channels recomputed)
* loop    : the straightforward way to score a sweep - every candidate trajectory built in full
            and passed to `design.analyse` one at a time
* batch   : `optim.evaluator.Evaluator.sweep` - the whole sweep as one batch, only the moved pulse's
            channel vectors recomputed, Eve's 16 maps kept in shared-echo form
Targets (issue 2): batch >= 50x loop and >= 20 000 candidate evaluations/s.
Run: .venv/bin/python benchmarks/bench_objective.py
"""

from __future__ import annotations

import time

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse, initial_design
from maisac_ros.optim.evaluator import Evaluator, single_threaded_blas
from maisac_ros.optim.positions import all_moves
from maisac_ros.optim.stages import make_state, stage_spec


def best_rate(fn, n_items: int, repeats: int, min_seconds: float = 0.5) -> float:
    """Items per second, best of `repeats` timed runs (each at least min_seconds long)."""
    rates = []
    for _ in range(repeats):
        count, start = 0, time.perf_counter()
        while True:
            fn()
            count += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_seconds:
                break
        rates.append(count * n_items / elapsed)
    return max(rates)


def main() -> None:
    config = load_config()
    design = initial_design(config, 0.5, config.optimizer.seed)
    kernel = DDKernel.build(design.code, config.scenario)
    ev = Evaluator(config, design.code, 0.5)
    state = make_state(ev, stage_spec('hc'), design.w, design.p_tx, design.p_rx)
    moves = all_moves(state, config.optimizer.step_m)
    n = len(moves)

    def candidate(i: int) -> tuple[np.ndarray, np.ndarray]:
        return moves.apply(i, design.p_tx, design.p_rx)

    def loop() -> None:
        for i in range(n):
            p_tx, p_rx = candidate(i)
            analyse(design.w, p_tx, p_rx, config, kernel)

    # the batch and the loop must agree before their speeds mean anything
    batch = ev.sweep(state.pc, design.w, design.p_tx, design.p_rx, moves)
    for i in (0, n // 3, n - 1):
        ref = analyse(design.w, *candidate(i), config, kernel).surrogates
        assert np.isclose(batch.psi_eve[i], ref.psi_eve, rtol=1e-9), 'batch != loop'
        assert np.isclose(batch.sinr_bs_true[i], ref.sinr_bs_true, rtol=1e-9), 'batch != loop'

    single = best_rate(lambda: analyse(design.w, design.p_tx, design.p_rx, config, kernel), 1, 3)
    loop_rate = best_rate(loop, n, 2, min_seconds=0.1)
    batch_rate = best_rate(lambda: ev.sweep(state.pc, design.w, design.p_tx, design.p_rx, moves), n, 5)
    print(
        f'objective ingredients: BS map + {config.scenario.n_eve} Eve maps '
        f'({config.scenario.delay_bins.size}x{config.scenario.doppler_bins_hz.size}) + all surrogates'
    )
    print(f'  one design (design.analyse)          {single:10.0f} evaluations/s  ({1e6 / single:.0f} us each)')
    print(f'  per-candidate loop, {n} candidates  {loop_rate:10.0f} evaluations/s')
    print(
        f'  batched incremental sweep, {n}      {batch_rate:10.0f} evaluations/s  '
        f'({1e3 * n / batch_rate:.1f} ms per sweep)'
    )
    print(
        f'  batch / loop = {batch_rate / loop_rate:.1f}x   (target >= 50x; batch target >= 20000/s: '
        f'{"met" if batch_rate >= 20000 else "NOT met"})'
    )


if __name__ == '__main__':
    with single_threaded_blas():  # as the optimiser runs (see objective.single_threaded_blas)
        main()
