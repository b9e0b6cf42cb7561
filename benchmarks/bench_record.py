"""Recorder throughput (messages/s, MB/s) against a raw subscription in the same run.

One publisher process sends the graph's per-pulse message mix (Pulse, MAState, BS/Eve/UE
Observations: 6 messages per pulse, ~1.7 kB per pulse) on the maisac topics; the receivers are
separate processes: a *raw subscriber* (rclpy EventsExecutor, raw=True, counting only: the
ceiling any Python recorder can reach) and the *recorder* node (raw CDR -> zstd MCAP, fsync per
chunk). Phases, each with a fresh publisher:

* flood, alone       : the publisher at full speed, one receiver at a time (raw, then recorder):
                       each receiver's capacity with a core to itself (the publisher has the other)
* flood, together    : both receivers at once (3 busy processes on 2 cores)
* paced              : both receivers at --pulse-rate (default 1000 pulses/s = 6000 msg/s, 40x
                       the graph's default rate); lost = published - received
* graph, default     : the real emulator graph (`maisac launch --record`, config/emulator.yaml:
                       lockstep, per-CPI re-optimisation): lost = what the nodes published
                       (n_cpis L per per-pulse topic, ...) - what the bag holds
* graph, free        : the same graph in free timing at full speed (bs_tx ~7k pulses/s bursts),
                       for information: the graph's own consumers drop pulses there too

Throughput = messages received / (last arrival - first arrival); the recorder's from the log
times in its bag. Target: recorder >= 80 % of the raw subscription, 0 messages lost paced.
Every process starts like a node process (`graph.environment.prepare_node_process`: SCHED_BATCH unless
MAISAC_SCHED_POLICY=other), the publisher and the raw subscription too.
Run: .venv/bin/python benchmarks/bench_record.py [--messages 60000] [--pulse-rate 1000]
     [--graph-cpis 20] [--repeats 1] [--phases all|flood] [--json benchmarks/results/bench_record.json]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPICS = {  # topic -> (type, messages per pulse)
    '/maisac/pulse': ('maisac_msgs/msg/Pulse', 1),
    '/maisac/ma_state': ('maisac_msgs/msg/MAState', 1),
    '/maisac/obs/bs': ('maisac_msgs/msg/Observation', 1),
    '/maisac/obs/eve': ('maisac_msgs/msg/Observation', 1),
    '/maisac/obs/ue': ('maisac_msgs/msg/Observation', 2),
}
PER_PULSE = sum(n for _, n in TOPICS.values())
HISTORY = ['keep_last']  # set by --history


def pulse_messages(cpi: int, pulse: int) -> list[tuple[str, bytes]]:
    """One pulse's messages as CDR (real maisac_msgs with the paper's sizes)."""
    import numpy as np
    from maisac_msgs.msg import MAState, Observation, Pulse
    from rclpy.serialization import serialize_message

    from maisac_ros.ros.convert import complex_to_msg, float64_to_seq, header, positions_to_seq

    rng = np.random.default_rng([cpi, pulse])
    c = lambda *s: rng.normal(size=s) + 1j * rng.normal(size=s)  # noqa: E731
    t = (cpi * 16 + pulse) * 1e-4
    st = MAState(
        header=header(t),
        cpi=cpi,
        pulse=pulse,
        design_id='bench',
        tx_positions_m=positions_to_seq(rng.normal(size=(6, 3)) * 0.05),
        rx_positions_m=positions_to_seq(rng.normal(size=(6, 3)) * 0.05),
        n_tx=6,
        n_rx=6,
    )
    out = [
        (
            '/maisac/pulse',
            serialize_message(
                Pulse(
                    header=header(t),
                    cpi=cpi,
                    pulse=pulse,
                    n_pulses=16,
                    design_id='bench',
                    x=complex_to_msg(c(6)),
                    dl_symbols=complex_to_msg(c(2)),
                    ul_symbols=complex_to_msg(c(2)),
                    state=st,
                )
            ),
        ),
        ('/maisac/ma_state', serialize_message(st)),
    ]
    for topic, observer, idx, n in (
        ('/maisac/obs/bs', 'bs', 0, 6),
        ('/maisac/obs/eve', 'eve', 5, 1),
        ('/maisac/obs/ue', 'ue', 0, 1),
        ('/maisac/obs/ue', 'ue', 1, 1),
    ):
        s = complex_to_msg(c(n))
        out.append(
            (
                topic,
                serialize_message(
                    Observation(
                        header=header(t),
                        cpi=cpi,
                        pulse=pulse,
                        n_pulses=16,
                        observer=observer,
                        observer_index=idx,
                        observer_position_m=float64_to_seq([1.0, 2.0, 0.0]),
                        samples=s,
                        combined=complex_to_msg(c(1)),
                        design_id='bench',
                    )
                ),
            )
        )
    return out


# --- roles (each runs in its own process) ----------------------------------------------------


def role_publisher(args) -> None:
    from maisac_ros.graph.environment import prepare_node_process

    prepare_node_process()
    import rclpy

    from maisac_ros.ros.convert import msg_class
    from maisac_ros.ros.qos import PULSE_QOS

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pubs = {t: node.create_publisher(msg_class(ty), t, PULSE_QOS) for t, (ty, _) in TOPICS.items()}
    pulses = [pulse_messages(k // 16, k % 16) for k in range(64)]  # reused cyclically
    n_pulses = args.messages // PER_PULSE
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < args.subscribers for p in pubs.values()):
        if time.monotonic() > deadline:
            raise SystemExit('publisher: subscribers did not match')
        time.sleep(0.05)
    time.sleep(1.0)
    from rclpy.subscription import RCLError  # rclpy re-exports the C extension's error

    sent, nbytes, failed = 0, 0, 0
    t0 = time.perf_counter()
    for k in range(n_pulses):
        if args.pulse_rate > 0:
            due = t0 + k / args.pulse_rate
            while True:
                wait = due - time.perf_counter()
                if wait <= 0:
                    break
                time.sleep(min(wait, 0.002))
        for topic, cdr in pulses[k % len(pulses)]:
            try:
                pubs[topic].publish(cdr)
            except RCLError:  # Fast DDS: history full of unacknowledged samples for 100 ms
                failed += 1
                continue
            sent += 1
            nbytes += len(cdr)
    t1 = time.perf_counter()
    print(json.dumps({'sent': sent, 'bytes': nbytes, 'seconds': t1 - t0, 'publish_failed': failed}), flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


def role_raw(args) -> None:
    from maisac_ros.graph.environment import prepare_node_process

    prepare_node_process()
    import rclpy
    from rclpy.experimental import EventsExecutor

    from maisac_ros.ros.convert import msg_class
    from maisac_ros.ros.qos import PULSE_QOS, subscription_qos

    rclpy.init()
    node = rclpy.create_node('bench_raw')
    state = {'n': 0, 'bytes': 0, 'first': None, 'last': None}

    def on_message(data: bytes) -> None:
        now = time.monotonic()
        if state['first'] is None:
            state['first'] = now
        state['last'] = now
        state['n'] += 1
        state['bytes'] += len(data)

    qos = subscription_qos(None, PULSE_QOS, keep_all=args.history == 'keep_all')  # as the recorder's
    for topic, (ty, _) in TOPICS.items():
        node.create_subscription(msg_class(ty), topic, on_message, qos, raw=True)
    ex = EventsExecutor()
    ex.add_node(node)
    print('READY', flush=True)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.1)
        if state['n'] >= args.messages:
            break
        if state['last'] is not None and time.monotonic() - state['last'] > args.idle:
            break
    span = (state['last'] - state['first']) if state['n'] > 1 else float('nan')
    print(json.dumps({'received': state['n'], 'bytes': state['bytes'], 'seconds': span}), flush=True)
    rclpy.shutdown()


# --- the driver ------------------------------------------------------------------------------


def _env() -> dict[str, str]:
    from maisac_ros.graph.environment import domain_id_for, ros_environment

    env = ros_environment()
    env['ROS_DOMAIN_ID'] = str(domain_id_for(os.getpid() + 7))
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _json_line(text: str) -> dict:
    for line in reversed(text.splitlines()):
        if line.startswith('{'):
            return json.loads(line)
    raise RuntimeError(f'no result in output:\n{text}')


def run_phase(name: str, receivers: list[str], messages: int, pulse_rate: float, tmp: Path) -> dict:
    """One publisher and the given receivers ('raw', 'recorder'); returns their figures."""
    env = _env()
    me = [sys.executable, str(Path(__file__).resolve())]
    procs: dict[str, subprocess.Popen] = {}
    bag = tmp / f'{name.replace(" ", "_")}.mcap'
    try:
        if 'raw' in receivers:
            procs['raw'] = subprocess.Popen(
                me + ['--role', 'raw', '--messages', str(messages), '--timeout', '300', '--history', HISTORY[0]],
                env=env,
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        if 'recorder' in receivers:
            procs['recorder'] = subprocess.Popen(
                [
                    sys.executable,
                    '-m',
                    'maisac_ros.nodes.recorder',
                    '--ros-args',
                    '-p',
                    f'output_file:={bag}',
                    '-p',
                    "topics:=['" + "','".join(TOPICS) + "']",
                    '-p',
                    f'history:={HISTORY[0]}',
                ],
                env=env,
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        pub = subprocess.run(
            me
            + [
                '--role',
                'publisher',
                '--messages',
                str(messages),
                '--subscribers',
                str(len(receivers)),
                '--pulse-rate',
                str(pulse_rate),
            ],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )
        if pub.returncode != 0:
            raise RuntimeError(pub.stdout + pub.stderr)
        sent = _json_line(pub.stdout)
        out = {
            'phase': name,
            'pulse_rate_hz': pulse_rate,
            'published': sent['sent'],
            'publisher_msgs_per_s': sent['sent'] / sent['seconds'],
            'publish_failed': sent['publish_failed'],
        }
        if 'raw' in procs:
            text, _ = procs['raw'].communicate(timeout=120)
            r = _json_line(text)
            out['raw'] = {
                'received': r['received'],
                'msgs_per_s': r['received'] / r['seconds'],
                'MB_per_s': r['bytes'] / r['seconds'] / 1e6,
                'lost': sent['sent'] - r['received'],
            }
        if 'recorder' in procs:
            time.sleep(1.5)
            procs['recorder'].send_signal(signal.SIGINT)
            procs['recorder'].communicate(timeout=60)
            out['recorder'] = recorder_figures(bag, sent['sent'])
        return out
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)


def recorder_figures(bag: Path, published: int) -> dict:
    from maisac_ros.storage.reader import read_bag

    report = json.loads(Path(str(bag) + '.report.json').read_text())
    times, nbytes = [], 0
    for m in read_bag(bag):
        times.append(m.log_time_ns)
        nbytes += len(m.data)
    span = (max(times) - min(times)) * 1e-9 if len(times) > 1 else float('nan')
    return {
        'received': report['received'],
        'written': report['written'],
        'msgs_per_s': len(times) / span,
        'MB_per_s': nbytes / span / 1e6,
        'lost': published - report['written'],
        'file_MB': bag.stat().st_size / 1e6,
        'cdr_MB': nbytes / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=['driver', 'publisher', 'raw'], default='driver')
    parser.add_argument('--messages', type=int, default=60000, help='messages per flood phase')
    parser.add_argument('--pulse-rate', type=float, default=1000.0, help='pulses/s of the paced phase')
    parser.add_argument('--graph-cpis', type=int, default=20, help='CPIs of the graph phases (0 = skip them)')
    parser.add_argument('--paced-seconds', type=float, default=10.0)
    parser.add_argument('--subscribers', type=int, default=1)
    parser.add_argument('--timeout', type=float, default=120.0)
    parser.add_argument('--idle', type=float, default=3.0)
    parser.add_argument(
        '--history',
        choices=['keep_all', 'keep_last'],
        default='keep_last',
        help='subscriber history of the recorder and the raw subscription',
    )
    parser.add_argument('--phases', default='all', help="'all', or 'flood' (the flood phases only)")
    parser.add_argument(
        '--repeats',
        type=int,
        default=1,
        help='run the three flood phases this many times; the ratios are the '
        'medians (a flood phase lasts about a second: one disturbance on a '
        'shared 2-core machine moves one run a lot)',
    )
    parser.add_argument('--json', default=None, help='write the results here')
    args = parser.parse_args()
    if args.role == 'publisher':
        args.pulse_rate = args.pulse_rate or 0.0
        return role_publisher(args)
    if args.role == 'raw':
        return role_raw(args)

    pulse_rate = args.pulse_rate
    HISTORY[0] = args.history
    results = []
    with tempfile.TemporaryDirectory(prefix='bench_record_') as tmp:
        tmp = Path(tmp)
        flood = [
            ('flood, raw alone', ['raw'], args.messages, 0.0),
            ('flood, recorder alone', ['recorder'], args.messages, 0.0),
            ('flood, together', ['raw', 'recorder'], args.messages, 0.0),
        ]
        phases = flood * max(args.repeats, 1)
        if args.phases == 'flood':
            args.graph_cpis = 0
        else:
            phases.append(
                ('paced, together', ['raw', 'recorder'], int(pulse_rate * args.paced_seconds) * PER_PULSE, pulse_rate)
            )
        for name, receivers, n, rate in phases:
            r = run_phase(name, receivers, n, rate, tmp)
            results.append(r)
            line = f'{name:<22} published {r["published"]:6d} ({r["publisher_msgs_per_s"]:8.0f}/s)'
            if r['publish_failed']:
                line += f' [{r["publish_failed"]} publish() failed: reader too slow]'
            for who in ('raw', 'recorder'):
                if who in r:
                    x = r[who]
                    line += f' | {who}: {x["msgs_per_s"]:8.0f} msg/s {x["MB_per_s"]:6.2f} MB/s lost {x["lost"]}'
            print(line, flush=True)
        graph = []
        if args.graph_cpis > 0:
            for timing in ('default', 'free'):
                g = run_graph_phase(timing, args.graph_cpis if timing == 'default' else 10 * args.graph_cpis, tmp)
                graph.append(g)
                if 'error' in g:
                    print(f'graph, {timing:<15} FAILED: {g["error"]}', flush=True)
                    continue
                print(
                    f'graph, {timing:<15} {g["pulses"]} pulses at {g["pulses_per_s"]:7.0f} '
                    f'pulses/s ({g["msgs_per_s"]:7.0f} msg/s) | recorder: written '
                    f'{g["written"]}/{g["received"]} received, lost {g["lost"]} of '
                    f'{g["published"]} published',
                    flush=True,
                )
    rounds = [results[i : i + 3] for i in range(0, 3 * max(args.repeats, 1), 3)]
    alone_all = [r[1]['recorder']['msgs_per_s'] / r[0]['raw']['msgs_per_s'] for r in rounds]
    together_all = [r[2]['recorder']['msgs_per_s'] / r[2]['raw']['msgs_per_s'] for r in rounds]
    alone, together = statistics.median(alone_all), statistics.median(together_all)
    summary = {
        'history': args.history,
        'recorder_vs_raw_alone': alone,
        'recorder_vs_raw_together': together,
        'alone_ratios': alone_all,
        'together_ratios': together_all,
        'phases': results,
        'graph': graph,
    }
    if len(rounds) > 1:
        print(
            'recorder / raw per round: alone '
            + ' '.join(f'{100 * a:.0f}' for a in alone_all)
            + ' %, together '
            + ' '.join(f'{100 * t:.0f}' for t in together_all)
            + ' %'
        )
    print(
        f'recorder / raw subscription ({args.history}): {100 * alone:.0f} % (each alone), '
        f'{100 * together:.0f} % (together)'
        + (f', medians of {len(rounds)}' if len(rounds) > 1 else '')
        + ' - target >= 80 %'
    )
    if args.phases != 'flood':
        paced = results[-1]
        summary.update(
            {
                'paced_pulse_rate_hz': pulse_rate,
                'paced_msgs_per_s': pulse_rate * PER_PULSE,
                'paced_lost_recorder': paced['recorder']['lost'],
                'paced_lost_raw': paced['raw']['lost'],
            }
        )
        print(
            f'paced at {pulse_rate:g} pulses/s ({pulse_rate * PER_PULSE:g} msg/s): recorder lost '
            f'{paced["recorder"]["lost"]}, raw lost {paced["raw"]["lost"]} (target 0)'
        )
    for g in (g for g in graph if 'error' not in g):
        print(
            f'graph {g["timing"]}: {g["pulses_per_s"]:.0f} pulses/s, recorder lost {g["lost"]} '
            f'of {g["published"]} messages the nodes published' + (' (target 0)' if g['timing'] == 'default' else '')
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1))


def run_graph_phase(timing: str, n_cpis: int, tmp: Path) -> dict:
    """The emulator graph with --record; lost = published by the nodes - in the bag.

    Published counts are the graph's structure: bs_tx sends n_cpis L pulses and MA states; in
    lockstep every consumer gets every pulse, so channel publishes n_cpis L BS/Eve observations
    and n_cpis L K_dl UE ones, and each detector/BS/UE node one report per CPI. In free timing
    the consumers themselves drop pulses, so only bs_tx's two topics are counted.
    """
    from maisac_ros.config import load_config
    from maisac_ros.graph.build import GraphOptions
    from maisac_ros.graph.supervisor import run_graph
    from maisac_ros.storage.reader import read_bag

    sc = load_config().scenario
    L = sc.n_pulses
    run_dir = tmp / f'graph_{timing}'
    bag = run_dir / 'run.mcap'
    os.environ.update(_env())
    if timing == 'default':
        opts = GraphOptions(n_cpis=n_cpis, record=bag)
    else:
        opts = GraphOptions(
            n_cpis=n_cpis,
            record=bag,
            timing='free',
            rate_factor=0.0,
            set_params={'optimizer': {'initial_budget': 'init', 'reoptimize': False, 'require_feasible': False}},
        )
    with open(tmp / f'graph_{timing}.out', 'w') as out:
        rc = run_graph(opts, run_dir, timeout_s=900, out=out)
    if rc != 0:  # a node of the graph failed (not the recorder's doing): say which
        text = (tmp / f'graph_{timing}.out').read_text()
        return {'timing': timing, 'n_cpis': n_cpis, 'error': f'graph exit {rc}: ' + text[-600:]}
    expected = {'/maisac/pulse': n_cpis * L, '/maisac/ma_state': n_cpis * L}
    if timing == 'default':
        expected.update(
            {
                '/maisac/obs/bs': n_cpis * L,
                '/maisac/obs/eve': n_cpis * L,
                '/maisac/obs/ue': n_cpis * L * sc.k_dl,
                '/maisac/bs/dd_map': n_cpis,
                '/maisac/bs/detection': n_cpis,
                '/maisac/link_report': n_cpis,
                '/maisac/probing_reference': n_cpis,
            }
        )
        for d in ('paper', 'ca_cfar'):
            expected[f'/maisac/eve/{d}/dd_map'] = expected[f'/maisac/eve/{d}/detection'] = n_cpis
    counts: dict[str, int] = {}
    times = []
    for m in read_bag(bag):
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if m.topic == '/maisac/pulse':
            times.append(m.log_time_ns)
    report = json.loads(Path(str(bag) + '.report.json').read_text())
    span = (times[-1] - times[0]) * 1e-9 if len(times) > 1 else float('nan')
    total = sum(counts.values())
    return {
        'timing': timing,
        'n_cpis': n_cpis,
        'pulses': counts.get('/maisac/pulse', 0),
        'pulses_per_s': (len(times) - 1) / span,
        'msgs_per_s': total / span,
        'received': report['received'],
        'written': report['written'],
        'published': sum(expected.values()),
        'lost': sum(max(n - counts.get(t, 0), 0) for t, n in expected.items()),
        'per_topic': {t: {'published': n, 'in_bag': counts.get(t, 0)} for t, n in expected.items()},
    }


if __name__ == '__main__':
    main()
