"""DD-map detectors: the interface plug-ins implement, the paper's rules, CFARs and the registry.

The public API for detector authors (a plug-in subclasses `Detector`; see
examples/custom_detector/): `Detector`, `Decisions`, `decide`, `classify`, `OUTCOMES`, and the
built-in `PaperDetector`.
"""

from maisac_ros.detectors.base import OUTCOMES, Decisions, Detector, classify, decide
from maisac_ros.detectors.paper import PaperDetector, bs_detection

__all__ = ['OUTCOMES', 'Decisions', 'Detector', 'PaperDetector', 'bs_detection', 'classify', 'decide']
