"""`maisac robustness`: each impairment of the world swept over its strengths, every design evaluated
in every world (docs/robustness.md)."""

from __future__ import annotations

import argparse
import sys
import time

from maisac_ros.commands.options import (
    add_executor_options,
    config_from_args,
    output_dir,
    parse_overrides,
    positive_int,
    rho_value,
)

DEFAULT_SEEDS_TEXT = '42-51'


def register(sub: argparse._SubParsersAction) -> None:
    from maisac_ros.studies.impairments import IMPAIRMENTS
    from maisac_ros.studies.robustness import DEFAULT_RHO, DEFAULT_SCHEMES, DEFAULT_TRIALS

    p = sub.add_parser(
        'robustness',
        help='how far the deception holds: every impairment of the world over its strengths, with figures',
        description='Designs (scheme x seed, made once, in DIR/designs) evaluated in every world of each '
        "impairment's strength grid (Monte Carlo + the world's DL SINR, in DIR/worlds); per impairment a figure "
        'of Eve P(dummy), P(true), BS P_D and min SINR_DL against the strength; break points; '
        'robustness.json/.csv. Dask like sweep; a re-run computes only what DIR does not hold.',
    )
    p.add_argument('--out', type=output_dir, required=True, metavar='DIR', help='study directory (re-use it to resume)')
    p.add_argument(
        '--impairments',
        default=None,
        metavar='NAME,...',
        help=f'which impairments (default all: {",".join(IMPAIRMENTS)})',
    )
    p.add_argument(
        '--strengths',
        action='append',
        metavar='NAME=V1,V2,...',
        help="an impairment's strengths in its unit (m, Hz, rad, ratio; its ideal point is added), "
        'instead of its default grid; repeatable',
    )
    p.add_argument('--schemes', default=','.join(DEFAULT_SCHEMES), help='comma-separated, proposed among them')
    p.add_argument('--seeds', default=DEFAULT_SEEDS_TEXT, help=f'optimiser seeds (default {DEFAULT_SEEDS_TEXT})')
    p.add_argument('--rho', type=rho_value, default=DEFAULT_RHO, help=f'area ratio (default {DEFAULT_RHO:g})')
    p.add_argument(
        '--trials',
        type=positive_int,
        default=DEFAULT_TRIALS,
        help=f'Monte-Carlo trials per Eve point, per design and world (default {DEFAULT_TRIALS})',
    )
    add_executor_options(p)
    p.add_argument('--quiet', action='store_true', help='no progress bars')
    p.set_defaults(func=cmd_robustness)


def cmd_robustness(args: argparse.Namespace) -> int:
    from maisac_ros.errors import MaisacInputError
    from maisac_ros.studies.executor import execution_spec
    from maisac_ros.studies.impairments import parse_impairments, parse_strengths, strengths_of
    from maisac_ros.studies.robustness import plan_robustness, print_break_points, run_robustness
    from maisac_ros.studies.sweep import parse_schemes, parse_seeds, prepare_out_dir

    started = time.perf_counter()
    config = config_from_args(args)
    # everything is checked before a cluster starts: names, strengths, every world's config, the output
    impairments = parse_impairments(args.impairments)
    strengths = strengths_of(impairments, parse_strengths(args.strengths or [], impairments))
    schemes = parse_schemes(args.schemes)
    if 'proposed' not in schemes:
        raise MaisacInputError('--schemes', 'a list with proposed in it (the break points are its)', args.schemes)
    seeds = parse_seeds(args.seeds)
    spec = execution_spec(args.scheduler, args.workers)
    plan = plan_robustness(config, impairments, strengths, schemes, seeds, args.rho, args.trials)
    out = prepare_out_dir(args.out)
    from distributed import KilledWorker

    try:
        summary = run_robustness(
            plan,
            out,
            spec,
            quiet=args.quiet,
            extra_manifest={
                'config': str(args.config) if args.config else None,
                'set': parse_overrides(args.set or []),
            },
        )
    except KilledWorker as exc:
        print(f'maisac robustness: error: {exc} (the cells finished so far are in {out})', file=sys.stderr)
        return 1
    n_worlds = sum(len(v) for v in strengths.values())
    print(
        f'{len(impairments)} impairments, {n_worlds} strengths x {len(schemes)} schemes x {len(seeds)} seeds '
        f'(rho {args.rho:g}, {args.trials} trials per Eve point): designs {summary.designs_computed} computed, '
        f'{summary.designs_reused} reused; world evaluations {summary.cells_computed} computed, '
        f'{summary.cells_reused} reused'
        + (f' on {summary.executor}' if summary.cells_computed or summary.designs_computed else '')
    )
    if summary.study['break_points']:
        print('break points of the proposed design (mean over seeds, ± bootstrap se):')
        print_break_points(plan, summary.study['break_points'])
    print(f'results: {out / "robustness.json"}, {out / "robustness.csv"}, {out / "breakpoints.md"}')
    print(f'figures: {out}/robustness_<impairment>.png ({", ".join(i.name for i in impairments)})')
    print(f'elapsed {time.perf_counter() - started:.1f} s')
    return 0
