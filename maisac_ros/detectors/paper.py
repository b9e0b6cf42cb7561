"""The paper's detection rules (§V, docs/model.md §5-§6): Eve's threshold detector and the BS's test."""

from __future__ import annotations

import numpy as np

from maisac_ros.detectors.base import Detector
from maisac_ros.model.surrogates import MapRegions, threshold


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
    def for_eve(cls, regions: MapRegions, beta_th: float) -> PaperDetector:
        return cls(regions.off_both, beta_th)

    @classmethod
    def for_bs(cls, regions: MapRegions, beta_th: float) -> PaperDetector:
        """The BS's rule: the same threshold as Eve's, and nothing detected in the dummy's guard."""
        return cls(regions.off_both, beta_th, ignore=regions.dum_guard)

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eta = threshold(maps, self.off_mask, self.beta_th)[..., None, None]
        eta = np.broadcast_to(eta, maps.shape)
        detected = maps > eta
        if self.ignore is not None:
            detected &= ~self.ignore
        return detected, eta


def bs_detection(
    maps: np.ndarray, regions: MapRegions, beta_th: float, true_index: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """The BS's own test (paper §V): D_BS(true) > mean + beta_th std over Omega \\ (G_true u G_dum).

    The background estimate leaves out both guards: the BS knows where it planted the dummy.
    (Theta_BS in the optimiser keeps the paper's eq., a threshold over Omega \\ G_true.)
    Returns (detected (...,) bool, threshold (...,)).
    """
    eta = threshold(maps, regions.off_both, beta_th)
    return maps[..., true_index[0], true_index[1]] > eta, eta
