"""`maisac plot-sweep`: any sweep's table (a `maisac sweep` or `maisac robustness` folder) as a figure,
each quantity's mean +- se over seeds against one column, one line per value of another.

The rows are grouped by (hue, x); within a group only the seed may vary - every other swept column
(a sweep's grid keys and rho, a robustness study's impairment and strength) must take one value
after ``--where`` filters, else the command says which and how to choose. The se is
`studies.seed_mean`'s: the seeds' spread, at least the trials' noise (a sweep's seeds share one
Monte-Carlo stream, a robustness study's do not). Beside the figure, a CSV of exactly what it
draws (hue, x, seeds, each quantity's mean and se).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.atomic import write_text_atomic
from maisac_ros.studies.seed_mean import mean_and_se
from maisac_ros.yamlio import load_yaml

__all__ = ['SweepTable', 'load_sweep_table', 'plot_sweep', 'sweep_curves']

ROBUSTNESS_AXES = ('impairment', 'strength', 'scheme', 'seed')


@dataclass(frozen=True)
class SweepTable:
    rows: list[dict]
    kind: str  # 'sweep' | 'robustness'
    axes: tuple[str, ...]  # the swept columns (seed and scheme included)
    independent: bool  # the seeds' Monte Carlos use independent streams


def load_sweep_table(folder: str | Path) -> SweepTable:
    """The rows of a robustness folder (robustness.json) or of a sweep folder (results.json + sweep.json)."""
    folder = Path(folder)
    allowed = 'a sweep or robustness output folder (holding results.json or robustness.json)'
    if not folder.is_dir():
        raise MaisacInputError('DIR', allowed, str(folder))
    try:
        if (folder / 'robustness.json').is_file():
            study = json.loads((folder / 'robustness.json').read_text())
            return SweepTable(list(study['rows']), 'robustness', ROBUSTNESS_AXES, True)
        if (folder / 'results.json').is_file():
            rows = json.loads((folder / 'results.json').read_text())
            manifest = json.loads((folder / 'sweep.json').read_text()) if (folder / 'sweep.json').is_file() else {}
            grid = list(manifest.get('axes', {'rho': None}))
            axes = tuple(dict.fromkeys([*grid, 'scheme', 'seed']))
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise ValueError('results.json is not a list of records')
            # every task of a sweep draws evaluation.seed's stream (a grid axis of it is one value per group)
            return SweepTable(rows, 'sweep', axes, False)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MaisacInputError('DIR', f'{allowed}, readable', f'{folder}: {exc}') from None
    raise MaisacInputError('DIR', allowed, str(folder))


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and (isinstance(value, bool) or math.isfinite(float(value)))


def _same(a: Any, b: Any) -> bool:
    if _numeric(a) and _numeric(b) and not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
    return a == b


def _key(value: Any) -> Any:
    """A hashable grouping key of a cell value (lists and dicts by their JSON)."""
    return json.dumps(value, sort_keys=True) if isinstance(value, (list, dict)) else value


def sweep_curves(
    table: SweepTable, x: str, ys: Sequence[str], hue: str | None = 'scheme', where: Mapping[str, Any] | None = None
) -> list[dict]:
    """Per (hue, x) the mean and se over seeds of each y: records ``{hue, x, seeds, y, y_se, ...}``
    (hue None: one series), in order of the hue's first appearance and of x (numbers ascending)."""
    rows = table.rows
    columns = list(dict.fromkeys(k for r in rows for k in r))
    listing = ', '.join(columns)
    if x not in columns:
        raise MaisacInputError('--x', f'a column of the table ({listing})', x)
    if hue is not None and hue not in columns:
        raise MaisacInputError('--hue', f'a column of the table or none ({listing})', hue)
    if not ys:
        raise MaisacInputError('--y', 'one or more columns of the table', '')
    for y in ys:
        if y not in columns:
            raise MaisacInputError('--y', f'columns of the table ({listing})', y)
        if not all(_numeric(r.get(y)) or r.get(y) is None for r in rows):
            raise MaisacInputError('--y', 'columns with numbers', y)
    for key, value in (where or {}).items():
        if key not in columns:
            raise MaisacInputError('--where', f'KEY=VALUE with a column of the table ({listing})', key)
        kept = [r for r in rows if _same(r.get(key), value)]
        if not kept:
            values = sorted({str(r.get(key)) for r in rows})
            raise MaisacInputError(f'--where {key}', f'one of its values ({", ".join(values)})', value)
        rows = kept
    for axis in table.axes:
        if axis in (x, hue, 'seed'):
            continue
        values = list(dict.fromkeys(_key(r.get(axis)) for r in rows))
        if len(values) > 1:
            shown = ', '.join(map(str, values[:6])) + (', ...' if len(values) > 6 else '')
            raise MaisacInputError(
                f'--where {axis}',
                f'one value (the rows differ in it: {shown}); choose one with --where {axis}=V, or plot it as --x or '
                '--hue',
                f'{len(values)} values',
            )
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((_key(r.get(hue)) if hue else None, _key(r[x])), []).append(r)
    hues = list(dict.fromkeys(k[0] for k in groups))
    xs = list(dict.fromkeys(k[1] for k in groups))
    if all(_numeric(v) for v in xs):
        xs = sorted(xs)
    out = []
    for h in hues:
        for xv in xs:
            group = groups.get((h, xv))
            if not group:
                continue
            rec: dict[str, Any] = {'hue': h, 'x': xv, 'seeds': len(group)}
            for y in ys:
                samples = [float(g[y]) for g in group if g.get(y) is not None]
                ses = [g.get(y + '_se') for g in group if g.get(y) is not None]
                trial = [float(e) for e in ses if e is not None] if ses and all(_numeric(e) for e in ses) else None
                mean, se = mean_and_se(samples, trial, table.independent) if samples else (math.nan, math.nan)
                rec[y], rec[y + '_se'] = mean, se
            out.append(rec)
    return out


def plot_sweep(
    folder: str | Path,
    x: str,
    ys: Sequence[str],
    out: str | Path,
    hue: str | None = 'scheme',
    where: Mapping[str, Any] | None = None,
) -> tuple[Path, Path, list[dict]]:
    """Draw `sweep_curves` (one panel per y) to `out`, and its numbers to `out` with suffix .csv."""
    from maisac_ros.viz.curves import Panel, Series, plot_panels

    table = load_sweep_table(folder)
    curves = sweep_curves(table, x, ys, hue, where)
    hues = list(dict.fromkeys(r['hue'] for r in curves))
    xs = list(dict.fromkeys(r['x'] for r in curves))
    categorical = not all(_numeric(v) for v in xs)
    position = {v: float(i) for i, v in enumerate(xs)} if categorical else {v: float(v) for v in xs}
    panels = []
    for y in ys:
        series = []
        for h in hues:
            mine = [r for r in curves if r['hue'] == h]
            label = f'{hue} = {h}' if hue else y
            series.append(
                Series(
                    label,
                    [position[r['x']] for r in mine],
                    [r[y] for r in mine],
                    [r[y + '_se'] for r in mine],
                    {'marker': 'o'},
                )
            )
        panels.append(Panel(y, y, series))
    filters = ', '.join(f'{k}={v}' for k, v in (where or {}).items())
    seeds = sorted({r['seeds'] for r in curves})
    note = (
        f'{Path(folder).name} ({table.kind}){": " + filters if filters else ""}; mean ± se over '
        f'{"/".join(map(str, seeds))} seed{"s" if seeds != [1] else ""}'
    )
    image = plot_panels(
        out,
        panels,
        x,
        columns=min(2, len(panels)),
        xticks=(list(position.values()), [str(v) for v in xs]) if categorical else None,
        note=note,
    )
    columns = ['hue', 'x', 'seeds', *(k + s for k in ys for s in ('', '_se'))]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow([hue or '', x, 'seeds', *columns[3:]])
    for r in curves:
        writer.writerow([r[c] if not isinstance(r[c], float) else repr(r[c]) for c in columns])
    table_path = write_text_atomic(Path(out).with_suffix('.csv'), buf.getvalue())
    return image, table_path, curves


def parse_where(specs: Sequence[str], option: str = '--where') -> dict[str, Any]:
    """``['impairment=csi_error', 'rho=0.5']`` -> {'impairment': 'csi_error', 'rho': 0.5} (YAML values)."""
    out: dict[str, Any] = {}
    for spec in specs:
        key, sep, value = spec.partition('=')
        if not sep or not key.strip():
            raise MaisacInputError(option, 'KEY=VALUE with a column of the table', spec)
        try:
            out[key.strip()] = load_yaml(value)
        except yaml.YAMLError:
            out[key.strip()] = value
    return out
