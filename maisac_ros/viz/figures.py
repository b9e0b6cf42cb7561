"""Static figures (matplotlib, headless): DD maps in dB with the true and dummy bins marked."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from maisac_ros.config import Scenario
from maisac_ros.storage.atomic import atomic_output
from maisac_ros.viz.colour_scale import COLOUR_MAP, DB_RANGE, to_db

__all__ = ['DB_RANGE', 'draw_dd_map', 'plot_map_panels', 'to_db']


def draw_dd_map(ax, power: np.ndarray, sc: Scenario, reference: float, title: str):
    """One DD map (delay rows x Doppler columns) in dB on the common [-30, 0] dB scale."""
    img = ax.imshow(
        to_db(power, reference),
        origin='lower',
        aspect='auto',
        cmap=COLOUR_MAP,
        vmin=DB_RANGE[0],
        vmax=DB_RANGE[1],
        extent=(-0.5, sc.doppler_bins_hz.size - 0.5, -0.5, sc.delay_bins.size - 0.5),
    )
    ax.set_xticks(range(sc.doppler_bins_hz.size), [f'{f:g}' for f in sc.doppler_bins_hz], rotation=45, fontsize=7)
    ax.set_yticks(range(sc.delay_bins.size), [str(d) for d in sc.delay_bins], fontsize=7)
    ax.set_xlabel('Doppler [Hz]')
    ax.set_ylabel('delay [pulse lags]')
    for (di, fi), label, color in ((sc.true_index, 'true', 'red'), (sc.dummy_index, 'dummy', 'white')):
        ax.add_patch(plt.Rectangle((fi - 0.5, di - 0.5), 1, 1, fill=False, edgecolor=color, linewidth=2))
        ax.annotate(label, (fi, di + 0.55), color=color, ha='center', va='bottom', fontsize=7)
    ax.set_title(title, fontsize=9)
    return img


def plot_map_panels(
    maps: Sequence[np.ndarray],
    titles: Sequence[str],
    sc: Scenario,
    path: str | Path,
    suptitle: str = '',
    common_reference: bool = False,
    ncols: int | None = None,
) -> Path:
    """Panels of DD maps to one PNG. Each map is normalised by its own peak, or all by the common peak."""
    n = len(maps)
    ncols = ncols or n
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 3.2 * nrows), squeeze=False, constrained_layout=True)
    common = max(float(np.max(m)) for m in maps)
    img = None
    for ax, power, title in zip(list(axes.flat)[:n], maps, titles, strict=True):
        img = draw_dd_map(ax, power, sc, common if common_reference else float(np.max(power)), title)
    for ax in list(axes.flat)[n:]:
        ax.axis('off')
    if img is not None:
        fig.colorbar(img, ax=axes, label='dB (normalised)', shrink=0.85)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    path = Path(path)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
    return path
