"""Curves with standard-error bars (matplotlib, headless): a figure of panels, each a quantity
against one axis, one line per series (the robustness study's figures, `maisac plot-sweep`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from maisac_ros.storage.atomic import atomic_output

__all__ = ['Mark', 'Panel', 'Series', 'plot_panels']


@dataclass(frozen=True)
class Series:
    """One line: y (mean) +- se at x; style as matplotlib's plot keywords (marker, linestyle, color)."""

    label: str
    x: Sequence[float]
    y: Sequence[float]
    se: Sequence[float] | None = None
    style: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Mark:
    """A reference drawn on a panel: a horizontal level (``y``), or a vertical line at ``x`` with a
    shaded +- ``x_se`` band."""

    label: str
    y: float | None = None
    x: float | None = None
    x_se: float | None = None
    color: str = '0.35'


@dataclass(frozen=True)
class Panel:
    title: str
    ylabel: str
    series: Sequence[Series]
    marks: Sequence[Mark] = ()
    log_y: bool = False
    ylim: tuple[float, float] | None = None


def _draw(ax, panel: Panel, log_x: bool, xticks: tuple[Sequence[float], Sequence[str]] | None) -> None:
    for s in panel.series:
        x, y = np.asarray(s.x, float), np.asarray(s.y, float)
        se = None if s.se is None else np.asarray(s.se, float)
        if panel.log_y:  # bars that would reach below 0 are cut at the smallest positive value shown
            y = np.where(y > 0, y, np.nan)
        ax.errorbar(x, y, yerr=se, capsize=2.5, linewidth=1.3, markersize=4, elinewidth=1, label=s.label, **s.style)
    for m in panel.marks:
        if m.y is not None:
            ax.axhline(m.y, color=m.color, linestyle=':', linewidth=1, label=m.label)
        if m.x is not None:
            ax.axvline(m.x, color=m.color, linestyle='--', linewidth=1, label=m.label)
            if m.x_se:
                ax.axvspan(m.x - m.x_se, m.x + m.x_se, color=m.color, alpha=0.15, linewidth=0)
    if panel.log_y:
        ax.set_yscale('log')
    if log_x:
        ax.set_xscale('log')
    if xticks is not None:
        ax.set_xticks(list(xticks[0]), list(xticks[1]))
    if panel.ylim is not None:
        ax.set_ylim(*panel.ylim)
    ax.set_title(panel.title, fontsize=10)
    ax.set_ylabel(panel.ylabel, fontsize=9)
    ax.tick_params(labelsize=8)
    ax.grid(alpha=0.3, which='both' if panel.log_y else 'major')


def plot_panels(
    path: str | Path,
    panels: Sequence[Panel],
    xlabel: str,
    title: str = '',
    columns: int = 2,
    log_x: bool = False,
    xticks: tuple[Sequence[float], Sequence[str]] | None = None,
    note: str = '',
) -> Path:
    """Write the panels as one PNG (atomically): a grid of `columns` panels per row, one legend.

    xticks : (positions, labels) for a categorical axis; note : a line under the figure.
    """
    n = len(panels)
    cols = min(columns, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.5 * rows + 1.2), squeeze=False, sharex=True)
    for ax, panel in zip(axes.flat, panels, strict=False):
        _draw(ax, panel, log_x, xticks)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(xlabel, fontsize=9)
        ax.xaxis.set_tick_params(labelbottom=True)
    handles, labels = {}, []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    # title, then the legend, at the top; the note at the bottom (heights in inches -> fractions)
    height = fig.get_figheight()
    legend_rows = -(-len(labels) // 4)
    top = 1 - ((0.4 if title else 0.1) + 0.24 * legend_rows) / height
    if title:
        fig.suptitle(title, fontsize=11, y=1 - 0.08 / height, va='top')
    fig.legend(
        [handles[lab] for lab in labels],
        labels,
        loc='upper center',
        bbox_to_anchor=(0.5, 1 - (0.4 if title else 0.05) / height),
        ncol=min(len(labels), 4),
        fontsize=8,
        frameon=False,
    )
    if note:
        fig.text(0.5, 0.06 / height, note, ha='center', va='bottom', fontsize=7.5, color='0.3')
    fig.tight_layout(rect=(0, (0.3 if note else 0.05) / height, 1, top))
    path = Path(path)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=120, format=path.suffix.lstrip('.').lower() or 'png')
    finally:
        plt.close(fig)
    return path
