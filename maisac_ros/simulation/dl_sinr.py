"""The DL users' measured SINR: what a UE estimates from one CPI, and its summary over CPIs
(docs/model.md §10).

The estimand is the design's own figure: user k's per-pulse SINR of eq. (5),
SINR_k[l] = S_k[l] / (D_k[l] + F_k), averaged over the CPI's L pulses. With
G_k[l] = h_dl,k^H(P_t[l]) [w_1 .. w_K, s_sen] (the per-pulse effective channel of every DL stream
and of the sensing stream at user k):

* S_k[l] = |G_k[l, k]|^2, the wanted power, and D_k[l] = sum_{m != k} |G_k[l, m]|^2 +
  |G_k[l, K]|^2, the other streams' and the probing code's power (the design counts the code as
  interference, eq. (5)), change pulse by pulse with the antennas. The UE knows them: the design
  (W, trajectories) is broadcast, it knows where it is, and the DL reference symbols and the
  probing code are its known references;
* F_k = sum_j p_j |h_jk|^2 + sigma^2, the UL users' interference and the receiver noise, is what
  the UE must measure. Nothing in the design moves it, so it is the same at every pulse (and in
  every CPI of a static scene).

`measured_dl_sinr` subtracts every known stream from y_k[l]; the residual r_k[l] is UL
interference + noise with E|r_k[l]|^2 = F_k at every pulse, so F_hat = mean_l |r_k[l]|^2 is
unbiased. The SINR estimate S/(D + F_hat) is convex in F_hat (Jensen: biased up by
~ S Var(F_hat)/(D + F)^3); the second-order term is subtracted with the sample variance of
|r_k[l]|^2, which leaves a bias of O(1/n^2) for n pulses. Its standard error is the delta
method's. `link_summary` averages per-CPI estimates and takes the standard error from their
scatter about the design's value (each CPI an independent batch).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from maisac_ros.config import Scenario
from maisac_ros.model import channels as ch
from maisac_ros.model.signals import sensing_vector

__all__ = ['DlSinrEstimate', 'dl_stream_gains', 'link_summary', 'measured_dl_sinr', 'per_pulse_sinr']


def dl_stream_gains(w: np.ndarray, p_tx: np.ndarray, sc: Scenario, dl_users_m: np.ndarray | None = None) -> np.ndarray:
    """Per-pulse effective channels of every DL stream and of the sensing stream at each DL user.

    Parameters
    ----------
    w : (N_tx, K) complex        the DL beamformer [sqrt(W)]
    p_tx : (L, N_tx, 3)          transmit antenna positions per pulse [m]
    sc : Scenario                the channel model
    dl_users_m : (K, 3) or None  where the DL users are [m] (None: ``sc.dl_users_m``)

    Returns
    -------
    (L, K, K + 1) complex        G[l, k, m] = h_dl,k^H(P_t[l]) w_m for m < K, h_dl,k^H(P_t[l]) s_sen
                                 for m = K [sqrt(W)]
    """
    if dl_users_m is not None and not np.array_equal(dl_users_m, sc.dl_users_m):
        sc = replace(sc, dl_users_m=np.asarray(dl_users_m, float))
    h_h = np.conj(ch.dl_channels(p_tx, sc))  # (L, K, N_tx)
    return np.concatenate([h_h @ w, (h_h @ sensing_vector(sc))[..., None]], axis=-1)


def _powers(gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wanted S, known interference D), each (L, K), from gains (L, K, K + 1)."""
    k = gains.shape[-2]
    power = np.abs(gains) ** 2
    wanted = np.diagonal(power[..., :k], axis1=-2, axis2=-1)
    return wanted, power.sum(axis=-1) - wanted


def per_pulse_sinr(gains: np.ndarray, floor_w: np.ndarray) -> np.ndarray:
    """Eq. (5) per pulse with the floor F: S_k[l] / (D_k[l] + F_k).

    gains : (L, K, K + 1) complex (`dl_stream_gains`); floor_w : (..., K) [W] -> (..., L, K).
    With F_k = sum_j p_j |h_jk|^2 + sigma^2 it is the design's closed form.
    """
    wanted, known = _powers(gains)
    return wanted / (known + np.asarray(floor_w)[..., None, :])


@dataclass(frozen=True)
class DlSinrEstimate:
    """One CPI's estimate per DL user (leading axes: those of the samples).

    sinr : (..., K)            the per-pulse SINR averaged over the CPI's L pulses, bias-corrected
    sinr_se : (..., K)         its standard error (delta method on the measured floor)
    sinr_min_pulse : (..., K)  the smallest of the bias-corrected per-pulse estimates
    floor_w : (..., K)         measured UL interference + noise power F_hat [W]
    pulses : int               pulses the floor was measured on
    """

    sinr: np.ndarray
    sinr_se: np.ndarray
    sinr_min_pulse: np.ndarray
    floor_w: np.ndarray
    pulses: int


def measured_dl_sinr(
    y_ue: np.ndarray,
    s_dl: np.ndarray,
    code: np.ndarray,
    gains: np.ndarray,
    present: np.ndarray | None = None,
) -> DlSinrEstimate:
    """Each DL user's SINR from one CPI of its samples: the estimator of docs/model.md §10.

    Parameters
    ----------
    y_ue : (..., L, K) complex     user k's received samples y_k[l] [sqrt(W)]
    s_dl : (..., L, K) complex     the DL symbols of the CPI (the DlReference)
    code : (L,) complex            the probing code c[l]
    gains : (L, K, K + 1) complex  per-pulse effective channels (`dl_stream_gains`)
    present : (L,) bool or None    the pulses received (None: all); the floor is measured on
                                   them, the SINR averaged over all L pulses (the design is
                                   known at every pulse). At least 2.

    Returns
    -------
    DlSinrEstimate
    """
    rows = np.arange(gains.shape[0]) if present is None else np.flatnonzero(present)
    n = rows.size
    if n < 2:
        raise ValueError(f'the floor needs at least 2 received pulses (got {n})')
    g = gains[rows]
    k = gains.shape[-2]
    known = np.einsum('lkm,...lm->...lk', g[..., :k], s_dl[..., rows, :]) + g[..., k] * code[rows, None]
    residual_power = np.abs(y_ue[..., rows, :] - known) ** 2  # (..., n, K): E = F_k at every pulse
    floor = residual_power.mean(axis=-2)
    floor_var = residual_power.var(axis=-2, ddof=1) / n  # Var(F_hat), estimated
    wanted, interference = _powers(gains)
    den = interference + floor[..., None, :]  # (..., L, K)
    per_pulse = wanted / den - wanted * floor_var[..., None, :] / den**3  # f(F_hat) - f''(F_hat) Var / 2
    slope = np.mean(wanted / den**2, axis=-2)  # |d mean_l f_l / dF|
    return DlSinrEstimate(
        sinr=per_pulse.mean(axis=-2),
        sinr_se=slope * np.sqrt(floor_var),
        sinr_min_pulse=per_pulse.min(axis=-2),
        floor_w=floor,
        pulses=int(n),
    )


def link_summary(measured: np.ndarray, measured_se: np.ndarray, design: np.ndarray | None) -> dict[str, list[float]]:
    """Per-CPI estimates of n CPIs -> their mean, its standard error and the design's mean.

    Parameters
    ----------
    measured, measured_se : (n, K)   per-CPI `DlSinrEstimate.sinr` and `sinr_se`
    design : (n, K) or None          the design's closed-form mean per-pulse SINR of each CPI
                                     (the design in force then); None: not known

    Returns
    -------
    dict of per-user lists: ``measured`` (the mean over CPIs), ``se`` (its standard error:
    n >= 2 the scatter over CPIs of measured - design, or of measured alone without the design:
    std / sqrt(n), each CPI an independent batch; n = 1 the CPI's delta-method se),
    ``design`` (mean over CPIs; [] without), ``z`` ((measured - design) / se; [] without).
    """
    measured = np.atleast_2d(np.asarray(measured, float))
    n = measured.shape[0]
    error = measured - design if design is not None else measured
    se = error.std(axis=0, ddof=1) / np.sqrt(n) if n >= 2 else np.atleast_2d(np.asarray(measured_se, float))[0]
    out: dict[str, list[float]] = {'measured': measured.mean(axis=0).tolist(), 'se': se.tolist()}
    if design is None:
        return {**out, 'design': [], 'z': []}
    gap = error.mean(axis=0)
    with np.errstate(divide='ignore', invalid='ignore'):
        z = gap / se  # se = 0 only for identical estimates: inf (or nan for no gap)
    return {**out, 'design': np.asarray(design, float).mean(axis=0).tolist(), 'z': z.tolist()}
