"""The CDR codec (no ROS): µs per message, the hand-written layouts vs the ones built from .msg.

``old`` is ``maisac_ros/ros/codec.py`` at --old-rev (default d015a3f, the last commit with the
layouts written out by hand), loaded from git into a temporary module; ``new`` is the codec of
this checkout, whose layouts are compiled from the installed .msg files. Both run on the same
inputs, interleaved, --repeats times; the median and the least µs per message are printed
with new/old (the least is the one to compare on a loaded machine).

Cases (the paper's sizes: N_tx = N_rx = 6, K_DL = 2, L = 16 pulses a CPI):
  encode: a CPI of 16 Pulses (bs_tx), 16 MAStates (bs_tx), 16 BS Observations (N_rx samples)
          and 16 Eve Observations (channel), per message; one CpiStatus (every consumer)
  decode: a Pulse (channel), a BS Observation (bs_sensing), decode_observation_scalar of an
          Eve Observation (eve_<detector>, ue_rx), a CpiStatus (bs_tx), the ProbingReference
          and Design peeks (every CPI), peek_cpi (a malformed message)
The outputs are checked equal (bytes of the encoders, values of the decoders) before timing.
Run: .venv/bin/python benchmarks/bench_codec.py [--repeats 9] [--old-rev REV]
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
from pathlib import Path
from types import ModuleType

import numpy as np

from maisac_ros.ros import codec as new

ROOT = Path(__file__).resolve().parents[1]
N_TX, N_RX, K_DL, L = 6, 6, 2, 16
SIZES = dict(n_pulses=L, n_tx=N_TX, n_rx=N_RX, k_dl=K_DL, k_ul=2)


def load_old(rev: str, tmp: Path) -> ModuleType:
    """``maisac_ros/ros/codec.py`` at ``rev`` as a module of its own."""
    source = subprocess.run(
        ['git', '-C', str(ROOT), 'show', f'{rev}:maisac_ros/ros/codec.py'], check=True, capture_output=True, text=True
    ).stdout
    path = tmp / 'codec_old.py'
    path.write_text(source)
    spec = importlib.util.spec_from_file_location('codec_old', path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules['codec_old'] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def inputs(rng: np.random.Generator) -> dict:
    """One CPI's worth of what bs_tx and the channel encode."""
    c = lambda *shape: rng.standard_normal(shape) + 1j * rng.standard_normal(shape)  # noqa: E731
    pulses = np.arange(L)
    common = dict(stamps=new.sim_stamps((7 * L + pulses) * 1e-4), frame_id='bs', cpi=7, pulses=pulses)
    design = 'proposed-0123456789ab'
    tx, rx = rng.uniform(-0.1, 0.1, (L, N_TX, 3)), rng.uniform(-0.1, 0.1, (L, N_RX, 3))
    y = c(L, N_RX)
    return {
        'pulse': dict(
            **common,
            n_pulses=L,
            design_id=design,
            x=c(L, N_TX),
            dl_symbols=c(L, K_DL),
            ul_symbols=np.zeros((L, 0), complex),
            tx=tx,
            rx=rx,
        ),
        'ma_state': dict(**common, design_id=design, tx=tx, rx=rx),
        'obs_bs': dict(
            **common,
            n_pulses=L,
            observer='bs',
            observer_index=0,
            position_m=np.zeros(3),
            samples=y,
            combined=y[:, 0],
            design_id=design,
        ),
        'obs_eve': dict(
            **common,
            n_pulses=L,
            observer='eve',
            observer_index=5,
            position_m=np.array([10.0, 20.0, 0.0]),
            samples=y[:, :1],
            combined=y[:, 0],
            design_id=design,
        ),
        'status': dict(
            stamp=(1, 600_000),
            frame_id='bs',
            cpi=7,
            node='/eve_paper',
            pulses_expected=L,
            pulses_received=15,
            pulses_dropped_malformed=1,
            pulses_out_of_order=0,
            complete=False,
        ),
    }


def reference_messages(rng: np.random.Generator) -> tuple[bytes, bytes]:
    """A ProbingReference and a Design (what the peeks read), encoded by the generic encoder."""
    code = np.exp(2j * np.pi * rng.random(L))
    header = {'stamp': {'sec': 1, 'nanosec': 0}, 'frame_id': 'bs'}
    reference = new.encode_message(
        new.PROBING_REFERENCE_TYPE,
        {
            'header': header,
            'design_id': 'proposed-0123456789ab',
            'cpi': 7,
            'code': {'shape': [L], 're': code.real, 'im': code.imag},
            'sensing_norm': 0.4,
            'pri_s': 1e-4,
        },
    )
    design = new.encode_message(
        new.DESIGN_TYPE,
        {
            'header': header,
            'design_id': 'proposed-0123456789ab',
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


def same(a: object, b: object) -> bool:
    """Equal values, arrays compared exactly (dataclasses and tuples field by field)."""
    if hasattr(a, '__dataclass_fields__'):
        return all(same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)  # type: ignore[attr-defined]
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def cases(old: ModuleType, data: dict, reference: bytes, design: bytes) -> list[tuple[str, int, Callable, Callable]]:
    """(name, messages per call, old call, new call)."""
    pulse_bytes = new.encode_pulses(**data['pulse'])
    bs_bytes = new.encode_observations(**data['obs_bs'])
    eve_bytes = new.encode_observations(**data['obs_eve'])
    status = new.encode_cpi_status(**data['status'])
    out = []
    for name, kind, fn in (
        ('encode_pulses', 'pulse', 'encode_pulses'),
        ('encode_ma_states', 'ma_state', 'encode_ma_states'),
        ('encode_observations bs', 'obs_bs', 'encode_observations'),
        ('encode_observations eve', 'obs_eve', 'encode_observations'),
    ):
        kw = data[kind]
        out.append((name, L, lambda fn=fn, kw=kw: getattr(old, fn)(**kw), lambda fn=fn, kw=kw: getattr(new, fn)(**kw)))
    st = data['status']
    out += [
        ('encode_cpi_status', 1, lambda: old.encode_cpi_status(**st), lambda: new.encode_cpi_status(**st)),
        (
            'decode_pulse',
            1,
            lambda: old.decode_pulse(pulse_bytes[5], **SIZES),
            lambda: new.decode_pulse(pulse_bytes[5], **SIZES),
        ),
        (
            'decode_observation bs',
            1,
            lambda: old.decode_observation(bs_bytes[5], n_pulses=L, n_samples=N_RX, observer='bs'),
            lambda: new.decode_observation(bs_bytes[5], n_pulses=L, n_samples=N_RX, observer='bs'),
        ),
        (
            'decode_observation_scalar eve',
            1,
            lambda: old.decode_observation_scalar(eve_bytes[5], n_pulses=L, n_samples=1, observer='eve'),
            lambda: new.decode_observation_scalar(eve_bytes[5], n_pulses=L, n_samples=1, observer='eve'),
        ),
        ('decode_cpi_status', 1, lambda: old.decode_cpi_status(status), lambda: new.decode_cpi_status(status)),
        ('peek_reference', 1, lambda: old.peek_reference(reference), lambda: new.peek_reference(reference)),
        ('peek_design', 1, lambda: old.peek_design(design), lambda: new.peek_design(design)),
        (
            'peek_cpi',
            1,
            lambda: old.peek_cpi(pulse_bytes[5]),
            lambda: new.peek_cpi(pulse_bytes[5], new.PULSE_TYPE),
        ),
    ]
    return out


def per_message_us(call: Callable, messages: int, seconds: float) -> float:
    """µs per message of ``call``, timed in a loop of about ``seconds``."""
    n, start = 0, time.perf_counter()
    while True:
        for _ in range(50):
            call()
        n += 50
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return elapsed / n / messages * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=9, help='interleaved timings per case (median reported)')
    parser.add_argument('--seconds', type=float, default=0.1, help='length of one timing [s]')
    parser.add_argument('--old-rev', default='d015a3f', help='git revision of the old codec')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = load_old(args.old_rev, Path(tmp))
    rng = np.random.default_rng(0)
    data = inputs(rng)
    reference, design = reference_messages(rng)
    table = cases(old, data, reference, design)
    for name, _, old_call, new_call in table:
        if not same(old_call(), new_call()):
            sys.exit(f'{name}: the old and the new codec disagree')
    print(f'codec µs per message over {args.repeats} interleaved timings (old = {args.old_rev}, new = this checkout)')
    print(
        f'{"case":32s} {"old med":>8s} {"new med":>8s} {"new/old":>8s} {"old min":>8s} {"new min":>8s} {"new/old":>8s}'
    )
    for name, messages, old_call, new_call in table:
        old_us, new_us = [], []
        for _ in range(args.repeats):
            old_us.append(per_message_us(old_call, messages, args.seconds))
            new_us.append(per_message_us(new_call, messages, args.seconds))
        o, n = statistics.median(old_us), statistics.median(new_us)
        o_min, n_min = min(old_us), min(new_us)
        print(f'{name:32s} {o:8.2f} {n:8.2f} {n / o:8.2f} {o_min:8.2f} {n_min:8.2f} {n_min / o_min:8.2f}')


if __name__ == '__main__':
    main()
