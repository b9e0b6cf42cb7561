"""`maisac sweep`: a grid of config overrides x seeds x schemes, one design + Monte Carlo per task."""

from __future__ import annotations

import argparse
import sys

from maisac_ros.commands.options import (
    add_executor_options,
    check_output_file,
    config_from_args,
    existing_dir,
    image_file,
    output_dir,
    parse_overrides,
)
from maisac_ros.model.design import SCHEMES
from maisac_ros.studies.executor import execution_spec
from maisac_ros.studies.sweep import parse_grid, parse_schemes, parse_seeds, plan_sweep, prepare_out_dir, run_sweep


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'sweep',
        help='grid of config overrides x seeds x schemes: designs + Monte Carlo on Dask',
        description='Every (grid point, seed, scheme) is one task: the design (optimize) and its '
        'Monte-Carlo evaluation. Results go to DIR/results.json and results.csv as '
        'tasks finish; a re-run computes only what DIR does not hold yet.',
    )
    p.add_argument(
        '--grid',
        action='append',
        metavar='KEY=V1,V2,...',
        help='one axis: a dotted config key and its values (YAML), e.g. scenario.p_sen=0.1,0.2; '
        'rho=0.3,0.5 (or optimizer.rho_list=...) is the rho axis (default: optimizer.rho_list); '
        'repeatable, the grid is the product of the axes',
    )
    p.add_argument(
        '--seeds',
        metavar='SEEDS',
        default=None,
        help='optimiser seeds: A-B, A,B,... or both, e.g. 0-19 (default: optimizer.seed)',
    )
    p.add_argument('--schemes', default=','.join(SCHEMES), help=f'comma-separated (default {",".join(SCHEMES)})')
    p.add_argument(
        '--out', type=output_dir, required=True, metavar='DIR', help='sweep directory (created; re-use it to resume)'
    )
    add_executor_options(p)
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        'plot-sweep',
        help="a sweep's (or robustness study's) table as a figure: mean ± se over seeds",
        description='Each --y quantity against the --x column, one line per value of --hue, averaged over '
        "the seeds (mean ± se: their spread, at least the trials' noise). Every other swept column must take "
        'one value: choose it with --where. Writes the figure and, beside it, a CSV of what it draws.',
    )
    p.add_argument('folder', type=existing_dir, metavar='DIR', help='a sweep or robustness output folder')
    p.add_argument('--x', required=True, metavar='KEY', help='the column on the x axis (e.g. rho, strength)')
    p.add_argument(
        '--y',
        required=True,
        metavar='KEY,...',
        help='the quantities, comma-separated (e.g. p_eve_dummy,p_eve_true,p_bs_detect); one panel each',
    )
    p.add_argument('--hue', default='scheme', metavar='KEY', help='one line per value of this column (none: one)')
    p.add_argument(
        '--where',
        action='append',
        metavar='KEY=VALUE',
        help='keep the rows with this value (e.g. impairment=csi_error); repeatable',
    )
    p.add_argument(
        '-o', '--output', type=image_file, default=None, metavar='FILE', help='the figure (default DIR/plot_<x>.png)'
    )
    p.set_defaults(func=cmd_plot_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    # everything is checked before a cluster starts: the axes, every grid point's config, the output
    axes = parse_grid(args.grid or [], config)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else (config.optimizer.seed,)
    schemes = parse_schemes(args.schemes)
    spec = execution_spec(args.scheduler, args.workers)
    plan = plan_sweep(config, axes, seeds, schemes)
    out = prepare_out_dir(args.out)
    from distributed import KilledWorker

    try:
        summary = run_sweep(
            plan,
            out,
            spec,
            quiet=args.quiet,
            extra_manifest={'config': args.config, 'set': parse_overrides(args.set or [])},
        )
    except KilledWorker as exc:
        print(f'maisac sweep: error: {exc} (the tasks finished so far are in {out})', file=sys.stderr)
        return 1
    print(
        f'{len(plan.tasks)} tasks ({len(plan.tasks) // (len(seeds) * len(schemes))} grid points x {len(seeds)} '
        f'seeds x {len(schemes)} schemes): {summary.computed} computed, {summary.reused} already in {out}; '
        f'{summary.seconds:.1f} s' + (f' on {summary.executor}' if summary.computed else '')
    )
    infeasible = [r for r in summary.rows if not r['feasible']]
    if infeasible:
        shown = ', '.join(
            ' '.join([f'{r["scheme"]} rho={r["rho"]:g} seed={r["seed"]}', *(f'{k}={r[k]}' for k in plan.override_keys)])
            for r in infeasible[:5]
        )
        print(
            f'{len(infeasible)} of {len(summary.rows)} designs are infeasible (feasible=False in the table): {shown}'
            + (', ...' if len(infeasible) > 5 else '')
        )
    print(f'results: {out / "results.json"}, {out / "results.csv"}')
    return 0


def cmd_plot_sweep(args: argparse.Namespace) -> int:
    from maisac_ros.studies.sweep_plot import load_sweep_table, parse_where, plot_sweep, sweep_curves

    ys = [y.strip() for y in args.y.split(',') if y.strip()]
    hue = None if args.hue == 'none' else args.hue
    where = parse_where(args.where or [])
    out = args.output or check_output_file(args.folder / f'plot_{args.x.replace("/", "_")}.png', '--output')
    sweep_curves(load_sweep_table(args.folder), args.x, ys, hue, where)  # every name checked before a file is written
    image, table, curves = plot_sweep(args.folder, args.x, ys, out, hue, where)
    print(f'{len(curves)} points ({len({r["hue"] for r in curves})} lines): {image}, {table}')
    return 0
