"""2-D CFAR detectors on delay-Doppler power maps (docs/model.md §6: alternative detectors).

Every detector here sees only the maps: none knows where the true or dummy bin is. All are
vectorised over leading batch axes: ``detect(maps (..., D, F))`` returns
``(detected (..., D, F) bool, threshold (..., D, F) float)``, a cell being detected when its
power is strictly above its threshold (as in the paper's rule).

Window geometry (per cell under test, CUT)
------------------------------------------
guard ``(gd, gf)`` and training ``(td, tf)`` are half-widths in (delay, Doppler) bins. The
guard region is ``|Δd| <= gd, |Δf| <= gf`` (it contains the CUT); the training region is the
ring ``|Δd| <= gd + td, |Δf| <= gf + tf`` outside the guard. With the defaults guard (1, 1),
training (2, 2) an interior cell has N = 7·7 − 3·3 = 40 training cells.

Edges: training windows are clipped at the grid edge (no wrap, no padding values). There is no
minimum training size: a cell near the edge uses the training cells that exist (on the 7×7
grid at least 12, at a corner) and its scale factor is computed for *its own* N, so the design
false-alarm probability holds per cell under the i.i.d. exponential model. A cell with no
training cell at all (possible only if the guard covers the whole grid) gets an infinite
threshold and is never detected.

Scale factors from the design false-alarm probability ``pfa`` (i.i.d. exponential cells, i.e.
square-law detected complex Gaussian noise):

* CA-CFAR: threshold = α·mean(training), ``α = N (pfa^(-1/N) − 1)`` (exact Pfa).
* OS-CFAR: threshold = α·X_(k), the k-th smallest training cell, ``k = ceil(3N/4)``
  (``rank_fraction`` = 3/4, clipped to 1..N); α solves
  ``Pfa(α) = prod_{i=0}^{k-1} (N − i) / (N − i + α) = pfa`` (Rohling 1983) with
  ``scipy.optimize.brentq``.
* GO-CFAR: the training cells are split into halves: with ``split='delay'`` (default) the
  leading half is the training cells with Δd < 0 and the lagging half those with Δd > 0 (the
  training cells on the CUT's own delay row, beside the guard along Doppler, belong to
  neither); with ``split='both'`` there are four halves, Δd < 0, Δd > 0, Δf < 0, Δf > 0.
  threshold = max over non-empty halves h of ``α(N_h)·mean_h`` with the CA factor
  ``α(N_h) = N_h (pfa^(-1/N_h) − 1)`` of that half. Each term alone has false-alarm
  probability pfa, so the greatest-of test's actual Pfa is at most pfa (conservative).

`ArgmaxDetector` detects exactly the global maximum of each map (threshold = that maximum,
broadcast; the first cell in C order wins a tie).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import ClassVar

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import ndimage
from scipy.optimize import brentq

from maisac_ros.detectors.base import Detector
from maisac_ros.detectors.params import DetectorParam
from maisac_ros.errors import MaisacInputError

__all__ = ['CACFAR', 'GOCFAR', 'OSCFAR', 'ArgmaxDetector', 'ca_alpha', 'os_alpha', 'os_pfa', 'os_rank']

DEFAULT_GUARD = (1, 1)
DEFAULT_TRAINING = (2, 2)
DEFAULT_PFA = 1e-2


# --- scale factors ----------------------------------------------------------------------------


def ca_alpha(n_train: np.ndarray | int, pfa: float) -> np.ndarray:
    """CA-CFAR scale α = N (pfa^(-1/N) − 1) for N exponential training cells (inf for N = 0)."""
    n = np.asarray(n_train, float)
    with np.errstate(divide='ignore', invalid='ignore'):
        alpha = n * (pfa ** (-1.0 / n) - 1.0)
    return np.where(n > 0, alpha, np.inf)


def os_rank(n_train: int, rank_fraction: float = 0.75) -> int:
    """OS-CFAR rank k = ceil(rank_fraction · N), clipped to 1..N (0 for N = 0)."""
    if n_train <= 0:
        return 0
    return int(min(max(math.ceil(rank_fraction * n_train - 1e-9), 1), n_train))


def os_pfa(alpha: float, n_train: int, k: int) -> float:
    """OS-CFAR false-alarm probability prod_{i=0}^{k-1} (N − i) / (N − i + α)."""
    i = np.arange(k)
    return float(np.exp(np.sum(np.log(n_train - i) - np.log(n_train - i + alpha))))


@lru_cache(maxsize=256)
def os_alpha(n_train: int, k: int, pfa: float) -> float:
    """OS-CFAR scale α with os_pfa(α, N, k) = pfa, found by brentq (inf for N = 0)."""
    if n_train <= 0 or k <= 0:
        return math.inf
    target = math.log(pfa)

    def f(alpha: float) -> float:
        return math.log(os_pfa(alpha, n_train, k)) - target

    hi = 1.0
    while f(hi) > 0:  # log Pfa decreases monotonically from 0 (α = 0) to −inf
        hi *= 2.0
    return float(brentq(f, 0.0, hi, xtol=1e-12, rtol=1e-12))


# --- geometry ---------------------------------------------------------------------------------


def _half_widths(value, field: str, lo: int) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in value)
        ok = all(float(v) == int(v) for v in value)
    except (TypeError, ValueError):
        raise MaisacInputError(field, f'a pair of integers >= {lo}', value) from None
    if not ok or a < lo or b < lo:
        raise MaisacInputError(field, f'a pair of integers >= {lo}', value)
    return a, b


def _check_pfa(pfa, field: str) -> float:
    try:
        p = float(pfa)
    except (TypeError, ValueError):
        raise MaisacInputError(field, 'a number in (0, 1)', pfa) from None
    if not 0.0 < p < 1.0:
        raise MaisacInputError(field, 'a number in (0, 1)', pfa)
    return p


def _kernel(guard: tuple[int, int], training: tuple[int, int], region: str) -> np.ndarray:
    """0/1 window (2Rd+1, 2Rf+1) of the training cells in `region`, centred on the CUT."""
    (gd, gf), (td, tf) = guard, training
    rd, rf = gd + td, gf + tf
    dd, df = np.meshgrid(np.arange(-rd, rd + 1), np.arange(-rf, rf + 1), indexing='ij')
    train = ~((np.abs(dd) <= gd) & (np.abs(df) <= gf))
    part = {'all': np.ones_like(train), 'd-': dd < 0, 'd+': dd > 0, 'f-': df < 0, 'f+': df > 0}[region]
    return (train & part).astype(float)


def _window_sum(maps: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Sum of maps over the kernel's cells around every cell, clipped at the edge: (..., D, F)."""
    k = kernel.reshape((1,) * (maps.ndim - 2) + kernel.shape)
    return ndimage.correlate(maps, k, mode='constant', cval=0.0)


@lru_cache(maxsize=64)
def _counts(shape: tuple[int, int], guard: tuple[int, int], training: tuple[int, int], region: str) -> np.ndarray:
    """Number of training cells of `region` inside the grid, per cell: (D, F) int."""
    c = _window_sum(np.ones(shape), _kernel(guard, training, region))
    c = np.rint(c).astype(int)
    c.flags.writeable = False
    return c


def _as_maps(maps: np.ndarray) -> np.ndarray:
    maps = np.asarray(maps, float)
    if maps.ndim < 2:
        raise ValueError(f'maps must have shape (..., D, F), got {maps.shape}')
    return maps


#: The parameters every window CFAR declares (`maisac_ros.detectors.params`).
WINDOW_PARAMS = (
    DetectorParam('guard', 'pair', DEFAULT_GUARD, 'guard half-widths (delay, Doppler bins) around the CUT', lo=0),
    DetectorParam('training', 'pair', DEFAULT_TRAINING, 'training half-widths outside the guard', lo=0),
    DetectorParam('pfa', 'number', DEFAULT_PFA, 'design false-alarm probability', lo=0.0, hi=1.0, lo_open=True,
                  hi_open=True),
)  # fmt: skip


class _WindowCFAR(Detector):
    """Shared parameters and validation of the sliding-window CFAR detectors."""

    name = 'cfar'
    parameters: ClassVar[tuple[DetectorParam, ...]] = WINDOW_PARAMS

    def __init__(
        self,
        guard: tuple[int, int] = DEFAULT_GUARD,
        training: tuple[int, int] = DEFAULT_TRAINING,
        pfa: float = DEFAULT_PFA,
    ):
        self.guard = _half_widths(guard, f'{self.name}.guard', 0)
        self.training = _half_widths(training, f'{self.name}.training', 0)
        if self.training == (0, 0):
            raise MaisacInputError(f'{self.name}.training', 'not (0, 0)', training)
        self.pfa = _check_pfa(pfa, f'{self.name}.pfa')

    def __repr__(self) -> str:
        return f'{type(self).__name__}(guard={self.guard}, training={self.training}, pfa={self.pfa:g})'

    def counts(self, shape: tuple[int, int]) -> np.ndarray:
        """Training cells per cell on a (D, F) grid (after clipping at the edge)."""
        return _counts(tuple(shape), self.guard, self.training, 'all')


class CACFAR(_WindowCFAR):
    """Cell-averaging CFAR: threshold = α(N)·mean of the training cells (module docstring)."""

    name = 'ca_cfar'

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        maps = _as_maps(maps)
        n = self.counts(maps.shape[-2:])
        total = _window_sum(maps, _kernel(self.guard, self.training, 'all'))
        with np.errstate(divide='ignore', invalid='ignore'):
            eta = np.where(n > 0, ca_alpha(n, self.pfa) * total / np.maximum(n, 1), np.inf)
        return maps > eta, eta


class GOCFAR(_WindowCFAR):
    """Greatest-of CFAR: max over window halves of α(N_h)·mean_h (module docstring)."""

    name = 'go_cfar'
    SPLITS: ClassVar[dict[str, tuple[str, ...]]] = {'delay': ('d-', 'd+'), 'both': ('d-', 'd+', 'f-', 'f+')}
    parameters = (
        *WINDOW_PARAMS,
        DetectorParam(
            'split', 'choice', 'delay', 'window halves: leading/lagging delay, or all four', choices=('delay', 'both')
        ),
    )

    def __init__(
        self,
        guard: tuple[int, int] = DEFAULT_GUARD,
        training: tuple[int, int] = DEFAULT_TRAINING,
        pfa: float = DEFAULT_PFA,
        split: str = 'delay',
    ):
        super().__init__(guard, training, pfa)
        if split not in self.SPLITS:
            raise MaisacInputError(f'{self.name}.split', "one of 'delay', 'both'", split)
        self.split = split

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f', split={self.split!r})'

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        maps = _as_maps(maps)
        eta = np.full(maps.shape, -np.inf)
        for region in self.SPLITS[self.split]:
            n = _counts(maps.shape[-2:], self.guard, self.training, region)
            if not n.any():
                continue
            total = _window_sum(maps, _kernel(self.guard, self.training, region))
            with np.errstate(divide='ignore', invalid='ignore'):
                term = np.where(n > 0, ca_alpha(n, self.pfa) * total / np.maximum(n, 1), -np.inf)
            eta = np.maximum(eta, term)
        eta = np.where(np.isneginf(eta), np.inf, eta)  # no non-empty half: never detected
        return maps > eta, eta


class OSCFAR(_WindowCFAR):
    """Ordered-statistic CFAR: threshold = α(N, k)·(k-th smallest training cell)."""

    name = 'os_cfar'
    parameters = (
        *WINDOW_PARAMS,
        DetectorParam(
            'rank_fraction',
            'number',
            0.75,
            'rank k = ceil(fraction N) of the training cells',
            lo=0.0,
            hi=1.0,
            lo_open=True,
        ),
    )

    def __init__(
        self,
        guard: tuple[int, int] = DEFAULT_GUARD,
        training: tuple[int, int] = DEFAULT_TRAINING,
        pfa: float = DEFAULT_PFA,
        rank_fraction: float = 0.75,
    ):
        super().__init__(guard, training, pfa)
        try:
            frac = float(rank_fraction)
        except (TypeError, ValueError):
            raise MaisacInputError(f'{self.name}.rank_fraction', 'a number in (0, 1]', rank_fraction) from None
        if not 0.0 < frac <= 1.0:
            raise MaisacInputError(f'{self.name}.rank_fraction', 'a number in (0, 1]', rank_fraction)
        self.rank_fraction = frac

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f', rank_fraction={self.rank_fraction:g})'

    def ranks_and_alphas(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Per cell (D, F): rank k (1-based, 0 if no training cell) and scale α."""
        n = self.counts(shape)
        k = np.vectorize(lambda m: os_rank(int(m), self.rank_fraction), otypes=[int])(n)
        alpha = np.vectorize(lambda m, kk: os_alpha(int(m), int(kk), self.pfa), otypes=[float])(n, k)
        return k, alpha

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        maps = _as_maps(maps)
        shape = maps.shape[-2:]
        (gd, gf), (td, tf) = self.guard, self.training
        rd, rf = gd + td, gf + tf
        pad = [(0, 0)] * (maps.ndim - 2) + [(rd, rd), (rf, rf)]
        padded = np.pad(maps, pad, constant_values=np.inf)  # outside the grid: sorts last
        win = sliding_window_view(padded, (2 * rd + 1, 2 * rf + 1), axis=(-2, -1))
        train = _kernel(self.guard, self.training, 'all').astype(bool).ravel()
        cells = win.reshape(win.shape[:-2] + (-1,))[..., train]  # (..., D, F, N_max)
        cells = np.sort(cells, axis=-1)
        k, alpha = self.ranks_and_alphas(shape)
        idx = np.broadcast_to(np.maximum(k - 1, 0)[..., None], cells.shape[:-1] + (1,))
        kth = np.take_along_axis(cells, idx, axis=-1)[..., 0]
        with np.errstate(invalid='ignore'):
            eta = np.where(k > 0, alpha * kth, np.inf)
        return maps > eta, eta


class ArgmaxDetector(Detector):
    """Detects only the global maximum of each map; threshold = that maximum (one detection)."""

    name = 'argmax'
    parameters = ()

    def __repr__(self) -> str:
        return 'ArgmaxDetector()'

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        maps = _as_maps(maps)
        flat = maps.reshape(maps.shape[:-2] + (-1,))
        best = np.argmax(flat, axis=-1)
        detected = np.zeros(flat.shape, bool)
        np.put_along_axis(detected, best[..., None], True, axis=-1)
        peak = np.take_along_axis(flat, best[..., None], axis=-1)  # (..., 1)
        return detected.reshape(maps.shape), np.broadcast_to(peak[..., None], maps.shape)
