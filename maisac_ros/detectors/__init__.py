"""DD-map detectors: the interface plug-ins implement, the paper's rules, CFARs and the registry.

The public API for detector authors (a plug-in subclasses `Detector`; see
examples/custom_detector/): `Detector`, `Decisions`, `decide`, `classify`, `OUTCOMES`, and the
built-in `PaperDetector`; `DetectorParam` declares a detector's parameters (``parameters``).
"""

from maisac_ros.detectors.base import OUTCOMES, Decisions, Detector, classify, decide
from maisac_ros.detectors.paper import PaperDetector, bs_detection
from maisac_ros.detectors.params import DetectorParam

__all__ = [
    'OUTCOMES',
    'Decisions',
    'Detector',
    'DetectorParam',
    'PaperDetector',
    'bs_detection',
    'classify',
    'decide',
]
