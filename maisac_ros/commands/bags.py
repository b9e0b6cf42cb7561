"""`maisac replay | view | league | recover`: work with recorded MCAP bags.

* ``replay BAG``  republish a bag (the `player` node, in this process) at a rate factor.
* ``view BAG -o run.rrd``  the rerun view of a bag (offline, no ROS), optionally spawned/served.
* ``league BAG``  every registered Eve detector on the bag's Eve observations: P(true),
  P(dummy), P(other), P(none) per detector -> table, JSON, CSV and a bar chart PNG.
* ``recover BAG``  read an unfinalised bag (killed recorder): complete chunks, lost messages.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import yaml

from maisac_ros.commands.options import config_from_args
from maisac_ros.errors import MaisacInputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('replay', help='republish a recorded bag with its timing (player node)')
    p.add_argument('bag', metavar='BAG.mcap')
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        help='time factor (2 = twice as fast); 0 = as fast as consumers allow (lockstep on their CpiStatus)',
    )
    p.add_argument(
        '--topics', nargs='+', default=[], metavar='PATTERN', help='topics to play (fnmatch patterns; default all)'
    )
    p.add_argument(
        '--exclude', nargs='+', default=[], metavar='PATTERN', help="topics not to play, e.g. '/maisac/eve/*'"
    )
    p.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='rename topics')
    p.add_argument('--loop', action='store_true', help='play again from the start, forever')
    p.add_argument(
        '--wait-for',
        nargs='+',
        default=[],
        metavar='TOPIC',
        help='topics that need --min-subscribers each before starting (default: any played topic)',
    )
    p.add_argument('--min-subscribers', type=int, default=1)
    p.add_argument(
        '--ready-nodes',
        nargs='+',
        default=[],
        metavar='NODE',
        help="also wait for these nodes' /maisac/ready announcements",
    )
    p.add_argument(
        '--wait-timeout',
        type=float,
        default=10.0,
        metavar='S',
        help='start anyway after this long [s]; 0 = do not wait',
    )
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser('view', help='rerun view of a bag: DD maps, antennas, decisions, SINRs')
    p.add_argument('bag', metavar='BAG.mcap')
    p.add_argument('-o', '--output', metavar='RUN.rrd', help='save the recording (.rrd)')
    p.add_argument('--spawn', action='store_true', help='open a rerun viewer')
    p.add_argument('--serve', action='store_true', help='serve the recording over gRPC for a viewer (until Ctrl-C)')
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_view)

    p = sub.add_parser('league', help="every registered detector on one bag's Eve observations")
    p.add_argument('bag', metavar='BAG.mcap')
    p.add_argument(
        '-o',
        '--output',
        metavar='DIR',
        default=None,
        help='write league.json, league.csv, league.png here (default: next to the bag)',
    )
    p.add_argument(
        '--detectors', nargs='+', default=None, metavar='NAME', help='detectors to run (default: every registered one)'
    )
    p.add_argument(
        '--param',
        action='append',
        default=[],
        metavar='DETECTOR.KEY=VALUE',
        help='detector parameter, e.g. ca_cfar.pfa=1e-3 (repeatable)',
    )
    p.add_argument('--eve-index', type=int, default=None, help='only this Eve grid index')
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    p.set_defaults(func=cmd_league)

    p = sub.add_parser('recover', help='recover an unfinalised bag; count lost messages')
    p.add_argument('bag', metavar='BAG.mcap')
    p.add_argument('-o', '--output', metavar='FIXED.mcap', help='write the recovered messages')
    p.add_argument('--json', metavar='OUT.json', help='write the report as JSON')
    p.set_defaults(func=cmd_recover)


def _existing(path: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise MaisacInputError('BAG', 'an existing .mcap file', path)
    return p


# --- replay -----------------------------------------------------------------------------------


def cmd_replay(args: argparse.Namespace) -> int:
    from maisac_ros.ros.environment import apply_ros_environment

    bag = _existing(args.bag)
    if args.rate < 0:
        raise MaisacInputError('--rate', 'a number >= 0', args.rate)
    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from maisac_ros.nodes.player import PlayerNode, parse_remaps
    from maisac_ros.ros.node import make_executor

    parse_remaps(args.remap)  # bad pairs fail before ROS starts

    def strings(values: list[str]) -> list[str]:
        return list(values) or ['']

    overrides = [
        Parameter('bag', value=str(bag)),
        Parameter('rate', value=float(args.rate)),
        Parameter('topics', value=strings(args.topics)),
        Parameter('exclude', value=strings(args.exclude)),
        Parameter('remap', value=strings(args.remap)),
        Parameter('loop', value=bool(args.loop)),
        Parameter('wait_for', value=strings(args.wait_for)),
        Parameter('min_subscribers', value=int(args.min_subscribers)),
        Parameter('ready_nodes', value=strings(args.ready_nodes)),
        Parameter('wait_timeout_s', value=float(args.wait_timeout)),
        Parameter('recover', value=bool(args.recover)),
    ]
    try:
        with rclpy.init(args=['maisac-replay']):
            node = PlayerNode(parameter_overrides=overrides)
            executor = make_executor(node.executor_kind)
            executor.add_node(node)
            counts = node.play()
            executor.remove_node(node)
            node.destroy_node()
    except ExternalShutdownException:
        return 130
    print(f'replayed {sum(counts.values())} messages on {len(counts)} topics from {bag}')
    return 0


# --- view -------------------------------------------------------------------------------------


def cmd_view(args: argparse.Namespace) -> int:
    from maisac_ros.viz.rerun import rerun_cli_environment, view_bag

    bag = _existing(args.bag)
    if not (args.output or args.spawn or args.serve):
        raise MaisacInputError('view', 'at least one of -o RUN.rrd, --spawn, --serve', None)
    config = config_from_args(args)
    if args.spawn:
        os.environ.update(rerun_cli_environment())  # the spawned viewer inherits it
    bar = None
    if not args.quiet and not args.recover:
        from tqdm import tqdm

        from maisac_ros.storage.reader import bag_topics

        total = sum(v['count'] for v in bag_topics(bag).values())
        bar = tqdm(total=total, desc='view', unit='msg', leave=False)
    try:
        stats, rec = view_bag(
            bag,
            args.output,
            config,
            spawn=args.spawn,
            serve=args.serve,
            recover=args.recover,
            progress=bar.update if bar else None,
        )
    finally:
        if bar is not None:
            bar.close()
    s = stats.summary()
    print(
        f'{bag}: logged {s["messages"]} messages ({s["ignored"]} not shown) over {s["cpis"]} '
        f'CPIs; maps {s["maps"]}, decisions {s["detections"]}'
    )
    if args.output:
        print(f'wrote {args.output}')
    if args.serve:
        print('serving; Ctrl-C to stop')
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        rec.disconnect()
    return 0


# --- league -----------------------------------------------------------------------------------


def parse_detector_params(pairs: list[str]) -> dict[str, dict]:
    """['ca_cfar.pfa=1e-3'] -> {'ca_cfar': {'pfa': 0.001}} (values parsed as YAML)."""
    out: dict[str, dict] = {}
    for pair in pairs:
        key, sep, value = pair.partition('=')
        det, dot, name = key.partition('.')
        if not sep or not dot or not det or not name:
            raise MaisacInputError('--param', 'DETECTOR.KEY=VALUE', pair)
        out.setdefault(det.strip(), {})[name.strip()] = yaml.safe_load(value)
    return out


def cmd_league(args: argparse.Namespace) -> int:
    from maisac_ros.studies.league import eve_maps_from_bag, league_table, run_league, save_league

    bag = _existing(args.bag)
    config = config_from_args(args)
    params = parse_detector_params(args.param)
    maps = eve_maps_from_bag(bag, config, eve_index=args.eve_index, recover=args.recover)
    if maps.config_sha256 and config.sha256 not in maps.config_sha256:
        print(f"warning: the bag's designs were made for another config ({sorted(maps.config_sha256)})")
    if maps.maps.shape[0] == 0:
        raise MaisacInputError(
            'BAG', 'a bag with complete CPIs of Eve observations (/maisac/obs/eve) and their probing code', str(bag)
        )
    result = run_league(maps, config, args.detectors, params)
    result.bag = str(bag)
    print(league_table(result))
    out_dir = Path(args.output) if args.output else bag.parent / (bag.stem + '_league')
    paths = save_league(result, out_dir)
    print('wrote ' + ', '.join(str(p) for p in paths.values()))
    return 0


# --- recover ----------------------------------------------------------------------------------


def cmd_recover(args: argparse.Namespace) -> int:
    from maisac_ros.storage.ledger import recovery_report

    bag = _existing(args.bag)
    rep = recovery_report(bag, args.output)
    state = 'finalised' if rep['finalised'] else 'not finalised'
    lost = 'unknown (no .counts or .report.json beside the bag)' if rep['lost'] is None else str(rep['lost'])
    print(
        f'{bag}: {state}; recovered {rep["recovered"]} messages in {rep["complete_chunks"]} '
        f'complete chunks; received {rep["received"]}; lost {lost} (stop: {rep["stop_reason"]})'
    )
    for topic, v in rep['topics'].items():
        extra = f', received {v["received"]}, lost {v["lost"]}' if 'lost' in v else ''
        print(f'  {topic}: recovered {v["recovered"]}{extra}')
    if args.output:
        print(f'wrote {args.output}')
    if args.json:
        Path(args.json).write_text(json.dumps(rep, indent=1))
    return 0
