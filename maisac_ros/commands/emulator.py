"""`maisac launch | demo`: run the ROS 2 emulator graph as separate processes.

* ``launch``  the whole graph (optimizer, bs_tx, channel, one eve_<detector> per detector,
  bs_sensing, ue_rx, monitor; the recorder with ``--record``) until ``--cpis`` CPIs are done or
  Ctrl-C. Node output is shown prefixed with the node name and kept in the run directory; a
  progress line (a log line every ``--progress-every`` CPIs without a terminal) shows the CPIs
  done, the rate, the pulses lost and the latest decisions, a node stopped or a run without
  progress for ``--stall-timeout`` s stops the run naming the node (`maisac_ros.graph.watch`), and
  the end prints the demo's summary table (also after a failure: what came in) and what the
  bag holds.
  ``--nodes`` starts only some of them (one part of a graph split over hosts, each part launched
  with the same settings and ``--run-id`` on its host) and ``--peers`` names the other hosts DDS
  discovers (docs/multihost.md).
* ``demo``  the main job: the graph for 20 CPIs with the optimiser's design (full AO, then one
  warm-start step per CPI), then a summary table — Eve's outcome counts per detector, the BS's
  P_D, the UE SINRs — and ``summary.json`` / ``summary.txt`` in ``--output``.

The global ``--config`` / ``--set`` reach every node (parameters ``config_file`` /
``config_overrides``); ``-p NODE.PARAM=VALUE`` sets any node parameter.

Before any node starts, every argument and every node's parameters are checked as the nodes
would check them (`maisac_ros.commands.preflight`), the first design is loaded or (when it needs
no AO) made and checked against ``require_feasible``, and every path is made absolute against
the caller's working directory: bad input is one line and exit status 2, in a second, with
nothing started and nothing written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from maisac_ros.commands.options import (
    add_foxglove_option,
    existing_file,
    key_value,
    non_negative_float,
    non_negative_int,
    output_dir,
    output_file,
    parse_overrides,
    positive_float,
    positive_int,
    run_id,
    seed_int,
    shown,
    warn,
)
from maisac_ros.config import Config, load_config
from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.errors import MaisacInputError
from maisac_ros.graph import topics
from maisac_ros.graph.build import ROS_PARAMS, GraphOptions, ProcessSpec, build_graph, graph_config, launch_section
from maisac_ros.graph.description import DESIGNER, PACER, PROPAGATOR, RECORDER, REPORTER
from maisac_ros.graph.environment import parse_static_peers
from maisac_ros.graph.supervisor import Launcher
from maisac_ros.graph.watch import RunWatch, StatusLine, WatchSettings
from maisac_ros.paths import absolute_path
from maisac_ros.resources import project_root
from maisac_ros.storage.atomic import write_text_atomic
from maisac_ros.storage.ledger import ledger_path, report_path


def _add_graph_args(p: argparse.ArgumentParser, cpis_default: int | None) -> None:
    g = p.add_argument_group('graph')
    g.add_argument(
        '--params', type=existing_file, metavar='FILE', help='ROS 2 params YAML (default config/emulator.yaml)'
    )
    g.add_argument(
        '--cpis',
        type=non_negative_int,
        default=cpis_default,
        metavar='N',
        help='CPIs to run; 0 = until Ctrl-C (default: '
        + ('n_cpis of the params file, 20' if cpis_default is None else str(cpis_default))
        + ')',
    )
    g.add_argument('--timing', choices=('lockstep', 'free'), help='lockstep (default) or free')
    g.add_argument(
        '--transport',
        choices=('pulse', 'cpi'),
        help='pulse (default): one message per pulse per topic; cpi: one per CPI per topic, the same values',
    )
    g.add_argument(
        '--rate-factor',
        type=non_negative_float,
        metavar='R',
        help='free mode: x real time; 0 = as fast as possible',
    )
    g.add_argument('--seed', type=seed_int, help='run seed of the symbol and noise streams')
    g.add_argument(
        '--detectors', nargs='+', metavar='NAME', help='Eve detectors, one node each (default paper ca_cfar)'
    )
    g.add_argument('--eve-index', type=non_negative_int, metavar='I', help="Eve's actual location: grid point I")
    g.add_argument(
        '--design',
        type=existing_file,
        metavar='D.npz',
        help="first design from a design file (skips the full AO; rho = the design's)",
    )
    g.add_argument(
        '--force',
        action='store_true',
        help='accept a --design made for another problem (its problem_sha256: scenario, geometry, sensing differ)',
    )
    g.add_argument('--scheme', choices=('proposed', 'b1', 'b2', 'b3'), help='design scheme (default proposed)')
    g.add_argument('--rho', type=positive_float, help='area ratio A_r / A_t (default 0.5)')
    g.add_argument('--budget', choices=('full', 'init'), help='first design: full AO or the initialisation')
    g.add_argument('--no-reoptimize', action='store_true', help='keep the first design (no per-CPI warm start)')
    g.add_argument(
        '--allow-infeasible',
        action='store_true',
        help='run even if the first design breaks a constraint (optimizer.require_feasible=false)',
    )
    g.add_argument(
        '-p',
        '--param',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='set a node parameter (YAML value), e.g. -p channel.eve_velocity_mps=[0,1,0]',
    )
    g.add_argument(
        '--record', type=output_file('.mcap'), metavar='OUT.mcap', help='also record the topics (recorder node)'
    )
    g.add_argument(
        '--no-viz',
        action='store_true',
        help='leave out the viz node (the standard topics /maisac/viz/...: Images, MarkerArray, numbers)',
    )
    add_foxglove_option(g)
    g.add_argument('--output', type=output_dir, metavar='DIR', help='run directory: params.yaml and one log per node')
    g.add_argument('--timeout', type=positive_float, metavar='S', help='stop (status 1) if the run takes longer')
    g.add_argument(
        '--stall-timeout',
        type=non_negative_float,
        metavar='S',
        help='stop (status 1), naming the node, when a node is stopped or nothing progresses for S s; '
        '0 = never (default: maisac_launch.stall_timeout_s of the params file, 5)',
    )
    g.add_argument(
        '--progress-every',
        type=positive_int,
        metavar='N',
        help='without a terminal: a progress line every N CPIs (default: maisac_launch.progress_every, 10)',
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('launch', help='run the ROS 2 emulator graph (separate processes) until done or Ctrl-C')
    _add_graph_args(p, None)
    hosts = p.add_argument_group('a graph over several hosts (docs/multihost.md)')
    hosts.add_argument(
        '--nodes',
        metavar='NAME,...',
        help='start only these nodes of the graph (optimizer, bs_tx, channel, eve_<detector>, bs_sensing, '
        'ue_rx, monitor, viz, recorder); the other hosts start the rest with the same settings',
    )
    hosts.add_argument(
        '--peers',
        metavar='ADDR,...',
        help='IPv4 addresses or host names of the other hosts: DDS discovery reaches loopback and exactly '
        'these (ROS_STATIC_PEERS, no multicast); default: loopback only',
    )
    hosts.add_argument(
        '--run-id',
        type=run_id,
        metavar='ID',
        help="the run's id (default: a fresh one); every part of a split graph must have the same, or its "
        "nodes drop the other parts' messages as another run's",
    )
    p.add_argument('--quiet', action='store_true', help="do not echo the nodes' output (logs are kept)")
    p.set_defaults(func=cmd_launch, starts_ros=True)

    p = sub.add_parser('demo', help='the graph for 20 CPIs with the optimised design, then a summary table')
    _add_graph_args(p, 20)
    p.add_argument('--echo', action='store_true', help="echo the nodes' output")
    p.set_defaults(func=cmd_demo, starts_ros=True)


def graph_options(
    args: argparse.Namespace, monitor: bool | None = None, summary_file: Path | None = None
) -> tuple[GraphOptions, Config, dict[tuple[str, str], str]]:
    """argparse namespace -> (GraphOptions, the loaded config, the ``-p`` values as typed); the
    global --config/--set become node parameters. Every path in it is absolute (the argument
    types made them so)."""
    overrides = parse_overrides(args.set or [])
    config = load_config(args.config, overrides)  # validate here: one clear error, not 8
    if args.detectors:
        from maisac_ros.detectors.registry import available_detectors
        from maisac_ros.graph.topics import DIRECT_SUFFIX, split_eve_label

        known = sorted(available_detectors())
        for name in args.detectors:
            if split_eve_label(name)[0] not in known:
                raise MaisacInputError(
                    '--detectors',
                    f'one of {", ".join(known)} (or <name>{DIRECT_SUFFIX}: the reference-channel Eve)',
                    name,
                )
    if args.eve_index is not None and args.eve_index >= config.scenario.n_eve:
        raise MaisacInputError('--eve-index', f'an Eve grid index in 0 .. {config.scenario.n_eve - 1}', args.eve_index)
    set_params: dict[str, dict] = {}
    typed: dict[tuple[str, str], str] = {}
    for item in args.param:
        key, value = key_value(item, '-p', 'NODE.PARAM=VALUE', dotted=True, text_fallback=True)
        node, _, name = key.partition('.')
        set_params.setdefault(node.strip(), {})[name.strip()] = value
        typed[(node.strip(), name.strip())] = item.partition('=')[2]
    opt = set_params.setdefault(DESIGNER, {})
    for key, value in (('scheme', args.scheme), ('rho', args.rho), ('initial_budget', args.budget)):
        if value is not None:
            opt[key] = value
    if args.design:
        if args.budget is not None:
            raise MaisacInputError(
                '--budget', 'left out with --design (the design file is the first design)', args.budget
            )
        opt['design_file'] = str(args.design)
    if args.no_reoptimize:
        opt['reoptimize'] = False
    if args.allow_infeasible:
        opt['require_feasible'] = False
    if args.eve_index is not None:
        set_params.setdefault(PROPAGATOR, {})['eve_grid_index'] = args.eve_index
    if not opt:
        del set_params[DESIGNER]
    nodes = getattr(args, 'nodes', None)  # launch only
    options = GraphOptions(
        nodes=None if nodes is None else [n.strip() for n in nodes.split(',')],
        run_id=getattr(args, 'run_id', None),
        params_file=args.params,
        n_cpis=args.cpis,
        timing=args.timing,
        transport=args.transport,
        rate_factor=args.rate_factor,
        seed=args.seed,
        detectors=args.detectors,
        monitor=monitor,
        viz=False if args.no_viz else None,
        summary_file=summary_file,
        set_params=set_params,
        record=args.record,
        foxglove=args.foxglove,
        config_file=str(args.config) if args.config else None,
        config_overrides=yaml.safe_dump(overrides, default_flow_style=True).strip() if overrides else None,
    )
    return options, config, typed


def checked_graph(
    args: argparse.Namespace,
    monitor: bool | None = None,
    summary_file: Path | None = None,
    progress_file: Path | None = None,
    summary_at_end: bool = False,
) -> tuple[list[ProcessSpec], dict]:
    """The run's processes and effective params, checked before anything starts (exit 2 else):

    every node's parameters (`maisac_ros.commands.preflight.check_graph`, paths made absolute),
    ``--rate-factor`` only in free timing, and the first design: a design file is loaded with the
    config (made with another config: refused unless ``--force``), gives its rho to the
    optimiser (another ``--rho`` is refused), and a first design that needs no AO (design file,
    ``--budget init``, scheme b1) is checked against ``require_feasible`` here.

    ``progress_file``: the monitor's progress JSON (the launcher's progress line and stall watch);
    ``summary_at_end``: the monitor writes its summary only at the end and when stopped.
    """
    from maisac_ros.commands.preflight import check_graph

    options, config, typed = graph_options(args, monitor, summary_file)
    options.progress_file = progress_file
    if summary_at_end:
        options.set_params.setdefault(REPORTER, {}).setdefault('summary_period_s', 0.0)
    specs, params = build_graph(options)
    common = params['/**'][ROS_PARAMS]
    if args.rate_factor is not None and common.get('timing', 'lockstep') != 'free':
        raise MaisacInputError('--rate-factor', 'given with --timing free (lockstep paces itself)', args.rate_factor)
    values = check_graph(specs, params, config, typed)
    bridge = values.get('foxglove_bridge')
    if bridge is not None:  # the port free before anything starts (the node says so too, later)
        from maisac_ros.viz.foxglove import check_port_free

        check_port_free(bridge.port, bridge.host, '--foxglove' if args.foxglove is not None else 'foxglove_bridge.port')
    opt = values.get(DESIGNER)
    if opt is not None:
        _check_first_design(args, opt, params[DESIGNER][ROS_PARAMS], config)
    return specs, params


def _check_first_design(args: argparse.Namespace, opt, opt_params: dict, config: Config) -> None:
    """The optimiser's first design, as far as it can be known without running the AO."""
    from maisac_ros.model.design import design_matches, design_mismatch
    from maisac_ros.nodes.optimizer import REQUIRE_FEASIBLE_HINT, broken_constraints, instant_first_design
    from maisac_ros.storage.design_file import load_design

    design = None
    if opt.design_file:
        field = '--design' if args.design else 'optimizer.design_file'
        design = load_design(opt.design_file, config)
        if not design_matches(design, config):  # its problem (scenario, geometry, sensing), however found
            text = design_mismatch(shown(opt.design_file), design, config)
            if not args.force:
                raise MaisacInputError(
                    field, "a design made for the loaded config's problem (--force: use it anyway)", text
                )
            warn(args.command, text + '; used anyway (--force)')
        given_rho = args.rho if args.rho is not None else _explicit(args.param, 'optimizer.rho')
        if given_rho is not None and not math.isclose(float(given_rho), design.rho, rel_tol=1e-12):
            raise MaisacInputError('--rho', f"the design's rho = {design.rho:g} with {field} (or no --rho)", given_rho)
        opt_params['rho'] = opt.rho = design.rho  # the warm starts work at the design's rho
    first = instant_first_design(opt, config, design)
    if first is not None and opt.require_feasible:
        made, how = first
        bad = broken_constraints(made, config)
        if bad:
            counts = '; '.join(f'{v[0]}' + (f' (and {len(v) - 1} more)' if len(v) > 1 else '') for v in bad.values())
            raise MaisacInputError(
                f'first design ({how}, rho={opt.rho:g})',
                f'feasible while optimizer.require_feasible is true: {REQUIRE_FEASIBLE_HINT}',
                counts,
            )


def first_design_text(params: dict) -> str:
    """What the graph's first design will be and, for a full AO, how long the last one of the same
    kind took on this machine (`maisac_ros.storage.design_times`; a full AO takes ~15 s on a quiet
    2-core host, minutes on a slow one: no constant is right everywhere)."""
    from maisac_ros.optim.optimizer import ao_iterations
    from maisac_ros.storage.design_times import design_time_key, design_time_text, last_design_time

    opt = params[DESIGNER][ROS_PARAMS]
    scheme = opt.get('scheme', 'proposed')
    if opt.get('design_file'):
        return 'design file ' + opt['design_file']
    if opt.get('initial_budget') == 'init' or scheme == 'b1':
        return 'the B1 initialisation (instant)'
    config = graph_config(params['/**'][ROS_PARAMS])
    when = design_time_text(last_design_time(design_time_key(scheme, float(opt.get('rho', 0.5)), config)))
    total = ao_iterations(config, scheme)
    return f'the full AO of {scheme} ({when}; progress shown as it runs: at most {total} AO iterations)'


def _explicit(pairs: list[str], key: str):
    """The value of ``-p key=VALUE`` if given (the last one), else None."""
    found = None
    for item in pairs:
        k, value = key_value(item, '-p', 'NODE.PARAM=VALUE', dotted=True, text_fallback=True)
        if k == key:
            found = value
    return found


def _run_dir(args: argparse.Namespace, default: Path) -> Path:
    """The run directory, absolute (the nodes read its params.yaml from the project root)."""
    return args.output if args.output else absolute_path(default)


def cmd_launch(args: argparse.Namespace) -> int:
    run_dir = _run_dir(args, project_root() / '.ros' / 'launch' / time.strftime('%Y%m%d_%H%M%S'))
    peers = [] if args.peers is None else parse_static_peers(args.peers)
    specs, params = checked_graph(
        args, summary_file=run_dir / 'summary.json', progress_file=run_dir / 'progress.json', summary_at_end=True
    )
    for path in (run_dir / 'summary.json', run_dir / 'progress.json'):
        path.unlink(missing_ok=True)  # only now: a run with bad input leaves the last ones
    status = StatusLine()
    launcher = Launcher(specs, params, run_dir, echo=not args.quiet, status=status, peers=peers)
    run_id = params['/**'][ROS_PARAMS].get('run_id', '')
    launcher.message(
        f'{len(specs)} nodes ({", ".join(s.name for s in specs)}), run {run_id}; params and logs in {run_dir}'
        + (f'; recording to {args.record}' if args.record and RECORDER in params else '')
        + '; Ctrl-C stops'
    )
    if DESIGNER in params:
        launcher.message(f'first design: {first_design_text(params)}')
    bridge = params.get('foxglove_bridge', {}).get(ROS_PARAMS)
    if bridge is not None:
        launcher.message(foxglove_text(bridge))
    if peers:
        launcher.message(f'DDS discovery: loopback and the peers {", ".join(peers)} only (no multicast)')
    if args.nodes is not None:
        for line in part_notes(specs, run_id, given_run_id=args.run_id is not None):
            launcher.message(line)
    # the summary where the monitor writes it (a -p monitor.summary_file replaces the run directory's)
    monitor = params.get(REPORTER, {}).get(ROS_PARAMS, {})
    summary_file = Path(monitor['summary_file']) if monitor.get('summary_file') else run_dir / 'summary.json'
    code = run_watched(launcher, args, params, status, summary_file, run_dir / 'progress.json')
    if code == 0:
        launcher.message('run complete')
    return code


def foxglove_text(bridge: dict) -> str:
    """Where the Foxglove bridge serves the run and how to look at it."""
    from maisac_ros.paths import shown as shown_path
    from maisac_ros.viz.foxglove import DEFAULT_HOST, DEFAULT_PORT, layout_path

    host, port = bridge.get('host', DEFAULT_HOST), bridge.get('port', DEFAULT_PORT)
    return f'Foxglove: ws://{host}:{port} (Open connection -> Foxglove WebSocket; layout {shown_path(layout_path())})'


def part_notes(specs: Sequence[ProcessSpec], run_id: str, given_run_id: bool) -> list[str]:
    """What `maisac launch --nodes` says of the part it starts (docs/multihost.md): the run id
    the other parts need, what ends this part, and where the progress is shown."""
    names = {s.name for s in specs}
    notes = []
    if not given_run_id:
        notes.append(
            f'start every other part of this graph with --run-id {run_id}: a part of another run id is '
            "another run (its nodes drop this part's messages, bs_tx waits for their ready in vain)"
        )
    if not any(s.completes for s in specs):
        notes.append('this part runs neither bs_tx nor the monitor: it runs until Ctrl-C (or --timeout)')
    if REPORTER not in names:
        notes.append(
            'no monitor in this part: the progress line, the stall watch over the whole graph and the summary '
            "are on the monitor's host; here the stall watch notices only a node of this host stopped"
        )
    return notes


def whole_graph_params(args: argparse.Namespace) -> dict:
    """The params of the whole graph a part (``--nodes``) belongs to, as every host builds it from
    the same settings: what the stall watch (bs_tx's pace) and the summary table (the design, Eve's
    location) read of the nodes other hosts run."""
    return build_graph(dataclasses.replace(graph_options(args)[0], nodes=None))[1]


def watch_settings(args: argparse.Namespace, params: dict) -> WatchSettings:
    """--stall-timeout / --progress-every over the params file's maisac_launch section; the
    longest legitimate quiet time is a paced free run's CPI period."""
    section = launch_section(GraphOptions(params_file=args.params))
    stall = args.stall_timeout if args.stall_timeout is not None else section.get('stall_timeout_s', 5.0)
    every = args.progress_every if args.progress_every is not None else section.get('progress_every', 10)
    if isinstance(stall, bool) or not isinstance(stall, int | float) or not stall >= 0:
        raise MaisacInputError('maisac_launch.stall_timeout_s', 'a number of seconds >= 0 (0 = never)', stall)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise MaisacInputError('maisac_launch.progress_every', 'an integer >= 1', every)
    quiet = 0.0
    common = params['/**'][ROS_PARAMS]
    rate = params.get(PACER, {}).get(ROS_PARAMS, {}).get('rate_factor', 0.0)
    if common.get('timing') == 'free' and rate:
        sc = load_config(args.config, parse_overrides(args.set or [])).scenario
        quiet = 2 * sc.n_pulses * sc.pri_s / rate
    return WatchSettings(float(stall), int(every), quiet)


def run_watched(
    launcher: Launcher,
    args: argparse.Namespace,
    params: dict,
    status: StatusLine,
    summary_file: Path | None,
    progress_file: Path | None,
) -> int:
    """Run with the progress line and the stall watch, then the summary table and the bag's
    account; the launcher's exit status."""
    import os

    graph = params if getattr(args, 'nodes', None) is None else whole_graph_params(args)

    watch = RunWatch(
        progress_file,
        watch_settings(args, graph),
        status,
        launcher.message,
        domain=os.environ.get('ROS_DOMAIN_ID', '0'),
        local=None if getattr(args, 'nodes', None) is None else [s.name for s in launcher.specs],
    )
    code = launcher.run(timeout_s=args.timeout, on_tick=lambda: watch.tick(launcher.processes()))
    status.clear()
    bag_complete = report_run(launcher, params, code, summary_file, graph)
    if code == 0 and not bag_complete:
        launcher.message('the run finished, but its bag lacks messages the graph delivered (above): exit status 1')
        return 1
    return code


def report_run(
    launcher: Launcher, params: dict, code: int, summary_file: Path | None, graph: dict | None = None
) -> bool:
    """After the run: the summary table (a partial one if the run stopped early, written to
    summary.txt beside the summary), the messages of other runs dropped, and what the bag holds
    (or that it needs `maisac recover`). ``params``: the nodes this launcher ran; ``graph``: the
    whole graph's (a part of a split graph: `whole_graph_params`), for the table. Returns False
    when the bag lacks messages that the channel or the monitor accounted for."""
    summary = None
    if summary_file is not None and summary_file.is_file():
        try:
            summary = json.loads(summary_file.read_text())
        except ValueError:
            summary = None
    if summary_file is not None and summary is not None and summary.get('cpis'):
        table = summary_table(summary, params if graph is None else graph)
        write_text_atomic(summary_file.with_suffix('.txt'), table + '\n')
        if code != 0:
            print('\nthe run stopped early; what came in:')
        print(table)
    elif REPORTER in params and code != 0:
        launcher.message('no summary: the monitor had no result yet or did not stop cleanly')
    if RECORDER not in params:
        return True
    bag = Path(params[RECORDER][ROS_PARAMS]['output_file'])
    bag = bag if bag.is_absolute() else project_root() / bag  # where the recorder (cwd: the project) wrote it
    lines = bag_account(bag, summary)
    for line in lines:
        launcher.message(line)
    return not any(line.startswith(BAG_MISSING) for line in lines)


BAG_MISSING = 'the bag holds '  # how bag_account's lines about missing messages begin


def bag_account(bag: Path, summary: dict | None) -> list[str]:
    """What the recorder says of ``bag``: written vs received, other runs' messages dropped, and
    what is missing against the run's own accounting — pulses against the channel's, each Eve
    detector's and the BS's detections and the CPI statuses against what the monitor received
    (a recorder that never matched a publisher has nothing to report of it); or that the bag is
    not finalised."""
    report, counts = report_path(bag), ledger_path(bag)
    if not report.is_file():
        if counts.is_file() or bag.is_file():
            return [
                f'the bag {bag} is not finalised (the recorder did not stop cleanly): `maisac recover {bag}` '
                'keeps its complete chunks and says how many messages were lost'
            ]
        return [f'no bag at {bag}: the recorder wrote nothing']
    rep = json.loads(report.read_text())
    lines = [
        f'bag {bag}: {rep["written"]} messages of run {rep.get("run_id") or "(any)"} written of {rep["received"]} '
        f'received' + (f'; {rep["foreign"]} of other runs dropped' if rep.get('foreign') else '')
    ]
    channel = ((summary or {}).get('nodes') or {}).get(PROPAGATOR, {})
    sent = channel.get('pulses_expected')
    pulses = rep['topics'].get(topics.PULSE, {}).get('written')
    batches = rep['topics'].get(topics.CPI_TOPICS[topics.PULSE], {}).get('written')
    if batches is not None and sent is not None and channel.get('cpis'):  # the CPI transport: L pulses each
        pulses = (pulses or 0) + batches * (sent // channel['cpis'])
    if sent is not None and pulses is not None and pulses < sent:
        lines.append(f'{BAG_MISSING}{pulses} of the {sent} pulses the channel accounted for: {sent - pulses} missing')
    if summary:
        delivered = {f'/maisac/eve/{d}/detection': e.get('cpis', 0) for d, e in (summary.get('eve') or {}).items()}
        delivered['/maisac/bs/detection'] = (summary.get('bs') or {}).get('cpis', 0)
        delivered['/maisac/cpi_status'] = sum(n.get('cpis', 0) for n in (summary.get('nodes') or {}).values())
        for topic, n in delivered.items():
            written = rep['topics'].get(topic, {}).get('written', 0)
            if written < n:
                lines.append(
                    f'{BAG_MISSING}{written} of the {n} {topic} messages the monitor received: {n - written} missing'
                )
    return lines


# ------------------------------------------------------------------------------------ demo
def _db(x: float) -> str:
    if np.isnan(x):
        return '       n/a'
    return f'{10 * np.log10(x):6.2f} dB' if x > 0 else '   -inf dB'


def ue_table(ue: dict) -> list[str]:
    """The DL users' lines of the summary: the measured SINR (mean over CPIs ± its standard error)
    beside the design's closed form of the same quantity, the mean per-pulse SINR
    (docs/model.md §10), their gap in standard errors, and the minimum over pulses."""
    n, measured = ue.get('cpis', 0), ue.get('sinr_dl_mean') or []
    if not measured:
        return ['DL users: no measured SINR received']
    nan = [float('nan')] * len(measured)
    design, se, z = ue.get('sinr_dl_design_mean') or nan, ue.get('sinr_dl_se') or nan, ue.get('sinr_dl_z') or nan
    min_measured, min_design = ue.get('sinr_dl_min_pulse_mean') or nan, ue.get('sinr_dl_design_min') or nan
    lines = [
        f"DL SINR over {n} CPI{'s' if n != 1 else ''}: measured = the UEs' estimate of the per-pulse SINR averaged "
        'over the CPI (mean ± standard error), design = its closed form (docs/model.md §10)',
        f'{"DL user":<9}{"measured (mean ± se)":>33}{"design (mean)":>23}{"gap / se":>10}'
        f'{"min over pulses: measured":>28}{"design":>9}',
    ]
    for k, m in enumerate(measured):
        lines.append(
            f'{k:<9}{f"{m:.3f} ± {se[k]:.2g}":>20} ({_db(m)}){design[k]:>10.3f} ({_db(design[k])})'
            f'{z[k]:>+10.1f}{min_measured[k]:>28.3f}{min_design[k]:>9.3f}'
        )
    return lines


def summary_table(summary: dict, params: dict) -> str:
    """The demo's text table (per detector, BS, UE, pulse accounting, then per CPI)."""
    opt = params.get(DESIGNER, {}).get(ROS_PARAMS, {})
    ch = params.get(PROPAGATOR, {}).get(ROS_PARAMS, {})
    common = params.get('/**', {}).get(ROS_PARAMS, {})
    scheme = opt.get('scheme', 'proposed')
    first = opt.get('design_file') or (
        'the B1 initialisation' if opt.get('initial_budget') == 'init' else f'the full AO of {scheme}'
    )
    deadline = float(opt.get('replan_deadline_s', 1.0))
    then = (
        f'a {opt.get("replan_method", "gradient")} replan of {scheme} every CPI (deadline '
        + (f'{deadline:g} s)' if deadline else 'none)')
        if opt.get('reoptimize', True)
        else 'kept for every CPI'
    )
    lines = [
        f'{summary["cpis"]} CPIs, {common.get("timing", "lockstep")}, seed {common.get("seed")}, rho '
        f'{opt.get("rho", 0.5)}, Eve at grid point {ch.get("eve_grid_index", 0)}',
        f'design: {first}, then {then}',
        '',
    ]
    name_w = max(14, max((len(d) for d in summary['detectors']), default=0) + 2)  # a long name never glues
    lines.append(
        f'{"Eve detector":<{name_w}}{"CPIs":>6}'
        + ''.join(f'{o:>8}' for o in OUTCOMES)
        + f'{"P(true)":>10}{"P(dummy)":>10}'
    )
    for d in summary['detectors']:
        e = summary['eve'][d]
        n = max(e['cpis'], 1)
        lines.append(
            f'{d:<{name_w}}{e["cpis"]:>6}'
            + ''.join(f'{e[o]:>8}' for o in OUTCOMES)
            + f'{e["true"] / n:>10.3f}{e["dummy"] / n:>10.3f}'
        )
    bs = summary['bs']
    held = summary.get('designs', {}).get('held_cpis', [])
    lines += [
        '',
        f'BS  P_D = {bs["p_d"]:.3f} ({bs["detected"]}/{bs["cpis"]} CPIs: D_BS(true bin) above eta_BS)'
        if bs['p_d'] is not None
        else 'BS  no detections received',
        f'replans late (missed their deadline): {len(held)} CPIs went out with the design in force'
        + (f' (CPIs {", ".join(map(str, held[:20]))}{" ..." if len(held) > 20 else ""})' if held else ''),
        *(
            [f'designs in force: {designs["in_force"]}, the design changed {designs["changes"]} times between CPIs']
            if 'changes' in (designs := summary.get('designs', {}))
            else []
        ),
        '',
    ]
    lines += ue_table(summary['ue'])
    lines.append('')
    lost = {n: v['pulses_lost'] for n, v in summary['nodes'].items()}
    bad = {n: v['malformed'] for n, v in summary['nodes'].items() if v['malformed']}
    lines.append(
        'pulses lost per consumer: '
        + ', '.join(f'{n} {v}' for n, v in lost.items())
        + (f'; malformed: {bad}' if bad else '')
    )
    runs = summary.get('runs') or {}
    if runs.get('foreign_total'):
        lines.append(
            f'run {runs.get("run_id")}: messages of other runs dropped (not used): '
            + ', '.join(f'{n} {v}' for n, v in runs['foreign'].items())
        )
    for other, nodes in (runs.get('other_runs') or {}).items():
        lines.append(f'another run on this ROS domain: {other} ({", ".join(nodes)})')
    rows = summary['per_cpi']
    if rows and len(rows) <= 50:
        widths = [max(10, len(d) + 2) for d in summary['detectors']]
        lines += [
            '',
            f'{"CPI":>4}  {"design":<20}'
            + ''.join(f'{d:>{w}}' for d, w in zip(summary['detectors'], widths, strict=True))
            + f'{"BS":>6}  SINR_DL',
        ]
        for r in rows:
            eve = ''.join(
                f'{r["eve"].get(d, {}).get("outcome", "-"):>{w}}'
                for d, w in zip(summary['detectors'], widths, strict=True)
            )
            bs_txt = 'det' if r.get('bs', {}).get('detected') else '-'
            sinr = ' '.join(f'{s:.2f}' for s in r.get('sinr_dl', []))
            design = r.get('design_id', '')[:20] if r['cpi'] not in held else r.get('design_id', '')[:13] + ' (held)'
            lines.append(f'{r["cpi"]:>4}  {design:<20}{eve}{bs_txt:>6}  {sinr}')
    return '\n'.join(lines)


def cmd_demo(args: argparse.Namespace) -> int:
    if args.cpis == 0:
        raise MaisacInputError('--cpis', 'an integer >= 1 for the demo', 0)
    out = _run_dir(args, Path('out') / 'demo')
    summary_path = out / 'summary.json'
    progress_path = out / 'progress.json'
    specs, params = checked_graph(args, monitor=True, summary_file=summary_path, progress_file=progress_path)
    n = params[REPORTER][ROS_PARAMS]['n_cpis']
    if n == 0:
        raise MaisacInputError('--cpis', 'an integer >= 1 for the demo (the params file says n_cpis: 0)', 0)
    summary_path.unlink(missing_ok=True)  # only now: a run with bad input leaves the last summary
    progress_path.unlink(missing_ok=True)
    status = StatusLine()
    launcher = Launcher(specs, params, out / 'logs', echo=args.echo, status=status)
    launcher.message(
        f'{len(specs)} nodes, {n} CPIs; first design: {first_design_text(params)}; logs in {out / "logs"}'
        + (f'; recording to {args.record}' if args.record and RECORDER in params else '')
    )
    bridge = params.get('foxglove_bridge', {}).get(ROS_PARAMS)
    if bridge is not None:
        launcher.message(foxglove_text(bridge))
    code = run_watched(launcher, args, params, status, summary_path, progress_path)
    if code != 0:
        return code
    if not summary_path.is_file():
        launcher.message(f'the monitor wrote no summary ({summary_path})')
        return 1
    print(f'\nwrote {shown(summary_path)} and {shown(out / "summary.txt")}')
    return 0
