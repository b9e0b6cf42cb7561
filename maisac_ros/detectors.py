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
    """Eve's rule of the paper: cells above mean + beta_th std over Omega \\ (G_true u G_dum)."""
    name = 'paper'

    def __init__(self, off_mask: np.ndarray, beta_th: float):
        self.off_mask = np.asarray(off_mask, bool)
        self.beta_th = float(beta_th)

    @classmethod
    def for_eve(cls, regions: MapRegions, beta_th: float) -> 'PaperDetector':
        return cls(regions.eve_off, beta_th)

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eta = threshold(maps, self.off_mask, self.beta_th)[..., None, None]
        eta = np.broadcast_to(eta, maps.shape)
        return maps > eta, eta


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
    """The BS's own test: D_BS(true) > mean + beta_th std over Omega \\ G_true.

    Returns (detected (...,) bool, threshold (...,)).
    """
    eta = threshold(maps, regions.bs_off, beta_th)
    return maps[..., true_index[0], true_index[1]] > eta, eta
