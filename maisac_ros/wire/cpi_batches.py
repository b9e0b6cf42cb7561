"""The CPI transport's messages read back as the per-pulse data the nodes use (no rclpy here).

With ``transport: cpi`` (docs/ros.md "Transports") bs_tx sends a CPI's L pulses as one
``PulseCpi`` (and its antenna states as one ``MAStateCpi``), the channel each receiver's L
observations as one ``ObservationCpi``: the same values as the per-pulse messages, the pulse axis
outermost (sent as CDR bytes by `maisac_ros.wire.messages`' ``encode_*_cpi``). These readers turn
one of them into the L `PulseData` / `ObservationScalar` the per-pulse decoders
(`maisac_ros.wire.messages`) give for the CPI's L messages, with the same checks
(`maisac_ros.wire.values`: shapes, finite values, L), so every consumer assembles and processes a
CPI the same way whichever transport brought it. They take any object with the message's fields
as attributes: an rclpy message, or a bag's decoded one. A malformed batch raises
`MalformedMessage` naming the field: its whole CPI is lost.
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np

from maisac_ros.wire import cdr
from maisac_ros.wire.definitions import MsgDefinitions
from maisac_ros.wire.layout import FastReader
from maisac_ros.wire.messages import (
    MA_STATE_CPI_TYPE,
    OBSERVATION_CPI_TYPE,
    PULSE_CPI_TYPE,
    ObservationScalar,
    PulseData,
    installed,
    observation_cpi_spec,
    pulse_cpi_spec,
    run_id_of,
)
from maisac_ros.wire.values import MalformedMessage, check_pulses, complex_from_msg, positions

__all__ = [
    'MA_STATE_CPI_TYPE',
    'OBSERVATION_CPI_TYPE',
    'PULSE_CPI_TYPE',
    'ObservationBatch',
    'PulseBatch',
    'ma_states_from_cpi',
    'observation_batch_from_cpi',
    'observation_batch_from_cpi_bytes',
    'observations_from_cpi',
    'per_pulse_messages',
    'pulse_batch_from_cpi',
    'pulse_batch_from_cpi_bytes',
    'pulses_from_cpi',
]


def ma_states_from_cpi(
    msg: Any, *, n_pulses: int, n_tx: int, n_rx: int, what: str = 'MAStateCpi'
) -> tuple[np.ndarray, np.ndarray]:
    """An MAStateCpi -> (tx (L, N_tx, 3), rx (L, N_rx, 3)) [m], checked."""
    check_pulses(what, msg.n_pulses, n_pulses)
    if int(msg.n_tx) != n_tx or int(msg.n_rx) != n_rx:
        raise MalformedMessage(f'{what}.n_tx/n_rx', f'{msg.n_tx}/{msg.n_rx} != {n_tx}/{n_rx}')
    tx = positions(msg.tx_positions_m, (n_pulses, n_tx), f'{what}.tx_positions_m')
    rx = positions(msg.rx_positions_m, (n_pulses, n_rx), f'{what}.rx_positions_m')
    return tx, rx


class PulseBatch(NamedTuple):
    """A checked PulseCpi's arrays, the pulse axis first; `pulses` gives its L `PulseData`."""

    cpi: int
    design_id: str
    run_id: str
    x: np.ndarray  # (L, N_tx) complex
    dl_symbols: np.ndarray  # (L, K_dl) complex
    ul_symbols: np.ndarray  # (L, K_ul) or (L, 0) complex
    tx: np.ndarray  # (L, N_tx, 3) [m]
    rx: np.ndarray  # (L, N_rx, 3) [m]

    def pulses(self) -> list[PulseData]:
        """The L `PulseData` (as `Codec.decode_pulse` gives for the CPI's L Pulses; rows of the arrays)."""
        x, dl, ul, tx, rx = self.x, self.dl_symbols, self.ul_symbols, self.tx, self.rx
        cpi, design_id, run_id = self.cpi, self.design_id, self.run_id
        return [PulseData(cpi, l, design_id, x[l], dl[l], ul[l], tx[l], rx[l], run_id) for l in range(x.shape[0])]


def pulses_from_cpi(msg: Any, *, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> list[PulseData]:
    """A PulseCpi -> the CPI's L `PulseData` (as `Codec.decode_pulse` gives for its L Pulses):
    ``x`` (L, N_tx), ``dl_symbols`` (L, K_dl), ``ul_symbols`` (L, K_ul) or (L, 0), the state of
    the same CPI, design and run."""
    return pulse_batch_from_cpi(msg, n_pulses=n_pulses, n_tx=n_tx, n_rx=n_rx, k_dl=k_dl, k_ul=k_ul).pulses()


def pulse_batch_from_cpi(msg: Any, *, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> PulseBatch:
    """`pulses_from_cpi`'s checks, its arrays as one `PulseBatch`."""
    check_pulses('PulseCpi', msg.n_pulses, n_pulses)
    L = n_pulses
    x = complex_from_msg(msg.x, (L, n_tx), 'PulseCpi.x')
    dl = complex_from_msg(msg.dl_symbols, (L, k_dl), 'PulseCpi.dl_symbols')
    ul_shape = tuple(int(s) for s in msg.ul_symbols.shape)
    ul = complex_from_msg(msg.ul_symbols, (L, k_ul if ul_shape[1:] != (0,) else 0), 'PulseCpi.ul_symbols')
    state = msg.state
    if (int(state.cpi), state.run_id, state.design_id) != (int(msg.cpi), msg.run_id, msg.design_id):
        raise MalformedMessage('PulseCpi.state', "another CPI's, run's or design's antenna states")
    tx, rx = ma_states_from_cpi(state, n_pulses=L, n_tx=n_tx, n_rx=n_rx, what='PulseCpi.state')
    return PulseBatch(int(msg.cpi), str(msg.design_id), str(msg.run_id), x, dl, ul, tx, rx)


def _observation_arrays(
    msg: Any, n_pulses: int, n_samples: int | None, observer: str | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    check_pulses('ObservationCpi', msg.n_pulses, n_pulses)
    if observer is not None and msg.observer != observer:
        raise MalformedMessage('ObservationCpi.observer', f'{msg.observer!r} != {observer!r}')
    L = n_pulses
    samples = complex_from_msg(msg.samples, (L, n_samples), 'ObservationCpi.samples')
    combined = complex_from_msg(msg.combined, (L,), 'ObservationCpi.combined')
    ref_shape = tuple(int(s) for s in msg.reference.shape)
    reference = None if ref_shape in ((), (0,)) else complex_from_msg(msg.reference, (L,), 'ObservationCpi.reference')
    return samples, combined, reference


class ObservationBatch(NamedTuple):
    """What the consumers use of a checked ObservationCpi, as arrays; `observations` gives its L
    `ObservationScalar`."""

    cpi: int
    observer_index: int
    design_id: str
    run_id: str
    combined: np.ndarray  # (L,) complex
    reference: np.ndarray | None  # (L,) complex, Eve's direct-path samples; None for BS, UE
    position_m: np.ndarray  # (3,) [m] the observer's

    def observations(self) -> list[ObservationScalar]:
        """The L `ObservationScalar` (as `Codec.decode_observation_scalar` gives for the CPI's L Observations)."""
        cpi, index, design_id, run_id = self.cpi, self.observer_index, self.design_id, self.run_id
        combined = self.combined.tolist()
        refs = [None] * len(combined) if self.reference is None else self.reference.tolist()
        return [ObservationScalar(cpi, l, index, combined[l], design_id, refs[l], run_id) for l in range(len(combined))]


def observations_from_cpi(
    msg: Any, *, n_pulses: int, n_samples: int | None = None, observer: str | None = None
) -> list[ObservationScalar]:
    """An ObservationCpi -> the CPI's L `ObservationScalar` (as `Codec.decode_observation_scalar`
    gives for its L Observations; every check, ``samples`` (L, n_samples) and the observer's
    position included)."""
    return observation_batch_from_cpi(msg, n_pulses=n_pulses, n_samples=n_samples, observer=observer).observations()


def observation_batch_from_cpi(
    msg: Any, *, n_pulses: int, n_samples: int | None = None, observer: str | None = None
) -> ObservationBatch:
    """`observations_from_cpi`'s checks, what it reads as one `ObservationBatch`."""
    _, combined, reference = _observation_arrays(msg, n_pulses, n_samples, observer)
    position = positions(msg.observer_position_m, (), 'ObservationCpi.observer_position_m')
    return ObservationBatch(
        int(msg.cpi), int(msg.observer_index), str(msg.design_id), str(msg.run_id), combined, reference, position
    )


# ------------------------------------------------------------------ from CDR bytes (the nodes)
# What bs_tx and the channel send (`wire.messages` encode_*_cpi): one struct unpack of the
# layout the bytes have when they are what they should be (every count, fixed shape and finite
# value checked at once); anything else goes through the field-by-field reader and the checks
# above, which name what is wrong.


@lru_cache(maxsize=64)
def _pulse_cpi_reader(defs: MsgDefinitions, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> FastReader:
    """PulseCpis with no UL symbols (bs_tx draws none) or K_UL of them."""
    specs = [pulse_cpi_spec(n_pulses, n_tx, n_rx, k_dl, ul) for ul in dict.fromkeys((0, k_ul))]
    return FastReader(defs, PULSE_CPI_TYPE, specs)


@lru_cache(maxsize=64)
def _observation_cpi_reader(defs: MsgDefinitions, n_pulses: int, n_samples: int) -> FastReader:
    """ObservationCpis with Eve's L direct-path samples or none."""
    specs = [observation_cpi_spec(n_pulses, n_samples, n_ref) for n_ref in (n_pulses, 0)]
    return FastReader(defs, OBSERVATION_CPI_TYPE, specs)


def _exact(buf: bytes, defs: MsgDefinitions, msg_type: str) -> SimpleNamespace:
    """Any message's bytes as an object with its fields as attributes (raises MalformedMessage)."""

    def namespace(value: Any) -> Any:
        return SimpleNamespace(**{k: namespace(v) for k, v in value.items()}) if isinstance(value, dict) else value

    return namespace(cdr.decode(defs, buf, msg_type))


def pulse_batch_from_cpi_bytes(buf: bytes, *, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> PulseBatch:
    """A PulseCpi's CDR bytes -> its checked `PulseBatch` (what the channel takes)."""
    defs = installed.definitions
    fast = _pulse_cpi_reader(defs, n_pulses, n_tx, n_rx, k_dl, k_ul).unpack(buf)
    if fast is not None:
        c, t = fast
        cpi, state_cpi = c.getter(('cpi', 'state.cpi'))(t)
        design_id, run_id = c.text(t, 'design_id'), run_id_of(c, t)
        if (state_cpi, c.text(t, 'state.design_id'), run_id_of(c, t, 'state.')) == (cpi, design_id, run_id):
            L = n_pulses
            x = c.complex(t, 'x').reshape(L, n_tx)
            dl = c.complex(t, 'dl_symbols').reshape(L, k_dl)
            ul = c.complex(t, 'ul_symbols').reshape(L, -1)
            tx = c.array(t, 'state.tx_positions_m').reshape(L, n_tx, 3)
            rx = c.array(t, 'state.rx_positions_m').reshape(L, n_rx, 3)
            return PulseBatch(cpi, design_id, run_id, x, dl, ul, tx, rx)
    msg = _exact(buf, defs, PULSE_CPI_TYPE)
    return pulse_batch_from_cpi(msg, n_pulses=n_pulses, n_tx=n_tx, n_rx=n_rx, k_dl=k_dl, k_ul=k_ul)


def observation_batch_from_cpi_bytes(buf: bytes, *, n_pulses: int, n_samples: int, observer: str) -> ObservationBatch:
    """An ObservationCpi's CDR bytes -> its checked `ObservationBatch` (what ue_rx and the map nodes take;
    the installed .msg files)."""
    defs = installed.definitions
    fast = _observation_cpi_reader(defs, n_pulses, n_samples).unpack(buf)
    if fast is not None and fast[0].text(fast[1], 'observer') == observer:
        c, t = fast
        cpi, index = c.getter(('cpi', 'observer_index'))(t)
        design_id, run_id = c.text(t, 'design_id'), run_id_of(c, t)
        reference = c.complex(t, 'reference') if c.runs['reference.re'][1] else None
        combined, position = c.complex(t, 'combined'), c.array(t, 'observer_position_m')
        return ObservationBatch(cpi, index, design_id, run_id, combined, reference, position)
    msg = _exact(buf, defs, OBSERVATION_CPI_TYPE)
    return observation_batch_from_cpi(msg, n_pulses=n_pulses, n_samples=n_samples, observer=observer)


# ------------------------------------------------------------------ for readers of recorded runs
def _stamp_plus(stamp: Any, dt_s: float) -> SimpleNamespace:
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec) + round(dt_s * 1e9)
    return SimpleNamespace(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _complex_rows(msg: Any) -> list[SimpleNamespace]:
    """A ComplexArray of shape [L, ...] -> L ComplexArrays of shape [...] ([1] for [L])."""
    shape = [int(s) for s in msg.shape]
    re, im = np.asarray(msg.re, float), np.asarray(msg.im, float)
    if not shape or shape[0] == 0:
        return []
    inner = shape[1:] or [1]
    n = int(np.prod(inner)) if shape[1:] else 1
    if len(shape) >= 2 and shape[1] == 0:  # [L, 0]: an empty array per pulse
        return [SimpleNamespace(shape=[0], re=[], im=[]) for _ in range(shape[0])]
    return [
        SimpleNamespace(shape=list(inner), re=re[l * n : (l + 1) * n].tolist(), im=im[l * n : (l + 1) * n].tolist())
        for l in range(shape[0])
    ]


def _pulse_fields(msg: Any, l: int, pri_s: float) -> dict:
    """What every per-pulse message of pulse ``l`` of a batch has: its header (stamped ``l * pri_s``
    after the batch's), run, CPI, pulse index and design."""
    header = msg.header
    return dict(
        header=SimpleNamespace(stamp=_stamp_plus(header.stamp, l * pri_s), frame_id=header.frame_id),
        run_id=msg.run_id,
        cpi=int(msg.cpi),
        pulse=l,
        design_id=msg.design_id,
    )


def _ma_state_rows(msg: Any, pri_s: float) -> list[SimpleNamespace]:
    L, n_tx, n_rx = int(msg.n_pulses), int(msg.n_tx), int(msg.n_rx)
    tx = np.asarray(msg.tx_positions_m, float).reshape(L, 3 * n_tx) if L else np.zeros((0, 3 * n_tx))
    rx = np.asarray(msg.rx_positions_m, float).reshape(L, 3 * n_rx) if L else np.zeros((0, 3 * n_rx))
    return [
        SimpleNamespace(
            **_pulse_fields(msg, l, pri_s),
            tx_positions_m=tx[l].tolist(),
            rx_positions_m=rx[l].tolist(),
            n_tx=n_tx,
            n_rx=n_rx,
        )
        for l in range(L)
    ]


def per_pulse_messages(msg_type: str, msg: Any, pri_s: float) -> list[tuple[str, Any]]:
    """A recorded message as the per-pulse ``(msg_type, message)`` pairs it stands for: a
    PulseCpi / MAStateCpi / ObservationCpi as its L Pulse / MAState / Observation messages (plain
    objects with their fields; pulse l stamped ``l * pri_s`` after pulse 0), any other message as
    itself. For the readers of a recorded run (`maisac view`, `maisac league`), which are written
    for the per-pulse messages; nothing is checked here (the readers check what they use)."""
    name = msg_type.rsplit('/', 1)[-1]
    L = int(getattr(msg, 'n_pulses', 0) or 0)
    if name == 'MAStateCpi':
        return [('maisac_msgs/msg/MAState', m) for m in _ma_state_rows(msg, pri_s)]
    if name == 'PulseCpi':
        rows = zip(
            _complex_rows(msg.x),
            _complex_rows(msg.dl_symbols),
            _complex_rows(msg.ul_symbols),
            _ma_state_rows(msg.state, pri_s),
            strict=False,
        )
        return [
            (
                'maisac_msgs/msg/Pulse',
                SimpleNamespace(
                    **_pulse_fields(msg, l, pri_s), n_pulses=L, x=x, dl_symbols=dl, ul_symbols=ul, state=state
                ),
            )
            for l, (x, dl, ul, state) in enumerate(rows)
        ]
    if name == 'ObservationCpi':
        refs = _complex_rows(msg.reference)
        empty = SimpleNamespace(shape=[0], re=[], im=[])
        return [
            (
                'maisac_msgs/msg/Observation',
                SimpleNamespace(
                    **_pulse_fields(msg, l, pri_s),
                    n_pulses=L,
                    observer=msg.observer,
                    observer_index=int(msg.observer_index),
                    observer_position_m=list(msg.observer_position_m),
                    samples=samples,
                    combined=combined,
                    reference=refs[l] if l < len(refs) else empty,
                ),
            )
            for l, (samples, combined) in enumerate(
                zip(_complex_rows(msg.samples), _complex_rows(msg.combined), strict=False)
            )
        ]
    return [(msg_type, msg)]
