"""The channel model's one set of array-level kernels: the paper's §II-A with docs/model.md §3's gains.

Every channel of the project is built here, and only here: the synthesis of a CPI's signals
(`signals.propagate`, `signals.eve_reference`), the design model's per-pulse channels and
observation models (`signals.pulse_channels`, `signals.eve_channels`), the optimiser's incremental
candidate channels (`optim.evaluator`) and the gradient method (`optim.smooth_surrogates`, which
also needs the phases' position derivatives: `steering_phase` (d/dp = k0 u) and `Paths`
(d|a - b|/da = delta / length)). "The design model" calls them with what the BS believes (the
design's antenna positions, the configured target and channels); "the world" (`model.world`) with
the world's (true positions, target, perturbed channels, extra paths).

Conventions: positions in metres with the coordinates on the last axis; every function
broadcasts over leading axes (candidates, trials, pulses); k0 = 2 pi / lambda [rad/m]; channels
are complex. Sign conventions (the paper's): the far-field steering vector
[a(u)]_n = exp(-j k0 u^T p_n); the DL/UL array channels h = alpha exp(+j k0 ||p_n - q||) (the UE
receives h^H x); the residual SI and every point-to-point gain carry exp(-j k0 d).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from maisac_ros.config import Scenario

__all__ = [
    'Paths',
    'array_channels',
    'array_channels_of',
    'array_distances',
    'array_paths',
    'bistatic_gain',
    'bs_round_trip_gain',
    'direct_steering_h',
    'distance',
    'dl_channels',
    'gain_at_distance',
    'memo',
    'paths',
    'point_gain',
    'range_from_origin',
    'round_trip_gain',
    'si_channel',
    'spherical_wave',
    'steering',
    'steering_h',
    'steering_phase',
    'target_direction',
    'target_to_eve_gain',
    'ul_channels',
    'ul_interference_at_dl_users',
    'ul_to_dl_user_gains',
    'ul_to_eve_gains',
    'unit_vector',
    'wavenumber',
]


def memo(sc: Scenario, key: str, make: Callable[[], Any]) -> Any:
    """Per-scenario memo of derived constants (a Scenario is immutable; the optimiser evaluates
    the model hundreds of thousands of times, so these small arrays are built once)."""
    cache = sc.__dict__.setdefault('_derived', {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


# ----------------------------------------------------------------------------- geometry
def wavenumber(wavelength_m: float) -> float:
    """k0 = 2 pi / lambda [rad/m]."""
    return 2 * np.pi / wavelength_m


@dataclass(frozen=True)
class Paths:
    """Straight paths from points a to points b (broadcast shapes).

    delta : (..., 3)  a - b [m]
    length : (...)    ||a - b|| [m]; its derivative with respect to a is `length_gradient`
    """

    delta: np.ndarray
    length: np.ndarray

    def length_gradient(self) -> np.ndarray:
        """d||a - b|| / da = delta / length: (..., 3) [1]."""
        return self.delta / self.length[..., None]


def _length(delta: np.ndarray) -> np.ndarray:
    """sqrt(delta . delta) over the last axis (3x faster than np.linalg.norm here)."""
    return np.sqrt(np.einsum('...i,...i->...', delta, delta))


def paths(a_m: np.ndarray, b_m: np.ndarray) -> Paths:
    """`Paths` from a to b, broadcasting."""
    delta = np.asarray(a_m) - np.asarray(b_m)
    return Paths(delta, _length(delta))


def array_paths(positions_m: np.ndarray, points_m: np.ndarray) -> Paths:
    """Paths from every point to every array element: positions (..., N, 3), points (..., P, 3) or
    (P, 3) -> delta (..., P, N, 3) = p_n - q_p, length (..., P, N)."""
    return paths(positions_m[..., None, :, :], points_m[..., :, None, :])


def array_distances(positions_m: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """`array_paths(...).length` alone (the channels' hot path: no difference vectors kept)."""
    return _length(positions_m[..., None, :, :] - points_m[..., :, None, :])


def distance(a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis, broadcasting."""
    return _length(np.asarray(a_m) - np.asarray(b_m))


def range_from_origin(points_m: np.ndarray) -> np.ndarray:
    """||p|| of (..., 3) points from the BS origin: (...,)."""
    points_m = np.asarray(points_m, dtype=float)
    return np.sqrt(np.sum(points_m**2, axis=-1))


def unit_vector(point_m: np.ndarray) -> np.ndarray:
    """u(theta, phi) toward a point seen from the BS origin: [cos phi cos theta, cos phi sin theta, sin phi]."""
    point_m = np.asarray(point_m, dtype=float)
    return point_m / np.linalg.norm(point_m, axis=-1, keepdims=True)


def target_direction(sc: Scenario) -> np.ndarray:
    """(3,) unit vector toward the scenario's target (the one the design model steers at)."""
    return memo(sc, 'target_direction', lambda: unit_vector(sc.target_m))


# ----------------------------------------------------------------------------- far field
def steering_phase(positions_m: np.ndarray, direction: np.ndarray, k0: float) -> np.ndarray:
    """k0 u^T p_n [rad] of each element: positions (..., N, 3), direction (3,) -> (..., N).

    Its derivative with respect to p_n is k0 u (constant).
    """
    return k0 * (positions_m @ direction)


def steering(positions_m: np.ndarray, direction: np.ndarray, wavelength_m: float) -> np.ndarray:
    """Far-field steering vector [a]_n = exp(-j k0 u^T p_n): (..., N, 3), (3,) -> (..., N) complex."""
    return np.exp(-1j * (wavenumber(wavelength_m) * (positions_m @ direction)))  # steering_phase, inlined


def steering_h(positions_m: np.ndarray, direction: np.ndarray, k0: float) -> np.ndarray:
    """The elements of a^H (the conjugate steering vector), exp(+j k0 u^T p_n): (..., N) complex."""
    return np.exp(1j * (k0 * (positions_m @ direction)))  # steering_phase, inlined (a hot path)


def direct_steering_h(p_tx_m: np.ndarray, directions: np.ndarray, k0: float) -> np.ndarray:
    """a^H(P_t[l]; u_p) = exp(+j k0 u_p^T p_n[l]) toward several directions (Eve's direct path).

    p_tx (L, N, 3) with directions (..., 3) -> (..., L, N): one GEMM for every pulse, antenna and
    direction; p_tx (T, L, N, 3) (a trajectory per trial) with directions (T, 3) -> (T, L, N).
    """
    p_tx_m = np.asarray(p_tx_m, dtype=float)
    if p_tx_m.ndim == 2 + 1:
        phase = p_tx_m.reshape(-1, 3) @ directions.reshape(-1, 3).T  # (L N, P)
        return np.exp(1j * (k0 * phase)).T.reshape(directions.shape[:-1] + p_tx_m.shape[:2])
    return np.exp(1j * (k0 * (p_tx_m @ directions[..., None, :, None])[..., 0]))


# ----------------------------------------------------------------------------- near field (spherical waves)
def spherical_wave(length_m: np.ndarray, k0: float) -> np.ndarray:
    """exp(-j k0 d): the phase a spherical wave gathers over a path of length d (...,) [m].

    Its derivative with respect to d is -j k0 exp(-j k0 d).
    """
    return np.exp(-1j * (k0 * length_m))


def array_channels(positions_m: np.ndarray, points_m: np.ndarray, gains: np.ndarray, k0: float) -> np.ndarray:
    """The paper's array channels h_p = g_p [exp(+j k0 ||p_n - q_p||)]_n (exact distances).

    positions (..., N, 3), points (P, 3), gains (P,) -> (..., P, N) complex.
    """
    return gains[:, None] * np.exp(1j * (k0 * array_distances(positions_m, points_m)))


def array_channels_of(p: Paths, gains: np.ndarray, k0: float) -> np.ndarray:
    """`array_channels` of paths already formed (`array_paths`; the gradient method keeps them)."""
    return gains[:, None] * np.exp(1j * (k0 * p.length))


def dl_channels(p_tx_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_dl,k(P_t): (..., N_tx, 3) -> (..., K_dl, N_tx); the UE receives h^H x."""
    return array_channels(p_tx_m, sc.dl_users_m, sc.alpha_dl, wavenumber(sc.wavelength_m))


def ul_channels(p_rx_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_ul,j(P_r): (..., N_rx, 3) -> (..., K_ul, N_rx)."""
    return array_channels(p_rx_m, sc.ul_users_m, sc.alpha_ul, wavenumber(sc.wavelength_m))


def si_channel(p_tx_m: np.ndarray, p_rx_m: np.ndarray, sc: Scenario, rho_si: float | None = None) -> np.ndarray:
    """Residual SI H_SI: (..., N_rx, N_tx), [H]_(i,n) = rho_SI exp(-j k0 ||p_t,n - p_r,i||).

    rho_si : the residual-SI factor (default the scenario's; the world may have its own).
    """
    length = array_distances(p_tx_m, p_rx_m)
    return (sc.rho_si if rho_si is None else rho_si) * np.exp(-1j * (wavenumber(sc.wavelength_m) * length))


# ----------------------------------------------------------------------------- point-to-point gains
def gain_at_distance(d_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """Point-to-point gain sqrt(beta0) d^(-nu/2) exp(-j 2pi d / lambda) over distances d (...,)."""
    return np.sqrt(sc.beta0) * d_m ** (-sc.path_loss_exponent / 2) * np.exp(-2j * np.pi * d_m / sc.wavelength_m)


def point_gain(a_m: np.ndarray, b_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """Point-to-point gain between (..., 3) points (docs/model.md §3)."""
    return gain_at_distance(distance(a_m, b_m), sc)


def ul_to_dl_user_gains(sc: Scenario) -> np.ndarray:
    """h_jk, UL user j to DL user k: (K_dl, K_ul)."""
    return memo(sc, 'ul_to_dl_user_gains', lambda: point_gain(sc.ul_users_m[None, :, :], sc.dl_users_m[:, None, :], sc))


def ul_interference_at_dl_users(sc: Scenario) -> np.ndarray:
    """sum_j p_j |h_jk|^2, the UL users' power at each DL user (eq. (5)'s denominator): (K_dl,)."""
    return memo(
        sc, 'ul_interference_at_dl_users', lambda: np.sum(sc.ul_power * np.abs(ul_to_dl_user_gains(sc)) ** 2, axis=-1)
    )


def ul_to_eve_gains(eve_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_jE, UL user j to Eve at each point: eve (..., 3) -> (..., K_ul)."""
    return point_gain(sc.ul_users_m, np.asarray(eve_m)[..., None, :], sc)


def round_trip_gain(point_m: np.ndarray, reflectivity: complex, sc: Scenario) -> complex:
    """BS round trip via a point reflector: a beta0 d^(-nu) exp(-j 4pi d / lambda), d = ||point||."""
    d = float(np.linalg.norm(point_m))
    return complex(reflectivity * sc.beta0 * d ** (-sc.path_loss_exponent) * np.exp(-4j * np.pi * d / sc.wavelength_m))


def bistatic_gain(point_m: np.ndarray, reflectivity: complex, eve_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """BS -> point reflector -> Eve: a beta0 d_BP^(-nu/2) d_PE^(-nu/2) exp(-j 2pi (d_BP + d_PE) / lambda).

    point (3,), eve (..., 3) -> (...,) complex.
    """
    d_bp = float(np.linalg.norm(point_m))
    d_pe = distance(eve_m, point_m)
    nu = sc.path_loss_exponent
    return (
        reflectivity
        * sc.beta0
        * d_bp ** (-nu / 2)
        * d_pe ** (-nu / 2)
        * np.exp(-2j * np.pi * (d_bp + d_pe) / sc.wavelength_m)
    )


def bs_round_trip_gain(sc: Scenario) -> complex:
    """alpha = xi beta0 d_BT^(-nu) exp(-j 4pi d_BT / lambda) of the scenario's target."""
    return round_trip_gain(sc.target_m, sc.target_reflection, sc)


def target_to_eve_gain(eve_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_tar,E(p_E) incl. the BS-target leg: xi beta0 d_BT^(-nu/2) d_TE^(-nu/2) exp(-j2pi(d_BT+d_TE)/lambda).

    eve_m : (..., 3) -> (...,) complex.
    """
    return bistatic_gain(sc.target_m, sc.target_reflection, eve_m, sc)
