"""`maisac optimize` (one design) and `maisac reproduce` (the paper's Fig. 2 and Fig. 3)."""

from __future__ import annotations

import argparse
import os
import sys
import time

from tqdm import tqdm

from maisac_ros.commands.options import (
    choice,
    config_from_args,
    integer,
    output_dir,
    output_file,
    parse_overrides,
    positive_int,
    rho_value,
    seed_int,
    shown,
)
from maisac_ros.errors import MaisacInputError
from maisac_ros.optim.optimizer import OptimizerOptions, optimize
from maisac_ros.optim.stages import SCHEME_STAGES
from maisac_ros.storage.design_file import save_design


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('optimize', help='design W and the MA trajectories for one scheme and rho')
    p.add_argument(
        '--scheme', default='proposed', type=choice(*SCHEME_STAGES), help='proposed | b1 | b2 | b3 (default proposed)'
    )
    p.add_argument('--rho', type=rho_value, required=True, help='area ratio A_r / A_t, in (0, 100]')
    p.add_argument('--seed', type=seed_int, default=None, help='initialisation/optimiser seed (default optimizer.seed)')
    p.add_argument('-o', '--output', type=output_file('.npz'), required=True, metavar='D.npz')
    p.add_argument(
        '--jobs',
        type=positive_int,
        default=None,
        help='processes for the independent warm starts (default: min(cores, R))',
    )
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_optimize)

    p = sub.add_parser('reproduce', help="the paper's Fig. 2 and Fig. 3: designs, Monte Carlo, figures, tables")
    p.add_argument('figure', nargs='?', default='all', choices=('fig2', 'fig3', 'all'))
    p.add_argument('--out', type=output_dir, required=True, metavar='DIR')
    p.add_argument(
        '--rho-list', type=rho_value, nargs='+', default=None, help='default optimizer.rho_list (fig3 and all)'
    )
    p.add_argument(
        '--jobs',
        type=positive_int,
        default=None,
        help='local Dask cluster size (default: cores); 1 = serial, no cluster',
    )
    p.add_argument(
        '--scheduler',
        metavar='tcp://HOST:PORT',
        default=None,
        help='run the designs on the workers of this Dask scheduler (started with `dask scheduler`)',
    )
    p.add_argument('--trials', type=positive_int, default=None, help='realisations per Eve grid point (default 50)')
    p.add_argument('--seed', type=seed_int, default=None, help='optimiser seed (default optimizer.seed)')
    p.add_argument(
        '--seeds',
        type=integer(1, 10000),
        default=None,
        metavar='N',
        help='Fig. 3 over N seeds (seed, seed + 1, ...): mean and min-max band, the acceptance list '
        'over seeds (acceptance.md)',
    )
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_reproduce)


class StageProgress:
    """tqdm bar over the AO iterations of a scheme's stages: stage, iteration, objective."""

    def __init__(self, config, scheme: str, disable: bool):
        it = config.optimizer.stage_iterations
        if config.optimizer.method == 'gradient':  # one L-BFGS solve per stage (and per start)
            r = config.optimizer.random_starts
            total = {'proposed': r + 3, 'b2': r + 1, 'b3': 1, 'b1': 0}[scheme]
            self.bar = tqdm(total=total, desc=scheme, unit='stage', disable=disable, leave=False)
            return
        total = {
            'proposed': config.optimizer.random_starts * it['mws'] + it['hc'] + it['edd'] + it['bcp'],
            'b2': config.optimizer.random_starts * it['mws'] + it['hc'] + it['edd'] + it['bcp'],
            'b3': it['hc'] + it['edd'] + it['bcp'],
            'b1': 0,
        }[scheme]
        self.bar = tqdm(total=total, desc=scheme, unit='it', disable=disable, leave=False)

    def __call__(self, stage: str, iteration: int, objective: float) -> None:
        self.bar.set_postfix_str(f'{stage} #{iteration} obj={objective:.4f}')
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def cmd_optimize(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    jobs = args.jobs if args.jobs is not None else min(os.cpu_count() or 1, config.optimizer.random_starts)
    progress = StageProgress(config, args.scheme, args.quiet)
    started = time.perf_counter()
    try:
        design = optimize(
            config, args.scheme, args.rho, args.seed, progress=progress, opts=OptimizerOptions(workers=jobs)
        )
    finally:
        progress.close()
    save_design(args.output, design)
    m = design.metrics
    print(
        f'wrote {shown(args.output)}: scheme {args.scheme}, rho={args.rho:g}, {time.perf_counter() - started:.1f} s, '
        f'{m.get("evaluations", 0)} evaluations'
    )
    print(
        f'  Psi_E={m["psi_eve"]:.4f}  Delta dom/thr/pk={m["delta_dom"]:.3f}/{m["delta_thr"]:.3f}/'
        f'{m["delta_pk"]:.3f}  SINR_BS={m["sinr_bs_true"]:.3f}  min SINR_DL={min(map(min, m["sinr_dl"])):.3f}  '
        f'feasible={m["feasible"]}'
    )
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from distributed import KilledWorker

    from maisac_ros.studies.executor import execution_spec
    from maisac_ros.studies.reproduce import FIG2_RHO, reproduce

    if args.figure == 'fig2' and args.rho_list is not None:
        raise MaisacInputError('--rho-list', f'given with fig3 or all (fig2 is at rho = {FIG2_RHO:g})', args.rho_list)
    config = config_from_args(args)
    spec = execution_spec(args.scheduler, args.jobs, workers_option='--jobs')
    try:
        if args.seeds is not None:
            return _reproduce_over_seeds(args, config, spec)
        reproduce(
            config,
            args.figure,
            args.out,
            rho_list=args.rho_list,
            jobs=spec.local_workers(),
            trials=args.trials,
            seed=args.seed,
            quiet=args.quiet,
            overrides=parse_overrides(args.set or []),
            config_path=args.config,
            scheduler=spec.scheduler,
        )
    except KilledWorker as exc:
        print(f'maisac reproduce: error: {exc} (the designs finished so far are in {args.out})', file=sys.stderr)
        return 1
    return 0


def _reproduce_over_seeds(args: argparse.Namespace, config, spec) -> int:
    from maisac_ros.studies.over_seeds import acceptance_markdown, reproduce_over_seeds

    first = config.optimizer.seed if args.seed is None else args.seed
    seeds = tuple(range(first, first + args.seeds))
    result = reproduce_over_seeds(
        config, args.figure, args.out, seeds, rho_list=args.rho_list, trials=args.trials, spec=spec, quiet=args.quiet
    )
    s = result['summary']
    print(acceptance_markdown(result['acceptance']), end='')
    where = f' on {s.executor}' if s.computed else ''
    print(
        f'{len(s.rows)} tasks (seeds {seeds[0]}-{seeds[-1]}): {s.computed} computed, {s.reused} reused; '
        f'{result["seconds"]:.1f} s{where}; outputs in {args.out}'
    )
    return 0
