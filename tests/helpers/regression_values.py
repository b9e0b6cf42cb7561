"""Stored values before the channel-model refactor (issue 19 §1): what must stay identical.

`compute()` recomputes, with the code as it is, the numbers that the default settings must keep
to the last digit: `init-design` designs (b1 at two rho), `optimize` designs at rho = 0.5 (proposed,
b2, b3 with the paper method on small budgets and with the gradient method on its full budget;
the aware BS receiver too), the `evaluate --json` report (closed-form maps, surrogates,
Monte-Carlo probabilities) of a few designs for the code Eve, the direct-reference Eve and the
aware BS receiver, sampled DD maps, `simulate_cpi` and `channel_cpi` results, the optimiser's
evaluator (a design and a position sweep, incremental and full), the gradient method's values and
gradients at a point, a warm replan, and the maps in the 'zero' / 'tx' modes of docs/model.md §4.
Timings (every ``seconds`` entry) are left out; ``config_sha256`` values go under ``hash.`` keys,
which `tests/unit/test_regression_values.py` compares in a test of their own (another branch may
change the hash for reasons of its own). ``simulation.cpi.measured_dl_sinr`` is left out (it is
being rewritten elsewhere); its inputs (the UE samples and the DL symbols) are in.

Regenerate the stored file ONLY at a deliberate model change (a change that is meant to move
these numbers), from the project root:

    .venv/bin/python tests/helpers/regression_values.py

and say in the commit why the numbers moved.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

FIXTURE = Path(__file__).resolve().parents[1] / 'data' / 'regression_values.npz'

#: The paper method's budgets here (the full one takes ~25 s for the three schemes).
PAPER_SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.beam.powell_maxiter': 6,
}
GRADIENT = {'optimizer.method': 'gradient'}
AWARE = {'sensing.bs_receiver': 'aware'}
DIRECT = {'sensing.eve_reference': 'direct'}
MC_TRIALS = 30  # 480 trials: two batches of the Monte Carlo (400 + 80)
MC_SEED = 2026
OFF_GRID_EVE = np.array([14.3, 0.7, 0.0])


#: Report keys that are not the model's numbers: timings, and where a result came from (the host's
#: facts, storage.host_facts) - they differ from host to host by design.
_NOT_NUMBERS = ('seconds', 'host', 'design_host')
#: Hashes (compared in a test of their own: another branch may change one on purpose), and the
#: comparisons that depend on them.
_HASHES = ('config_sha256', 'problem_sha256')
_HASH_MATCHES = ('config_matches', 'problem_matches')


def _flatten(prefix: str, value: Any) -> Iterator[tuple[str, np.ndarray]]:
    """(key, array) pairs of a nested dict/list report; timings and host facts dropped, hashes
    under 'hash.'."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k in _NOT_NUMBERS or k in _HASH_MATCHES:
                continue
            key = f'{prefix}.{k}'
            if k in _HASHES:
                yield 'hash.' + key, np.asarray(v)
            else:
                yield from _flatten(key, v)
        return
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], dict):
        for i, v in enumerate(value):
            yield from _flatten(f'{prefix}[{i}]', v)
        return
    yield prefix, np.asarray(value)


def _design(out: dict, name: str, design) -> None:
    for field in ('w', 'p_tx', 'p_rx', 'code'):
        out[f'{name}.{field}'] = np.asarray(getattr(design, field))
    out[f'{name}.rho'] = np.asarray(design.rho)
    out[f'{name}.scheme'] = np.asarray(design.scheme)
    out[f'{name}.seed'] = np.asarray(design.seed)
    out[f'hash.{name}.config_sha256'] = np.asarray(design.config_sha256)
    out.update(_flatten(f'{name}.metrics', design.metrics))


def _surrogates(out: dict, name: str, sur) -> None:
    out.update(_flatten(name, sur.to_json()))


def compute() -> dict[str, np.ndarray]:
    """Every stored value, recomputed with the code as it is (~15 s)."""
    from maisac_ros.commands.design import evaluation_report
    from maisac_ros.config import load_config
    from maisac_ros.model.bs_receiver import reference_gain
    from maisac_ros.model.ddmap import DDKernel, dd_map
    from maisac_ros.model.design import analyse, initial_design
    from maisac_ros.model.signals import eve_reference, synthesize_cpi
    from maisac_ros.optim.evaluator import Evaluator
    from maisac_ros.optim.gradient_method import replan
    from maisac_ros.optim.optimizer import optimize
    from maisac_ros.optim.positions import all_moves
    from maisac_ros.optim.smooth_surrogates import DIFFERENTIABLE, Smoothing, SurrogateModel, backward, forward
    from maisac_ros.simulation.cpi import channel_cpi, simulate_cpi, transmit_cpi

    out: dict[str, np.ndarray] = {}
    base = load_config()
    out['hash.config.default'] = np.asarray(base.sha256)

    # init-design: benchmark 1 at two rho
    b1 = initial_design(base, 0.5, 42)
    _design(out, 'init.b1_rho0.5', b1)
    _design(out, 'init.b1_rho0.2', initial_design(base, 0.2, 7))

    # optimize at rho = 0.5: both methods, the three optimised schemes
    paper = load_config(overrides=PAPER_SMALL)
    gradient = load_config(overrides=GRADIENT)
    out['hash.config.paper_small'] = np.asarray(paper.sha256)
    out['hash.config.gradient'] = np.asarray(gradient.sha256)
    designs = {}
    for method, cfg in (('paper', paper), ('gradient', gradient)):
        for scheme in ('proposed', 'b2', 'b3'):
            designs[method, scheme] = optimize(cfg, scheme, 0.5)
            _design(out, f'optimize.{method}.{scheme}', designs[method, scheme])
    for method, overrides in (('paper', PAPER_SMALL), ('gradient', GRADIENT)):
        cfg = load_config(overrides={**overrides, **AWARE})
        designs[method, 'aware'] = optimize(cfg, 'proposed', 0.5)
        _design(out, f'optimize.{method}.proposed_aware', designs[method, 'aware'])
    proposed = designs['paper', 'proposed']

    # evaluate --json: closed-form maps, surrogates, violations, Monte Carlo (code Eve, direct Eve, aware BS)
    direct, aware = load_config(overrides=DIRECT), load_config(overrides=AWARE)
    for name, design, cfg in (
        ('b1', b1, base),
        ('proposed', proposed, base),
        ('proposed_direct', proposed, direct),
        ('proposed_aware', proposed, aware),
        ('gradient_proposed', designs['gradient', 'proposed'], base),
    ):
        out.update(_flatten(f'evaluate.{name}', evaluation_report(design, cfg, MC_TRIALS, MC_SEED)))

    # sampled DD maps of a few noisy realisations (BS combined, Eve at every grid point, her reference)
    sc = base.scenario
    sig = synthesize_cpi(
        proposed.w, proposed.p_tx, proposed.p_rx, proposed.code, sc, sc.eve_grid_m, np.random.default_rng(7), n_real=2
    )
    for field in ('x', 's_dl', 'x_ul', 'y_bs', 'y_bs_comb', 'z_eve', 'y_ue'):
        out[f'synth.{field}'] = getattr(sig, field)
    out['synth.bs_map'] = dd_map(sig.y_bs_comb, proposed.code, sc)
    out['synth.eve_map'] = dd_map(sig.z_eve, proposed.code, sc)
    out['synth.eve_reference'] = eve_reference(
        sig.x[:, None], proposed.p_tx, sc.eve_grid_m, sc, np.random.default_rng(8)
    )
    noiseless = synthesize_cpi(
        b1.w, b1.p_tx, b1.p_rx, b1.code, sc, sc.eve_grid_m[:2], np.random.default_rng(9), n_real=2, noise=False
    )
    out['synth.noiseless_y_bs'] = noiseless.y_bs
    out['synth.noiseless_z_eve'] = noiseless.z_eve

    # the graph's CPI: transmit_cpi, channel_cpi, simulate_cpi (grid point and off-grid Eve, three configs)
    for name, cfg in (('base', base), ('direct', direct), ('aware', aware)):
        for eve_name, eve in (('grid5', sc.eve_grid_m[5]), ('off_grid', OFF_GRID_EVE)):
            for cpi in (0, 3):
                r = simulate_cpi(proposed, cfg, eve, 2026, cpi)
                key = f'cpi.{name}.{eve_name}.{cpi}'
                out[key + '.eve_map'] = r.eve_map
                out[key + '.eve_outcome'] = np.asarray(r.eve.outcome)
                out[key + '.bs_map'] = r.bs_map
                out[key + '.bs_detected'] = np.asarray(r.bs_detected)
                out[key + '.bs_threshold'] = np.asarray(r.bs_threshold)
    s_dl, x = transmit_cpi(proposed, base, 2026, 4)
    out['channel_cpi.s_dl'], out['channel_cpi.x'] = s_dl, x
    for k, v in channel_cpi(x, proposed, base, sc.eve_grid_m[[1, 9]], 2026, 4).items():
        out[f'channel_cpi.{k}'] = v

    # the modes of docs/model.md §4: nothing before the CPI, the echo at the transmit state
    for name, overrides in (
        ('zero', {'scenario.signals_before_cpi': 'zero'}),
        ('tx', {'scenario.echo_tx_state': 'tx'}),
    ):
        cfg = load_config(overrides=overrides)
        a = analyse(proposed.w, proposed.p_tx, proposed.p_rx, cfg, DDKernel.build(proposed.code, cfg.scenario))
        out[f'mode.{name}.bs_map'], out[f'mode.{name}.eve_maps'] = a.bs_map, a.eve_maps
        _surrogates(out, f'mode.{name}.surrogates', a.surrogates)
        r = simulate_cpi(proposed, cfg, sc.eve_grid_m[3], 11, 2)
        out[f'mode.{name}.cpi_eve_map'], out[f'mode.{name}.cpi_bs_map'] = r.eve_map, r.bs_map

    # the optimiser's evaluator: one design, a position sweep (incremental and full), matched and aware
    for name, cfg in (('matched', base), ('aware', aware)):
        ev = Evaluator(cfg, proposed.code, proposed.rho)
        pc = ev.channels(proposed.p_tx, proposed.p_rx)
        _surrogates(out, f'evaluator.{name}.design', ev.surrogates(pc, proposed.w))
        moves = all_moves(SimpleNamespace(p_tx=proposed.p_tx, p_rx=proposed.p_rx), 0.003)
        moves = moves.take(np.arange(0, len(moves), 40))  # Tx and Rx moves at every pulse
        for incremental in (True, False):
            sur = ev.sweep(pc, proposed.w, proposed.p_tx, proposed.p_rx, moves, incremental=incremental)
            _surrogates(out, f'evaluator.{name}.sweep_{"incremental" if incremental else "full"}', sur)

    # the gradient method: values and gradients at a point (exact and smoothed; matched and aware reference)
    model = SurrogateModel.build(base, proposed.code)
    adjoint: dict[str, Any] = {n: 0.1 * (i + 1) for i, n in enumerate(DIFFERENTIABLE) if n != 'sinr_dl'}
    adjoint['sinr_dl'] = np.linspace(-1.0, 1.0, sc.n_pulses * sc.k_dl).reshape(sc.n_pulses, sc.k_dl)
    for name, smoothing in (('exact', Smoothing()), ('smooth', Smoothing(0.05, 16.0, 0.05))):
        for ref_name, ref in (('matched', None), ('aware', reference_gain(proposed.p_tx, sc))):
            tape = forward(model, proposed.w, proposed.p_tx, proposed.p_rx, smoothing, ref)
            key = f'gradient.{name}.{ref_name}'
            _surrogates(out, key + '.surrogates', tape.surrogates)
            g = backward(model, tape, adjoint)
            for field in ('w', 'p_tx', 'p_rx', 'reference'):
                out[f'{key}.grad_{field}'] = getattr(g, field)

    # a warm replan in a moved scene (the optimizer node's gradient replanner)
    moved = load_config(overrides={**GRADIENT, 'scenario.target_m': [8.05, 2.1, 0.0]})
    result = replan(designs['gradient', 'proposed'], moved, iterations=5)
    assert result.design is not None, 'the stored replan must find a design'
    _design(out, 'replan', result.design)
    _surrogates(out, 'replan.point', result.point.surrogates)
    return out


def pack(values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The values as a few npz entries: one flat buffer per dtype and a JSON index (key, dtype,
    shape, offset); strings live in the index (1700 small npz members would cost 0.5 MB of headers)."""
    index, buffers = {}, {}
    for key, arr in values.items():
        arr = np.asarray(arr)
        if arr.dtype.kind == 'U':
            index[key] = {'dtype': 'str', 'shape': list(arr.shape), 'data': arr.tolist()}
            continue
        name = arr.dtype.str
        parts = buffers.setdefault(name, [])
        offset = sum(p.size for p in parts)
        parts.append(arr.ravel())
        index[key] = {'dtype': name, 'shape': list(arr.shape), 'offset': offset}
    packed = {f'buffer{name}': np.concatenate(parts) for name, parts in buffers.items()}
    packed['index'] = np.asarray(json.dumps(index))
    return packed


def load() -> dict[str, np.ndarray]:
    """The stored values, as `compute()` returns them."""
    with np.load(FIXTURE) as z:
        index = json.loads(str(z['index']))
        buffers = {k[len('buffer') :]: z[k] for k in z.files if k.startswith('buffer')}
    out = {}
    for key, entry in index.items():
        shape = tuple(entry['shape'])
        if entry['dtype'] == 'str':
            out[key] = np.asarray(entry['data'], dtype=str).reshape(shape)
        else:
            size = int(np.prod(shape, dtype=int))
            flat = buffers[entry['dtype']][entry['offset'] : entry['offset'] + size]
            out[key] = flat.reshape(shape)
    return out


def main() -> int:
    values = compute()
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(FIXTURE, **pack(values))
    print(f'wrote {FIXTURE} ({len(values)} arrays, {FIXTURE.stat().st_size / 1024:.0f} kB)')
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    raise SystemExit(main())
