"""Detector-oriented surrogates of the paper's §III-§IV on expected (noise-free) DD maps.

Everything is vectorised over leading batch axes (candidate designs). Eve quantities carry an
extra Eve-grid axis before the map axes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from maisac_ros.config import Config, Scenario, SensingConfig
from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import abs2, matmul
from maisac_ros.model.ddmap import SharedEchoMaps, region_masks
from maisac_ros.model.signals import sensing_vector

__all__ = ['MapRegions', 'Surrogates', 'dl_sinr', 'dl_sinr_from_channels', 'map_regions', 'surrogates', 'threshold']


@dataclass(frozen=True)
class MapRegions:
    """Masks (n_delay, n_doppler) the surrogates and the paper's detectors use.

    The weight vectors over the flattened grid turn the surrogates' region statistics into
    matrix products: interference_true @ map = omega mean_ring + (1 - omega) mean_remainder.
    """

    true_guard: np.ndarray
    true_ring: np.ndarray
    true_rem: np.ndarray
    dum_guard: np.ndarray
    dum_ring: np.ndarray
    dum_rem: np.ndarray
    off_both: np.ndarray  # Omega \ (G_true u G_dum): both detectors' threshold set, Eve's off-peak set
    off_true: np.ndarray  # Omega \ G_true: the BS surrogates' threshold (Theta_BS) and off-peak set
    interference_true: np.ndarray  # (D*F,)
    interference_dum: np.ndarray  # (D*F,)
    off_both_weights: np.ndarray  # (D*F,) 1/|set| on off_both, 0 elsewhere
    off_true_weights: np.ndarray  # (D*F,) likewise for off_true


def _mean_weights(mask: np.ndarray) -> np.ndarray:
    count = mask.sum()
    return mask.ravel() / count if count else np.zeros(mask.size)


def map_regions(sc: Scenario, sensing: SensingConfig) -> MapRegions:
    shape = (sc.delay_bins.size, sc.doppler_bins_hz.size)
    t = region_masks(sc.true_index, shape, sensing.guard, sensing.ring)
    d = region_masks(sc.dummy_index, shape, sensing.guard, sensing.ring)
    om = sensing.omega
    return MapRegions(
        t.guard,
        t.ring,
        t.remainder,
        d.guard,
        d.ring,
        d.remainder,
        off_both=~(t.guard | d.guard),
        off_true=~t.guard,
        interference_true=om * _mean_weights(t.ring) + (1 - om) * _mean_weights(t.remainder),
        interference_dum=om * _mean_weights(d.ring) + (1 - om) * _mean_weights(d.remainder),
        off_both_weights=_mean_weights(~(t.guard | d.guard)),
        off_true_weights=_mean_weights(~t.guard),
    )


def threshold(maps: np.ndarray, mask: np.ndarray, beta_th: float, weights: np.ndarray | None = None) -> np.ndarray:
    """Detection threshold mean + beta_th * std (population) over the masked cells: (...,).

    `weights` = the mask's mean weights, if the caller has them precomputed (hot paths).
    """
    weights = _mean_weights(mask) if weights is None else weights
    flat = maps.reshape(maps.shape[:-2] + (-1,))
    mean = flat @ weights
    var = np.maximum((flat - mean[..., None]) ** 2 @ weights, 0.0)
    return mean + beta_th * np.sqrt(var)


@dataclass(frozen=True)
class Surrogates:
    """Surrogates of one design (or a batch: every field has the batch's leading axes).

    Eve fields with a trailing N_E axis are per grid point; the rest are scalars per design.
    """

    s_bs_true: np.ndarray
    i_bs_true: np.ndarray
    sinr_bs_true: np.ndarray
    eta_bs: np.ndarray
    s_bs_off: np.ndarray
    xi_bs: np.ndarray
    pi_bs: np.ndarray
    theta_bs: np.ndarray
    s_eve_true: np.ndarray  # (..., N_E)
    s_eve_dummy: np.ndarray  # (..., N_E)
    sinr_eve_true: np.ndarray  # (..., N_E)
    sinr_eve_dummy: np.ndarray  # (..., N_E)
    eta_eve: np.ndarray  # (..., N_E)  dummy-detection threshold
    s_eve_off: np.ndarray  # (..., N_E)  strongest off-bin competitor
    psi_eve: np.ndarray
    delta_dom: np.ndarray
    delta_thr: np.ndarray
    delta_pk: np.ndarray
    true_crossing: np.ndarray  # mean_r [(S_E^true - eta_E) / (eta_E + eps)]_+ (EDD penalty)
    sinr_dl: np.ndarray  # (..., L, K_dl)
    v_bs: np.ndarray
    v_dl: np.ndarray

    def to_json(self) -> dict:
        """Plain lists/floats for a single design (design-file metrics, CLI JSON)."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    @classmethod
    def stack(cls, items: list[Surrogates]) -> Surrogates:
        """A batch from single-design surrogates (leading axis = item)."""
        return cls(**{f.name: np.stack([np.asarray(getattr(s, f.name)) for s in items]) for f in fields(cls)})

    def take(self, index) -> Surrogates:
        """The surrogates of batch entry `index`."""
        return Surrogates(**{f.name: np.asarray(getattr(self, f.name))[index] for f in fields(self)})


def dl_sinr(w: np.ndarray, p_tx: np.ndarray, sc: Scenario) -> np.ndarray:
    """SINR_k^dl(W, P_t[l]) of eq. (5): w (..., N_tx, K), p_tx (..., L, N_tx, 3) -> (..., L, K)."""
    return dl_sinr_from_channels(np.conj(ch.dl_channels(p_tx, sc)), w, sc)


def dl_sinr_from_channels(dl_h: np.ndarray, w: np.ndarray, sc: Scenario) -> np.ndarray:
    """Eq. (5) from h_dl,k^H per pulse: dl_h (..., L, K, N_tx), w (..., N_tx, K) -> (..., L, K)."""
    gain = abs2(matmul(dl_h, w) if w.ndim == 2 else dl_h @ w[..., None, :, :])  # (..., L, K, M): |h_k^H w_m|^2
    wanted = np.diagonal(gain, axis1=-2, axis2=-1)
    ul_interf = ch.ul_interference_at_dl_users(sc)  # (K,) sum_j p_j |h_jk|^2
    sens = abs2(dl_h @ sensing_vector(sc))  # |h^H s_sen c[l]|^2, |c| = 1
    return wanted / (gain.sum(axis=-1) - wanted + ul_interf + sens + sc.noise_power)


def _eve_stats(
    eve_maps: np.ndarray | SharedEchoMaps, reg: MapRegions, t_cell: int, d_cell: int, beta_th: float
) -> tuple[np.ndarray, ...]:
    """Per Eve point: S_true, S_dum, I_true, I_dum, eta (dummy threshold), strongest off-bin cell.

    From (..., N_E, D, F) maps, or - by linearity, without forming every map - from a
    `SharedEchoMaps` whose floor is the same in every cell: map_r = g_r E + f_r, so means are
    g_r mean(E) + f_r (times the weights' sum), the std is g_r std(E) and the max g_r max(E) + f_r.
    """
    if isinstance(eve_maps, SharedEchoMaps):
        if not eve_maps.uniform_floor:
            eve_maps = eve_maps.materialize()
        else:
            echo = eve_maps.echo.reshape(eve_maps.echo.shape[:-2] + (-1,))[..., None, :]  # (..., 1, D*F)
            g, f = eve_maps.gain, eve_maps.floor[..., 0]
            off = reg.off_both.ravel()
            w_off = reg.off_both_weights
            mean = echo @ w_off
            std = np.sqrt(np.maximum((echo - mean[..., None]) ** 2 @ w_off, 0.0))
            return (
                g * echo[..., t_cell] + f,
                g * echo[..., d_cell] + f,
                g * (echo @ reg.interference_true) + f * reg.interference_true.sum(),
                g * (echo @ reg.interference_dum) + f * reg.interference_dum.sum(),
                g * (mean + beta_th * std) + f,
                g * echo[..., off].max(axis=-1) + f,
            )
    eve = eve_maps.reshape(eve_maps.shape[:-2] + (-1,))
    return (
        eve[..., t_cell],
        eve[..., d_cell],
        eve @ reg.interference_true,
        eve @ reg.interference_dum,
        threshold(eve_maps, reg.off_both, beta_th, reg.off_both_weights),
        eve[..., reg.off_both.ravel()].max(axis=-1),
    )


def surrogates(
    bs_map: np.ndarray,
    eve_maps: np.ndarray | SharedEchoMaps,
    sinr_dl: np.ndarray,
    config: Config,
    regions: MapRegions | None = None,
) -> Surrogates:
    """All surrogates from noise-free expected maps.

    bs_map : (..., D, F); eve_maps : (..., N_E, D, F) or a `model.ddmap.SharedEchoMaps` of them;
    sinr_dl : (..., L, K).
    """
    sc, sen = config.scenario, config.sensing
    reg = regions if regions is not None else map_regions(sc, sen)
    eps, sigma2 = sen.epsilon, sc.noise_power
    ti, di = sc.true_index, sc.dummy_index

    n_f = bs_map.shape[-1]
    t_cell, d_cell = ti[0] * n_f + ti[1], di[0] * n_f + di[1]

    bs = bs_map.reshape(bs_map.shape[:-2] + (-1,))
    s_bs = bs[..., t_cell]
    i_bs = bs @ reg.interference_true
    sinr_bs = s_bs / (i_bs + sigma2)
    # Theta_BS keeps the paper's eq.: the threshold over Omega \ G_true (the BS *detector* of
    # `detectors.bs_detection` leaves the dummy's guard out too, as the paper's §V says)
    eta_bs = threshold(bs_map, reg.off_true, sen.beta_th, reg.off_true_weights)
    s_bs_off = bs[..., reg.off_true.ravel()].max(axis=-1)
    xi = (s_bs - s_bs_off) / (s_bs + s_bs_off + eps)
    pi = s_bs_off / (s_bs + eps)
    theta = (s_bs - eta_bs) / (eta_bs + eps)

    s_et, s_ed, i_et, i_ed, eta_e, s_eoff = _eve_stats(eve_maps, reg, t_cell, d_cell, sen.beta_th)
    sinr_et = s_et / (i_et + sigma2)
    sinr_ed = s_ed / (i_ed + sigma2)
    psi = np.min(sinr_ed - sinr_et, axis=-1)
    inv_n = 1.0 / s_et.shape[-1]  # grid averages (sum * 1/N_E: fewer calls than np.mean)
    dom = ((s_ed - s_et) / (s_ed + s_et + eps)).sum(axis=-1) * inv_n
    thr = ((s_ed - eta_e) / (eta_e + eps)).sum(axis=-1) * inv_n
    pk = ((s_ed - s_eoff) / (s_ed + s_eoff + eps)).sum(axis=-1) * inv_n
    crossing = np.maximum((s_et - eta_e) / (eta_e + eps), 0.0).sum(axis=-1) * inv_n

    v_bs = np.maximum(sen.sinr_bs_min - sinr_bs, 0.0)
    v_dl = np.sum(np.maximum(sen.sinr_dl_min - sinr_dl, 0.0), axis=(-2, -1))
    return Surrogates(
        s_bs,
        i_bs,
        sinr_bs,
        eta_bs,
        s_bs_off,
        xi,
        pi,
        theta,
        s_et,
        s_ed,
        sinr_et,
        sinr_ed,
        eta_e,
        s_eoff,
        psi,
        dom,
        thr,
        pk,
        crossing,
        sinr_dl,
        v_bs,
        v_dl,
    )
