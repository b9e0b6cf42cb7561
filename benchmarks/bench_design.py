"""Wall time and quality of proposed designs: the paper's method and the gradient method side by side.

Part 0 (issue 21 §2, --before OTHER_CHECKOUT): one paper-method design at rho = 0.5 (Table I
budgets, one process) in another checkout (the code before a change) and in this one,
interleaved round by round, each in a child process of this interpreter with ``PYTHONPATH`` = the
checkout (as `bench_ab_core.py` runs them): wall and CPU time per run, their medians, new / old,
and whether the two designs are the same (W and the trajectories to 1e-9 of their largest entry, the
largest difference printed; the evaluation count; Psi_E to 1e-9). Target (issue 21): new <= 1/3 of old, the same design.

Part 1 (issue 3): one paper-method design at rho = 0.5 (Table I budgets) with and without fast
evaluation:
* incremental : position sweeps as one batch, only the moved pulse's contribution recomputed
* batched     : position sweeps as one batch, every candidate's per-pulse model recomputed
* loop        : incremental and batched evaluation switched off - one candidate at a time
The first run uses two processes for the independent warm starts (as `maisac optimize` does on
this machine); the others one, so they compare the evaluation modes alone.
Target (issue 3): one proposed design <= 10 s on this 2-core machine.

Part 2 (issue 14): `optimizer.method: paper` against `gradient` (one process each), at
rho = 0.5 and, with --sweep, over optimizer.rho_list and --seeds: time, Psi_E, the Delta
metrics, SINR_BS, min SINR_DL, feasibility, and how many of Psi_E / Delta_dom / Delta_thr /
Delta_pk the gradient design matches or beats. Target: a gradient design at rho = 0.5 in
<= 1 s with Psi_E, the Delta metrics and every constraint at least as good as the paper's.

Part 3 (--evaluations; issue 21 §2): the paper method with the beam block's numpy and compiled
evaluation (``optimizer.beam.evaluation``) over --rho or --sweep and --seeds: their CPU times and
their designs' quality side by side (the compiled one is another design of the same method).

Times are wall time and this process's CPU time (the part the host's other load does not add),
medians over --repeats identical runs.
Run: .venv/bin/python benchmarks/bench_design.py [--before /path/to/main --ab-rounds 3 [--ab-only]]
     [--skip-modes] [--skip-loop] [--sweep] [--seeds 42 1 2] [--repeats 3] [--json rows.json]
     [--gradient-config config/gradient_balanced.yaml] [--paper-rows rows.json]
     [--before CHECKOUT --ab-only --new-evaluation compiled]  [--evaluations --sweep --seeds 42 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from maisac_ros.config import load_config
from maisac_ros.optim.optimizer import OptimizerOptions, optimize

QUALITY = ('psi_eve', 'delta_dom', 'delta_thr', 'delta_pk')
ROOT = Path(__file__).resolve().parents[1]

#: One paper-method design in a checkout's interpreter: its times as JSON, the design to an .npz.
AB_RUNNER = r"""
import json, sys, time
import numpy as np
import maisac_ros
from maisac_ros.config import load_config
from maisac_ros.optim.optimizer import OptimizerOptions, optimize

rho, out, overrides = float(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3])
config = load_config(overrides=overrides)
started, cpu0 = time.perf_counter(), time.process_time()
d = optimize(config, 'proposed', rho, opts=OptimizerOptions(workers=1))
wall, cpu = time.perf_counter() - started, time.process_time() - cpu0
np.savez(out, w=d.w, p_tx=d.p_tx, p_rx=d.p_rx)
m = d.metrics
print(json.dumps({'seconds': wall, 'cpu_seconds': cpu, 'evaluations': m['evaluations'], 'psi_eve': m['psi_eve'],
                  'feasible': bool(m['feasible']), 'package': maisac_ros.__file__}))
"""


def ab_design(checkout: Path, rho: float, out: Path, overrides: dict | None = None) -> dict:
    """One paper-method design in `checkout` (a child process, PYTHONPATH = the checkout), its
    config paper.yaml with `overrides`."""
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env['PYTHONPATH'] = str(checkout)
    proc = subprocess.run(
        [sys.executable, '-c', AB_RUNNER, str(rho), str(out), json.dumps(overrides or {})],
        env=env,
        cwd=str(checkout),
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f'bench_design: the design in {checkout} failed:\n{proc.stderr[-2000:]}')
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    if not Path(row['package']).resolve().is_relative_to(checkout.resolve()):
        raise SystemExit(f'bench_design: {checkout} ran maisac_ros from {row["package"]}, not its own')
    return row


def before_after(before: Path, rho: float, rounds: int, evaluation: str = 'numpy') -> None:
    """Part 0: the paper-method design in `before` and in this checkout (its beam block's
    `evaluation`), interleaved."""
    new = {'optimizer.beam.evaluation': evaluation}
    print(
        f'paper method, one proposed design at rho={rho:g} (Table I budgets, one process): {before} vs {ROOT} '
        f'(optimizer.beam.evaluation: {evaluation})'
    )
    times: dict[str, list[tuple[float, float]]] = {'old': [], 'new': []}
    same, worst = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(rounds):
            order = [('old', before), ('new', ROOT)] if i % 2 == 0 else [('new', ROOT), ('old', before)]
            rows = {}
            for label, checkout in order:
                rows[label] = ab_design(checkout, rho, Path(tmp) / f'{label}.npz', new if label == 'new' else None)
                r = rows[label]
                times[label].append((r['seconds'], r['cpu_seconds']))
                print(
                    f'  round {i + 1} {label}: {r["seconds"]:6.2f} s (CPU {r["cpu_seconds"]:6.2f} s)  '
                    f'{r["evaluations"]} evaluations  Psi_E={r["psi_eve"]!r}  feasible={r["feasible"]}',
                    flush=True,
                )
            a, b = (np.load(Path(tmp) / f'{label}.npz') for label in ('old', 'new'))
            difference = max(float(np.max(np.abs(b[k] - a[k])) / np.max(np.abs(a[k]))) for k in ('w', 'p_tx', 'p_rx'))
            worst.append(difference)
            same.append(
                difference <= 1e-9
                and rows['old']['evaluations'] == rows['new']['evaluations']
                and abs(rows['new']['psi_eve'] - rows['old']['psi_eve']) <= 1e-9 * abs(rows['old']['psi_eve'])
            )
    wall = {k: float(np.median([t[0] for t in v])) for k, v in times.items()}
    cpu = {k: float(np.median([t[1] for t in v])) for k, v in times.items()}
    per_round = [n[1] / o[1] for o, n in zip(times['old'], times['new'], strict=True)]
    print(
        f'  medians: old {wall["old"]:.2f} s (CPU {cpu["old"]:.2f} s), '
        f'new {wall["new"]:.2f} s (CPU {cpu["new"]:.2f} s)\n'
        f'  new / old: wall {wall["new"] / wall["old"]:.3f}, CPU {cpu["new"] / cpu["old"]:.3f} '
        f'(per round, CPU: {", ".join(f"{x:.3f}" for x in per_round)}; {cpu["old"] / cpu["new"]:.2f}x faster)\n'
        f'  the same design in every round (W and the trajectories to 1e-9 of their largest entry, the same evaluation '
        f'count, Psi_E to 1e-9): {all(same)} (largest difference {max(worst):.2g}); '
        f'target (new <= 1/3 of old, CPU): {"met" if cpu["new"] <= cpu["old"] / 3 else "NOT met"}'
    )


def evaluation_modes(config, rho: float, skip_loop: bool) -> None:
    runs = [('incremental', 2), ('incremental', 1), ('batched', 1)] + ([] if skip_loop else [('loop', 1)])
    rows = []
    for mode, workers in runs:
        started = time.perf_counter()
        design = optimize(config, 'proposed', rho, opts=OptimizerOptions(evaluation=mode, workers=workers))
        seconds = time.perf_counter() - started
        m = design.metrics
        label = f'{mode}, {workers} proc'
        rows.append((label, seconds))
        print(
            f'  {label:<20} {seconds:7.2f} s  {m["evaluations"]:7d} evaluations  Psi_E={m["psi_eve"]:.4f}  '
            f'SINR_BS={m["sinr_bs_true"]:.3f}  feasible={m["feasible"]}',
            flush=True,
        )
    base = rows[0][1]
    print(
        f'one proposed design at rho={rho:g} (Table I budgets): {base:.2f} s '
        f'(`maisac optimize` default: the R = {config.optimizer.random_starts} warm starts in parallel; '
        f'target <= 10 s: {"met" if base <= 10 else "NOT met"})'
    )
    one = rows[1][1]
    for label, seconds in rows[2:]:
        print(f'  {label} / incremental, 1 proc = {seconds / one:.1f}x slower')


def design_row(config, rho: float, seed: int, repeats: int = 1) -> dict:
    """One design's quality, its wall time and CPU time (medians over `repeats` identical runs)."""
    wall, cpu = [], []
    for _ in range(repeats):
        started, cpu0 = time.perf_counter(), time.process_time()
        d = optimize(config, 'proposed', rho, seed)
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - cpu0)
    m = d.metrics
    return {
        'seconds': float(np.median(wall)),
        'cpu_seconds': float(np.median(cpu)),
        'evaluations': m['evaluations'],
        'feasible': m['feasible'],
        'sinr_bs': m['sinr_bs_true'],
        'min_sinr_dl': float(np.min(m['sinr_dl'])),
        'power': m['power'],
        **{k: m[k] for k in QUALITY},
    }


def fmt(r: dict) -> str:
    return (
        f'{r["seconds"]:6.2f} s (CPU {r.get("cpu_seconds", float("nan")):6.2f} s)  Psi_E {r["psi_eve"]:7.3f}  '
        f'dom {r["delta_dom"]:6.3f}  thr {r["delta_thr"]:6.3f}  pk {r["delta_pk"]:6.3f}  '
        f'SINR_BS {r["sinr_bs"]:6.3f}  minDL {r["min_sinr_dl"]:5.3f}  '
        f'{"feasible" if r["feasible"] else "INFEASIBLE"}'
    )


def compare(
    rhos: list[float],
    seeds: list[int],
    out: str | None,
    repeats: int = 1,
    gradient_config: str | None = None,
    paper_rows: str | None = None,
) -> None:
    configs = {
        'paper': load_config(overrides={'optimizer.method': 'paper'}),
        'gradient': load_config(gradient_config, {'optimizer.method': 'gradient'}),
    }
    known = {}
    if paper_rows:  # the paper method's rows of an earlier run (same rho, seed)
        with open(paper_rows) as fh:
            known = {(r['rho'], r['seed']): r['paper'] for r in json.load(fh)}
    rows = []
    for rho in rhos:
        for seed in seeds:
            # interleaved, so host noise hits both methods alike
            row = {'rho': rho, 'seed': seed}
            for method, cfg in configs.items():
                if method == 'paper' and (rho, seed) in known:
                    row[method] = known[rho, seed]
                    continue
                row[method] = design_row(cfg, rho, seed, repeats)
            rows.append(row)
            p, g = row['paper'], row['gradient']
            wins = sum(g[k] >= p[k] for k in QUALITY)
            tqdm.write(f'rho={rho:<4g} seed={seed:<3d} paper    {fmt(p)}')
            tqdm.write(
                f'{"":18s} gradient {fmt(g)}   {wins}/4 metrics >= paper, {p["seconds"] / g["seconds"]:.0f}x faster'
            )
    if out:
        with open(out, 'w') as fh:
            json.dump(rows, fh, indent=1)
    print('\nsummary (medians over the runs above):')
    for method in ('paper', 'gradient'):
        t = np.median([r[method]['seconds'] for r in rows])
        c = np.median([r[method].get('cpu_seconds', np.nan) for r in rows])
        feas = sum(r[method]['feasible'] for r in rows)
        qs = '  '.join(f'{k} {np.median([r[method][k] for r in rows]):7.3f}' for k in QUALITY)
        print(f'  {method:<9} {t:6.2f} s (CPU {c:6.2f} s)  {qs}  feasible {feas}/{len(rows)}')
    for k in QUALITY:
        ratio = [r['gradient'][k] - r['paper'][k] for r in rows]
        better = sum(x >= 0 for x in ratio)
        print(f'  {k:<10} gradient - paper: median {np.median(ratio):+.3f}, gradient >= paper in {better}/{len(rows)}')
    speed = [r['paper']['seconds'] / r['gradient']['seconds'] for r in rows]
    all4 = sum(all(r['gradient'][k] >= r['paper'][k] for k in QUALITY) for r in rows)
    print(
        f'  speed-up paper / gradient: median {np.median(speed):.0f}x; gradient >= paper on all four metrics '
        f'in {all4}/{len(rows)}; every gradient design feasible: {all(r["gradient"]["feasible"] for r in rows)}'
    )
    at = [r for r in rows if r['rho'] == 0.5]
    if at:
        ok = all(
            r['gradient']['seconds'] <= 1.0
            and r['gradient']['feasible']
            and all(r['gradient'][k] >= r['paper'][k] for k in QUALITY)
            for r in at
        )
        ok_cpu = all(
            r['gradient'].get('cpu_seconds', np.inf) <= 1.0
            and r['gradient']['feasible']
            and all(r['gradient'][k] >= r['paper'][k] for k in QUALITY)
            for r in at
        )
        print(
            f'target (rho = 0.5: gradient <= 1 s, feasible, Psi_E and Delta >= paper): {"met" if ok else "NOT met"} '
            f'by wall time, {"met" if ok_cpu else "NOT met"} by CPU time'
        )


def evaluations(rhos: list[float], seeds: list[int], out: str | None) -> None:
    """Part 3: the paper method with the beam block's numpy and compiled evaluation
    (``optimizer.beam.evaluation``), one process each, interleaved: two designs of one method (Powell's
    path is sensitive to the last bit), so their quality is compared over rho and the seeds."""
    labels = ('numpy', 'compiled')
    configs = {label: load_config(overrides={'optimizer.beam.evaluation': label}) for label in labels}
    # the kernel compiled (a new machine) or loaded from numba's cache before the first timed design
    brief = {'optimizer.stage_iterations': {'mws': 1, 'hc': 0, 'edd': 0, 'bcp': 0}, 'optimizer.beam.powell_maxiter': 1}
    optimize(load_config(overrides={'optimizer.beam.evaluation': 'compiled', **brief}), 'proposed', rhos[0], seeds[0])
    rows = []
    for rho in rhos:
        for seed in seeds:
            row = {'rho': rho, 'seed': seed, **{label: design_row(configs[label], rho, seed) for label in labels}}
            rows.append(row)
            for label in labels:
                tqdm.write(f'rho={rho:<4g} seed={seed:<3d} {label:<8s} {fmt(row[label])}')
    if out:
        with open(out, 'w') as fh:
            json.dump(rows, fh, indent=1)
    print('\nsummary (medians over the runs above; the compiled kernel compiled or loaded before the first):')
    for label in labels:
        cpu = np.median([r[label]['cpu_seconds'] for r in rows])
        feas = sum(r[label]['feasible'] for r in rows)
        qs = '  '.join(f'{k} {np.median([r[label][k] for r in rows]):7.3f}' for k in QUALITY)
        print(f'  {label:<9} CPU {cpu:6.2f} s  {qs}  feasible {feas}/{len(rows)}')
    for k in QUALITY:
        diff = [r['compiled'][k] - r['numpy'][k] for r in rows]
        print(
            f'  {k:<10} compiled - numpy: median {np.median(diff):+.3f}, mean {np.mean(diff):+.3f}, '
            f'compiled >= numpy in {sum(x >= 0 for x in diff)}/{len(rows)}'
        )
    ratio = [r['compiled']['cpu_seconds'] / r['numpy']['cpu_seconds'] for r in rows]
    print(f'  CPU compiled / numpy: median {np.median(ratio):.3f} (range {min(ratio):.3f}-{max(ratio):.3f})')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--skip-modes', action='store_true', help="leave out part 1 (the paper method's modes)")
    parser.add_argument('--skip-loop', action='store_true', help='leave out the slow one-at-a-time run')
    parser.add_argument('--rho', type=float, default=0.5)
    parser.add_argument('--sweep', action='store_true', help='part 2 over optimizer.rho_list, not rho alone')
    parser.add_argument('--seeds', type=int, nargs='+', default=[42])
    parser.add_argument('--json', default=None, help='also write part 2 rows to this JSON file')
    parser.add_argument('--repeats', type=int, default=1, help='part 2: runs per design, median times')
    parser.add_argument(
        '--gradient-config',
        default=None,
        metavar='FILE',
        help='config of the gradient side (e.g. config/gradient_balanced.yaml; default paper.yaml)',
    )
    parser.add_argument(
        '--paper-rows', default=None, metavar='JSON', help="reuse the paper method's rows of an earlier --json output"
    )
    parser.add_argument(
        '--before', type=Path, default=None, metavar='CHECKOUT', help='part 0: the checkout to compare against'
    )
    parser.add_argument('--ab-rounds', type=int, default=3, help='part 0: interleaved rounds')
    parser.add_argument('--ab-only', action='store_true', help='part 0 alone')
    parser.add_argument(
        '--new-evaluation',
        choices=('numpy', 'compiled'),
        default='numpy',
        help="part 0: this checkout's optimizer.beam.evaluation",
    )
    parser.add_argument(
        '--evaluations',
        action='store_true',
        help='part 3 alone: numpy vs compiled beam evaluation over --rho (or --sweep) and --seeds',
    )
    args = parser.parse_args()
    if args.evaluations:
        config = load_config()
        evaluations(list(config.optimizer.rho_list) if args.sweep else [args.rho], args.seeds, args.json)
        return
    if args.before is not None:
        before_after(args.before, args.rho, args.ab_rounds, args.new_evaluation)
        if args.ab_only:
            return
    config = load_config()
    if not args.skip_modes:
        evaluation_modes(config, args.rho, args.skip_loop)
    rhos = list(config.optimizer.rho_list) if args.sweep else [args.rho]
    print(f'\npaper vs gradient method (one process each), rho {rhos}, seeds {args.seeds}:')
    compare(rhos, args.seeds, args.json, args.repeats, args.gradient_config, args.paper_rows)


if __name__ == '__main__':
    main()
