"""DD-map detectors: a small interface, the paper's rules (SPEC §6), and outcome classification.

A detector turns power maps (..., D, F) into a boolean map of detected cells and the
threshold it applied; `decide` picks the strongest detected cell (or none) and `classify`
names it against the scenario's true and dummy bins. Only the paper's rule may use knowledge of
the true/dummy bins (its threshold excludes their guards); every other detector must not.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Scenario
from .metrics import MapRegions, threshold

__all__ = ['OUTCOMES', 'Detector', 'PaperDetector', 'Decisions', 'decide', 'classify', 'bs_detection']

OUTCOMES = ('true', 'dummy', 'other', 'none')
TRUE, DUMMY, OTHER, NONE = range(4)


class Detector:
    """Interface: subclasses set `name` and implement `detect`. Must be stateless between maps."""
    name = 'detector'

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """maps (..., D, F) linear power -> (detected (..., D, F) bool, threshold (..., D, F) float)."""
        raise NotImplementedError


class PaperDetector(Detector):
    """The paper's rule (§V): cells above mean + beta_th std over Omega \\ (G_true u G_dum).

    `ignore` : (D, F) bool or None   cells that are never detected (the BS leaves out the dummy's
    guard: it planted the dummy and knows it is not a target).
    """
    name = 'paper'

    def __init__(self, off_mask: np.ndarray, beta_th: float, ignore: np.ndarray | None = None):
        self.off_mask = np.asarray(off_mask, bool)
        self.beta_th = float(beta_th)
        self.ignore = None if ignore is None else np.asarray(ignore, bool)

    @classmethod
    def for_eve(cls, regions: MapRegions, beta_th: float) -> 'PaperDetector':
        return cls(regions.off_both, beta_th)

    @classmethod
    def for_bs(cls, regions: MapRegions, beta_th: float) -> 'PaperDetector':
        """The BS's rule: the same threshold as Eve's, and nothing detected in the dummy's guard."""
        return cls(regions.off_both, beta_th, ignore=regions.dum_guard)

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eta = threshold(maps, self.off_mask, self.beta_th)[..., None, None]
        eta = np.broadcast_to(eta, maps.shape)
        detected = maps > eta
        if self.ignore is not None:
            detected &= ~self.ignore
        return detected, eta


@dataclass(frozen=True)
class Decisions:
    """Per map (leading axes of the input): chosen cell (flat index, -1 = none), outcome code, etc."""
    cell: np.ndarray        # (...,) int, flat index d * F + f, or -1
    outcome: np.ndarray     # (...,) int index into OUTCOMES
    peak: np.ndarray        # (...,) power of the chosen cell (nan for none)
    threshold: np.ndarray   # (...,) threshold at the chosen cell (at the map maximum for none)
    detected: np.ndarray    # (..., D, F) bool


def classify(cell: np.ndarray, sc: Scenario) -> np.ndarray:
    """Outcome codes for flat cell indices (-1 = none) against the scenario's bins."""
    n_f = sc.doppler_bins_hz.size
    ti, di = sc.true_index, sc.dummy_index
    cell = np.asarray(cell)
    out = np.full(cell.shape, OTHER)
    out[cell == ti[0] * n_f + ti[1]] = TRUE
    out[cell == di[0] * n_f + di[1]] = DUMMY
    out[cell < 0] = NONE
    return out


def decide(detector: Detector, maps: np.ndarray, sc: Scenario) -> Decisions:
    """The strongest detected cell of each map, classified."""
    detected, eta = detector.detect(maps)
    flat = maps.reshape(maps.shape[:-2] + (-1,))
    masked = np.where(detected.reshape(flat.shape), flat, -np.inf)
    best = np.argmax(masked, axis=-1)
    any_det = detected.reshape(flat.shape).any(axis=-1)
    cell = np.where(any_det, best, -1)
    at = np.where(any_det, best, np.argmax(flat, axis=-1))
    peak = np.where(any_det, np.take_along_axis(flat, at[..., None], -1)[..., 0], np.nan)
    thr = np.take_along_axis(eta.reshape(flat.shape), at[..., None], -1)[..., 0]
    return Decisions(cell, classify(cell, sc), peak, thr, detected)


def bs_detection(maps: np.ndarray, regions: MapRegions, beta_th: float,
                 true_index: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The BS's own test (paper §V): D_BS(true) > mean + beta_th std over Omega \\ (G_true u G_dum).

    The background estimate leaves out both guards: the BS knows where it planted the dummy.
    (Theta_BS in the optimiser keeps the paper's eq., a threshold over Omega \\ G_true.)
    Returns (detected (...,) bool, threshold (...,)).
    """
    eta = threshold(maps, regions.off_both, beta_th)
    return maps[..., true_index[0], true_index[1]] > eta, eta
