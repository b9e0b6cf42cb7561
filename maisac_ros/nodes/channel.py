"""channel: owns the scene and produces every receiver's observations with the core's model.

It buffers a whole CPI of pulses (the echo at pulse l < l0 uses x[(l - l0) mod L], the cyclic
extension), then calls ``simulation.cpi.channel_cpi(x, states, config_k, eve_k, seed, k)`` — seeded UL
symbols and noise — with the antenna states received in the pulses, the scene of CPI k (target
and users moved at constant velocity, see `scene`) and the actual Eve position (a parameter:
by default point ``eve_grid_index`` of the uncertainty grid). It publishes per pulse Eve's, the
BS's and each DL user's Observation; Eve's carries her direct-path reference sample r_E[l] too
(``reference``, docs/model.md §9), for an Eve that correlates with it instead of the code.

The signals go through the world of its config (``world:``, docs/model.md §11; the same config
as every node's): the paper's ideal world by default. Its settings are logged at the start; with a
world that moves the antennas (port grid, bias, jitter) the world's positions that break
(1b)-(1e) are counted and logged (the first CPI and every `WORLD_LOG_EVERY`-th); (1a) is not
counted here (the node knows the trajectories, not the design's area ratio); and the world's
positions go out per pulse on /maisac/world/ma_state (an MAState each, when anyone listens: the
recorder, the rerun view), so a bag and the view show where the antennas really were.

With ``transport: cpi`` it takes each CPI's pulses as one PulseCpi and sends each receiver's L
observations as one ObservationCpi (/maisac/cpi/obs/...; the world's positions as one MAStateCpi):
the same values (docs/ros.md "Transports").

A CPI with lost or malformed pulses cannot be propagated faithfully: it is not processed, its
CpiStatus says ``complete: false`` and how many pulses were missing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi, CpiAssembler
from maisac_ros.graph.params import cpi_assembly_params, eve_position_params, motion_params
from maisac_ros.model.design import Design
from maisac_ros.model.scene import SceneMotion, eve_start
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.simulation.cpi import channel_cpi
from maisac_ros.wire.cpi_batches import pulse_batch_from_cpi_bytes
from maisac_ros.wire.messages import (
    FRAME_ID,
    PULSE_CPI_TYPE,
    PULSE_TYPE,
    decode_pulse,
    encode_ma_state_cpi,
    encode_ma_states,
    encode_observation_cpi,
    encode_observation_cpis,
    encode_observations,
    peek_cpi,
    peek_reference,
    sim_stamps,
)
from maisac_ros.wire.values import MalformedMessage

#: With a world that moves the antennas, the counts of (1b)-(1e) breaks are logged every this many CPIs.
WORLD_LOG_EVERY = 100

PARAMS = (
    *eve_position_params(),
    *motion_params(with_eve=True),
    *cpi_assembly_params('a pulse'),
)


def check_params(values: Any, config: Config, name: str = 'channel') -> None:
    """The checks beyond each Param's own range (the node's and `maisac launch`'s, before it starts)."""
    eve_start(config, values.eve_grid_index, values.eve_position_m, name)


class Channel(EmulatorNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('channel', PARAMS, **node_kwargs)
        sc = self.config.scenario
        self.eve0, self.eve_index = eve_start(
            self.config, self.params.eve_grid_index, self.params.eve_position_m, self.get_name()
        )  # eve_index = n_eve: off the grid
        self.motion = SceneMotion.from_params(self.config, self.params, 'channel')
        self.sizes = dict(n_pulses=sc.n_pulses, n_tx=sc.n_tx, n_rx=sc.n_rx, k_dl=sc.k_dl, k_ul=sc.k_ul)
        self.assembler = CpiAssembler(sc.n_pulses, ('pulse',), self.params.max_open_cpis, self.params.cpi_timeout_s)
        transport = self.params.transport
        self.per_cpi = transport == 'cpi'  # one PulseCpi in, one ObservationCpi per receiver out
        self.pub_bs = self.publisher(topics.transported(topics.OBS_BS, transport))
        self.pub_eve = self.publisher(topics.transported(topics.OBS_EVE, transport))
        self.pub_ue = self.publisher(topics.transported(topics.OBS_UE, transport))
        self.pub_world_state = self.publisher(topics.transported(topics.WORLD_MA_STATE, transport))
        if self.per_cpi:
            sub = self.subscription(topics.CPI_TOPICS[topics.PULSE], self.on_pulse_cpi, raw=True)
        else:
            sub = self.subscription(topics.PULSE, self.on_pulse, raw=True)
        self.subscription(topics.PROBING_REFERENCE, self.on_reference, raw=True)
        self.create_timer(0.1, self.on_timer)
        self.announce_ready_when([sub])
        self.origin = np.zeros(3)
        self.get_logger().info(
            f'Eve at {self.eve0.tolist()} (grid index {self.eve_index}), '
            f'motion {"off" if self.motion.static and not self.motion.eve_mps.any() else "on"}'
        )
        self.get_logger().info(f'world: {self.config.world.describe()}')
        self.world_counts: dict | None = None  # world positions breaking (1b)-(1e), summed over CPIs
        self.world_cpis = 0

    def on_pulse(self, buf: bytes) -> None:
        try:
            p = decode_pulse(buf, **self.sizes)
        except MalformedMessage as err:
            if self.admit_bytes(buf, PULSE_TYPE, topics.PULSE):
                self.dropped('Pulse', err)
                self._handle(self.assembler.malformed(peek_cpi(buf, PULSE_TYPE)))
            return
        if self.admit(p.run_id, topics.PULSE):
            self._handle(self.assembler.add(p.cpi, p.pulse, 'pulse', p))

    def on_pulse_cpi(self, buf: bytes) -> None:
        topic = topics.CPI_TOPICS[topics.PULSE]
        try:
            batch = pulse_batch_from_cpi_bytes(buf, **self.sizes)
        except MalformedMessage as err:
            if self.admit_bytes(buf, PULSE_CPI_TYPE, topic):
                self.dropped('PulseCpi', err)
                self._handle(self.assembler.malformed(peek_cpi(buf, PULSE_CPI_TYPE)))
            return
        if self.admit(batch.run_id, topic):
            self._handle(self.assembler.add_cpi(batch.cpi, 'pulse', batch.pulses(), batch=batch))

    def on_reference(self, buf: bytes) -> None:
        """bs_tx started a CPI: expect it (so one whose every pulse is lost is still reported)."""
        peek = peek_reference(buf)
        if peek is None:
            self.dropped('ProbingReference', MalformedMessage('ProbingReference', 'unreadable'))
            return
        if self.admit(peek[2], topics.PROBING_REFERENCE):
            self.assembler.started(peek[1], peek[3])

    def on_timer(self) -> None:
        self._handle(self.assembler.expire())

    def _handle(self, closed: list[ClosedCpi]) -> None:
        for c in closed:
            if c.complete:
                self.propagate(c)
            self.publish_status(c)

    def propagate(self, c: ClosedCpi) -> None:
        sc = self.config.scenario
        L = sc.n_pulses
        received = c.parts['pulse']
        batch = c.batches.get('pulse')  # the CPI transport's PulseBatch: its arrays as they came
        if batch is not None:
            x, p_tx, p_rx = batch.x, batch.tx, batch.rx
        else:
            x = np.stack([p.x for p in received])
            p_tx = np.stack([p.tx for p in received])
            p_rx = np.stack([p.rx for p in received])
        design_id = received[0].design_id
        k = c.cpi
        config_k = self.motion.config_at(self.config, k)
        eve_k = self.motion.eve_at(self.eve0, k)
        # channel_cpi reads only the antenna trajectories of the design: the ones received
        states = Design(
            w=np.zeros((sc.n_tx, sc.k_dl), complex),
            p_tx=p_tx,
            p_rx=p_rx,
            code=np.ones(L, complex),
            rho=0.0,  # unknown here: channel_cpi counts no (1a) breaks of the world's positions
            scheme='received',
            seed=0,
            config_sha256='',
        )
        rx = channel_cpi(x, states, config_k, eve_k, self.params.seed, k)
        if rx.get('world_violations') is not None:
            self.count_world(k, rx['world_violations'])
        z_eve, y_bs, y_comb, y_ue = rx['z_eve'][0], rx['y_bs'], rx['y_bs_comb'], rx['y_ue']
        r_eve = rx['r_eve'][0]
        ue_pos = config_k.scenario.dl_users_m
        if self.per_cpi:
            self._send_cpi_at_once(k, design_id, eve_k, z_eve, r_eve, y_bs, y_comb, y_ue, ue_pos, rx)
            return
        pulses = np.arange(L)
        common = dict(
            stamps=sim_stamps((k * L + pulses) * sc.pri_s),
            frame_id=FRAME_ID,
            cpi=k,
            pulses=pulses,
            n_pulses=L,
            design_id=design_id,
            run_id=self.run_gate.run_id,
        )
        for data in encode_observations(
            observer='eve',
            observer_index=self.eve_index,
            position_m=eve_k,
            samples=z_eve[:, None],
            combined=z_eve,
            reference=r_eve[:, None],
            **common,
        ):
            self.pub_eve.publish(data)  # Eve first: her detection is the latency benchmark
        for data in encode_observations(
            observer='bs', observer_index=0, position_m=self.origin, samples=y_bs, combined=y_comb, **common
        ):
            self.pub_bs.publish(data)
        per_user = [
            encode_observations(
                observer='ue',
                observer_index=u,
                position_m=ue_pos[u],
                samples=y_ue[:, u : u + 1],
                combined=y_ue[:, u],
                **common,
            )
            for u in range(sc.k_dl)
        ]
        for l in range(L):
            for u in range(sc.k_dl):
                self.pub_ue.publish(per_user[u][l])
        if 'world_p_tx' in rx and self.pub_world_state.get_subscription_count():
            world_common = {key: common[key] for key in ('stamps', 'frame_id', 'cpi', 'pulses', 'design_id', 'run_id')}
            for data in encode_ma_states(tx=rx['world_p_tx'], rx=rx['world_p_rx'], **world_common):
                self.pub_world_state.publish(data)

    def _send_cpi_at_once(self, k, design_id, eve_k, z_eve, r_eve, y_bs, y_comb, y_ue, ue_pos, rx) -> None:
        """The transport ``cpi``: each receiver's L observations as one ObservationCpi (Eve first,
        as pulse by pulse), the world's antenna positions as one MAStateCpi while anyone listens."""
        sc = self.config.scenario
        t0, run_id = k * sc.n_pulses * sc.pri_s, self.run_gate.run_id
        self.pub_eve.publish(
            encode_observation_cpi(
                k, 'eve', self.eve_index, eve_k, z_eve[:, None], z_eve, design_id, t0, run_id, reference=r_eve
            )
        )
        self.pub_bs.publish(encode_observation_cpi(k, 'bs', 0, self.origin, y_bs, y_comb, design_id, t0, run_id))
        per_user = y_ue.T  # (K_dl, L): user u's L samples
        users = encode_observation_cpis(
            k, 'ue', range(sc.k_dl), ue_pos, per_user[:, :, None], per_user, design_id, t0, run_id
        )
        for data in users:
            self.pub_ue.publish(data)
        if 'world_p_tx' in rx and self.pub_world_state.get_subscription_count():
            self.pub_world_state.publish(
                encode_ma_state_cpi(k, design_id, rx['world_p_tx'], rx['world_p_rx'], t0, run_id)
            )

    def count_world(self, cpi: int, counts: dict) -> None:
        """Add one CPI's world-position constraint breaks; log the totals now and then."""
        if self.world_counts is None:
            self.world_counts = {k: (dict(v) if isinstance(v, dict) else v) for k, v in counts.items()}
        else:
            for key, value in counts.items():
                if isinstance(value, dict):
                    for k, v in value.items():
                        self.world_counts[key][k] += v
                else:
                    self.world_counts[key] += value
        self.world_cpis += 1
        if self.world_cpis == 1 or self.world_cpis % WORLD_LOG_EVERY == 0:
            checked = self.world_counts['checked']
            parts = ', '.join(f'({key}) {self.world_counts[key]}/{checked[key]}' for key in checked)
            self.get_logger().info(
                f'world positions breaking the constraints, {self.world_cpis} CPIs to CPI {cpi}: {parts}'
            )


def main(argv: list[str] | None = None) -> int:
    return run_node(Channel, argv, 'channel')


if __name__ == '__main__':
    raise SystemExit(main())
