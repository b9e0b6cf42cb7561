"""The DD maps' colour scale, in one place: dB normalised to a reference on [-30, 0] dB, viridis.

`maisac plot-maps` (`maisac_ros.viz.figures`), the rerun view (`maisac_ros.viz.rerun`) and the
standard Image topics (`maisac_ros.viz.standard_topics`) all draw a map with these.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ['COLOUR_MAP', 'DB_RANGE', 'colour_mapped', 'to_db']

#: The common scale of every map picture [dB, normalised to the map's reference].
DB_RANGE = (-30.0, 0.0)
#: matplotlib's name of the colour map every map picture uses.
COLOUR_MAP = 'viridis'


def to_db(power: np.ndarray, reference: float) -> np.ndarray:
    """10 log10(power / reference), floored at 1 dB below the bottom of the common scale."""
    with np.errstate(divide='ignore'):
        return np.maximum(10 * np.log10(np.maximum(power, 0) / reference), DB_RANGE[0] - 1)


@lru_cache(maxsize=1)
def _table() -> np.ndarray:
    """(N, 3) uint8: the colour map's N colours, as matplotlib gives them in bytes."""
    from matplotlib import colormaps

    cmap = colormaps[COLOUR_MAP]
    return cmap(np.arange(cmap.N), bytes=True)[:, :3]


def colour_mapped(db: np.ndarray) -> np.ndarray:
    """(...) dB -> (..., 3) uint8 RGB: `COLOUR_MAP` over `DB_RANGE` (below: its first colour,
    above: its last), as matplotlib's ``imshow(db, cmap=COLOUR_MAP, vmin, vmax)`` colours them
    (its rule: colour index floor(x N) of the normalised value x, N - 1 at the top)."""
    table = _table()
    n = table.shape[0]
    lo, hi = DB_RANGE
    x = np.clip((np.asarray(db, float) - lo) / (hi - lo), 0.0, 1.0)
    return table[np.minimum((x * n).astype(np.int64), n - 1)]
