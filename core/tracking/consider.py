"""The consider (Schmidt-Kalman) filter: the biases are consider states, not estimated, but their
covariance and the tracks' cross-covariances with them are carried (mode ``consider``).

It is the principled form of ``bias_comp``: instead of inflating R by a white-noise share of
the bias variance at every dwell, each track keeps C = Cov(x - x_hat, b), the correlation its
own error builds up with the (slowly varying, OU) biases of both sensors, so the innovation
covariance and the gain account for a bias that is the same from one dwell to the next. With
b_hat = 0 and P_bb the stationary prior diag(sigma_b^2) of both sensors (10 x 10), for a
report of sensor s with y = z - h(x_hat, 0) ~ H x_tilde + H_b b + v:

    S = H P H' + H C H_b' + H_b C' H' + H_b P_bb H_b' + R
    K = (P H' + C H_b') S^-1,   x_hat += K y,   P -= K S K',   C -= K (H C + H_b P_bb)

(H_b = dz/db of sensor s, zero for the other sensor's columns). Time update: C <- F C Phi',
Phi the OU transition of both sensors' biases over the step; P_bb is stationary. A track starts
from its first report with P = G (H_b P_bb H_b' + R) G' and C = -G H_b P_bb, G = (dz/dx)^-1 on
range and azimuth (the report's position error is correlated with the bias that displaced it).

Road tracks run the same two-model IMM as the other modes (``kernels.road_predict`` mixes and
predicts the states and covariances). The cross-covariance mixes exactly: C0_j = sum_i w_ij C_i
(the bias mean is 0 under every model, so there is no spread term); both models share
F = [[1, dt], [0, 1]], so C_j <- F C0_j Phi'. Each model takes the update above with its own
P_j, C_j, and the model probabilities its likelihood N(y; 0, S_j). Association: the oracle.
"""
from __future__ import annotations

import time

import numpy as np

from core.estimation.interfaces import BiasPrediction, Dwell, Record
from core.estimation.parameters import FilterSettings
from core.filters.kalman import wrap_angle
from core.kernels import steps as kernels
from core.kernels.bundles import ROW_WIDTH, RoadPrediction, RoadTracks, StaticPrediction
from core.models.bias_dynamics import N_BIAS, ou_transition
from core.models.measurement import ground_from_measurement
from core.tracking.recording import write_tracks


class ConsiderFilter:
    """Schmidt-Kalman tracks with truth-label association (``interfaces.Association``)."""

    def __init__(self, world, meas, scn, settings: FilterSettings, modes, covariance_runs: int = 1):
        if any(not m.consider for m in modes):
            raise ValueError("ConsiderFilter runs the consider mode only")
        self.world, self.meas, self.frame = world, meas, world.frame
        self.table, self.motion, self.R_meas = settings.road_table, settings.motion, settings.meas_cov
        self.Pi = self.motion.Pi
        # R is never inflated (no problem flagged bias_comp); the road-map error's lateral share is
        # added to the road tracks' R
        self.map_var, self.noise = settings.map_var_m2, settings.noise
        self.sigma_b, self.tau_b = settings.bias_sigma, settings.bias_tau_s
        S = world.n_sensors
        self.Pbb = np.diag(np.tile(self.sigma_b**2, S))  # (5S, 5S) stationary
        self.initial_speed_sigma_mps = settings.initial_speed_sigma_mps
        L, R, T = len(modes), meas.n_runs, world.n_targets
        si, mi = world.static_index, world.mover_index
        self.L, self.R, self.Rc, self.Ts, self.Tm, self.S = L, R, min(covariance_runs, R), si.size, mi.size, S
        nb, Mo = N_BIAS * S, 2
        self.xs, self.Ps, self.Cs = np.zeros((L, R, self.Ts, 2)), np.tile(np.eye(2), (L, R, self.Ts, 1, 1)), \
            np.zeros((L, R, self.Ts, 2, nb))
        self.xr = np.zeros((L, R, self.Tm, Mo, 2))
        self.Pr = np.tile(np.eye(2), (L, R, self.Tm, Mo, 1, 1))
        self.Cr = np.zeros((L, R, self.Tm, Mo, 2, nb))
        self.mu = np.full((L, R, self.Tm, Mo), 0.5)
        self.xc = np.zeros((L, R, self.Tm, 2))
        self.Pc = np.tile(np.eye(2), (L, R, self.Tm, 1, 1))
        self.row_c = np.zeros((L, R, self.Tm, ROW_WIDTH))
        self.valid = np.zeros((L, R, T), bool)
        self.road = np.broadcast_to(np.arange(self.Tm), (L, R, self.Tm)).reshape(-1).copy()
        self.t_prev = np.full(S, np.nan)
        self.t_target = 0.0

    # -- helpers
    def _phi(self, dt: float) -> np.ndarray:
        """(5S,) the OU transition of both sensors' biases over dt."""
        F, _ = ou_transition(dt, self.tau_b, self.sigma_b)
        return np.tile(F, self.S)

    def _Hb_full(self, Hb, s: int) -> np.ndarray:
        """(..., 3, 5S) dz/db with sensor s's columns filled."""
        out = np.zeros((*Hb.shape[:-1], N_BIAS * self.S))
        out[..., s * N_BIAS:(s + 1) * N_BIAS] = Hb
        return out

    def _update(self, x, P, C, y, H, Hb, upd, R=None):
        """The Schmidt-Kalman update (module docstring) where upd; returns ln N(y; 0, S). R: the
        measurement covariance (..., 3, 3) when it is not R_meas (a road-map error's share)."""
        R = self.R_meas if R is None else R
        Ht, Hbt = np.swapaxes(H, -1, -2), np.swapaxes(Hb, -1, -2)
        HC = H @ C  # (..., 3, nb)
        cross = HC @ Hbt  # H C Hb'
        S = H @ P @ Ht + cross + np.swapaxes(cross, -1, -2) + Hb @ self.Pbb @ Hbt + R
        S = 0.5 * (S + np.swapaxes(S, -1, -2))
        PHt = P @ Ht + C @ Hbt  # (..., 2, 3)
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # (..., 2, 3)
        u = upd[..., None]
        x_new = x + np.einsum("...ij,...j->...i", K, y)
        P_new = P - K @ S @ np.swapaxes(K, -1, -2)
        C_new = C - K @ (HC + Hb @ self.Pbb)
        x[...] = np.where(u, x_new, x)
        P[...] = np.where(u[..., None], 0.5 * (P_new + np.swapaxes(P_new, -1, -2)), P)
        C[...] = np.where(u[..., None], C_new, C)
        _, logdet = np.linalg.slogdet(S)
        maha = np.einsum("...i,...i->...", y, np.linalg.solve(S, y[..., None])[..., 0])
        return -0.5 * (maha + logdet + 3.0 * np.log(2.0 * np.pi))

    # -- the Association protocol
    def predict(self, dwell: Dwell, bias: BiasPrediction) -> None:
        """Time update of the road tracks (IMM; C mixed and carried) and of every C."""
        t0 = time.perf_counter()
        L, R, Tm, Mo = self.L, self.R, self.Tm, 2
        phi = self._phi(dwell.dt_s)
        F = np.array([[1.0, dwell.dt_s], [0.0, 1.0]])
        # mixing weights w_ij = Pi_ij mu_i / c_j (the kernel mixes x and P the same way)
        c = np.einsum("ij,...i->...j", self.Pi, self.mu)
        w = self.Pi[None, None, None] * self.mu[..., :, None] / np.maximum(c, 1e-300)[..., None, :]
        C0 = np.einsum("...ij,...iab->...jab", w, self.Cr)
        self.Cr = F @ C0 * phi
        self.Cs = self.Cs * phi
        N = L * R * Tm
        self.pred_r = RoadPrediction(np.zeros((N, Mo)), np.zeros((N, Mo, 3)), np.zeros((N, Mo, 3, 2)),
                                     np.zeros((N, Mo, 3, 3)), np.zeros((N, Mo, 3, 5)))
        xr, Pr, mu = self.xr.reshape(N, Mo, 2), self.Pr.reshape(N, Mo, 2, 2), self.mu.reshape(N, Mo)
        kernels.road_predict(RoadTracks(xr, Pr, mu), self.motion, dwell.dt_s, self.road, self.table.kernel_arrays,
                             dwell.sensor_state, np.zeros((N, N_BIAS)), np.zeros(N, bool), self.noise, self.pred_r)
        Ns = L * R * self.Ts
        self.pred_s = StaticPrediction(np.zeros((Ns, 3)), np.zeros((Ns, 3, 2)), np.zeros((Ns, 3, 3)),
                                       np.zeros((Ns, 3, 5)))
        kernels.static_predict(self.xs.reshape(Ns, 2), self.frame.kernel_arrays, dwell.sensor_state,
                               np.zeros((Ns, N_BIAS)), np.zeros(Ns, bool), self.noise, self.pred_s)
        self.t_target += time.perf_counter() - t0

    def associate(self, dwell: Dwell, bias: BiasPrediction) -> None:
        k = dwell.k
        self.z = np.broadcast_to(self.meas.z_biased[k], (self.L, *self.meas.z_biased[k].shape))
        self.has = self.meas.detected[k]
        self.upd = self.has & self.valid

    def update(self, dwell: Dwell, bias: BiasPrediction) -> None:
        t0 = time.perf_counter()
        L, R, Ts, Tm, Mo, s = self.L, self.R, self.Ts, self.Tm, 2, dwell.sensor
        # static tracks
        zs = self.z[:, :, :Ts]
        p = self.pred_s
        y = zs - p.zp.reshape(L, R, Ts, 3)
        y[..., 1] = wrap_angle(y[..., 1])
        self._update(self.xs, self.Ps, self.Cs, y, p.H.reshape(L, R, Ts, 3, 2),
                     self._Hb_full(p.Hb.reshape(L, R, Ts, 3, 5), s), self.upd[..., :Ts])
        # road tracks, per model, then the model probabilities and the combination
        p = self.pred_r
        zm = self.z[:, :, Ts:, None, :]
        y = zm - p.zp.reshape(L, R, Tm, Mo, 3)
        y[..., 1] = wrap_angle(y[..., 1])
        um = np.broadcast_to(self.upd[..., Ts:, None], (L, R, Tm, Mo))
        Rm = p.R.reshape(L, R, Tm, Mo, 3, 3) if self.map_var.any() else None  # R_meas + the map share
        ll = self._update(self.xr, self.Pr, self.Cr, y, p.H.reshape(L, R, Tm, Mo, 3, 2),
                          self._Hb_full(p.Hb.reshape(L, R, Tm, Mo, 3, 5), s), um, Rm)
        c = p.c.reshape(L, R, Tm, Mo)
        lw = np.log(np.maximum(c, 1e-300)) + ll
        post = np.exp(lw - lw.max(axis=-1, keepdims=True))
        post /= post.sum(axis=-1, keepdims=True)
        self.mu = np.where(self.upd[..., Ts:, None], post, c)
        self.xc = np.einsum("...j,...ja->...a", self.mu, self.xr)
        d = self.xr - self.xc[..., None, :]
        self.Pc = np.einsum("...j,...jab->...ab", self.mu, self.Pr + d[..., :, None] * d[..., None, :])
        new = self.has & ~self.valid
        if new.any():
            self._start_tracks(dwell, new)
            self.valid = self.valid | new
        self.row_c = np.concatenate(self.table.evaluate(np.broadcast_to(np.arange(Tm), (L, R, Tm)), self.xc[..., 0]),
                                    axis=-1)
        self.t_target += time.perf_counter() - t0

    def _start_tracks(self, dwell: Dwell, new):
        """Tracks start from their first report with the bias-correlated covariance (module docstring)."""
        li, ri, ti = np.nonzero(new)
        zn = self.z[li, ri, ti]
        en0 = ground_from_measurement(zn, np.zeros((zn.shape[0], N_BIAS)), dwell.X_s, dwell.R_s, self.frame)
        n = en0.shape[0]
        pred = StaticPrediction(np.zeros((n, 3)), np.zeros((n, 3, 2)), np.zeros((n, 3, 3)), np.zeros((n, 3, 5)))
        kernels.static_predict(en0, self.frame.kernel_arrays, dwell.sensor_state, np.zeros((n, N_BIAS)),
                               np.zeros(n, bool), self.noise, pred)
        G = np.linalg.inv(pred.H[:, :2, :])  # (n, 2, 2) d(e, n)/d(r, theta)
        Hb2 = self._Hb_full(pred.Hb[:, :2, :], dwell.sensor)  # (n, 2, 5S)
        P0 = G @ (Hb2 @ self.Pbb @ np.swapaxes(Hb2, -1, -2) + self.R_meas[:2, :2]) @ np.swapaxes(G, -1, -2)
        C0 = -G @ Hb2 @ self.Pbb
        st = self.world.is_static[ti]
        Ts = self.Ts
        if st.any():
            j = ti[st]
            self.xs[li[st], ri[st], j], self.Ps[li[st], ri[st], j], self.Cs[li[st], ri[st], j] = en0[st], P0[st], C0[st]
        mv = ~st
        if mv.any():
            j = ti[mv] - Ts
            s0 = self.table.project(j, en0[mv], P0[mv])
            tan0 = self.table.evaluate(j, s0)[4]
            xi = np.stack([s0, np.zeros_like(s0)], axis=-1)
            Pi0 = np.zeros((j.size, 2, 2))
            Pi0[:, 0, 0] = np.einsum("ni,nij,nj->n", tan0, P0[mv], tan0)
            Pi0[:, 1, 1] = self.initial_speed_sigma_mps**2
            Ci0 = np.zeros((j.size, 2, C0.shape[-1]))
            Ci0[:, 0] = np.einsum("ni,nij->nj", tan0, C0[mv])
            lm, rm = li[mv], ri[mv]
            self.xr[lm, rm, j], self.Pr[lm, rm, j], self.Cr[lm, rm, j] = xi[:, None], Pi0[:, None], Ci0[:, None]
            self.mu[lm, rm, j] = 0.5
            self.xc[lm, rm, j], self.Pc[lm, rm, j] = xi, Pi0

    def fiducials(self, dwell: Dwell):
        return None  # the biases are not estimated

    def record(self, dwell: Dwell, out: Record) -> None:
        """The dwell's track rows (``recording.write_tracks``)."""
        write_tracks(out, dwell.k, self.world, self.xs, self.Ps, self.row_c, self.xc, self.Pc, self.mu, self.valid)

    def seconds(self) -> dict:
        return {"target_steps": self.t_target}

    def result(self):
        return None
