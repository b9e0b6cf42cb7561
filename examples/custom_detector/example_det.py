"""Example plug-in detector: a cell is detected if its power exceeds the map's median by a ratio.

Like every non-paper detector it sees only the maps (no true/dummy bin). Registered through the
entry-point group ``maisac_ros.detectors`` (see pyproject.toml).
"""

from __future__ import annotations

import numpy as np

from maisac_ros.detectors import Detector, DetectorParam
from maisac_ros.errors import MaisacInputError


class PeakToMedianDetector(Detector):
    """Detect cells with power > ratio · median(map); `ratio_db` in dB (power)."""

    name = 'peak_to_median'
    #: checked wherever it is given: `maisac launch -p eve_peak_to_median.ratio_db=8`, `maisac
    #: league --param peak_to_median.ratio_db=8`, `eve_detector ... -p ratio_db:=8.0`
    parameters = (
        DetectorParam('ratio_db', 'number', 10.0, 'detect cells above the median by this ratio [dB]', lo=0.0),
    )

    def __init__(self, ratio_db: float = 10.0):
        ratio_db = float(ratio_db)
        if not np.isfinite(ratio_db):
            raise MaisacInputError('peak_to_median.ratio_db', 'a finite number', ratio_db)
        self.ratio_db = ratio_db

    def detect(self, maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        maps = np.asarray(maps, float)
        flat = maps.reshape(maps.shape[:-2] + (-1,))
        median = np.median(flat, axis=-1)[..., None, None]
        eta = np.broadcast_to(median * 10.0 ** (self.ratio_db / 10.0), maps.shape)
        return maps > eta, eta
