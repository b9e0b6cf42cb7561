"""What Eve's direct-path reference (docs/model.md §9) costs the graph per pulse, side by side.

The channel node forms r_E[l] for every CPI and sends it in Eve's Observation (one more
ComplexArray of one sample; the BS's and UEs' carry an empty one). This times, in one process,
interleaved rounds, medians:

1. the channel's CPI (`simulation.cpi.channel_cpi`, which now also forms r_E with its own noise
   stream) against the same CPI without it (`model.signals.propagate` alone, what channel_cpi did
   before), per pulse;
2. encoding a CPI of Eve Observations with the reference sample and with an empty one;
3. the consumers' hot decode (`decode_observation_scalar`) of both;
4. the reference-channel Eve's map (`dd_map_with_reference`) against the code Eve's
   (`SampledMapReference.map`, the reference matrix built once per design), per CPI.

Run: .venv/bin/python benchmarks/bench_eve_reference.py [--rounds 7] [--n 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.model.ddmap import SampledMapReference, dd_map_with_reference
from maisac_ros.model.design import initial_design
from maisac_ros.model.signals import propagate, qpsk
from maisac_ros.simulation.cpi import STREAM_CHANNEL, channel_cpi, cpi_rng, transmit_cpi
from maisac_ros.wire.messages import decode_observation_scalar, encode_observations, sim_stamps


def _time(fn, n: int) -> float:
    """Seconds per call, over n calls."""
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rounds', type=int, default=7)
    parser.add_argument('--n', type=int, default=300, help='calls per timing')
    args = parser.parse_args()
    config = load_config()
    sc = config.scenario
    L = sc.n_pulses
    design = initial_design(config, 0.5, 42)
    eve = sc.eve_grid_m[5]
    _, x = transmit_cpi(design, config, 7, 0)
    rx = channel_cpi(x, design, config, eve, 7, 0)

    def old_channel() -> None:  # channel_cpi before the reference: UL symbols, then propagate
        rng = cpi_rng(7, 0, STREAM_CHANNEL)
        x_ul = qpsk(rng, (L, sc.k_ul))
        propagate(x[None], x_ul[None], design.p_tx, design.p_rx, sc, eve[None], rng)

    common = dict(
        stamps=sim_stamps(np.arange(L) * sc.pri_s),
        frame_id='bs',
        cpi=0,
        pulses=np.arange(L),
        n_pulses=L,
        observer='eve',
        observer_index=5,
        position_m=eve,
        samples=rx['z_eve'][0][:, None],
        combined=rx['z_eve'][0],
        design_id='proposed-0123456789ab',
    )
    with_ref = encode_observations(**common, reference=rx['r_eve'][0][:, None])
    without = encode_observations(**common)
    code_ref = SampledMapReference.build(design.code, sc)
    cases = {
        'channel CPI, with r_E [us/pulse]': (lambda: channel_cpi(x, design, config, eve, 7, 0), L),
        'channel CPI, without [us/pulse]': (old_channel, L),
        'encode Eve obs, with r_E [us/pulse]': (
            lambda: encode_observations(**common, reference=rx['r_eve'][0][:, None]),
            L,
        ),
        'encode Eve obs, without [us/pulse]': (lambda: encode_observations(**common), L),
        'decode scalar, with r_E [us/msg]': (
            lambda: decode_observation_scalar(with_ref[3], n_pulses=L, n_samples=1, observer='eve'),
            1,
        ),
        'decode scalar, without [us/msg]': (
            lambda: decode_observation_scalar(without[3], n_pulses=L, n_samples=1, observer='eve'),
            1,
        ),
        'direct Eve map [us/CPI]': (lambda: dd_map_with_reference(rx['z_eve'][0], rx['r_eve'][0], sc), 1),
        'code Eve map [us/CPI]': (lambda: code_ref.map(rx['z_eve'][0]), 1),
    }
    runs: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for name, (fn, per) in cases.items():
            runs[name].append(_time(fn, args.n) / per * 1e6)
    print(f'{"":40}{"median":>10}{"min":>10}{"max":>10}')
    for name, values in runs.items():
        print(f'{name:40}{np.median(values):10.2f}{np.min(values):10.2f}{np.max(values):10.2f}')
    print(f'message size: Eve Observation {len(with_ref[0])} B with r_E, {len(without[0])} B with an empty reference')
    names = list(runs)
    for a, b in zip(names[::2], names[1::2], strict=True):
        ma, mb = np.median(runs[a]), np.median(runs[b])
        print(f'{a.split(",")[0]}: {ma - mb:+.2f} (ratio {ma / mb:.2f}, medians)')


if __name__ == '__main__':
    main()
