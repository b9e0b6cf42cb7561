"""rerun logging of the emulator's messages (no rclpy here): one core for the `rerun_viz` node
and for ``maisac view BAG`` (offline, from a recorded MCAP).

`RerunLogger.log_message(msg_type, msg, topic)` takes a maisac_msgs message as `maisac_ros.wire.dynamic`
decodes it - from a bag (`maisac view`) or from the live graph's bytes (the `rerun_viz` node):
fields as attributes, arrays as lists - and logs it on two timelines: ``cpi`` (sequence) and ``sim``
(simulated time from the header stamp, seconds).

Entities (the default blueprint `default_blueprint` lays them out in four columns):

* ``scene/*``      BS, target, DL/UL users, Eve grid (static, from the config), actual Eve
                    (the grid index of Eve's DD map; its Observation position), metres, x-y.
* ``antennas/*``   Tx/Rx regions C_t, C_r of the design in force (Boxes2D), Tx/Rx antenna
                    positions per pulse (MAState), the design's trajectories (LineStrips2D); with a
                    world that moves the antennas (docs/model.md §11) ``antennas/world_{tx,rx}``:
                    where they really were, per pulse (/maisac/world/ma_state), beside the design's.
* ``world``        the world the signals go through next to the design's model, key by key
                    (TextDocument, markdown; static, from the config); ``scene/target_world`` and
                    ``scene/clutter`` where the world's target and scatterers are, when they differ.
* ``maps/bs``, ``maps/eve``, ``maps/eve_direct``  DD map per CPI (``eve_direct``: the
                    reference-channel Eve's, DDMap.reference 'direct', docs/model.md §9):
                    ``power_db`` (Tensor, 10 log10 of the linear power, delay x Doppler) and
                    ``image`` (viridis on [-30, 0] dB normalised to the map's peak, delay 0 at the
                    bottom, like `maisac plot-maps`); static boxes at the true/dummy bins; the Eve
                    detectors' decided bins as points.
* ``decisions/eve/<detector>``, ``decisions/eve_direct/<detector>`` (the reference-channel
                    Eve's), ``decisions/bs``  outcome code per CPI (0 true, 1 dummy, 2 other,
                    3 none); ``decisions/bs_detected`` 1/0.
* ``observations/eve/reference_db/<index>``  Eve's direct-path reference power |r_E[l]|^2 [dB]
                    per pulse (Observation.reference), per Eve grid index.
* ``link/sinr_db/{measured,design_mean,design}/k<k>``  per-user DL SINR [dB] per CPI (LinkReport):
                    the measured per-pulse SINR averaged over the CPI, the design's closed form of
                    the same and the design's minimum over pulses (docs/model.md §10).
* ``optimizer/{objective,psi_eve,sinr_bs}``  metrics of the design in force, logged at every
                    CPI (Design.metrics_json; the objective is Phi of the scheme's last AO stage,
                    recomputed from the design's surrogates when the JSON has none).
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.graph import topics
from maisac_ros.model.geometry import regions_for
from maisac_ros.resources import project_root
from maisac_ros.storage.atomic import temporary_sibling
from maisac_ros.viz.colour_scale import DB_RANGE, colour_mapped
from maisac_ros.wire.cpi_batches import per_pulse_messages

__all__ = [
    'DB_FLOOR',
    'RerunLogger',
    'VizStats',
    'default_blueprint',
    'make_recording',
    'map_image',
    'outcome_code',
    'view_bag',
    'world_table',
]

_log = logging.getLogger(__name__)

DB_FLOOR = DB_RANGE[0]  # bottom of the normalised dB colour scale (as maisac_ros.viz.figures)
APP_ID = 'maisac_ros'
#: The CPI transport's message types (docs/ros.md "Transports"): each is shown as its L per-pulse messages.
CPI_BATCHES = ('PulseCpi', 'MAStateCpi', 'ObservationCpi')

# colours (RGB)
C_BS, C_TARGET, C_DL, C_UL = (80, 160, 255), (255, 80, 80), (80, 220, 120), (230, 200, 60)
C_GRID, C_EVE, C_TX, C_RX = (170, 170, 170), (200, 60, 220), (255, 140, 0), (0, 190, 255)
C_TRUE, C_DUMMY = (255, 60, 60), (255, 255, 255)
C_WORLD_TX, C_WORLD_RX, C_CLUTTER = (150, 75, 0), (0, 95, 140), (140, 140, 100)  # the world's: darker
DETECTOR_COLOURS = [
    (255, 255, 0),
    (255, 120, 0),
    (0, 255, 255),
    (255, 0, 255),
    (120, 255, 120),
    (255, 255, 255),
    (160, 120, 255),
]


def outcome_code(outcome: str) -> int:
    """'true' | 'dummy' | 'other' | 'none' -> 0..3 (index into detectors.OUTCOMES)."""
    try:
        return OUTCOMES.index(str(outcome))
    except ValueError:
        return OUTCOMES.index('other')


def map_image(power: np.ndarray) -> np.ndarray:
    """(D, F) linear power -> (D, F, 3) uint8 RGB: dB normalised to the peak on [-30, 0] dB,
    the maps' colour map (`maisac_ros.viz.colour_scale`), rows flipped so delay index 0 is the
    bottom row."""
    p = np.asarray(power, float)
    peak = float(np.max(p)) if p.size else 0.0
    with np.errstate(divide='ignore'):
        db = 10 * np.log10(np.maximum(p, 0) / peak) if peak > 0 else np.full(p.shape, DB_FLOOR)
    return colour_mapped(db)[::-1]


def world_table(config: Config) -> str:
    """Markdown: each key of the world (docs/model.md §11) as the design's model has it and as the
    world has it, the impaired keys in bold. The world's Eve points (``eve_positions``) move only
    the Monte Carlo's Eve; the graph's Eve is the channel node's parameter."""
    w, sc = config.world, config.scenario
    on = set(w.impairments)

    def vec(v: np.ndarray) -> str:
        return '[' + ', '.join(f'{x:g}' for x in np.asarray(v, float)) + ']'

    moved = [
        f'port grid {w.port_pitch_m * 1e3:g} mm' if w.port_pitch_m > 0 else '',
        f'bias σ {w.position_bias_m * 1e3:g} mm per CPI' if w.position_bias_m > 0 else '',
        f'jitter σ {w.position_jitter_m * 1e3:g} mm per pulse' if w.position_jitter_m > 0 else '',
    ]
    amplitude = {0: 'steady', 1: 'Swerling 1 (per CPI)', 2: 'Swerling 2 (per pulse)'}
    rician = not math.isinf(w.rician_k_db)
    rows = [  # (key, the design's model, the world, impaired)
        ('antenna positions', "the design's", ', '.join(m for m in moved if m) or "the design's", w.moves_antennas),
        ('channels (CSI)', 'as believed', f'h + {w.csi_error:g} |h| n' if w.csi_error > 0 else 'as believed',
         'csi_error' in on),
        ('target [m]', vec(sc.target_m), vec(sc.target_m + w.target_offset_m), 'target_offset_m' in on),
        ('target amplitude', 'steady', amplitude[w.swerling], 'swerling' in on),
        ('clutter', 'none', f'{len(w.clutter)} scatterers' if w.clutter else 'none', 'clutter' in on),
        ('user links', 'LoS', f'Rician K = {w.rician_k_db:g} dB' if rician else 'LoS', rician),
        ('residual SI factor', f'{sc.rho_si:g}', f'{sc.rho_si if w.rho_si is None else w.rho_si:g}', 'rho_si' in on),
        ("Eve's carrier offset [Hz]", '0', f'{w.eve_cfo_hz:g}', 'eve_cfo_hz' in on),
        ("Eve's phase noise [rad/pulse]", '0', f'{w.eve_phase_noise_rad:g}', 'eve_phase_noise_rad' in on),
        ("Monte Carlo's Eve points", 'the grid', 'the grid' if w.eve_positions.kind == 'grid' else w.eve_positions.text,
         w.eve_positions.kind != 'grid'),
    ]  # fmt: skip
    head = "is the design model (the paper's ideal world)" if w.ideal else 'differs in: ' + ', '.join(w.impairments)
    lines = [
        '**The world** (of the config this view loaded) ' + head,
        '',
        '| | design model | world |',
        '|---|---|---|',
    ]
    lines += [f'| {f"**{key}**" if impaired else key} | {design} | {world} |' for key, design, world, impaired in rows]
    return '\n'.join(lines) + '\n'


def _arr(values: Any, dtype=float) -> np.ndarray:
    return np.asarray(list(values) if isinstance(values, (list, tuple)) else values, dtype=dtype)


def _stamp_s(msg: Any) -> float:
    st = msg.header.stamp
    return int(st.sec) + int(st.nanosec) * 1e-9


def _type_name(msg_type: str) -> str:
    return msg_type.rsplit('/', 1)[-1]


def rerun_cli_environment() -> dict[str, str]:
    """Environment for a spawned rerun viewer: config/data in the project, analytics off."""
    base = project_root() / '.rerun'
    config_home, data_home = base / 'config', base / 'data'
    (config_home / 'rerun').mkdir(parents=True, exist_ok=True)
    data_home.mkdir(parents=True, exist_ok=True)
    analytics = config_home / 'rerun' / 'analytics.json'
    if not analytics.is_file():
        analytics.write_text(json.dumps({'analytics_enabled': False}))
    return {'XDG_CONFIG_HOME': str(config_home), 'XDG_DATA_HOME': str(data_home)}


def make_recording(application_id: str = APP_ID, recording_id: str | None = None):
    """A new rerun RecordingStream (not the global one, so several can coexist)."""
    import rerun as rr

    return rr.RecordingStream(application_id, recording_id=recording_id)


def default_blueprint():
    """Four columns: scene + antennas + the world | BS map + Eve maps | decisions | link + optimiser;
    the time panel on the ``cpi`` timeline, following the latest CPI."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name='Scene (BS, target, users, Eve) [m]', origin='/scene'),
                rrb.Spatial2DView(name='Movable antennas per pulse [m]', origin='/antennas'),
                rrb.TextDocumentView(name='World vs design model', origin='/world'),
                row_shares=[1.0, 1.0, 0.45],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(
                    name='BS DD map [dB] (x Doppler [kHz], y delay)',
                    origin='/maps/bs',
                    contents=['$origin/image', '$origin/bins/**'],
                ),
                rrb.Spatial2DView(
                    name="Eve's DD map [dB] + detectors' decisions (kHz x delay)",
                    origin='/maps/eve',
                    contents=['$origin/image', '$origin/bins/**', '$origin/decision/**'],
                ),
                rrb.Spatial2DView(
                    name="Reference-channel Eve's DD map [dB] + decisions (kHz x delay)",
                    origin='/maps/eve_direct',
                    contents=['$origin/image', '$origin/bins/**', '$origin/decision/**'],
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name='Eve decisions (0 true, 1 dummy, 2 other, 3 none)', origin='/decisions/eve'),
                rrb.TimeSeriesView(name='Reference-channel Eve decisions', origin='/decisions/eve_direct'),
                rrb.TimeSeriesView(name="Eve's direct-path reference power [dB]", origin='/observations/eve'),
                rrb.TimeSeriesView(
                    name='BS detection (outcome code; detected 1/0)',
                    origin='/decisions',
                    contents=['$origin/bs', '$origin/bs_detected'],
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name='UE SINR [dB]', origin='/link'),
                rrb.TimeSeriesView(
                    name='Optimiser: objective (last AO stage)', origin='/optimizer', contents=['$origin/objective']
                ),
                rrb.TimeSeriesView(
                    name='Optimiser: Psi_E, SINR_BS',
                    origin='/optimizer',
                    contents=['$origin/psi_eve', '$origin/sinr_bs'],
                ),
            ),
            column_shares=[1.0, 1.0, 1.0, 1.0],
        ),
        # the data is on the cpi and sim timelines: open on cpi at its latest CPI (the viewer's own
        # default, log_time, would show the scene and the maps empty until one picks a timeline)
        rrb.TimePanel(timeline='cpi', play_state='following', state='collapsed'),
        collapse_panels=True,
    )


@dataclass
class VizStats:
    """What a logger has logged (for reports and tests)."""

    messages: int = 0
    ignored: int = 0
    per_type: dict[str, int] = field(default_factory=dict)
    cpis: set[int] = field(default_factory=set)
    maps: dict[str, set[int]] = field(default_factory=dict)  # 'bs' / 'eve' -> CPIs
    detections: dict[str, set[int]] = field(default_factory=dict)  # detector -> CPIs
    world_states: int = 0  # the world's antenna states shown (/maisac/world/ma_state)
    run_id: str | None = None  # the bag's run shown (storage/runs.py)
    other_runs: dict[str, int] = field(default_factory=dict)  # runs of the bag not shown -> messages

    def summary(self) -> dict[str, Any]:
        return {
            'run_id': self.run_id,
            'other_runs': dict(self.other_runs),
            'messages': self.messages,
            'ignored': self.ignored,
            'per_type': dict(self.per_type),
            'cpis': len(self.cpis),
            'maps': {k: len(v) for k, v in self.maps.items()},
            'world_states': self.world_states,
            'detections': {k: len(v) for k, v in self.detections.items()},
        }


class RerunLogger:
    """Logs maisac_msgs messages to a rerun recording (see the module docstring for entities).

    Parameters
    ----------
    config : Config          scenario (scene, grid axes, true/dummy bins, region geometry)
    recording : rerun.RecordingStream, optional   default: `make_recording()`
    """

    def __init__(self, config: Config, recording=None):
        import rerun as rr

        self.rr = rr
        self.config = config
        self.rec = recording if recording is not None else make_recording()
        self.stats = VizStats()
        self._detectors: list[tuple[str, str]] = []  # (whose maps: 'eve' | 'eve_direct', detector)
        self._design_metrics: dict[str, float] = {}
        self._design_traj: tuple[np.ndarray, np.ndarray] | None = None
        self._seen_ma_state = False
        self._eve_position: tuple[float, float] | None = None
        self._eve_positions: dict[int, tuple[float, float]] = {}
        self._eve_map_key: set[tuple[str, int, int]] = set()
        self._last_cpi = -1
        self._flipped: set[str] = set()
        self._log_static()

    # --- time and helpers -----------------------------------------------------------------

    def _time(self, cpi: int, t_s: float | None) -> None:
        self.rec.set_time('cpi', sequence=int(cpi))
        if t_s is not None and math.isfinite(t_s):
            self.rec.set_time('sim', duration=float(t_s))
        self.stats.cpis.add(int(cpi))
        if cpi > self._last_cpi:
            self._last_cpi = int(cpi)
            self._log_design_metrics()

    def _flip_y(self, path: str) -> None:
        """Metres with y up: the 2-D views draw y downwards (image convention), so every scene
        and antenna entity gets a static mirror transform (the view origin's own would be ignored)."""
        if path not in self._flipped:
            self._flipped.add(path)
            self.rec.log(path, self.rr.Transform3D(mat3x3=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), static=True)

    def _spatial(self, path: str, entity: Any, static: bool = False) -> None:
        self._flip_y(path)
        self.rec.log(path, entity, static=static)

    def _scalar(self, path: str, value: float) -> None:
        if value is not None and math.isfinite(float(value)):
            self.rec.log(path, self.rr.Scalars([float(value)]))

    def _cell_xy(self, di: int, fi: int) -> tuple[float, float]:
        """Pixel centre of DD cell (delay index di, Doppler index fi) in the flipped image."""
        n_d = self.config.scenario.delay_bins.size
        return fi + 0.5, (n_d - 1 - di) + 0.5

    # --- static scene -------------------------------------------------------------------------

    def _log_static(self) -> None:
        rr, sc = self.rr, self.config.scenario
        log = self.rec.log
        self._spatial(
            'scene/bs', rr.Points2D([[0.0, 0.0]], radii=0.35, colors=C_BS, labels='BS', show_labels=True), static=True
        )
        self._spatial(
            'scene/target',
            rr.Points2D(sc.target_m[None, :2], radii=0.35, colors=C_TARGET, labels='target', show_labels=True),
            static=True,
        )
        self._spatial(
            'scene/dl_users',
            rr.Points2D(
                sc.dl_users_m[:, :2],
                radii=0.3,
                colors=C_DL,
                labels=[f'DL {k}' for k in range(sc.k_dl)],
                show_labels=True,
            ),
            static=True,
        )
        self._spatial(
            'scene/ul_users',
            rr.Points2D(
                sc.ul_users_m[:, :2],
                radii=0.3,
                colors=C_UL,
                labels=[f'UL {j}' for j in range(sc.k_ul)],
                show_labels=True,
            ),
            static=True,
        )
        self._spatial('scene/eve_grid', rr.Points2D(sc.eve_grid_m[:, :2], radii=0.12, colors=C_GRID), static=True)
        world = self.config.world
        log('world', rr.TextDocument(world_table(self.config), media_type=rr.MediaType.MARKDOWN), static=True)
        if 'target_offset_m' in world.impairments:
            self._spatial(
                'scene/target_world',
                rr.Points2D(
                    (sc.target_m + world.target_offset_m)[None, :2],
                    radii=0.25,
                    colors=C_TARGET,
                    labels='target (world)',
                    show_labels=True,
                ),
                static=True,
            )
        if world.clutter:
            self._spatial(
                'scene/clutter',
                rr.Points2D(
                    np.array([s.position_m[:2] for s in world.clutter]),
                    radii=0.2,
                    colors=C_CLUTTER,
                    labels=[f'clutter {i}' for i in range(len(world.clutter))],
                ),
                static=True,
            )
        n_d, n_f = sc.delay_bins.size, sc.doppler_bins_hz.size
        tick = (200, 200, 200)
        for observer in ('bs', 'eve', 'eve_direct'):
            # axis ticks as labels beside the map: delay lags left, Dopplers below
            log(
                f'maps/{observer}/bins/axes',
                rr.Points2D(
                    [[-0.6, n_d - 1 - d + 0.5] for d in range(n_d)] + [[f + 0.5, n_d + 0.3] for f in range(n_f)],
                    radii=0.02,
                    colors=tick,
                    show_labels=True,
                    labels=[f'τ={int(v)}' for v in sc.delay_bins] + [f'{v / 1e3:.3g}' for v in sc.doppler_bins_hz],
                ),
                static=True,
            )
            boxes = [(sc.true_index, 'true', C_TRUE)]
            if observer != 'bs':
                boxes.append((sc.dummy_index, 'dummy', C_DUMMY))
            for (di, fi), label, colour in boxes:
                log(
                    f'maps/{observer}/bins/{label}',
                    rr.Boxes2D(
                        mins=[[fi, n_d - 1 - di]],
                        sizes=[[1, 1]],
                        colors=colour,
                        labels=label,
                        show_labels=True,
                        radii=0.04,
                    ),
                    static=True,
                )

    # --- dispatch -------------------------------------------------------------------------

    def log_message(self, msg_type: str, msg: Any, topic: str = '') -> bool:
        """Log one message (``topic`` where it came from: the world's MAStates are shown apart from
        the design's); returns False (and counts it as ignored) for types not shown."""
        name = _type_name(msg_type)
        if name in CPI_BATCHES:  # the CPI transport: shown as the per-pulse messages it carries
            pulse_topic = topics.PULSE_TOPICS.get(topic, topic)
            shown = [
                self.log_message(t, m, pulse_topic)
                for t, m in per_pulse_messages(msg_type, msg, self.config.scenario.pri_s)
            ]
            return any(shown)
        if name == 'MAState' and topic == topics.WORLD_MA_STATE:
            name = 'world_MAState'
        handler = getattr(self, f'_on_{name}', None)
        if handler is None:
            self.stats.ignored += 1
            return False
        handler(msg)
        self.stats.messages += 1
        self.stats.per_type[name] = self.stats.per_type.get(name, 0) + 1
        return True

    # --- per message type -----------------------------------------------------------------

    def _on_Design(self, msg: Any) -> None:
        rr = self.rr
        self._time(int(msg.valid_from_cpi), _stamp_s(msg))
        try:
            metrics = json.loads(msg.metrics_json) if msg.metrics_json else {}
        except ValueError:
            metrics = {}
        objective = metrics.get('objective')
        if objective is None and metrics.get('history'):
            objective = metrics['history'][-1].get('objective')
        if objective is None:
            objective = self._final_stage_objective(str(msg.scheme), metrics)
        self._design_metrics = {
            k: float(v)
            for k, v in (
                ('objective', objective),
                ('psi_eve', metrics.get('psi_eve')),
                ('sinr_bs', metrics.get('sinr_bs_true')),
            )
            if isinstance(v, (int, float))
        }
        self._log_design_metrics()
        if msg.rho > 0:
            regs = regions_for(float(msg.rho), self.config.geometry)
            for key, reg, colour in (('tx', regs.tx, C_TX), ('rx', regs.rx, C_RX)):
                self._spatial(
                    f'antennas/region_{key}',
                    rr.Boxes2D(
                        mins=[[reg.x_lo, reg.y_lo]],
                        sizes=[[reg.side_m, reg.side_m]],
                        colors=colour,
                        radii=0.0004,
                        labels=f'C_{key[0]}',
                    ),
                )
        L, n_tx, n_rx = int(msg.n_pulses), int(msg.n_tx), int(msg.n_rx)
        tx = _arr(msg.tx_trajectory_m)
        rx = _arr(msg.rx_trajectory_m)
        if L and tx.size == L * n_tx * 3 and rx.size == L * n_rx * 3:
            tx, rx = tx.reshape(L, n_tx, 3), rx.reshape(L, n_rx, 3)
            self._design_traj = (tx, rx)
            self._spatial(
                'antennas/trajectory_tx', rr.LineStrips2D(np.swapaxes(tx[..., :2], 0, 1), colors=C_TX, radii=0.0002)
            )
            self._spatial(
                'antennas/trajectory_rx', rr.LineStrips2D(np.swapaxes(rx[..., :2], 0, 1), colors=C_RX, radii=0.0002)
            )

    def _final_stage_objective(self, scheme: str, metrics: dict) -> float | None:
        """Phi of the scheme's last AO stage (proposed: BCP; b2, b3: their own) recomputed from
        the design's surrogates in metrics_json; None for b1 (no AO) or missing surrogates."""
        from dataclasses import fields

        from maisac_ros.model.surrogates import Surrogates
        from maisac_ros.optim.stages import SCHEME_STAGES, stage_objective

        stages = SCHEME_STAGES.get(scheme.lower())
        if not stages:
            return None
        stage = stages[-1]

        try:
            s = Surrogates(**{f.name: np.asarray(metrics[f.name], float) for f in fields(Surrogates)})
            return float(stage_objective(stage, s, self.config))
        except (KeyError, TypeError, ValueError):
            return None

    def _log_design_metrics(self) -> None:
        for key, value in self._design_metrics.items():
            self._scalar(f'optimizer/{key}', value)

    def _on_MAState(self, msg: Any) -> None:
        self._seen_ma_state = True
        self._time(int(msg.cpi), _stamp_s(msg))
        tx = _arr(msg.tx_positions_m).reshape(-1, 3)
        rx = _arr(msg.rx_positions_m).reshape(-1, 3)
        self._log_antennas(tx, rx)

    def _on_world_MAState(self, msg: Any) -> None:
        """The world's antenna positions of a pulse (docs/model.md §11), beside the design's."""
        self._time(int(msg.cpi), _stamp_s(msg))
        self.stats.world_states += 1
        for key, values, colour in (('tx', msg.tx_positions_m, C_WORLD_TX), ('rx', msg.rx_positions_m, C_WORLD_RX)):
            xy = _arr(values).reshape(-1, 3)[:, :2]  # no labels: the design's antennas beside them have them
            self._spatial(f'antennas/world_{key}', self.rr.Points2D(xy, radii=0.0009, colors=colour))

    def _log_antennas(self, tx: np.ndarray, rx: np.ndarray) -> None:
        rr = self.rr
        self._spatial(
            'antennas/tx', rr.Points2D(tx[:, :2], radii=0.0012, colors=C_TX, labels=[f't{i}' for i in range(len(tx))])
        )
        self._spatial(
            'antennas/rx', rr.Points2D(rx[:, :2], radii=0.0012, colors=C_RX, labels=[f'r{i}' for i in range(len(rx))])
        )

    def _on_Pulse(self, msg: Any) -> None:
        if not self._seen_ma_state:  # MAState topic absent: positions from the pulse itself
            self._time(int(msg.cpi), _stamp_s(msg))
            st = msg.state
            self._log_antennas(_arr(st.tx_positions_m).reshape(-1, 3), _arr(st.rx_positions_m).reshape(-1, 3))

    def _on_Observation(self, msg: Any) -> None:
        """Remember each Eve grid index's position (the actual Eve is the one Eve's map is of);
        log her direct-path reference power per pulse."""
        if str(msg.observer) != 'eve':
            return
        pos = _arr(msg.observer_position_m)
        if pos.size >= 2:
            self._eve_positions[int(msg.observer_index)] = (float(pos[0]), float(pos[1]))
        ref = getattr(msg, 'reference', None)  # absent in bags recorded before the field existed
        if ref is not None and len(ref.re) == 1 and len(ref.im) == 1:
            power = float(ref.re[0]) ** 2 + float(ref.im[0]) ** 2
            if power > 0:
                self._time(int(msg.cpi), _stamp_s(msg))
                self._scalar(f'observations/eve/reference_db/{int(msg.observer_index)}', 10 * math.log10(power))

    def _log_actual_eve(self, index: int) -> None:
        sc = self.config.scenario
        pos = self._eve_positions.get(index)
        if pos is None and 0 <= index < sc.n_eve:
            pos = (float(sc.eve_grid_m[index, 0]), float(sc.eve_grid_m[index, 1]))
        if pos is not None and pos != self._eve_position:
            self._eve_position = pos
            self._spatial(
                'scene/eve',
                self.rr.Points2D([pos], radii=0.35, colors=C_EVE, labels=f'Eve (grid {index})', show_labels=True),
            )

    def _on_DDMap(self, msg: Any) -> None:
        rr = self.rr
        observer = 'bs' if str(msg.observer) == 'bs' else _eve_maps(msg)
        cpi = int(msg.cpi)
        key = (observer, cpi, int(msg.observer_index))
        if observer != 'bs':  # every Eve detector node of one Eve republishes the same map
            if key in self._eve_map_key:
                return
            self._eve_map_key.add(key)
        self._time(cpi, _stamp_s(msg))
        if observer != 'bs':
            self._log_actual_eve(int(msg.observer_index))
        delays, dopplers = _arr(msg.delays, np.int64), _arr(msg.dopplers_hz)
        power = _arr(msg.power).reshape(delays.size, dopplers.size)
        with np.errstate(divide='ignore'):
            db = 10 * np.log10(np.maximum(power, 1e-300))
        self.rec.log(f'maps/{observer}/power_db', rr.Tensor(db, dim_names=('delay', 'doppler')))
        self.rec.log(f'maps/{observer}/image', rr.Image(map_image(power)))
        self._scalar(f'maps/{observer}/peak_db', float(np.max(db)))
        self.stats.maps.setdefault(observer, set()).add(cpi)

    def _on_Detection(self, msg: Any) -> None:
        rr = self.rr
        cpi = int(msg.cpi)
        self._time(cpi, _stamp_s(msg))
        code = outcome_code(msg.outcome)
        if str(msg.observer) == 'bs':
            self._scalar('decisions/bs', code)
            self._scalar('decisions/bs_detected', 1.0 if str(msg.outcome) == 'true' else 0.0)
            self.stats.detections.setdefault('bs', set()).add(cpi)
            return
        det = str(msg.detector) or 'detector'
        eve = _eve_maps(msg)
        if (eve, det) not in self._detectors:
            self._detectors.append((eve, det))
            colour = DETECTOR_COLOURS[(len(self._detectors) - 1) % len(DETECTOR_COLOURS)]
            name = det if eve == 'eve' else f'{det} (direct)'
            self.rec.log(
                f'decisions/{eve}/{det}', rr.SeriesPoints(colors=colour, names=name, marker_sizes=3.0), static=True
            )
        self._scalar(f'decisions/{eve}/{det}', code)
        di, fi = int(msg.delay_index), int(msg.doppler_index)
        colour = DETECTOR_COLOURS[self._detectors.index((eve, det)) % len(DETECTOR_COLOURS)]
        points = [self._cell_xy(di, fi)] if di >= 0 and fi >= 0 else np.zeros((0, 2))
        self.rec.log(f'maps/{eve}/decision/{det}', rr.Points2D(points, radii=0.18, colors=colour, labels=det))
        self.stats.detections.setdefault(det if eve == 'eve' else f'{det} (direct)', set()).add(cpi)

    def _on_LinkReport(self, msg: Any) -> None:
        self._time(int(msg.cpi), _stamp_s(msg))
        series = (
            ('measured', msg.sinr_dl_measured),
            ('design_mean', getattr(msg, 'sinr_dl_design_mean', [])),  # [] in bags from before it
            ('design', msg.sinr_dl_design),
        )
        for kind, values in series:
            for k, v in enumerate(_arr(values)):
                if v > 0:
                    self._scalar(f'link/sinr_db/{kind}/k{k}', 10 * math.log10(v))

    def _on_CpiStatus(self, msg: Any) -> None:
        self._time(int(msg.cpi), _stamp_s(msg))

    def _on_ProbingReference(self, msg: Any) -> None:
        self._time(int(msg.cpi), _stamp_s(msg))


def _eve_maps(msg: Any) -> str:
    """'eve' or 'eve_direct': whose map an Eve DDMap / Detection is (its ``reference``)."""
    return 'eve_direct' if str(getattr(msg, 'reference', '')) == 'direct' else 'eve'


def view_bag(
    bag: str | Path,
    output: str | Path | None,
    config: Config,
    *,
    spawn: bool = False,
    serve: bool = False,
    recover: bool = False,
    progress: Any = None,
) -> tuple[VizStats, Any]:
    """Log every message of one run of an MCAP bag to rerun (the first run in it; messages of
    other runs are counted in ``stats.other_runs``); save to `output` (.rrd) and/or spawn/serve.

    With ``recover=True`` an unfinalised bag (killed recorder) is read with `recover_bag`.
    Returns (stats, recording).
    """
    from maisac_ros.storage.reader import decode_bag
    from maisac_ros.storage.runs import RunSelection, one_run

    rec = make_recording(recording_id=Path(bag).stem)
    blueprint = default_blueprint()
    partial = None  # the .rrd is written beside `output` and renamed once complete (storage.atomic)
    if output is not None:
        Path(output).parent.mkdir(parents=True, exist_ok=True)
        partial = temporary_sibling(output)
        rec.save(str(partial), default_blueprint=blueprint)
    if spawn:
        rec.spawn(default_blueprint=blueprint)
    if serve:
        url = rec.serve_grpc(default_blueprint=blueprint)
        _log.info('serving the recording at %s', url)
    logger = RerunLogger(config, rec)
    messages: Iterable = decode_bag(bag) if not recover else _decoded_recovered(bag)
    selection = RunSelection()

    def counted(items: Iterable) -> Iterable[tuple[str, str, Any]]:
        for m in items:
            if progress is not None:
                progress(1)
            yield m.topic, m.msg_type, m.data

    try:
        for topic, msg_type, msg in one_run(counted(messages), selection):
            logger.log_message(msg_type, msg, topic)
    except BaseException:
        rec.disconnect()
        if partial is not None:
            partial.unlink(missing_ok=True)
        raise
    finally:
        logger.stats.run_id, logger.stats.other_runs = selection.run_id, dict(selection.skipped)
    rec.flush()
    if not (spawn or serve):
        rec.disconnect()  # writes the .rrd footer (rerun.chunk.RrdReader.store needs it)
    if partial is not None and output is not None:
        os.replace(partial, output)
    return logger.stats, rec


def _decoded_recovered(bag: str | Path):
    """Decode the messages `recover_bag` finds (schemas from the file itself)."""
    import tempfile

    from maisac_ros.storage.reader import decode_bag
    from maisac_ros.storage.recovery import recover_bag

    with tempfile.TemporaryDirectory() as tmp:
        fixed = Path(tmp) / 'recovered.mcap'
        recover_bag(bag, out_path=fixed)
        yield from decode_bag(fixed)
