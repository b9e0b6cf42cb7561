"""Topic names of the emulator graph — every node and test uses these constants.

All names are absolute (``/maisac/...``) so that nodes can be renamed or namespaced without
breaking the graph; remap them with ``--ros-args -r /maisac/pulse:=/other`` if needed. The QoS
of each topic is the constant of :mod:`maisac_ros.ros.qos` named beside it.
"""

from __future__ import annotations

PREFIX = '/maisac'

DESIGN = PREFIX + '/design'  # Design            DESIGN_QOS (latched)
PROBING_REFERENCE = PREFIX + '/probing_reference'  # ProbingReference  DESIGN_QOS (latched), one per CPI
DL_REFERENCE = PREFIX + '/dl_reference'  # DlReference       PULSE_QOS, one per CPI
PULSE = PREFIX + '/pulse'  # Pulse             PULSE_QOS
MA_STATE = PREFIX + '/ma_state'  # MAState           PULSE_QOS
OBS_BS = PREFIX + '/obs/bs'  # Observation       PULSE_QOS
OBS_EVE = PREFIX + '/obs/eve'  # Observation       PULSE_QOS
OBS_UE = PREFIX + '/obs/ue'  # Observation       PULSE_QOS (observer_index = k)
BS_DD_MAP = PREFIX + '/bs/dd_map'  # DDMap             REPORT_QOS
BS_DETECTION = PREFIX + '/bs/detection'  # Detection         REPORT_QOS
LINK_REPORT = PREFIX + '/link_report'  # LinkReport        REPORT_QOS
CPI_STATUS = PREFIX + '/cpi_status'  # CpiStatus         REPORT_QOS, one per consumer per CPI
READY = PREFIX + '/ready'  # std_msgs/String   DESIGN_QOS (latched), one per node
ACTIVITY = PREFIX + '/activity'  # NodeActivity      HEARTBEAT_QOS, ~2/s per node while it computes

PER_PULSE = (PULSE, MA_STATE, OBS_BS, OBS_EVE, OBS_UE)
PER_CPI = (BS_DD_MAP, BS_DETECTION, LINK_REPORT, CPI_STATUS)


#: The reference-channel Eve's label suffix (docs/model.md §9): ``paper_direct`` is the paper's
#: rule on the maps she forms with her direct-path samples instead of the probing code.
DIRECT_SUFFIX = '_direct'


def eve_label(detector: str, reference: str) -> str:
    """The name one Eve goes by (node ``eve_<label>``, namespace, league row): the detector for the
    paper's code-aware Eve, ``<detector>_direct`` for the reference-channel Eve."""
    return detector + DIRECT_SUFFIX if reference == 'direct' else detector


def split_eve_label(label: str) -> tuple[str, str | None]:
    """(detector, reference) of a label: ``paper_direct`` -> ('paper', 'direct'); ``paper`` ->
    ('paper', None), the reference left to the node (its ``eve_reference`` parameter)."""
    if label.endswith(DIRECT_SUFFIX) and len(label) > len(DIRECT_SUFFIX):
        return label[: -len(DIRECT_SUFFIX)], 'direct'
    return label, None


def eve_namespace(detector: str) -> str:
    """Namespace of one Eve detector's outputs (``detector`` is an `eve_label`): several detectors,
    and both Eves, run side by side on one stream."""
    if not detector or not detector.replace('_', '').isalnum():
        raise ValueError(f'detector name must be alphanumeric/underscore, got {detector!r}')
    return f'{PREFIX}/eve/{detector}'


def eve_dd_map(detector: str) -> str:
    """``/maisac/eve/<detector>/dd_map`` (DDMap, REPORT_QOS)."""
    return eve_namespace(detector) + '/dd_map'


def eve_detection(detector: str) -> str:
    """``/maisac/eve/<detector>/detection`` (Detection, REPORT_QOS)."""
    return eve_namespace(detector) + '/detection'
