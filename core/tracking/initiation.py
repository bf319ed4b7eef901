"""Initiation: a report that no kept branch took starts a tentative family.

It is located on the ground (bias-corrected with the lane's estimate,
``measurement.ground_from_measurement``). It is a static-mover candidate when its range-rate
matches the ground's there (within 2 sigma for gnn, 3 for mht); it is a road candidate on each
road whose nearest point lies within the gate across the road. gnn starts one leaf (static
when a candidate, else the nearest road); mht starts a leaf for the static candidate and for up
to ``init_road_candidates`` roads, nearest first. A road leaf's initial speed is the
range-rate excess over the ground's divided by the line of sight's share of the road direction.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from core.estimation.results import TENTATIVE
from core.models.bias_dynamics import N_BIAS
from core.models.measurement import ground_from_measurement, horizontal_covariance_from_measurement, measure
from core.tracking.gating import Pb_gate
from core.tracking.pool import allocate


class NewReports(NamedTuple):
    """The reports that start tracks: problem nb (n,), report nj (n,), z (n, 3), ground
    location as a mover en_m and as a static mover en_s (n, 2), initial covariance Pen0 and
    gate covariance Pgate (n, 2, 2), static candidate is_st (n,)."""

    nb: np.ndarray
    nj: np.ndarray
    z: np.ndarray
    en_m: np.ndarray
    en_s: np.ndarray
    Pen0: np.ndarray
    Pgate: np.ndarray
    is_st: np.ndarray


def initiate(pool, cfg, lanes, lane_of, table, frame, dwell, reports, used_rep, b_use, Pb_use, rep_track_k, rid):
    """Start a tentative family from every report that no kept branch took (in place on the
    pool; rep_track_k (B, J) gets the new tracks' numbers)."""
    nb_, nj_ = np.nonzero(reports.z_ok & ~used_rep)
    if not nb_.size:
        return
    new = locate_new_reports(cfg, lanes, lane_of, frame, dwell, reports.z, nb_, nj_, b_use, Pb_use)
    order, ok_road, cand_s = road_candidates(cfg, table, new)
    want = new.is_st | ok_road.any(axis=1)
    g, bf, ff = start_families(pool, new, want, dwell.k)
    if not g.size:
        return
    s0 = np.log(cfg.pd * cfg.new_target_density_per_km2 / cfg.fa_density)  # ln(Pd beta_NT / beta_FA)
    rep_track_k[bf, nj_[g]] = pool.f_uid[bf, ff]
    start_static_leaves(pool, new, g, bf, ff, s0, rid)
    start_road_leaves(pool, cfg, table, dwell, new, g, bf, ff, s0, rid, order, ok_road, cand_s)


def locate_new_reports(cfg, lanes, lane_of, frame, dwell, z, nb_, nj_, b_use, Pb_use) -> NewReports:
    """Ground locations, covariances and the static-candidate test of the new reports."""
    Xs, Rs, Vs = dwell.X_s, dwell.R_s, dwell.V_s
    zn = z[nb_, nj_]
    bias_n = b_use[nb_]
    # static candidates are located without the bias estimate unless they feed back:
    # those reports are located twice, in one call
    corr = lanes.estimates[lane_of[nb_]] & (not cfg.feedback)
    n_corr = int(corr.sum())
    en_both = ground_from_measurement(np.concatenate([zn, zn[corr]]),
                                      np.concatenate([bias_n, np.zeros((n_corr, N_BIAS))]), Xs, Rs, frame)
    en_m = en_both[:nb_.size]
    en_s = en_m
    if n_corr:
        en_s = en_m.copy()
        en_s[corr] = en_both[nb_.size:]
    R_eff = np.where(lanes.inflate[lane_of[nb_]][:, None, None], cfg.R_gate, cfg.R_meas)
    Pen0 = horizontal_covariance_from_measurement(zn, R_eff, Xs, Rs, frame)
    Pgate = horizontal_covariance_from_measurement(zn, cfg.R_gate, Xs, Rs, frame) + Pb_gate(Pb_use[nb_], zn)
    # static candidate: the range-rate of the ground there
    X0, _ = frame.ground(en_s)
    rr0 = measure(X0, np.zeros_like(X0), Xs, Rs, Vs, np.zeros((1, N_BIAS)))[..., 2]
    is_st = np.abs(zn[:, 2] - rr0) <= cfg.init_static_k * cfg.range_rate_sigma_mps
    return NewReports(nb_, nj_, zn, en_m, en_s, Pen0, Pgate, is_st)


def road_candidates(cfg, table, new: NewReports):
    """The roads a new report may start on: the nearest point of every road within the gate
    across it, nearest first. Returns (order (n, c) road indices, ok_road (n, c) bool,
    cand_s (n, W) arc length of the nearest point)."""
    en_m, Pgate = new.en_m, new.Pgate
    n, W = en_m.shape[0], table.count.size
    cand_d2 = np.full((n, W), np.inf)
    cand_s = np.zeros((n, W))
    reach = np.sqrt(cfg.gate1 * np.linalg.eigvalsh(Pgate)[:, -1])
    near_all = np.all((en_m[:, None] > cfg.box_lo - reach[:, None, None])
                      & (en_m[:, None] < cfg.box_hi + reach[:, None, None]), axis=2)  # (n, W)
    for w in np.flatnonzero(near_all.any(axis=0)):  # the roads near a new report (vectorised over reports)
        lo = table.offset[w]
        idx = np.flatnonzero(near_all[:, w])
        i = table.nearest_samples(w, en_m[idx], Pgate[idx])  # Mahalanobis-nearest (RoadTable.project)
        tan = table.tangent_en[lo + i]
        nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
        off = np.einsum("ni,ni->n", en_m[idx] - table.en[lo + i], nrm)
        var = np.einsum("ni,nij,nj->n", nrm, Pgate[idx], nrm)
        d2 = off**2 / var
        ok = d2 <= cfg.gate1
        cand_d2[idx[ok], w] = d2[ok]
        cand_s[idx[ok], w] = i[ok] * table.ds_m
    order = np.argsort(cand_d2, axis=1, kind="stable")[:, :cfg.n_roads_init]  # ties: the lower road index
    ok_road = np.take_along_axis(cand_d2, order, axis=1) < np.inf
    if not cfg.mht:  # gnn: one leaf: static when a candidate, else the nearest road
        ok_road &= ~new.is_st[:, None]
    return order, ok_road, cand_s


def start_families(pool, new: NewReports, want, k: int):
    """A free family slot for every wanted new report (counted in ``pool.dropped`` when none
    is free). Returns (g the new reports that got one, their problems bf and families ff)."""
    B = pool.n_problems
    nb_ = new.nb
    fslot = allocate(~pool.f_active, nb_, want)
    got = fslot >= 0
    pool.dropped += np.bincount(nb_[want & ~got], minlength=B)
    g = np.flatnonzero(got)
    if not g.size:
        return g, g, g
    bf, ff = nb_[g], fslot[g]
    pool.f_active[bf, ff] = True
    pool.f_uid[bf, ff] = pool.next_uid[bf] + np.arange(g.size) - np.searchsorted(bf, bf)  # per problem, in order
    np.add.at(pool.next_uid, bf, 1)
    pool.f_status[bf, ff] = TENTATIVE
    pool.f_bits[bf, ff] = 1
    pool.f_chances[bf, ff] = 1
    pool.f_misses[bf, ff] = 0
    pool.f_best[bf, ff] = -1
    pool.f_amb[bf, ff] = True
    pool.f_sv[bf, ff] = -1
    pool.f_rn[bf, ff] = 0
    pool.f_born[bf, ff] = k
    return g, bf, ff


def start_static_leaves(pool, new: NewReports, g, bf, ff, s0, rid: int):
    """A static leaf for every new family whose report is a static candidate."""
    Ps = pool.Ps
    sl = allocate(~pool.active[:, :Ps], bf, new.is_st[g])
    gs = np.flatnonzero(sl >= 0)
    if not gs.size:
        return
    b2, p2, n2 = bf[gs], sl[gs], g[gs]
    pool.start_leaf(b2, p2, ff[gs], s0, new.nj[n2] + rid, new.nj[n2], -1)
    fl = b2 * Ps + p2
    pool.xs[fl] = new.en_s[n2]
    pool.Pcs[fl] = new.Pen0[n2]
    pool.zp_s[fl] = new.z[n2]
    pool.f_best[b2, ff[gs]] = p2


def start_road_leaves(pool, cfg, table, dwell, new: NewReports, g, bf, ff, s0, rid, order, ok_road, cand_s):
    """Road leaves for the new families, nearest road first (up to ``init_road_candidates``)."""
    Ps, Pm = pool.Ps, pool.Pm
    Xs, Rs, Vs = dwell.X_s, dwell.R_s, dwell.V_s
    zero_b = np.zeros((1, N_BIAS))
    for c in range(order.shape[1]):
        sl = allocate(~pool.active[:, Ps:], bf, ok_road[g, c])
        gr = np.flatnonzero(sl >= 0)
        if not gr.size:
            continue
        b2, p2, n2 = bf[gr], sl[gr] + Ps, g[gr]
        w2 = order[n2, c]
        pool.start_leaf(b2, p2, ff[gr], s0, new.nj[n2] + rid, new.nj[n2], w2)
        fl = b2 * Pm + p2 - Ps
        s_0 = cand_s[n2, w2]
        Xr, dXr, d2Xr, e0, tan0 = table.evaluate(w2, s_0)
        zr0 = measure(Xr, np.zeros_like(Xr), Xs, Rs, Vs, zero_b)[..., 2]
        gain = measure(Xr, dXr / np.linalg.norm(dXr, axis=1, keepdims=True), Xs, Rs, Vs, zero_b)[..., 2] - zr0
        fast = np.abs(gain) > 0.2
        v0 = np.where(fast, (new.z[n2, 2] - zr0) / np.where(fast, gain, 1.0), 0.0)
        sv = np.where(fast, np.minimum(cfg.range_rate_sigma_mps / np.maximum(np.abs(gain), 1e-3),
                                       cfg.initial_speed_sigma_mps), cfg.initial_speed_sigma_mps)
        var_s = np.einsum("ni,nij,nj->n", tan0, new.Pen0[n2], tan0)
        xi = np.stack([s_0, v0], axis=-1)
        Pi0 = np.zeros((gr.size, 2, 2))
        Pi0[:, 0, 0] = var_s
        Pi0[:, 1, 1] = sv**2
        pool.xr[fl] = xi[:, None]
        pool.Pr[fl] = Pi0[:, None]
        pool.mu[fl] = 0.5
        pool.xc[fl] = xi
        pool.Pc[fl] = Pi0
        pool.row_c[fl] = np.concatenate([Xr, dXr, d2Xr, e0, tan0], axis=-1)
        nobest = pool.f_best[b2, ff[gr]] < 0
        pool.f_best[b2[nobest], ff[gr][nobest]] = p2[nobest]
