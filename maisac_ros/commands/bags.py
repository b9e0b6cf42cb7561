"""`maisac replay | view | league | recover`: work with recorded MCAP bags.

* ``replay BAG``  republish a bag (the `player` node, in this process) at a rate factor;
  ``--foxglove [PORT]`` serves what it plays to Foxglove (the `foxglove_bridge` node, a process
  of its own, started first and stopped after the last message).
* ``view BAG -o run.rrd``  the rerun view of a bag (offline, no ROS), optionally spawned/served.
* ``league BAG``  every registered Eve detector on the bag's Eve observations: P(true),
  P(dummy), P(other), P(none) per detector -> table, JSON, CSV and a bar chart PNG.
* ``recover BAG``  read an unfinalised bag (killed recorder): complete chunks, lost messages.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from maisac_ros.commands.options import (
    add_foxglove_option,
    check_output_dir,
    config_from_args,
    existing_bag,
    existing_file,
    key_value,
    non_negative_float,
    non_negative_int,
    output_dir,
    output_file,
    shown,
    warn,
)
from maisac_ros.errors import MaisacInputError
from maisac_ros.graph.topics import VIZ_PREFIX
from maisac_ros.storage.atomic import write_json_atomic
from maisac_ros.storage.reader import check_bag


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('replay', help='republish a recorded bag with its timing (player node)')
    p.add_argument('bag', type=existing_bag, metavar='BAG', help='an MCAP file or a rosbag2 bag folder')
    p.add_argument(
        '--rate',
        type=non_negative_float,
        default=1.0,
        help='time factor (2 = twice as fast); 0 = as fast as consumers allow (lockstep on their CpiStatus)',
    )
    p.add_argument(
        '--topics', nargs='+', default=[], metavar='PATTERN', help='topics to play (fnmatch patterns; default all)'
    )
    p.add_argument(
        '--exclude', nargs='+', default=[], metavar='PATTERN', help="topics not to play, e.g. '/maisac/eve/*'"
    )
    p.add_argument('--no-viz', action='store_true', help="do not play the viz node's standard topics (/maisac/viz/*)")
    p.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='rename topics')
    p.add_argument('--loop', action='store_true', help='play again from the start, forever')
    p.add_argument(
        '--wait-for',
        nargs='+',
        default=[],
        metavar='TOPIC',
        help='topics that need --min-subscribers each before starting (default: any played topic)',
    )
    p.add_argument('--min-subscribers', type=non_negative_int, default=1)
    p.add_argument(
        '--ready-nodes',
        nargs='+',
        default=[],
        metavar='NODE',
        help="also wait for these nodes' /maisac/ready announcements",
    )
    p.add_argument(
        '--wait-timeout',
        type=non_negative_float,
        default=10.0,
        metavar='S',
        help='wait at most this long for the subscribers (said once when it waits), then play anyway [s]; '
        '0 = play at once (default 10)',
    )
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    add_foxglove_option(p)
    p.set_defaults(func=cmd_replay, starts_ros=True)

    p = sub.add_parser('view', help='rerun view of a bag: DD maps, antennas, decisions, SINRs')
    p.add_argument('bag', type=existing_bag, metavar='BAG', help='an MCAP file or a rosbag2 bag folder')
    p.add_argument('-o', '--output', type=output_file('.rrd'), metavar='RUN.rrd', help='save the recording (.rrd)')
    p.add_argument('--spawn', action='store_true', help='open a rerun viewer')
    p.add_argument('--serve', action='store_true', help='serve the recording over gRPC for a viewer (until Ctrl-C)')
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_view)

    p = sub.add_parser('league', help="every registered detector on one bag's Eve observations")
    p.add_argument('bag', type=existing_bag, metavar='BAG', help='an MCAP file or a rosbag2 bag folder')
    p.add_argument(
        '-o',
        '--output',
        type=output_dir,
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
    p.add_argument('--eve-index', type=non_negative_int, default=None, help='only this Eve grid index')
    p.add_argument('--recover', action='store_true', help='the bag is unfinalised (killed recorder)')
    p.set_defaults(func=cmd_league)

    p = sub.add_parser('recover', help='recover an unfinalised bag; count lost messages')
    p.add_argument('bag', type=existing_file, metavar='BAG.mcap')
    p.add_argument(
        '-o', '--output', type=output_file('.mcap'), metavar='FIXED.mcap', help='write the recovered messages'
    )
    p.add_argument('--json', type=output_file('.json'), metavar='OUT.json', help='write the report as JSON')
    p.set_defaults(func=cmd_recover)


def _bag(args: argparse.Namespace) -> Path:
    """The bag argument, checked: an MCAP file or a rosbag2 bag folder, finalised unless
    ``--recover`` is given (which reads one unfinalised MCAP file)."""
    recover = getattr(args, 'recover', False)
    if recover and Path(args.bag).is_dir():
        raise MaisacInputError('--recover', 'given with one MCAP file (a killed recorder leaves one)', shown(args.bag))
    return check_bag(args.bag, finalised=not recover)


# --- replay -----------------------------------------------------------------------------------


def cmd_replay(args: argparse.Namespace) -> int:
    from maisac_ros.graph.environment import apply_ros_environment

    bag = _bag(args)
    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from maisac_ros.nodes.player import PlayerNode, parse_remaps, select_topics
    from maisac_ros.ros.node import make_executor

    remaps = parse_remaps(args.remap)  # bad pairs fail before ROS starts
    exclude = [*args.exclude, *([VIZ_PREFIX + '/*'] if args.no_viz else [])]
    played: list[str] = []  # the topics it will play, when known before it starts
    if not args.recover:  # (an unfinalised bag's topics are known only once it is recovered)
        from maisac_ros.storage.reader import bag_topics

        in_bag = sorted(bag_topics(bag))
        played = select_topics(in_bag, args.topics, exclude)
        if not played:
            raise MaisacInputError(
                '--topics/--exclude', 'a selection of at least one topic of the bag: ' + ', '.join(in_bag), str(bag)
            )
        unknown = sorted(set(remaps) - set(in_bag))
        if unknown:
            raise MaisacInputError('--remap', 'FROM topics of the bag: ' + ', '.join(in_bag), ', '.join(unknown))

    def strings(values: list[str]) -> list[str]:
        return list(values) or ['']

    bridge = None
    wait_for = list(args.wait_for)
    if args.foxglove is not None:
        from maisac_ros.viz.foxglove import check_port_free

        check_port_free(args.foxglove)
        bridge = start_foxglove_bridge(args.foxglove)
        if not wait_for:  # every played topic reaches the bridge from its first message
            wait_for = [remaps.get(t, t) for t in played]

    overrides = [
        Parameter('bag', value=str(bag)),
        Parameter('rate', value=float(args.rate)),
        Parameter('topics', value=strings(args.topics)),
        Parameter('exclude', value=strings(exclude)),
        Parameter('remap', value=strings(args.remap)),
        Parameter('loop', value=bool(args.loop)),
        Parameter('wait_for', value=strings(wait_for)),
        Parameter('min_subscribers', value=int(args.min_subscribers)),
        Parameter('ready_nodes', value=strings(args.ready_nodes)),
        Parameter('wait_timeout_s', value=float(args.wait_timeout)),
        Parameter('recover', value=bool(args.recover)),
    ]
    # Ctrl-C / SIGTERM stop the player between two messages (its `running` turns false) while the
    # context is still valid, so what was published is drained and counted, and the command says it
    # stopped; rclpy's own handler would invalidate the context under a publish (a traceback), and
    # SIGTERM has none (the process died mid-write). A second signal interrupts whatever runs.
    signals: list[int] = []
    player: list[PlayerNode] = []

    def on_signal(signum, frame) -> None:
        signals.append(signum)
        if len(signals) > 1 or not player:
            raise KeyboardInterrupt
        player[0].exit_code = 0

    saved = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    counts: dict[str, int] = {}
    try:
        with rclpy.init(args=['maisac-replay'], signal_handler_options=SignalHandlerOptions.NO):
            node = PlayerNode(parameter_overrides=overrides)
            player.append(node)
            executor = make_executor(node.executor_kind)
            executor.add_node(node)
            counts = node.play()
            executor.remove_node(node)
            node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        counts = {o.topic: o.published for o in player[0].outs.values()} if player else {}
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        if bridge is not None:
            stop_foxglove_bridge(bridge)
    what = f'{sum(counts.values())} messages on {len(counts)} topics from {shown(bag)}'
    if signals:
        name = signal.Signals(signals[0]).name
        print(f'maisac replay: stopped by {name} after replaying {what}', file=sys.stderr)
        return 128 + signals[0]
    print(f'replayed {what}')
    return 0


def start_foxglove_bridge(port: int, timeout_s: float = 60.0):
    """The foxglove_bridge node as a process of its own (its server in its own GIL), once it says
    it serves: it has subscribed every known topic by then. MaisacInputError with its last line
    if it exits first (its port taken meanwhile: exit 2) or says nothing within ``timeout_s``."""
    import subprocess
    import tempfile

    log = tempfile.TemporaryFile(mode='w+')  # its log lines (a pipe nobody reads could fill and block it)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'maisac_ros.nodes.foxglove_bridge', '--ros-args', '-p', f'port:={port}'],
        stdout=log,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + timeout_s
    while True:  # until it says it serves (after it has subscribed), exits, or the time is up
        log.seek(0)
        lines = [line for line in log.read().splitlines() if line.strip()]
        if any(']: serving ' in line for line in lines):
            break
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            raise MaisacInputError(
                '--foxglove',
                f'a port the bridge can serve on (it exited {proc.returncode})',
                lines[-1] if lines else '',
            )
        time.sleep(0.1)
    print(f'serving the replay to Foxglove at ws://127.0.0.1:{port}', flush=True)
    return proc


def stop_foxglove_bridge(proc, timeout_s: float = 5.0) -> None:
    """SIGINT (the node stops its server and exits 0), SIGKILL if it has not within ``timeout_s``."""
    import subprocess

    time.sleep(0.5)  # the last messages played reach the bridge's callbacks
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# --- view -------------------------------------------------------------------------------------


def cmd_view(args: argparse.Namespace) -> int:
    from maisac_ros.viz.rerun import rerun_cli_environment, view_bag

    if not (args.output or args.spawn or args.serve):
        raise MaisacInputError('view', 'given at least one of -o RUN.rrd, --spawn, --serve', 'none')
    bag = _bag(args)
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
    print(view_summary(stats.summary(), shown(bag)))
    if stats.world_states and not config.world.moves_antennas:
        print(
            f"maisac view: warning: the bag holds the world's antenna positions ({stats.world_states} states on "
            "/maisac/world/ma_state) but the loaded config's world does not move the antennas: its 'World vs "
            "design model' panel is not the run's; give view the run's --config / --set world.KEY=VALUE"
        )
    if stats.other_runs:
        from maisac_ros.storage.runs import RunSelection

        print(RunSelection(stats.run_id, 0, stats.other_runs).describe())
    if args.output:
        print(f'wrote {shown(args.output)}; open it with: {rerun_command()} {shown(args.output)}')
    if args.serve:
        print('serving; Ctrl-C to stop')
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        rec.disconnect()
    return 0


def _names(counts: dict[str, int], labels: dict[str, str]) -> str:
    return ', '.join(f'{labels.get(k, "Eve " + k)} {n}' for k, n in sorted(counts.items())) or 'none'


def view_summary(s: dict, bag: str) -> str:
    """What `view` logged, in words (`viz.rerun.ViewStats.summary`)."""
    lines = [
        f'{bag}: logged {s["messages"]} messages over {s["cpis"]} CPIs'
        + (f' ({s["ignored"]} more of topics the view does not show)' if s['ignored'] else ''),
        f'  DD maps: {_names(s["maps"], {"bs": "BS", "eve": "Eve"})}; '
        f'decisions: {_names(s["detections"], {"bs": "BS"})}',
    ]
    return '\n'.join(lines)


def rerun_command() -> str:
    """How to open a .rrd: the rerun viewer of this venv (rerun-sdk ships it), else ``rerun``."""
    viewer = Path(sys.executable).parent / 'rerun'
    return shown(viewer) if viewer.is_file() else 'rerun'


# --- league -----------------------------------------------------------------------------------


def parse_detector_params(pairs: list[str]) -> dict[str, dict]:
    """['ca_cfar.pfa=1e-3'] -> {'ca_cfar': {'pfa': 0.001}} (values parsed as YAML, 1e-3 a number)."""
    out: dict[str, dict] = {}
    for pair in pairs:
        key, value = key_value(pair, '--param', 'DETECTOR.KEY=VALUE', dotted=True)
        det, _, name = key.partition('.')
        out.setdefault(det.strip(), {})[name.strip()] = value
    return out


def cmd_league(args: argparse.Namespace) -> int:
    from maisac_ros.studies.league import check_league, eve_maps_from_bag, league_table, run_league, save_league

    bag = _bag(args)
    config = config_from_args(args)
    params = parse_detector_params(args.param)
    if args.eve_index is not None and args.eve_index >= config.scenario.n_eve:
        raise MaisacInputError('--eve-index', f'an Eve grid index in 0 .. {config.scenario.n_eve - 1}', args.eve_index)
    check_league(config, args.detectors, params)  # names and parameters, before the bag is read
    out_dir = args.output or check_output_dir(bag.parent / (bag.stem + '_league'), '-o (default: beside the bag)')
    maps = eve_maps_from_bag(bag, config, eve_index=args.eve_index, recover=args.recover)
    if maps.config_sha256 and config.sha256 not in maps.config_sha256:
        warn(
            'league',
            f"the bag's designs were made with another config (config_sha256 "
            f'{", ".join(sorted(s[:12] for s in maps.config_sha256))}, the loaded config is {config.sha256[:12]})',
        )
    if maps.maps.shape[0] == 0:
        where = '' if args.eve_index is None else f' at Eve grid index {args.eve_index}'
        raise MaisacInputError(
            'BAG',
            f'a bag with complete CPIs of Eve observations (/maisac/obs/eve){where} and their probing code',
            shown(bag),
        )
    result = run_league(maps, config, args.detectors, params)
    result.bag = str(bag)
    print(league_table(result))
    for entry in result.entries:
        note = entry.settings_note()
        if note:
            warn('league', note)
    paths = save_league(result, out_dir)
    print('wrote ' + ', '.join(shown(p) for p in paths.values()))
    return 0


# --- recover ----------------------------------------------------------------------------------


def cmd_recover(args: argparse.Namespace) -> int:
    from maisac_ros.storage.ledger import recovery_report

    bag = check_bag(args.bag, finalised=False)
    if args.output is not None and args.output.exists() and args.output.samefile(bag):
        raise MaisacInputError('-o', 'another file than the bag being recovered', shown(args.output))
    rep = recovery_report(bag, args.output)
    state = 'finalised' if rep['finalised'] else 'not finalised'
    lost = 'unknown (no .counts or .report.json beside the bag)' if rep['lost'] is None else str(rep['lost'])
    print(
        f'{shown(bag)}: {state}; recovered {rep["recovered"]} messages in {rep["complete_chunks"]} '
        f'complete chunks; received {rep["received"]}; lost {lost} (stop: {rep["stop_reason"]})'
    )
    for topic, v in rep['topics'].items():
        extra = f', received {v["received"]}, lost {v["lost"]}' if 'lost' in v else ''
        print(f'  {topic}: recovered {v["recovered"]}{extra}')
    if args.output:
        print(f'wrote {shown(args.output)}')
    if args.json:
        write_json_atomic(args.json, rep)
    return 0
