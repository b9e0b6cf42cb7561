"""The graph's free-mode throughput of two checkouts, interleaved in one run (before/after a change).

Each checkout runs with its own venv (``<checkout>/.venv``: its own maisac_msgs, e.g. before and
after a .msg change) the full-speed free-mode graph run of `benchmarks/bench_graph.py` (fixed B1
design, ``--cpis`` CPIs, flow control and CPU pinning as configured), round after round,
alternating which goes first (``--transport cpi``: the CPI transport's runs); optionally the
lockstep CPI latency too. Prints each run with the CPU of all nodes per CPI (each node logs its
own at exit), the medians and the ratios after/before: on a shared machine the host's speed drifts by tens of per
cent within minutes, so only interleaved runs compare.

Run: .venv/bin/python benchmarks/bench_ab.py --before /path/to/other/checkout [--after .] [--rounds 5]
     [--transport cpi] [--cpis 1000] [--latency-cpis 0] [--json out/bench_ab.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: One measurement in a checkout's own interpreter: bench_graph's graph run, printed as JSON.
RUNNER = r"""
import json, os, sys, tempfile
from pathlib import Path
root, kind, n, transport = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
sys.path[:0] = [str(root / 'benchmarks'), str(root)]
import numpy as np
import bench_graph as bg
from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.graph.environment import ros_environment
from maisac_ros.storage.design_file import save_design
env = ros_environment()
os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR')})
config = load_config()
L = config.scenario.n_pulses
with tempfile.TemporaryDirectory(prefix='bench_ab_') as tmp:
    work = Path(tmp)
    design = work / 'design.npz'
    save_design(design, initial_design(config, 0.2, 42))
    try:
        # checkouts from before the transports know only the per-pulse one
        r = bg.graph_run(work, design, n, kind, 0.0, **({} if transport == 'pulse' else {'transport': transport}))
    except RuntimeError:
        for f in sorted(work.rglob('*.txt')) + sorted(work.rglob('*.log')):
            sys.stderr.write(f'--- {f.name}\n' + ''.join(f.read_text().splitlines(True)[-8:]))
        raise
    if kind == 'free':
        out = bg.throughput(r, L)
    else:
        lat = [(r['arrivals'][k]['received_monotonic'] - s['last_sent']) * 1e3
               for k, s in r['sends'].items() if k in r['arrivals']]
        out = {'latency_median_ms': float(np.median(lat)), 'latency_p95_ms': float(np.percentile(lat, 95)),
               'lost': r['lost']}
print('RESULT ' + json.dumps(out), flush=True)
"""


def measure(checkout: Path, kind: str, n: int, domain: int, transport: str = 'pulse', attempts: int = 2) -> dict:
    """One run in ``checkout``'s own venv; a failed run (a start-up race on a loaded machine) is
    said and run again, up to ``attempts`` times."""
    python = checkout / '.venv' / 'bin' / 'python'
    # this venv's ROS wheels put their libraries on LD_LIBRARY_PATH (and mark it done): the other
    # checkout's interpreter must find its own (its maisac_msgs typesupport differs)
    drop = ('AMENT_', 'PYTHONPATH', 'LD_LIBRARY_PATH', '_ROS_WHEELS_BOOTSTRAP')
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env['ROS_DOMAIN_ID'] = str(domain)
    for attempt in range(attempts):
        proc = subprocess.run(
            [str(python), '-c', RUNNER, str(checkout), kind, str(n), transport],
            env=env,
            cwd=str(checkout),
            capture_output=True,
            text=True,
            timeout=900,
        )
        line = next((x for x in proc.stdout.splitlines() if x.startswith('RESULT ')), None)
        if proc.returncode == 0 and line is not None:
            return json.loads(line[len('RESULT ') :])
        tail = proc.stderr.strip().splitlines()[-1:] or ['?']
        print(f'   {checkout.name}: {kind} run failed ({proc.returncode}: {tail[0]}); attempt {attempt + 1}')
    raise RuntimeError(f'{checkout}: {kind} run failed {attempts} times:\n{proc.stderr[-3000:]}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--before', required=True, type=Path, help='checkout measured as "before" (with its .venv)')
    ap.add_argument('--after', default=ROOT, type=Path, help='checkout measured as "after" (default: this one)')
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--cpis', type=int, default=1000, help='CPIs per free-mode run')
    ap.add_argument('--transport', choices=('pulse', 'cpi'), default='pulse', help="the graph runs' transport")
    ap.add_argument('--latency-cpis', type=int, default=0, help='also a lockstep latency run per round (0 = none)')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('MAISAC_BENCH_DOMAIN_ID', '97')))
    ap.add_argument('--json', default=str(ROOT / 'out' / 'bench_ab.json'))
    args = ap.parse_args()
    trees = {'before': args.before.resolve(), 'after': args.after.resolve()}
    print(
        f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; before {trees["before"]}, after '
        f'{trees["after"]}; {args.rounds} rounds, free mode full speed, {args.cpis} CPIs per run, '
        f'transport {args.transport}'
    )
    runs: dict[str, list[dict]] = {'before': [], 'after': []}
    latency: dict[str, list[dict]] = {'before': [], 'after': []}
    for i in range(args.rounds):
        order = ('before', 'after') if i % 2 == 0 else ('after', 'before')
        for label in order:
            t = measure(trees[label], 'free', args.cpis, args.domain, args.transport)
            runs[label].append(t)
            lost = sum(t['lost'].values())
            t['cpu_ms_per_cpi'] = 1e3 * sum(t['cpu_after_ready_s'].values()) / max(t['eve_complete_cpis'], 1)
            print(
                f'   round {i + 1} {label:<6} end to end {t["end_to_end"]:7.0f} pulses/s '
                f'({t["eve_complete_cpis"]}/{t["cpis_sent"]} CPIs complete at Eve, {lost} pulses lost); '
                f'CPU of all nodes {t["cpu_ms_per_cpi"]:.2f} ms per CPI',
                flush=True,
            )
            if args.latency_cpis:
                lm = measure(trees[label], 'lockstep', args.latency_cpis, args.domain)
                latency[label].append(lm)
                print(f'            lockstep CPI latency median {lm["latency_median_ms"]:.2f} ms', flush=True)
    med = {k: float(np.median([r['end_to_end'] for r in v])) for k, v in runs.items()}
    cpu = {k: float(np.median([r['cpu_ms_per_cpi'] for r in v])) for k, v in runs.items()}
    ratios = [a['end_to_end'] / b['end_to_end'] for a, b in zip(runs['after'], runs['before'], strict=True)]
    print(
        f'medians: before {med["before"]:.0f}, after {med["after"]:.0f} pulses/s; '
        f'after/before {med["after"] / med["before"]:.2f} '
        f'(round by round {", ".join(f"{r:.2f}" for r in ratios)}; median {np.median(ratios):.2f}); '
        f'CPU of all nodes per CPI: before {cpu["before"]:.2f} ms, after {cpu["after"]:.2f} ms '
        f'(after/before {cpu["after"] / cpu["before"]:.2f})'
    )
    result = {
        'runs': runs,
        'median': med,
        'cpu_ms_per_cpi': cpu,
        'ratio_of_medians': med['after'] / med['before'],
        'ratios': ratios,
    }
    if args.latency_cpis:
        lat = {k: float(np.median([r['latency_median_ms'] for r in v])) for k, v in latency.items()}
        print(
            f"lockstep CPI latency, medians of the runs' medians: before {lat['before']:.2f} ms, "
            f'after {lat["after"]:.2f} ms'
        )
        result['latency'] = {'runs': latency, 'median_ms': lat}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
