"""Steering vectors and channels of the paper's §II-A with docs/model.md §3's gains.

All functions broadcast over leading axes of the position arrays (candidates, pulses).
Positions in metres, wavelength in metres; returned channels are complex.
"""

from __future__ import annotations

import numpy as np

from maisac_ros.config import Scenario

__all__ = [
    'bs_round_trip_gain',
    'distance',
    'dl_channels',
    'point_gain',
    'si_channel',
    'steering',
    'target_to_eve_gain',
    'ul_channels',
    'unit_vector',
]


def distance(a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis, broadcasting (3x faster than np.linalg.norm here)."""
    d = np.asarray(a_m) - np.asarray(b_m)
    return np.sqrt(np.einsum('...i,...i->...', d, d))


def unit_vector(point_m: np.ndarray) -> np.ndarray:
    """u(theta, phi) toward a point seen from the BS origin: [cos phi cos theta, cos phi sin theta, sin phi]."""
    point_m = np.asarray(point_m, dtype=float)
    return point_m / np.linalg.norm(point_m, axis=-1, keepdims=True)


def steering(positions_m: np.ndarray, direction: np.ndarray, wavelength_m: float) -> np.ndarray:
    """Far-field steering vector [a]_n = exp(-j 2pi/lambda u^T p_n).

    positions_m : (..., N, 3); direction : (3,) unit vector.  Returns (..., N) complex.
    """
    return np.exp(-2j * np.pi / wavelength_m * (positions_m @ direction))


def _array_channel(positions_m: np.ndarray, users_m: np.ndarray, alpha: np.ndarray, wavelength_m: float) -> np.ndarray:
    # paper: h = alpha [exp(+j 2pi/lambda ||p_n - q||)]_n (spherical wave, exact distance)
    dist = distance(positions_m[..., None, :, :], users_m[:, None, :])  # (..., K, N)
    return alpha[:, None] * np.exp(2j * np.pi / wavelength_m * dist)


def dl_channels(p_tx_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_dl,k(P_t): (..., N_tx, 3) -> (..., K_dl, N_tx); the UE receives h^H x."""
    return _array_channel(p_tx_m, sc.dl_users_m, sc.alpha_dl, sc.wavelength_m)


def ul_channels(p_rx_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_ul,j(P_r): (..., N_rx, 3) -> (..., K_ul, N_rx)."""
    return _array_channel(p_rx_m, sc.ul_users_m, sc.alpha_ul, sc.wavelength_m)


def si_channel(p_tx_m: np.ndarray, p_rx_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """Residual SI H_SI: (..., N_rx, N_tx), [H]_(i,n) = rho_SI exp(-j 2pi ||p_t,n - p_r,i|| / lambda)."""
    dist = distance(p_rx_m[..., :, None, :], p_tx_m[..., None, :, :])
    return sc.rho_si * np.exp(-2j * np.pi / sc.wavelength_m * dist)


def point_gain(a_m: np.ndarray, b_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """Point-to-point gain sqrt(beta0) d^(-nu/2) exp(-j 2pi d / lambda) between (..., 3) points."""
    d = distance(a_m, b_m)
    return np.sqrt(sc.beta0) * d ** (-sc.path_loss_exponent / 2) * np.exp(-2j * np.pi * d / sc.wavelength_m)


def bs_round_trip_gain(sc: Scenario) -> complex:
    """alpha = xi beta0 d_BT^(-nu) exp(-j 4pi d_BT / lambda)."""
    d = float(np.linalg.norm(sc.target_m))
    return complex(
        sc.target_reflection * sc.beta0 * d ** (-sc.path_loss_exponent) * np.exp(-4j * np.pi * d / sc.wavelength_m)
    )


def target_to_eve_gain(eve_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """h_tar,E(p_E) incl. the BS-target leg: xi beta0 d_BT^(-nu/2) d_TE^(-nu/2) exp(-j2pi(d_BT+d_TE)/lambda).

    eve_m : (..., 3) -> (...,) complex.
    """
    d_bt = float(np.linalg.norm(sc.target_m))
    d_te = distance(eve_m, sc.target_m)
    nu = sc.path_loss_exponent
    return (
        sc.target_reflection
        * sc.beta0
        * d_bt ** (-nu / 2)
        * d_te ** (-nu / 2)
        * np.exp(-2j * np.pi * (d_bt + d_te) / sc.wavelength_m)
    )
