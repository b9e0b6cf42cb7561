"""What the `viz` node publishes, CPI by CPI, from what it receives (no rclpy here).

`StandardFeed` takes the graph's per-CPI results as arrays - each design (`design`), the BS's and
each Eve's DD map (`bs_map`, `eve_map`), each Eve detector's decision (`detection`), the DL users'
link report (`link_report`) - and returns the standard messages they make, as
``(topic, msg_type, CDR bytes)`` (`maisac_ros.viz.standard_topics`; topic names: `maisac_ros.graph.topics`,
docs/ros.md):

* per map: its ``map_db`` (32FC1) and ``map_rgb`` (rgb8) Images, at once;
* per Eve detector's decision: ``decision`` (Int32), at once;
* per link report: ``dl_sinr_db`` (Float64MultiArray, 10 log10 of the measured SINR per DL user);
* once per CPI, when every Eve detector's decision of it is in and its design is known (named by
  the CPI's link report or maps): the ``scene`` (MarkerArray: the design's trajectories of the
  CPI, the scene as it has moved by then, Eve where the channel put her, every decision as a
  colour on her) and ``psi_e`` (Float64, the design's Psi_E from its metrics).

The scene's markers carry stamp 0 (drawn at once in the fixed frame, no transform lookup at a
time); the part of the scene before Eve is encoded once per design (`standard_topics.SceneEncoder`),
while the scene does not move. A topic nobody subscribes to gets nothing built (``watched``).
`shown` counts what went out per topic (or would have, to a subscriber); `complete_through(n)`
says whether everything of CPIs 0 .. n-1 did. The scene needs no map: the node takes the DD maps
(the largest messages, built only while subscribed) only while someone watches their images.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from maisac_ros.config import Config
from maisac_ros.graph import topics
from maisac_ros.model.geometry import regions_for
from maisac_ros.model.scene import SceneMotion
from maisac_ros.viz import standard_topics as st

__all__ = ['Outgoing', 'StandardFeed']

#: (topic, msg_type, CDR bytes)
Outgoing = tuple[str, str, bytes]

FLOAT64 = 'std_msgs/msg/Float64'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
INT32 = 'std_msgs/msg/Int32'


@dataclass
class _DesignView:
    p_tx: np.ndarray  # (L, N_tx, 3)
    p_rx: np.ndarray  # (L, N_rx, 3)
    rho: float
    psi_e: float


@dataclass
class _Cpi:
    design_id: str = ''
    outcomes: dict[str, str] = field(default_factory=dict)
    scene_sent: bool = False


class StandardFeed:
    """The viz node's core (module docstring).

    Parameters
    ----------
    config : the scenario (axes, true/dummy bins, the scene at CPI 0, Eve's grid)
    labels : the Eve labels (`maisac_ros.graph.topics.eve_label`) whose maps and decisions it shows
    motion : the scene's motion (the channel's: `maisac_ros.model.scene.SceneMotion`)
    eve_start_m : (3,) Eve's actual position at CPI 0 [m] (the channel's:
        `maisac_ros.model.scene.eve_start`)
    watched : topic -> whether anyone subscribes to it now (the node's publishers); a message of
        a topic nobody watches is not built (as the DD maps, the largest per-CPI messages, are
        built only while subscribed), but counts as shown: nobody missed it. Default: all.
    """

    def __init__(
        self,
        config: Config,
        labels: Sequence[str],
        motion: SceneMotion,
        eve_start_m: Sequence[float] | np.ndarray,
        watched: Callable[[str], bool] | None = None,
    ) -> None:
        self.config = config
        self.watched = watched or (lambda topic: True)
        self.labels = list(labels)
        self.motion = motion
        self.eve_start_m = np.asarray(eve_start_m, float)
        self.designs: dict[str, _DesignView] = {}
        self.cpis: dict[int, _Cpi] = {}
        self.shown: dict[str, int] = {}
        self.shown_cpis: dict[str, set[int]] = {}
        self._scenes = st.SceneEncoder()
        self._eve_topics = {
            label: {leaf: f'{topics.viz_eve_namespace(label)}/{leaf}' for leaf in ('map_db', 'map_rgb', 'decision')}
            for label in self.labels
        }

    # --- inputs ---------------------------------------------------------------------------
    def design(
        self, design_id: str, p_tx: np.ndarray, p_rx: np.ndarray, rho: float, metrics: Mapping
    ) -> list[Outgoing]:
        """A design (its trajectories (L, N, 3) [m], rho, its metrics with ``psi_eve``); the
        scenes of CPIs that waited for it."""
        if design_id in self.designs:
            return []
        psi = metrics.get('psi_eve')
        self.designs[design_id] = _DesignView(
            np.asarray(p_tx, float), np.asarray(p_rx, float), float(rho), float(psi) if psi is not None else np.nan
        )
        while len(self.designs) > 64:
            self.designs.pop(next(iter(self.designs)))
        out: list[Outgoing] = []
        for cpi in sorted(self.cpis):
            out += self._maybe_scene(cpi)
        return out

    def bs_map(self, cpi: int, power: np.ndarray, stamp_s: float, design_id: str) -> list[Outgoing]:
        """The BS's DD map (D, F) [W] of a CPI: its two Images."""
        row = self._row(cpi)
        row.design_id = row.design_id or design_id
        return self._images(topics.VIZ_BS_MAP_DB, topics.VIZ_BS_MAP_RGB, cpi, power, stamp_s)

    def eve_map(self, label: str, cpi: int, power: np.ndarray, stamp_s: float, design_id: str) -> list[Outgoing]:
        """One Eve's DD map (D, F) [W] of a CPI: its two Images, and the CPI's scene if it was
        waiting for its design's name."""
        names = self._eve_topics[label]
        row = self._row(cpi)
        row.design_id = row.design_id or design_id
        out = self._images(names['map_db'], names['map_rgb'], cpi, power, stamp_s)
        return out + self._maybe_scene(cpi)

    def detection(self, label: str, cpi: int, outcome: str) -> list[Outgoing]:
        """One Eve detector's decision of a CPI: its Int32, and the CPI's scene if it was waiting."""
        self._row(cpi).outcomes[label] = str(outcome)
        code = st.decision_code(outcome)
        out = self._out(self._eve_topics[label]['decision'], INT32, lambda: st.int32(code), cpi)
        return out + self._maybe_scene(cpi)

    def link_report(self, cpi: int, sinr_dl_measured: np.ndarray, design_id: str) -> list[Outgoing]:
        """The DL users' measured SINR (K_dl,) [linear] of a CPI: its dB per user (NaN for every
        user when it is empty: no estimate, a gap in a plot); and the CPI's scene if it was waiting
        for its design's name."""
        row = self._row(cpi)
        row.design_id = row.design_id or design_id
        sinr = np.asarray(sinr_dl_measured, float)
        if sinr.size == 0:
            sinr = np.full(self.config.scenario.k_dl, np.nan)
        with np.errstate(divide='ignore', invalid='ignore'):
            db = 10 * np.log10(sinr)
        out = self._out(topics.VIZ_DL_SINR_DB, FLOAT64_ARRAY, lambda: st.float64_array(db, 'dl_user'), cpi)
        return out + self._maybe_scene(cpi)

    # --- bookkeeping ------------------------------------------------------------------------
    def complete_through(self, n_cpis: int, images: bool = True) -> bool:
        """True once every message of CPIs 0 .. n_cpis-1 went out (its decisions, scene, Psi_E,
        DL SINR; with ``images`` its maps' images too)."""
        need = [topics.VIZ_SCENE, topics.VIZ_PSI_E, topics.VIZ_DL_SINR_DB]
        need += [names['decision'] for names in self._eve_topics.values()]
        if images:
            need += [topics.VIZ_BS_MAP_DB, topics.VIZ_BS_MAP_RGB]
            need += [names[leaf] for names in self._eve_topics.values() for leaf in ('map_db', 'map_rgb')]
        wanted = set(range(n_cpis))
        return all(wanted <= self.shown_cpis.get(topic, set()) for topic in need)

    def _row(self, cpi: int) -> _Cpi:
        row = self.cpis.get(cpi)
        if row is None:
            row = self.cpis[cpi] = _Cpi()
            while len(self.cpis) > 256:  # a CPI that never completes does not stay forever
                self.cpis.pop(min(self.cpis))
        return row

    def _out(self, topic: str, msg_type: str, value: Callable[[], Mapping], cpi: int) -> list[Outgoing]:
        """[the message of ``value()``], or [] when nobody watches ``topic`` (counted either way)."""
        self._count(topic, cpi)
        return [(topic, msg_type, st.encode(msg_type, value()))] if self.watched(topic) else []

    def _count(self, topic: str, cpi: int) -> None:
        self.shown[topic] = self.shown.get(topic, 0) + 1
        self.shown_cpis.setdefault(topic, set()).add(int(cpi))

    def _images(self, db_topic: str, rgb_topic: str, cpi: int, power: np.ndarray, stamp_s: float) -> list[Outgoing]:
        sc = self.config.scenario
        out = self._out(db_topic, st.IMAGE_TYPE, lambda: st.image_32fc1(st.map_db(power), stamp_s), cpi)
        rgb = lambda: st.image_rgb8(st.marked_rgb(st.map_db(power), sc.true_index, sc.dummy_index), stamp_s)  # noqa: E731
        return out + self._out(rgb_topic, st.IMAGE_TYPE, rgb, cpi)

    def _maybe_scene(self, cpi: int) -> list[Outgoing]:
        row = self.cpis.get(cpi)
        if row is None or row.scene_sent or not set(self.labels) <= set(row.outcomes):
            return []
        design = self.designs.get(row.design_id)
        if design is None:
            return []  # its design's name (link report, maps) or the design is on its way
        row.scene_sent = True
        for old in [k for k in self.cpis if k < cpi - 64]:
            del self.cpis[old]
        psi = self._out(topics.VIZ_PSI_E, FLOAT64, lambda: st.float64(design.psi_e), cpi)
        self._count(topics.VIZ_SCENE, cpi)
        if not self.watched(topics.VIZ_SCENE):
            return psi
        sc = self.motion.config_at(self.config, cpi).scenario
        eve = self.motion.eve_at(self.eve_start_m, cpi)
        frame = st.SceneFrame(
            stamp_s=0.0,
            target=sc.target_m,
            dl_users=sc.dl_users_m,
            ul_users=sc.ul_users_m,
            eve_grid=sc.eve_grid_m,
            eve=eve,
            tx=design.p_tx,
            rx=design.p_rx,
            regions=regions_for(design.rho, self.config.geometry) if design.rho > 0 else None,
            decisions=dict(row.outcomes),
        )
        fixed = (row.design_id, None if self.motion.static else cpi)  # what the part before Eve depends on
        return [(topics.VIZ_SCENE, st.MARKER_ARRAY_TYPE, self._scenes.encode(frame, fixed)), *psi]
