"""Parameter sweeps: a grid of config overrides x seeds x schemes, one design + Monte Carlo per task.

A sweep is planned from a base `Config` and its axes:

* grid axes ``KEY=V1,V2,...``: any dotted key of the config (values parsed as YAML, so
  ``sensing.guard=[1,1],[2,2]`` is two values); the grid is their Cartesian product, the first
  axis varying slowest;
* the rho axis: ``rho=0.3,0.5`` (``optimizer.rho_list=...`` means the same: a rho list is the list
  of designs, so its values expand into points); without one, the config's ``optimizer.rho_list``;
* seeds: each is the optimiser's seed (the random initialisation); the Monte-Carlo stream stays
  ``evaluation.seed`` for every task - common random numbers, so two schemes or seeds differ by
  their designs, not by their noise draws (sweep ``evaluation.seed`` to vary the noise too);
* schemes: proposed | b1 | b2 | b3.

Each (point, rho, seed, scheme) is one task: `optimizer.optimize` then
`evaluation.monte_carlo`, a pure function of (task config, scheme, rho, seed). The task's config is
the base with the point's overrides and ``optimizer.rho_list = [rho]``; its `Config.sha256`, the
seed and the scheme are the task's key (``<sha256[:16]>-<scheme>-s<seed>``).

Files under the output directory:

* ``tasks/<key>.json``: the finished task (its result, wall and CPU time, worker, the fingerprint
  of the worker's host facts, `storage.host_facts`; the design file carries it too), written atomically
  when it finishes; ``designs/<key>.npz``: its design (docs/model.md §8 file). A task is done when both read
  back; a re-run computes only the others. Writing a key again replaces its files (the same result;
  the timing of the last run), so a task that ran twice still leaves one record.
* ``results.json`` (a list, one record per task of this sweep in plan order: scheme, seed, rho,
  each grid key as a column, config_sha256, every probability with its ``_se``, every scalar
  design metric, the design file) and ``results.csv`` (the same columns): rebuilt from ``tasks/``
  as tasks finish (at most once a second, and at the end). They hold no timing, so they are
  identical to the byte whether the sweep ran serially, on a local or on an external cluster.
* ``sweep.json``: the plan (axes, seeds, schemes, base config hash) and one entry per run (where
  it ran, tasks computed/reused, seconds, and ``hosts``: the host facts of every process that
  computed a task of that run, by fingerprint).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from maisac_ros.config import Config, with_overrides
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import SCHEMES, Design
from maisac_ros.optim.evaluator import single_threaded_blas
from maisac_ros.optim.optimizer import optimize
from maisac_ros.simulation.monte_carlo import PROBABILITY_KEYS, monte_carlo
from maisac_ros.storage.atomic import write_text_atomic
from maisac_ros.storage.design_file import load_design, save_design
from maisac_ros.storage.host_facts import host_facts, with_host
from maisac_ros.studies.executor import ExecutionSpec, TaskRunner
from maisac_ros.yamlio import load_yaml

__all__ = [
    'METRIC_KEYS',
    'PROBABILITY_KEYS',
    'RHO_KEY',
    'GridAxis',
    'SweepPlan',
    'SweepStore',
    'SweepSummary',
    'SweepTask',
    'TaskOutcome',
    'parse_grid',
    'parse_schemes',
    'parse_seeds',
    'plan_sweep',
    'prepare_out_dir',
    'run_sweep',
    'run_task',
    'task_result',
    'write_table',
]

RHO_KEY = 'rho'
RHO_ALIASES = (RHO_KEY, 'optimizer.rho_list')
# keys a grid may not sweep: the seed axis is --seeds (optimize takes the seed, not optimizer.seed)
NOT_GRID_KEYS = {'optimizer.seed': 'use --seeds (the optimiser seed is the seed axis)'}
# every scalar of the design's metrics (design.design_report) plus the worst DL SINR and the
# optimiser's evaluation count; per-grid-point and per-pulse arrays stay in the design file
METRIC_KEYS = (
    'sinr_bs_true',
    's_bs_true',
    'i_bs_true',
    'eta_bs',
    's_bs_off',
    'xi_bs',
    'pi_bs',
    'theta_bs',
    'psi_eve',
    'delta_dom',
    'delta_thr',
    'delta_pk',
    'true_crossing',
    'v_bs',
    'v_dl',
    'min_sinr_dl',
    'power',
    'feasible',
    'evaluations',
)
SCHEME_PRIORITY = {'proposed': 3, 'b2': 2, 'b3': 1, 'b1': 0}  # slow schemes first
TABLE_REFRESH_S = 1.0


# ----------------------------------------------------------------------------- parsing
def _split_top_level(text: str) -> list[str]:
    """Split at commas outside brackets, braces and quotes: '[1,1],[2,2]' -> ['[1,1]', '[2,2]']."""
    parts, depth, quote, start = [], 0, '', 0
    for i, ch in enumerate(text):
        if quote:
            quote = '' if ch == quote else quote
        elif ch in '\'"':
            quote = ch
        elif ch in '[{':
            depth += 1
        elif ch in ']}':
            depth -= 1
        elif ch == ',' and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


@dataclass(frozen=True)
class GridAxis:
    """One axis of the grid: a dotted config key (or 'rho') and its values (parsed YAML)."""

    key: str
    values: tuple


def _key_exists(raw: Mapping, key: str) -> bool:
    node: Any = raw
    for part in key.split('.'):
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True


def parse_grid(specs: Sequence[str], base: Config, option: str = '--grid') -> list[GridAxis]:
    """``['scenario.p_sen=0.1,0.2', 'rho=0.3,0.5']`` -> grid axes, each key checked against `base`.

    A value that the config refuses is caught later, by `plan_sweep`, which validates every
    point's config.
    """
    axes: list[GridAxis] = []
    for spec in specs:
        key, sep, values_text = spec.partition('=')
        key = key.strip()
        if not sep or not key or not values_text.strip():
            raise MaisacInputError(option, 'KEY=V1,V2,... with a dotted config key (or rho)', spec)
        if key in NOT_GRID_KEYS:
            raise MaisacInputError(f'{option} {key}', NOT_GRID_KEYS[key], spec)
        if key not in RHO_ALIASES and not _key_exists(base.raw, key):
            raise MaisacInputError(
                f'{option} {key}',
                'a dotted key of the config (e.g. scenario.p_sen, optimizer.stage_iterations.mws) or rho',
                'unknown key',
            )
        texts = _split_top_level(values_text)
        if any(not t for t in texts):
            raise MaisacInputError(f'{option} {key}', 'comma-separated values, none empty', values_text)
        try:
            values = tuple(load_yaml(t) for t in texts)
        except yaml.YAMLError as exc:
            raise MaisacInputError(
                f'{option} {key}', 'values in YAML syntax', f'{values_text}: {str(exc).splitlines()[0]}'
            ) from None
        if key in RHO_ALIASES:
            key = RHO_KEY
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and 0 < v <= 100):
                    raise MaisacInputError(f'{option} rho', 'area ratios A_r / A_t in (0, 100]', v)
            values = tuple(float(v) for v in values)
        if any(a.key == key for a in axes):
            raise MaisacInputError(f'{option} {key}', 'given once (one axis per key)', spec)
        axes.append(GridAxis(key, values))
    return axes


def parse_seeds(text: str, option: str = '--seeds') -> tuple[int, ...]:
    """'0-19' | '0,3,7' | '0-4,10-12' -> distinct non-negative seeds in the given order."""
    seeds: list[int] = []
    allowed = 'seeds A-B (A <= B) or A,B,... : distinct integers in [0, 2^63 - 1]'
    for part in text.split(','):
        part = part.strip()
        lo, dash, hi = part.partition('-')
        try:
            if dash:
                a, b = int(lo), int(hi)
                if a > b:
                    raise MaisacInputError(option, allowed, text)
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise MaisacInputError(option, allowed, text) from None
    if any(not 0 <= s <= 2**63 - 1 for s in seeds) or len(set(seeds)) != len(seeds):
        raise MaisacInputError(option, allowed, text)
    return tuple(seeds)


def parse_schemes(text: str, option: str = '--schemes') -> tuple[str, ...]:
    """'proposed,b1' -> ('proposed', 'b1'): distinct names out of design.SCHEMES."""
    schemes = tuple(s.strip() for s in text.split(','))
    if any(s not in SCHEMES for s in schemes) or len(set(schemes)) != len(schemes):
        raise MaisacInputError(option, 'distinct schemes out of ' + ','.join(SCHEMES), text)
    return schemes


# ----------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class SweepTask:
    """One design + Monte Carlo: everything it computes from is here."""

    config: Config  # the base with the point's overrides, optimizer.rho_list = [rho]
    scheme: str
    rho: float
    seed: int
    overrides: tuple[tuple[str, Any], ...]  # the point's grid values (rho excluded), for the table

    @property
    def world_sha256(self) -> str | None:
        """The world's hash when it is not the paper's (grid Eve, no impairment): a task's Monte
        Carlo depends on it, its design does not (docs/model.md §11)."""
        w = self.config.world
        return None if w.ideal and w.eve_positions.kind == 'grid' else self.config.world_sha256

    @property
    def key(self) -> str:
        world = self.world_sha256
        return f'{self.config.sha256[:16]}-{self.scheme}-s{self.seed}' + (f'-w{world[:8]}' if world else '')


@dataclass(frozen=True)
class SweepPlan:
    axes: tuple[GridAxis, ...]  # the rho axis included
    seeds: tuple[int, ...]
    schemes: tuple[str, ...]
    tasks: tuple[SweepTask, ...]  # plan order: points (first axis slowest), seeds, schemes
    base_sha256: str

    @property
    def override_keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.axes if a.key != RHO_KEY)

    @property
    def columns(self) -> tuple[str, ...]:
        return (
            'scheme',
            'seed',
            RHO_KEY,
            *self.override_keys,
            'config_sha256',
            *PROBABILITY_KEYS,
            *METRIC_KEYS,
            'design',
        )

    def manifest(self) -> dict:
        return {
            'axes': {a.key: list(a.values) for a in self.axes},
            'seeds': list(self.seeds),
            'schemes': list(self.schemes),
            'base_config_sha256': self.base_sha256,
            'tasks': len(self.tasks),
        }


def _point_config(base: Config, overrides: dict, rho: float, option: str) -> Config:
    try:
        return with_overrides(base, {**overrides, 'optimizer.rho_list': [rho]})
    except MaisacInputError as err:
        point = ', '.join(f'{k}={v!r}' for k, v in overrides.items())
        culprit = [k for k in overrides if err.field == k or err.field.startswith(k + '.')]
        if culprit:
            raise MaisacInputError(f'{option} {err.field}', err.allowed, err.got) from None
        raise MaisacInputError(
            f'{option} point ({point or "no overrides"}, rho={rho:g}) -> {err.field}', err.allowed, err.got
        ) from None


def plan_sweep(
    base: Config, axes: Sequence[GridAxis], seeds: Sequence[int], schemes: Sequence[str], option: str = '--grid'
) -> SweepPlan:
    """Every task of the sweep, each grid point's config validated (before any cluster starts).

    Without a rho axis, the config's ``optimizer.rho_list`` is the last (fastest) grid axis.
    Two grid values that make the same config (0.2 and 0.20) are refused: they would be one task.
    """
    axes = list(axes)
    if not any(a.key == RHO_KEY for a in axes):
        axes.append(GridAxis(RHO_KEY, tuple(base.optimizer.rho_list)))
    tasks: list[SweepTask] = []
    seen: dict[str, tuple] = {}
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip((a.key for a in axes), combo, strict=True))
        rho = values.pop(RHO_KEY)
        config = _point_config(base, values, rho, option)
        point = tuple(values.items())
        identity = f'{config.sha256}/{config.world_sha256}'  # a world changes the Monte Carlo, not the design
        if identity in seen:
            raise MaisacInputError(
                option,
                'values that make distinct configs',
                f'{dict(seen[identity])} and {dict(point)} (rho={rho:g}) are the same config',
            )
        seen[identity] = point
        for seed in seeds:
            for scheme in schemes:
                tasks.append(SweepTask(config, scheme, float(rho), int(seed), point))
    return SweepPlan(tuple(axes), tuple(seeds), tuple(schemes), tuple(tasks), base.sha256)


# ----------------------------------------------------------------------------- one task
@dataclass(frozen=True)
class TaskOutcome:
    key: str
    result: dict  # deterministic: PROBABILITY_KEYS + METRIC_KEYS
    design: Design
    seconds: float  # wall time of the task
    cpu_seconds: float  # CPU time of its process meanwhile (less than `seconds` on a busy host)
    worker: str  # host:pid that computed it
    host: dict = field(default_factory=dict)  # its host facts (storage.host_facts)


def task_result(design: Design, probabilities: Mapping[str, float]) -> dict:
    """The table fields of a finished task: Monte-Carlo probabilities and scalar design metrics."""
    m = design.metrics
    out = {k: probabilities[k] for k in PROBABILITY_KEYS}
    for k in METRIC_KEYS:
        if k == 'min_sinr_dl':
            out[k] = float(np.min(m['sinr_dl']))
        elif k == 'evaluations':
            out[k] = int(m.get('evaluations', 0))  # b1 is not optimised
        elif k == 'feasible':
            out[k] = bool(m[k])
        else:
            out[k] = float(m[k])
    return out


def run_task(task: SweepTask) -> TaskOutcome:
    """Design (`optimize`) and Monte Carlo (`monte_carlo`) of one task: a pure function of `task`.

    BLAS runs single-threaded here whatever the process (the main one or a Dask worker), so a
    task computes the same floating-point operations in the same order everywhere.
    """
    started, cpu_started = time.perf_counter(), time.process_time()
    with single_threaded_blas():
        design = optimize(task.config, task.scheme, task.rho, task.seed)
        probabilities = monte_carlo(design, task.config).probabilities()
        facts = host_facts()  # with the thread counts the task ran with
    return TaskOutcome(
        task.key,
        task_result(design, probabilities),
        with_host(design, facts),
        time.perf_counter() - started,
        time.process_time() - cpu_started,
        f'{socket.gethostname()}:{os.getpid()}',
        facts,
    )


# ----------------------------------------------------------------------------- files
# Every file is written with storage.atomic.write_text_atomic: a temporary name of this process,
# so two sweeps writing one directory never mix their bytes.


def prepare_out_dir(out: str | Path, option: str = '--out') -> Path:
    """Create the output directory (parents too) and prove it writable, or raise naming `option`."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f'.write-probe-{os.getpid()}'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        raise MaisacInputError(
            option, 'a directory that can be created and written', f'{out}: {exc.strerror or exc}'
        ) from None
    return path


class SweepStore:
    """``tasks/<key>.json`` and ``designs/<key>.npz`` under a sweep directory: one entry per task key."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.tasks_dir = self.out / 'tasks'
        self.designs_dir = self.out / 'designs'

    def record_path(self, key: str) -> Path:
        return self.tasks_dir / f'{key}.json'

    def design_path(self, key: str) -> Path:
        return self.designs_dir / f'{key}.npz'

    def load(self, task: SweepTask) -> dict | None:
        """The stored result of `task`, or None if it is missing, unreadable or of another task."""
        try:
            stored = json.loads(self.record_path(task.key).read_text())
        except (OSError, ValueError):
            return None
        same = (
            isinstance(stored, dict)
            and stored.get('config_sha256') == task.config.sha256
            and stored.get('world_sha256') == task.world_sha256
            and stored.get('scheme') == task.scheme
            and stored.get('seed') == task.seed
            and isinstance(stored.get('result'), dict)
            and set(stored['result']) == set(PROBABILITY_KEYS + METRIC_KEYS)
        )
        if not same:
            return None
        try:
            design = load_design(self.design_path(task.key), task.config)
        except MaisacInputError:
            return None
        if design.config_sha256 != task.config.sha256 or design.seed != task.seed or design.scheme != task.scheme:
            return None
        return stored

    def save(self, task: SweepTask, outcome: TaskOutcome) -> dict:
        """Write the design, then the record (so a record never points to a missing design)."""
        self.tasks_dir.mkdir(parents=True, exist_ok=True)
        save_design(self.design_path(task.key), outcome.design)
        stored = {
            'key': task.key,
            'config_sha256': task.config.sha256,
            **({'world_sha256': task.world_sha256} if task.world_sha256 else {}),
            'scheme': task.scheme,
            'seed': task.seed,
            'rho': task.rho,
            'result': outcome.result,
            'seconds': round(outcome.seconds, 3),
            'cpu_seconds': round(outcome.cpu_seconds, 3),
            'worker': outcome.worker,
            'host': outcome.host.get('fingerprint', ''),
        }
        write_text_atomic(self.record_path(task.key), json.dumps(stored, indent=1))
        return stored


def task_label(task: SweepTask) -> str:
    """The task as the progress line shows it: scheme, rho, seed and the grid point's values."""
    point = ''.join(f' {k}={v!r}' if isinstance(v, str) else f' {k}={v:g}' if isinstance(v, float) else f' {k}={v}'
                    for k, v in task.overrides)  # fmt: skip
    return f'{task.scheme} rho={task.rho:g} seed={task.seed}{point}'


def infeasible_note(task: SweepTask, design: Design) -> str:
    """One line for a task whose design breaks a constraint (its row has ``feasible: false``)."""
    broken = [text for items in design.metrics.get('violations', {}).values() for text in items]
    shown = '; '.join(broken[:3]) + (f' (and {len(broken) - 3} more)' if len(broken) > 3 else '')
    return f'infeasible design ({task_label(task)}): {shown or "a constraint is broken"}; its row has feasible=False'


def table_row(plan: SweepPlan, task: SweepTask, result: Mapping[str, Any], out: Path) -> dict:
    row = {
        'scheme': task.scheme,
        'seed': task.seed,
        RHO_KEY: task.rho,
        **dict(task.overrides),
        'config_sha256': task.config.sha256,
        **{k: result[k] for k in PROBABILITY_KEYS + METRIC_KEYS},
        'design': str(SweepStore(out).design_path(task.key).relative_to(out)),
    }
    return {c: row[c] for c in plan.columns}


def _csv_cell(value: Any) -> str:
    if isinstance(value, (list, dict)):
        return json.dumps(value, separators=(',', ':'))
    return repr(value) if isinstance(value, float) else str(value)


def write_table(out: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """``results.json`` and ``results.csv`` (floats at full precision: repr round-trips), atomically."""
    write_text_atomic(out / 'results.json', json.dumps(list(rows), indent=1) + '\n')
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_cell(row[c]) for c in columns])
    write_text_atomic(out / 'results.csv', buf.getvalue())


# ----------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepSummary:
    rows: list[dict]  # results.json
    computed: int
    reused: int
    seconds: float
    executor: str


def run_sweep(
    plan: SweepPlan,
    out: str | Path,
    spec: ExecutionSpec,
    quiet: bool = False,
    extra_manifest: Mapping[str, Any] | None = None,
    on_outcome: Callable[[SweepTask, TaskOutcome], None] | None = None,
) -> SweepSummary:
    """Run the tasks of `plan` that `out` does not hold yet; write each as it finishes; the table.

    Parameters
    ----------
    plan : SweepPlan          from `plan_sweep`
    out : path                the sweep directory (created)
    spec : ExecutionSpec      serial, local cluster or external scheduler
    quiet : bool              no progress bar
    extra_manifest : mapping  more to note in sweep.json (e.g. the command's --set overrides)
    on_outcome : callable     called after each task is stored (tests use it to interfere)
    """
    out = prepare_out_dir(out)
    store = SweepStore(out)
    started = time.perf_counter()
    started_at = datetime.now(UTC).isoformat(timespec='seconds')
    results: dict[str, dict] = {}
    for task in plan.tasks:
        stored = store.load(task)
        if stored is not None:
            results[task.key] = stored['result']
    reused = len(results)
    todo = [t for t in plan.tasks if t.key not in results]
    by_key = {t.key: t for t in plan.tasks}
    manifest_path = out / 'sweep.json'
    try:
        previous_runs = json.loads(manifest_path.read_text()).get('runs', [])
    except (OSError, ValueError, AttributeError):
        previous_runs = []

    def rows() -> list[dict]:
        return [table_row(plan, t, results[t.key], out) for t in plan.tasks if t.key in results]

    last_table = 0.0
    computed = 0
    hosts: dict[str, dict] = {}  # fingerprint -> facts of the processes that computed this run's tasks
    with ExitStack() as stack:
        # connect (or start the local cluster) first: an unreachable scheduler leaves no files
        runner = stack.enter_context(TaskRunner(spec.for_tasks(len(todo)), name='maisac-sweep')) if todo else None
        executor = runner.description if runner is not None else 'nothing to run'
        bar = stack.enter_context(
            tqdm(total=len(plan.tasks), initial=reused, desc=f'sweep [{executor}]', unit='task', disable=quiet)
        )
        try:
            for key, outcome in (
                runner.run(run_task, [(t.key, t) for t in todo], priority=lambda t: SCHEME_PRIORITY[t.scheme])
                if runner
                else ()
            ):
                task = by_key[key]
                store.save(task, outcome)
                if outcome.host:
                    hosts[outcome.host['fingerprint']] = outcome.host
                results[key] = outcome.result
                computed += 1
                if on_outcome is not None:
                    on_outcome(task, outcome)
                bar.set_postfix_str(f'{task_label(task)} {outcome.seconds:.1f}s')
                if not outcome.result['feasible']:
                    warn_line = f'maisac sweep: warning: {infeasible_note(task, outcome.design)}'
                    if quiet:
                        print(warn_line, file=sys.stderr)
                    else:
                        bar.write(warn_line, file=sys.stderr)
                bar.update(1)
                if time.perf_counter() - last_table >= TABLE_REFRESH_S:
                    write_table(out, plan.columns, rows())
                    last_table = time.perf_counter()
        finally:
            # also after an interrupt or a failed task: the table holds every finished task
            table = rows()
            write_table(out, plan.columns, table)
            seconds = time.perf_counter() - started
            run = {
                'started': started_at,
                'executor': executor,
                'computed': computed,
                'reused': reused,
                'seconds': round(seconds, 2),
                'hosts': hosts,
            }
            manifest = {
                **plan.manifest(),
                **(dict(extra_manifest) if extra_manifest else {}),
                'runs': previous_runs + [run],
            }
            write_text_atomic(manifest_path, json.dumps(manifest, indent=1, default=str))
    return SweepSummary(table, computed, reused, seconds, executor)
