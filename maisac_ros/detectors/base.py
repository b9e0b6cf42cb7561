"""DD-map detectors: a small interface, the paper's rules (docs/model.md §6), and outcome classification.

A detector turns power maps (..., D, F) into a boolean map of detected cells and the
threshold it applied; `decide` picks the strongest detected cell (or none) and `classify`
names it against the scenario's true and dummy bins. Only the paper's rule may use knowledge of
the true/dummy bins (its threshold excludes their guards); every other detector must not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from maisac_ros.config import Scenario

OUTCOMES = ('true', 'dummy', 'other', 'none')


TRUE, DUMMY, OTHER, NONE = range(4)


class Detector:
    """Interface: subclasses set `name` and implement `detect`. Must be stateless between maps.

    ``parameters``: the constructor's keyword parameters as `maisac_ros.detectors.params.DetectorParam`
    (name, default, range), checked wherever they are given; None = read from the signature.
    """

    name = 'detector'
    parameters: ClassVar[tuple | None] = None

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """maps (..., D, F) linear power -> (detected (..., D, F) bool, threshold (..., D, F) float)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Decisions:
    """Per map (leading axes of the input): chosen cell (flat index, -1 = none), outcome code, etc."""

    cell: np.ndarray  # (...,) int, flat index d * F + f, or -1
    outcome: np.ndarray  # (...,) int index into OUTCOMES
    peak: np.ndarray  # (...,) power of the chosen cell (nan for none)
    threshold: np.ndarray  # (...,) threshold at the chosen cell (at the map maximum for none)
    detected: np.ndarray  # (..., D, F) bool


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
