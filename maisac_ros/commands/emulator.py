"""`maisac launch | demo`: run the ROS 2 emulator graph as separate processes.

* ``launch``  the whole graph (optimizer, bs_tx, channel, one eve_<detector> per detector,
  bs_sensing, ue_rx, monitor; the recorder with ``--record``) until ``--cpis`` CPIs are done or
  Ctrl-C. Node output is shown prefixed with the node name and kept in the run directory.
* ``demo``  the main job: the graph for 20 CPIs with the optimiser's design (full AO, then one
  warm-start step per CPI), then a summary table — Eve's outcome counts per detector, the BS's
  P_D, the UE SINRs — and ``summary.json`` / ``summary.txt`` in ``--output``.

The global ``--config`` / ``--set`` reach every node (parameters ``config_file`` /
``config_overrides``); ``-p NODE.PARAM=VALUE`` sets any node parameter.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml

from maisac_ros.commands.options import parse_overrides
from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root
from maisac_ros.ros.launcher import GraphOptions, Launcher, build_graph


def _add_graph_args(p: argparse.ArgumentParser, cpis_default: int | None) -> None:
    g = p.add_argument_group('graph')
    g.add_argument('--params', metavar='FILE', help='ROS 2 params YAML (default config/emulator.yaml)')
    g.add_argument(
        '--cpis',
        type=int,
        default=cpis_default,
        metavar='N',
        help='CPIs to run; 0 = until Ctrl-C (default: '
        + ('n_cpis of the params file, 20' if cpis_default is None else str(cpis_default))
        + ')',
    )
    g.add_argument('--timing', choices=('lockstep', 'free'), help='lockstep (default) or free')
    g.add_argument('--rate-factor', type=float, metavar='R', help='free mode: x real time; 0 = as fast as possible')
    g.add_argument('--seed', type=int, help='run seed of the symbol and noise streams')
    g.add_argument(
        '--detectors', nargs='+', metavar='NAME', help='Eve detectors, one node each (default paper ca_cfar)'
    )
    g.add_argument('--eve-index', type=int, metavar='I', help="Eve's actual location: grid point I")
    g.add_argument('--design', metavar='D.npz', help='first design from a design file (skips the full AO)')
    g.add_argument('--scheme', choices=('proposed', 'b1', 'b2', 'b3'), help='design scheme (default proposed)')
    g.add_argument('--rho', type=float, help='area ratio A_r / A_t (default 0.5)')
    g.add_argument('--budget', choices=('full', 'init'), help='first design: full AO or the initialisation')
    g.add_argument('--no-reoptimize', action='store_true', help='keep the first design (no per-CPI warm start)')
    g.add_argument(
        '-p',
        '--param',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='set a node parameter (YAML value), e.g. -p channel.eve_velocity_mps=[0,1,0]',
    )
    g.add_argument('--record', metavar='OUT.mcap', help='also record the topics (recorder node)')
    g.add_argument('--output', metavar='DIR', help='run directory: params.yaml and one log per node')
    g.add_argument('--timeout', type=float, metavar='S', help='stop (status 1) if the run takes longer')


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('launch', help='run the ROS 2 emulator graph (separate processes) until done or Ctrl-C')
    _add_graph_args(p, None)
    p.add_argument('--quiet', action='store_true', help="do not echo the nodes' output (logs are kept)")
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser('demo', help='the graph for 20 CPIs with the optimised design, then a summary table')
    _add_graph_args(p, 20)
    p.add_argument('--echo', action='store_true', help="echo the nodes' output")
    p.set_defaults(func=cmd_demo)


def graph_options(
    args: argparse.Namespace, monitor: bool | None = None, summary_file: Path | None = None
) -> GraphOptions:
    """argparse namespace -> GraphOptions (the global --config/--set become node parameters)."""
    if args.cpis is not None and args.cpis < 0:
        raise MaisacInputError('--cpis', 'an integer >= 0', args.cpis)
    if args.rate_factor is not None and not args.rate_factor >= 0:
        raise MaisacInputError('--rate-factor', 'a number >= 0', args.rate_factor)
    overrides = parse_overrides(args.set or [])
    config = load_config(args.config, overrides)  # validate here: one clear error, not 8
    set_params: dict[str, dict] = {}
    for item in args.param:
        key, sep, value = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or not node or not name:
            raise MaisacInputError('-p', 'NODE.PARAM=VALUE', item)
        set_params.setdefault(node.strip(), {})[name.strip()] = yaml.safe_load(value)
    opt = set_params.setdefault('optimizer', {})
    for key, value in (('scheme', args.scheme), ('rho', args.rho), ('initial_budget', args.budget)):
        if value is not None:
            opt[key] = value
    if args.design:
        path = Path(args.design).resolve()
        if not path.is_file():
            raise MaisacInputError('--design', 'an existing design file', args.design)
        opt['design_file'] = str(path)
    if args.no_reoptimize:
        opt['reoptimize'] = False
    if args.eve_index is not None:
        if not 0 <= args.eve_index < config.scenario.n_eve:
            raise MaisacInputError('--eve-index', f'an index in 0 .. {config.scenario.n_eve - 1}', args.eve_index)
        set_params.setdefault('channel', {})['eve_grid_index'] = args.eve_index
    if not opt:
        del set_params['optimizer']
    return GraphOptions(
        params_file=Path(args.params) if args.params else None,
        n_cpis=args.cpis,
        timing=args.timing,
        rate_factor=args.rate_factor,
        seed=args.seed,
        detectors=args.detectors,
        monitor=monitor,
        summary_file=summary_file,
        set_params=set_params,
        record=Path(args.record) if args.record else None,
        config_file=str(Path(args.config).resolve()) if args.config else None,
        config_overrides=yaml.safe_dump(overrides, default_flow_style=True).strip() if overrides else None,
    )


def _run_dir(args: argparse.Namespace, default: Path) -> Path:
    return Path(args.output) if args.output else default


def cmd_launch(args: argparse.Namespace) -> int:
    opts = graph_options(args)
    specs, params = build_graph(opts)
    run_dir = _run_dir(args, project_root() / '.ros' / 'launch' / time.strftime('%Y%m%d_%H%M%S'))
    launcher = Launcher(specs, params, run_dir, echo=not args.quiet)
    launcher.message(
        f'{len(specs)} nodes ({", ".join(s.name for s in specs)}); params and logs in {run_dir}; Ctrl-C stops'
    )
    code = launcher.run(timeout_s=args.timeout)
    if code == 0:
        launcher.message('run complete')
    return code


# ------------------------------------------------------------------------------------ demo
def _db(x: float) -> str:
    return f'{10 * np.log10(x):6.2f} dB' if x > 0 else '   -inf dB'


def summary_table(summary: dict, params: dict) -> str:
    """The demo's text table (per detector, BS, UE, pulse accounting, then per CPI)."""
    opt = params.get('optimizer', {}).get('ros__parameters', {})
    ch = params.get('channel', {}).get('ros__parameters', {})
    common = params.get('/**', {}).get('ros__parameters', {})
    scheme = opt.get('scheme', 'proposed')
    first = opt.get('design_file') or (
        'the B1 initialisation' if opt.get('initial_budget') == 'init' else f'the full AO of {scheme}'
    )
    then = f'a warm start of {scheme} every CPI' if opt.get('reoptimize', True) else 'kept for every CPI'
    lines = [
        f'{summary["cpis"]} CPIs, {common.get("timing", "lockstep")}, seed {common.get("seed")}, rho '
        f'{opt.get("rho", 0.5)}, Eve at grid point {ch.get("eve_grid_index", 0)}',
        f'design: {first}, then {then}',
        '',
    ]
    lines.append(
        f'{"Eve detector":<14}{"CPIs":>6}' + ''.join(f'{o:>8}' for o in OUTCOMES) + f'{"P(true)":>10}{"P(dummy)":>10}'
    )
    for d in summary['detectors']:
        e = summary['eve'][d]
        n = max(e['cpis'], 1)
        lines.append(
            f'{d:<14}{e["cpis"]:>6}'
            + ''.join(f'{e[o]:>8}' for o in OUTCOMES)
            + f'{e["true"] / n:>10.3f}{e["dummy"] / n:>10.3f}'
        )
    bs = summary['bs']
    lines += [
        '',
        f'BS  P_D = {bs["p_d"]:.3f} ({bs["detected"]}/{bs["cpis"]} CPIs: D_BS(true bin) above eta_BS)'
        if bs['p_d'] is not None
        else 'BS  no detections received',
        '',
    ]
    ue = summary['ue']
    lines.append(f'{"DL user":<9}{"measured SINR (mean)":>26}{"design SINR (min over pulses)":>34}')
    design_sinr = ue['sinr_dl_design_min'] or [float('nan')] * len(ue['sinr_dl_mean'])
    for k, (m, d) in enumerate(zip(ue['sinr_dl_mean'], design_sinr, strict=True)):
        lines.append(f'{k:<9}{m:>14.3f} ({_db(m)}){d:>20.3f} ({_db(d)})')
    lines.append('')
    lost = {n: v['pulses_lost'] for n, v in summary['nodes'].items()}
    bad = {n: v['malformed'] for n, v in summary['nodes'].items() if v['malformed']}
    lines.append(
        'pulses lost per consumer: '
        + ', '.join(f'{n} {v}' for n, v in lost.items())
        + (f'; malformed: {bad}' if bad else '')
    )
    rows = summary['per_cpi']
    if rows and len(rows) <= 50:
        lines += [
            '',
            f'{"CPI":>4}  {"design":<20}' + ''.join(f'{d:>10}' for d in summary['detectors']) + f'{"BS":>6}  SINR_DL',
        ]
        for r in rows:
            eve = ''.join(f'{r["eve"].get(d, {}).get("outcome", "-"):>10}' for d in summary['detectors'])
            bs_txt = 'det' if r.get('bs', {}).get('detected') else '-'
            sinr = ' '.join(f'{s:.2f}' for s in r.get('sinr_dl', []))
            lines.append(f'{r["cpi"]:>4}  {r.get("design_id", "")[:20]:<20}{eve}{bs_txt:>6}  {sinr}')
    return '\n'.join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    out = _run_dir(args, Path('out') / 'demo')
    summary_path = (out / 'summary.json').resolve()
    summary_path.unlink(missing_ok=True)
    opts = graph_options(args, monitor=True, summary_file=summary_path)
    specs, params = build_graph(opts)
    n = params['monitor']['ros__parameters']['n_cpis']
    if n == 0:
        raise MaisacInputError('--cpis', 'an integer >= 1 for the demo', 0)
    opt = params['optimizer']['ros__parameters']
    launcher = Launcher(specs, params, out / 'logs', echo=args.echo)
    first = (
        'design file ' + opt['design_file']
        if opt.get('design_file')
        else 'the B1 initialisation'
        if opt.get('initial_budget') == 'init'
        else f'the full AO of {opt.get("scheme", "proposed")} (~15 s)'
    )
    launcher.message(f'{len(specs)} nodes, {n} CPIs; first design: {first}; logs in {out / "logs"}')
    seen = {'cpis': -1, 't': 0.0}

    def progress() -> None:
        now = time.monotonic()
        if now - seen['t'] < 1.0 or not summary_path.is_file():
            return
        seen['t'] = now
        try:
            cpis = json.loads(summary_path.read_text())['cpis']
        except (OSError, ValueError, KeyError):
            return
        if cpis != seen['cpis']:
            seen['cpis'] = cpis
            launcher.message(f'{cpis}/{n} CPIs')

    code = launcher.run(timeout_s=args.timeout, on_tick=progress)
    if code != 0:
        return code
    if not summary_path.is_file():
        launcher.message(f'the monitor wrote no summary ({summary_path})')
        return 1
    summary = json.loads(summary_path.read_text())
    table = summary_table(summary, params)
    (out / 'summary.txt').write_text(table + '\n')
    print(table)
    print(f'\nwrote {summary_path} and {out / "summary.txt"}')
    return 0
