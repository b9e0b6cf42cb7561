"""Sweep throughput: tasks/s serially, on a local Dask cluster, and on an external scheduler + 2
workers (the venv's `dask scheduler` / `dask worker`, started here on 127.0.0.1), and the
overhead per task.

* long tasks (default 8, ~5 s each on this machine): proposed designs with one warm start and two
  AO iterations per stage; the grid is ``evaluation.seed = 1..N`` at one optimiser seed, so every
  task does the same design work (no tail from unequal tasks). The figure of merit is the
  parallel efficiency: (serial wall / min(workers, cores)) / wall, after the cluster is up.
  Target (issue 13): the Dask paths within 10 % of ideal core scaling, i.e. efficiency >= 0.90.
  The same tasks also run on 2 plain processes (``concurrent.futures.ProcessPoolExecutor``, no
  Dask): what two concurrent tasks get from this host's two cores, so that what the host costs
  (two CPU-bound processes run slower than one) and what Dask costs can be told apart.
* "local, Dask defaults": the local cluster with Dask's own worker settings, i.e. its statistical
  profiler on (`maisac_ros.studies.executor.WORKER_CONFIG` turns it off): what that costs.
* tiny tasks (default 200, a few ms each: benchmark-1 designs with one Monte-Carlo trial per
  point): wall per task, i.e. what the executor costs per task beyond the work.

Each run goes through the sweep's own path (`TaskRunner`, `run_task`, the per-task store), modes
interleaved for `--rounds` rounds; medians are printed, with the range. The machine is shared:
quote ratios from one run.
Run: .venv/bin/python benchmarks/bench_sweep.py [--tasks 8] [--tiny 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from maisac_ros.config import load_config
from maisac_ros.studies.executor import ExecutionSpec, SubprocessCluster, TaskRunner
from maisac_ros.studies.sweep import SCHEME_PRIORITY, GridAxis, SweepStore, plan_sweep, run_task

WORKERS = 2


def timed_run(spec: ExecutionSpec, plan, out: Path, worker_config: dict | None = None) -> dict:
    """Start-up, wall time of the tasks and the sum of the tasks' own seconds for one executor
    (``worker_config``: the local cluster's Dask settings, default the project's `WORKER_CONFIG`)."""
    store = SweepStore(out)
    t0 = time.perf_counter()
    with TaskRunner(spec, name=f'bench-{out.name}', worker_config=worker_config) as runner:
        t1 = time.perf_counter()
        work = cpu = 0.0
        by_key = {t.key: t for t in plan.tasks}
        for key, outcome in runner.run(
            run_task, [(t.key, t) for t in plan.tasks], priority=lambda t: SCHEME_PRIORITY[t.scheme]
        ):
            store.save(by_key[key], outcome)
            work += outcome.seconds
            cpu += outcome.cpu_seconds
        t2 = time.perf_counter()
    return {'startup': t1 - t0, 'wall': t2 - t1, 'work': work, 'cpu': cpu, 'n': len(plan.tasks)}


def _warm_up(_: int) -> int:
    return os.getpid()


def pool_run(plan, out: Path) -> dict:
    """`timed_run` on WORKERS plain processes (no Dask): the host's own 2-process baseline."""
    store = SweepStore(out)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(WORKERS, mp_context=multiprocessing.get_context('spawn')) as pool:
        list(pool.map(_warm_up, range(WORKERS)))  # the processes are up (as a cluster's start-up)
        t1 = time.perf_counter()
        work = cpu = 0.0
        for task, outcome in zip(plan.tasks, pool.map(run_task, plan.tasks), strict=True):
            store.save(task, outcome)
            work += outcome.seconds
            cpu += outcome.cpu_seconds
        t2 = time.perf_counter()
    return {'startup': t1 - t0, 'wall': t2 - t1, 'work': work, 'cpu': cpu, 'n': len(plan.tasks)}


def median_range(values) -> str:
    return f'{statistics.median(values):7.2f} [{min(values):.2f}-{max(values):.2f}]'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--tasks', type=int, default=8, help='long tasks per run (default 8)')
    parser.add_argument('--tiny', type=int, default=200, help='tiny tasks per run (default 200; 0 skips)')
    parser.add_argument('--rounds', type=int, default=3, help='interleaved rounds (default 3)')
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    long_cfg = load_config(
        overrides={'optimizer.random_starts': 1, 'optimizer.stage_iterations': {'mws': 2, 'hc': 2, 'edd': 2, 'bcp': 2}}
    )
    # one design repeated with different Monte-Carlo seeds: equal tasks, each a real design
    long_plan = plan_sweep(
        long_cfg,
        [GridAxis('rho', (0.5,)), GridAxis('evaluation.seed', tuple(range(1, args.tasks + 1)))],
        (42,),
        ('proposed',),
    )
    tiny_cfg = load_config(overrides={'evaluation.trials_per_point': 1})
    tiny_plan = (
        plan_sweep(
            tiny_cfg,
            [GridAxis('rho', (0.5,)), GridAxis('evaluation.seed', tuple(range(1, args.tiny + 1)))],
            (42,),
            ('b1',),
        )
        if args.tiny
        else None
    )
    print(
        f'{cores} cores, {WORKERS} workers per cluster; load average at start: '
        f'{" ".join(f"{x:.2f}" for x in os.getloadavg())}',
        flush=True,
    )
    results: dict[tuple[str, str], list[dict]] = {}
    with (
        tempfile.TemporaryDirectory(prefix='bench_sweep_') as tmp,
        SubprocessCluster(WORKERS, Path(tmp) / 'dask') as cluster,
    ):
        # (name, executor, local workers' Dask settings: None = the project's WORKER_CONFIG, {} = Dask's)
        modes = [
            ('serial', ExecutionSpec(workers=1), None),
            ('2 plain processes', None, None),
            ('local cluster', ExecutionSpec(workers=WORKERS), None),
            ('local, Dask defaults', ExecutionSpec(workers=WORKERS), {}),
            ('external + 2 workers', ExecutionSpec(scheduler=cluster.address), None),
        ]
        for r in range(args.rounds):
            for name, spec, worker_config in modes:
                for kind, plan in (('long', long_plan), ('tiny', tiny_plan)):
                    if plan is None:
                        continue
                    out = Path(tmp) / f'r{r}-{name.split()[0]}-{name.split()[-1]}-{kind}'
                    res = pool_run(plan, out) if spec is None else timed_run(spec, plan, out, worker_config)
                    results.setdefault((name, kind), []).append(res)
                    print(
                        f'  round {r + 1} {name:<22} {kind:<4} {res["n"]:4d} tasks  wall {res["wall"]:7.2f} s  '
                        f'start-up {res["startup"]:5.2f} s  task seconds {res["work"]:7.2f}',
                        flush=True,
                    )
    print(f'load average at the end: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')

    ideal_workers = min(WORKERS, cores)
    serial_wall = statistics.median(r['wall'] for r in results[('serial', 'long')])
    print(
        f'\nlong tasks ({args.tasks} proposed designs, ~{serial_wall / args.tasks:.1f} s each serially); '
        f'median [range] over {args.rounds} rounds'
    )
    print('  efficiency = (serial wall / workers) / wall: against ideal core scaling (other users of the cores count)')
    print("  busy = task seconds / (workers x wall): the workers' time inside tasks (1 - busy: the executor's cost)")
    print('  cpu = task CPU seconds / task seconds: the share of a core a task got (< 1: the host was busy)')
    print(
        f'{"executor":<22} {"wall s":>20} {"tasks/s":>8} {"speed-up":>9} {"efficiency":>11} {"busy":>6} '
        f'{"cpu":>5} {"start-up s":>11}'
    )
    for name, _, _ in modes:
        runs = results[(name, 'long')]
        walls = [r['wall'] for r in runs]
        wall = statistics.median(walls)
        workers = 1 if name == 'serial' else ideal_workers
        efficiency = (serial_wall / workers) / wall
        busy = statistics.median(r['work'] / (workers * r['wall']) for r in runs)
        cpu = statistics.median(r['cpu'] / r['work'] for r in runs)
        print(
            f'{name:<22} {median_range(walls):>20} {args.tasks / wall:8.3f} {serial_wall / wall:8.2f}x '
            f'{efficiency:10.2f} {busy:6.2f} {cpu:5.2f} {statistics.median(r["startup"] for r in runs):10.2f}'
        )
    plain_wall = statistics.median(r['wall'] for r in results[('2 plain processes', 'long')])
    for name, _, _ in modes[2:]:
        runs = results[(name, 'long')]
        wall = statistics.median(r['wall'] for r in runs)
        efficiency = (serial_wall / ideal_workers) / wall
        busy = statistics.median(r['work'] / (ideal_workers * r['wall']) for r in runs)
        print(
            f'target (within 10 % of ideal {ideal_workers}-core scaling), {name}: efficiency {efficiency:.2f} '
            f"{'met' if efficiency >= 0.9 else 'NOT met'}; executor cost {1 - busy:.1%} of the workers' time "
            f'{"(<= 10 %)" if busy >= 0.9 else "(> 10 %)"}; against {ideal_workers} plain processes on this '
            f'host: {plain_wall / wall:.2f} ({"within" if plain_wall / wall >= 0.9 else "NOT within"} 10 %)'
        )
    if tiny_plan is not None:
        print(f'\ntiny tasks ({args.tiny} benchmark-1 designs, 1 trial per point): overhead per task')
        print(f'{"executor":<22} {"wall per task ms":>18} {"own work ms":>12} {"overhead per task ms":>21}')
        for name, _, _ in modes:
            runs = results[(name, 'tiny')]
            per_task = statistics.median(r['wall'] / r['n'] for r in runs) * 1e3
            work = statistics.median(r['work'] / r['n'] for r in runs) * 1e3
            workers = 1 if name == 'serial' else ideal_workers
            # core time per task spent beyond the task itself: wall x workers / n - own work
            overhead = per_task * workers - work
            print(f'{name:<22} {per_task:18.2f} {work:12.2f} {overhead:21.2f}')


if __name__ == '__main__':
    main()
