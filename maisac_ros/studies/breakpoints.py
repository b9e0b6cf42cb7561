"""Break points: the strength at which a curve over an impairment's strengths first crosses a level,
with a standard error from a bootstrap over seeds.

The curve is the mean over seeds of per-seed curves y_s(x) on an ascending strength grid x (e.g.
the proposed design's P(dummy), or its P(true) minus b1's, of optimiser seed s). Its break point
is where the mean curve first crosses the level, by linear interpolation between the two grid
points around the crossing (on a categorical grid: the first case past it, no interpolation).

Standard error: a cluster bootstrap over the seeds. Each seed's curve - its design and its
trials, Monte Carlo streams independent between seeds and common to all strengths of a seed - is
one unit; resampling whole curves keeps the correlation between strengths (common random numbers
move a seed's curve up or down together, and that moves the crossing) that a pointwise delta
method would drop. B resamples of the n seeds with replacement, the crossing of each resample's
mean curve; se = their standard deviation times sqrt(n / (n - 1)) (the bootstrap's variance of a
mean is (n - 1) / n of the unbiased one). Resamples whose mean curve does not cross within the
grid are counted (``found``: the share that does) and left out of the se. One seed: no se.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ['BOOTSTRAP_RESAMPLES', 'BreakPoint', 'break_point', 'first_crossing']

BOOTSTRAP_RESAMPLES = 2000
DIRECTIONS = ('below', 'above')


def first_crossing(x: np.ndarray, y: np.ndarray, level: float, direction: str, categorical: bool = False) -> np.ndarray:
    """Where each curve first goes below (or above) `level`.

    x : (M,) ascending strengths; y : (..., M) curves. 'below': the first grid point with
    y < level; 'above': with y > level. Between it and the point before, linear interpolation of
    the level's crossing (categorical: that point itself); at the first point: x[0].
    Returns (...,) float, nan where a curve does not cross within the grid.
    """
    if direction not in DIRECTIONS:
        raise ValueError(f'direction must be one of {DIRECTIONS}')
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    past = y < level if direction == 'below' else y > level
    any_past = past.any(axis=-1)
    i = np.argmax(past, axis=-1)  # the first grid point past the level (0 where none: masked below)
    out = np.full(y.shape[:-1], np.nan)
    if categorical:
        out[any_past] = x[i[any_past]]
        return out
    prev = np.maximum(i - 1, 0)
    y_prev = np.take_along_axis(y, prev[..., None], axis=-1)[..., 0]
    y_i = np.take_along_axis(y, i[..., None], axis=-1)[..., 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        t = (y_prev - level) / (y_prev - y_i)  # in (0, 1]: y_prev is on the level's near side, y_i past it
    interpolated = x[prev] + np.clip(t, 0.0, 1.0) * (x[i] - x[prev])
    out[any_past] = np.where(i[any_past] == 0, x[0], interpolated[any_past])
    return out


@dataclass(frozen=True)
class BreakPoint:
    """A break point and its uncertainty.

    strength : float or None   where the mean curve first crosses (None: not within the grid)
    se : float or None         bootstrap standard error (None: one seed, or too few resamples cross)
    found : float or None      share of the bootstrap resamples whose mean crosses within the grid
    at_start : bool            the mean curve is past the level already at the grid's first point
    seeds : int                curves (seeds) it is estimated from
    method : str               how se was obtained
    """

    strength: float | None
    se: float | None
    found: float | None
    at_start: bool
    seeds: int
    method: str

    def to_json(self) -> dict:
        return asdict(self)


def break_point(
    x: np.ndarray,
    curves: np.ndarray,
    level: float,
    direction: str,
    rng: np.random.Generator,
    categorical: bool = False,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> BreakPoint:
    """The first crossing of the mean of `curves` (n_seeds, M) over strengths `x` (M,), and its se.

    rng : the bootstrap's generator (seeded by the caller: the same inputs give the same se).
    """
    curves = np.atleast_2d(np.asarray(curves, dtype=float))
    n = curves.shape[0]
    estimate = float(first_crossing(x, curves.mean(axis=0), level, direction, categorical))
    strength = None if np.isnan(estimate) else estimate
    at_start = strength is not None and strength == float(np.asarray(x, dtype=float)[0])
    if n < 2:
        return BreakPoint(strength, None, None, at_start, n, 'one seed: no standard error')
    draws = rng.integers(0, n, size=(resamples, n))
    crossings = first_crossing(x, curves[draws].mean(axis=1), level, direction, categorical)
    crossed = crossings[np.isfinite(crossings)]
    found = crossed.size / resamples
    method = f'cluster bootstrap over {n} seeds ({resamples} resamples), sd x sqrt(n/(n-1))'
    se = float(crossed.std(ddof=1) * np.sqrt(n / (n - 1))) if crossed.size >= 2 and strength is not None else None
    return BreakPoint(strength, se, found, at_start, n, method)
