"""The run in standard ROS message types (no rclpy here): what the `viz` node publishes for RViz,
Foxglove and PlotJuggler beside the project's own ``maisac_msgs`` topics (docs/ros.md, the
README's "Standard tools" section).

Each function returns a message as nested values (`maisac_ros.wire.cdr.encode` takes them, a
MarkerArray's points as (n, 3) arrays; `encode` makes their CDR bytes with the installed standard
definitions), so a test, a bag and the node see the same message:

* `map_images`: a DD map (delay rows x Doppler columns, row 0 = delay bin 0) as two
  ``sensor_msgs/msg/Image``: ``32FC1``, the map in dB normalised to its own peak and floored
  1 dB below the scale (`maisac_ros.viz.colour_scale.to_db`, as ``maisac plot-maps``), and
  ``rgb8``, the same dB through the maps' colour scale (`colour_scale.colour_mapped`: plot-maps'
  colour map on [-30, 0] dB), each cell a `CELL_PX` x `CELL_PX` block, the true bin framed red
  and the dummy bin white (plot-maps' marks).
* `scene_markers`: the scene as one ``visualization_msgs/msg/MarkerArray`` in metres, frame
  `FRAME_ID` (`SceneFrame`: the BS, the Tx/Rx regions, each antenna's position at each pulse
  and its trajectory over the CPI, the target, Eve's grid and her actual position, the users,
  and each Eve detector's decision as a coloured sphere above Eve, `DECISION_COLOURS`).
* `float64_array`, `float64`, `int32`: the numeric topics (``std_msgs``); `decision_code`:
  an Eve detector's outcome as the number of /maisac/viz/eve/<label>/decision.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from maisac_ros.config import Scenario
from maisac_ros.model.geometry import Regions
from maisac_ros.viz.colour_scale import colour_mapped, to_db
from maisac_ros.wire.messages import installed, sim_stamp
from maisac_ros.wire.tree_writer import TreeWriter, encode_tree

__all__ = [
    'CELL_PX',
    'DECISION_CODES',
    'DECISION_COLOURS',
    'DUMMY_RGB',
    'FRAME_ID',
    'IMAGE_TYPE',
    'MARKER_ARRAY_TYPE',
    'TRUE_RGB',
    'SceneEncoder',
    'SceneFrame',
    'decision_code',
    'encode',
    'float64',
    'float64_array',
    'image_32fc1',
    'image_rgb8',
    'int32',
    'map_db',
    'map_images',
    'marked_rgb',
    'scene_markers',
]

#: The frame of every stamped standard message: one fixed frame, nothing to set up in a viewer.
FRAME_ID = 'map'
IMAGE_TYPE = 'sensor_msgs/msg/Image'
MARKER_ARRAY_TYPE = 'visualization_msgs/msg/MarkerArray'
#: Pixels per DD cell (each side) of the rgb8 image.
CELL_PX = 12
#: The frame width of a marked bin [pixels].
MARK_PX = 2
#: plot-maps' marks (`maisac_ros.viz.figures.draw_dd_map`): the true bin red, the dummy bin white.
TRUE_RGB = (255, 0, 0)
DUMMY_RGB = (255, 255, 255)

#: /maisac/viz/eve/<label>/decision: 0 another bin, 1 the true target bin, 2 the dummy bin;
#: -1 no detection (outcome ``none``).
DECISION_CODES = {'other': 0, 'true': 1, 'dummy': 2, 'none': -1}
#: The colour of a decision on Eve (RGBA, 0..1): true red (she found the target), dummy white
#: (deceived), other grey, none black.
DECISION_COLOURS = {
    'true': (1.0, 0.1, 0.1, 1.0),
    'dummy': (1.0, 1.0, 1.0, 1.0),
    'other': (0.55, 0.55, 0.55, 1.0),
    'none': (0.0, 0.0, 0.0, 1.0),
}

# scene colours (RGBA, 0..1), as the rerun view's
_BS, _TARGET, _DL, _UL = (0.31, 0.63, 1.0, 1.0), (1.0, 0.31, 0.31, 1.0), (0.31, 0.86, 0.47, 1.0), (0.9, 0.78, 0.24, 1.0)
_GRID, _EVE, _TX, _RX = (0.67, 0.67, 0.67, 1.0), (0.78, 0.24, 0.86, 1.0), (1.0, 0.55, 0.0, 1.0), (0.0, 0.75, 1.0, 1.0)
_TEXT = (1.0, 1.0, 1.0, 1.0)

# marker types and actions (visualization_msgs/msg/Marker constants)
SPHERE, LINE_STRIP, SPHERE_LIST, TEXT_VIEW_FACING = 2, 4, 7, 9
ADD, DELETEALL = 0, 3


def encode(msg_type: str, value: Mapping[str, Any]) -> bytes:
    """CDR bytes of a message of the installed (standard) definitions, from nested values
    (`maisac_ros.wire.tree_writer.encode_tree`)."""
    return encode_tree(installed.definitions, msg_type, value)


def _header(stamp_s: float, frame_id: str = FRAME_ID) -> dict[str, Any]:
    sec, nanosec = sim_stamp(stamp_s)  # as the maisac_msgs headers are stamped
    return {'stamp': {'sec': sec, 'nanosec': nanosec}, 'frame_id': frame_id}


# ------------------------------------------------------------------------------------ maps
def map_db(power: np.ndarray) -> np.ndarray:
    """(D, F) linear power -> (D, F) float32 dB normalised to the map's peak, floored at 1 dB
    below the colour scale (``maisac plot-maps``' normalisation, `colour_scale.to_db`); a map
    with no positive power is all floor."""
    p = np.asarray(power, float)
    peak = float(np.max(p)) if p.size else 0.0
    if not peak > 0:
        return to_db(np.zeros_like(p), 1.0).astype(np.float32)
    return to_db(p, peak).astype(np.float32)


@lru_cache(maxsize=8)
def _pixel_plan(shape: tuple[int, int], true_index: tuple[int, int], dummy_index: tuple[int, int], cell_px: int):
    """(H, W) cell of each pixel (row-major flat index), and the pixels of the two frames."""
    n_d, n_f = shape
    rows, cols = np.divmod(np.arange(n_d * cell_px * n_f * cell_px), n_f * cell_px)
    cell = (rows // cell_px) * n_f + cols // cell_px
    inner_r, inner_c = rows % cell_px, cols % cell_px
    edge = (np.minimum(inner_r, cell_px - 1 - inner_r) < MARK_PX) | (
        np.minimum(inner_c, cell_px - 1 - inner_c) < MARK_PX
    )
    frames = [np.flatnonzero(edge & (cell == di * n_f + fi)) for di, fi in (true_index, dummy_index)]
    return cell, frames


def marked_rgb(
    db: np.ndarray, true_index: tuple[int, int], dummy_index: tuple[int, int], cell_px: int = CELL_PX
) -> np.ndarray:
    """(D, F) dB -> (D cell_px, F cell_px, 3) uint8: the maps' colour scale, each cell a block,
    a `MARK_PX` frame inside the true bin's block (`TRUE_RGB`) and the dummy bin's (`DUMMY_RGB`)."""
    db = np.asarray(db)
    cell, frames = _pixel_plan(db.shape, tuple(true_index), tuple(dummy_index), cell_px)
    rgb = colour_mapped(db).reshape(-1, 3)[cell]
    for pixels, colour in zip(frames, (TRUE_RGB, DUMMY_RGB), strict=True):
        rgb[pixels] = colour
    return rgb.reshape(db.shape[0] * cell_px, db.shape[1] * cell_px, 3)


def image_32fc1(values: np.ndarray, stamp_s: float, frame_id: str = FRAME_ID) -> dict[str, Any]:
    """A (H, W) array as a ``32FC1`` Image (little-endian float32, rows top first)."""
    a = np.ascontiguousarray(values, dtype='<f4')
    h, w = a.shape
    return {
        'header': _header(stamp_s, frame_id),
        'height': h,
        'width': w,
        'encoding': '32FC1',
        'is_bigendian': 0,
        'step': 4 * w,
        'data': np.frombuffer(a.tobytes(), np.uint8),
    }


def image_rgb8(rgb: np.ndarray, stamp_s: float, frame_id: str = FRAME_ID) -> dict[str, Any]:
    """A (H, W, 3) uint8 array as an ``rgb8`` Image (rows top first)."""
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = a.shape
    return {
        'header': _header(stamp_s, frame_id),
        'height': h,
        'width': w,
        'encoding': 'rgb8',
        'is_bigendian': 0,
        'step': 3 * w,
        'data': a.reshape(-1),
    }


def map_images(power: np.ndarray, sc: Scenario, stamp_s: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """(32FC1 Image, rgb8 Image) of one DD map (D, F) [W]: its dB (`map_db`) and the same
    colour-mapped with the true and dummy bins marked (`marked_rgb`)."""
    db = map_db(power)
    return image_32fc1(db, stamp_s), image_rgb8(marked_rgb(db, sc.true_index, sc.dummy_index), stamp_s)


# ---------------------------------------------------------------------------------- numbers
def float64_array(values: Sequence[float] | np.ndarray, label: str) -> dict[str, Any]:
    """A ``std_msgs/msg/Float64MultiArray`` of one dimension named ``label``."""
    a = np.asarray(values, float).reshape(-1)
    return {'layout': {'dim': [{'label': label, 'size': a.size, 'stride': a.size}], 'data_offset': 0}, 'data': a}


def float64(value: float) -> dict[str, Any]:
    """A ``std_msgs/msg/Float64``."""
    return {'data': float(value)}


def int32(value: int) -> dict[str, Any]:
    """A ``std_msgs/msg/Int32``."""
    return {'data': int(value)}


def decision_code(outcome: str) -> int:
    """An Eve detector's outcome ('true' | 'dummy' | 'other' | 'none') -> `DECISION_CODES`;
    an unknown word counts as another bin."""
    return DECISION_CODES.get(str(outcome), DECISION_CODES['other'])


# ------------------------------------------------------------------------------------ scene
@dataclass(frozen=True)
class SceneFrame:
    """What the scene shows during one CPI, in metres (x, y, z), the BS at the origin.

    tx, rx : (L, N_tx, 3), (L, N_rx, 3) each antenna's position at each pulse (the design's
        trajectory of the CPI); None: no design yet
    regions : the design's C_t, C_r (`maisac_ros.model.geometry.regions_for`), or None
    target, eve : (3,); eve None: not known yet
    dl_users, ul_users, eve_grid : (K_dl, 3), (K_ul, 3), (N_E, 3)
    decisions : Eve label -> outcome of the CPI ('true' | 'dummy' | 'other' | 'none')
    """

    stamp_s: float
    target: np.ndarray
    dl_users: np.ndarray
    ul_users: np.ndarray
    eve_grid: np.ndarray
    eve: np.ndarray | None = None
    tx: np.ndarray | None = None
    rx: np.ndarray | None = None
    regions: Regions | None = None
    decisions: Mapping[str, str] = field(default_factory=dict)


def _point(p: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {'x': float(p[0]), 'y': float(p[1]), 'z': float(p[2]) if len(p) > 2 else 0.0}


def _colour(rgba: Sequence[float]) -> dict[str, float]:
    return dict(zip(('r', 'g', 'b', 'a'), (float(c) for c in rgba), strict=True))


def _marker(
    header: dict,
    ns: str,
    id_: int,
    type_: int,
    colour: Sequence[float],
    scale: float | tuple[float, float, float],
    *,
    position: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    points: np.ndarray | None = None,
    text: str = '',
) -> dict[str, Any]:
    sx, sy, sz = (scale, scale, scale) if isinstance(scale, (int, float)) else scale
    marker: dict[str, Any] = {
        'header': header,
        'ns': ns,
        'id': id_,
        'type': type_,
        'action': ADD,
        'pose': {'position': _point(position), 'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
        'scale': {'x': float(sx), 'y': float(sy), 'z': float(sz)},
        'color': _colour(colour),
    }
    if points is not None:
        marker['points'] = np.asarray(points, float).reshape(-1, 3)  # geometry_msgs/Point rows
    if text:
        marker['text'] = text
    return marker


def _rectangle(x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> np.ndarray:
    return np.array([[x_lo, y_lo, 0], [x_hi, y_lo, 0], [x_hi, y_hi, 0], [x_lo, y_hi, 0], [x_lo, y_lo, 0]], float)


#: Sizes [m]: scene objects, Eve's grid points, antennas, lines, labels.
_SCENE_M, _GRID_M, _ANTENNA_M, _LINE_M, _TEXT_M = 0.5, 0.15, 0.006, 0.002, 0.4


def _eve_markers(frame: SceneFrame, h: dict) -> list[dict[str, Any]]:
    """Eve where she is, and every detector's decision above her (the part that changes per CPI)."""
    if frame.eve is None:
        return []
    eve = np.asarray(frame.eve, float)
    out = [_marker(h, 'eve', 0, SPHERE, _EVE, _SCENE_M, position=eve)]
    for i, (label, outcome) in enumerate(sorted(frame.decisions.items())):
        above = eve + np.array([0.0, 0.0, (i + 1) * 0.6])
        colour = DECISION_COLOURS.get(outcome, DECISION_COLOURS['other'])
        out.append(_marker(h, 'eve_decision', i, SPHERE, colour, 0.4, position=above))
        text_at = above + np.array([0.0, 0.0, 0.3])
        out.append(_marker(h, 'eve_decision_label', i, TEXT_VIEW_FACING, _TEXT, _TEXT_M, position=text_at,
                           text=f'{label}: {outcome}'))  # fmt: skip
    return out


def _fixed_markers(frame: SceneFrame, h: dict) -> list[dict[str, Any]]:
    """Everything but Eve and the decisions: the scene, the regions and the antennas."""
    out = [{'header': h, 'ns': 'clear', 'id': 0, 'action': DELETEALL}]
    add = out.append
    add(_marker(h, 'bs', 0, SPHERE, _BS, _SCENE_M))
    add(_marker(h, 'target', 0, SPHERE, _TARGET, _SCENE_M, position=frame.target))
    add(_marker(h, 'dl_users', 0, SPHERE_LIST, _DL, _SCENE_M, points=frame.dl_users))
    add(_marker(h, 'ul_users', 0, SPHERE_LIST, _UL, _SCENE_M, points=frame.ul_users))
    add(_marker(h, 'eve_grid', 0, SPHERE_LIST, _GRID, _GRID_M, points=frame.eve_grid))
    if frame.regions is not None:
        for key, reg, colour in (('tx', frame.regions.tx, _TX), ('rx', frame.regions.rx, _RX)):
            outline = _rectangle(reg.x_lo, reg.x_hi, reg.y_lo, reg.y_hi)
            add(_marker(h, f'region_{key}', 0, LINE_STRIP, colour, (_LINE_M, 0.0, 0.0), points=outline))
    for key, positions, colour in (('tx', frame.tx, _TX), ('rx', frame.rx, _RX)):
        if positions is None:
            continue
        per_antenna = np.swapaxes(np.asarray(positions, float), 0, 1)  # (N, L, 3)
        for n, path in enumerate(per_antenna):
            add(_marker(h, f'antenna_{key}', n, SPHERE_LIST, colour, _ANTENNA_M, points=path))
            add(_marker(h, f'trajectory_{key}', n, LINE_STRIP, colour, (_LINE_M / 2, 0.0, 0.0), points=path))
    return out


def scene_markers(frame: SceneFrame) -> dict[str, Any]:
    """The scene of one CPI as a ``visualization_msgs/msg/MarkerArray`` (frame `FRAME_ID`, metres).

    Markers by namespace (``ns``; ``id`` numbers the members), in this order: ``clear``
    (DELETEALL first: the previous CPI's markers go), ``bs``, ``target``, ``dl_users``,
    ``ul_users``, ``eve_grid`` (SPHERE_LIST), ``region_tx`` / ``region_rx`` (LINE_STRIP outlines
    of C_t, C_r), ``antenna_tx`` / ``antenna_rx`` (id = antenna: a SPHERE_LIST of its L
    positions, one per pulse) and ``trajectory_tx`` / ``trajectory_rx`` (id = antenna: a
    LINE_STRIP through them); last ``eve`` (her actual position) and, per Eve detector (sorted by
    label), ``eve_decision`` (a sphere stacked above her, `DECISION_COLOURS`) and
    ``eve_decision_label`` (its label and outcome).
    """
    h = _header(frame.stamp_s)
    return {'markers': _fixed_markers(frame, h) + _eve_markers(frame, h)}


class SceneEncoder:
    """`encode` of `scene_markers`, the same bytes, with the part before Eve written once per
    ``fixed_key`` (the design and the scene's positions): a CPI then costs only Eve's markers, and
    nothing when Eve and the decisions are those of an earlier CPI with the same key."""

    def __init__(self) -> None:
        self._key: Any = None
        self._fixed: tuple[TreeWriter, int] | None = None
        self._whole: dict[tuple, bytes] = {}  # (Eve, decisions) -> the message, for the current key

    def encode(self, frame: SceneFrame, fixed_key: Any) -> bytes:
        h = _header(frame.stamp_s)
        marker = MARKER_ARRAY_TYPE.replace('MarkerArray', 'Marker')
        if self._fixed is None or self._key != (fixed_key, frame.stamp_s):
            writer = TreeWriter(installed.definitions)
            fixed = _fixed_markers(frame, h)
            writer.u32(0)  # the count, set below
            for m in fixed:
                writer.message(marker, m)
            self._key, self._fixed = (fixed_key, frame.stamp_s), (writer, len(fixed))
            self._whole.clear()
        eve = None if frame.eve is None else tuple(np.asarray(frame.eve, float).tolist())
        rest = (eve, tuple(sorted(frame.decisions.items())))
        known = self._whole.get(rest)
        if known is not None:  # the same Eve and decisions as an earlier CPI's (the common case)
            return known
        writer, n_fixed = self._fixed
        writer = writer.copy()
        tail = _eve_markers(frame, h)
        for m in tail:
            writer.message(marker, m)
        data = bytearray(writer.data())
        data[4:8] = (n_fixed + len(tail)).to_bytes(4, 'little')
        if len(self._whole) >= 64:
            self._whole.clear()
        self._whole[rest] = whole = bytes(data)
        return whole
