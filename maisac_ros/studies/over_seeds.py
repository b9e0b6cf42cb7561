"""`maisac reproduce --seeds N`: the paper's Fig. 3 over N optimiser seeds, and its acceptance list
evaluated seed by seed.

The paper reports one random initialisation (seed 42) per point. Here every (scheme, rho, seed) is
a sweep task (`studies.sweep`: design + Monte Carlo, on the same executor), the seeds being
``first_seed, first_seed + 1, ...`` (``optimizer.seed`` = 42 first, so seed 42's rows are the
single-seed `reproduce` numbers). From the table:

* ``fig3a_seeds.png``, ``fig3b_seeds.png``: Fig. 3 with the mean over seeds (line) and the band
  from the smallest to the largest seed's value (shaded); ``results_seeds.md``: the same numbers;
* ``acceptance.json`` / ``acceptance.md``: for each claim of the paper, for how many seeds it holds
  (at every rho it concerns) and, per rho, the fraction of seeds where its condition holds:
  1. proposed: Eve's P(dummy) > P(true) at every rho;
  2. proposed P(dummy) above that of b1, b2 and b3 for every rho in [0.3, 0.6];
  3. proposed: the BS's detection probability P_D >= 0.9 at every rho.

Every seed uses the same Monte-Carlo stream (``evaluation.seed``), so the spread is the designs'.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from maisac_ros.config import Config, with_overrides
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import SCHEMES
from maisac_ros.storage.atomic import atomic_output, write_text_atomic
from maisac_ros.storage.design_file import load_design
from maisac_ros.storage.host_facts import host_facts
from maisac_ros.studies.executor import ExecutionSpec
from maisac_ros.studies.sweep import RHO_KEY, GridAxis, SweepStore, plan_sweep, prepare_out_dir, run_sweep

__all__ = ['CLAIMS', 'acceptance_markdown', 'acceptance_over_seeds', 'reproduce_over_seeds', 'seed_spread']

BENCHMARK_RHO_RANGE = (0.3, 0.6)
BS_PD_MIN = 0.9
CLAIMS = {
    'dummy_over_true': 'proposed: Eve P(dummy) > P(true) at every rho',
    'proposed_over_benchmarks': 'proposed P(dummy) > P(dummy) of b1, b2 and b3 for every rho in [0.3, 0.6]',
    'bs_detection': f'proposed: BS P_D >= {BS_PD_MIN:g} at every rho',
}
SPREAD_KEYS = (
    'p_eve_true',
    'p_eve_dummy',
    'p_eve_other',
    'p_eve_none',
    'p_bs_detect',
    'p_bs_strongest_true',
    'sinr_bs_true',
    'psi_eve',
)


def _by_task(rows: Sequence[Mapping]) -> dict[tuple[str, float, int], Mapping]:
    return {(r['scheme'], r[RHO_KEY], r['seed']): r for r in rows}


def seed_spread(rows: Sequence[Mapping], keys: Sequence[str] = SPREAD_KEYS) -> list[dict]:
    """Per (scheme, rho): mean, std (ddof = 0), min and max over the seeds of each of `keys`.

    Returns records ``{'scheme', 'rho', 'seeds', '<key>_mean', '<key>_std', '<key>_min', '<key>_max'}``
    ordered by rho, then scheme as in design.SCHEMES.
    """
    groups: dict[tuple[str, float], list[Mapping]] = {}
    for r in rows:
        groups.setdefault((r['scheme'], r[RHO_KEY]), []).append(r)
    out = []
    for (scheme, rho), group in sorted(groups.items(), key=lambda kv: (kv[0][1], SCHEMES.index(kv[0][0]))):
        rec: dict = {'scheme': scheme, 'rho': rho, 'seeds': len(group)}
        for key in keys:
            v = np.array([g[key] for g in group], dtype=float)
            rec.update(
                {
                    f'{key}_mean': float(v.mean()),
                    f'{key}_std': float(v.std()),
                    f'{key}_min': float(v.min()),
                    f'{key}_max': float(v.max()),
                }
            )
        out.append(rec)
    return out


def _in_benchmark_range(rho: float) -> bool:
    lo, hi = BENCHMARK_RHO_RANGE
    return lo - 1e-9 <= rho <= hi + 1e-9


def acceptance_over_seeds(rows: Sequence[Mapping], seeds: Sequence[int], rhos: Sequence[float]) -> dict:
    """How often each claim of the paper holds over the seeds.

    Returns ``{claim: {'text', 'holds': k, 'seeds': N, 'per_seed': {seed: bool}, 'per_rho': {rho: fraction}}}``;
    a claim whose rho range holds no rho of the run has ``holds = None``.
    """
    t = _by_task(rows)

    def condition(claim: str, rho: float, seed: int) -> bool:
        prop = t[('proposed', rho, seed)]
        if claim == 'dummy_over_true':
            return prop['p_eve_dummy'] > prop['p_eve_true']
        if claim == 'proposed_over_benchmarks':
            return all(prop['p_eve_dummy'] > t[(b, rho, seed)]['p_eve_dummy'] for b in ('b1', 'b2', 'b3'))
        if claim == 'bs_detection':
            return prop['p_bs_detect'] >= BS_PD_MIN
        raise ValueError(claim)

    out: dict[str, dict] = {}
    for claim, text in CLAIMS.items():
        claim_rhos = [r for r in rhos if claim != 'proposed_over_benchmarks' or _in_benchmark_range(r)]
        if not claim_rhos:
            out[claim] = {'text': text, 'holds': None, 'seeds': len(seeds), 'per_seed': {}, 'per_rho': {}}
            continue
        table = {(rho, seed): condition(claim, rho, seed) for rho in claim_rhos for seed in seeds}
        per_seed = {seed: all(table[(rho, seed)] for rho in claim_rhos) for seed in seeds}
        per_rho = {rho: sum(table[(rho, seed)] for seed in seeds) / len(seeds) for rho in claim_rhos}
        out[claim] = {
            'text': text,
            'holds': sum(per_seed.values()),
            'seeds': len(seeds),
            'per_seed': per_seed,
            'per_rho': per_rho,
        }
    return out


def acceptance_markdown(acc: Mapping) -> str:
    lines = ['| claim | holds for | fraction of seeds per rho |', '|---|---|---|']
    for claim in acc.values():
        if claim['holds'] is None:
            lines.append(f'| {claim["text"]} | not evaluated (no rho of the run in its range) | |')
            continue
        per_rho = ', '.join(f'{rho:g}: {f:.2f}' for rho, f in claim['per_rho'].items())
        lines.append(f'| {claim["text"]} | {claim["holds"]} of {claim["seeds"]} seeds | {per_rho} |')
    return '\n'.join(lines) + '\n'


def _spread_markdown(spread: Sequence[Mapping]) -> str:
    def cell(r, key):
        return f'{r[key + "_mean"]:.3f} [{r[key + "_min"]:.3f}, {r[key + "_max"]:.3f}]'

    lines = [
        '| scheme | rho | seeds | P(true) mean [min, max] | P(dummy) mean [min, max] | BS P_D mean [min, max] | '
        'SINR_BS mean [min, max] |',
        '|---|---|---|---|---|---|---|',
    ]
    for r in spread:
        lines.append(
            f'| {r["scheme"]} | {r["rho"]:g} | {r["seeds"]} | {cell(r, "p_eve_true")} | '
            f'{cell(r, "p_eve_dummy")} | {cell(r, "p_bs_detect")} | {cell(r, "sinr_bs_true")} |'
        )
    return '\n'.join(lines) + '\n'


def _band_plot(path: Path, title: str, ylabel: str, curves, n_seeds: int) -> None:
    """Mean over seeds (line + markers) and the min-max band (shaded) vs rho; curves = (recs, key, style)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    for recs, key, style in curves:
        rho = [r['rho'] for r in recs]
        (line,) = ax.plot(rho, [r[key + '_mean'] for r in recs], **style)
        ax.fill_between(
            rho,
            [r[key + '_min'] for r in recs],
            [r[key + '_max'] for r in recs],
            color=line.get_color(),
            alpha=0.18,
            linewidth=0,
        )
    ax.set_xlabel(r'$\rho = A_r / A_t$')
    ax.set_ylabel(ylabel)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f'{title}\nmean over {n_seeds} seeds, band: min-max', fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=130)
    finally:
        plt.close(fig)


def _fig3_seeds(out: Path, spread: Sequence[Mapping], n_seeds: int) -> None:
    from maisac_ros.studies.reproduce import SCHEME_LABELS

    by = {s: [r for r in spread if r['scheme'] == s] for s in SCHEMES}
    prop = by['proposed']
    _band_plot(
        out / 'fig3a_seeds.png',
        "(a) proposed: Eve's decision probabilities",
        'probability',
        [
            (prop, 'p_eve_dummy', {'marker': 'o', 'label': 'P(dummy)'}),
            (prop, 'p_eve_true', {'marker': 's', 'label': 'P(true)'}),
            (prop, 'p_bs_detect', {'marker': '^', 'linestyle': '--', 'label': 'BS $P_D$'}),
        ],
        n_seeds,
    )
    _band_plot(
        out / 'fig3b_seeds.png',
        '(b) Eve false-alarm probability',
        'P(dummy)  (Eve false alarm)',
        [
            (by[s], 'p_eve_dummy', {'marker': m, 'label': SCHEME_LABELS[s]})
            for s, m in (('proposed', 'o'), ('b1', 's'), ('b2', '^'), ('b3', 'v'))
            if by[s]
        ],
        n_seeds,
    )


def reproduce_over_seeds(
    config: Config,
    figure: str,
    out: str | Path,
    seeds: Sequence[int],
    rho_list: Sequence[float] | None = None,
    trials: int | None = None,
    spec: ExecutionSpec | None = None,
    quiet: bool = False,
) -> dict:
    """Designs and Monte Carlo of every (scheme, rho, seed), Fig. 3 over seeds, acceptance over seeds.

    Parameters
    ----------
    config : Config          the settings (``optimizer.rho_list`` is the default rho axis)
    figure : str             'fig3' or 'all' ('all' also draws Fig. 2 from the first seed's designs)
    out : path               output directory; the sweep itself goes to ``out/seeds/`` (resumable)
    seeds : sequence of int  optimiser seeds
    rho_list : sequence      rho axis (default ``optimizer.rho_list``); 'all' adds 0.5 for Fig. 2
    trials : int             realisations per Eve grid point (default ``evaluation.trials_per_point``)
    spec : ExecutionSpec     serial, local cluster or external scheduler

    Returns
    -------
    dict   ``{'spread': seed_spread records, 'acceptance': acceptance_over_seeds, 'rows': the table}``
    """
    spec = ExecutionSpec() if spec is None else spec
    from maisac_ros.studies.reproduce import FIG2_RHO, _fig2

    if figure not in ('fig3', 'all'):
        raise MaisacInputError('--seeds', 'used with the figure fig3 or all (Fig. 2 is one design per scheme)', figure)
    started = time.perf_counter()
    rhos = [float(r) for r in (rho_list if rho_list is not None else config.optimizer.rho_list)]
    for r in rhos:
        if not (np.isfinite(r) and 0 < r <= 100):
            raise MaisacInputError('--rho-list', 'numbers in (0, 100]', r)
    if figure == 'all' and not any(np.isclose(rhos, FIG2_RHO)):
        rhos = sorted(rhos + [FIG2_RHO])
    if trials is not None:
        if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
            raise MaisacInputError('--trials', 'an integer >= 1', trials)
        config = with_overrides(config, {'evaluation.trials_per_point': trials})
    plan = plan_sweep(config, [GridAxis(RHO_KEY, tuple(rhos))], seeds, SCHEMES, option='--rho-list')
    out = prepare_out_dir(out)
    sweep_dir = out / 'seeds'
    summary = run_sweep(plan, sweep_dir, spec, quiet=quiet)
    spread = seed_spread(summary.rows)
    acc = acceptance_over_seeds(summary.rows, seeds, rhos)
    write_text_atomic(out / 'seeds_summary.json', json.dumps(spread, indent=1) + '\n')
    write_text_atomic(out / 'results_seeds.md', _spread_markdown(spread))
    write_text_atomic(
        out / 'acceptance.json',
        json.dumps(
            {
                k: {
                    **v,
                    'per_seed': {str(s): h for s, h in v['per_seed'].items()},
                    'per_rho': {f'{r:g}': f for r, f in v['per_rho'].items()},
                }
                for k, v in acc.items()
            },
            indent=1,
        )
        + '\n',
    )
    write_text_atomic(out / 'acceptance.md', acceptance_markdown(acc))
    _fig3_seeds(out, spread, len(seeds))
    if figure == 'all':
        store = SweepStore(sweep_dir)
        first = {(t.scheme, t.rho): t for t in plan.tasks if t.seed == seeds[0]}
        designs = {k: load_design(store.design_path(t.key), t.config) for k, t in first.items()}
        _fig2(out, designs, config)
    total = time.perf_counter() - started
    write_text_atomic(
        out / 'run_seeds.json',
        json.dumps(
            {
                'figure': figure,
                'seeds': list(seeds),
                'rho_list': rhos,
                'config_sha256': config.sha256,
                'host': host_facts(),  # the client's; each task's own: the sweep's sweep.json and tasks/
                'executor': summary.executor,
                'tasks': len(plan.tasks),
                'computed': summary.computed,
                'reused': summary.reused,
                'total_seconds': round(total, 2),
            },
            indent=1,
        )
        + '\n',
    )
    return {'spread': spread, 'acceptance': acc, 'rows': summary.rows, 'summary': summary, 'seconds': total}
