"""The tracker's track pool: hypothesis leaves in slots, grouped into families (tracks).

Every (mode, run) problem b of the B = L x R has ``Ps`` static slots [0, Ps) and ``Pm`` road
slots [Ps, P). A slot holds one hypothesis leaf: its filter state (a ground point, or a
two-model IMM on its road), its family (the track it belongs to), score, report this dwell,
report history over the N-scan window and road. A family has a status (tentative, confirmed),
an M-of-N history, its best leaf and what the fiducial selection needs (survey location
taken, range-rate residuals). ``predict_slots`` and ``update_slots`` run the compiled filter
steps (``core.kernels.steps``) on the occupied slots, run by run inside a compiled loop;
``branch_at_junctions`` adds MHT road branches.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from core.kernels import steps as kernels
from core.kernels.bundles import ROW_WIDTH, RoadCombined, RoadPrediction, RoadTracks, StaticPrediction
from core.models.bias_dynamics import N_BIAS
from core.tracking.bundles import Families, Leaves, RoadSlots, SlotBiases, StaticSlots
from core.tracking.parallel import thread_chunks


@dataclass
class TrackPool:
    """Slot and family arrays of every problem (B leading); updated in place by the phases."""

    Ps: int
    Pm: int
    # slots: static filter state and prediction (B * Ps, ...)
    xs: np.ndarray
    Pcs: np.ndarray
    zp_s: np.ndarray
    H_s: np.ndarray
    Rm_s: np.ndarray
    Hb_s: np.ndarray  # d(z)/d(bias) of the prediction
    infl_s: np.ndarray
    # slots: road IMM state, combined state and prediction (B * Pm, ...)
    xr: np.ndarray
    Pr: np.ndarray
    mu: np.ndarray
    xc: np.ndarray
    Pc: np.ndarray
    row_c: np.ndarray
    c_r: np.ndarray
    zp_r: np.ndarray
    H_r: np.ndarray
    Rm_r: np.ndarray
    Hb_r: np.ndarray
    infl_m: np.ndarray
    # slots: hypothesis bookkeeping (B, P)
    active: np.ndarray
    family: np.ndarray
    score: np.ndarray
    report: np.ndarray
    hist: np.ndarray  # (B, P, N) report ids of the last N dwells, newest first
    road_key: np.ndarray  # -1 static slot, else the road
    # families (B, F)
    f_active: np.ndarray
    f_uid: np.ndarray
    f_status: np.ndarray
    f_bits: np.ndarray
    f_chances: np.ndarray
    f_misses: np.ndarray
    f_best: np.ndarray
    f_amb: np.ndarray
    f_sv: np.ndarray  # surveyed location taken (-1: none)
    f_rv: np.ndarray  # (B, F, W) range-rate residuals of the static leaf
    f_rvar: np.ndarray
    f_rn: np.ndarray
    f_born: np.ndarray
    next_uid: np.ndarray  # (B,)
    dropped: np.ndarray  # (B,) branches or tracks that found no free slot

    @classmethod
    def empty(cls, B: int, F: int, leaves: int, n_scan: int, window: int, inflate: np.ndarray) -> TrackPool:
        """An empty pool: F families of up to ``leaves`` leaves each, static and road;
        inflate (B,) bool the problem's lane inflates R (bias_comp)."""
        Ps = Pm = F * leaves
        P, Mo = Ps + Pm, 2
        return cls(
            Ps=Ps, Pm=Pm,
            xs=np.zeros((B * Ps, 2)), Pcs=np.tile(np.eye(2), (B * Ps, 1, 1)), zp_s=np.zeros((B * Ps, 3)),
            H_s=np.zeros((B * Ps, 3, 2)), Rm_s=np.zeros((B * Ps, 3, 3)), Hb_s=np.zeros((B * Ps, 3, 5)),
            infl_s=np.repeat(inflate, Ps),
            xr=np.zeros((B * Pm, Mo, 2)), Pr=np.tile(np.eye(2), (B * Pm, Mo, 1, 1)), mu=np.full((B * Pm, Mo), 0.5),
            xc=np.zeros((B * Pm, 2)), Pc=np.tile(np.eye(2), (B * Pm, 1, 1)), row_c=np.zeros((B * Pm, ROW_WIDTH)),
            c_r=np.zeros((B * Pm, Mo)), zp_r=np.zeros((B * Pm, Mo, 3)), H_r=np.zeros((B * Pm, Mo, 3, 2)),
            Rm_r=np.zeros((B * Pm, Mo, 3, 3)), Hb_r=np.zeros((B * Pm, Mo, 3, 5)), infl_m=np.repeat(inflate, Pm),
            active=np.zeros((B, P), bool), family=np.full((B, P), -1, np.int64), score=np.zeros((B, P)),
            report=np.full((B, P), -1, np.int64), hist=np.full((B, P, n_scan), -1, np.int64),
            road_key=np.full((B, P), -1, np.int64),
            f_active=np.zeros((B, F), bool), f_uid=np.full((B, F), -1, np.int64), f_status=np.zeros((B, F), np.int64),
            f_bits=np.zeros((B, F), np.uint64), f_chances=np.zeros((B, F), np.int64),
            f_misses=np.zeros((B, F), np.int64), f_best=np.full((B, F), -1, np.int64), f_amb=np.zeros((B, F), bool),
            f_sv=np.full((B, F), -1, np.int64), f_rv=np.zeros((B, F, window)), f_rvar=np.ones((B, F, window)),
            f_rn=np.zeros((B, F), np.int64), f_born=np.zeros((B, F), np.int64), next_uid=np.zeros(B, np.int64),
            dropped=np.zeros(B, np.int64))

    @property
    def static_slots(self) -> StaticSlots:
        """The static slots' arrays as the compiled phases take them (views: they write through)."""
        return StaticSlots(self.xs, self.Pcs, self.zp_s, self.H_s, self.Rm_s, self.Hb_s, self.infl_s)

    @property
    def road_slots(self) -> RoadSlots:
        """The road slots' arrays as the compiled phases take them (views: they write through)."""
        return RoadSlots(self.xr, self.Pr, self.mu, self.xc, self.Pc, self.row_c, self.c_r, self.zp_r, self.H_r,
                         self.Rm_r, self.Hb_r, self.infl_m)

    @property
    def leaves(self) -> Leaves:
        """The slots' hypothesis bookkeeping as the compiled phases take it (views)."""
        return Leaves(self.active, self.family, self.score, self.report, self.hist, self.road_key)

    @property
    def families(self) -> Families:
        """The family arrays as the compiled phases take them (views)."""
        return Families(self.f_active, self.f_uid, self.f_status, self.f_bits, self.f_chances, self.f_misses,
                        self.f_best, self.f_amb, self.f_sv, self.f_rv, self.f_rvar, self.f_rn, self.f_born,
                        self.next_uid, self.dropped)

    @property
    def n_problems(self) -> int:
        return self.active.shape[0]

    @property
    def n_families(self) -> int:
        return self.f_active.shape[1]

    def start_leaf(self, b, p, f, s0, rid, j, w):
        """New leaves in slots (b, p) of families f: score s0, report j (id rid), road w."""
        self.active[b, p] = True
        self.family[b, p] = f
        self.score[b, p] = s0
        self.report[b, p] = j
        self.hist[b, p] = -1
        self.hist[b, p, 0] = rid
        self.road_key[b, p] = w

    def best_leaf(self) -> np.ndarray:
        """(B, F) each family's highest-scoring leaf (-1 for none)."""
        out = np.full((self.n_problems, self.n_families), -1, np.int64)
        bb, pp = np.nonzero(self.active)
        if not bb.size:
            return out
        score, family = self.score, self.family
        order = np.lexsort((score[bb, pp], family[bb, pp], bb))  # ascending score: the last write wins
        out[bb[order], family[bb[order], pp[order]]] = pp[order]
        return out


@njit(cache=True, error_model="numpy")
def first_free(active, b, lo, hi, start):  # pragma: no cover - compiled
    """The first free slot p of problem b with max(start, lo) <= p < hi (-1: none)."""
    for p in range(max(start, lo), hi):
        if not active[b, p]:
            return p
    return -1


@njit(cache=True, error_model="numpy")
def allocate(free, owner, want):  # pragma: no cover - compiled
    """Give each request a free entry of its problem's row: free (B, n) bool (updated), owner (M,)
    the problem of each request, want (M,) bool; returns (M,) index, -1 where the row is full."""
    M = owner.size
    out = np.full(M, -1, np.int64)
    start = np.zeros(free.shape[0], np.int64)
    for i in range(M):
        if not want[i]:
            continue
        b = owner[i]
        for p in range(start[b], free.shape[1]):
            if free[b, p]:
                free[b, p] = False
                out[i] = p
                start[b] = p + 1
                break
        else:
            start[b] = free.shape[1]
    return out



@njit(cache=True, error_model="numpy")
def _next_run(active, b, p, stop):  # pragma: no cover - compiled
    """The next run of occupied slots of problem b at or after p: (start, end), active[b,
    start:end] all occupied; (stop, stop) when there is none before stop."""
    while p < stop and not active[b, p]:
        p += 1
    q = p
    while q < stop and active[b, q]:
        q += 1
    return p, q


@njit(cache=True, error_model="numpy")
def _predict_active_problems(b0, b1, leaves, static_slots, road_slots, biases, motion, dt, roads, ground, sensor,
                             noise):  # pragma: no cover - compiled
    """``kernels.road_predict`` on every occupied road slot and ``kernels.static_predict`` on
    every occupied static slot of the problems b0 <= b < b1, called on each run of consecutive
    occupied slots of a problem, in place on the pool's flat arrays.

    leaves (``Leaves``: active, road_key (B, P), static [0, Ps), road [Ps, P)); static_slots,
    road_slots (``StaticSlots``, ``RoadSlots``) the pool's slots; biases (``SlotBiases``) the
    bias (B, 5) each problem's road and static predictions use (m, rad); motion, dt (s), roads,
    ground, sensor, noise as the kernels take them.
    """
    active, road_key = leaves.active, leaves.road_key
    xr, Pr, mu, c, zp, H, Rk, Hb, infl_m = (road_slots.xr, road_slots.Pr, road_slots.mu, road_slots.c_r,
                                            road_slots.zp_r, road_slots.H_r, road_slots.Rm_r, road_slots.Hb_r,
                                            road_slots.infl_m)
    xs, zp_s, H_s, R_s, Hb_s, infl_s = (static_slots.xs, static_slots.zp_s, static_slots.H_s, static_slots.Rm_s,
                                        static_slots.Hb_s, static_slots.infl_s)
    bias_r, bias_s = biases
    B, P = active.shape
    Pm = mu.shape[0] // B
    Ps = P - Pm
    road = np.empty(Pm, np.int64)
    bias = np.empty((max(Ps, Pm), bias_r.shape[1]))
    for b in range(b0, b1):
        p, q = _next_run(active, b, Ps, P)
        while p < P:
            n, i0, i1 = q - p, b * Pm + p - Ps, b * Pm + q - Ps
            for t in range(n):
                road[t] = max(road_key[b, p + t], 0)
                bias[t] = bias_r[b]
            kernels.road_predict(RoadTracks(xr[i0:i1], Pr[i0:i1], mu[i0:i1]), motion, dt, road[:n], roads, sensor,
                                 bias[:n], infl_m[i0:i1], noise,
                                 RoadPrediction(c[i0:i1], zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]))
            p, q = _next_run(active, b, q, P)
        p, q = _next_run(active, b, 0, Ps)
        while p < Ps:
            n, i0, i1 = q - p, b * Ps + p, b * Ps + q
            for t in range(n):
                bias[t] = bias_s[b]
            kernels.static_predict(xs[i0:i1], ground, sensor, bias[:n], infl_s[i0:i1], noise,
                                   StaticPrediction(zp_s[i0:i1], H_s[i0:i1], R_s[i0:i1], Hb_s[i0:i1]))
            p, q = _next_run(active, b, q, Ps)


@njit(cache=True, error_model="numpy", parallel=True)
def _predict_active(leaves, static_slots, road_slots, biases, motion, dt, roads, ground, sensor, noise,
                    n_chunks):  # pragma: no cover - compiled
    """``_predict_active_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = leaves.active.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _predict_active_problems(c * B // n, (c + 1) * B // n, leaves, static_slots, road_slots, biases, motion, dt,
                                 roads, ground, sensor, noise)


@njit(cache=True, error_model="numpy")
def _update_active_problems(b0, b1, leaves, z, static_slots, road_slots, roads, zs):  # pragma: no cover - compiled
    """Each slot's report into zs (B, P, 3) (report 0 where it has none, as a gather with
    max(report, 0)), then ``kernels.road_update`` on every occupied road slot (called on each run
    of consecutive occupied slots of a problem) and ``kernels.static_update`` on the static slots
    with a report (once per problem, with its mask), in place on the pool's flat arrays; problems
    b0 <= b < b1.

    leaves (``Leaves``: active, report, road_key (B, P)); z (B, J, 3) the reports (m, rad, m/s);
    static_slots, road_slots (``StaticSlots``, ``RoadSlots``) the pool's slots; roads as the
    kernels take them.
    """
    active, report, road_key = leaves.active, leaves.report, leaves.road_key
    xr, Pr, mu, c, zp, H, Rk, Hb = (road_slots.xr, road_slots.Pr, road_slots.mu, road_slots.c_r, road_slots.zp_r,
                                    road_slots.H_r, road_slots.Rm_r, road_slots.Hb_r)
    xc, Pc, row_c = road_slots.xc, road_slots.Pc, road_slots.row_c
    xs, Pcs, zp_s, H_s, R_s, Hb_s = (static_slots.xs, static_slots.Pcs, static_slots.zp_s, static_slots.H_s,
                                     static_slots.Rm_s, static_slots.Hb_s)
    B, P = active.shape
    Pm = mu.shape[0] // B
    Ps = P - Pm
    road = np.empty(Pm, np.int64)
    upd = np.empty(max(Ps, Pm), np.bool_)
    for b in range(b0, b1):
        for p in range(P):
            j = max(report[b, p], 0)
            for a in range(3):
                zs[b, p, a] = z[b, j, a]
        p, q = _next_run(active, b, Ps, P)
        while p < P:
            n, i0, i1 = q - p, b * Pm + p - Ps, b * Pm + q - Ps
            for t in range(n):
                road[t] = max(road_key[b, p + t], 0)
                upd[t] = report[b, p + t] >= 0
            kernels.road_update(RoadTracks(xr[i0:i1], Pr[i0:i1], mu[i0:i1]),
                                RoadPrediction(c[i0:i1], zp[i0:i1], H[i0:i1], Rk[i0:i1], Hb[i0:i1]), zs[b, p:q],
                                upd[:n], road[:n], roads, RoadCombined(xc[i0:i1], Pc[i0:i1], row_c[i0:i1]))
            p, q = _next_run(active, b, q, P)
        n_upd = 0
        for p in range(Ps):
            upd[p] = active[b, p] and report[b, p] >= 0
            n_upd += upd[p]
        if n_upd:
            i0, i1 = b * Ps, (b + 1) * Ps
            kernels.static_update(xs[i0:i1], Pcs[i0:i1],
                                  StaticPrediction(zp_s[i0:i1], H_s[i0:i1], R_s[i0:i1], Hb_s[i0:i1]), zs[b, :Ps],
                                  upd[:Ps])


@njit(cache=True, error_model="numpy", parallel=True)
def _update_active(leaves, z, static_slots, road_slots, roads, zs, n_chunks):  # pragma: no cover - compiled
    """``_update_active_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = leaves.active.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _update_active_problems(c * B // n, (c + 1) * B // n, leaves, z, static_slots, road_slots, roads, zs)


def predict_slots(pool: TrackPool, cfg, table, frame, dwell, b_use):
    """IMM time update of every occupied road slot and the bias-aware predicted measurement,
    gradient and R of every occupied slot (the compiled steps on the occupied slots only, in
    place: ``_predict_active``). b_use (B, 5) the bias each problem's filters subtract (the
    static slots' only with ``cfg.feedback``, else none)."""
    b_use = np.ascontiguousarray(b_use, float)
    b_s = b_use if cfg.feedback else np.zeros((b_use.shape[0], N_BIAS))
    _predict_active(pool.leaves, pool.static_slots, pool.road_slots, SlotBiases(b_use, b_s), cfg.motion, dwell.dt_s,
                    table.kernel_arrays, frame.kernel_arrays, dwell.sensor_state, cfg.noise,
                    thread_chunks(b_use.shape[0]))


def update_slots(pool: TrackPool, table, z):
    """EKF update (Joseph form; IMM probabilities for road slots) of every slot with its
    report (``_update_active``). z (B, J, 3). Returns zs (B, P, 3) each slot's report (report 0
    of its problem where the slot has none)."""
    B, P = pool.active.shape
    zs = np.empty((B, P, 3))
    _update_active(pool.leaves, np.ascontiguousarray(z, float), pool.static_slots, pool.road_slots,
                   table.kernel_arrays, zs, thread_chunks(B))
    return zs


def branch_at_junctions(pool: TrackPool, splits, dt: float):
    """MHT road branches: a road leaf whose track passes, in this time step, a point where
    another road that ran with its own parts from it (``roads.road_splits``) gets a sibling on
    that road, at the same distance from the split, with the same speed, covariance, score and
    report history (a junction, where the target may take either road). In place; counts the
    branches dropped for want of a free slot in ``pool.dropped``."""
    Ps, Pm, active = pool.Ps, pool.Pm, pool.active
    B = active.shape[0]
    bb, pp = np.nonzero(active[:, Ps:])
    if not bb.size:
        return
    fl = bb * Pm + pp
    s0, v = pool.xc[fl, 0], pool.xc[fl, 1]
    w = pool.road_key[bb, Ps + pp]
    item, ev = splits.crossed(w, s0, s0 + np.maximum(v, 0.0) * dt)
    if not item.size:
        return
    bi = bb[item]
    free = ~active[:, Ps:]
    slot = allocate(free, bi, np.ones(item.size, bool))
    ok = slot >= 0
    pool.dropped += np.bincount(bi[~ok], minlength=B)
    item, ev, bi, slot = item[ok], ev[ok], bi[ok], slot[ok]
    src, dst = fl[item], bi * Pm + slot
    shift = splits.other_s_m[ev] - splits.s_m[ev]  # arc length on the other road minus on this one
    for a in (pool.xr, pool.Pr, pool.mu, pool.xc, pool.Pc, pool.row_c):
        a[dst] = a[src]
    pool.xr[dst, :, 0] += shift[:, None]
    pool.xc[dst, 0] += shift
    ps, pd_ = Ps + pp[item], Ps + slot
    active[bi, pd_] = True
    for a in (pool.family, pool.score, pool.report, pool.hist):
        a[bi, pd_] = a[bi, ps]
    pool.road_key[bi, pd_] = splits.other[ev]
