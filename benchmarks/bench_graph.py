"""Emulator graph throughput and CPI latency against raw rclpy pub/sub, in one run.

1. raw rclpy pub/sub for the Pulse message (its real size, ~570 B): one publisher process at full
   speed -> one subscriber process (EventsExecutor), typed messages (rclpy deserialises into a
   Pulse) and serialised bytes (``raw=True``, what the nodes' per-pulse subscriptions use).
   Throughput = messages received / (last arrival - first arrival). Repeated ``--repeats`` times
   (the host's speed drifts): the figure is the median. Also rclpy's CPU per message on this host:
   the publisher's per publish, the subscriber's per take (typed and bytes), which part 5 uses.
2. the graph (`maisac_ros.graph.build`, `graph.supervisor`, separate processes: optimizer with a fixed design, bs_tx,
   channel, eve_paper, bs_sensing, ue_rx, monitor) in free mode: at full speed with the default
   flow control (bs_tx at most ``max_cpis_in_flight`` CPIs ahead of the slowest consumer) and
   the default ``cpu_affinity: auto``, the same without CPU pinning, at full speed without flow
   control (a flood, for information: consumers lose pulses), and paced at each
   ``--rates`` factor (x real time, 1 = 10k pulses/s). Every graph run has the viz node (the
   graph's default) but those of part 4. End-to-end pulses/s = pulses of the CPIs
   Eve detected complete / (last Eve detection - first pulse sent). Lost pulses are what the
   consumers report (CpiStatus). The default full-speed run is repeated ``--repeats`` times,
   interleaved with the raw runs; its median (runs without loss only) is the graph's figure.
3. CPI latency in lockstep (fixed design, no optimisation): last pulse of CPI k sent (bs_tx's
   timing log) -> Eve's detection of CPI k received (the monitor), CLOCK_MONOTONIC.

4. the viz node (issue 22: the standard topics): the default full-speed graph with the viz node,
   without it (``--no-viz``) and with it watched (the recorder records its topics: every message
   is built; nobody watches in the other runs, and a message nobody subscribes to is not built),
   interleaved, ``--repeats`` rounds; pulses/s with / without (median over median, and round by
   round), and the CPU seconds of the node processes (each logs its own at exit).
5. the transports (issue 21 §1): both at full speed, interleaved, then each paced at real time
   (``--realtime-s``): pulses/s, loss, CPI latency, each node's CPU per CPI, its messages per
   CPI (each node logs its counts at exit, `maisac_ros.ros.message_counts`) and, at part 1's
   cost per message, the CPU its messages alone take: the real-time budget is 1.6 ms of each CPU
   per CPI, and the bottleneck CPU is named with how much of it is messaging and how much work.

Targets (issue 4): graph >= 50 % of the raw typed figure in free mode (median over median); CPI
latency median <= 5 ms. Issue 22: the graph with the viz node within 10 % of without it.
Node processes run SCHED_BATCH (``MAISAC_SCHED_POLICY=other`` measures the normal policy).
Run: .venv/bin/python benchmarks/bench_graph.py [--repeats 5] [--raw-messages 30000] [--free-cpis 1000]
     [--rates 0.1 0.3] [--latency-cpis 300] [--json out/bench_graph.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from maisac_ros.graph.environment import SCHED_POLICY_ENV, domain_id_for, ros_environment  # noqa: E402
from maisac_ros.ros.message_counts import COUNTS_ENV, parse_log_line  # noqa: E402

RAW_SUB = r"""
import json, sys, time
from maisac_ros.graph.environment import apply_ros_environment; apply_ros_environment()
import rclpy
from rclpy.experimental import EventsExecutor
from maisac_msgs.msg import Pulse
from maisac_ros.ros.qos import PULSE_QOS
n, raw = int(sys.argv[1]), sys.argv[2] == 'bytes'
rclpy.init()
node = rclpy.create_node('bench_raw_sub')
t, cpu = [], []
def on_pulse(m):
    if not t:
        cpu.append(time.process_time())
    t.append(time.monotonic())
node.create_subscription(Pulse, '/bench/pulse', on_pulse, PULSE_QOS, raw=raw)
ex = EventsExecutor(); ex.add_node(node)
print('READY', flush=True)
deadline = time.monotonic() + 120
while len(t) < n and time.monotonic() < deadline:
    ex.spin_once(timeout_sec=0.1)
    if t and time.monotonic() - t[-1] > 2.0:
        break
cpu_s = time.process_time() - cpu[0] if cpu else 0.0  # the takes after the first (idle waits cost ~nothing)
print(json.dumps({'received': len(t), 'first': t[0] if t else 0, 'last': t[-1] if t else 0, 'cpu_s': cpu_s}),
      flush=True)
"""

RAW_PUB = r"""
import sys, time
from maisac_ros.graph.environment import apply_ros_environment; apply_ros_environment()
import numpy as np, rclpy
from rclpy.serialization import serialize_message
from maisac_msgs.msg import MAState, Pulse
from maisac_ros.ros import convert
from maisac_ros.ros.qos import PULSE_QOS
n, raw = int(sys.argv[1]), sys.argv[2] == 'bytes'
rng = np.random.default_rng(0)
c = lambda k: rng.normal(size=k) + 1j * rng.normal(size=k)
msg = Pulse(header=convert.header(1e-3), cpi=0, pulse=0, n_pulses=16, design_id='proposed-0123456789ab',
            x=convert.complex_to_msg(c(6)), dl_symbols=convert.complex_to_msg(c(2)),
            ul_symbols=convert.complex_to_msg(np.zeros(0, complex)),
            state=MAState(header=convert.header(1e-3), cpi=0, pulse=0, design_id='proposed-0123456789ab',
                          tx_positions_m=convert.positions_to_seq(rng.normal(size=(6, 3))),
                          rx_positions_m=convert.positions_to_seq(rng.normal(size=(6, 3))), n_tx=6, n_rx=6))
data = serialize_message(msg)
rclpy.init()
node = rclpy.create_node('bench_raw_pub')
pub = node.create_publisher(Pulse, '/bench/pulse', PULSE_QOS)
deadline = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.5)
from rclpy._rclpy_pybind11 import RCLError
refused = 0
t0, c0 = time.monotonic(), time.process_time()
for i in range(n):
    try:
        pub.publish(data if raw else msg)
    except RCLError:  # Fast DDS refuses a write while the reliable reader is far behind (a loaded host)
        refused += 1
elapsed, cpu = time.monotonic() - t0, time.process_time() - c0
print(f'SENT {n - refused} {elapsed:.4f} {len(data)} {cpu:.4f} {refused}', flush=True)
time.sleep(3.0)
"""


def raw_pubsub(n: int, kind: str, env: dict) -> dict:
    sub = subprocess.Popen(
        [sys.executable, '-c', RAW_SUB, str(n), kind], env=env, cwd=str(ROOT), stdout=subprocess.PIPE, text=True
    )
    assert sub.stdout.readline().startswith('READY')
    pub = subprocess.run(
        [sys.executable, '-c', RAW_PUB, str(n), kind],
        env=env,
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=180,
    )
    out, _ = sub.communicate(timeout=180)
    res = json.loads(out.strip().splitlines()[-1])
    if pub.returncode != 0 or len(pub.stdout.split()) != 6:
        raise RuntimeError(f'the raw publisher failed (exit {pub.returncode}): {pub.stderr.strip()[-800:]}')
    _, sent, pub_s, size, pub_cpu_s, refused = pub.stdout.split()
    rate = (res['received'] - 1) / (res['last'] - res['first']) if res['received'] > 1 else 0.0
    return {
        'kind': kind,
        'sent': int(sent),
        'received': res['received'],
        'bytes': int(size),
        'publish_rate': int(sent) / float(pub_s),
        'refused': int(refused),  # writes Fast DDS refused (the reader far behind)
        'rate': rate,
        # rclpy's CPU per message on this host: the publisher's per publish, the subscriber's per take
        'publish_cpu_us': 1e6 * float(pub_cpu_s) / (int(sent) + int(refused)),
        'take_cpu_us': 1e6 * res['cpu_s'] / (res['received'] - 1) if res['received'] > 1 else float('nan'),
    }


def graph_run(
    work: Path,
    design: Path,
    n_cpis: int,
    timing: str,
    rate: float,
    window: int | None = None,
    affinity: str | dict | None = None,
    tag: str = '',
    viz: bool | None = None,
    record_viz: bool = False,
    transport: str = 'pulse',
) -> dict:
    """One graph run; returns send/arrival times, the monitor's summary and the lost pulses.
    window: bs_tx max_cpis_in_flight, affinity: cpu_affinity (None = the params file's), viz: the
    viz node (None = the params file's: on); record_viz: the recorder records the viz node's
    topics (someone watches them, so the viz node builds every message)."""
    from maisac_ros.graph.build import GraphOptions
    from maisac_ros.graph.supervisor import run_graph

    layout = 'map' if isinstance(affinity, dict) else affinity
    tag = f'{timing}_{rate:g}_{n_cpis}_{window}_{layout}_{viz}_{record_viz}_{transport}{tag}'.replace(' ', '')
    run = work / tag
    timing_log = run / 'bs_tx_timing.jsonl'
    summary = run / 'summary.json'
    run.mkdir(parents=True, exist_ok=True)
    from maisac_ros.graph.description import known_topics
    from maisac_ros.graph.topics import VIZ_PREFIX

    viz_topics = [t for t in known_topics(['paper']) if t.startswith(VIZ_PREFIX + '/') and '/paper_direct/' not in t]
    opts = GraphOptions(
        record=run / 'viz.mcap' if record_viz else None,
        n_cpis=n_cpis,
        timing=timing,
        transport=transport,
        rate_factor=rate,
        detectors=['paper'],
        summary_file=summary,
        cpu_affinity=affinity,
        viz=viz,
        set_params={
            'optimizer': {'design_file': str(design), 'reoptimize': False},
            'bs_tx': {'timing_log': str(timing_log), **({} if window is None else {'max_cpis_in_flight': window})},
            'monitor': {'timeout_s': 3.0, 'summary_period_s': 0.0},
            **({'recorder': {'topics': viz_topics, 'ready_topics': viz_topics}} if record_viz else {}),
        },
    )
    with open(run / 'launcher.txt', 'w') as out:
        code = run_graph(opts, run / 'logs', timeout_s=600, out=out)
    if code != 0:
        tail = (run / 'launcher.txt').read_text(errors='replace').strip().splitlines()[-6:]
        raise RuntimeError(f'graph run {tag} failed ({code}); see {run}:\n' + '\n'.join(tail))
    sends = {r['cpi']: r for r in map(json.loads, timing_log.read_text().splitlines())}
    s = json.loads(summary.read_text())
    arrivals = {r['cpi']: r['eve']['paper'] for r in s['per_cpi'] if 'paper' in r['eve']}
    return {
        'sends': sends,
        'arrivals': arrivals,
        'summary': s,
        'lost': {n: v['pulses_lost'] for n, v in s['nodes'].items()},
        'cpu_s': node_cpu_seconds(run / 'logs'),
        'cpu_after_ready_s': node_cpu_seconds(run / 'logs', after_ready=True),
        'message_counts': node_message_counts(run / 'logs'),
        'viz_shown_all': viz_showed_every_cpi(run / 'logs', n_cpis),
    }


def viz_showed_every_cpi(logs: Path, n_cpis: int) -> bool | None:
    """Whether the viz node logged that it showed every CPI 0 .. n_cpis-1 (everything it must:
    the scene, decisions and numbers; the images too when recorded); None without a viz node."""
    log = logs / 'viz.log'
    if not log.exists():
        return None
    return f'shown every CPI 0 .. {n_cpis - 1}:' in log.read_text(errors='replace')


def node_cpu_seconds(logs: Path, after_ready: bool = False) -> dict[str, float]:
    """{node: CPU seconds of its process} from the line each node logs at exit (start-up included;
    ``after_ready``: less the CPU time it logged when it announced ready, i.e. the run's own)."""
    out = {}
    for log in sorted(logs.glob('*.log')):
        text = log.read_text(errors='replace')
        found = re.findall(r'exiting \((?:done|signal)\); CPU time ([0-9.]+) s', text)
        if found:
            out[log.stem] = float(found[-1])
            ready = re.findall(r'ready \(inputs and outputs matched\) after [0-9.]+ s; CPU time ([0-9.]+) s', text)
            if after_ready and ready:
                out[log.stem] -= float(ready[0])
    return out


def node_message_counts(logs: Path) -> dict[str, dict]:
    """{node: its message counts per topic} from the line each node logs at exit
    (`maisac_ros.ros.message_counts`)."""
    out = {}
    for log in sorted(logs.glob('*.log')):
        counts = parse_log_line(log.read_text(errors='replace'))
        if counts is not None:
            out[log.stem] = counts
    return out


def messaging_ms(counts: dict, costs_us: dict) -> float:
    """The CPU [ms] rclpy alone spends on one node's messages (``counts``, `node_message_counts`)
    at ``costs_us`` per operation ({'publish'|'take': {'typed'|'bytes': us}}, the raw runs)."""
    raw_topics = set(counts['raw_topics'])
    us = 0.0
    for topic, n in counts['published'].items():
        n_bytes = counts['published_bytes'].get(topic, 0)
        us += (n - n_bytes) * costs_us['publish']['typed'] + n_bytes * costs_us['publish']['bytes']
    for topic, n in counts['taken'].items():
        us += n * costs_us['take']['bytes' if topic in raw_topics else 'typed']
    return us * 1e-3


def throughput(r: dict, L: int) -> dict:
    sends, arr = r['sends'], r['arrivals']
    complete = [k for k, a in arr.items() if a['complete']]
    t0 = min(v['first_sent'] for v in sends.values())
    t_send = max(v['last_sent'] for v in sends.values()) - t0
    t_end = max(a['received_monotonic'] for a in arr.values()) - t0 if arr else float('nan')
    return {
        'cpis_sent': len(sends),
        'offered': len(sends) * L / t_send if t_send > 0 else float('inf'),
        'eve_complete_cpis': len(complete),
        'end_to_end': len(complete) * L / t_end if complete else 0.0,
        'lost': r['lost'],
        'cpu_s': r.get('cpu_s', {}),
        'cpu_after_ready_s': r.get('cpu_after_ready_s', {}),
        'message_counts': r.get('message_counts', {}),
        'viz_shown_all': r.get('viz_shown_all'),
        'latency_ms': [(arr[k]['received_monotonic'] - s['last_sent']) * 1e3 for k, s in sends.items() if k in arr],
    }


def latency(work: Path, design: Path, n_cpis: int, L: int) -> dict:
    """Lockstep CPI latency with the default CPU affinity (lockstep: none), and pinned as free mode is."""
    from maisac_ros.graph.build import GraphOptions, build_graph

    print(f'\n3. CPI latency, lockstep, fixed design ({n_cpis} CPIs): last pulse sent -> Eve detection received')
    free_specs, _ = build_graph(GraphOptions(timing='free', detectors=['paper']))  # the layout auto gives free mode
    pinned = {s.name: list(s.cpus) for s in free_specs if s.cpus}
    out = {}
    for label, affinity in (('default', None), ('pinned', pinned or 'none')):
        r = graph_run(work, design, n_cpis, 'lockstep', 0.0, affinity=affinity)
        lat = np.array(
            [
                (r['arrivals'][k]['received_monotonic'] - s['last_sent']) * 1e3
                for k, s in r['sends'].items()
                if k in r['arrivals']
            ]
        )
        per_cpi = np.diff(sorted(s['first_sent'] for s in r['sends'].values())) * 1e3
        lm = {
            'median': float(np.median(lat)),
            'p95': float(np.percentile(lat, 95)),
            'max': float(lat.max()),
            'n': int(lat.size),
            'cpi_period_median_ms': float(np.median(per_cpi)),
            'lost': r['lost'],
        }
        print(
            f'   {label:<9} median {lm["median"]:.2f} ms, p95 {lm["p95"]:.2f} ms, max {lm["max"]:.2f} ms over '
            f'{lm["n"]} CPIs; lockstep CPI period {lm["cpi_period_median_ms"]:.2f} ms '
            f'({L / lm["cpi_period_median_ms"] * 1e3:.0f} pulses/s)'
        )
        out[label] = lm
    return {**out['default'], 'pinned': out['pinned']}


def viz_part(free_run, repeats: int) -> dict:
    """4.: the default full-speed graph with and without the viz node, interleaved."""
    print(f'\n4. the viz node (standard topics): full speed with and without it, interleaved, {repeats} rounds')
    runs: dict[str, list[dict]] = {'on': [], 'off': [], 'watched': []}
    arms = [('on', True, False), ('off', False, False), ('watched', True, True)]
    for i in range(repeats):
        for key, viz, record_viz in arms[i % 3 :] + arms[: i % 3]:
            try:
                runs[key].append(free_run(f'viz {key}', 0.0, None, None, f' (run {i + 1})', viz, record_viz))
            except RuntimeError as err:  # said, and left out of the medians
                print(f'   viz {key} (run {i + 1}) FAILED: {err}')
    n = min(len(runs['on']), len(runs['off']))
    med = {key: float(np.median([r['end_to_end'] for r in rs])) for key, rs in runs.items()}
    per_round = [on['end_to_end'] / off['end_to_end'] for on, off in zip(runs['on'][:n], runs['off'][:n], strict=True)]
    cpu = {key: float(np.median([sum(r['cpu_s'].values()) for r in rs])) for key, rs in runs.items()}
    viz_cpu = float(np.median([r['cpu_s'].get('viz', np.nan) for r in runs['on']]))
    out = {
        'cpu_s': cpu,
        'viz_cpu_s': viz_cpu,
        'runs': runs,
        'on': med['on'],
        'off': med['off'],
        'ratio': med['on'] / med['off'],
        'round_ratios': per_round,
        'lossless': all(not any(r['lost'].values()) for rs in runs.values() for r in rs),
        'viz_shown_all': all(r['viz_shown_all'] for key in ('on', 'watched') for r in runs[key]),
    }
    print(
        f'   medians: with the viz node {med["on"]:.0f} pulses/s, without {med["off"]:.0f} pulses/s: '
        f'{100 * out["ratio"]:.0f} % (round by round ' + ', '.join(f'{100 * r:.0f} %' for r in per_round) + ')'
    )
    watched_viz = float(np.median([r['cpu_s'].get('viz', np.nan) for r in runs['watched']]))
    watched_rec = float(np.median([r['cpu_s'].get('recorder', np.nan) for r in runs['watched']]))
    out.update(watched=med['watched'], watched_viz_cpu_s=watched_viz, watched_recorder_cpu_s=watched_rec)
    print(
        f'   CPU seconds of all node processes per run (start-up included), medians: with {cpu["on"]:.1f} s '
        f'(the viz node {viz_cpu:.1f} s), without {cpu["off"]:.1f} s: {100 * cpu["on"] / cpu["off"]:.0f} %'
    )
    print(
        f'   watched (the recorder records the viz topics, so every message is built): {med["watched"]:.0f} '
        f'pulses/s = {100 * med["watched"] / med["off"]:.0f} % of without; the viz node {watched_viz:.1f} s CPU, '
        f'the recorder {watched_rec:.1f} s, all nodes {cpu["watched"]:.1f} s'
    )
    shown = [r['viz_shown_all'] for key in ('on', 'watched') for r in runs[key]]
    print(
        f'   the viz node showed everything it must of every CPI (its log: the scene, decisions and numbers; '
        f'watched, the images too) in {sum(shown)} of {len(shown)} runs'
    )
    return out


def transport_part(
    free_run, repeats: int, realtime_s: float, L: int, pri_s: float, cpu_plan: dict, costs_us: dict | None
) -> dict:
    """5. (issue 21 §1): both transports at full speed, interleaved; then each paced at real time,
    with each node's CPU per CPI and, given rclpy's cost per message on this host (``costs_us``,
    the raw runs of part 1), how much of it the node's messages alone take. ``cpu_plan``: per
    transport, {node: CPUs} as ``cpu_affinity: auto`` pins them."""
    print(f'\n5. the transports (pulse: a message per pulse per topic; cpi: one per CPI), full speed, {repeats} rounds')
    runs: dict[str, list[dict]] = {'pulse': [], 'cpi': []}
    for i in range(repeats):
        for transport in ('pulse', 'cpi')[i % 2 :] + ('pulse', 'cpi')[: i % 2]:
            try:
                runs[transport].append(
                    free_run(f'{transport} transport', 0.0, None, None, f' (run {i + 1})', transport=transport)
                )
            except RuntimeError as err:
                print(f'   {transport} (run {i + 1}) FAILED: {err}')
    med = {t: float(np.median([r['end_to_end'] for r in rs])) for t, rs in runs.items()}
    print(
        f'   medians: cpi {med["cpi"]:.0f} pulses/s, pulse {med["pulse"]:.0f} pulses/s: '
        f'{med["cpi"] / med["pulse"]:.2f}x'
    )
    n_cpis = round(realtime_s / (L * pri_s))
    print(f'\n   paced at real time (--rate-factor 1: {1 / pri_s:.0f} pulses/s), {realtime_s:g} s = {n_cpis} CPIs each')
    realtime = {}
    for transport in ('cpi', 'pulse'):
        try:
            r = free_run(f'{transport} real time', 1.0, None, None, '', transport=transport, n_cpis=n_cpis)
        except RuntimeError as err:
            print(f'   {transport} real time FAILED: {err}')
            continue
        lat = np.asarray(r['latency_ms'])
        lost = sum(r['lost'].values())
        holds = r['end_to_end'] >= 0.99 / pri_s and lost == 0 and lat.size and np.percentile(lat, 99) <= 5.0
        n_done = max(r['eve_complete_cpis'], 1)
        per_cpi = {n: 1e3 * s / n_done for n, s in r['cpu_after_ready_s'].items()}
        counts = r['message_counts']
        messages = {
            n: (sum(c['published'].values()) / n_done, sum(c['taken'].values()) / n_done) for n, c in counts.items()
        }
        messaging = {n: messaging_ms(c, costs_us) / n_done for n, c in counts.items()} if costs_us else {}
        budget_ms = L * pri_s * 1e3  # one CPI of real time

        def cpus_of(node: str, transport: str = transport) -> str:
            cpus = cpu_plan[transport].get(node)
            return f'CPU {",".join(map(str, cpus))}' if cpus else 'unpinned'

        groups: dict[str, list[str]] = {}
        for node in per_cpi:
            groups.setdefault(cpus_of(node), []).append(node)
        group_ms = {g: sum(per_cpi[n] for n in nodes) for g, nodes in groups.items()}
        group_messaging_ms = {g: sum(messaging.get(n, 0.0) for n in nodes) for g, nodes in groups.items()}
        realtime[transport] = {
            'end_to_end': r['end_to_end'],
            'offered': r['offered'],
            'lost': lost,
            'latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else float('nan'),
            'latency_p99_ms': float(np.percentile(lat, 99)) if lat.size else float('nan'),
            'cpu_ms_per_cpi': per_cpi,
            'cpu_ms_per_cpi_by_cpus': group_ms,
            'messages_per_cpi': messages,  # {node: (published, taken)}
            'messaging_ms_per_cpi': messaging,
            'messaging_ms_per_cpi_by_cpus': group_messaging_ms,
            'holds_real_time': bool(holds),
        }
        rt = realtime[transport]
        print(
            f'   {transport}: {rt["end_to_end"]:.0f} pulses/s end to end (offered {rt["offered"]:.0f}), lost {lost}, '
            f'CPI latency p50 {rt["latency_p50_ms"]:.2f} ms, p99 {rt["latency_p99_ms"]:.2f} ms -> '
            + ('holds real time' if holds else 'does not hold real time')
        )
        print(
            '      CPU per CPI after start-up [ms] (real time allows '
            f'{budget_ms:.1f} ms of each CPU per CPI)'
            + (", of it rclpy's own for the messages" if messaging else '')
            + ', messages published + taken per CPI:\n        '
            + '\n        '.join(
                f'{n:<12} {v:5.2f}'
                + (f' (messaging {messaging[n]:.2f})' if n in messaging else '')
                + (f', {messages[n][0]:.1f} + {messages[n][1]:.1f}' if n in messages else '')
                for n, v in sorted(per_cpi.items(), key=lambda kv: -kv[1])
            )
        )
        print(
            '      by the CPUs the nodes are pinned to: '
            + ', '.join(
                f'{g} {v:.2f} ms' + (f' (messaging {group_messaging_ms[g]:.2f})' if messaging else '')
                for g, v in sorted(group_ms.items())
            )
        )
        if not holds and group_ms:
            worst = max(group_ms, key=group_ms.get)
            slowest = max(groups[worst], key=per_cpi.get)
            print(
                f'      bottleneck: {worst} needs {group_ms[worst]:.2f} ms per CPI against {budget_ms:.1f} ms '
                f'({group_ms[worst] / budget_ms:.1f}x real time); its slowest node {slowest} {per_cpi[slowest]:.2f} ms'
            )
            if messaging:
                floor = group_messaging_ms[worst]
                print(
                    f'      of it the messages alone (rclpy on this host): {floor:.2f} ms = '
                    f"{100 * floor / budget_ms:.0f} % of real time's {budget_ms:.1f} ms; the nodes' own work "
                    f'{group_ms[worst] - floor:.2f} ms'
                )
    return {'full_speed': med, 'runs': runs, 'ratio': med['cpi'] / med['pulse'], 'real_time': realtime}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5, help='raw runs and default full-speed graph runs (medians)')
    ap.add_argument('--raw-messages', type=int, default=30000)
    ap.add_argument('--free-cpis', type=int, default=1000, help='CPIs per free-mode run')
    ap.add_argument(
        '--rates',
        type=float,
        nargs='*',
        default=[0.1, 0.3],
        help='paced free-mode rate factors (x real time: 1 = 1/T_r = 10k pulses/s)',
    )
    ap.add_argument('--latency-cpis', type=int, default=300)
    ap.add_argument(
        '--parts',
        nargs='+',
        choices=('raw', 'free', 'latency', 'viz', 'transport'),
        default=['raw', 'free', 'latency', 'viz', 'transport'],
        help='run only these parts (the targets need all five)',
    )
    ap.add_argument(
        '--realtime-s', type=float, default=60.0, help='5.: seconds of each paced real-time run (rate factor 1)'
    )
    ap.add_argument('--json', default=str(ROOT / 'out' / 'bench_graph.json'))
    args = ap.parse_args()

    os.environ['ROS_DOMAIN_ID'] = os.environ.get('MAISAC_BENCH_DOMAIN_ID', str(domain_id_for(os.getpid() + 7)))
    env = ros_environment()
    env['PYTHONUNBUFFERED'] = '1'
    os.environ[COUNTS_ENV] = '1'  # the nodes log their message counts (part 5; ~1 us a message)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR')})
    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.storage.design_file import save_design

    config = load_config()
    L = config.scenario.n_pulses
    results: dict = {'machine': {'cpus': os.cpu_count(), 'load_avg_start': os.getloadavg()}}
    print(
        f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}, '
        f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; node scheduling {os.environ.get(SCHED_POLICY_ENV, "batch")}'
    )

    raw: dict = {}
    free: dict = {}
    lm: dict = {}

    def raw_round(i: int) -> None:
        for kind in ('typed', 'bytes'):
            r = raw_pubsub(args.raw_messages, kind, env)
            raw.setdefault(kind, {'runs': []})['runs'].append(r)
            print(
                f'   {kind:<6} {r["bytes"]} B, run {i + 1}: received {r["rate"]:8.0f} msg/s ({r["received"]}/'
                f'{r["sent"]} arrived; publisher {r["publish_rate"]:.0f} msg/s'
                + (f', {r["refused"]} writes refused: the reader far behind)' if r['refused'] else ')')
            )

    with tempfile.TemporaryDirectory(prefix='bench_graph_') as tmp:
        work = Path(tmp)
        design = work / 'design.npz'
        save_design(design, initial_design(config, 0.2, 42))  # feasible B1: no optimisation in the loop

        def free_run(
            label: str,
            rate: float,
            window: int | None,
            affinity: str | None,
            tag: str = '',
            viz: bool | None = None,
            record_viz: bool = False,
            transport: str = 'pulse',
            n_cpis: int | None = None,
        ) -> dict:
            r = graph_run(
                work, design, n_cpis or args.free_cpis, 'free', rate, window, affinity, tag, viz, record_viz, transport
            )
            t = throughput(r, L)
            print(
                f'   {label + tag:<26} offered {t["offered"]:8.0f} pulses/s -> end to end {t["end_to_end"]:7.0f} '
                f'pulses/s ({t["eve_complete_cpis"]}/{t["cpis_sent"]} CPIs complete at Eve); lost per consumer '
                + ', '.join(f'{n} {v}' for n, v in sorted(t['lost'].items()))
            )
            return t

        if 'raw' in args.parts or 'free' in args.parts:
            print(
                '\n1./2. raw rclpy pub/sub (one Pulse message per send, 1 publisher -> 1 subscriber process) '
                f'and the graph at full speed, interleaved, {args.repeats} rounds; graph runs: free mode, '
                f'{args.free_cpis} CPIs = {args.free_cpis * L} pulses'
            )
        for i in range(args.repeats):
            if 'raw' in args.parts:
                raw_round(i)
            if 'free' in args.parts:
                free.setdefault('full speed', {'runs': []})['runs'].append(
                    free_run('full speed', 0.0, None, None, f' (run {i + 1})')
                )
        for _kind, entry in raw.items():
            for key in ('rate', 'publish_cpu_us', 'take_cpu_us'):
                entry[key] = float(np.median([r[key] for r in entry['runs']]))
            entry['bytes'] = entry['runs'][0]['bytes']
        if 'full speed' in free:
            runs = free['full speed']['runs']
            lossless = [r['end_to_end'] for r in runs if not any(r['lost'].values())]
            free['full speed'].update(
                end_to_end=float(np.median(lossless)) if lossless else 0.0, lossless_runs=len(lossless), lost={}
            )
        if raw:
            print(
                '   medians: raw typed {:.0f} msg/s, raw bytes {:.0f} msg/s'.format(
                    raw['typed']['rate'], raw['bytes']['rate']
                )
                + '; rclpy CPU per message: publish {:.1f} us typed / {:.1f} us bytes, take {:.1f} / {:.1f} us'.format(
                    raw['typed']['publish_cpu_us'],
                    raw['bytes']['publish_cpu_us'],
                    raw['typed']['take_cpu_us'],
                    raw['bytes']['take_cpu_us'],
                )
                + (
                    f'; graph full speed {free["full speed"]["end_to_end"]:.0f} pulses/s '
                    f'({free["full speed"]["lossless_runs"]}/{args.repeats} runs without loss)'
                    if free
                    else ''
                )
            )
        results['raw'] = raw
        if 'free' in args.parts:
            print('\n   other free-mode settings, for information')
        runs = [
            ('full speed, unpinned', 0.0, None, 'none'),
            ('full speed, flood', 0.0, 0, None),
            *((f'x{r:g} real time', r, None, None) for r in args.rates),
        ]
        for label, rate, window, affinity in runs if 'free' in args.parts else ():
            free[label] = free_run(label, rate, window, affinity)
        results['free'] = free

        if 'latency' in args.parts:
            lm = latency(work, design, args.latency_cpis, L)
            results['latency_ms'] = lm

        if 'viz' in args.parts:
            results['viz'] = viz_part(free_run, args.repeats)

        if 'transport' in args.parts:
            from maisac_ros.graph.build import GraphOptions, build_graph

            plan = {}  # per transport, the layout cpu_affinity: auto gives it
            for transport in ('pulse', 'cpi'):
                specs, _ = build_graph(GraphOptions(timing='free', detectors=['paper'], transport=transport))
                plan[transport] = {s.name: list(s.cpus) for s in specs if s.cpus}
            sc = config.scenario
            costs = (
                {op: {kind: raw[kind][f'{op}_cpu_us'] for kind in ('typed', 'bytes')} for op in ('publish', 'take')}
                if raw
                else None
            )
            results['transport'] = transport_part(free_run, args.repeats, args.realtime_s, L, sc.pri_s, plan, costs)

    if set(args.parts) != {'raw', 'free', 'latency', 'viz', 'transport'}:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f'\nwrote {args.json} (partial run: no targets)')
        return 0
    graph = free['full speed']['end_to_end']
    ratio = graph / raw['typed']['rate']
    typed_runs = [r['rate'] for r in raw['typed']['runs']]
    graph_runs = [r['end_to_end'] for r in free['full speed']['runs']]
    vz = results['viz']
    results['targets'] = {
        'viz_on_over_off': vz['ratio'],
        'viz_within_10pct': vz['ratio'] >= 0.9,
        'graph_over_raw_typed': ratio,
        'graph_over_raw_bytes': graph / raw['bytes']['rate'],
        'graph_full_speed_median': graph,
        'ratio_range': [min(graph_runs) / max(typed_runs), max(graph_runs) / min(typed_runs)],
        'graph_ge_50pct_raw': ratio >= 0.5,
        'latency_median_le_5ms': lm['median'] <= 5.0,
    }
    results['machine']['load_avg_end'] = os.getloadavg()
    tg = results['targets']
    print('\ntargets')
    lo, hi = tg['ratio_range']
    print(
        f'   graph >= 50 % of raw (free mode): median full speed {graph:.0f} pulses/s = {100 * ratio:.0f} % of '
        f'the median raw typed {raw["typed"]["rate"]:.0f} msg/s (single runs: {100 * lo:.0f}-{100 * hi:.0f} %; '
        f'{100 * tg["graph_over_raw_bytes"]:.0f} % of raw bytes) -> {"PASS" if tg["graph_ge_50pct_raw"] else "FAIL"}'
    )
    print(
        f'   CPI latency median <= 5 ms: {lm["median"]:.2f} ms -> {"PASS" if tg["latency_median_le_5ms"] else "FAIL"}'
    )
    print(
        f'   viz node on within 10 % of off: {100 * vz["ratio"]:.0f} % -> '
        + ('PASS' if tg['viz_within_10pct'] else 'FAIL')
    )
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=1))
    print(f'\nwrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
