"""Topic names of the emulator graph — every node and test uses these constants.

All names are absolute (``/maisac/...``) so that nodes can be renamed or namespaced without
breaking the graph; remap them with ``--ros-args -r /maisac/pulse:=/other`` if needed. Each
topic's type and QoS are in the graph's table (`maisac_ros.graph.description.TOPICS`).
"""

from __future__ import annotations

PREFIX = '/maisac'

DESIGN = PREFIX + '/design'
PROBING_REFERENCE = PREFIX + '/probing_reference'
DL_REFERENCE = PREFIX + '/dl_reference'
PULSE = PREFIX + '/pulse'
MA_STATE = PREFIX + '/ma_state'
#: The world's antenna positions per pulse (docs/model.md §11), beside the design's on MA_STATE: the
#: channel publishes them only when the world moves the antennas (port grid, bias, jitter).
WORLD_MA_STATE = PREFIX + '/world/ma_state'
OBS_BS = PREFIX + '/obs/bs'
OBS_EVE = PREFIX + '/obs/eve'
OBS_UE = PREFIX + '/obs/ue'
BS_DD_MAP = PREFIX + '/bs/dd_map'
BS_DETECTION = PREFIX + '/bs/detection'
LINK_REPORT = PREFIX + '/link_report'
CPI_STATUS = PREFIX + '/cpi_status'
READY = PREFIX + '/ready'
ACTIVITY = PREFIX + '/activity'

#: The viz node's standard topics (sensor_msgs, visualization_msgs, std_msgs: RViz, Foxglove,
#: PlotJuggler); an Eve detector's under `viz_eve_namespace`.
VIZ_PREFIX = PREFIX + '/viz'
VIZ_BS_MAP_DB = VIZ_PREFIX + '/bs/map_db'
VIZ_BS_MAP_RGB = VIZ_PREFIX + '/bs/map_rgb'
VIZ_SCENE = VIZ_PREFIX + '/scene'
VIZ_DL_SINR_DB = VIZ_PREFIX + '/dl_sinr_db'
VIZ_PSI_E = VIZ_PREFIX + '/psi_e'

PER_PULSE = (PULSE, MA_STATE, OBS_BS, OBS_EVE, OBS_UE)

#: The CPI transport (``transport: cpi``, docs/ros.md "Transports"): each per-pulse stream as one
#: message per CPI (PulseCpi, MAStateCpi, ObservationCpi) on a topic of its own.
CPI_PREFIX = PREFIX + '/cpi'
CPI_TOPICS = {
    PULSE: CPI_PREFIX + '/pulse',
    MA_STATE: CPI_PREFIX + '/ma_state',
    WORLD_MA_STATE: CPI_PREFIX + '/world/ma_state',
    OBS_BS: CPI_PREFIX + '/obs/bs',
    OBS_EVE: CPI_PREFIX + '/obs/eve',
    OBS_UE: CPI_PREFIX + '/obs/ue',
}
#: A CPI topic -> the per-pulse topic whose CPIs it carries.
PULSE_TOPICS = {cpi: pulse for pulse, cpi in CPI_TOPICS.items()}


def transported(topic: str, transport: str) -> str:
    """The topic that carries ``topic``'s messages in ``transport`` (``pulse`` | ``cpi``)."""
    return CPI_TOPICS.get(topic, topic) if transport == 'cpi' else topic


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
    """``/maisac/eve/<detector>/dd_map`` (DDMap)."""
    return eve_namespace(detector) + '/dd_map'


def eve_detection(detector: str) -> str:
    """``/maisac/eve/<detector>/detection`` (Detection)."""
    return eve_namespace(detector) + '/detection'


def viz_eve_namespace(detector: str) -> str:
    """Namespace of the viz node's topics of one Eve (``detector`` is an `eve_label`):
    ``/maisac/viz/eve/<detector>`` (``map_db``, ``map_rgb``, ``decision``)."""
    return VIZ_PREFIX + eve_namespace(detector)[len(PREFIX) :]
