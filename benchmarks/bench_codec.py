"""The nodes' messages on the wire (no ROS graph): the fast path against rclpy.serialization,
mcap-ros2-support and rosbags, and against the fast path of an earlier revision.

What a node does with a message is timed, end to end: *encode* = from the node's arrays to CDR
bytes, *decode* = from CDR bytes to the node's arrays, checked as the nodes check them (finite
values, shapes, the pulse index). For the libraries that is their message object built from the
arrays and serialised, or deserialised and read into arrays by the rules of
``maisac_ros.wire.values``; for the fast path (``maisac_ros.wire.messages``) it is one call. The
old fast path is ``maisac_ros/ros/codec.py`` (and the ``.msg`` parser it uses) at --old-rev
(default d74b716, the code before issue 20), loaded from git into modules of their own.

Messages (the paper's sizes: N_tx = N_rx = 6, K_DL = 2, L = 16 pulses a CPI; the sender's
encoder makes a CPI's 16 messages of one kind in one call, so its µs are per message of that
call): Pulse (bs_tx -> channel), MAState (bs_tx), Observation of the BS (channel -> bs_sensing,
6 samples) and of Eve and a UE (1 sample; the consumers decode the scalar part), CpiStatus
(every consumer -> bs_tx); the ProbingReference and Design peeks (every CPI; a library decodes
the whole message to read the same fields). All decoders read the same bytes, the fast path's;
before timing, every encoder's bytes are checked to decode to the same values (rclpy's bytes
differ in their padding and trailing bytes) and every decoder's values to be equal.

Per CPI: the sum over what one CPI of the graph moves (2 DL and 2 UL users; one Eve detector):
encoded 16 Pulses, 16 MAStates, 16 BS, 16 Eve and 32 UE Observations, 4 CpiStatus; decoded 16
Pulses, 16 BS, 16 Eve and 32 UE Observations, 4 CpiStatus, 4 + 4 peeks (each consumer reads
the reference and the design).

Timings: --repeats interleaved rounds (every method of a case after each other, then the next
round), each a loop of --seconds; printed is the least µs per message over the rounds (the
one to compare on a shared machine) and, for the old fast path, the ratio this/old of the least
and of the median.
Run: .venv/bin/python benchmarks/bench_codec.py [--repeats 7] [--seconds 0.1] [--old-rev REV]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from maisac_ros.wire import messages as fast
from maisac_ros.wire import values
from maisac_ros.wire.definitions import ros2msg_schema_text

ROOT = Path(__file__).resolve().parents[1]
N_TX, N_RX, K_DL, L = 6, 6, 2, 16
SIZES = dict(n_pulses=L, n_tx=N_TX, n_rx=N_RX, k_dl=K_DL, k_ul=2)
RUN = '20261215-120000-abcdef'
DESIGN_ID = 'proposed-0123456789ab'
T = 'maisac_msgs/msg/'
METHODS = ('fast', 'old', 'rclpy', 'mcap-ros2', 'rosbags')

#: How many of each case one CPI of the graph moves (see the docstring).
PER_CPI = {
    'encode Pulse': 16,
    'encode MAState': 16,
    'encode Observation bs': 16,
    'encode Observation eve': 16 + 32,  # Eve's and the UEs' (the same layout)
    'encode CpiStatus': 4,
    'decode Pulse': 16,
    'decode Observation bs': 16,
    'decode Observation eve (scalar)': 16 + 32,
    'decode CpiStatus': 4,
    'peek ProbingReference': 4,
    'peek Design': 4,
}


# ------------------------------------------------------------------------------ the old code
def load_old(rev: str, tmp: Path) -> ModuleType:
    """``maisac_ros/ros/codec.py`` at ``rev`` with the ``.msg`` parser of that revision, as
    modules of their own (``codec_old``, ``msg_definitions_old``)."""

    def show(path: str) -> str:
        return subprocess.run(
            ['git', '-C', str(ROOT), 'show', f'{rev}:{path}'], check=True, capture_output=True, text=True
        ).stdout

    def load(name: str, source: str) -> ModuleType:
        path = tmp / f'{name}.py'
        path.write_text(source)
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up
        spec.loader.exec_module(module)
        return module

    load('msg_definitions_old', show('maisac_ros/storage/msg_definitions.py'))
    source = show('maisac_ros/ros/codec.py').replace(
        'from maisac_ros.storage.msg_definitions import', 'from msg_definitions_old import'
    )
    return load('codec_old', source)


# ------------------------------------------------------------------------------ inputs
def inputs(rng: np.random.Generator) -> dict[str, dict]:
    """One CPI's worth of what bs_tx, the channel and a consumer encode (the fast path's keywords)."""
    c = lambda *shape: rng.standard_normal(shape) + 1j * rng.standard_normal(shape)  # noqa: E731
    pulses = np.arange(L)
    common = dict(stamps=fast.sim_stamps((7 * L + pulses) * 1e-4), frame_id='bs', cpi=7, pulses=pulses, run_id=RUN)
    tx, rx = rng.uniform(-0.1, 0.1, (L, N_TX, 3)), rng.uniform(-0.1, 0.1, (L, N_RX, 3))
    y = c(L, N_RX)
    observation = dict(**common, n_pulses=L, design_id=DESIGN_ID)
    return {
        'Pulse': dict(
            **common,
            n_pulses=L,
            design_id=DESIGN_ID,
            x=c(L, N_TX),
            dl_symbols=c(L, K_DL),
            ul_symbols=np.zeros((L, 0), complex),
            tx=tx,
            rx=rx,
        ),
        'MAState': dict(**common, design_id=DESIGN_ID, tx=tx, rx=rx),
        'Observation bs': dict(
            **observation, observer='bs', observer_index=0, position_m=np.zeros(3), samples=y, combined=y[:, 0]
        ),
        'Observation eve': dict(
            **observation,
            observer='eve',
            observer_index=5,
            position_m=np.array([10.0, 20.0, 0.0]),
            samples=y[:, :1],
            combined=y[:, 0],
            reference=c(L, 1),
        ),
        'CpiStatus': dict(
            stamp=(1, 600_000),
            frame_id='bs',
            cpi=7,
            node='/eve_paper',
            pulses_expected=L,
            pulses_received=15,
            pulses_dropped_malformed=1,
            pulses_out_of_order=0,
            complete=False,
            run_id=RUN,
            foreign_messages=3,
            design_held=True,
        ),
    }


def reference_messages(rng: np.random.Generator) -> tuple[bytes, bytes]:
    """A ProbingReference and a Design (what the peeks read), encoded by the generic encoder."""
    code = np.exp(2j * np.pi * rng.random(L))
    header = {'stamp': {'sec': 1, 'nanosec': 0}, 'frame_id': 'bs'}
    reference = fast.encode_message(
        fast.PROBING_REFERENCE_TYPE,
        {
            'header': header,
            'run_id': RUN,
            'design_id': DESIGN_ID,
            'cpi': 7,
            'code': {'shape': [L], 're': code.real, 'im': code.imag},
            'sensing_norm': 0.4,
            'pri_s': 1e-4,
        },
    )
    design = fast.encode_message(
        fast.DESIGN_TYPE,
        {
            'header': header,
            'run_id': RUN,
            'design_id': DESIGN_ID,
            'scheme': 'proposed',
            'rho': 0.5,
            'valid_from_cpi': 3,
            'w': {'shape': [N_TX, K_DL], 're': rng.random(N_TX * K_DL), 'im': rng.random(N_TX * K_DL)},
            'tx_trajectory_m': rng.random(L * N_TX * 3),
            'rx_trajectory_m': rng.random(L * N_RX * 3),
            'n_pulses': L,
            'n_tx': N_TX,
            'n_rx': N_RX,
            'code': {'shape': [L], 're': code.real, 'im': code.imag},
            'metrics_json': '{"psi_eve": 9.3}',
            'feasible': True,
            'violations': [],
            'config_sha256': 'ab' * 32,
            'seed': 42,
        },
    )
    return reference, design


# ------------------------------------------------------------------------------ message trees
def _stamp(sec: int, nsec: int) -> dict:
    return {'stamp': {'sec': int(sec), 'nanosec': int(nsec)}, 'frame_id': 'bs'}


def _complex(z: np.ndarray) -> dict:
    return {'shape': [z.size], 're': np.ascontiguousarray(z.real), 'im': np.ascontiguousarray(z.imag)}


def trees(data: dict[str, dict]) -> dict[str, list[dict]]:
    """Every message of each kind as a tree of plain values (numpy arrays), the libraries' input."""
    out: dict[str, list[dict]] = {}
    p = data['Pulse']
    s = data['MAState']

    def state(i: int) -> dict:
        return {
            'header': _stamp(s['stamps'][0][i], s['stamps'][1][i]),
            'run_id': RUN,
            'cpi': 7,
            'pulse': i,
            'design_id': DESIGN_ID,
            'tx_positions_m': np.ascontiguousarray(s['tx'][i]).ravel(),
            'rx_positions_m': np.ascontiguousarray(s['rx'][i]).ravel(),
            'n_tx': N_TX,
            'n_rx': N_RX,
        }

    out['MAState'] = [state(i) for i in range(L)]
    out['Pulse'] = [
        {
            'header': _stamp(p['stamps'][0][i], p['stamps'][1][i]),
            'run_id': RUN,
            'cpi': 7,
            'pulse': i,
            'n_pulses': L,
            'design_id': DESIGN_ID,
            'x': _complex(p['x'][i]),
            'dl_symbols': _complex(p['dl_symbols'][i]),
            'ul_symbols': _complex(p['ul_symbols'][i]),
            'state': state(i),
        }
        for i in range(L)
    ]
    for kind in ('Observation bs', 'Observation eve'):
        o = data[kind]
        ref = o.get('reference')
        out[kind] = [
            {
                'header': _stamp(o['stamps'][0][i], o['stamps'][1][i]),
                'run_id': RUN,
                'cpi': 7,
                'pulse': i,
                'n_pulses': L,
                'observer': o['observer'],
                'observer_index': o['observer_index'],
                'observer_position_m': np.asarray(o['position_m'], float),
                'samples': _complex(o['samples'][i]),
                'combined': _complex(o['combined'][i : i + 1]),
                'design_id': DESIGN_ID,
                'reference': _complex(np.zeros(0, complex) if ref is None else ref[i]),
            }
            for i in range(L)
        ]
    st = dict(data['CpiStatus'])
    sec, nsec = st.pop('stamp')
    st.pop('frame_id')
    out['CpiStatus'] = [{'header': _stamp(sec, nsec), **st}]
    return out


def _lists(tree: Any) -> Any:
    """A tree with numpy arrays as lists (what mcap-ros2-support's encoder takes)."""
    if isinstance(tree, dict):
        return {k: _lists(v) for k, v in tree.items()}
    if isinstance(tree, np.ndarray):
        return tree.tolist()
    return tree


# ------------------------------------------------------------------------------ the libraries
class Rclpy:
    """rclpy.serialization over the typed maisac_msgs classes."""

    def __init__(self) -> None:
        import maisac_msgs.msg
        from rclpy.serialization import deserialize_message, serialize_message

        self.classes = maisac_msgs.msg
        self.serialize, self.deserialize = serialize_message, deserialize_message

    def build(self, msg_type: str, tree: dict) -> Any:
        import array

        from builtin_interfaces.msg import Time
        from std_msgs.msg import Header

        cls = getattr(self.classes, msg_type.rsplit('/', 1)[-1])

        def typed(cls: Any, values: dict) -> Any:
            fields = {}
            for name, v in values.items():
                if name == 'header':
                    v = Header(stamp=Time(**v['stamp']), frame_id=v['frame_id'])
                elif isinstance(v, dict):
                    v = typed(getattr(self.classes, 'MAState' if name == 'state' else 'ComplexArray'), v)
                elif isinstance(v, np.ndarray):
                    v = array.array('d', v.tobytes())
                elif name == 'shape':
                    v = array.array('I', v)
                fields[name] = v
            return cls(**fields)

        return typed(cls, tree)

    def encode(self, msg_type: str) -> Callable[[dict], bytes]:
        return lambda tree: self.serialize(self.build(msg_type, tree))

    def decode(self, msg_type: str) -> Callable[[bytes], Any]:
        cls = getattr(self.classes, msg_type.rsplit('/', 1)[-1])
        return lambda data: self.deserialize(data, cls)


class McapRos2:
    """mcap-ros2-support's dynamic encoders and decoders over the installed .msg text."""

    def __init__(self) -> None:
        from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

        self._gen, self._ser = generate_dynamic, serialize_dynamic

    def encode(self, msg_type: str) -> Callable[[dict], bytes]:
        enc = self._ser(msg_type, ros2msg_schema_text(msg_type))[msg_type]
        return lambda tree: enc(_lists(tree))

    def decode(self, msg_type: str) -> Callable[[bytes], Any]:
        return self._gen(msg_type, ros2msg_schema_text(msg_type))[msg_type]


class Rosbags:
    """rosbags' typestore over the installed .msg text (messages take numpy arrays)."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.store = get_typestore(Stores.EMPTY)
        for name in ('Pulse', 'Observation', 'CpiStatus', 'ProbingReference', 'Design'):
            types = get_types_from_msg(ros2msg_schema_text(T + name), T + name)
            self.store.register({k: v for k, v in types.items() if k not in self.store.types})

    def build(self, msg_type: str, tree: dict) -> Any:
        types = self.store.types

        def typed(name: str, values: dict) -> Any:
            fields = {}
            for key, v in values.items():
                if key == 'header':
                    v = types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](**v['stamp']), frame_id=v['frame_id']
                    )
                elif isinstance(v, dict):
                    v = typed(T + ('MAState' if key == 'state' else 'ComplexArray'), v)
                elif key == 'shape':
                    v = np.array(v, np.uint32)
                fields[key] = v
            return types[name](**fields)

        return typed(msg_type, tree)

    def encode(self, msg_type: str) -> Callable[[dict], bytes]:
        return lambda tree: self.store.serialize_cdr(self.build(msg_type, tree), msg_type)

    def decode(self, msg_type: str) -> Callable[[bytes], Any]:
        return lambda data: self.store.deserialize_cdr(data, msg_type)


# ------------------------------------------------------------------ a decoded message -> arrays
def pulse_arrays(m: Any) -> tuple:
    """What channel uses of a Pulse, read and checked by wire.values' rules."""
    values.check_index('Pulse', m.pulse, m.n_pulses, L)
    return (
        int(m.cpi),
        int(m.pulse),
        str(m.design_id),
        values.complex_from_msg(m.x, (N_TX,), 'Pulse.x'),
        values.complex_from_msg(m.dl_symbols, (K_DL,), 'Pulse.dl_symbols'),
        values.positions(m.state.tx_positions_m, (N_TX,), 'Pulse.state.tx_positions_m'),
        values.positions(m.state.rx_positions_m, (N_RX,), 'Pulse.state.rx_positions_m'),
        str(m.run_id),
    )


def observation_arrays(m: Any) -> tuple:
    """What bs_sensing uses of the BS's Observation."""
    values.check_index('Observation', m.pulse, m.n_pulses, L)
    return (
        int(m.cpi),
        int(m.pulse),
        values.positions(m.observer_position_m, (1,), 'Observation.observer_position_m')[0],
        values.complex_from_msg(m.samples, (N_RX,), 'Observation.samples'),
        complex(values.complex_from_msg(m.combined, (1,), 'Observation.combined')[0]),
        str(m.run_id),
    )


def observation_scalar(m: Any) -> tuple:
    """What the Eve detector and ue_rx use of an Observation (its samples checked, not kept)."""
    values.check_index('Observation', m.pulse, m.n_pulses, L)
    values.complex_from_msg(m.samples, (1,), 'Observation.samples')
    ref = values.complex_from_msg(m.reference, None, 'Observation.reference')
    return (
        int(m.cpi),
        int(m.pulse),
        int(m.observer_index),
        complex(values.complex_from_msg(m.combined, (1,), 'Observation.combined')[0]),
        complex(ref[0]),
        str(m.run_id),
    )


def status_values(m: Any) -> tuple:
    return (int(m.cpi), str(m.node), int(m.pulses_received), bool(m.complete), str(m.run_id), int(m.foreign_messages))


def peeked(m: Any, index: str) -> tuple:
    return (str(m.design_id), int(getattr(m, index)), str(m.run_id))


# ------------------------------------------------------------------------------ cases
@dataclass
class Case:
    name: str
    messages: int  # per call
    calls: dict[str, Callable[[], Any]] = field(default_factory=dict)
    check: Callable[[str, Any], Any] | None = None  # method, result -> comparable values


def cases(old: ModuleType, data: dict, reference: bytes, design: bytes) -> list[Case]:
    libs = {'rclpy': Rclpy(), 'mcap-ros2': McapRos2(), 'rosbags': Rosbags()}
    tree = trees(data)
    out: list[Case] = []
    encoders = {
        'Pulse': 'encode_pulses',
        'MAState': 'encode_ma_states',
        'Observation bs': 'encode_observations',
        'Observation eve': 'encode_observations',
    }
    for kind, fn in encoders.items():
        kw, msg_type = data[kind], T + kind.split()[0]
        case = Case(f'encode {kind}', L)
        case.calls['fast'] = lambda fn=fn, kw=kw: getattr(fast, fn)(**kw)
        case.calls['old'] = lambda fn=fn, kw=kw: getattr(old, fn)(**kw)
        for name, lib in libs.items():
            enc, msgs = lib.encode(msg_type), tree[kind]
            case.calls[name] = lambda enc=enc, msgs=msgs: [enc(m) for m in msgs]
        out.append(case)
    st = data['CpiStatus']
    case = Case('encode CpiStatus', 1)
    case.calls['fast'] = lambda: [fast.encode_cpi_status(**st)]
    case.calls['old'] = lambda: [old.encode_cpi_status(**st)]
    for name, lib in libs.items():
        enc = lib.encode(T + 'CpiStatus')
        case.calls[name] = lambda enc=enc: [enc(tree['CpiStatus'][0])]
    out.append(case)

    pulse = fast.encode_pulses(**data['Pulse'])[5]
    bs = fast.encode_observations(**data['Observation bs'])[5]
    eve = fast.encode_observations(**data['Observation eve'])[5]
    status = fast.encode_cpi_status(**st)
    decoders: list[tuple[str, bytes, str, Callable, Callable, Callable]] = [
        (
            'decode Pulse',
            pulse,
            'Pulse',
            lambda c: c.decode_pulse(pulse, **SIZES),
            pulse_arrays,
            lambda d: (d.cpi, d.pulse, d.design_id, d.x, d.dl_symbols, d.tx, d.rx, d.run_id),
        ),
        (
            'decode Observation bs',
            bs,
            'Observation',
            lambda c: c.decode_observation(bs, n_pulses=L, n_samples=N_RX, observer='bs'),
            observation_arrays,
            lambda d: (d.cpi, d.pulse, d.position_m, d.samples, d.combined, d.run_id),
        ),
        (
            'decode Observation eve (scalar)',
            eve,
            'Observation',
            lambda c: c.decode_observation_scalar(eve, n_pulses=L, n_samples=1, observer='eve'),
            observation_scalar,
            lambda d: (d.cpi, d.pulse, d.observer_index, d.combined, d.reference, d.run_id),
        ),
        (
            'decode CpiStatus',
            status,
            'CpiStatus',
            lambda c: c.decode_cpi_status(status),
            status_values,
            lambda d: (d.cpi, d.node, d.pulses_received, d.complete, d.run_id, d.foreign_messages),
        ),
        (
            'peek ProbingReference',
            reference,
            'ProbingReference',
            lambda c: c.peek_reference(reference),
            lambda m: peeked(m, 'cpi'),
            lambda d: d[:3],
        ),
        (
            'peek Design',
            design,
            'Design',
            lambda c: c.peek_design(design),
            lambda m: peeked(m, 'valid_from_cpi'),
            lambda d: d[:3],
        ),
    ]
    for name, buf, short, ours, read, comparable in decoders:
        case = Case(name, 1)
        case.calls['fast'] = lambda ours=ours: ours(fast)
        case.calls['old'] = lambda ours=ours: ours(old)
        for lib_name, lib in libs.items():
            dec = lib.decode(T + short)
            case.calls[lib_name] = lambda dec=dec, buf=buf, read=read: read(dec(buf))
        case.check = lambda method, result, comparable=comparable: (
            result if method not in ('fast', 'old') else comparable(result)
        )
        out.append(case)
    return out


def same(a: Any, b: Any) -> bool:
    """Equal values, arrays compared exactly."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return bool(a == b)


def check(case: Case) -> None:
    """Every method agrees: decoders' values, encoders' bytes read back (by rclpy) as the same message."""
    if case.check is not None:
        results = {m: case.check(m, call()) for m, call in case.calls.items()}
        for m, r in results.items():
            if not same(r, results['fast']):
                sys.exit(f'{case.name}: {m} disagrees with the fast path')
        return
    import maisac_msgs.msg
    from rclpy.serialization import deserialize_message

    kind = case.name.split()[1]
    cls = getattr(maisac_msgs.msg, kind)
    want = [deserialize_message(b, cls) for b in case.calls['fast']()]
    for m, call in case.calls.items():
        got = call()
        if m in ('old', 'mcap-ros2', 'rosbags') and [bytes(b) for b in got] != list(case.calls['fast']()):
            sys.exit(f'{case.name}: {m} wrote other bytes than the fast path')
        if [deserialize_message(bytes(b), cls) for b in got] != want:
            sys.exit(f'{case.name}: {m} encodes another message')


def per_message_us(call: Callable[[], Any], messages: int, seconds: float) -> float:
    """µs per message of ``call``, timed in a loop of about ``seconds``."""
    n, start = 0, time.perf_counter()
    while True:
        for _ in range(20):
            call()
        n += 20
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return elapsed / n / messages * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=7, help='interleaved rounds per case (least and median)')
    parser.add_argument('--seconds', type=float, default=0.1, help='length of one timing [s]')
    parser.add_argument('--old-rev', default='d74b716', help='git revision of the old fast path (ros/codec.py)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = load_old(args.old_rev, Path(tmp))
    rng = np.random.default_rng(0)
    data = inputs(rng)
    reference, design = reference_messages(rng)
    table = cases(old, data, reference, design)
    for case in table:
        check(case)
    print(
        f'µs per message, least of {args.repeats} interleaved rounds of {args.seconds:g} s '
        f'(fast = this checkout, old = {args.old_rev}); encode: arrays -> bytes, decode: bytes -> checked arrays'
    )
    header = f'{"case":32s} ' + ' '.join(f'{m:>9s}' for m in METHODS) + f' {"fast/old":>8s} {"(median)":>8s}'
    print(header)
    least: dict[str, dict[str, float]] = {}
    for case in table:
        times: dict[str, list[float]] = {m: [] for m in METHODS}
        for _ in range(args.repeats):
            for m in METHODS:
                times[m].append(per_message_us(case.calls[m], case.messages, args.seconds))
        least[case.name] = {m: min(t) for m, t in times.items()}
        ratio = least[case.name]['fast'] / least[case.name]['old']
        median = statistics.median(times['fast']) / statistics.median(times['old'])
        print(
            f'{case.name:32s} '
            + ' '.join(f'{least[case.name][m]:9.2f}' for m in METHODS)
            + f' {ratio:8.2f} {median:8.2f}'
        )
    for part in ('encode', 'decode'):
        rows = [n for n in PER_CPI if n.startswith(part) or (part == 'decode' and n.startswith('peek'))]
        totals = {m: sum(PER_CPI[n] * least[n][m] for n in rows) for m in METHODS}
        print(
            f'{"per CPI, " + part + " (µs)":32s} '
            + ' '.join(f'{totals[m]:9.0f}' for m in METHODS)
            + f' {totals["fast"] / totals["old"]:8.2f}'
        )


if __name__ == '__main__':
    main()
