"""Recorder throughput (messages/s, MB/s) against a raw subscription in the same run.

One publisher process sends the graph's per-pulse message mix (Pulse, MAState, BS/Eve/UE
Observations: 6 messages per pulse, ~1.7 kB per pulse) on the maisac topics; the receivers are
separate processes: a *raw subscriber* (rclpy EventsExecutor, raw=True, counting only: the
ceiling any Python recorder can reach) and the *recorder* node (raw CDR -> zstd MCAP, fsync per
chunk). Phases, each with a fresh publisher:

* flood, alone       : the publisher at full speed, one receiver at a time (raw, then recorder):
                       each receiver's capacity with a core to itself (the publisher has the other)
* flood, together    : both receivers at once (3 busy processes on 2 cores)
* paced              : both receivers at the graph's default rate; lost = published - received

Throughput = messages received / (last arrival - first arrival); the recorder's from the log
times in its bag. Target: recorder >= 80 % of the raw subscription, 0 messages lost paced.
Run: .venv/bin/python benchmarks/bench_record.py [--messages 60000] [--pulse-rate 1000]
     [--json benchmarks/results/bench_record.json]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPICS = {   # topic -> (type, messages per pulse)
    '/maisac/pulse': ('maisac_msgs/msg/Pulse', 1),
    '/maisac/ma_state': ('maisac_msgs/msg/MAState', 1),
    '/maisac/obs/bs': ('maisac_msgs/msg/Observation', 1),
    '/maisac/obs/eve': ('maisac_msgs/msg/Observation', 1),
    '/maisac/obs/ue': ('maisac_msgs/msg/Observation', 2),
}
PER_PULSE = sum(n for _, n in TOPICS.values())


def pulse_messages(cpi: int, pulse: int) -> list[tuple[str, bytes]]:
    """One pulse's messages as CDR (real maisac_msgs with the paper's sizes)."""
    import numpy as np
    from maisac_msgs.msg import Observation, Pulse
    from rclpy.serialization import serialize_message

    from maisac_ros.ros.convert import complex_to_msg, float64_to_seq, header, ma_state_to_msg
    rng = np.random.default_rng([cpi, pulse])
    c = lambda *s: rng.normal(size=s) + 1j * rng.normal(size=s)  # noqa: E731
    t = (cpi * 16 + pulse) * 1e-4
    st = ma_state_to_msg(rng.normal(size=(6, 3)) * 0.05, rng.normal(size=(6, 3)) * 0.05,
                         cpi=cpi, pulse=pulse, design_id='bench', stamp_s=t)
    out = [('/maisac/pulse', serialize_message(Pulse(
        header=header(t), cpi=cpi, pulse=pulse, n_pulses=16, design_id='bench',
        x=complex_to_msg(c(6)), dl_symbols=complex_to_msg(c(2)), ul_symbols=complex_to_msg(c(2)),
        state=st))), ('/maisac/ma_state', serialize_message(st))]
    for topic, observer, idx, n in (('/maisac/obs/bs', 'bs', 0, 6), ('/maisac/obs/eve', 'eve', 5, 1),
                                    ('/maisac/obs/ue', 'ue', 0, 1), ('/maisac/obs/ue', 'ue', 1, 1)):
        s = complex_to_msg(c(n))
        out.append((topic, serialize_message(Observation(
            header=header(t), cpi=cpi, pulse=pulse, n_pulses=16, observer=observer,
            observer_index=idx, observer_position_m=float64_to_seq([1.0, 2.0, 0.0]), samples=s,
            combined=complex_to_msg(c(1)), design_id='bench'))))
    return out


# --- roles (each runs in its own process) ----------------------------------------------------

def role_publisher(args) -> None:
    from maisac_ros.rosenv import apply_ros_environment
    apply_ros_environment()
    import rclpy

    from maisac_ros.nodes.recorder import msg_class
    from maisac_ros.ros.qos import PULSE_QOS
    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pubs = {t: node.create_publisher(msg_class(ty), t, PULSE_QOS) for t, (ty, _) in TOPICS.items()}
    pulses = [pulse_messages(k // 16, k % 16) for k in range(64)]   # reused cyclically
    n_pulses = args.messages // PER_PULSE
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < args.subscribers for p in pubs.values()):
        if time.monotonic() > deadline:
            raise SystemExit('publisher: subscribers did not match')
        time.sleep(0.05)
    time.sleep(1.0)
    sent, nbytes = 0, 0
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
            pubs[topic].publish(cdr)
            sent += 1
            nbytes += len(cdr)
    t1 = time.perf_counter()
    print(json.dumps({'sent': sent, 'bytes': nbytes, 'seconds': t1 - t0}), flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


def role_raw(args) -> None:
    from maisac_ros.rosenv import apply_ros_environment
    apply_ros_environment()
    import rclpy
    from rclpy.experimental import EventsExecutor

    from maisac_ros.nodes.recorder import RECORD_DEPTH, msg_class, subscription_qos
    from maisac_ros.ros.qos import PULSE_QOS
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

    qos = subscription_qos(None, PULSE_QOS)
    assert qos.depth == RECORD_DEPTH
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
    print(json.dumps({'received': state['n'], 'bytes': state['bytes'], 'seconds': span}),
          flush=True)
    rclpy.shutdown()


# --- the driver ------------------------------------------------------------------------------

def _env() -> dict[str, str]:
    from maisac_ros.rosenv import domain_id_for, ros_environment
    env = ros_environment()
    env['ROS_DOMAIN_ID'] = str(domain_id_for(os.getpid() + 7))
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _json_line(text: str) -> dict:
    for line in reversed(text.splitlines()):
        if line.startswith('{'):
            return json.loads(line)
    raise RuntimeError(f'no result in output:\n{text}')


def run_phase(name: str, receivers: list[str], messages: int, pulse_rate: float,
              tmp: Path) -> dict:
    """One publisher and the given receivers ('raw', 'recorder'); returns their figures."""
    env = _env()
    me = [sys.executable, str(Path(__file__).resolve())]
    procs: dict[str, subprocess.Popen] = {}
    bag = tmp / f'{name.replace(" ", "_")}.mcap'
    try:
        if 'raw' in receivers:
            procs['raw'] = subprocess.Popen(
                me + ['--role', 'raw', '--messages', str(messages), '--timeout', '300'],
                env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        if 'recorder' in receivers:
            procs['recorder'] = subprocess.Popen(
                [sys.executable, '-m', 'maisac_ros.nodes.recorder', '--ros-args',
                 '-p', f'output_file:={bag}', '-p', "topics:=['" + "','".join(TOPICS) + "']"],
                env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pub = subprocess.run(
            me + ['--role', 'publisher', '--messages', str(messages), '--subscribers',
                  str(len(receivers)), '--pulse-rate', str(pulse_rate)],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
        if pub.returncode != 0:
            raise RuntimeError(pub.stdout + pub.stderr)
        sent = _json_line(pub.stdout)
        out = {'phase': name, 'pulse_rate_hz': pulse_rate, 'published': sent['sent'],
               'publisher_msgs_per_s': sent['sent'] / sent['seconds']}
        if 'raw' in procs:
            text, _ = procs['raw'].communicate(timeout=120)
            r = _json_line(text)
            out['raw'] = {'received': r['received'], 'msgs_per_s': r['received'] / r['seconds'],
                          'MB_per_s': r['bytes'] / r['seconds'] / 1e6,
                          'lost': sent['sent'] - r['received']}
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
    from maisac_ros.bag import read_bag
    report = json.loads(Path(str(bag) + '.report.json').read_text())
    times, nbytes = [], 0
    for m in read_bag(bag):
        times.append(m.log_time_ns)
        nbytes += len(m.data)
    span = (max(times) - min(times)) * 1e-9 if len(times) > 1 else float('nan')
    return {'received': report['received'], 'written': report['written'],
            'msgs_per_s': len(times) / span, 'MB_per_s': nbytes / span / 1e6,
            'lost': published - report['written'], 'file_MB': bag.stat().st_size / 1e6,
            'cdr_MB': nbytes / 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=['driver', 'publisher', 'raw'], default='driver')
    parser.add_argument('--messages', type=int, default=60000, help='messages per flood phase')
    parser.add_argument('--pulse-rate', type=float, default=None,
                        help='pulses/s of the paced phase (default: the graph default, '
                             'or 1000 if it is not known)')
    parser.add_argument('--paced-seconds', type=float, default=10.0)
    parser.add_argument('--subscribers', type=int, default=1)
    parser.add_argument('--timeout', type=float, default=120.0)
    parser.add_argument('--idle', type=float, default=3.0)
    parser.add_argument('--json', default=None, help='write the results here')
    args = parser.parse_args()
    if args.role == 'publisher':
        args.pulse_rate = args.pulse_rate or 0.0
        return role_publisher(args)
    if args.role == 'raw':
        return role_raw(args)

    pulse_rate = args.pulse_rate or default_pulse_rate()
    results = []
    with tempfile.TemporaryDirectory(prefix='bench_record_') as tmp:
        tmp = Path(tmp)
        phases = [('flood, raw alone', ['raw'], args.messages, 0.0),
                  ('flood, recorder alone', ['recorder'], args.messages, 0.0),
                  ('flood, together', ['raw', 'recorder'], args.messages, 0.0),
                  ('paced, together', ['raw', 'recorder'],
                   int(pulse_rate * args.paced_seconds) * PER_PULSE, pulse_rate)]
        for name, receivers, n, rate in phases:
            r = run_phase(name, receivers, n, rate, tmp)
            results.append(r)
            line = f'{name:<22} published {r["published"]:6d} ({r["publisher_msgs_per_s"]:8.0f}/s)'
            for who in ('raw', 'recorder'):
                if who in r:
                    x = r[who]
                    line += (f' | {who}: {x["msgs_per_s"]:8.0f} msg/s {x["MB_per_s"]:6.2f} MB/s '
                             f'lost {x["lost"]}')
            print(line, flush=True)
    alone = results[1]['recorder']['msgs_per_s'] / results[0]['raw']['msgs_per_s']
    together = results[2]['recorder']['msgs_per_s'] / results[2]['raw']['msgs_per_s']
    paced = results[3]
    summary = {'recorder_vs_raw_alone': alone, 'recorder_vs_raw_together': together,
               'paced_pulse_rate_hz': pulse_rate, 'paced_msgs_per_s': pulse_rate * PER_PULSE,
               'paced_lost_recorder': paced['recorder']['lost'], 'paced_lost_raw': paced['raw']['lost'],
               'phases': results}
    print(f'recorder / raw subscription: {100 * alone:.0f} % (each alone), {100 * together:.0f} % '
          f'(together) - target >= 80 %; paced at {pulse_rate:g} pulses/s '
          f'({pulse_rate * PER_PULSE:g} msg/s): recorder lost {paced["recorder"]["lost"]}, '
          f'raw lost {paced["raw"]["lost"]} (target 0)')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1))


def default_pulse_rate() -> float:
    """The graph's default pulse rate if the emulator declares one, else 1000 pulses/s."""
    try:
        from maisac_ros.nodes import bs_tx   # the emulator's transmitter node (issue 4)
        for name in ('DEFAULT_PULSE_RATE_HZ', 'DEFAULT_RATE_HZ'):
            if hasattr(bs_tx, name):
                return float(getattr(bs_tx, name))
    except Exception:
        pass
    return 1000.0


if __name__ == '__main__':
    main()
