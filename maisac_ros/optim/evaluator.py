"""Fast objective ingredients for the optimiser: one design, a batch, or a position sweep.

`Evaluator` fixes what does not change during a design (scenario, code, regions, DD kernels)
and evaluates expected maps + surrogates for
* a design (`analyse`),
* many beamformers on fixed positions (the per-pulse channels are reused),
* a batch of single-antenna, single-pulse moves (`sweep`): only the moved pulse's channel
  vectors are recomputed; everything downstream is one vectorised pass over the batch.
All three go through `design.analyse_channels` (the same maps and surrogates as
`design.analyse`), so they agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from maisac_ros.config import Config
from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import abs2, matmul
from maisac_ros.model.bs_receiver import bs_map_model, echo_array_factor, weight_scale
from maisac_ros.model.ddmap import DDKernel, SharedEchoMaps, expected_map, expected_map_parts
from maisac_ros.model.design import Analysis, analyse_channels
from maisac_ros.model.geometry import Regions, regions_for
from maisac_ros.model.signals import (
    PulseChannels,
    bs_echo_scale,
    bs_model,
    echo_indices,
    eve_channels,
    eve_echo_scale,
    eve_model,
    pulse_channels,
    sensing_vector,
)
from maisac_ros.model.surrogates import Surrogates, dl_sinr_from_channels, map_regions, surrogates

__all__ = ['Evaluator', 'Moves', 'single_threaded_blas']


def single_threaded_blas():
    """Context for the optimiser's hot loops: BLAS limited to one thread.

    They are many small matrix products where BLAS threads only contend with each other and
    with the parallel design processes of `maisac reproduce` (measured on this 2-core machine:
    a 768-candidate sweep 3-4x slower with two BLAS threads).
    """
    return threadpool_limits(limits=1, user_api='blas')


TX, RX = 0, 1


@dataclass(frozen=True)
class Moves:
    """A batch of candidate moves: antenna `antenna` of array `array` (0 Tx, 1 Rx) at `pulse` to `position`."""

    array: np.ndarray  # (B,) int
    antenna: np.ndarray  # (B,) int
    pulse: np.ndarray  # (B,) int
    position: np.ndarray  # (B, 3) [m]

    def __len__(self) -> int:
        return self.array.size

    def take(self, index) -> Moves:
        return Moves(self.array[index], self.antenna[index], self.pulse[index], self.position[index])

    def apply(self, i: int, p_tx: np.ndarray, p_rx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the trajectories (L, N, 3) with move i made."""
        p_tx, p_rx = p_tx.copy(), p_rx.copy()
        (p_tx if self.array[i] == TX else p_rx)[self.pulse[i], self.antenna[i]] = self.position[i]
        return p_tx, p_rx


class Evaluator:
    """Expected maps and surrogates for designs of one scenario, code and area ratio."""

    def __init__(self, config: Config, code: np.ndarray, rho: float):
        self.config = config
        self.sc = config.scenario
        self.kernel = DDKernel.build(code, self.sc)
        self.map_regions = map_regions(self.sc, config.sensing)
        self.regions: Regions = regions_for(rho, config.geometry)
        self.eve = eve_channels(self.sc.eve_grid_m, self.sc)
        self._echo_pulse_of_state = np.argsort(echo_indices(self.sc)[2])  # inverse of the state map

    def channels(self, p_tx: np.ndarray, p_rx: np.ndarray) -> PulseChannels:
        return pulse_channels(p_tx, p_rx, self.sc)

    def analyse(self, pc: PulseChannels, w: np.ndarray) -> Analysis:
        """Maps and surrogates; pc and w broadcast over their leading (batch) axes."""
        return analyse_channels(pc, w, self.config, self.kernel, self.map_regions, self.eve)

    # ------------------------------------------------------------------ position sweeps
    def _fresh(self, pc: PulseChannels, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> PulseChannels:
        """Channel vectors of the moved pulse of each candidate: batch (B,) of one pulse each.

        Only what the moved antenna touches is recomputed: a Tx antenna n changes element n of
        a_t^H, of each h_dl,k^H and of the combined SI row; an Rx antenna i changes the combiner's
        element i, hence the SI row by row i of H_SI and the UL coefficients by element i.
        p_tx (L, N_tx, 3), p_rx (L, N_rx, 3): the base trajectory.
        """
        sc = self.sc
        u, k0 = ch.target_direction(sc), ch.wavenumber(sc.wavelength_m)
        p, n, pos = moves.pulse, moves.antenna, moves.position
        a_t_h, si, ul_bs, dl_h = (x[p].copy() for x in (pc.a_t_h, pc.si, pc.ul_bs, pc.dl_h))
        comb_h = ch.steering_h(p_rx[p], u, k0) / np.sqrt(sc.n_rx)  # (B, N_rx)
        t = np.flatnonzero(moves.array == TX)
        if t.size:
            nt, new = n[t], pos[t][:, None, :]  # (b, 1, 3)
            a_t_h[t, nt] = ch.steering_h(new, u, k0)[:, 0]
            dl_h[t, :, nt] = np.conj(ch.dl_channels(new, sc))[:, :, 0]
            si[t, nt] = np.einsum('bi,bi->b', comb_h[t], ch.si_channel(new, p_rx[p[t]], sc)[:, :, 0])
        r = np.flatnonzero(moves.array == RX)
        if r.size:
            ir, old_pos, new = n[r], p_rx[p[r], n[r]][:, None, :], pos[r][:, None, :]
            old_c = comb_h[r, ir][:, None]
            new_c = ch.steering_h(new, u, k0) / np.sqrt(sc.n_rx)  # (b, 1)
            tx_at = p_tx[p[r]]
            si[r] += new_c * ch.si_channel(tx_at, new, sc)[:, 0, :] - old_c * ch.si_channel(tx_at, old_pos, sc)[:, 0, :]
            amp = np.sqrt(sc.ul_power)
            ul_bs[r] += amp * (new_c * ch.ul_channels(new, sc)[:, :, 0] - old_c * ch.ul_channels(old_pos, sc)[:, :, 0])
        return PulseChannels(a_t_h, si, ul_bs, dl_h)

    def moved_channels(self, pc: PulseChannels, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> PulseChannels:
        """Full per-pulse channels of each candidate: the base with the moved pulse replaced (batch (B,))."""
        fresh = self._fresh(pc, p_tx, p_rx, moves)
        b = np.arange(len(moves))
        out = []
        for base, new in ((pc.a_t_h, fresh.a_t_h), (pc.si, fresh.si), (pc.ul_bs, fresh.ul_bs), (pc.dl_h, fresh.dl_h)):
            arr = np.repeat(base[None], len(moves), axis=0)
            arr[b, moves.pulse] = new
            out.append(arr)
        return PulseChannels(*out)

    def sweep(
        self,
        pc: PulseChannels,
        w: np.ndarray,
        p_tx: np.ndarray,
        p_rx: np.ndarray,
        moves: Moves,
        incremental: bool = True,
    ) -> Surrogates:
        """Surrogates of every candidate move from the base design, as one batch.

        incremental=True updates the base maps by the moved pulse's contribution only (a move
        of one antenna at pulse p changes the echo row of the receive pulse that uses that state -
        and with ``sensing.bs_receiver: aware`` the BS's reference there - and the residual-SI / UL
        rows and DL SINR of pulse p); False recomputes every candidate's full per-pulse model
        (same numbers to rounding, for benchmarks and tests).
        """
        if not incremental:
            return self._sweep_full(pc, w, p_tx, p_rx, moves)
        sc, k = self.sc, self.kernel
        batch_size = len(moves)
        b = np.arange(batch_size)
        fresh = self._fresh(pc, p_tx, p_rx, moves)
        p = moves.pulse
        r = self._echo_pulse_of_state[p]  # receive pulse whose echo uses pulse p's Tx state
        s_sen = sensing_vector(sc)
        a_s = fresh.a_t_h @ s_sen  # (B,)   a_t^H s_sen at the new state: the echo's array factor at pulse r
        a_w = matmul(fresh.a_t_h, w)  # (B, K) a_t^H W
        bs = self._sweep_bs(pc, w, fresh, p, r, a_s, a_w)
        # Eve: only the echo (unit observer gain) changes, at receive pulse r
        evm = eve_model(pc, w, self.eve, sc)
        base = eve_echo_scale(sc)[r]
        mean_e = ((evm.code_echo * k.echo_code) @ k.phi)[None, :] + ((base * a_s - evm.code_echo[r]) * k.echo_code[r])[
            :, None
        ] * k.phi[r]
        echo_var = np.sum(abs2(evm.sym_echo), axis=0)  # (L,)
        d_echo_var = np.sum(abs2(base[:, None] * a_w), axis=-1) - echo_var[r]
        echo_delay = (echo_var @ k.ref_power)[None, :] + d_echo_var[:, None] * k.ref_power[r]
        n_d, n_f = k.shape
        echo = k.p_sen * (abs2(mean_e).reshape(batch_size, n_d, n_f) + echo_delay[:, :, None])
        shared = expected_map_parts(evm, k)
        eve = SharedEchoMaps(
            echo, shared.gain, np.broadcast_to(shared.floor, (batch_size,) + shared.floor.shape), shared.uniform_floor
        )
        sinr_dl = np.repeat(dl_sinr_from_channels(pc.dl_h, w, sc)[None], batch_size, axis=0)
        sinr_dl[b, p] = dl_sinr_from_channels(fresh.dl_h, w, sc)
        return surrogates(bs, eve, sinr_dl, self.config, self.map_regions)

    def _sweep_bs(
        self,
        pc: PulseChannels,
        w: np.ndarray,
        fresh: PulseChannels,
        p: np.ndarray,
        r: np.ndarray,
        a_s: np.ndarray,
        a_w: np.ndarray,
    ) -> np.ndarray:
        """The BS's expected (noise-free) map of every candidate, (B, D, F), updated from the base map.

        A move at pulse p changes the observation's rows at two pulses: the echo at receive pulse r
        (the one using pulse p's Tx state; r = p in the paper's 'rx' mode) and the residual SI /
        UL at pulse p. With ``sensing.bs_receiver: aware`` the BS's reference weight v[r] =
        conj(a_t^H s_sen) at r changes with the echo (and its normalisation with it: the map is
        formed with the raw weights and scaled by L / sum_l |v[l]|^2 per candidate at the end,
        `bs_receiver.weight_scale`); with 'matched' v = 1. Every weighted row at r and p is
        rebuilt whole, so r = p and r != p are the same computation.
        """
        sc, k = self.sc, self.kernel
        L, l0 = sc.n_pulses, sc.true_bin[0]
        aware = self.config.sensing.bs_receiver == 'aware'
        s_sen = sensing_vector(sc)
        bsm = bs_model(pc, w, sc)
        assert bsm.code_direct is not None and bsm.sym_direct is not None  # the BS sees its residual SI
        if aware:
            af = echo_array_factor(pc.a_t_h, sc)  # (L,)
            v, v_r = np.conj(af), np.conj(a_s)
        else:
            v, v_r = np.ones(L), np.ones(a_s.shape)
        # the base observation per pulse (unweighted): symbol powers; weighted: code part, variance, rows
        e_pow, s_pow, u_pow = (np.sum(abs2(x), axis=0) for x in (bsm.sym_echo, bsm.sym_direct, bsm.ul))
        det = v * (bsm.code_echo * k.echo_code + bsm.code_direct * k.code)
        var = abs2(v) * (e_pow + s_pow + u_pow)
        e_rows, s_rows = v * bsm.sym_echo, v * bsm.sym_direct  # (K, L)
        scale = bs_echo_scale(sc)[r]
        e_sym = scale[:, None] * a_w  # new echo symbol row at r (unweighted), (B, K)
        d_sym = matmul(fresh.si, w)  # new SI symbol row at p, (B, K)
        d_code = fresh.si @ s_sen  # new SI code coefficient at p, (B,)
        d_pow = np.sum(abs2(d_sym), -1) + np.sum(abs2(fresh.ul_bs), -1)  # new SI + UL power at p
        same = r == p  # always in the paper's 'rx' mode, never in 'tx' mode
        # pulse r, whole: the new echo, and the SI / UL of pulse p if r = p
        det_r = v_r * (scale * a_s * k.echo_code[r] + np.where(same, d_code, bsm.code_direct[r]) * k.code[r])
        var_r = abs2(v_r) * (np.sum(abs2(e_sym), -1) + np.where(same, d_pow, s_pow[r] + u_pow[r]))
        # pulse p when r != p: its echo and weight as before, the new SI / UL
        at_p = ~same
        v_p = np.where(same, v_r, v[p])  # the weight at pulse p after the move
        det_p = v_p * (bsm.code_echo[p] * k.echo_code[p] + d_code * k.code[p])
        var_p = abs2(v_p) * (e_pow[p] + d_pow)
        mean = (
            (det @ k.phi)[None, :]
            + (det_r - det[r])[:, None] * k.phi[r]
            + np.where(at_p, det_p - det[p], 0.0)[:, None] * k.phi[p]
        )
        var_delay = (
            (var @ k.ref_power)[None, :]
            + (var_r - var[r])[:, None] * k.ref_power[r]
            + np.where(at_p, var_p - var[p], 0.0)[:, None] * k.ref_power[p]
        )
        # echo x SI cross term: pair[n] = sum_k E_k[n + l0] conj(S_k[n]) (weighted rows) changes where the
        # echo row changed (n + l0 = r), where the SI row did (n = p) and, aware, where v changed (n = r)
        pair = np.sum(e_rows[:, k.shift] * np.conj(s_rows), axis=0)  # (L,)
        e_new_r = v_r[:, None] * e_sym
        s_new_p = v_p[:, None] * d_sym
        s_base: np.ndarray = bsm.sym_direct  # unweighted, (K, L)

        def new_pair(n: np.ndarray) -> np.ndarray:
            """pair[n] after each candidate's move, n (B,)."""
            m = k.shift[n]
            e = np.where((m == r)[:, None], e_new_r, e_rows[:, m].T)
            s_at: np.ndarray = np.where((n == r)[:, None], v_r[:, None] * s_base[:, n].T, s_rows[:, n].T)
            s_at = np.where((n == p)[:, None], s_new_p, s_at)
            return np.sum(e * np.conj(s_at), axis=-1)

        changed = [(r - l0) % L, p] + ([r] if aware and not np.all(same) else [])  # r = p: nothing more
        cross = (pair @ k.cross)[None, :]
        for j, n in enumerate(changed):
            delta = new_pair(n) - pair[n]
            for earlier in changed[:j]:  # each changed index counts once
                delta = np.where(n == earlier, 0.0, delta)
            cross = cross + delta[:, None] * k.cross[n]
        n_d, n_f = k.shape
        out = (k.p_sen * (abs2(mean) + 2 * np.real(cross))).reshape(-1, n_d, n_f) + k.p_sen * var_delay[:, :, None]
        if aware:
            energy = np.sum(abs2(af)) - abs2(af[r]) + abs2(a_s)
            out = out * (weight_scale(energy, sc) ** 2)[:, None, None]
        return out

    def _sweep_full(
        self, pc: PulseChannels, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves
    ) -> Surrogates:
        sc = self.sc
        batch = self.moved_channels(pc, p_tx, p_rx, moves)
        bs = expected_map(bs_map_model(batch, w, sc, self.config.sensing.bs_receiver), self.kernel)
        eve = expected_map_parts(eve_model(batch, w, self.eve, sc), self.kernel)
        return surrogates(bs, eve, dl_sinr_from_channels(batch.dl_h, w, sc), self.config, self.map_regions)

    def surrogates(self, pc: PulseChannels, w: np.ndarray) -> Surrogates:
        """Surrogates only: Eve's maps stay in their shared-echo form (no (B, N_E, D, F) array)."""
        sc = self.sc
        bs = expected_map(bs_map_model(pc, w, sc, self.config.sensing.bs_receiver), self.kernel)
        eve = expected_map_parts(eve_model(pc, w, self.eve, sc), self.kernel)
        return surrogates(bs, eve, dl_sinr_from_channels(pc.dl_h, w, sc), self.config, self.map_regions)

    def move_feasible(self, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> np.ndarray:
        """(B,) bool: the moved antenna stays in its region, keeps d_min at its pulse and the
        pulse-to-pulse step limits to its neighbours (constraints (1a)-(1e) for that move)."""
        geo, tol = self.config.geometry, self.config.geometry.tolerance_m
        ok = np.ones(len(moves), dtype=bool)
        L = p_tx.shape[0]
        for array, traj, region, d_min, step in (
            (TX, p_tx, self.regions.tx, geo.d_min_tx_m, geo.max_step_tx_m),
            (RX, p_rx, self.regions.rx, geo.d_min_rx_m, geo.max_step_rx_m),
        ):
            sel = np.flatnonzero(moves.array == array)
            if sel.size == 0:
                continue
            pos, n, l = moves.position[sel], moves.antenna[sel], moves.pulse[sel]
            good = region.outside_m(pos) <= tol
            others = traj[l]  # (b, N, 3)
            dist = np.linalg.norm(others - pos[:, None, :], axis=-1)
            dist[np.arange(sel.size), n] = np.inf
            good &= dist.min(axis=-1) >= d_min - tol
            for nb in (l - 1, l + 1):
                inside = (nb >= 0) & (nb < L)
                nb_c = np.clip(nb, 0, L - 1)
                move = np.linalg.norm(traj[nb_c, n] - pos, axis=-1)
                good &= ~inside | (move <= step + tol)
            ok[sel] = good
        return ok
