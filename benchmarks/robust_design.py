"""Nominal against robust design (``optimizer.robust``, issue 19 §4): the README table.

For each design seed, makes the proposed design at rho = 0.5 twice - nominal (the config as it is)
and robust (``optimizer.robust`` with the design strengths --jitter / --csi, --samples worlds,
--aggregate, the worlds' seed = the design seed) - with the same method (--method, default
``gradient``: the paper's AO against S worlds recomputes every candidate move in every world and
takes minutes a design on this host) and times each. Then runs the Monte Carlo
(--trials per Eve grid point, the evaluation seed of the config, worlds the designs never saw:
the Monte Carlo's own streams) for both in the ideal world and the impaired worlds (the design
strength, both impairments, and each alone), and prints markdown tables:

* per world and design: Eve's P(dummy), P(true), the BS's P_D, each the mean over seeds
  ± its standard error (trials pooled: sqrt(sum_i se_i^2) / n_seeds, se_i the binomial one of seed i);
* the robust minus nominal differences, paired by seed, with the trial standard error of the
  difference and, with >= 2 seeds, the standard error of the mean paired difference over the seeds;
* per design: design time (wall, this host shared), feasibility in the design model (V_BS = V_DL = 0),
  SINR_BS and min SINR_DL of the design model, for the robust one whether the SINRs its constraints
  read meet them in its own sampled worlds, and for both Psi_E and SINR_BS in the design model,
  averaged over the S worlds the robust design was made against and over 32 fresh ones (another
  seed): how much of a robust design's gain is fitted to its samples.

Run: .venv/bin/python benchmarks/robust_design.py [--jitter 0.0015] [--csi 0.1] [--samples 32]
     [--aggregate mean|cvar] [--constraints model|both] [--method gradient|paper] [--seeds 42 1 2]
     [--trials 50] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from maisac_ros.config import Config, load_config
from maisac_ros.model.design import Design
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.robust import RobustEvaluator, design_worlds
from maisac_ros.simulation.monte_carlo import monte_carlo

KEYS = ('p_eve_dummy', 'p_eve_true', 'p_bs_detect')
LABELS = {'p_eve_dummy': 'Eve P(dummy)', 'p_eve_true': 'Eve P(true)', 'p_bs_detect': 'BS P_D'}


def worlds(jitter: float, csi: float) -> list[tuple[str, dict]]:
    """(label, world overrides): the ideal world, the design strength, then each impairment alone."""
    out = [('ideal', {})]
    both = {}
    if jitter > 0:
        both['world.position_jitter_m'] = jitter
    if csi > 0:
        both['world.csi_error'] = csi
    out.append(('design strength: ' + _label(both), both))
    if len(both) > 1:
        out += [(_label({k: v}), {k: v}) for k, v in both.items()]
    return out


def _label(overrides: dict) -> str:
    parts = []
    for key, value in overrides.items():
        name = key.split('.')[-1]
        parts.append(f'{name} = {value * 1e3:g} mm' if name.endswith('_m') else f'{name} = {value:g}')
    return ', '.join(parts)


#: the fresh worlds the surrogates are also averaged on: another seed, more of them
FRESH_SEED_OFFSET, FRESH_SAMPLES = 1000, 32


def worlds_mean(design: Design, config: Config) -> dict[str, float]:
    """Psi_E and SINR_BS of a design averaged over the sampled worlds of `config` (the worlds alone:
    not the design model, not the constraints' selection)."""
    worlds = design_worlds(config)
    assert worlds is not None
    ev = RobustEvaluator(config, design.code, design.rho, worlds)
    s = ev.world_surrogates(ev.channels(design.p_tx, design.p_rx), design.w).take(slice(1, None))
    return {'psi_eve': float(np.mean(s.psi_eve)), 'sinr_bs_true': float(np.mean(s.sinr_bs_true))}


def _mean(items: list[dict], *keys: str) -> float:
    """The mean over seeds of items[i][keys[0]][keys[1]]..."""
    values = []
    for item in items:
        for key in keys:
            item = item[key]
        values.append(item)
    return float(np.mean(values))


def _pooled(per_seed: list[dict], key: str) -> tuple[float, float]:
    """Mean over seeds and its trial standard error."""
    p = np.array([r[key] for r in per_seed])
    se = np.array([r[key + '_se'] for r in per_seed])
    return float(p.mean()), float(math.sqrt(np.sum(se**2)) / len(p))


def _difference(robust: list[dict], nominal: list[dict], key: str) -> tuple[float, float, float | None]:
    """Mean paired difference, its trial se, and its se over seeds (None with one seed)."""
    d = np.array([r[key] - n[key] for r, n in zip(robust, nominal, strict=True)])
    se2 = np.array([r[key + '_se'] ** 2 + n[key + '_se'] ** 2 for r, n in zip(robust, nominal, strict=True)])
    trial_se = float(math.sqrt(se2.sum()) / len(d))
    seed_se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else None
    return float(d.mean()), trial_se, seed_se


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--jitter', type=float, default=0.0015, help='design strength: position jitter sigma [m]')
    parser.add_argument('--csi', type=float, default=0.1, help='design strength: CSI error eps')
    parser.add_argument('--samples', type=int, default=32, help='optimizer.robust.samples (S)')
    parser.add_argument('--aggregate', default='mean', choices=('mean', 'cvar'))
    parser.add_argument('--constraints', default='model', choices=('model', 'both'))
    parser.add_argument('--method', default='gradient', choices=('gradient', 'paper'))
    parser.add_argument('--seeds', type=int, nargs='+', default=[42, 1, 2], help='design seeds')
    parser.add_argument('--trials', type=int, default=50, help='Monte Carlo trials per Eve grid point')
    parser.add_argument('--rho', type=float, default=0.5)
    parser.add_argument('--json', default=None, help='also write every row to this JSON file')
    args = parser.parse_args()

    method = {'optimizer.method': args.method}
    robust = {
        'optimizer.robust.position_jitter_m': args.jitter,
        'optimizer.robust.csi_error': args.csi,
        'optimizer.robust.samples': args.samples,
        'optimizer.robust.aggregate': args.aggregate,
        'optimizer.robust.constraints': args.constraints,
    }
    impaired = worlds(args.jitter, args.csi)
    print(
        f'method {args.method}, rho {args.rho}, seeds {args.seeds}, S = {args.samples} ({args.aggregate}, '
        f'constraints: {args.constraints}), '
        f'{args.trials} trials per Eve point (16 points)',
        flush=True,
    )
    designs: dict[str, list] = {'nominal': [], 'robust': []}
    facts: dict[str, list[dict]] = {'nominal': [], 'robust': []}
    for seed in args.seeds:
        for name, extra in (('nominal', {}), ('robust', {**robust, 'optimizer.robust.seed': seed})):
            config = load_config(overrides={**method, **extra})
            started = time.perf_counter()
            design = optimize(config, 'proposed', args.rho, seed=seed)
            seconds = time.perf_counter() - started
            m = design.metrics
            own = load_config(overrides={**method, **robust, 'optimizer.robust.seed': seed})
            fresh = load_config(
                overrides={
                    **method,
                    **robust,
                    'optimizer.robust.seed': seed + FRESH_SEED_OFFSET,
                    'optimizer.robust.samples': FRESH_SAMPLES,
                }
            )
            fact = {
                'seed': seed,
                'seconds': seconds,
                'feasible': bool(m['feasible']),
                'sinr_bs_true': float(m['sinr_bs_true']),
                'min_sinr_dl': float(np.min(m['sinr_dl'])),
                'psi_eve': float(m['psi_eve']),
                'robust_constraints_met': m['robust']['constraints_met'] if 'robust' in m else None,
                'own_worlds': worlds_mean(design, own),
                'fresh_worlds': worlds_mean(design, fresh),
            }
            designs[name].append(design)
            facts[name].append(fact)
            print(f'  {name} seed {seed}: {seconds:.1f} s, feasible {fact["feasible"]}', flush=True)

    rows = []
    for label, overrides in impaired:
        config = load_config(overrides=overrides)
        per = {
            name: [monte_carlo(d, config, trials_per_point=args.trials).probabilities() for d in designs[name]]
            for name in designs
        }
        rows.append({'world': label, 'overrides': overrides, **per})
        print(f'  evaluated: {label}', flush=True)

    print()
    print('| world | design | ' + ' | '.join(LABELS[k] for k in KEYS) + ' |')
    print('|---|---|' + '---|' * len(KEYS))
    for row in rows:
        for name in designs:
            cells = [f'{p:.3f} ± {se:.3f}' for p, se in (_pooled(row[name], k) for k in KEYS)]
            print(f'| {row["world"]} | {name} | ' + ' | '.join(cells) + ' |')
    print()
    print('robust - nominal, paired by seed: mean ± trial se [± se over seeds]; z = mean / trial se')
    print('| world | ' + ' | '.join(LABELS[k] for k in KEYS) + ' |')
    print('|---|' + '---|' * len(KEYS))
    for row in rows:
        cells = []
        for key in KEYS:
            d, trial_se, seed_se = _difference(row['robust'], row['nominal'], key)
            spread = '' if seed_se is None else f' [± {seed_se:.3f}]'
            z = f'{d / trial_se:+.1f}' if trial_se > 0 else '-'
            cells.append(f'{d:+.3f} ± {trial_se:.3f}{spread}, z = {z}')
        print(f'| {row["world"]} | ' + ' | '.join(cells) + ' |')
    print()
    print(
        '| design | design time [s] (mean, range) | feasible (design model) | SINR_BS | min SINR_DL | '
        'constraints met in its sampled worlds | Psi_E: model / the S worlds / '
        f'{FRESH_SAMPLES} fresh worlds | SINR_BS: the S worlds / fresh |'
    )
    print('|---|---|---|---|---|---|---|---|')
    for name, items in facts.items():
        secs = [f['seconds'] for f in items]
        met = [f['robust_constraints_met'] for f in items]

        psi = [_mean(items, 'psi_eve')] + [_mean(items, k, 'psi_eve') for k in ('own_worlds', 'fresh_worlds')]
        sinr = [_mean(items, k, 'sinr_bs_true') for k in ('own_worlds', 'fresh_worlds')]
        print(
            f'| {name} | {np.mean(secs):.1f} ({min(secs):.1f}-{max(secs):.1f}) | '
            f'{sum(f["feasible"] for f in items)}/{len(items)} | '
            f'{_mean(items, "sinr_bs_true"):.2f} | {_mean(items, "min_sinr_dl"):.2f} | '
            + ('-' if met[0] is None else f'{sum(met)}/{len(met)}')
            + ' | '
            + ' / '.join(f'{v:.2f}' for v in psi)
            + ' | '
            + ' / '.join(f'{v:.2f}' for v in sinr)
            + ' |'
        )
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump({'args': vars(args), 'designs': facts, 'worlds': rows}, fh, indent=1)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
