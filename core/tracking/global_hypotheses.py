"""The MHT's global hypotheses (``hypotheses.select_global``'s compiled step): the families
that share a report in the N-scan window form clusters; a small cluster's k best global
hypotheses come from a branch and bound over its joint choices (``_enumerate_best``), a large
one's from Murty's k-best assignment on the dwell's reports (``_murty``); then pruning, the
leaves-per-family cap and N-scan. ``mht_select`` runs it per problem, in phases
(``_clusters``, ``_select_clusters``, ``_select_murty``, ``_keep_and_nscan``,
``_repair_conflicts``) over scratch arrays allocated once per call (``ClusterScratch``,
``ExactScratch``). See ``core.tracking.tracker`` for the rules.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from core.tracking.assignment import _hungarian

BIG = 1e12  # "forbidden" in the finite-cost assignment problems
MAX_ENUMERATED = 20000.0
"""A cluster with at most this many joint choices is solved exactly (else Murty on the dwell)."""


class ClusterScratch(NamedTuple):
    """``_mht_select_problems``' per-problem working arrays (F families, P slots, L the most
    leaves of a family): union-find uf (F,), the cluster's rows (F,), each family's best leaf
    best_any (F,), its leaves nl (F,) and slots_of (F, L), the roots' member lists mem_head,
    mem_tail, mem_next, n_members (F,), the leaves kept keep (P,), the families solved exactly
    exact_done (F,), the first family of each report id in the window first (nwin, stride), the
    ids taken in the repair used (nwin, stride), and fs (F,) the repair's sort key."""

    uf: np.ndarray
    rows: np.ndarray
    best_any: np.ndarray
    nl: np.ndarray
    slots_of: np.ndarray
    mem_head: np.ndarray
    mem_tail: np.ndarray
    mem_next: np.ndarray
    n_members: np.ndarray
    keep: np.ndarray
    exact_done: np.ndarray
    first: np.ndarray
    used: np.ndarray
    fs: np.ndarray


class ExactScratch(NamedTuple):
    """An exact cluster's working arrays: per row and option the slot opts, score osc, report ids
    ids (F, L, N) and their count nid (F, L); options per row nopt (F,); the row sort's key,
    order and copies t_* (L, ...); the k best hypotheses oc (k, F), ot (k,); the ids' use counts
    usedc (nwin, stride); ``_enumerate_best``'s bound scratch (suffix (F + 1,), choice (F,),
    applied (F,))."""

    opts: np.ndarray
    osc: np.ndarray
    ids: np.ndarray
    nid: np.ndarray
    nopt: np.ndarray
    key: np.ndarray
    order: np.ndarray
    t_opts: np.ndarray
    t_osc: np.ndarray
    t_ids: np.ndarray
    t_nid: np.ndarray
    oc: np.ndarray
    ot: np.ndarray
    usedc: np.ndarray
    bound: tuple


@njit(cache=True, error_model="numpy")
def _order_desc(s, n, key, out):  # pragma: no cover - compiled
    """out[:n] = np.argsort(-s[:n]) as numba computes it (its quicksort: a stable insertion sort
    for n <= 15, NaN last), without allocating for the short rows a leaf or family has."""
    if n > 15:
        out[:n] = np.argsort(-s[:n])
        return
    for i in range(n):
        key[i] = -s[i]
        out[i] = i
    for i in range(1, n):
        k = out[i]
        v = key[k]
        j = i
        while j > 0:
            w = key[out[j - 1]]
            if not (v < w or (math.isnan(w) and not math.isnan(v))):
                break
            out[j] = out[j - 1]
            j -= 1
        out[j] = k


@njit(cache=True, error_model="numpy")
def _murty(a, k, out_cols, out_tot):  # pragma: no cover - compiled
    """Murty's k best assignments of the n rows of a (n, m), n <= m, finite costs (BIG forbids).

    Fills out_cols (k, n), out_tot (k,), best first; returns how many were found. The rows'
    "none" options are private columns of a, so every row takes a column.
    """
    n, m = a.shape
    maxq = k * n + 2
    Q = np.empty((maxq, n, m))
    Qt = np.empty(maxq)
    Qc = np.empty((maxq, n), np.int64)
    cols = np.empty(n, np.int64)
    _hungarian(a, n, m, cols)
    tot = 0.0
    for i in range(n):
        tot += a[i, cols[i]]
    if tot >= BIG / 2:
        return 0
    Q[0] = a
    Qt[0] = tot
    Qc[0] = cols
    nq = 1
    found = 0
    while nq > 0 and found < k:
        ib = 0
        for q in range(1, nq):
            if Qt[q] < Qt[ib]:
                ib = q
        prob = Q[ib].copy()
        t = Qt[ib]
        c = Qc[ib].copy()
        nq -= 1
        if ib != nq:
            Q[ib] = Q[nq]
            Qt[ib] = Qt[nq]
            Qc[ib] = Qc[nq]
        out_cols[found] = c
        out_tot[found] = t
        found += 1
        if found == k:
            break
        fixed = prob.copy()
        for i in range(n):
            part = fixed.copy()
            part[i, c[i]] = BIG
            _hungarian(part, n, m, cols)
            tot = 0.0
            for r in range(n):
                tot += part[r, cols[r]]
            if tot < BIG / 2 and nq < maxq:
                Q[nq] = part
                Qt[nq] = tot
                Qc[nq] = cols
                nq += 1
            keep = fixed[i, c[i]]
            for q in range(m):
                fixed[i, q] = BIG
            for r in range(n):
                fixed[r, c[i]] = BIG
            fixed[i, c[i]] = keep
    return found


@njit(cache=True, error_model="numpy")
def _window_slot(r, rid, stride):  # pragma: no cover - compiled
    """(dwells ago, report index) of a report id."""
    return rid // stride - r // stride, r % stride


@njit(cache=True, error_model="numpy")
def _enumerate_best(nopt, osc, ids, nid, k, rid, stride, usedc, out_choice, out_cost,
                    bound):  # pragma: no cover - compiled
    """The k best joint choices of a cluster by depth-first branch and bound.

    Row i < n = nopt.size (a family) picks option o < nopt[i] (score osc[i, o], report ids
    ids[i, o, :nid[i, o]]) or "none" (o = nopt[i], score 0); no report id may be used twice.
    Fills out_choice (k, >= n), out_cost (k,) = minus the total score, best first; returns the
    count. usedc (window, stride) zero on entry; bound = (suffix (>= n + 1), choice (>= n),
    applied (>= n)): scratch.
    """
    suffix, choice, applied = bound
    n = nopt.size
    suffix[n] = 0.0
    for i in range(n - 1, -1, -1):
        m = 0.0
        for o in range(nopt[i]):
            m = max(m, osc[i, o])
        suffix[i] = suffix[i + 1] + m
    for i in range(n):
        choice[i] = -1
        applied[i] = False
    found = 0
    cur = 0.0
    d = 0
    while d >= 0:
        if applied[d]:  # undo the previous option at this depth
            o = choice[d]
            if o < nopt[d]:
                cur -= osc[d, o]
                for a in range(nid[d, o]):
                    dk, j = _window_slot(ids[d, o, a], rid, stride)
                    usedc[dk, j] -= 1
            applied[d] = False
        choice[d] += 1
        if choice[d] > nopt[d]:
            choice[d] = -1
            d -= 1
            continue
        o = choice[d]
        sc = osc[d, o] if o < nopt[d] else 0.0
        if found == k and -(cur + sc + suffix[d + 1]) >= out_cost[found - 1]:
            continue  # cannot enter the k best
        if o < nopt[d]:
            ok = True
            for a in range(nid[d, o]):
                dk, j = _window_slot(ids[d, o, a], rid, stride)
                if usedc[dk, j] > 0:
                    ok = False
                    break
            if not ok:
                continue
            for a in range(nid[d, o]):
                dk, j = _window_slot(ids[d, o, a], rid, stride)
                usedc[dk, j] += 1
        cur += sc
        applied[d] = True
        if d == n - 1:
            c = -cur
            pos = found if found < k else k - 1
            if found < k or c < out_cost[k - 1]:
                while pos > 0 and out_cost[pos - 1] > c:
                    if pos < k:
                        out_cost[pos] = out_cost[pos - 1]
                        for i in range(n):
                            out_choice[pos, i] = out_choice[pos - 1, i]
                    pos -= 1
                out_cost[pos] = c
                for i in range(n):
                    out_choice[pos, i] = choice[i]
                found = min(found + 1, k)
        else:
            d += 1
            choice[d] = -1
            applied[d] = False
    return found


@njit(cache=True, error_model="numpy")
def _one_family_options(b, f, score, nl, slots_of, opts, osc, nopt, key, order, t_opts,
                        t_osc):  # pragma: no cover - compiled
    """Row 0 of an exact cluster of one family f (problem b): its leaves' slots opts[0, :m] and
    scores osc[0, :m], best first (``_order_desc``, as ``_select_clusters`` orders every row),
    nopt[0] = m; key, order, t_opts, t_osc scratch. A family alone needs no report ids: its one
    choice cannot share a report."""
    m = nl[f]
    nopt[0] = m
    for o in range(m):
        p = slots_of[f, o]
        opts[0, o] = p
        osc[0, o] = score[b, p]
    _order_desc(osc[0], m, key, order)
    for o in range(m):
        t_opts[o] = opts[0, order[o]]
        t_osc[o] = osc[0, order[o]]
    for o in range(m):
        opts[0, o] = t_opts[o]
        osc[0, o] = t_osc[o]


@njit(cache=True, error_model="numpy")
def _best_of_one(sc, m, k, out_choice, out_cost):  # pragma: no cover - compiled
    """``_enumerate_best`` of a cluster of one row: options o < m (scores sc[:m], best first), then
    "none" (o = m, score 0), with no report to share. The same steps as the branch and bound at
    its last depth, in the same order (its bound, its running total cur with each option added
    and taken off again, its insertion among the k best), so the same hypotheses and costs bit
    for bit, ties and non-finite scores included. Fills out_choice[:, 0], out_cost; returns the
    count."""
    found = 0
    cur = 0.0
    for o in range(m + 1):
        s = sc[o] if o < m else 0.0
        if found == k and -(cur + s + 0.0) >= out_cost[found - 1]:  # the bound (suffix 0 past the last row)
            continue
        cur += s
        c = -cur
        pos = found if found < k else k - 1
        if found < k or c < out_cost[k - 1]:
            while pos > 0 and out_cost[pos - 1] > c:
                if pos < k:
                    out_cost[pos] = out_cost[pos - 1]
                    out_choice[pos, 0] = out_choice[pos - 1, 0]
                pos -= 1
            out_cost[pos] = c
            out_choice[pos, 0] = o
            found = min(found + 1, k)
        if o < m:
            cur -= s
    return found


@njit(cache=True, error_model="numpy")
def _mht_select_problems(b0, b1, leaves, f_active, rule, window, f_best, f_amb):  # pragma: no cover - compiled
    """Global hypotheses, pruning and N-scan for every problem b0 <= b < b1 (in place on
    ``leaves.active``).

    leaves (``Leaves``: active, family, score, report, road_key (B, P), hist (B, P, N)) as
    :func:`mht_branch` left them; f_active (B, F); rule a ``SelectRule`` (k_best, prune_gap,
    amb_gap, max_leaves, max_enum); window a ``ReportWindow`` (rid: this dwell's first report id;
    rid_lo: the oldest id in the window; stride: ids per dwell). Families that share a report
    anywhere in the window form a cluster (``_clusters``). A cluster of at most ``max_enum``
    joint choices is solved exactly (``_select_clusters``): its ``k_best`` global hypotheses (each
    family one leaf or none, no report twice in the window; score = the sum of the chosen leaves'
    scores) by branch and bound. A larger cluster falls back to Murty's k-best assignment on this
    dwell's reports (``_select_murty``: rows families, columns reports plus a private "none"
    column per family, cost minus the best leaf score); then each family's best leaf stays, the
    leaves per family are capped and N-scan prunes (``_keep_and_nscan``), and Murty's clusters'
    earlier conflicts in the window are repaired in score order (``_repair_conflicts``). Outputs
    f_best (B, F): each family's leaf in the best global hypothesis (-1: none); f_amb (B, F): a
    hypothesis within amb_gap gives it another report or road (or none). See ``core.tracking.tracker``'s
    docstring, step 4.

    Each family's leaves are listed once per problem (``ClusterScratch.slots_of``, in slot order)
    and every cluster works in scratch arrays allocated once per call, F x (the most leaves of a
    family) wide.
    """
    active, family = leaves.active, leaves.family
    B, P = active.shape
    F = f_active.shape[1]
    N = leaves.hist.shape[2]
    rid, rid_lo, stride = window
    nwin = rid // stride - rid_lo // stride + 1
    nl = np.zeros(F, np.int64)
    L = 1  # the most leaves of one family (the scratch's width)
    for b in range(b0, b1):
        for f in range(F):
            nl[f] = 0
        for p in range(P):
            if active[b, p]:
                nl[family[b, p]] += 1
                L = max(L, nl[family[b, p]])
    cl = ClusterScratch(np.empty(F, np.int64), np.empty(F, np.int64), np.empty(F, np.int64), nl,
                        np.empty((F, L), np.int64), np.empty(F, np.int64), np.empty(F, np.int64), np.empty(F, np.int64),
                        np.zeros(F, np.int64), np.zeros(P, np.bool_), np.zeros(F, np.bool_),
                        np.full((nwin, stride), -1, np.int64), np.zeros((nwin, stride), np.bool_), np.empty(F))
    # the exact clusters' scratch (rows x options), the per-row sort and the hypotheses
    ex = ExactScratch(np.empty((F, L), np.int64), np.empty((F, L)), np.empty((F, L, N), np.int64),
                      np.empty((F, L), np.int64), np.empty(F, np.int64), np.empty(L), np.empty(L, np.int64),
                      np.empty(L, np.int64), np.empty(L), np.empty((L, N), np.int64), np.empty(L, np.int64),
                      np.empty((rule.k_best, F), np.int64), np.empty(rule.k_best), np.zeros((nwin, stride), np.int64),
                      (np.empty(F + 1), np.empty(F, np.int64), np.empty(F, np.bool_)))
    for b in range(b0, b1):
        _clusters(b, leaves, window, cl, f_best, f_amb)
        _select_clusters(b, leaves, rule, window, cl, ex, f_best, f_amb)
        _keep_and_nscan(b, leaves, rule.max_leaves, cl, f_best)
        _repair_conflicts(b, leaves, window, cl, f_best, f_amb)
        keep = cl.keep
        for p in range(P):
            active[b, p] = active[b, p] and keep[p]


@njit(cache=True, error_model="numpy")
def _clusters(b, leaves, window, cl, f_best, f_amb):  # pragma: no cover - compiled
    """``_mht_select_problems``' first phase on problem b: f_best, f_amb reset, each family's
    active slots listed (cl.slots_of, cl.nl) with its best-scoring one (cl.best_any, -1: no
    leaf), and the families that share a report id in the window joined (union-find cl.uf, each
    family pointing at its cluster's root, the lowest family) with each root's member list
    (cl.mem_head, mem_tail, mem_next, n_members, in ascending family order)."""
    active, family, score, hist = leaves.active, leaves.family, leaves.score, leaves.hist
    rid, rid_lo, stride = window
    uf, best_any, nl, slots_of = cl.uf, cl.best_any, cl.nl, cl.slots_of
    mem_head, mem_tail, mem_next, n_members, first = cl.mem_head, cl.mem_tail, cl.mem_next, cl.n_members, cl.first
    exact_done, keep = cl.exact_done, cl.keep
    P, N = hist.shape[1], hist.shape[2]
    F = uf.shape[0]
    first[:, :] = -1
    for f in range(F):
        uf[f] = f
        f_best[b, f] = -1
        f_amb[b, f] = False
        best_any[f] = -1
        nl[f] = 0
        n_members[f] = 0
        exact_done[f] = False
    for p in range(P):
        keep[p] = False
        if not active[b, p]:
            continue
        f = family[b, p]
        slots_of[f, nl[f]] = p
        nl[f] += 1
        if best_any[f] < 0 or score[b, p] > score[b, best_any[f]]:
            best_any[f] = p
        for a in range(N):
            r = hist[b, p, a]
            if r < rid_lo:
                continue
            dk, j = _window_slot(r, rid, stride)
            g = first[dk, j]
            if g < 0:
                first[dk, j] = f
            else:  # union the two families' clusters
                r1 = g
                while uf[r1] != r1:
                    r1 = uf[r1]
                r2 = f
                while uf[r2] != r2:
                    r2 = uf[r2]
                if r1 != r2:
                    uf[max(r1, r2)] = min(r1, r2)
    for f in range(F):
        r1 = f
        while uf[r1] != r1:
            r1 = uf[r1]
        uf[f] = r1
        if best_any[f] >= 0:
            mem_next[f] = -1
            if n_members[r1] == 0:
                mem_head[r1] = f
            else:
                mem_next[mem_tail[r1]] = f
            mem_tail[r1] = f
            n_members[r1] += 1


@njit(cache=True, error_model="numpy")
def _select_clusters(b, leaves, rule, window, cl, ex, f_best, f_amb):  # pragma: no cover - compiled
    """Every cluster of problem b (its root's members into cl.rows): one of at most max_enum
    joint choices exactly, its k_best global hypotheses (``_enumerate_best`` on each row's
    options, best first: slot opts, score osc, report ids in the window ids, nid); the leaves of
    those within prune_gap of the best are kept (cl.keep), the best's are f_best, and a family
    whose choice differs in report or road (or none) in a hypothesis within amb_gap is
    ambiguous (f_amb); a larger one by ``_select_murty``. A cluster of one family (nearly every
    cluster without clutter) skips the report ids and the bound's scratch: ``_best_of_one`` takes
    the branch and bound's steps for one row (the same hypotheses bit for bit). One call per
    problem, the clusters' loop inside it (a call per cluster, with the scratch bundles, ran slower)."""
    score, report, hist, road_key = leaves.score, leaves.report, leaves.hist, leaves.road_key
    rid, rid_lo, stride = window
    N = hist.shape[2]
    k_best, prune_gap, amb_gap, max_enum = rule.k_best, rule.prune_gap, rule.amb_gap, rule.max_enum
    uf, rows, best_any, nl, slots_of, mem_head, mem_next, n_members, keep, exact_done = (
        cl.uf, cl.rows, cl.best_any, cl.nl, cl.slots_of, cl.mem_head, cl.mem_next, cl.n_members, cl.keep,
        cl.exact_done)
    opts, osc, ids, nid, nopt, key, order = ex.opts, ex.osc, ex.ids, ex.nid, ex.nopt, ex.key, ex.order
    t_opts, t_osc, t_ids, t_nid, oc, ot, usedc, bound = (ex.t_opts, ex.t_osc, ex.t_ids, ex.t_nid, ex.oc, ex.ot,
                                                         ex.usedc, ex.bound)
    for root in range(uf.shape[0]):
        if best_any[root] < 0 or uf[root] != root:
            continue
        n = n_members[root]
        combos = 1.0
        f = mem_head[root]
        for i in range(n):
            rows[i] = f
            combos *= nl[f] + 1
            f = mem_next[f]
        if not combos <= max_enum:
            _select_murty(b, root, n, leaves, rule, cl, f_best, f_amb)
            continue
        if n == 1:  # a family alone (most clusters): its options best first, then none
            _one_family_options(b, rows[0], score, nl, slots_of, opts, osc, nopt, key, order, t_opts, t_osc)
            nh = _best_of_one(osc[0], nopt[0], k_best, oc, ot)
        else:  # exact: enumerate the cluster's joint choices
            for i in range(n):
                f = rows[i]
                nopt[i] = nl[f]
                for o in range(nl[f]):
                    p = slots_of[f, o]
                    opts[i, o] = p
                    osc[i, o] = score[b, p]
                    c = 0
                    for a in range(N):
                        r = hist[b, p, a]
                        if r >= rid_lo:
                            ids[i, o, c] = r
                            c += 1
                    nid[i, o] = c
                m = nopt[i]  # best options first, for the bound
                _order_desc(osc[i], m, key, order)
                for o in range(m):
                    t_opts[o] = opts[i, order[o]]
                    t_osc[o] = osc[i, order[o]]
                    t_nid[o] = nid[i, order[o]]
                    for a in range(N):
                        t_ids[o, a] = ids[i, order[o], a]
                for o in range(m):
                    opts[i, o] = t_opts[o]
                    osc[i, o] = t_osc[o]
                    nid[i, o] = t_nid[o]
                    for a in range(N):
                        ids[i, o, a] = t_ids[o, a]
            usedc[:, :] = 0
            nh = _enumerate_best(nopt[:n], osc, ids, nid, k_best, rid, stride, usedc, oc, ot, bound)
        for h in range(nh):
            if ot[h] > ot[0] + prune_gap:
                break
            for i in range(n):
                o = oc[h, i]
                p = opts[i, o] if o < nopt[i] else -1
                if p >= 0:
                    keep[p] = True
                if h == 0:
                    f_best[b, rows[i]] = p
                elif ot[h] <= ot[0] + amb_gap:
                    p0 = f_best[b, rows[i]]
                    if (p < 0) != (p0 < 0) or p >= 0 and (report[b, p] != report[b, p0]
                                                         or road_key[b, p] != road_key[b, p0]):
                        f_amb[b, rows[i]] = True
        for i in range(n):
            exact_done[rows[i]] = True


@njit(cache=True, error_model="numpy")
def _select_murty(b, root, n, leaves, rule, cl, f_best, f_amb):  # pragma: no cover - compiled
    """A large cluster of problem b (root, rows i < n the families cl.rows[:n]): Murty's k-best
    assignment on this dwell's reports (``_murty``: rows families, columns the reports the
    cluster's leaves took plus a private "none" column per family, cost minus the best leaf
    score of each cell); keep, f_best and f_amb as ``_select_clusters`` (ambiguous: another
    column)."""
    active, family, score, report = leaves.active, leaves.family, leaves.score, leaves.report
    uf, rows, keep = cl.uf, cl.rows, cl.keep
    P = active.shape[1]
    cnt = 0
    tmp = np.empty(P, np.int64)
    for p in range(P):
        if active[b, p] and report[b, p] >= 0 and uf[family[b, p]] == root:
            j = report[b, p]
            seen = False
            for q in range(cnt):
                if tmp[q] == j:
                    seen = True
                    break
            if not seen:
                tmp[cnt] = j
                cnt += 1
    cj = tmp[:cnt].copy()
    m = cnt
    a_ = np.full((n, m + n), BIG)
    leaf = np.full((n, m + n), -1, np.int64)
    for i in range(n):
        a_[i, m + i] = 0.0  # no report: the track is absent (score 0) unless a miss leaf beats it
    for p in range(P):
        if not active[b, p] or uf[family[b, p]] != root:
            continue
        f = family[b, p]
        i = 0
        while rows[i] != f:
            i += 1
        j = report[b, p]
        if j < 0:
            col = m + i
        else:
            col = 0
            while cj[col] != j:
                col += 1
        if -score[b, p] < a_[i, col]:
            a_[i, col] = -score[b, p]
            leaf[i, col] = p
    kk = rule.k_best if n <= 40 else 1
    mc = np.empty((kk, n), np.int64)
    mt = np.empty(kk)
    nh = _murty(a_, kk, mc, mt)
    for h in range(nh):
        if mt[h] > mt[0] + rule.prune_gap:
            break
        for i in range(n):
            p = leaf[i, mc[h, i]]
            if p >= 0:
                keep[p] = True
            if h == 0:
                f_best[b, rows[i]] = p
            elif mt[h] <= mt[0] + rule.amb_gap and mc[h, i] != mc[0, i]:
                f_amb[b, rows[i]] = True


@njit(cache=True, error_model="numpy")
def _keep_and_nscan(b, leaves, max_leaves, cl, f_best):  # pragma: no cover - compiled
    """Problem b's pruning after the global hypotheses: each family's best leaf stays; N-scan
    drops the kept leaves whose oldest report in the window differs from the reference's (its
    best hypothesis's leaf, else its best one); at most max_leaves per family stay (the worst
    dropped, never the reference)."""
    score, hist = leaves.score, leaves.hist
    N = hist.shape[2]
    best_any, nl, slots_of, keep = cl.best_any, cl.nl, cl.slots_of, cl.keep
    for f in range(best_any.shape[0]):
        if best_any[f] < 0:
            continue
        keep[best_any[f]] = True
        ref = f_best[b, f] if f_best[b, f] >= 0 else best_any[f]
        refh = hist[b, ref, N - 1]
        nk = 0
        for t in range(nl[f]):
            p = slots_of[f, t]
            if keep[p]:
                if hist[b, p, N - 1] != refh and p != ref:
                    keep[p] = False
                else:
                    nk += 1
        while nk > max_leaves:  # drop the worst, never the reference
            worst = -1
            for t in range(nl[f]):
                p = slots_of[f, t]
                if keep[p] and p != ref and (worst < 0 or score[b, p] < score[b, worst]):
                    worst = p
            keep[worst] = False
            nk -= 1


@njit(cache=True, error_model="numpy")
def _repair_conflicts(b, leaves, window, cl, f_best, f_amb):  # pragma: no cover - compiled
    """Murty's clusters of problem b: conflicts on the window's earlier reports, repaired in
    score order (a family whose best leaf uses a report id a better family took moves to its
    next-best kept leaf, and is ambiguous); the exact clusters' choices only mark their ids."""
    score, hist = leaves.score, leaves.hist
    rid, rid_lo, stride = window
    N = hist.shape[2]
    nl, slots_of, keep, used, fs, exact_done = cl.nl, cl.slots_of, cl.keep, cl.used, cl.fs, cl.exact_done
    F = fs.shape[0]
    used[:, :] = False
    for f in range(F):
        fs[f] = -score[b, f_best[b, f]] if f_best[b, f] >= 0 else np.inf
    forder = np.argsort(fs)
    for f in forder:
        p = f_best[b, f]
        if p < 0:
            continue
        cand = p
        if not exact_done[f]:
            while True:
                ok = True
                for a in range(N):
                    r = hist[b, cand, a]
                    if r >= rid_lo:
                        dk, j = _window_slot(r, rid, stride)
                        if used[dk, j]:
                            ok = False
                            break
                if ok:
                    break
                f_amb[b, f] = True
                nb = -1  # the family's next-best kept leaf
                for t in range(nl[f]):
                    q = slots_of[f, t]
                    if keep[q] and q != cand and score[b, q] < score[b, cand] \
                            and (nb < 0 or score[b, q] > score[b, nb]):
                        nb = q
                cand = nb
                if cand < 0:
                    break
            f_best[b, f] = cand
        if cand >= 0:
            keep[cand] = True
            for a in range(N):
                r = hist[b, cand, a]
                if r >= rid_lo:
                    dk, j = _window_slot(r, rid, stride)
                    used[dk, j] = True


@njit(cache=True, error_model="numpy", parallel=True)
def mht_select(leaves, f_active, rule, window, f_best, f_amb, n_chunks):  # pragma: no cover - compiled
    """``_mht_select_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = leaves.active.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _mht_select_problems(c * B // n, (c + 1) * B // n, leaves, f_active, rule, window, f_best, f_amb)
