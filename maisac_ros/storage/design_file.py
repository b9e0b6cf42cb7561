"""A design's `.npz` file (docs/model.md §8): atomic write, checked read."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import SCHEMES, Design
from maisac_ros.paths import shown
from maisac_ros.storage.atomic import atomic_output

# ----------------------------------------------------------------------------- files
#: Every design file has these; ``problem_sha256`` (Config.problem_sha256) was added later and
#: is optional on reading.
_FIELDS = ('W_re', 'W_im', 'P_tx', 'P_rx', 'code_re', 'code_im', 'rho', 'scheme', 'seed', 'config_sha256', 'metrics')


def save_design(path: str | Path, design: Design) -> Path:
    """Write a design as one `.npz` (docs/model.md §8). Atomic: a partial file never replaces a good one."""
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, 'wb') as fh:
        np.savez(
            fh,
            W_re=design.w.real,
            W_im=design.w.imag,
            P_tx=design.p_tx,
            P_rx=design.p_rx,
            code_re=design.code.real,
            code_im=design.code.imag,
            rho=np.float64(design.rho),
            scheme=np.str_(design.scheme),
            seed=np.int64(design.seed),
            config_sha256=np.str_(design.config_sha256),
            problem_sha256=np.str_(design.problem_sha256),
            metrics=np.str_(json.dumps(design.metrics)),
        )
    return path


def load_design(path: str | Path, config: Config | None = None) -> Design:
    """Read and check a design file; a corrupt or wrong-shape file raises MaisacInputError."""
    path = Path(path)
    name = f'design file {shown(path)}'
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in _FIELDS if k not in data.files]
            if missing:
                raise MaisacInputError(
                    name,
                    f'an .npz with the docs/model.md §8 fields ({", ".join(_FIELDS)})',
                    f'missing {", ".join(missing)}',
                )
            arrays = {k: data[k] for k in _FIELDS}
            # files from before it have none: `design_matches` then compares config_sha256
            problem = str(data['problem_sha256']) if 'problem_sha256' in data.files else ''
    except MaisacInputError:
        raise
    except FileNotFoundError:
        raise MaisacInputError(name, 'an existing file', 'not found') from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise MaisacInputError(name, 'a readable .npz design', f'corrupt: {exc}') from None
    try:
        w = arrays['W_re'].astype(float) + 1j * arrays['W_im'].astype(float)
        code = arrays['code_re'].astype(float) + 1j * arrays['code_im'].astype(float)
        p_tx, p_rx = arrays['P_tx'].astype(float), arrays['P_rx'].astype(float)
        metrics = json.loads(str(arrays['metrics']))
        design = Design(
            w=w,
            p_tx=p_tx,
            p_rx=p_rx,
            code=code,
            rho=float(arrays['rho']),
            scheme=str(arrays['scheme']),
            seed=int(arrays['seed']),
            config_sha256=str(arrays['config_sha256']),
            metrics=metrics,
            problem_sha256=problem,
        )
    except (ValueError, TypeError) as exc:
        raise MaisacInputError(name, 'fields of the docs/model.md §8 types', str(exc)) from None
    _check_shapes(design, name, config)
    return design


def _check_shapes(d: Design, name: str, config: Config | None) -> None:
    def require(cond: bool, fld: str, allowed: str, got: object) -> None:
        if not cond:
            raise MaisacInputError(f'{name}: {fld}', allowed, got)

    require(d.w.ndim == 2, 'W', 'a 2-D (N_tx, K_dl) array', d.w.shape)
    require(d.p_tx.ndim == 3 and d.p_tx.shape[-1] == 3, 'P_tx', 'an (L, N_tx, 3) array', d.p_tx.shape)
    require(d.p_rx.ndim == 3 and d.p_rx.shape[-1] == 3, 'P_rx', 'an (L, N_rx, 3) array', d.p_rx.shape)
    require(
        d.code.ndim == 1 and d.code.shape[0] == d.p_tx.shape[0],
        'code',
        f'an (L,) = ({d.p_tx.shape[0]},) array',
        d.code.shape,
    )
    require(d.p_rx.shape[0] == d.p_tx.shape[0], 'P_rx', f'L = {d.p_tx.shape[0]} pulses like P_tx', d.p_rx.shape)
    require(d.w.shape[0] == d.p_tx.shape[1], 'W', f'N_tx = {d.p_tx.shape[1]} rows like P_tx', d.w.shape)
    for fld, arr in (('W', d.w), ('P_tx', d.p_tx), ('P_rx', d.p_rx), ('code', d.code)):
        require(bool(np.all(np.isfinite(arr))), fld, 'finite values', 'NaN or Inf')
    require(bool(np.allclose(np.abs(d.code), 1.0, atol=1e-9)), 'code', 'unit-modulus entries', 'non-unit values')
    require(d.scheme in SCHEMES, 'scheme', 'one of ' + '|'.join(SCHEMES), d.scheme)
    require(np.isfinite(d.rho) and d.rho > 0, 'rho', 'a positive number', d.rho)
    if config is not None:
        sc = config.scenario
        want = {'W': (sc.n_tx, sc.k_dl), 'P_tx': (sc.n_pulses, sc.n_tx, 3), 'P_rx': (sc.n_pulses, sc.n_rx, 3)}
        for fld, arr in (('W', d.w), ('P_tx', d.p_tx), ('P_rx', d.p_rx)):
            require(arr.shape == want[fld], fld, f'shape {want[fld]} for the loaded config', arr.shape)
