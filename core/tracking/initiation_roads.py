"""Initiation's road search: the roads each new report may start on, nearest first.

``nearest_roads`` (each road's bounding box, then its nearest sample, ``roads.nearest_sample1``)
and ``rank_roads`` (the Mahalanobis-nearest sample, ``roads.mahalanobis_nearest_blocks1``, the
gate across the road and the nearest roads first), for ``core.tracking.initiation``. A report of
the same location and gate covariance as an earlier one is that one's copy (``_copies``); the
others are searched report by report in chunks on numba's threads (``_near_in_chunks``,
``_rank_in_chunks``, each chunk ``_near_rows`` or ``_rank_rows`` with its own scratch arrays):
every report's search reads only its own row, so the same result, bit for bit, for any number of
chunks (tests/tracking/test_parallel.py), and the arithmetic and order of the NumPy code they
replaced (tests/tracking/test_initiation.py).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from core.geometry.roads import mahalanobis_nearest_blocks1, nearest_sample1


@njit(cache=True, error_model="numpy")
def _same(a, b):  # pragma: no cover - compiled
    """a and b are the same float, sign of zero included."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@njit(cache=True, error_model="numpy")
def nearest_roads(en, loc, Pgate, lam, gate1, roads, blocks, stride, out, n_chunks):  # pragma: no cover - compiled
    """The roads near each new report and each one's nearest sample in metres.

    en (n, 2) region-frame m, loc (n,) its location (``locate``), Pgate (n, 2, 2) m^2 the gate
    covariance and lam (n,) its largest eigenvalue (m^2); gate1 the chi-square gate across a
    road; the roads (``RoadSearch``: en (N, 2), offset, count (W,), bounding boxes box_lo,
    box_hi (W, 2) m) and their blocks (``RoadTable.block_arrays``), searched with stride. A road
    is near when the report lies within sqrt(gate1 lam) of its box. Outputs into out
    (``NearRoads``), (n, W): near, nearest (sample index within the road,
    ``roads.nearest_sample1``), dist (m). A report of the same location and gate covariance as
    an earlier one (the lanes that estimate nothing share both) is that one's copy: same (n,)
    its index (the rows are copied), else -1. The reports searched are split into n_chunks
    chunks run in parallel (``_near_in_chunks``; each report's search is its own: the same
    result for any n_chunks).
    """
    near, nearest, dist, same = out
    _copies(loc, Pgate, lam, same)
    _near_in_chunks(en, lam, gate1, roads, blocks, stride, same, near, nearest, dist, n_chunks)
    for i in range(en.shape[0]):
        f = same[i]
        if f >= 0:
            for w in range(near.shape[1]):
                near[i, w], nearest[i, w], dist[i, w] = near[f, w], nearest[f, w], dist[f, w]


@njit(cache=True, error_model="numpy")
def _copies(loc, Pgate, lam, same):  # pragma: no cover - compiled
    """same (n,): the first report of the same location (loc) whose lam and Pgate are the same
    floats, else -1 (the report is searched)."""
    n = loc.shape[0]
    n_loc = 0
    for i in range(n):
        n_loc = max(n_loc, loc[i] + 1)
    first = np.full(n_loc, -1, np.int64)  # per location, the first report searched
    for i in range(n):
        same[i] = -1
        f = first[loc[i]]
        if f >= 0 and _same(lam[i], lam[f]) and _same(Pgate[i, 0, 0], Pgate[f, 0, 0]) \
                and _same(Pgate[i, 0, 1], Pgate[f, 0, 1]) and _same(Pgate[i, 1, 0], Pgate[f, 1, 0]) \
                and _same(Pgate[i, 1, 1], Pgate[f, 1, 1]):
            same[i] = f
        elif f < 0:
            first[loc[i]] = i


@njit(cache=True, error_model="numpy", parallel=True)
def _near_in_chunks(en, lam, gate1, roads, blocks, stride, same, near, nearest, dist,
                    n_chunks):  # pragma: no cover - compiled
    """``_near_rows`` of the n reports in n_chunks chunks run in parallel (``numba.prange``)."""
    n = en.shape[0]
    c_n = max(1, min(n, n_chunks))
    for c in prange(c_n):
        _near_rows(c * n // c_n, (c + 1) * n // c_n, en, lam, gate1, roads, blocks, stride, same, near, nearest, dist)


@njit(cache=True, error_model="numpy")
def _near_rows(i0, i1, en, lam, gate1, roads, blocks, stride, same, near, nearest, dist):  # pragma: no cover
    """``nearest_roads``' search of reports i0..i1-1 that are not copies (same < 0), with its own
    scratch arrays."""
    road_en, offset, count, box_lo, box_hi = roads.en, roads.offset, roads.count, roads.box_lo, roads.box_hi
    block_off, centre, reach, super_off, super_centre, super_reach = blocks
    W = offset.shape[0]
    nbmax = 1
    nsmax = 1
    for w in range(W):
        nbmax = max(nbmax, block_off[w + 1] - block_off[w])
        nsmax = max(nsmax, super_off[w + 1] - super_off[w])
    dsc2 = np.empty(nsmax)
    dc2 = np.empty(nbmax)
    cand = np.empty(nbmax, np.int64)
    for i in range(i0, i1):
        if same[i] >= 0:
            continue
        e0, e1 = en[i, 0], en[i, 1]
        rch = math.sqrt(gate1 * lam[i])
        for w in range(W):
            near[i, w] = (e0 > box_lo[w, 0] - rch) and (e1 > box_lo[w, 1] - rch) \
                and (e0 < box_hi[w, 0] + rch) and (e1 < box_hi[w, 1] + rch)
            nearest[i, w] = -1
            dist[i, w] = np.inf
            if not near[i, w]:
                continue
            lo, hi = offset[w], offset[w] + count[w]
            j, d = nearest_sample1(road_en[lo:hi], centre[block_off[w]:block_off[w + 1]],
                                   reach[block_off[w]:block_off[w + 1]], super_centre[super_off[w]:super_off[w + 1]],
                                   super_reach[super_off[w]:super_off[w + 1]], stride, e0, e1, dsc2, dc2, cand)
            nearest[i, w] = j
            dist[i, w] = d


@njit(cache=True, error_model="numpy")
def _quad(t0, t1, P, pairwise):  # pragma: no cover - compiled
    """t' P t as NumPy's einsum("ni,nij,nj->n") sums it: the terms (t_i P_ij) t_j in the order
    (0, 0), (0, 1), (1, 0), (1, 1), one after the other, or in pairs when the batch is a
    single row (einsum's loop for a length-1 batch)."""
    a = (t0 * P[0, 0]) * t0
    b = (t0 * P[0, 1]) * t1
    c = (t1 * P[1, 0]) * t0
    d = (t1 * P[1, 1]) * t1
    if pairwise:
        return (a + b) + (c + d)
    return ((a + b) + c) + d


@njit(cache=True, error_model="numpy")
def rank_roads(new, mht, gates, roads, blocks, stride, near_roads, out, n_chunks):  # pragma: no cover - compiled
    """Each new report's road candidates, nearest first (after ``nearest_roads``).

    new the reports (``initiation.NewReports``: en_m (n, 2) m, Pgate (n, 2, 2) m^2, Pinv (n, 2, 2)
    their inverses and lam (n,) as ``nearest_roads``, is_st (n,) static candidates); mht: else gnn (one leaf: a static
    candidate starts no road leaf); gates (``RoadGates``: gate1, chi2_999, max_search_m); roads,
    blocks, stride as ``nearest_roads`` (of ``RoadSearch``: en, tangent_en, offset, count,
    ds_m); near_roads (``NearRoads``: near, nearest, dist (n, W), same (n,)) from
    ``nearest_roads`` (a copy takes its original's distances). On each near road the nearest
    sample is the Mahalanobis-nearest (``roads.mahalanobis_nearest_blocks1``) where the metric
    one lies within the 99.9 % radius (``RoadTable.nearest_samples``); the road is a candidate
    when the report's offset across it, squared over its variance across, is within gate1.
    Outputs into out (``RoadCandidates``), (n, C): order (the roads by that distance, ties to
    the lower index, as a stable argsort), ok, s_m (arc length m of the nearest sample, 0 where
    not ok); want (n,). The reports that are not copies are ranked in n_chunks chunks run in
    parallel (``_rank_in_chunks``; each report's own: the same result for any n_chunks), then the
    copies.
    """
    near, same, is_st = near_roads.near, near_roads.same, new.is_st
    n, W = new.en_m.shape[0], roads.offset.shape[0]
    n_near = np.zeros(W, np.int64)  # reports near each road: the NumPy code's batch per road
    for i in range(n):
        for w in range(W):
            if near[i, w]:
                n_near[w] += 1
    d2_all = np.empty((n, W))
    s_all = np.zeros((n, W))
    _rank_in_chunks(new, mht, gates, roads, blocks, stride, near_roads, (n_near, d2_all, s_all), out, n_chunks)
    idx = np.empty(W, np.int64)
    for i in range(n):
        f = same[i]
        if f >= 0:
            for w in range(W):
                d2_all[i, w], s_all[i, w] = d2_all[f, w], s_all[f, w]
            _candidates(i, d2_all[i], s_all[i], is_st, mht, idx, out)


@njit(cache=True, error_model="numpy", parallel=True)
def _rank_in_chunks(new, mht, gates, roads, blocks, stride, near_roads, work, out,
                    n_chunks):  # pragma: no cover - compiled
    """``_rank_rows`` of the n reports in n_chunks chunks run in parallel (``numba.prange``)."""
    n = new.en_m.shape[0]
    c_n = max(1, min(n, n_chunks))
    for c in prange(c_n):
        _rank_rows(c * n // c_n, (c + 1) * n // c_n, new, mht, gates, roads, blocks, stride, near_roads, work, out)


@njit(cache=True, error_model="numpy")
def _rank_rows(i0, i1, new, mht, gates, roads, blocks, stride, near_roads, work, out):  # pragma: no cover - compiled
    """``rank_roads`` of reports i0..i1-1 that are not copies (same < 0): each near road's
    squared offset across it over its variance (work = (n_near (W,) the reports near each road,
    d2_all (n, W) out, inf where not a candidate, s_all (n, W) out, the nearest sample's arc
    length)), then the candidates (``_candidates``)."""
    en, Pgate, Pinv, lam, is_st = new.en_m, new.Pgate, new.Pinv, new.lam, new.is_st
    n_near, d2_all, s_all = work
    gate1, chi2_999, max_search_m = gates
    road_en, tangent_en, offset, count, ds_m = roads.en, roads.tangent_en, roads.offset, roads.count, roads.ds_m
    block_off, centre, reach, super_off, super_centre, super_reach = blocks
    near, nearest, dist, same = near_roads
    W = offset.shape[0]
    idx = np.empty(W, np.int64)
    for i in range(i0, i1):
        if same[i] >= 0:
            continue
        d2w, sw = d2_all[i], s_all[i]
        e0, e1 = en[i, 0], en[i, 1]
        radius = math.sqrt(chi2_999 * lam[i])
        if radius > max_search_m:
            radius = max_search_m
        for w in range(W):
            d2w[w] = np.inf
            sw[w] = 0.0
            if not near[i, w]:
                continue
            lo, hi = offset[w], offset[w] + count[w]
            j = nearest[i, w]
            if dist[i, w] <= radius:
                j = mahalanobis_nearest_blocks1(road_en[lo:hi], centre[block_off[w]:block_off[w + 1]],
                                                reach[block_off[w]:block_off[w + 1]],
                                                super_centre[super_off[w]:super_off[w + 1]],
                                                super_reach[super_off[w]:super_off[w + 1]], e0, e1, Pinv[i],
                                                j, radius, stride)
            n0, n1 = -tangent_en[lo + j, 1], tangent_en[lo + j, 0]
            off = (e0 - road_en[lo + j, 0]) * n0 + (e1 - road_en[lo + j, 1]) * n1
            d2 = off * off / _quad(n0, n1, Pgate[i], n_near[w] == 1)
            if d2 <= gate1:
                d2w[w] = d2
                sw[w] = j * ds_m
        _candidates(i, d2w, sw, is_st, mht, idx, out)


@njit(cache=True, error_model="numpy")
def _candidates(i, d2w, sw, is_st, mht, idx, out):  # pragma: no cover - compiled
    """Report i's candidates into out (``RoadCandidates``) from its roads' d2w, sw (W,): the
    roads by d2w (a stable insertion sort: ties to the lower index), ok where finite (and, for
    gnn, the report is no static candidate), s_m, want."""
    order, ok, s_m, want = out
    W, C = d2w.shape[0], order.shape[1]
    for w in range(W):
        q = w
        while q > 0 and d2w[idx[q - 1]] > d2w[w]:
            idx[q] = idx[q - 1]
            q -= 1
        idx[q] = w
    any_ok = False
    for c in range(C):
        w = idx[c]
        order[i, c] = w
        ok[i, c] = d2w[w] < np.inf and (mht or not is_st[i])
        s_m[i, c] = sw[w] if ok[i, c] else 0.0
        any_ok = any_ok or ok[i, c]
    want[i] = is_st[i] or any_ok
