"""The core's hot paths in two checkouts, interleaved in one run (before/after a change to the model).

Each round runs, in each checkout's own interpreter (``PYTHONPATH`` = the checkout, so the
before-checkout needs no venv of its own when its dependencies are this venv's) and alternating
which goes first, the same measurements with the default config (the paper's ideal world):

* objective : `design.analyse` of one design (evaluations/s) and a 768-candidate incremental
              `Evaluator.sweep` (candidates/s) - `bench_objective.py`'s single and batch figures
* gradient  : the gradient method's `forward` + `backward` at one design (evaluations/s)
* design    : (best of a few) one proposed design at rho = 0.5, paper method (one process; --paper-budget small:
              1 AO iteration a stage, or full: Table I) and gradient method (full budget) [s]
* monte_carlo : `monte_carlo` of one design, 800 trials [s]
* cpi       : `simulate_cpi` and `channel_cpi` of one CPI [ms]
All with BLAS single-threaded (as the optimiser's hot loops and every sweep task run).

Every figure is this process's CPU time (`time.process_time`: what the host's other load does
not add - on a shared 2-core host wall times of the same code spread by 2x), the best of a few
timed windows or repeats inside the run. Prints each run, the
medians per checkout and, for rates and times alike, "after takes X of before's time" (< 1: after
is faster). On a shared
machine the host's speed drifts, so only interleaved runs compare.

Run: .venv/bin/python benchmarks/bench_ab_core.py --before /path/to/other/checkout [--after .]
     [--rounds 5] [--paper-budget small|full] [--json out/bench_ab_core.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: One round of measurements in a checkout's interpreter, printed as JSON (only API both sides have).
RUNNER = r"""
import json, sys, time
import numpy as np
from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse, initial_design
from maisac_ros.optim.evaluator import Evaluator, single_threaded_blas
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.positions import all_moves
from maisac_ros.optim.smooth_surrogates import SurrogateModel, backward, forward
from maisac_ros.optim.stages import make_state, stage_spec
from maisac_ros.simulation.cpi import channel_cpi, simulate_cpi, transmit_cpi
from maisac_ros.simulation.monte_carlo import monte_carlo

budget = sys.argv[1]


def per_second(fn, items=1, seconds=0.3, windows=3):
    # best of `windows` timed windows: the host's other load only ever slows a window down
    fn()
    best = 0.0
    for _ in range(windows):
        count, start = 0, time.process_time()
        while time.process_time() - start < seconds:
            fn()
            count += 1
        best = max(best, count * items / (time.process_time() - start))
    return best


def seconds_of(fn, repeats=1):
    best = np.inf
    for _ in range(repeats):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


out = {}
config = load_config()
design = initial_design(config, 0.5, 42)
kernel = DDKernel.build(design.code, config.scenario)
with single_threaded_blas():
    out['analyse_per_s'] = per_second(lambda: analyse(design.w, design.p_tx, design.p_rx, config, kernel))
    ev = Evaluator(config, design.code, 0.5)
    state = make_state(ev, stage_spec('hc'), design.w, design.p_tx, design.p_rx)
    moves = all_moves(state, config.optimizer.step_m)
    out['sweep_candidates_per_s'] = per_second(
        lambda: ev.sweep(state.pc, state.w, state.p_tx, state.p_rx, moves), len(moves))
    model = SurrogateModel.build(config, design.code)
    adjoint = {'psi_eve': 1.0, 'delta_dom': 0.1, 'sinr_bs_true': 0.5, 'theta_bs': 0.1}
    out['gradient_per_s'] = per_second(
        lambda: backward(model, forward(model, design.w, design.p_tx, design.p_rx), adjoint))
with single_threaded_blas():  # as a sweep task runs: BLAS threads only add noise here
    paper = load_config(overrides={} if budget == 'full' else
                        {'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1}})
    out['paper_design_s'] = seconds_of(lambda: optimize(paper, 'proposed', 0.5), repeats=2 if budget == 'small' else 1)
    gradient = load_config(overrides={'optimizer.method': 'gradient'})
    out['gradient_design_s'] = seconds_of(lambda: optimize(gradient, 'proposed', 0.5), repeats=5)
    out['monte_carlo_800_s'] = seconds_of(lambda: monte_carlo(design, config, trials_per_point=50), repeats=7)
    eve = config.scenario.eve_grid_m[5]
    out['simulate_cpi_ms'] = 1e3 / per_second(lambda: simulate_cpi(design, config, eve, 7, 3))
    _, x = transmit_cpi(design, config, 7, 3)
    out['channel_cpi_ms'] = 1e3 / per_second(lambda: channel_cpi(x, design, config, eve, 7, 3))
print('RESULT ' + json.dumps(out), flush=True)
"""

RATES = ('analyse_per_s', 'sweep_candidates_per_s', 'gradient_per_s')


def measure(checkout: Path, budget: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env['PYTHONPATH'] = str(checkout)
    proc = subprocess.run(
        [sys.executable, '-c', RUNNER, budget], env=env, cwd=str(checkout), capture_output=True, text=True, check=False
    )
    for line in proc.stdout.splitlines():
        if line.startswith('RESULT '):
            return json.loads(line[len('RESULT ') :])
    raise RuntimeError(f'{checkout}: no result\n{proc.stderr[-2000:]}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--before', type=Path, required=True, help='the other checkout (its source tree)')
    parser.add_argument('--after', type=Path, default=ROOT)
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--paper-budget', choices=('small', 'full'), default='small')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {'before': [], 'after': []}
    for r in range(args.rounds):
        order = ('before', 'after') if r % 2 == 0 else ('after', 'before')
        for side in order:
            result = measure(getattr(args, side).resolve(), args.paper_budget)
            runs[side].append(result)
            print(f'round {r + 1} {side:6s} ' + '  '.join(f'{k}={v:.4g}' for k, v in result.items()), flush=True)
    print(f"\nmedians over {args.rounds} interleaved rounds (after takes X of before's time):")
    summary = {}
    for key in runs['before'][0]:
        b = float(np.median([run[key] for run in runs['before']]))
        a = float(np.median([run[key] for run in runs['after']]))
        time_ratio = b / a if key in RATES else a / b  # after's time per unit of work / before's
        ratios = [
            (rb[key] / ra[key] if key in RATES else ra[key] / rb[key])
            for rb, ra in zip(runs['before'], runs['after'], strict=True)
        ]
        summary[key] = {'before': b, 'after': a, 'time_ratio': time_ratio, 'per_round': ratios}
        print(
            f'  {key:24s} before {b:10.4g}  after {a:10.4g}  time after/before {time_ratio:.3f}  '
            f'(rounds {min(ratios):.3f}-{max(ratios):.3f})'
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'runs': runs, 'summary': summary}, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
