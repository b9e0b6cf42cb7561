"""`maisac robustness`: how far the deception holds when the world is not the design's model.

For each impairment (`studies.impairments`) and each of its strengths, every design (scheme x
optimiser seed, one rho) is evaluated in that world: Eve's and the BS's Monte Carlo
(`simulation.monte_carlo`) and the DL users' true SINR (`studies.world_dl_sinr`). Then, per
impairment, a figure of Eve's P(dummy), P(true), the BS's P_D and the min SINR_DL against the
strength (mean +- se over trials and seeds, `studies.seed_mean`) and its break points
(`studies.breakpoints`): where the proposed design's P(dummy) falls below 0.5, where its P(true)
rises above benchmark 1's, where its P_D falls below 0.5.

Two stages, both on the sweep's executor (`studies.executor`: serial, local or external Dask)
and both resumable:

1. the designs - a `studies.sweep` of (scheme, seed) at the rho, in the ideal world, under
   ``OUT/designs/`` (its key ``<config sha256[:16]>-<scheme>-s<seed>``; its results.json is each
   design's evaluation in the ideal world with the config's Monte Carlo). A design does not
   depend on the world (docs/model.md §11), so each is made once and shared by every world;
2. the worlds - one evaluation (a *cell*) per (design, world), written to
   ``OUT/worlds/<design key>-w<world sha256[:16]>-n<trials>-e<MC seed>.json`` as it finishes. A task
   is one design and the worlds of one impairment; a re-run evaluates only the cells not on disk.
   The ideal world (every impairment's first point) is one cell per design, shared.

The Monte Carlo of optimiser seed s uses the stream ``evaluation.seed + s`` for every scheme and
world of that seed: common random numbers across strengths (smooth curves, differences between
strengths are not noise) and across schemes (the proposed-vs-b1 comparison is paired), independent
between seeds (so the spread over seeds counts the trials' noise too). A cell is reproduced by
``maisac --set evaluation.seed=<2026 + s> --set world.KEY=V evaluate DESIGN --trials N``.

Outputs (OUT): ``robustness.json`` (the study, the summary, the break points, every cell, the runs),
``robustness.csv`` (the summary: mean and se over seeds per impairment, strength and scheme),
``cells.csv`` (one row per cell), ``breakpoints.md`` (the README's table) and
``robustness_<impairment>.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from maisac_ros.config import Config, load_config, with_overrides
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import Design
from maisac_ros.model.world import eve_points
from maisac_ros.optim.evaluator import single_threaded_blas
from maisac_ros.simulation.monte_carlo import PROBABILITY_KEYS, monte_carlo
from maisac_ros.storage.atomic import write_text_atomic
from maisac_ros.storage.design_file import load_design
from maisac_ros.storage.host_facts import host_facts
from maisac_ros.studies.breakpoints import BreakPoint, break_point
from maisac_ros.studies.executor import ExecutionSpec, TaskRunner
from maisac_ros.studies.impairments import Impairment, world_config
from maisac_ros.studies.seed_mean import mean_and_se
from maisac_ros.studies.sweep import RHO_KEY, GridAxis, SweepPlan, SweepStore, SweepTask, plan_sweep, run_sweep
from maisac_ros.studies.world_dl_sinr import world_dl_sinr

__all__ = [
    'BREAK_POINTS',
    'CELL_RESULT_KEYS',
    'SUMMARY_KEYS',
    'RobustnessPlan',
    'WorldCell',
    'WorldTask',
    'evaluate_cell',
    'plan_robustness',
    'run_robustness',
    'run_world_task',
]

DEFAULT_SEEDS = tuple(range(42, 52))
DEFAULT_SCHEMES = ('proposed', 'b1', 'b2', 'b3')
DEFAULT_RHO = 0.5
DEFAULT_TRIALS = 50
DL_KEYS = ('min_sinr_dl', 'min_sinr_dl_se', 'p_dl_met', 'p_dl_met_se')
#: What a cell's record holds: the Monte Carlo's probabilities and the world's DL SINR.
CELL_RESULT_KEYS = (*PROBABILITY_KEYS, *DL_KEYS)
#: The quantities of the summary (mean and se over seeds); each has a trial se ``<key>_se``.
SUMMARY_KEYS = (
    'p_eve_dummy',
    'p_eve_true',
    'p_eve_other',
    'p_eve_none',
    'p_bs_detect',
    'p_bs_strongest_true',
    'min_sinr_dl',
    'p_dl_met',
)
#: The break points: name -> (the curve, level, direction, text).
BREAK_POINTS = {
    'p_dummy_below_half': ('p_eve_dummy', 0.5, 'below', 'proposed Eve P(dummy) < 0.5'),
    'p_true_above_b1': ('p_eve_true - b1', 0.0, 'above', "proposed Eve P(true) > b1's"),
    'p_d_below_half': ('p_bs_detect', 0.5, 'below', 'proposed BS P_D < 0.5'),
}
SCHEME_STYLE = {
    'proposed': {'marker': 'o', 'color': 'C0', 'label': 'Proposed'},
    'b1': {'marker': 's', 'color': 'C1', 'label': 'Benchmark 1'},
    'b2': {'marker': '^', 'color': 'C2', 'label': 'Benchmark 2'},
    'b3': {'marker': 'v', 'color': 'C3', 'label': 'Benchmark 3'},
}


def mc_seed(config: Config, seed: int) -> int:
    """The Monte-Carlo stream of optimiser seed `seed`: ``evaluation.seed + seed``."""
    return int(config.evaluation.seed) + int(seed)


_IDEAL_WORLD: dict = {}


def ideal_world_overrides() -> dict:
    """The shipped config's ``world:`` section (the paper's ideal world) as overrides."""
    if not _IDEAL_WORLD:
        _IDEAL_WORLD.update(load_config().raw['world'])
    return {'world': json.loads(json.dumps(_IDEAL_WORLD))}


# ----------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class WorldCell:
    """One design in one world of one impairment's strength."""

    impairment: str
    strength: float
    design: SweepTask  # the design's task of stage 1 (its key, config, scheme, rho, seed)
    config: Config  # the design's config with the world of this strength
    trials: int  # Monte-Carlo trials per Eve point
    mc_seed: int

    @property
    def key(self) -> str:
        return f'{self.design.key}-w{self.config.world_sha256[:16]}-n{self.trials}-e{self.mc_seed}'


@dataclass(frozen=True)
class WorldTask:
    """What a worker evaluates: one design in the worlds of one impairment (the cells not on disk)."""

    label: str
    design: Design
    cells: tuple[tuple[str, Config], ...]  # (cell key, world config)
    trials: int
    mc_seed: int


@dataclass(frozen=True)
class RobustnessPlan:
    impairments: tuple[Impairment, ...]
    strengths: dict[str, tuple[float, ...]]  # per impairment, ascending
    schemes: tuple[str, ...]
    seeds: tuple[int, ...]
    rho: float
    trials: int
    base: Config  # the user's config (its world is the background every impairment is laid over)
    designs: SweepPlan  # stage 1
    cells: tuple[WorldCell, ...]  # plan order: impairment, strength, scheme, seed

    def manifest(self) -> dict:
        return {
            'impairments': [
                {
                    'name': imp.name,
                    'world_key': imp.world_key,
                    'label': imp.label,
                    'unit': imp.unit,
                    'display_unit': imp.display_unit or imp.unit,
                    'display_scale': imp.scale,
                    'categorical': imp.categorical,
                    'ideal': imp.ideal,
                    'strengths': list(self.strengths[imp.name]),
                    'meaning': imp.meaning,
                }
                for imp in self.impairments
            ],
            'schemes': list(self.schemes),
            'seeds': list(self.seeds),
            'rho': self.rho,
            'trials_per_point': self.trials,
            'mc_seed': 'evaluation.seed + seed',
            'evaluation_seed': self.base.evaluation.seed,
            'base_config_sha256': self.base.sha256,
            'background_world': self.base.world.describe(),
            'cells': len(self.cells),
            'evaluations': len({c.key for c in self.cells}),
        }


def plan_robustness(
    base: Config,
    impairments: Sequence[Impairment],
    strengths: Mapping[str, Sequence[float]],
    schemes: Sequence[str],
    seeds: Sequence[int],
    rho: float,
    trials: int,
) -> RobustnessPlan:
    """Every design and cell of the study, every world's config validated (before any work).

    strengths : per impairment name its strengths (`impairments.strengths_of`); base's world is
    the background each impairment's key is set in (the paper's ideal world by default).
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise MaisacInputError('--trials', 'an integer >= 1', trials)
    if not (isinstance(rho, (int, float)) and math.isfinite(rho) and 0 < rho <= 100):
        raise MaisacInputError('--rho', 'an area ratio A_r / A_t in (0, 100]', rho)
    design_base = with_overrides(base, ideal_world_overrides())
    designs = plan_sweep(design_base, [GridAxis(RHO_KEY, (float(rho),))], seeds, schemes, option='--rho')
    at_rho = with_overrides(base, {'optimizer.rho_list': [float(rho)]})
    worlds = {(imp.name, s): world_config(at_rho, imp, s) for imp in impairments for s in strengths[imp.name]}
    by_design = {(t.scheme, t.seed): t for t in designs.tasks}
    cells = tuple(
        WorldCell(imp.name, float(s), by_design[(scheme, seed)], worlds[(imp.name, s)], trials, mc_seed(base, seed))
        for imp in impairments
        for s in strengths[imp.name]
        for scheme in schemes
        for seed in seeds
    )
    for cell in cells[:1]:  # the world configs share the designs' hash (the world is not hashed)
        assert cell.config.sha256 == cell.design.config.sha256
    return RobustnessPlan(
        tuple(impairments),
        {imp.name: tuple(float(s) for s in strengths[imp.name]) for imp in impairments},
        tuple(schemes),
        tuple(seeds),
        float(rho),
        trials,
        base,
        designs,
        cells,
    )


# ----------------------------------------------------------------------------- one cell
def evaluate_cell(design: Design, config: Config, trials: int, seed: int) -> dict:
    """A design in a world: the Monte Carlo's probabilities, the world's DL SINR, the world's
    position violations (`model.world.count_violations`; None when no antenna moves)."""
    mc = monte_carlo(design, config, trials_per_point=trials, seed=seed)
    dl = world_dl_sinr(design, config, trials, seed).summary()
    return {**mc.probabilities(), **dl, 'world_violations': mc.world_violations}


@dataclass(frozen=True)
class CellOutcome:
    key: str
    result: dict
    seconds: float
    cpu_seconds: float


@dataclass(frozen=True)
class TaskOutcome:
    cells: tuple[CellOutcome, ...]
    worker: str
    host: dict


def run_world_task(task: WorldTask) -> TaskOutcome:
    """Evaluate the cells of one task (BLAS single-threaded, as a sweep task)."""
    out = []
    with single_threaded_blas():
        for key, config in task.cells:
            started, cpu = time.perf_counter(), time.process_time()
            result = evaluate_cell(task.design, config, task.trials, task.mc_seed)
            out.append(CellOutcome(key, result, time.perf_counter() - started, time.process_time() - cpu))
        facts = host_facts()
    return TaskOutcome(tuple(out), f'{socket.gethostname()}:{os.getpid()}', facts)


class CellStore:
    """``worlds/<cell key>.json`` under the study's directory."""

    def __init__(self, out: Path):
        self.dir = Path(out) / 'worlds'

    def path(self, key: str) -> Path:
        return self.dir / f'{key}.json'

    def load(self, cell: WorldCell) -> dict | None:
        """The stored result of `cell`, or None if missing, unreadable or of another cell."""
        try:
            stored = json.loads(self.path(cell.key).read_text())
        except (OSError, ValueError):
            return None
        same = (
            isinstance(stored, dict)
            and stored.get('design_key') == cell.design.key
            and stored.get('config_sha256') == cell.config.sha256
            and stored.get('world_sha256') == cell.config.world_sha256
            and stored.get('trials_per_point') == cell.trials
            and stored.get('mc_seed') == cell.mc_seed
            and isinstance(stored.get('result'), dict)
            and set(CELL_RESULT_KEYS) <= set(stored['result'])
        )
        return stored['result'] if same else None

    def save(self, cell: WorldCell, outcome: CellOutcome, worker: str, host: str) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        record = {
            'key': cell.key,
            'design_key': cell.design.key,
            'config_sha256': cell.config.sha256,
            'world_sha256': cell.config.world_sha256,
            'world': cell.config.world.to_json(),
            'scheme': cell.design.scheme,
            'seed': cell.design.seed,
            'rho': cell.design.rho,
            'trials_per_point': cell.trials,
            'mc_seed': cell.mc_seed,
            'result': outcome.result,
            'seconds': round(outcome.seconds, 3),
            'cpu_seconds': round(outcome.cpu_seconds, 3),
            'worker': worker,
            'host': host,
        }
        write_text_atomic(self.path(cell.key), json.dumps(record, indent=1))


# ----------------------------------------------------------------------------- the run
def _world_tasks(plan: RobustnessPlan, todo: Mapping[str, WorldCell], designs: Mapping[str, Design]) -> list[WorldTask]:
    """The cells to compute grouped by (design, impairment), each cell once (the shared ideal world
    goes with the first impairment that has it)."""
    groups: dict[tuple[str, str], list[WorldCell]] = {}
    taken: set[str] = set()
    for cell in plan.cells:
        if cell.key in todo and cell.key not in taken:
            taken.add(cell.key)
            groups.setdefault((cell.design.key, cell.impairment), []).append(cell)
    tasks = []
    for (_, impairment), cells in groups.items():
        d = cells[0].design
        tasks.append(
            WorldTask(
                f'{d.scheme} seed={d.seed} {impairment} ({len(cells)} world{"s" if len(cells) != 1 else ""})',
                designs[d.key],
                tuple((c.key, c.config) for c in cells),
                cells[0].trials,
                cells[0].mc_seed,
            )
        )
    return tasks


def _priority(task: WorldTask) -> int:
    """Slow tasks first: worlds that move the antennas draw and synthesise per trial and pulse."""
    return len(task.cells) * (4 if task.cells[0][1].world.moves_antennas else 1)


@dataclass(frozen=True)
class RobustnessSummary:
    study: dict  # robustness.json
    designs_computed: int
    designs_reused: int
    cells_computed: int
    cells_reused: int
    seconds: float
    executor: str


def run_robustness(
    plan: RobustnessPlan,
    out: str | Path,
    spec: ExecutionSpec,
    quiet: bool = False,
    extra_manifest: Mapping[str, Any] | None = None,
    on_task: Callable[[WorldTask, TaskOutcome], None] | None = None,
) -> RobustnessSummary:
    """Stage 1 (designs) and stage 2 (worlds) of `plan` into `out`, then the outputs.

    on_task : called after each world task's cells are stored (tests use it to interrupt).
    """
    out = Path(out)
    started = time.perf_counter()
    started_at = datetime.now(UTC).isoformat(timespec='seconds')
    design_summary = run_sweep(plan.designs, out / 'designs', spec, quiet=quiet)
    design_store = SweepStore(out / 'designs')
    designs = {t.key: load_design(design_store.design_path(t.key), t.config) for t in plan.designs.tasks}
    design_rows = {(r['scheme'], r['seed']): r for r in design_summary.rows}
    design_seconds = time.perf_counter() - started

    store = CellStore(out)
    results: dict[str, dict] = {}
    for cell in plan.cells:
        if cell.key not in results:
            stored = store.load(cell)
            if stored is not None:
                results[cell.key] = stored
    reused = len(results)
    todo = {c.key: c for c in plan.cells if c.key not in results}
    tasks = _world_tasks(plan, todo, designs)
    by_key = {c.key: c for c in plan.cells}
    computed, cpu_seconds, hosts = 0, 0.0, {}
    with ExitStack() as stack:
        runner = (
            stack.enter_context(TaskRunner(spec.for_tasks(len(tasks)), name='maisac-robustness')) if tasks else None
        )
        executor = runner.description if runner is not None else 'nothing to run'
        bar = stack.enter_context(
            tqdm(total=len(todo), desc=f'worlds [{executor}]', unit='cell', disable=quiet or not tasks)
        )
        for index, outcome in (
            runner.run(run_world_task, [(f'{i}', t) for i, t in enumerate(tasks)], priority=_priority) if runner else ()
        ):
            fingerprint = outcome.host.get('fingerprint', '')
            hosts[fingerprint] = outcome.host
            for cell_outcome in outcome.cells:
                store.save(by_key[cell_outcome.key], cell_outcome, outcome.worker, fingerprint)
                results[cell_outcome.key] = cell_outcome.result
                computed += 1
                cpu_seconds += cell_outcome.cpu_seconds
            bar.update(len(outcome.cells))
            if on_task is not None:
                on_task(tasks[int(index)], outcome)
    seconds = time.perf_counter() - started
    rows = cell_rows(plan, results, design_rows)
    summary = summarise(plan, rows)
    points = break_points(plan, rows)
    try:
        previous = json.loads((out / 'robustness.json').read_text()).get('runs', [])
    except (OSError, ValueError, AttributeError):
        previous = []
    run = {
        'started': started_at,
        'executor': executor if tasks else design_summary.executor,
        'designs_computed': design_summary.computed,
        'designs_reused': design_summary.reused,
        'cells_computed': computed,
        'cells_reused': reused,
        'design_seconds': round(design_seconds, 2),
        'seconds': round(seconds, 2),
        'cell_cpu_seconds': round(cpu_seconds, 2),
        'hosts': hosts,
    }
    study = {
        **plan.manifest(),
        **(dict(extra_manifest) if extra_manifest else {}),
        'break_points': points,
        'summary': summary,
        'rows': rows,
        'runs': previous + [run],
    }
    write_outputs(out, plan, study)
    return RobustnessSummary(
        study,
        design_summary.computed,
        design_summary.reused,
        computed,
        reused,
        time.perf_counter() - started,
        executor,
    )


# ----------------------------------------------------------------------------- tables
CELL_COLUMNS = (
    'impairment',
    'strength',
    'scheme',
    'seed',
    RHO_KEY,
    'trials_per_point',
    'mc_seed',
    'world',
    'config_sha256',
    'world_sha256',
    *CELL_RESULT_KEYS,
    'world_violations',
    'design_psi_eve',
    'design_sinr_bs_true',
    'design_feasible',
    'design',
)


def cell_rows(plan: RobustnessPlan, results: Mapping[str, dict], design_rows: Mapping) -> list[dict]:
    """One row per cell in plan order (impairment, strength, scheme, seed): `CELL_COLUMNS`."""
    rows = []
    for cell in plan.cells:
        result = results[cell.key]
        d = design_rows[(cell.design.scheme, cell.design.seed)]
        row = {
            'impairment': cell.impairment,
            'strength': cell.strength,
            'scheme': cell.design.scheme,
            'seed': cell.design.seed,
            RHO_KEY: cell.design.rho,
            'trials_per_point': cell.trials,
            'mc_seed': cell.mc_seed,
            'world': cell.config.world.describe(),
            'config_sha256': cell.config.sha256,
            'world_sha256': cell.config.world_sha256,
            **{k: result[k] for k in CELL_RESULT_KEYS},
            'world_violations': result.get('world_violations'),
            'design_psi_eve': d['psi_eve'],
            'design_sinr_bs_true': d['sinr_bs_true'],
            'design_feasible': d['feasible'],
            'design': f'designs/{d["design"]}',
        }
        rows.append({c: row[c] for c in CELL_COLUMNS})
    return rows


def summarise(plan: RobustnessPlan, rows: Sequence[Mapping]) -> list[dict]:
    """Per (impairment, strength, scheme): each of `SUMMARY_KEYS` as mean, se (`seed_mean`), min,
    max over the seeds, in plan order."""
    groups: dict[tuple[str, float, str], list[Mapping]] = {}
    for r in rows:
        groups.setdefault((r['impairment'], r['strength'], r['scheme']), []).append(r)
    imps = {imp.name: imp for imp in plan.impairments}
    out = []
    for (name, strength, scheme), group in groups.items():
        rec: dict[str, Any] = {
            'impairment': name,
            'strength': strength,
            'strength_display': imps[name].display(strength),
            'scheme': scheme,
            'seeds': len(group),
        }
        for key in SUMMARY_KEYS:
            values = [g[key] for g in group]
            mean, se = mean_and_se(values, [g[key + '_se'] for g in group], independent=True)
            rec.update({key: mean, key + '_se': se, key + '_min': min(values), key + '_max': max(values)})
        out.append(rec)
    return out


def _curves(rows: Sequence[Mapping], impairment: str, scheme: str, key: str, strengths, seeds) -> np.ndarray:
    """(n_seeds, M) of a key over the strengths, per seed."""
    at = {(r['strength'], r['seed']): r[key] for r in rows if r['impairment'] == impairment and r['scheme'] == scheme}
    return np.array([[at[(s, seed)] for s in strengths] for seed in seeds], dtype=float)


def break_points(plan: RobustnessPlan, rows: Sequence[Mapping]) -> dict[str, dict]:
    """Per impairment, each of `BREAK_POINTS` for the proposed design (a `BreakPoint` as JSON, and
    its strength in display units); {} without the proposed scheme, the b1 one left out without b1."""
    if 'proposed' not in plan.schemes:
        return {}
    out: dict[str, dict] = {}
    for imp in plan.impairments:
        x = np.asarray(plan.strengths[imp.name])
        per: dict[str, dict] = {}
        for name, (key, level, direction, text) in BREAK_POINTS.items():
            if key == 'p_eve_true - b1':
                if 'b1' not in plan.schemes:
                    continue
                curves = _curves(rows, imp.name, 'proposed', 'p_eve_true', x, plan.seeds) - _curves(
                    rows, imp.name, 'b1', 'p_eve_true', x, plan.seeds
                )
            else:
                curves = _curves(rows, imp.name, 'proposed', key, x, plan.seeds)
            rng = np.random.default_rng([plan.base.evaluation.seed, zlib.crc32(f'{imp.name}/{name}'.encode())])
            bp: BreakPoint = break_point(x, curves, level, direction, rng, categorical=imp.categorical)
            per[name] = {
                'text': text,
                **bp.to_json(),
                'strength_display': None if bp.strength is None else imp.display(bp.strength),
                'se_display': None if bp.se is None else imp.display(bp.se),
            }
        out[imp.name] = per
    return out


def _csv_cell(value: Any) -> str:
    if isinstance(value, (list, dict)):
        return json.dumps(value, separators=(',', ':'))
    if value is None:
        return ''
    return repr(value) if isinstance(value, float) else str(value)


def _csv(rows: Sequence[Mapping], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_cell(row[c]) for c in columns])
    return buf.getvalue()


SUMMARY_COLUMNS = (
    'impairment',
    'strength',
    'strength_display',
    'scheme',
    'seeds',
    *(k + suffix for k in SUMMARY_KEYS for suffix in ('', '_se', '_min', '_max')),
)


def _fmt_strength(imp: Impairment, bp: Mapping, top: float) -> str:
    """A break point as the table says it: 'X ± se unit', or why there is none."""
    unit = imp.display_unit or imp.unit
    found = '' if bp['found'] in (None, 1.0) else f' ({bp["found"]:.0%} of resamples cross)'
    if bp['strength'] is None:
        return f'none up to {imp.display(top):g} {unit}'.rstrip() + found
    if imp.categorical:
        return f'case {bp["strength"]:g}' + found
    at_start = ' (at the first point)' if bp['at_start'] else ''
    se = '' if bp['se_display'] is None else f' ± {bp["se_display"]:.2g}'
    return f'{bp["strength_display"]:.3g}{se} {unit}'.rstrip() + at_start + found


def breakpoints_markdown(plan: RobustnessPlan, points: Mapping[str, Mapping]) -> str:
    """The README's break-point table: one row per impairment."""
    names = [n for n in BREAK_POINTS if any(n in per for per in points.values())]
    header = ['impairment (strength)', *(BREAK_POINTS[n][3] for n in names)]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for imp in plan.impairments:
        per = points.get(imp.name, {})
        top = plan.strengths[imp.name][-1]
        cells = [_fmt_strength(imp, per[n], top) if n in per else 'n/a' for n in names]
        lines.append(f'| {imp.name}: {imp.axis_label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def write_outputs(out: Path, plan: RobustnessPlan, study: Mapping) -> None:
    """robustness.json, robustness.csv (summary), cells.csv, breakpoints.md and the figures."""
    write_text_atomic(out / 'robustness.json', json.dumps(study, indent=1, default=str) + '\n')
    write_text_atomic(out / 'robustness.csv', _csv(study['summary'], SUMMARY_COLUMNS))
    write_text_atomic(out / 'cells.csv', _csv(study['rows'], CELL_COLUMNS))
    write_text_atomic(out / 'breakpoints.md', breakpoints_markdown(plan, study['break_points']))
    for imp in plan.impairments:
        impairment_figure(out / f'robustness_{imp.name}.png', plan, imp, study['summary'], study['break_points'])


# ----------------------------------------------------------------------------- figures
def impairment_figure(
    path: Path, plan: RobustnessPlan, imp: Impairment, summary: Sequence[Mapping], points: Mapping
) -> Path:
    """Eve's P(dummy), P(true), the BS's P_D and the min SINR_DL against the impairment's strength,
    one line per scheme (mean +- se over trials and seeds), the break points marked."""
    from maisac_ros.viz.curves import Mark, Panel, Series, plot_panels

    recs = [r for r in summary if r['impairment'] == imp.name]
    strengths = plan.strengths[imp.name]
    if imp.categorical:
        xs = {s: float(i) for i, s in enumerate(strengths)}
        xticks = (list(xs.values()), [f'{s:g}' for s in strengths])
    else:
        xs = {s: imp.display(s) for s in strengths}
        xticks = None

    def series(key: str) -> list:
        out = []
        for scheme in plan.schemes:
            mine = sorted((r for r in recs if r['scheme'] == scheme), key=lambda r: r['strength'])
            style = dict(SCHEME_STYLE.get(scheme, {'label': scheme}))
            label = style.pop('label')
            out.append(
                Series(
                    label,
                    [xs[r['strength']] for r in mine],
                    [r[key] for r in mine],
                    [r[key + '_se'] for r in mine],
                    style,
                )
            )
        return out

    per = points.get(imp.name, {})

    def mark(name: str, label: str) -> list:
        bp = per.get(name)
        if not bp or bp['strength'] is None or imp.categorical:
            return []
        return [
            Mark(
                f'{label} {bp["strength_display"]:.3g} {imp.display_unit or imp.unit}'.strip(),
                x=bp['strength_display'],
                x_se=bp['se_display'],
                color='0.25' if 'dummy' in name else 'C1',
            )
        ]

    gamma = float(np.min(plan.base.sensing.sinr_dl_min))
    panels = [
        Panel(
            'Eve P(dummy)',
            'probability',
            series('p_eve_dummy'),
            [Mark('0.5', y=0.5), *mark('p_dummy_below_half', 'P(dummy) < 0.5 at')],
            ylim=(-0.02, 1.02),
        ),
        Panel('Eve P(true)', 'probability', series('p_eve_true'), mark('p_true_above_b1', "P(true) > b1's at")),
        Panel('BS detection P_D', 'probability', series('p_bs_detect'), [Mark('0.5', y=0.5)], ylim=(-0.02, 1.02)),
        Panel(
            "min SINR_DL (the world's, mean over trials)",
            'SINR (linear)',
            series('min_sinr_dl'),
            [Mark(f'gamma_DL = {gamma:g}', y=gamma, color='C3')],
            log_y=True,
        ),
    ]
    seeds = len(plan.seeds)
    note = (
        f'rho = {plan.rho:g}; {seeds} optimiser seed{"s" if seeds != 1 else ""} x {plan.trials} trials per Eve point '
        f'({plan.trials * eve_points(plan.base).shape[0]} per design and world); '
        'bars: mean ± se over trials and seeds'
    )
    return plot_panels(
        path,
        panels,
        imp.axis_label,
        title=f'{imp.name}: {imp.meaning}',
        log_x=imp.log_x,
        xticks=xticks,
        note=note,
    )


def print_break_points(plan: RobustnessPlan, points: Mapping, file=None) -> None:
    """The break points, one line per impairment (to `file`, default stdout)."""
    file = sys.stdout if file is None else file
    for imp in plan.impairments:
        per = points.get(imp.name, {})
        top = plan.strengths[imp.name][-1]
        parts = [f'{BREAK_POINTS[n][3]}: {_fmt_strength(imp, bp, top)}' for n, bp in per.items()]
        print(f'  {imp.name}: ' + '; '.join(parts), file=file)
