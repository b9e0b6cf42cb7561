"""The codec's layouts are built from the .msg files: checked against rosidl and rclpy, and
against an independent CDR writer for .msg files that differ from the installed ones.

- The parser reads every installed .msg (and msg_defs/) as rosidl_adapter does.
- Drift: for every message of maisac_msgs, random contents (hypothesis, drawn from rclpy's
  own type description) encode to what rclpy deserialises to the same message and decode from
  rclpy's bytes to the same values; the default message of every installed type too.
- The fast paths are the ones taken for well-formed messages (not the exact reader).
- Modified .msg files (a ``string session`` after every header, where issue 11 put run_id, a
  ComplexArray added to Observation as issue 10 may, a field removed) compile to the bytes a
  straightforward CDR writer in this file produces, with no edit to the codec; a field the
  codec fills that is removed fails loudly.
"""

from __future__ import annotations

import importlib
import shutil
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_adapter.parser import parse_message_string
from rosidl_parser import definition as idl

from maisac_ros.resources import project_root
from maisac_ros.wire import messages as codec
from maisac_ros.wire.definitions import MsgDefinitions, parse_msg
from maisac_ros.wire.layout import default_value

MSG_DEFS = project_root() / 'msg_defs' / 'msg'
MAISAC_MSGS = sorted(p.stem for p in MSG_DEFS.glob('*.msg'))
INSTALLED_MSGS = sorted(Path(sys.prefix).glob('share/*/msg/*.msg'))
N_TX, N_RX, K_DL, K_UL, L = 6, 6, 2, 2, 16
SIZES = dict(n_pulses=L, n_tx=N_TX, n_rx=N_RX, k_dl=K_DL, k_ul=K_UL)


# ------------------------------------------------------------------------------ the parser
def _rosidl_default(field, value):
    """rosidl_adapter's parsed default in the codec's form (bool as 0/1, str as bytes, tuple)."""
    if value is None:
        return None
    if isinstance(value, list):
        return tuple(int(v) if isinstance(v, bool) else v for v in value)
    if isinstance(value, bool):
        return int(value)
    return value.encode() if isinstance(value, str) else value


@pytest.mark.parametrize(
    'path', INSTALLED_MSGS + sorted(MSG_DEFS.glob('*.msg')), ids=lambda p: f'{p.parent.parent.name}/{p.stem}'
)
def test_parser_reads_every_msg_as_rosidl(path):
    pkg = path.parent.parent.name if path.parent.parent.name != 'msg_defs' else 'maisac_msgs'
    text = path.read_text()
    ours = parse_msg(text, f'{pkg}/{path.stem}')
    ref = parse_message_string(pkg, path.stem, text)
    assert [c.name for c in ours.constants] == [c.name for c in ref.constants]
    assert [f.name for f in ours.fields] == [f.name for f in ref.fields]
    for f, r in zip(ours.fields, ref.fields, strict=True):
        want_type = r.type.type if r.type.is_primitive_type() else f'{r.type.pkg_name}/msg/{r.type.type}'
        assert f.type == want_type
        assert (f.array is not None) == r.type.is_array
        if r.type.is_array:
            assert f.length == r.type.array_size
            assert (f.array == 'sequence') == (r.type.array_size is None or r.type.is_upper_bound)
        assert f.string_bound == r.type.string_upper_bound
        assert (f.default is None) == (r.default_value is None)
        if f.type != 'string' or f.array is None:
            assert default_value(f) == _rosidl_default(f, r.default_value)


def test_parser_rejects_a_line_that_is_no_field():
    with pytest.raises(ValueError, match='line'):
        parse_msg('uint32\n', 'p/T')
    with pytest.raises(ValueError, match='line'):
        parse_msg('float64[x] a\n', 'p/T')


# ------------------------------------------------------------------------------ random contents
_TEXT = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=12)


def _msg_class(t: idl.NamespacedType):
    return getattr(importlib.import_module('.'.join(t.namespaces)), t.name)


def _strategy(t) -> st.SearchStrategy:
    """Values of one field, from rclpy's type description (independent of the codec's parser)."""
    if isinstance(t, idl.BasicType):
        name = t.typename
        if name == 'boolean':
            return st.booleans()
        if name in ('double', 'float'):
            return st.floats(allow_nan=False, allow_infinity=False, width=64 if name == 'double' else 32)
        bits = int(name.removeprefix('u').removeprefix('int'))
        if name.startswith('u'):
            return st.integers(0, 2**bits - 1)
        return st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    if isinstance(t, idl.AbstractString):
        return _TEXT
    if isinstance(t, idl.Array):
        return st.lists(_strategy(t.value_type), min_size=t.size, max_size=t.size)
    if isinstance(t, idl.AbstractSequence):
        bound = t.maximum_size if isinstance(t, idl.BoundedSequence) else 5
        return st.lists(_strategy(t.value_type), max_size=bound)
    assert isinstance(t, idl.NamespacedType), t
    return _message_strategy(_msg_class(t))


def _message_strategy(cls) -> st.SearchStrategy:
    names = list(cls.get_fields_and_field_types())
    return st.fixed_dictionaries({n: _strategy(t) for n, t in zip(names, cls.SLOT_TYPES, strict=True)})


def _to_msg(cls, value: dict):
    """The rclpy message of nested values."""
    kwargs = {}
    slots = dict(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True))
    for name, v in value.items():
        t = slots[name]
        if isinstance(t, idl.NamespacedType):
            v = _to_msg(_msg_class(t), v)
        elif isinstance(t, idl.AbstractNestedType) and isinstance(t.value_type, idl.NamespacedType):
            v = [_to_msg(_msg_class(t.value_type), e) for e in v]
        kwargs[name] = v
    return cls(**kwargs)


def _plain(value):
    """Decoded values as plain Python (arrays as lists)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _round_trip(msg_type: str, cls, value: dict) -> None:
    msg = _to_msg(cls, value)
    theirs = serialize_message(msg)
    ours = codec.encode_message(msg_type, value)
    assert len(ours) <= len(theirs)  # rclpy's buffer may end in bytes past the message
    assert deserialize_message(ours, cls) == msg
    assert _plain(codec.decode_message(theirs, msg_type)) == value


@pytest.mark.parametrize('name', MAISAC_MSGS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_maisac_message_round_trips_like_rclpy(name, data):
    """The drift test: a field edited in a .msg is what the codec then writes and reads."""
    cls = getattr(importlib.import_module('maisac_msgs.msg'), name)
    _round_trip(f'maisac_msgs/msg/{name}', cls, data.draw(_message_strategy(cls)))


# fixed arrays, bounded sequences, sequences of messages and of strings, defaults
OTHER_TYPES = [
    'geometry_msgs/msg/Quaternion',
    'geometry_msgs/msg/PoseWithCovarianceStamped',
    'sensor_msgs/msg/CameraInfo',
    'sensor_msgs/msg/JointState',
    'rcl_interfaces/msg/ParameterDescriptor',
    'visualization_msgs/msg/InteractiveMarkerFeedback',
]


@pytest.mark.parametrize('msg_type', OTHER_TYPES)
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_other_layouts_round_trip_like_rclpy(msg_type, data):
    pkg, _, name = msg_type.split('/')
    cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    _round_trip(msg_type, cls, data.draw(_message_strategy(cls)))


@pytest.mark.parametrize('path', INSTALLED_MSGS, ids=lambda p: f'{p.parent.parent.name}/{p.stem}')
def test_default_message_of_every_installed_type(path):
    """Fields left out take the .msg default (values, fixed-array sizes), as rclpy's constructor."""
    pkg, name = path.parent.parent.name, path.stem
    cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    ours = codec.encode_message(f'{pkg}/msg/{name}', {})
    assert len(ours) <= len(serialize_message(cls()))
    assert deserialize_message(ours, cls) == cls()


# ------------------------------------------------------------------------------ fast paths
@pytest.fixture
def no_exact_path(monkeypatch):
    """Fail if a decoder falls back to the field-by-field reader."""

    def refuse(*args, **kwargs):
        raise AssertionError('the exact reader was used for a well-formed message')

    for name in ('_decode_pulse_exact', '_decode_observation_exact'):
        monkeypatch.setattr(codec, name, refuse)
    monkeypatch.setattr(codec.FieldReader, 'message', refuse)


_NAMES = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=24)


@settings(max_examples=60, deadline=None)
@given(frame=_NAMES, design=_NAMES, observer=_NAMES, node=_NAMES, run=_NAMES, seed=st.integers(0, 2**32 - 1))
def test_fast_paths_taken_for_any_strings(frame, design, observer, node, run, seed):
    """Well-formed Pulse, Observation, CpiStatus bytes (any string lengths, so every alignment)
    take the fast decoders, and the peeks (and the recorder's run id reader) read them."""
    rng = np.random.default_rng(seed)
    with pytest.MonkeyPatch.context() as mp:  # (a function-scoped fixture does not mix with @given)

        def refuse(*args, **kwargs):
            raise AssertionError('the exact reader was used for a well-formed message')

        mp.setattr(codec.FieldReader, 'message', refuse)
        c = lambda *shape: rng.standard_normal(shape) + 1j * rng.standard_normal(shape)  # noqa: E731
        stamps = (np.array([3]), np.array([7]))
        x, dl, ul = c(1, N_TX), c(1, K_DL), c(1, K_UL)
        tx, rx = rng.random((1, N_TX, 3)), rng.random((1, N_RX, 3))
        (pulse,) = codec.encode_pulses(
            stamps=stamps,
            frame_id=frame,
            cpi=4,
            pulses=np.array([9]),
            n_pulses=L,
            design_id=design,
            x=x,
            dl_symbols=dl,
            ul_symbols=ul,
            tx=tx,
            rx=rx,
            run_id=run,
        )
        p = codec.decode_pulse(pulse, **SIZES)
        assert (p.cpi, p.pulse, p.design_id, p.run_id) == (4, 9, design, run)
        assert codec.run_id_reader(codec.PULSE_TYPE)(pulse) == run.encode()
        assert p.x.tobytes() == x[0].tobytes() and p.ul_symbols.tobytes() == ul[0].tobytes()
        assert p.tx.tobytes() == tx[0].tobytes() and p.rx.tobytes() == rx[0].tobytes()
        assert codec.peek_cpi(pulse, codec.PULSE_TYPE) == 4
        y = c(N_RX)
        obs = codec.encode_observation(
            stamp=(1, 2),
            frame_id=frame,
            cpi=5,
            pulse=3,
            n_pulses=L,
            observer=observer,
            observer_index=2,
            position_m=np.array([1.0, 2.0, 3.0]),
            samples=y,
            combined=y[1],
            design_id=design,
            run_id=run,
        )
        o = codec.decode_observation(obs, n_pulses=L, n_samples=N_RX, observer=observer)
        assert (o.cpi, o.pulse, o.observer, o.observer_index, o.design_id, o.run_id) == (
            5,
            3,
            observer,
            2,
            design,
            run,
        )
        assert o.samples.tobytes() == y.tobytes() and o.combined == y[1]
        scalar = codec.decode_observation_scalar(obs, n_pulses=L, n_samples=N_RX, observer=observer)
        assert scalar == (5, 3, 2, y[1], design, None, run)
        assert codec.run_id_reader(codec.OBSERVATION_TYPE)(obs) == run.encode()
        assert codec.peek_cpi(obs) == 5
        # Eve's, with her direct-path reference sample (docs/model.md §9)
        eve = codec.encode_observation(
            stamp=(1, 2),
            frame_id=frame,
            cpi=5,
            pulse=3,
            n_pulses=L,
            observer=observer,
            observer_index=2,
            position_m=np.array([1.0, 2.0, 3.0]),
            samples=y[:1],
            combined=y[0],
            design_id=design,
            reference=y[2],
            run_id=run,
        )
        scalar = codec.decode_observation_scalar(eve, n_pulses=L, n_samples=1, observer=observer)
        assert scalar == (5, 3, 2, y[0], design, y[2], run)
        assert codec.decode_observation(eve, n_pulses=L, n_samples=1, observer=observer).reference == y[2]
        status = codec.encode_cpi_status(
            stamp=(1, 2),
            frame_id=frame,
            cpi=8,
            node=node,
            pulses_expected=L,
            pulses_received=3,
            pulses_dropped_malformed=2,
            pulses_out_of_order=1,
            complete=True,
            run_id=run,
            foreign_messages=11,
            design_held=True,
        )
        assert codec.decode_cpi_status(status) == (8, node, L, 3, 2, 1, True, run, 11, True)
        assert codec.run_id_reader(codec.CPI_STATUS_TYPE)(status) == run.encode()


def test_fast_decoders_with_rclpy_bytes(no_exact_path):
    """rclpy's own bytes (not only the codec's) take the fast path."""
    from maisac_msgs.msg import CpiStatus, Observation

    from maisac_ros.ros import convert

    msg = Observation(
        header=convert.header(1.5),
        cpi=7,
        pulse=15,
        n_pulses=L,
        observer='eve',
        observer_index=3,
        observer_position_m=convert.float64_to_seq(np.ones(3)),
        samples=convert.complex_to_msg(np.array([1 + 2j])),
        combined=convert.complex_to_msg(np.array([1 + 2j])),
        design_id='proposed-1',
    )
    data = serialize_message(msg)
    assert codec.decode_observation_scalar(data, n_pulses=L, n_samples=1, observer='eve') == (
        7,
        15,
        3,
        1 + 2j,
        'proposed-1',
        None,  # the reference left unset by the typed message
        '',
    )
    msg.run_id = 'r-1'
    assert codec.decode_observation_scalar(serialize_message(msg), n_pulses=L, n_samples=1, observer='eve').run_id == (
        'r-1'
    )
    status = CpiStatus(
        header=convert.header(0.1),
        run_id='r-2',
        cpi=2,
        node='/n',
        pulses_expected=L,
        pulses_received=L,
        foreign_messages=5,
        complete=True,
    )
    assert codec.decode_cpi_status(serialize_message(status)) == (2, '/n', L, L, 0, 0, True, 'r-2', 5, False)


# ------------------------------------------------------------------------------ modified .msg
_FORMATS = {
    'bool': '?',
    'byte': 'B',
    'char': 'B',
    'int8': 'b',
    'uint8': 'B',
    'int16': 'h',
    'uint16': 'H',
    'int32': 'i',
    'uint32': 'I',
    'int64': 'q',
    'uint64': 'Q',
    'float32': 'f',
    'float64': 'd',
}


def cdr_write(prefixes: list[Path], msg_type: str, value: dict) -> bytes:
    """Independent, straightforward CDR writer: reads the .msg texts under ``prefixes`` itself
    (first ``share/<pkg>/msg/<T>.msg`` found), every field's value must be given. Alignment is
    relative to the payload after the 4-byte encapsulation; strings carry their NUL; a sequence
    is a uint32 count then its elements (each aligned as it is written, so an empty sequence
    aligns nothing)."""
    out = bytearray(b'\x00\x01\x00\x00')

    def primitive(type_: str, v) -> None:
        fmt = '<' + _FORMATS[type_]
        out.extend(bytes(-(len(out) - 4) % struct.calcsize(fmt)))
        out.extend(struct.pack(fmt, v))

    def element(pkg: str, type_: str, v) -> None:
        if type_ in _FORMATS:
            primitive(type_, v)
        elif type_ == 'string':
            primitive('uint32', len(v.encode()) + 1)
            out.extend(v.encode() + b'\x00')
        else:
            message(pkg, type_, v)

    def message(pkg: str, type_: str, v: dict) -> None:
        pkg, type_ = type_.split('/') if '/' in type_ else (pkg, type_)
        path = next(
            p / 'share' / pkg / 'msg' / f'{type_}.msg'
            for p in prefixes
            if (p / 'share' / pkg / 'msg' / f'{type_}.msg').is_file()
        )
        for line in path.read_text().splitlines():
            line = line.split('#')[0].strip()
            if not line or '=' in line:
                continue
            field_type, name = line.split()[:2]
            if field_type.endswith('[]'):
                primitive('uint32', len(v[name]))
                for item in v[name]:
                    element(pkg, field_type[:-2], item)
            else:
                element(pkg, field_type, v[name])

    pkg, _, name = msg_type.split('/')
    message(pkg, name, value)
    return bytes(out)


def _with_session(text: str) -> str:
    """A ``string session`` added right after the header (where issue 11 put ``run_id``)."""
    return text.replace('std_msgs/Header header', 'std_msgs/Header header\nstring session  # a new field', 1)


@pytest.fixture
def modified(tmp_path) -> tuple[codec.Codec, list[Path]]:
    """maisac_msgs with a session after every header and an Observation carrying one more
    ComplexArray (``spare``) before its design_id, under tmp_path/share; std_msgs from the venv."""
    share = tmp_path / 'share' / 'maisac_msgs' / 'msg'
    share.mkdir(parents=True)
    for path in MSG_DEFS.glob('*.msg'):
        shutil.copy(path, share / path.name)
    for path in share.glob('*.msg'):
        path.write_text(_with_session(path.read_text()))
    obs = share / 'Observation.msg'
    obs.write_text(obs.read_text().replace('string design_id', 'ComplexArray spare  # a new field\nstring design_id'))
    prefixes = [tmp_path, Path(sys.prefix)]
    return codec.Codec(MsgDefinitions(prefixes)), prefixes


def _complex(z) -> dict:
    z = np.atleast_1d(z)
    return {'shape': list(z.shape), 're': z.real.ravel().tolist(), 'im': z.imag.ravel().tolist()}


def _header(sec: int, nanosec: int, frame: str = 'bs') -> dict:
    return {'stamp': {'sec': sec, 'nanosec': nanosec}, 'frame_id': frame}


def test_added_and_removed_fields_compile_to_the_independent_writers_bytes(tmp_path):
    """A .msg with a field inserted in the middle and one removed: the generic encoder writes
    the independent writer's bytes, the reader reads them back."""
    share = tmp_path / 'share' / 'maisac_msgs' / 'msg'
    share.mkdir(parents=True)
    shutil.copy(MSG_DEFS / 'ComplexArray.msg', share)
    text = _with_session((MSG_DEFS / 'Observation.msg').read_text())
    text = text.replace('float64[] observer_position_m', '')  # removed
    text = text.replace('uint32 observer_index', 'uint32 observer_index\nint16[] taps\nbool ok\nfloat32 gain')
    (share / 'Observation.msg').write_text(text)
    prefixes = [tmp_path, Path(sys.prefix)]
    modified_codec = codec.Codec(MsgDefinitions(prefixes))
    rng = np.random.default_rng(5)
    for session, taps, samples in (
        ('', [], np.zeros(0)),
        ('r', [-3], rng.standard_normal(1)),
        ('run-12', [1, 2, 3], rng.standard_normal(5) + 1j),
    ):
        value = {
            'header': _header(4, 99, 'frame'),
            'run_id': '',
            'session': session,
            'cpi': 3,
            'pulse': 1,
            'n_pulses': L,
            'observer': 'bs',
            'observer_index': 0,
            'taps': taps,
            'ok': True,
            'gain': 0.5,
            'samples': _complex(samples),
            'combined': _complex(samples[:1]),
            'design_id': 'd-1',
            'reference': _complex(samples[:1]),
        }
        want = cdr_write(prefixes, codec.OBSERVATION_TYPE, value)
        assert modified_codec.encode_message(codec.OBSERVATION_TYPE, value) == want
        assert _plain(modified_codec.decode_message(want, codec.OBSERVATION_TYPE)) == value
    with pytest.raises(KeyError, match='observer_position_m'):  # the codec fills it: loud
        modified_codec.encode_observation(
            stamp=(0, 0),
            frame_id='bs',
            cpi=0,
            pulse=0,
            n_pulses=L,
            observer='bs',
            observer_index=0,
            position_m=np.zeros(3),
            samples=np.ones(1),
            combined=1,
            design_id='d',
        )


def test_node_codec_follows_new_fields_without_edits(modified, monkeypatch):
    """The node-facing encoders write the new fields as defaults (session '', an empty
    ComplexArray) and the run id they are given, the decoders and peeks read messages that carry
    them, on the fast path."""
    mc, prefixes = modified
    rng = np.random.default_rng(6)
    y = rng.standard_normal(1) + 1j * rng.standard_normal(1)
    position = rng.standard_normal(3)
    obs_value = {
        'header': _header(1, 500, 'bs'),
        'run_id': '',
        'session': '',
        'cpi': 7,
        'pulse': 15,
        'n_pulses': L,
        'observer': 'eve',
        'observer_index': 3,
        'observer_position_m': position.tolist(),
        'samples': _complex(y),
        'combined': _complex(y),
        'spare': {'shape': [], 're': [], 'im': []},
        'design_id': 'd-7',
        'reference': _complex(np.zeros(0)),  # none: what the codec writes when it is not given
    }
    ours = mc.encode_observation(
        stamp=(1, 500),
        frame_id='bs',
        cpi=7,
        pulse=15,
        n_pulses=L,
        observer='eve',
        observer_index=3,
        position_m=position,
        samples=y,
        combined=y[0],
        design_id='d-7',
    )
    assert ours == cdr_write(prefixes, codec.OBSERVATION_TYPE, obs_value)

    x, dl = rng.standard_normal(N_TX) + 0j, rng.standard_normal(K_DL) + 1j
    tx, rx = rng.random((N_TX, 3)), rng.random((N_RX, 3))
    state = {
        'header': _header(2, 0),
        'run_id': '',
        'session': 'run-7',
        'cpi': 4,
        'pulse': 9,
        'design_id': 'd-7',
        'tx_positions_m': tx.ravel().tolist(),
        'rx_positions_m': rx.ravel().tolist(),
        'n_tx': N_TX,
        'n_rx': N_RX,
    }
    pulse_value = {
        'header': _header(2, 0),
        'run_id': '',
        'session': 'run-7',
        'cpi': 4,
        'pulse': 9,
        'n_pulses': L,
        'design_id': 'd-7',
        'x': _complex(x),
        'dl_symbols': _complex(dl),
        'ul_symbols': _complex(np.zeros(0)),
        'state': state,
    }
    (ours,) = mc.encode_pulses(
        stamps=(np.array([2]), np.array([0])),
        frame_id='bs',
        cpi=4,
        pulses=np.array([9]),
        n_pulses=L,
        design_id='d-7',
        x=x[None],
        dl_symbols=dl[None],
        ul_symbols=np.zeros((1, 0), complex),
        tx=tx[None],
        rx=rx[None],
        run_id='run-7',
    )
    assert ours == cdr_write(
        prefixes,
        codec.PULSE_TYPE,
        {**pulse_value, 'run_id': 'run-7', 'session': '', 'state': {**state, 'run_id': 'run-7', 'session': ''}},
    )
    status_value = {
        'header': _header(0, 3200000),
        'run_id': '',
        'session': '',
        'cpi': 77,
        'node': '/eve_paper',
        'pulses_expected': L,
        'pulses_received': 14,
        'pulses_dropped_malformed': 1,
        'pulses_out_of_order': 2,
        'foreign_messages': 0,
        'complete': False,
        'design_held': False,
    }
    status = mc.encode_cpi_status(
        stamp=(0, 3200000),
        frame_id='bs',
        cpi=77,
        node='/eve_paper',
        pulses_expected=L,
        pulses_received=14,
        pulses_dropped_malformed=1,
        pulses_out_of_order=2,
        complete=False,
        run_id='run-7',
        foreign_messages=3,
    )
    assert status == cdr_write(
        prefixes, codec.CPI_STATUS_TYPE, {**status_value, 'run_id': 'run-7', 'foreign_messages': 3}
    )

    # messages that carry the new fields, read on the fast path
    def refuse(*args, **kwargs):
        raise AssertionError('the exact reader was used for a well-formed message')

    monkeypatch.setattr(codec.FieldReader, 'message', refuse)
    carried = cdr_write(
        prefixes,
        codec.OBSERVATION_TYPE,
        {
            **obs_value,
            'run_id': 'r-6',
            'session': 'run-7',
            'spare': _complex(np.ones(4)),
            'reference': _complex(np.array([0.5j])),
        },
    )
    scalar = mc.decode_observation_scalar(carried, n_pulses=L, n_samples=1, observer='eve')
    assert scalar == (7, 15, 3, y[0], 'd-7', 0.5j, 'r-6')
    o = mc.decode_observation(carried, n_pulses=L, n_samples=1, observer='eve')
    assert o.position_m.tolist() == position.tolist() and o.samples.tolist() == y.tolist()
    assert mc.peek_cpi(carried) == 7
    p = mc.decode_pulse(cdr_write(prefixes, codec.PULSE_TYPE, pulse_value), **SIZES)
    assert (p.cpi, p.pulse, p.design_id) == (4, 9, 'd-7')
    assert p.x.tolist() == x.tolist() and p.tx.tolist() == tx.tolist() and p.ul_symbols.shape == (0,)
    carried = cdr_write(prefixes, codec.CPI_STATUS_TYPE, {**status_value, 'run_id': 'r-8', 'session': 'run-7'})
    assert mc.decode_cpi_status(carried) == (77, '/eve_paper', L, 14, 1, 2, False, 'r-8', 0, False)
    code = np.exp(1j * np.arange(L))
    reference = {
        'header': _header(1, 0),
        'run_id': 'r-9',
        'session': 'run-7',
        'design_id': 'proposed-3',
        'cpi': 123,
        'design_held': True,
        'code': _complex(code),
        'sensing_norm': 0.4,
        'pri_s': 1e-4,
    }
    assert mc.peek_reference(cdr_write(prefixes, codec.PROBING_REFERENCE_TYPE, reference)) == (
        'proposed-3',
        123,
        'r-9',
        True,
    )
    design = {
        'header': _header(1, 0),
        'run_id': 'r-10',
        'session': 'run-7',
        'design_id': 'proposed-3',
        'scheme': 'proposed',
        'rho': 0.5,
        'valid_from_cpi': 77,
        'held': False,
        'w': _complex(np.ones((N_TX, K_DL))),
        'tx_trajectory_m': [0.0] * 3,
        'rx_trajectory_m': [],
        'n_pulses': L,
        'n_tx': N_TX,
        'n_rx': N_RX,
        'code': _complex(code),
        'metrics_json': '{}',
        'feasible': False,
        'violations': ['sinr_bs', 'é'],
        'config_sha256': 'ab',
        'seed': 42,
    }
    assert mc.peek_design(cdr_write(prefixes, codec.DESIGN_TYPE, design)) == ('proposed-3', 77, 'r-10', False)
    monkeypatch.undo()  # the generic decoder is the field-by-field reader
    assert _plain(mc.decode_message(cdr_write(prefixes, codec.DESIGN_TYPE, design), codec.DESIGN_TYPE)) == {
        **design,
        'w': {'shape': [N_TX, K_DL], 're': [1.0] * N_TX * K_DL, 'im': [0.0] * N_TX * K_DL},
    }


def test_a_removed_field_the_decoders_read_fails_loudly(tmp_path):
    share = tmp_path / 'share' / 'maisac_msgs' / 'msg'
    share.mkdir(parents=True)
    shutil.copy(MSG_DEFS / 'ComplexArray.msg', share)
    (share / 'Observation.msg').write_text(
        (MSG_DEFS / 'Observation.msg').read_text().replace('uint32 observer_index', '')
    )
    mc = codec.Codec(MsgDefinitions([tmp_path, Path(sys.prefix)]))
    data = codec.encode_observation(
        stamp=(0, 0),
        frame_id='bs',
        cpi=0,
        pulse=0,
        n_pulses=L,
        observer='eve',
        observer_index=0,
        position_m=np.zeros(3),
        samples=np.ones(1),
        combined=1,
        design_id='d',
    )
    without = mc.encode_message(
        codec.OBSERVATION_TYPE,
        {k: v for k, v in codec.decode_message(data, codec.OBSERVATION_TYPE).items() if k != 'observer_index'},
    )
    with pytest.raises(KeyError, match='observer_index'):
        mc.decode_observation_scalar(without, n_pulses=L, n_samples=1, observer='eve')
