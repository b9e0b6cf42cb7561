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

With --before CHECKOUT (issue 21 §3): only the gradient replan, this checkout's code against
CHECKOUT's (e.g. ``git worktree add --detach /tmp/replan_old main``), interleaved in one run:
--rounds subprocesses each, alternating which goes first (the host's speed drifts by tens of per
cent within minutes, so only interleaved runs compare), each the full design and --cpis replans of
every scene under its own code (``sys.path`` puts the checkout first; this interpreter and its
packages). Printed per scene: the medians over rounds of the per-round median / p90 latency, the
ratio before / after, the share within one CPI, fallbacks, and the last design's Psi_E, SINR_BS and
min SINR_DL (margins over Gamma and gamma_k) and Eve's P(dummy) / P(true) in the last scene
(`simulation.monte_carlo`, --trials per grid point; both designs evaluated by this checkout's code).
Target (issue 21): gradient replan median <= 1.6 ms (one CPI) in the moving scene, Psi_E after 60
moving CPIs not below before's.
With --where: where a moving-scene gradient replan's time goes (this checkout, cProfile over the
60-CPI chain: per replan, the functions' cumulative time and share; the profiler adds its own
overhead to every call, most to the small ones, so read the shares, not the absolute times); with
--gradient-evaluations too, the replans of the compiled objective.
With --quality: what a budget costs over design seeds (--seeds, default 42 1 2 3 4): for each
warm_gradient_iterations of --budgets (default 1 2 3), the moving scene's chain of --cpis replans
from each seed's design, Psi_E of the design in force after the last CPI and its mean over the
CPIs, and the CPIs whose replan fell back (the previous design kept: infeasible in the new scene);
with --before, under that checkout's code too (a subprocess); with --gradient-evaluations, the
replans with each ``optimizer.gradient.evaluation`` from the same designs.
With --gradient-evaluations (issue 21 §3): the gradient replan with ``optimizer.gradient.evaluation``
numpy and compiled (`optim.gradient_kernel`), this checkout, in one process: both from the same full
design, --rounds rounds alternating which goes first, each chain run --repeats times; the same
table and target as --before (numpy's row first).
With --paper-evaluations numpy compiled: the paper method's rows once with each beam-block evaluation
(``optimizer.beam.evaluation``; the compiled one finds other designs of the method).
Run: .venv/bin/python benchmarks/bench_replan.py [--cpis 60] [--paper-cpis 15] [--also-iterations 1 2]
     [--paper-evaluations numpy compiled]
     .venv/bin/python benchmarks/bench_replan.py --before /tmp/replan_old [--rounds 3] [--repeats 3] [--trials 200]
     .venv/bin/python benchmarks/bench_replan.py --gradient-evaluations [--rounds 3] [--repeats 3]
     .venv/bin/python benchmarks/bench_replan.py --where
     .venv/bin/python benchmarks/bench_replan.py --quality [--before /tmp/replan_old | --gradient-evaluations]
         [--seeds ...] [--budgets ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.model.scene import SceneMotion
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.warm import WarmBudget, WarmReplanner
from maisac_ros.storage.design_file import save_design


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
        'design': previous,
    }


KINDS = ('static', 'moving', 'eve_grid')

#: One measurement under a checkout's code: the gradient replans of every scene, as JSON; the last
#: designs go to files in the directory of argv[3] (so both are evaluated by this checkout's code).
RUNNER = r"""
import json, sys
root, bench, out, n, repeats = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
iterations = int(sys.argv[6]) if sys.argv[6] else None  # None: the checkout's own default
sys.path[:0] = [root, bench]
import numpy as np
import maisac_ros
assert maisac_ros.__file__.startswith(root), maisac_ros.__file__
from bench_replan import KINDS, run
from maisac_ros.config import load_config
from maisac_ros.optim.optimizer import optimize
from maisac_ros.storage.design_file import save_design
config = load_config(overrides={'optimizer.method': 'gradient'})
design = optimize(config, 'proposed', 0.5, 42)
result = {}
for kind in KINDS:
    rs = [run(config, design, kind, n, iterations) for _ in range(repeats)]  # the same chain each time
    save_design(f'{out}.{kind}.npz', rs[0]['design'])
    result[kind] = {'ms': [r['ms'].tolist() for r in rs], 'cpu_ms': [r['cpu_ms'].tolist() for r in rs],
                    'fallbacks': rs[0]['fallbacks']}
print('RESULT ' + json.dumps(result), flush=True)
"""


def measure(checkout: Path, out: Path, n: int, repeats: int, iterations: int | None) -> dict:
    """One round of the gradient replans under ``checkout``'s code (a subprocess of this interpreter)."""
    bench = str(Path(__file__).resolve().parent)
    proc = subprocess.run(
        [sys.executable, '-c', RUNNER, str(checkout), bench, str(out), str(n), str(repeats), str(iterations or '')],
        capture_output=True,
        text=True,
        timeout=900,
    )
    lines = [line for line in proc.stdout.splitlines() if line.startswith('RESULT ')]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stderr[-3000:])
        raise SystemExit(f'bench_replan: the run under {checkout} failed (exit {proc.returncode})')
    return json.loads(lines[-1][len('RESULT ') :])


def last_scene_metrics(config, path: Path, kind: str, n: int, trials: int) -> dict:
    """The last design of a scene in that scene: SINR margins and Eve's outcome probabilities."""
    from maisac_ros.model.design import design_report
    from maisac_ros.simulation.monte_carlo import monte_carlo
    from maisac_ros.storage.design_file import load_design

    scene = scenes(config, kind, n)[-1]
    design = load_design(path, scene)
    report = design_report(design, scene)
    sen = scene.sensing
    sinr_dl = np.asarray(report['sinr_dl'])
    probabilities = monte_carlo(design, scene, trials_per_point=trials, seed=7).probabilities()
    return {
        'psi': report['psi_eve'],
        'sinr_bs_margin': report['sinr_bs_true'] / sen.sinr_bs_min - 1,
        'sinr_dl_margin': float(np.min(sinr_dl / sen.sinr_dl_min[None, :])) - 1,
        'feasible': report['feasible'],
        'p_dummy': probabilities['p_eve_dummy'],
        'p_true': probabilities['p_eve_true'],
    }


def _stats(rs: list[dict], key: str) -> dict:
    """Medians over rounds of: the median over all replans, the median over CPIs of each CPI's best
    of the repeats (a replan the host's other load delayed counts at its undelayed time), the p90."""
    runs = [np.asarray(r[key]) for r in rs]  # each (repeats, n)
    return {
        'median': float(np.median([np.median(x) for x in runs])),
        'best': float(np.median([np.median(x.min(axis=0)) for x in runs])),
        'p90': float(np.median([np.percentile(x, 90) for x in runs])),
        'cpi': float(np.median([np.mean(x <= 1.6) for x in runs])),
    }


def compare(before: Path, rounds: int, repeats: int, n: int, trials: int, iterations: int | None = None) -> None:
    """This checkout's gradient replan against ``before``'s, interleaved (see the module docstring)."""
    after = Path(__file__).resolve().parents[1]
    checkouts = {'before': before.resolve(), 'after': after}
    runs: dict[str, list[dict]] = {'before': [], 'after': []}
    config = load_config(overrides={'optimizer.method': 'gradient'})
    with tempfile.TemporaryDirectory(prefix='bench_replan_') as tmp:
        for r in range(rounds):
            order = ('before', 'after') if r % 2 == 0 else ('after', 'before')
            for label in order:
                res = measure(checkouts[label], Path(tmp) / f'{label}{r}', n, repeats, iterations)
                runs[label].append(res)
                moving = np.median(res['moving']['ms'])
                print(
                    f'round {r + 1}/{rounds} {label:<6} ({checkouts[label]}): moving median {moving:.2f} ms', flush=True
                )
        quality = {
            (label, kind): last_scene_metrics(config, Path(tmp) / f'{label}0.{kind}.npz', kind, n, trials)
            for label in runs
            for kind in KINDS
        }
    print_comparison(runs, quality, n, repeats, rounds, trials)


def compare_evaluations(rounds: int, repeats: int, n: int, trials: int) -> None:
    """The gradient replan with each ``optimizer.gradient.evaluation`` (numpy, compiled), this
    checkout, one process: the same full design (numpy's), then per round each evaluation's chains of
    every scene, alternating which goes first (the host's drift hits both alike)."""
    configs = {
        label: load_config(overrides={'optimizer.method': 'gradient', 'optimizer.gradient.evaluation': label})
        for label in ('numpy', 'compiled')
    }
    design = optimize(configs['numpy'], 'proposed', 0.5, 42)
    run(configs['compiled'], design, 'static', 2)  # the kernel compiled (or loaded from numba's cache) first
    runs: dict[str, list[dict]] = {label: [] for label in configs}
    with tempfile.TemporaryDirectory(prefix='bench_replan_') as tmp:
        for r in range(rounds):
            order = ('numpy', 'compiled') if r % 2 == 0 else ('compiled', 'numpy')
            for label in order:
                result = {}
                for kind in KINDS:
                    rs = [run(configs[label], design, kind, n) for _ in range(repeats)]
                    if r == 0:
                        save_design(Path(tmp) / f'{label}.{kind}.npz', rs[0]['design'])
                    result[kind] = {
                        'ms': [x['ms'].tolist() for x in rs],
                        'cpu_ms': [x['cpu_ms'].tolist() for x in rs],
                        'fallbacks': rs[0]['fallbacks'],
                    }
                runs[label].append(result)
                moving = np.median(result['moving']['ms'])
                print(f'round {r + 1}/{rounds} {label:<8}: moving median {moving:.2f} ms', flush=True)
        quality = {
            (label, kind): last_scene_metrics(configs['numpy'], Path(tmp) / f'{label}.{kind}.npz', kind, n, trials)
            for label in runs
            for kind in KINDS
        }
    print_comparison(runs, quality, n, repeats, rounds, trials)


def print_comparison(runs: dict, quality: dict, n: int, repeats: int, rounds: int, trials: int) -> None:
    """The table of `compare` / `compare_evaluations`: per scene and run, latency and quality; the
    ratios first / second label; the issue's target for the second."""
    first, second = runs
    print(
        f'\ngradient warm replan, {n} CPIs per scene x {repeats} repeats of the chain per round, '
        f'medians over {rounds} interleaved rounds per run [ms]; "best": median over CPIs of each '
        f"CPI's fastest repeat"
    )
    print(
        f'{"scene":<9} {"":<8} {"median":>7} {"best":>6} {"p90":>6} {"<=1CPI":>6} {"CPU":>6} {"CPUbest":>7} '
        f'{"fallb":>5} {"Psi_E":>7} {"SINR_BS":>8} {"SINR_DL":>8} {"P(dum)":>7} {"P(true)":>7}'
    )
    for kind in KINDS:
        stats = {}
        for label in runs:
            rs = [res[kind] for res in runs[label]]
            wall, cpu = _stats(rs, 'ms'), _stats(rs, 'cpu_ms')
            stats[label] = (wall, cpu)
            q = quality[label, kind]
            print(
                f'{kind:<9} {label:<8} {wall["median"]:7.2f} {wall["best"]:6.2f} {wall["p90"]:6.2f} '
                f'{wall["cpi"]:6.0%} {cpu["median"]:6.2f} {cpu["best"]:7.2f} {rs[0]["fallbacks"]:5d} '
                f'{q["psi"]:7.3f} {q["sinr_bs_margin"]:+8.4f} {q["sinr_dl_margin"]:+8.4f} '
                f'{q["p_dummy"]:7.3f} {q["p_true"]:7.3f}'
            )
        (wb, cb), (wa, ca) = stats[first], stats[second]
        print(
            f'{kind:<9} {first} / {second}: wall median {wb["median"] / wa["median"]:.2f}x, best '
            f'{wb["best"] / wa["best"]:.2f}x; CPU median {cb["median"] / ca["median"]:.2f}x, best '
            f'{cb["best"] / ca["best"]:.2f}x'
        )
    moving = _stats([res['moving'] for res in runs[second]], 'ms')
    kept = quality[second, 'moving']['psi'] >= quality[first, 'moving']['psi']
    print(
        f'(SINR margins: SINR_BS / Gamma - 1 and min over pulses and users of SINR_DL / gamma_k - 1; '
        f"P(dummy), P(true): Eve's outcomes over the grid, {trials} trials per point, seed 7)\n"
        f"target (moving median <= 1.6 ms, Psi_E after {n} moving CPIs not below {first}'s): "
        f'{"met" if moving["median"] <= 1.6 and kept else "NOT met"} (median {moving["median"]:.2f} ms, '
        f'best {moving["best"]:.2f} ms; Psi_E {quality[second, "moving"]["psi"]:.3f} vs '
        f'{quality[first, "moving"]["psi"]:.3f})'
    )


def quality(seeds: list[int], budgets: list[int], n: int, evaluation: str | None = None) -> dict:
    """{(budget, seed): (Psi_E after the last CPI, mean Psi_E over the CPIs, fallbacks)}, moving scene;
    `evaluation` the replans' ``optimizer.gradient.evaluation`` (None: the checkout's default; each
    seed's full design is the default's)."""
    config = load_config(overrides={'optimizer.method': 'gradient'})
    settings = {'optimizer.method': 'gradient'} if evaluation is None else {
        'optimizer.method': 'gradient', 'optimizer.gradient.evaluation': evaluation
    }  # fmt: skip
    replans = load_config(overrides=settings)
    out = {}
    for seed in seeds:
        design = optimize(config, 'proposed', 0.5, seed)
        for budget in budgets:
            warm = WarmReplanner(replans, 'proposed', 0.5, seed, WarmBudget(gradient_iterations=budget))
            previous, psi = design, []
            for config_k in scenes(replans, 'moving', n):
                previous = warm.next(previous, config_k).design
                psi.append(previous.metrics['psi_eve'])
            out[budget, seed] = (psi[-1], float(np.mean(psi)), warm.fallbacks)
    return out


QUALITY_RUNNER = r"""
import json, sys
root, bench = sys.argv[1], sys.argv[2]
sys.path[:0] = [root, bench]
import maisac_ros
assert maisac_ros.__file__.startswith(root), maisac_ros.__file__
from bench_replan import quality
seeds, budgets, n = json.loads(sys.argv[3]), json.loads(sys.argv[4]), int(sys.argv[5])
result = quality(seeds, budgets, n)
print('RESULT ' + json.dumps([[b, s, *v] for (b, s), v in result.items()]), flush=True)
"""


def print_quality(before: Path | None, seeds: list[int], budgets: list[int], n: int, evaluations: bool) -> None:
    """`quality` here (and under ``before``'s code, or with each ``optimizer.gradient.evaluation``):
    per budget, per seed and the mean over seeds."""
    if evaluations:
        results = {label: quality(seeds, budgets, n, label) for label in ('numpy', 'compiled')}
    else:
        results = {'after': quality(seeds, budgets, n)}
    if before is not None:
        bench = str(Path(__file__).resolve().parent)
        args = [str(before.resolve()), bench, json.dumps(seeds), json.dumps(budgets), str(n)]
        proc = subprocess.run([sys.executable, '-c', QUALITY_RUNNER, *args], capture_output=True, text=True)
        lines = [line for line in proc.stdout.splitlines() if line.startswith('RESULT ')]
        if proc.returncode != 0 or not lines:
            sys.stderr.write(proc.stderr[-3000:])
            raise SystemExit(f'bench_replan: the run under {before} failed (exit {proc.returncode})')
        results['before'] = {
            (b, s): (last, mean, fb) for b, s, last, mean, fb in json.loads(lines[-1][len('RESULT ') :])
        }
    print(f"moving scene, {n} CPIs from each seed's design: Psi_E after the last CPI / mean over the CPIs / fallbacks")
    for label, res in results.items():
        for budget in budgets:
            rows = [res[budget, seed] for seed in seeds]
            cells = '  '.join(
                f'{seed}: {last:.3f}/{mean:.3f}/{fb}' for seed, (last, mean, fb) in zip(seeds, rows, strict=True)
            )
            print(
                f'{label:<8} {budget} iterations  {cells}  | mean over seeds {np.mean([r[0] for r in rows]):.3f} / '
                f'{np.mean([r[1] for r in rows]):.3f}, fallbacks {sum(r[2] for r in rows)} of {n * len(seeds)}'
            )


#: The parts of a replan `where` reports: (label, module path suffix, function name).
PARTS = (
    ('replan (WarmReplanner.next)', 'optim/warm.py', 'next'),
    ('  model constants (SurrogateModel.build)', 'optim/smooth_surrogates.py', 'build'),
    ('  start point (first_pass / point)', 'optim/gradient_method.py', 'first_pass'),
    ('  L-BFGS (minimize_box, all its evaluations)', 'optim/lbfgs.py', 'minimize_box'),
    ('    objective + gradient (StageObjective.__call__)', 'optim/gradient_method.py', '__call__'),
    ('      forward (maps and surrogates)', 'optim/smooth_surrogates.py', 'forward'),
    ('      backward (reverse mode)', 'optim/smooth_surrogates.py', 'backward'),
    ('      geometry terms (1b)-(1e)', 'optim/gradient_method.py', 'geometry_terms'),
    ('      PHR penalties', 'optim/gradient_method.py', '_constraint_penalty'),
    ('      accept rule (stages.score)', 'optim/stages.py', 'score'),
    ('    compiled objective + gradient (CompiledStageObjective.__call__)', 'optim/gradient_kernel.py', '__call__'),
    ('      its kernel (forward, PHR, backward, geometry, score)', 'optim/gradient_kernel.py', '_stage'),
    ('    compiled L-BFGS direction (two_loop_recursion)', 'optim/gradient_kernel.py', 'two_loop_recursion'),
    ('  exact check (design_report)', 'model/design.py', 'design_report'),
)


def where(n: int, evaluation: str = 'numpy') -> None:
    """cProfile of the moving scene's chain: each part's time per replan and share of the replan
    (`evaluation`: the replans' ``optimizer.gradient.evaluation``; the full design is numpy's)."""
    import cProfile
    import pstats

    design = optimize(load_config(overrides={'optimizer.method': 'gradient'}), 'proposed', 0.5, 42)
    config = load_config(overrides={'optimizer.method': 'gradient', 'optimizer.gradient.evaluation': evaluation})
    run(config, design, 'moving', n)  # warm-up: imports, first-call caches
    profile = cProfile.Profile()
    profile.enable()
    r = run(config, design, 'moving', n)
    profile.disable()
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    calls = {}
    for (path, _, name), (_, ncalls, _, cumulative, _) in stats.items():
        for label, suffix, function in PARTS:
            if name == function and path.replace('\\', '/').endswith(suffix):
                calls[label] = (ncalls, cumulative)
    total = calls[PARTS[0][0]][1]
    print(
        f'moving scene, {n} gradient replans under cProfile (median without it: '
        f'{np.median(r["cpu_ms"]):.2f} ms CPU); per replan:'
    )
    for label, _, _ in PARTS:
        ncalls, cumulative = calls.get(label, (0, 0.0))
        width = max(len(part[0]) for part in PARTS)
        print(
            f'  {label:<{width}} {cumulative / n * 1e3:7.3f} ms  {cumulative / total:6.1%}  ({ncalls / n:5.2f} calls)'
        )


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
    parser.add_argument('--before', type=Path, help="compare the gradient replan with this checkout's code")
    parser.add_argument('--rounds', type=int, default=3, help='--before: interleaved rounds per checkout')
    parser.add_argument('--repeats', type=int, default=3, help='--before: runs of each chain per round')
    parser.add_argument(
        '--iterations', type=int, help='--before: this warm_gradient_iterations in both (default: each its own default)'
    )
    parser.add_argument('--trials', type=int, default=200, help='--before: Monte-Carlo trials per Eve grid point')
    parser.add_argument(
        '--gradient-evaluations',
        action='store_true',
        help='the gradient replan with optimizer.gradient.evaluation numpy and compiled, interleaved',
    )
    parser.add_argument('--quality', action='store_true', help='what a budget costs over design seeds')
    parser.add_argument('--seeds', type=int, nargs='+', default=[42, 1, 2, 3, 4], help='--quality: design seeds')
    parser.add_argument('--budgets', type=int, nargs='+', default=[1, 2, 3], help='--quality: iterations')
    parser.add_argument('--where', action='store_true', help="where a moving-scene replan's time goes (cProfile)")
    parser.add_argument(
        '--paper-evaluations',
        nargs='+',
        choices=('numpy', 'compiled'),
        default=['numpy'],
        help="the paper method's rows with each of these optimizer.beam.evaluation (its beam block's points)",
    )
    args = parser.parse_args()
    if args.where:
        where(args.cpis, 'compiled' if args.gradient_evaluations else 'numpy')
        return
    if args.quality:
        print_quality(args.before, args.seeds, args.budgets, args.cpis, args.gradient_evaluations)
        return
    if args.gradient_evaluations:
        compare_evaluations(args.rounds, args.repeats, args.cpis, args.trials)
        return
    if args.before is not None:
        compare(args.before, args.rounds, args.repeats, args.cpis, args.trials, args.iterations)
        return
    results = {}
    runs = [('paper', evaluation, args.paper_cpis) for evaluation in args.paper_evaluations]
    for method, evaluation, n in [*runs, ('gradient', 'numpy', args.cpis)]:
        config = load_config(overrides={'optimizer.method': method, 'optimizer.beam.evaluation': evaluation})
        design = optimize(config, 'proposed', 0.5, 42)
        label = method if method == 'gradient' or evaluation == 'numpy' else f'{method} ({evaluation} beam points)'
        print(
            f'{label}: full design Psi_E {design.metrics["psi_eve"]:.3f}, SINR_BS '
            f'{design.metrics["sinr_bs_true"]:.3f}; {n} warm replans per scenario',
            flush=True,
        )
        for kind in ('static', 'moving', 'eve_grid'):
            r = run(config, design, kind, n)
            results.setdefault((method, kind), r)  # the paper method's first evaluation in the ratios below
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
