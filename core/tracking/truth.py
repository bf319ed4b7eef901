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
from numba import njit, prange

from core.estimation.results import CONFIRMED, FREE, GospaSeries, TrackerResult, TrackView
from core.evaluation.metrics import GOSPA_CUTOFF_M, gospa_pairs, identity_switches
from core.kernels.bundles import ROW_EN
from core.kernels.linalg import quad2
from core.tracking.assignment import assign_one
from core.tracking.bundles import (
    DisplayedLeaves,
    GospaDwell,
    ProblemLayout,
    TargetTruth,
    TrackRecordDwell,
    TrackViewDwell,
    TruthAssignment,
)
from core.tracking.parallel import thread_chunks
from core.tracking.recording import road_state_en, road_state_nees
from core.tracking.typed_once import TypedOnce

TRUTH_GATE_M = 500.0
"""Track-to-truth cut-off (m) for the HTLE tables: wide enough for the bias-blind modes,
whose tracks sit a bias footprint (up to a few hundred m) off their targets."""

TRACK_CONTINUITY = 0.5
"""In the track-to-truth assignment a target's track of the previous dwell counts at this
fraction of its distance (hysteresis, so that two tracks passing close by do not trade
targets on noise, a metric artefact)."""

GOSPA_NAMES = ("gospa_m", "localisation_m", "missed", "false", "ospa_m")

GOSPA_P = 2.0
"""GOSPA's order p in the tracker's figures (``metrics.gospa_batch``'s default)."""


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
        self.mover_truth = np.ascontiguousarray(world.truth_en_m[:, world.mover_index], dtype=float)
        self.layout = ProblemLayout(self.lane_of, self.run_of, Rc)
        self._record_call = TypedOnce(_record_dwell)  # typed at its first call only (``typed_once``)
        # the record's per-dwell scratch (``DisplayedLeaves``, the assignment's columns): written whole at each dwell
        self._shown = DisplayedLeaves(np.empty((B, F), np.int64), np.empty((B, F, 2)), np.empty((B, F), bool),
                                      np.empty((B, F), bool))
        self._col = np.empty((B, T), np.int64)

    def log_fiducials(self, k, gb, ff, pool, best_rep, is_static_leaf, label_r):
        """Where the fiducials' reports came from (-1: a false report)."""
        if gb.size:
            lab = label_r[self.run_of[gb], best_rep[gb, ff]]
            self.fid_log.append(np.stack([np.full(gb.size, k), gb, pool.f_uid[gb, ff], lab,
                                          is_static_leaf[gb, ff].astype(np.int64)], axis=1))

    def append_fiducials(self, rows: np.ndarray) -> None:
        """The fiducials' provenance rows of a dwell as ``log_fiducials`` makes them, (n, 5) int64:
        dwell, problem, track number, report label, static leaf (the compiled fiducial phase's,
        ``fiducial_phase._log_rows``)."""
        self.fid_log.append(rows)

    def record(self, k: int, pool, out) -> None:
        """Every confirmed track, assigned to the true targets, into the loop's record, and the
        dwell's GOSPA against the movers (of the confirmed road tracks): one compiled call
        (``_record_dwell``)."""
        B = pool.f_active.shape[0]
        world = self.world
        shown = self._shown
        truth = TargetTruth(world.truth_en_m[k], world.truth_road_state[k], world.is_static, world.static_index.size)
        assignment = TruthAssignment(self._col, self.prev_col, self.prev_uid, self.tgt_track[k],
                                     self.n_confirmed[k], self.n_false_conf[k])
        record = TrackRecordDwell(out.track_en[k], out.track_ven[k], out.track_valid[k], out.track_nees[k],
                                  out.track_nees_position[k], out.track_P_en[k], out.manoeuvre_prob[k])
        view = TrackViewDwell(self.view_en[k], self.view_status[k], self.view_uid[k])
        g = self.gospa
        gospa = GospaDwell(self.mover_truth[k], GOSPA_CUTOFF_M, GOSPA_P, g["gospa_m"][k], g["localisation_m"][k],
                           g["missed"][k], g["false"][k], g["ospa_m"][k])
        self._record_call(pool.leaves, pool.families, pool.static_slots, pool.road_slots, truth, self.layout, shown,
                          assignment, record, view, gospa, thread_chunks(B))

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


@njit(cache=True, error_model="numpy", parallel=True)
def _record_dwell(leaves, families, static_slots, road_slots, truth, layout, shown, assignment, record, view, gospa,
                  n_chunks):  # pragma: no cover - compiled
    """``TrackerLog.record`` of one dwell for every problem b: each family's displayed leaf (its
    best hypothesis's, else its highest-scoring one) and position (into shown, a
    ``DisplayedLeaves``: its confirmed road tracks, for GOSPA), the confirmed tracks' assignment
    to the targets (``_assign_to_truth``, into assignment, a ``TruthAssignment``: prev_col /
    prev_uid carried over), and the assigned tracks' states, NEES and run 0's view into record
    (``TrackRecordDwell``, (L, R, T, ...)) and view (``TrackViewDwell``, (L, F, ...)). leaves,
    families, static_slots, road_slots: the pool's (``core.tracking.bundles``); truth a
    ``TargetTruth``, layout a ``ProblemLayout``. The problems in n_chunks chunks run in parallel
    (``tracking.parallel``): each writes only its own rows, its (lane, run) of the record and,
    for run 0, its lane's view. Then, serially, GOSPA of the confirmed road tracks against the movers
    (``_gospa_dwell``, into gospa, a ``GospaDwell``)."""
    B = families.f_active.shape[0]
    c_n = max(1, min(B, n_chunks))
    bad = np.zeros(c_n, np.bool_)
    for c in prange(c_n):
        b0, b1 = c * B // c_n, (c + 1) * B // c_n
        bad[c] = _record_problems(b0, b1, leaves, families, static_slots, road_slots, truth, layout, shown,
                                  assignment, record, view)
    if bad.any():
        raise ValueError("track-to-truth: NaN distance")
    _gospa_dwell(shown.en, shown.road_conf, gospa)


@njit(cache=True, error_model="numpy")
def _root(x, p):  # pragma: no cover - compiled
    """x^(1/p) as NumPy's ``x ** (1.0 / p)`` of an array gives it: its fast path for the exponent 0.5
    (p = 2) is the square root; other p by libm's pow."""
    return np.sqrt(x) if p == 2.0 else x ** (1.0 / p)


@njit(cache=True, error_model="numpy")
def _gospa_dwell(est_en, est_ok, gospa):  # pragma: no cover - compiled
    """``metrics.gospa_batch(est_en, est_ok, truth_en, every truth, c_m, p)`` of every problem b:
    est_en (B, N, 2), est_ok (B, N) bool, the movers gospa.truth_en (M, 2) the same for every problem;
    the close pairs by ``metrics.gospa_pairs``, then ``metrics.gospa_finish``'s arithmetic in its
    order, into gospa's (B,) arrays."""
    truth_en, c_m, p = gospa.truth_en, gospa.c_m, gospa.p
    B, M = est_en.shape[0], truth_en.shape[0]
    truth = np.empty((B, M, 2))
    for b in range(B):
        truth[b] = truth_en
    loc = np.zeros(B)
    n_close = np.zeros(B, np.int64)
    gospa_pairs(est_en, est_ok, truth, np.ones((B, M), np.bool_), c_m, p, loc, n_close)
    half = c_m**p / 2.0
    for b in range(B):
        n_est = 0
        for i in range(est_ok.shape[1]):
            n_est += est_ok[b, i]
        missed, false = M - n_close[b], n_est - n_close[b]
        total = loc[b] + half * (missed + false)
        n_max = max(n_est, M)
        ospa_p = (total + half * abs(n_est - M)) / max(n_max, 1)
        gospa.gospa_m[b] = _root(total, p)
        gospa.localisation_m[b] = _root(loc[b], p)
        gospa.missed[b] = missed
        gospa.false[b] = false
        gospa.ospa_m[b] = _root(ospa_p if n_max > 0 else 0.0, p)


@njit(cache=True, error_model="numpy")
def _record_problems(b0, b1, leaves, families, static_slots, road_slots, truth, layout, shown, assignment, record,
                     view):  # pragma: no cover - compiled
    """``_record_dwell`` of problems b0 <= b < b1. Returns True where a track-to-truth distance
    was NaN (nothing assigned then)."""
    f_active, f_uid, f_status = families.f_active, families.f_uid, families.f_status
    lane_of, run_of = layout.lane_of, layout.run_of
    leaf, en_f, confirmed = shown.leaf, shown.en, shown.confirmed
    col, n_confirmed, n_false, tgt_track = assignment.col, assignment.n_confirmed, assignment.n_false, \
        assignment.tgt_track
    v_en, v_status, v_uid = view
    F = f_active.shape[1]
    _families(b0, b1, leaves, families, static_slots, road_slots, shown)
    for b in range(b0, b1):
        n_confirmed[b] = confirmed[b].sum()
        if run_of[b] == 0:
            ln = lane_of[b]
            for f in range(F):
                shown_f = f_active[b, f] and leaf[b, f] >= 0
                v_en[ln, f, 0] = en_f[b, f, 0] if shown_f else np.nan
                v_en[ln, f, 1] = en_f[b, f, 1] if shown_f else np.nan
                v_status[ln, f] = f_status[b, f] if shown_f else FREE
                v_uid[ln, f] = f_uid[b, f] if shown_f else -1
    if _assign_to_truth(b0, b1, truth.en, en_f, confirmed, f_uid, assignment.prev_col, assignment.prev_uid, col):
        return True
    _write_tracks(b0, b1, col, shown, layout, leaves.road_key, static_slots, road_slots, truth, record)
    for b in range(b0, b1):
        n_false[b] = n_confirmed[b]
        for t in range(col.shape[1]):
            if col[b, t] >= 0:
                n_false[b] -= 1
                tgt_track[b, t] = f_uid[b, col[b, t]]
    return False


@njit(cache=True, error_model="numpy")
def _families(b0, b1, leaves, families, static_slots, road_slots, shown):  # pragma: no cover - compiled
    """Each problem's (b0 <= b < b1) displayed leaf of each family (shown.leaf (B, F), -1 for none:
    its best hypothesis's, else ``pool.best_leaf``'s highest-scoring one, the last of equal
    scores, NaN highest), its position (shown.en), whether it is a confirmed track
    (shown.confirmed) and a road one (shown.road_conf)."""
    active, score, family = leaves.active, leaves.score, leaves.family
    f_active, f_best, f_status = families.f_active, families.f_best, families.f_status
    xs, row_c = static_slots.xs, road_slots.row_c
    leaf, en_f, confirmed, road_conf = shown
    B, F = f_active.shape
    Ps = xs.shape[0] // B
    Pm = active.shape[1] - Ps
    for b in range(b0, b1):
        leaf[b] = -1
        for p in range(active.shape[1]):
            if active[b, p]:
                f = family[b, p]
                q = leaf[b, f]
                if q < 0 or np.isnan(score[b, p]) or (not np.isnan(score[b, q]) and score[b, p] >= score[b, q]):
                    leaf[b, f] = p
        for f in range(F):
            if f_best[b, f] >= 0:
                leaf[b, f] = f_best[b, f]
            dp = max(leaf[b, f], 0)
            if dp < Ps:
                i = b * Ps + dp
                en_f[b, f, 0], en_f[b, f, 1] = xs[i, 0], xs[i, 1]
            else:
                i = b * Pm + min(dp - Ps, Pm - 1)
                en_f[b, f, 0], en_f[b, f, 1] = row_c[i, ROW_EN], row_c[i, ROW_EN + 1]
            confirmed[b, f] = f_active[b, f] and leaf[b, f] >= 0 and f_status[b, f] == CONFIRMED
            road_conf[b, f] = confirmed[b, f] and dp >= Ps


@njit(cache=True, error_model="numpy")
def _assign_to_truth(b0, b1, truth_en, en_f, confirmed, f_uid, prev_col, prev_uid,
                     col):  # pragma: no cover - compiled
    """Each problem's (b0 <= b < b1) confirmed tracks assigned to the targets (into col (B, T):
    the family of each target's track, -1 for none): min sum of min(d, TRUTH_GATE_M)^2
    (``assignment.assign_one``), a target's track of the last dwell (prev_col, prev_uid (B, T),
    updated) at TRACK_CONTINUITY of its distance, then no pair at TRUTH_GATE_M or beyond. A
    target whose truth is unknown (NaN: a recorded mission) is at infinite distance from every
    track, so never assigned. Where no target has two confirmed tracks inside the cut-off and no
    track two targets, the pairs inside are the assignment without the search (``_separate_pairs``).
    Returns True, at once, on a NaN distance (a track without a position)."""
    F = f_uid.shape[1]
    T = truth_en.shape[0]
    d, cost = np.empty((T, F)), np.empty((T, F))
    rows_ok, u, rows, cols = np.ones(T, np.bool_), np.full(T, np.inf), np.empty(T, np.int64), np.empty(F, np.int64)
    owner = np.empty(F, np.int64)
    g2 = TRUTH_GATE_M * TRUTH_GATE_M
    for b in range(b0, b1):
        tie = False  # a pair inside the cut-off whose squared cost rounds to the cut-off's
        for t in range(T):
            known = not (np.isnan(truth_en[t, 0]) or np.isnan(truth_en[t, 1]))
            for f in range(F):
                dx, dy = truth_en[t, 0] - en_f[b, f, 0], truth_en[t, 1] - en_f[b, f, 1]
                d[t, f] = np.sqrt(dx * dx + dy * dy) if known else np.inf
                cost[t, f] = d[t, f]
            pc = prev_col[b, t]
            if pc >= 0 and f_uid[b, pc] == prev_uid[b, t]:
                cost[t, pc] *= TRACK_CONTINUITY
            for f in range(F):
                if np.isnan(cost[t, f]):
                    return True
                x = min(cost[t, f], TRUTH_GATE_M)
                cost[t, f] = x * x
                tie = tie or (x < TRUTH_GATE_M and cost[t, f] >= g2)
        if tie or not _separate_pairs(cost, confirmed[b], g2, owner, col[b]):
            assign_one(cost, rows_ok, confirmed[b], u, col[b], rows, cols)
        for t in range(T):
            if col[b, t] >= 0 and d[t, col[b, t]] >= TRUTH_GATE_M:
                col[b, t] = -1
            prev_col[b, t] = col[b, t]
            prev_uid[b, t] = f_uid[b, col[b, t]] if col[b, t] >= 0 else -1
    return False


@njit(cache=True, error_model="numpy")
def _separate_pairs(cost, col_ok, g2, owner, out):  # pragma: no cover - compiled
    """The track-to-truth assignment where it needs no search: when every target (row of cost
    (T, F)) has at most one track (column, col_ok (F,)) costing less than the cut-off's g2, and
    every track at most one such target, every optimal assignment takes each of those pairs (each
    lowers the sum below a pair at g2, and they share no row or column), and a target without one
    ends unassigned (a pair at g2 lies at the cut-off or beyond, which ``_assign_to_truth`` then
    drops): out (T,) the pairs' columns, -1 elsewhere; returns True. Otherwise returns False and
    out is to be overwritten (``assignment.assign_one``). owner (F,) int64 scratch."""
    T, F = cost.shape
    for f in range(F):
        owner[f] = -1
    for t in range(T):
        out[t] = -1
        for f in range(F):
            if col_ok[f] and cost[t, f] < g2:
                if out[t] >= 0 or owner[f] >= 0:
                    return False
                out[t] = f
                owner[f] = t
    return True


@njit(cache=True, error_model="numpy")
def _write_tracks(b0, b1, col, shown, layout, road_key, static_slots, road_slots, truth,
                  record):  # pragma: no cover - compiled
    """Each target's track (col (B, T), the families' displayed leaves shown.leaf (B, F)) into
    the record (a ``TrackRecordDwell``) at (lane, run): position, velocity, NEES in its own
    state against the truth (static leaves (e, n), road leaves (s, s_dot) on their target's
    road, else NaN) and of the position alone, and for runs < layout.n_cov_runs its (e, n)
    covariance and manoeuvre probability; problems b0 <= b < b1. A road leaf's velocity,
    covariance and NEES are the shared recorder's (``recording.road_state_en``,
    ``recording.road_state_nees``); a static leaf's NEES is ``linalg.quad2``."""
    leaf_f, en_f = shown.leaf, shown.en
    lane_of, run_of, Rc = layout
    xs, Pcs = static_slots.xs, static_slots.Pcs
    xc, Pc, row_c, mu = road_slots.xc, road_slots.Pc, road_slots.row_c, road_slots.mu
    truth_en, road_truth, is_static, Ts = truth
    o_en, o_ven, o_valid, o_nees, o_nees_pos, o_P, o_mu = record
    B, T = col.shape
    Ps = xs.shape[0] // B
    Pm = road_key.shape[1] - Ps
    en_r, ven_r, P_en_r = np.empty(2), np.empty(2), np.empty((2, 2))
    for b in range(b0, b1):
        ln, r = lane_of[b], run_of[b]
        for t in range(T):
            fc = col[b, t]
            if fc < 0:
                continue
            leaf = max(leaf_f[b, fc], 0)
            st = leaf < Ps
            i_s = b * Ps + min(leaf, Ps - 1)
            i_r = b * Pm + min(max(leaf - Ps, 0), Pm - 1)
            o_en[ln, r, t, 0], o_en[ln, r, t, 1] = en_f[b, fc, 0], en_f[b, fc, 1]
            if not st:
                road_state_en(row_c[i_r], xc[i_r], Pc[i_r], en_r, ven_r, P_en_r)
            for j in range(2):
                o_ven[ln, r, t, j] = 0.0 if st else ven_r[j]
            o_valid[ln, r, t] = True
            nees = pos = np.nan
            if st and is_static[t]:
                e0, e1 = xs[i_s, 0] - truth_en[t, 0], xs[i_s, 1] - truth_en[t, 1]
                P = Pcs[i_s]
                nees = pos = quad2(e0, e1, P[0, 0], P[0, 1], P[1, 0], P[1, 1])
            elif not st and not is_static[t] and road_key[b, leaf] == t - Ts:  # the roads: the movers' paths, in order
                nees, pos = road_state_nees(xc[i_r], Pc[i_r], road_truth[t - Ts])
            o_nees[ln, r, t], o_nees_pos[ln, r, t] = nees, pos
            if r < Rc:
                for i in range(2):
                    for j in range(2):
                        o_P[ln, r, t, i, j] = Pcs[i_s, i, j] if st else P_en_r[i, j]
                o_mu[ln, r, t] = np.nan if st else mu[i_r, 1]
