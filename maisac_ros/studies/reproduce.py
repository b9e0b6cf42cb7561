"""Reproduce the paper's Fig. 2 and Fig. 3: designs for every (scheme, rho), Monte Carlo, figures.

Designs for independent (scheme, rho) run as tasks of `studies.executor` (a local Dask cluster,
an external scheduler, or serially); a design already on disk with the same config hash and seed
is reused. Results go to `results.json` / `results.csv` (one
record per (scheme, rho)) and to `fig2.png`, `fig3a.png`, `fig3b.png`.

With ``sensing.eve_reference: direct`` (the reference-channel Eve, docs/model.md §9; it changes
no design, so the designs on disk are reused) the Monte Carlo is that Eve's, every record says
so (``eve_reference``), and the outputs are named ``*_direct`` beside the paper Eve's:
`results_direct.json` ..., `fig2_direct.png` (her Monte-Carlo mean maps: no closed form),
`fig3a_direct.png`, `fig3b_direct.png`.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import SCHEMES, analyse
from maisac_ros.optim.optimizer import optimize
from maisac_ros.simulation.monte_carlo import mean_eve_maps, monte_carlo
from maisac_ros.storage.atomic import atomic_output, write_json_atomic, write_text_atomic
from maisac_ros.storage.design_file import load_design, save_design
from maisac_ros.storage.host_facts import host_facts, with_host
from maisac_ros.studies.executor import ExecutionSpec, TaskRunner

__all__ = ['RESULT_KEYS', 'design_path', 'markdown_table', 'output_suffix', 'reproduce']

FIG2_RHO = 0.5
SCHEMES_BY_COST = ('proposed', 'b2', 'b3', 'b1')  # slowest design first
FIG2_DIRECT_REALISATIONS = 400  # noisy maps averaged per panel of fig2_direct.png
RESULT_KEYS = (
    'scheme',
    'rho',
    'eve_reference',
    'p_eve_true',
    'p_eve_true_se',
    'p_eve_dummy',
    'p_eve_dummy_se',
    'p_eve_other',
    'p_eve_other_se',
    'p_eve_none',
    'p_eve_none_se',
    'p_bs_detect',
    'p_bs_detect_se',
    'p_bs_strongest_true',
    'sinr_bs_true',
    'psi_eve',
    'delta_dom',
    'min_sinr_dl',
    'feasible',
    'design',
    'host',
    'seconds',
    'reused',
)


def output_suffix(config: Config) -> str:
    """'' for the paper's Eve, '_direct' for the reference-channel Eve: both sets of results can
    sit beside one set of designs."""
    return '' if config.sensing.eve_reference == 'code' else '_' + config.sensing.eve_reference


def design_path(out: Path, scheme: str, rho: float) -> Path:
    return out / 'designs' / f'{scheme}_rho{rho:.3f}.npz'


def _design_job(job: tuple[Config, str, float, int]) -> tuple[str, float, object, float, dict]:
    """Task: optimise one design (config, scheme, rho, seed); returns (scheme, rho, design, seconds,
    the facts of the host that computed it - also the design's ``metrics['host']``). The client
    saves it: a worker on another host need not see the output directory."""
    config, scheme, rho, seed = job
    started = time.perf_counter()
    design = optimize(config, scheme, rho, seed)
    seconds = time.perf_counter() - started
    facts = host_facts()
    return scheme, rho, with_host(design, facts), seconds, facts


def _reusable(path: Path, config: Config, seed: int) -> bool:
    if not path.is_file():
        return False
    try:
        d = load_design(path, config)
    except MaisacInputError:
        return False
    return d.config_sha256 == config.sha256 and d.seed == seed


def reproduce(
    config: Config,
    figure: str,
    out: str | Path,
    rho_list=None,
    jobs: int = 1,
    trials: int | None = None,
    seed: int | None = None,
    quiet: bool = False,
    overrides=None,
    config_path=None,
    scheduler: str | None = None,
) -> list[dict]:
    """Run the designs and evaluations for `figure` (fig2 | fig3 | all); returns the result records.

    The designs run on `studies.executor`: serially for jobs = 1, else on a local Dask cluster of
    `jobs` workers, or on the external scheduler `scheduler` ('tcp://HOST:PORT').
    Every argument is checked before the first design starts; every output file is written
    atomically (`maisac_ros.storage.atomic`), so a run that fails leaves the previous results whole.
    """
    if figure not in ('fig2', 'fig3', 'all'):
        raise MaisacInputError('figure', 'fig2, fig3 or all', figure)
    if trials is not None and (isinstance(trials, bool) or not isinstance(trials, int) or trials < 1):
        raise MaisacInputError('--trials', 'an integer >= 1', trials)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise MaisacInputError('--jobs', 'an integer >= 1', jobs)
    seed = config.optimizer.seed if seed is None else int(seed)
    if not 0 <= seed < 2**63:
        raise MaisacInputError('--seed', 'an integer in [0, 2^63 - 1]', seed)
    rhos = [float(r) for r in (rho_list if rho_list is not None else config.optimizer.rho_list)]
    for r in rhos:
        if not (np.isfinite(r) and 0 < r <= 100):
            raise MaisacInputError('--rho-list', 'numbers in (0, 100]', r)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if figure == 'fig2':
        rhos = [FIG2_RHO]
    elif figure == 'all' and not any(np.isclose(rhos, FIG2_RHO)):
        rhos = sorted(rhos + [FIG2_RHO])
    tasks = [(s, r) for r in rhos for s in SCHEMES]
    started = time.perf_counter()
    seconds: dict[tuple[str, float], float] = {}
    reused: set[tuple[str, float]] = set()
    hosts: dict[str, dict] = {}  # fingerprint -> facts of every host that computed a design of this run
    todo = []
    for scheme, rho in tasks:
        path = design_path(out, scheme, rho)
        if _reusable(path, config, seed):
            reused.add((scheme, rho))
            seconds[(scheme, rho)] = float(load_design(path).metrics.get('seconds', 0.0))
        else:
            todo.append((scheme, rho))
    # slow schemes first so the pool stays busy to the end
    todo.sort(key=lambda t: SCHEMES_BY_COST.index(t[0]))
    bar = tqdm(total=len(tasks), initial=len(reused), desc='designs', unit='design', disable=quiet)
    executor = 'nothing to run'
    if todo:
        spec = ExecutionSpec(scheduler=scheduler, workers=None if scheduler else jobs).for_tasks(len(todo))
        with TaskRunner(spec, name='maisac-reproduce') as runner:
            executor = runner.description
            # the key names the config too: two runs on one shared scheduler never share a task by mistake
            jobs_list = [(f'{config.sha256[:16]}-{s}-rho{r:.6g}-s{seed}', (config, s, r, seed)) for s, r in todo]
            for _, (scheme, rho, design, sec, facts) in runner.run(
                _design_job, jobs_list, priority=lambda job: -SCHEMES_BY_COST.index(job[1])
            ):
                save_design(design_path(out, scheme, rho), design)
                hosts[facts['fingerprint']] = facts
                seconds[(scheme, rho)] = sec
                bar.set_postfix_str(f'{scheme} rho={rho:g} {sec:.1f}s')
                bar.update(1)
    bar.close()
    design_seconds = time.perf_counter() - started

    records, designs = [], {}
    for scheme, rho in tqdm(tasks, desc='monte carlo', unit='design', disable=quiet, leave=False):
        path = design_path(out, scheme, rho)
        design = load_design(path, config)
        designs[(scheme, rho)] = design
        mc = monte_carlo(design, config, trials_per_point=trials).probabilities()
        m = design.metrics
        records.append(
            {
                'scheme': scheme,
                'rho': rho,
                'eve_reference': config.sensing.eve_reference,
                **{k: mc[k] for k in RESULT_KEYS if k in mc},
                'sinr_bs_true': m['sinr_bs_true'],
                'psi_eve': m['psi_eve'],
                'delta_dom': m['delta_dom'],
                'min_sinr_dl': float(np.min(m['sinr_dl'])),
                'feasible': bool(m['feasible']),
                'design': str(path.relative_to(out)),
                'host': m.get('host', ''),  # fingerprint of the host that computed it ('' if not recorded)
                'seconds': round(seconds[(scheme, rho)], 3),
                'reused': (scheme, rho) in reused,
            }
        )
    suffix = output_suffix(config)
    _write_tables(out, records, suffix)
    if figure in ('fig2', 'all'):
        _fig2(out, designs, config, suffix)
    if figure in ('fig3', 'all'):
        _fig3(out, records, suffix)
    total = time.perf_counter() - started
    summary = {
        'figure': figure,
        'rho_list': rhos,
        'seed': seed,
        'jobs': jobs,
        'executor': executor,
        'eve_reference': config.sensing.eve_reference,
        'config_sha256': config.sha256,
        'host': host_facts(),  # where the Monte Carlo and the tables ran (storage.host_facts)
        'design_hosts': hosts,  # where this run's designs were computed, by fingerprint (records' 'host')
        'design_seconds': round(design_seconds, 2),
        'total_seconds': round(total, 2),
        'designs_reused': len(reused),
        'designs_computed': len(todo),
        **(
            {}
            if config.world.ideal and config.world.eve_positions.kind == 'grid'
            else {'world': config.world.to_json()}
        ),
    }
    write_json_atomic(out / f'run{suffix}.json', summary)
    _print_table(records)
    eve = '' if not suffix else f'; {config.sensing.eve_reference}-reference Eve, outputs *{suffix}'
    print(f'{len(todo)} designs computed, {len(reused)} reused; {total:.1f} s in all{eve}; outputs in {out}')
    return records


def _write_tables(out: Path, records: list[dict], suffix: str = '') -> None:
    write_json_atomic(out / f'results{suffix}.json', records)
    write_text_atomic(out / f'results{suffix}.md', markdown_table(records))
    with atomic_output(out / f'results{suffix}.csv') as tmp, open(tmp, 'w', newline='') as fh:
        writer = csv.DictWriter(fh, fieldnames=list(RESULT_KEYS))
        writer.writeheader()
        for rec in records:
            writer.writerow({k: rec.get(k, '') for k in RESULT_KEYS})


def markdown_table(records: list[dict]) -> str:
    """The results as a Markdown table (written to results.md)."""
    head = (
        '| scheme | rho | P(true) | P(dummy) | P(other) | P(none) | BS P_D | SINR_BS | Psi_E | min SINR_DL | s |\n'
        '|---|---|---|---|---|---|---|---|---|---|---|\n'
    )
    rows = []
    for r in sorted(records, key=lambda r: (r['rho'], SCHEMES.index(r['scheme']))):
        rows.append(
            f'| {r["scheme"]} | {r["rho"]:.1f} | {r["p_eve_true"]:.3f} ± {r["p_eve_true_se"]:.3f} | '
            f'{r["p_eve_dummy"]:.3f} ± {r["p_eve_dummy_se"]:.3f} | {r["p_eve_other"]:.3f} | '
            f'{r["p_eve_none"]:.3f} | {r["p_bs_detect"]:.3f} | {r["sinr_bs_true"]:.2f} | '
            f'{r["psi_eve"]:.2f} | {r["min_sinr_dl"]:.3f} | {r["seconds"]:.1f} |'
        )
    return head + '\n'.join(rows) + '\n'


def _print_table(records: list[dict]) -> None:
    print(
        f'{"scheme":>9} {"rho":>5} {"P(true)":>8} {"P(dummy)":>9} {"P(other)":>9} {"P(none)":>8} '
        f'{"BS P_D":>7} {"SINR_BS":>8} {"Psi_E":>8} {"minDL":>6} {"feas":>5} {"sec":>6}'
    )
    for r in sorted(records, key=lambda r: (r['rho'], SCHEMES.index(r['scheme']))):
        print(
            f'{r["scheme"]:>9} {r["rho"]:5.2f} {r["p_eve_true"]:8.3f} {r["p_eve_dummy"]:9.3f} '
            f'{r["p_eve_other"]:9.3f} {r["p_eve_none"]:8.3f} {r["p_bs_detect"]:7.3f} {r["sinr_bs_true"]:8.3f} '
            f'{r["psi_eve"]:8.3f} {r["min_sinr_dl"]:6.2f} {r["feasible"]!s:>5} {r["seconds"]:6.1f}'
        )


def _fig2(out: Path, designs: dict, config: Config, suffix: str = '') -> None:
    """Eve's maps at rho = 0.5, worst-case grid point of each design: the paper Eve's expected
    maps, or (reference-channel Eve, no closed form) the mean of her noisy maps there."""
    from maisac_ros.viz.figures import plot_map_panels

    sc = config.scenario
    direct = config.sensing.eve_reference == 'direct'
    maps, titles = [], []
    rho = min({r for _, r in designs}, key=lambda r: abs(r - FIG2_RHO))
    for scheme in ('b1', 'b2', 'b3', 'proposed'):
        d = designs[(scheme, rho)]
        a = analyse(d.w, d.p_tx, d.p_rx, config, DDKernel.build(d.code, sc))
        s = a.surrogates
        worst = int(np.argmin(s.sinr_eve_dummy - s.sinr_eve_true))
        if direct:
            maps.append(mean_eve_maps(d, config, np.array([worst]), n_real=FIG2_DIRECT_REALISATIONS)[0])
        else:
            maps.append(a.eve_maps[worst])
        p = sc.eve_grid_m[worst]
        titles.append(f'{SCHEME_LABELS[scheme]} (Eve at {p[0]:.1f}, {p[1]:.1f} m)')
    what = f'Reference-channel Eve, mean of {FIG2_DIRECT_REALISATIONS} maps' if direct else "Eve's expected DD maps"
    plot_map_panels(
        maps,
        titles,
        sc,
        out / f'fig2{suffix}.png',
        common_reference=True,
        ncols=2,
        suptitle=f'{what} at rho = {rho:g} (worst-case grid point), common peak',
    )


SCHEME_LABELS = {'b1': 'Benchmark 1', 'b2': 'Benchmark 2', 'b3': 'Benchmark 3', 'proposed': 'Proposed'}


def _probability_plot(path: Path, title: str, ylabel: str, curves) -> None:
    """One figure of probabilities vs rho with standard-error bars: curves = (records, key, style)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    for recs, key, style in curves:
        ax.errorbar(
            [r['rho'] for r in recs], [r[key] for r in recs], [r[key + '_se'] for r in recs], capsize=3, **style
        )
    ax.set_xlabel(r'$\rho = A_r / A_t$')
    ax.set_ylabel(ylabel)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=130)
    finally:
        plt.close(fig)


def _fig3(out: Path, records: list[dict], suffix: str = '') -> None:
    by = {s: sorted((r for r in records if r['scheme'] == s), key=lambda r: r['rho']) for s in SCHEMES}
    prop = by['proposed']
    _probability_plot(
        out / f'fig3a{suffix}.png',
        "(a) proposed: Eve's decision probabilities" + (' (reference-channel Eve)' if suffix else ''),
        'probability',
        [
            (prop, 'p_eve_dummy', {'marker': 'o', 'label': 'P(dummy)'}),
            (prop, 'p_eve_true', {'marker': 's', 'label': 'P(true)'}),
            (prop, 'p_bs_detect', {'marker': '^', 'linestyle': '--', 'label': 'BS $P_D$'}),
        ],
    )
    _probability_plot(
        out / f'fig3b{suffix}.png',
        '(b) Eve false-alarm probability' + (' (reference-channel Eve)' if suffix else ''),
        'P(dummy)  (Eve false alarm)',
        [
            (by[s], 'p_eve_dummy', {'marker': m, 'label': SCHEME_LABELS[s]})
            for s, m in (('proposed', 'o'), ('b1', 's'), ('b2', '^'), ('b3', 'v'))
        ],
    )
