"""The tracker's results: its tracks mapped to the true targets at every dwell for the HTLE
tables, and its own figures (purity, identity switches, false tracks, GOSPA, the fiducials'
provenance, every report's track, run 0's tracks for the map).

At every dwell the confirmed tracks are assigned to the true targets (GOSPA's assignment as
``metrics.assign_tracks_to_truth``, cut-off ``TRUTH_GATE_M``, with a target's track of the last
dwell at ``TRACK_CONTINUITY`` of its distance); a target without a track within the cut-off
has no estimate at that dwell.
"""
from __future__ import annotations

import numpy as np

from core.estimation.results import CONFIRMED, FREE, GospaSeries, TrackerResult, TrackView, nees2
from core.evaluation.metrics import GOSPA_CUTOFF_M, gospa_batch, identity_switches
from core.tracking.assignment import assign_batch

TRUTH_GATE_M = 500.0
"""Track-to-truth cut-off (m) for the HTLE tables: wide enough for the bias-blind modes,
whose tracks sit a bias footprint (up to a few hundred m) off their targets."""

TRACK_CONTINUITY = 0.5
"""In the track-to-truth assignment a target's track of the previous dwell counts at this
fraction of its distance (hysteresis, so that two tracks passing close by do not trade
targets on noise, a metric artefact)."""

GOSPA_NAMES = ("gospa_m", "localisation_m", "missed", "false", "ospa_m")


class TrackerLog:
    """Per-dwell records of the tracker (problems b = lane * R + run)."""

    def __init__(self, world, K: int, L: int, R: int, F: int, J: int, Rc: int):
        B, T = L * R, world.n_targets
        self.world, self.L, self.R, self.Rc = world, L, R, Rc
        self.lane_of, self.run_of = np.repeat(np.arange(L), R), np.tile(np.arange(R), L)
        self.rep_track = np.full((K, B, J), -1, np.int32)  # track (uid) of each report in the best hypothesis
        self.tgt_track = np.full((K, B, T), -1, np.int32)  # track assigned to each target
        self.n_confirmed = np.zeros((K, B), np.int32)
        self.n_false_conf = np.zeros((K, B), np.int32)  # confirmed tracks assigned to no target
        self.gospa = {name: np.full((K, B), np.nan) for name in GOSPA_NAMES}
        self.fid_log: list = []  # (k, problem, uid, report label, kind)
        self.view_en = np.full((K, L, F, 2), np.nan, np.float32)  # run 0: every track's position, for the map
        self.view_status = np.zeros((K, L, F), np.int8)
        self.view_uid = np.full((K, L, F), -1, np.int32)
        self.prev_col = np.full((B, T), -1, np.int64)
        self.prev_uid = np.full((B, T), -1, np.int64)
        self.mover_truth = world.truth_en_m[:, world.mover_index]

    def log_fiducials(self, k, gb, ff, pool, best_rep, is_static_leaf, label_r):
        """Where the fiducials' reports came from (-1: a false report)."""
        if gb.size:
            lab = label_r[self.run_of[gb], best_rep[gb, ff]]
            self.fid_log.append(np.stack([np.full(gb.size, k), gb, pool.f_uid[gb, ff], lab,
                                          is_static_leaf[gb, ff].astype(np.int64)], axis=1))

    def record(self, k: int, pool, out) -> None:
        """Every confirmed track, assigned to the true targets, into the loop's record."""
        Ps, Pm = pool.Ps, pool.Pm
        B, F = pool.f_active.shape
        f_uid, f_best = pool.f_uid, pool.f_best
        disp = np.where(f_best >= 0, f_best, pool.best_leaf())
        dp = np.maximum(disp, 0)
        is_st_d = dp < Ps
        fl_s = np.arange(B)[:, None] * Ps + np.minimum(dp, Ps - 1)
        fl_r = np.arange(B)[:, None] * Pm + np.clip(dp - Ps, 0, Pm - 1)
        en_f = np.where(is_st_d[..., None], pool.xs[fl_s], pool.row_c[fl_r, 9:11])
        ven_f = np.where(is_st_d[..., None], 0.0, pool.row_c[fl_r, 11:13] * pool.xc[fl_r, 1, None])
        shown = pool.f_active & (disp >= 0)
        confirmed = shown & (pool.f_status == CONFIRMED)
        bt, tt, fc = self._assign_to_truth(k, en_f, confirmed, f_uid)
        lt, rt = self.lane_of[bt], self.run_of[bt]
        out.track_en[k, lt, rt, tt] = en_f[bt, fc]
        out.track_ven[k, lt, rt, tt] = ven_f[bt, fc]
        out.track_valid[k, lt, rt, tt] = True
        out.track_nees[k, lt, rt, tt], out.track_nees_position[k, lt, rt, tt] = self._nees(k, pool, bt, tt,
                                                                                           dp[bt, fc])
        cov = rt < self.Rc
        if cov.any():
            bcv, fcv = bt[cov], fc[cov]
            pcv = dp[bcv, fcv]
            st_c = pcv < Ps
            Pst = pool.Pcs[bcv * Ps + np.minimum(pcv, Ps - 1)]
            ir = bcv * Pm + np.clip(pcv - Ps, 0, Pm - 1)
            tanr = pool.row_c[ir, 11:13]
            Prd = pool.Pc[ir, 0, 0, None, None] * tanr[:, :, None] * tanr[:, None, :]
            out.track_P_en[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c[:, None, None], Pst, Prd)
            out.manoeuvre_prob[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c, np.nan, pool.mu[ir, 1])
        self.n_confirmed[k] = confirmed.sum(axis=1)
        assigned = np.zeros((B, F), bool)
        assigned[bt, fc] = True
        self.n_false_conf[k] = (confirmed & ~assigned).sum(axis=1)
        road_conf = confirmed & ~is_st_d
        g = gospa_batch(en_f, road_conf, self.mover_truth[k][None].repeat(B, 0),
                        np.ones((B, self.mover_truth.shape[1]), bool), GOSPA_CUTOFF_M)
        for name, arr in self.gospa.items():
            arr[k] = g[name]
        r0 = self.run_of == 0
        self.view_en[k] = np.where(shown[r0][..., None], en_f[r0], np.nan)
        self.view_status[k] = np.where(shown[r0], pool.f_status[r0], FREE)
        self.view_uid[k] = np.where(shown[r0], f_uid[r0], -1)

    def _nees(self, k, pool, bt, tt, leaf):
        """NEES of the assigned tracks in their own state against their targets' truth: static
        leaves (e, n), road leaves (s, s_dot) when on their target's road (else NaN); and of the
        position alone ((e, n); s)."""
        Ps, Pm = pool.Ps, pool.Pm
        world = self.world
        Ts = world.static_index.size
        out = np.full(bt.size, np.nan)
        pos = np.full(bt.size, np.nan)
        st = (leaf < Ps) & world.is_static[tt]
        if st.any():
            i = bt[st] * Ps + leaf[st]
            out[st] = pos[st] = nees2(pool.xs[i] - world.truth_en_m[k, tt[st]], pool.Pcs[i])
        rd = (leaf >= Ps) & ~world.is_static[tt]
        rd[rd] = pool.road_key[bt[rd], leaf[rd]] == tt[rd] - Ts  # the roads are the movers' paths, in order
        if rd.any():
            i = bt[rd] * Pm + leaf[rd] - Ps
            e = pool.xc[i] - world.truth_road_state[k, tt[rd] - Ts]
            out[rd] = nees2(e, pool.Pc[i])
            pos[rd] = e[:, 0] ** 2 / pool.Pc[i, 0, 0]
        return out, pos

    def _assign_to_truth(self, k, en_f, confirmed, f_uid):
        """(problem, target, family) of the tracks assigned to targets."""
        B, T = self.prev_col.shape
        truth = np.broadcast_to(self.world.truth_en_m[k], (B, T, 2))
        d = np.linalg.norm(truth[:, :, None, :] - en_f[:, None, :, :], axis=-1)  # (B, T, F)
        # continuity: a target's track of the last dwell counts at TRACK_CONTINUITY of its distance
        prev_col, prev_uid = self.prev_col, self.prev_uid
        bp, tp = np.nonzero(prev_col >= 0)
        still = f_uid[bp, prev_col[bp, tp]] == prev_uid[bp, tp]
        d_eff = d.copy()
        d_eff[bp[still], tp[still], prev_col[bp[still], tp[still]]] *= TRACK_CONTINUITY
        col = assign_batch(np.minimum(d_eff, TRUTH_GATE_M) ** 2, np.ones((B, T), bool), confirmed)
        bt, tt = np.nonzero(col >= 0)
        far = d[bt, tt, col[bt, tt]] >= TRUTH_GATE_M
        col[bt[far], tt[far]] = -1
        bt, tt = np.nonzero(col >= 0)
        fc = col[bt, tt]
        self.tgt_track[k, bt, tt] = f_uid[bt, fc]
        self.prev_col = col
        self.prev_uid = np.where(col >= 0, f_uid[np.arange(B)[:, None], np.maximum(col, 0)], -1)
        return bt, tt, fc

    def result(self, association: str, meas, dropped, seconds: dict) -> TrackerResult:
        """The tracker's own results (``TrackerResult``); dropped (B,) per problem."""
        K, B, J = self.rep_track.shape
        L, R, T = self.L, self.R, self.world.n_targets
        F_fa = J - T
        report_label = np.concatenate([np.broadcast_to(np.arange(T), (K, R, T)), np.full((K, R, F_fa), -1)], axis=2)
        report_label = np.where(np.concatenate([meas.detected, meas.false_valid], axis=2), report_label, -2)
        purity, false_track, U = self._purity(report_label)
        fid = np.concatenate(self.fid_log) if self.fid_log else np.zeros((0, 5), np.int64)
        lane = fid[:, 1] // R
        fkey = fid[:, 1] * max(U, 1) + fid[:, 2]
        from_false = np.array([k_ in false_track for k_ in fkey.tolist()], bool) if fkey.size else np.zeros(0, bool)
        return TrackerResult(
            association=association,
            report_track=self.rep_track.reshape(K, L, R, J),
            report_label=report_label,
            target_track=self.tgt_track.reshape(K, L, R, T),
            purity=purity,
            tracks_confirmed=self.n_confirmed.reshape(K, L, R),
            false_tracks=self.n_false_conf.reshape(K, L, R),
            identity_switches=identity_switches(self.tgt_track.astype(np.int64)).reshape(L, R, T),
            gospa=GospaSeries(**{name: v.reshape(K, L, R) for name, v in self.gospa.items()}),
            fiducial_updates=np.bincount(lane, minlength=L),
            fiducials_from_false_reports=np.bincount(lane[fid[:, 3] < 0], minlength=L),
            fiducials_from_false_tracks=np.bincount(lane[from_false], minlength=L),
            fiducial_log=fid,
            view=TrackView(en=self.view_en, status=self.view_status, uid=self.view_uid),
            dropped=dropped.reshape(L, R).sum(axis=1),
            seconds=dict(seconds),
        )

    def _purity(self, report_label):
        """(purity (L, R), the keys b * U + uid of tracks whose most frequent source is clutter,
        U the track-number range)."""
        K, B, J = self.rep_track.shape
        L, R, T = self.L, self.R, self.world.n_targets
        lab = np.broadcast_to(report_label[:, None], (K, L, R, J)).reshape(K, B, J)
        kb, bb, jj = np.nonzero(self.rep_track >= 0)
        uid = self.rep_track[kb, bb, jj].astype(np.int64)
        lb = lab[kb, bb, jj].astype(np.int64)
        U = int(uid.max(initial=-1)) + 1
        Lb = T + 1
        key = (bb * max(U, 1) + uid) * Lb + (lb + 1)
        vals, counts = np.unique(key, return_counts=True)
        trk_key, lab_of = vals // Lb, vals % Lb - 1
        tk, start = np.unique(trk_key, return_index=True)
        total = np.add.reduceat(counts, start)
        # majority source of each track
        order = np.lexsort((-counts, trk_key))
        first = order[np.searchsorted(trk_key[order], tk)]
        maj_lab, maj_cnt = lab_of[first], counts[first]
        b_of = tk // max(U, 1)
        is_mover_trk = maj_lab >= 0
        is_mover_trk &= ~self.world.is_static[np.maximum(maj_lab, 0)]
        num = np.bincount(b_of[is_mover_trk], weights=maj_cnt[is_mover_trk], minlength=B)
        den = np.bincount(b_of[is_mover_trk], weights=total[is_mover_trk], minlength=B)
        with np.errstate(invalid="ignore"):
            purity = (num / den).reshape(L, R)
        return purity, set((tk[maj_lab < 0]).tolist()), U
