"""Hypotheses: GNN's one-best assignment, and the MHT's branching, global hypotheses,
pruning and N-scan (see ``core.tracking.tracker`` for the rules).

``assign_gnn``, ``branch_mht`` and ``select_global`` are the phases the tracker calls; the
compiled steps below them do the work per problem (the global hypotheses' in
``core.tracking.global_hypotheses``, re-exported here).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from core.tracking.assignment import assign_one
from core.tracking.bundles import LeafScores, ReportWindow, SelectRule
from core.tracking.global_hypotheses import BIG, MAX_ENUMERATED, _enumerate_best, _murty, _order_desc, mht_select
from core.tracking.parallel import thread_chunks
from core.tracking.pool import first_free

__all__ = ["BIG", "MAX_ENUMERATED", "_enumerate_best", "_murty", "assign_gnn", "branch_mht", "copy_branches",
           "branch_rows", "take_parents",
           "gnn_assign", "mht_branch", "mht_select", "select_global"]


def assign_gnn(pool, cfg, reports, ll):
    """GNN: every track keeps one hypothesis; the maximum-score assignment of reports to
    tracks (each report to at most one track, a track may take none: costs are the negative
    score increments, ``assignment.assign_one`` per problem, the Hungarian method checked against
    scipy's ``linear_sum_assignment``). Sets the slots' reports and scores (``gnn_assign``)."""
    gnn_assign(ll, pool.active, reports.z_ok, reports.ln_beta, cfg.ln_pd, cfg.ln_miss, pool.score, pool.report,
               thread_chunks(ll.shape[0]))


def branch_mht(pool, cfg, reports, ll, srr, rid: int) -> np.ndarray:
    """MHT: every leaf branches into "missed" and one child per report in its gate
    (``mht_branch``, in place on the pool's leaves). Returns src (B, P): each child's parent slot
    (-1: none), whose predicted state and gate rows the children that survive the global
    hypotheses take (``take_parents``): nothing reads a child's filter state before then."""
    B, P = pool.active.shape
    src = np.empty((B, P), np.int64)
    mht_branch(ll, pool.leaves, reports.z_ok, LeafScores(cfg.ln_pd, cfg.ln_miss, reports.ln_beta), rid, pool.Ps,
               cfg.max_leaves + 1, src, pool.dropped, thread_chunks(B))
    return src


def take_parents(pool, src, ll, srr):
    """The children ``branch_mht`` made that are still active (those the global hypotheses kept,
    ``select_global``) take their parents' predicted state and gate rows (``copy_branches``, in
    place on the pool, ll and srr). The pruned children's rows are not copied: copying them
    first, as the tracker once did, gave the kept slots the same values, bit for bit."""
    copy_branches(src, pool.Ps, pool.active, *branch_rows(pool, ll, srr), thread_chunks(pool.active.shape[0]))


def branch_rows(pool, ll, srr) -> tuple:
    """What a child copies of its parent, as rows (2-D views that write through): the static slots'
    filter arrays, the road slots', the gate's ll (B * P, J) and srr (B * P, 1)."""
    B, P = pool.active.shape
    return (tuple(_rows(a) for a in (pool.xs, pool.Pcs, pool.zp_s, pool.H_s, pool.Rm_s, pool.Hb_s)),
            tuple(_rows(a) for a in (pool.xr, pool.Pr, pool.mu, pool.c_r, pool.zp_r, pool.H_r, pool.Rm_r, pool.Hb_r,
                                     pool.xc, pool.Pc, pool.row_c)),
            _rows(ll.reshape(B * P, -1)), _rows(srr.reshape(B * P)))


def _rows(a: np.ndarray) -> np.ndarray:
    """a as a 2-D view (rows, the rest flattened); raises where that would need a copy (the
    kernels write through it)."""
    v = a.view()
    v.shape = (a.shape[0], -1)
    return v


def select_global(pool, cfg, k: int, rid: int, J: int):
    """Each family's leaf in the best global hypothesis (``pool.f_best``) and the MHT's
    hypothesis ambiguity (``pool.f_amb``); the MHT also prunes (``mht_select``)."""
    if cfg.mht:
        mht_select(pool.leaves, pool.f_active, SelectRule(cfg.k_best, cfg.prune_gap, cfg.amb_gap, cfg.max_leaves,
                                                          MAX_ENUMERATED),
                   ReportWindow(rid, max(0, k - cfg.n_scan + 1) * J, J), pool.f_best, pool.f_amb,
                   thread_chunks(pool.active.shape[0]))
    else:
        pool.f_best[:] = -1
        bb, pp = np.nonzero(pool.active)
        pool.f_best[bb, pool.family[bb, pp]] = pp
        pool.f_amb[:] = False


# ---------------------------------------------------------------------------------------------
# compiled steps

@njit(cache=True, error_model="numpy")
def _gnn_assign_problems(b0, b1, ll, active, z_ok, ln_beta, ln_pd, ln_miss, score,
                         report):  # pragma: no cover - compiled
    """GNN's assignment of every problem, in place on score and report (B, P).

    ll (B, P, J) from :func:`gate_reports`, active (B, P), z_ok (B, J), ln_beta (B, J). The cost
    of slot p taking report j is -(ln Pd + ll - ln beta_j) (+inf outside the gate), of taking
    none -ln(1 - Pd); ``assignment.assign_one`` finds the minimum-cost assignment. A slot's
    score gains ln Pd + ll - ln beta_j for its report, ln(1 - Pd) for none; inactive slots keep
    report -1."""
    B, P, J = ll.shape
    cost = np.empty((P, J))
    u = np.full(P, -ln_miss)
    out = np.empty(P, np.int64)
    rows = np.empty(P, np.int64)
    cols = np.empty(J, np.int64)
    for b in range(b0, b1):
        for p in range(P):
            if active[b, p]:
                for j in range(J):
                    cost[p, j] = -(ln_pd + ll[b, p, j] - ln_beta[b, j])
        assign_one(cost, active[b], z_ok[b], u, out, rows, cols)
        for p in range(P):
            if not active[b, p]:
                report[b, p] = -1
                continue
            j = out[p]
            report[b, p] = j
            score[b, p] = score[b, p] + (ln_pd + ll[b, p, j] - ln_beta[b, j] if j >= 0 else ln_miss)


@njit(cache=True, error_model="numpy", parallel=True)
def gnn_assign(ll, active, z_ok, ln_beta, ln_pd, ln_miss, score, report, n_chunks):  # pragma: no cover - compiled
    """``_gnn_assign_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = ll.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _gnn_assign_problems(c * B // n, (c + 1) * B // n, ll, active, z_ok, ln_beta, ln_pd, ln_miss, score, report)


@njit(cache=True, error_model="numpy")
def _mht_branch_problems(b0, b1, ll, leaves, z_ok, scores, rid, n_ps, max_children, src_out,
                         dropped_out):  # pragma: no cover - compiled
    """Branch every leaf of the problems b0 <= b < b1 into "missed" and one child per report in
    its gate (in place).

    ll (B, P, J) from :func:`gate_reports`; leaves (``Leaves``): active, family, score, report
    (B, P), hist (B, P, N) report ids of the last N dwells (newest first, -1 = none), road_key
    (B, P): -1 static slot, else the road; z_ok (B, J); scores (``LeafScores``: ln_pd, ln_miss,
    ln_beta (B, J)); rid: this dwell's first report id; n_ps: static slots per problem. A
    leaf's children are its best ``max_children`` options; the best takes the leaf's own slot,
    the others free slots of the same pool. Children of one family with the same report and
    road are merged (the best score stays). Fills src_out (B, P) with the slot copies the caller
    makes in the filter arrays (-1: none) and adds to dropped_out (B,) the children dropped for
    want of a free slot.

    A family's children so far are kept in a linked list (``kid_head``, ``kid_next``: memory
    O(F + P)), so the merge test looks at them only; no two of them share a hypothesis (each
    was tested before it was written), so the first match is the only one.
    """
    active, family, score, report, hist, road_key = leaves
    ln_pd, ln_miss, ln_beta = scores
    B, P, J = ll.shape
    N = hist.shape[2]
    F = 0
    for b in range(b0, b1):
        for p in range(P):
            if active[b, p]:
                F = max(F, family[b, p] + 1)
    opt_s = np.empty(J + 1)
    opt_j = np.empty(J + 1, np.int64)
    key = np.empty(J + 1)
    order = np.empty(J + 1, np.int64)
    parents = np.empty(P, np.int64)
    kid_head = np.full(max(F, 1), -1, np.int64)  # each family's children so far: a linked list
    kid_next = np.empty(P, np.int64)
    newh = np.empty(N, np.int64)
    for b in range(b0, b1):
        for p in range(P):
            src_out[b, p] = -1
        npar = 0
        for p in range(P):
            if active[b, p]:
                parents[npar] = p
                npar += 1
                kid_head[family[b, p]] = -1
        nxt_s, nxt_r = 0, n_ps  # search starts for free slots in each pool
        for ip in range(npar):
            p = parents[ip]
            f = family[b, p]
            no = 0
            opt_s[no] = score[b, p] + ln_miss
            opt_j[no] = -1
            no += 1
            for j in range(J):
                if ll[b, p, j] > -np.inf and z_ok[b, j]:
                    opt_s[no] = score[b, p] + ln_pd + ll[b, p, j] - ln_beta[b, j]
                    opt_j[no] = j
                    no += 1
            _order_desc(opt_s, no, key, order)
            nkeep = min(no, max_children)
            used_self = False
            for a in range(N - 1, 0, -1):
                newh[a] = hist[b, p, a - 1]
            for c in range(nkeep):
                o = order[c]
                j = opt_j[o]
                # merge: a relative in this family already took j on this road with the same
                # report history over the window (the same hypothesis reached twice)
                newh[0] = rid + j if j >= 0 else -1
                merged = False
                q = kid_head[f]
                while q >= 0:
                    q_next = kid_next[q]
                    if report[b, q] == j and road_key[b, q] == road_key[b, p]:
                        same = True
                        for a in range(N):
                            if hist[b, q, a] != newh[a]:
                                same = False
                                break
                        if same:
                            if opt_s[o] > score[b, q]:
                                score[b, q] = opt_s[o]
                                src_out[b, q] = p
                            merged = True
                            break
                    q = q_next
                if merged:
                    continue
                if not used_self:
                    q = p
                    used_self = True
                else:
                    if p < n_ps:
                        q = first_free(active, b, 0, n_ps, nxt_s)
                        if q >= 0:
                            nxt_s = q + 1
                    else:
                        q = first_free(active, b, n_ps, P, nxt_r)
                        if q >= 0:
                            nxt_r = q + 1
                    if q < 0:
                        dropped_out[b] += 1
                        continue
                    active[b, q] = True
                    family[b, q] = f
                    road_key[b, q] = road_key[b, p]
                    src_out[b, q] = p
                    kid_next[q] = kid_head[f]
                    kid_head[f] = q
                for a in range(N):
                    hist[b, q, a] = newh[a]
                score[b, q] = opt_s[o]
                report[b, q] = j
            if not used_self:  # every option merged into a relative: the leaf itself goes
                active[b, p] = False
            else:
                kid_next[p] = kid_head[f]
                kid_head[f] = p


@njit(cache=True, error_model="numpy", parallel=True)
def mht_branch(ll, leaves, z_ok, scores, rid, n_ps, max_children, src_out, dropped_out,
               n_chunks):  # pragma: no cover - compiled
    """``_mht_branch_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = ll.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _mht_branch_problems(c * B // n, (c + 1) * B // n, ll, leaves, z_ok, scores, rid, n_ps, max_children, src_out,
                             dropped_out)


@njit(cache=True, error_model="numpy")
def _copy_rows(arrays, dst, src, n):  # pragma: no cover - compiled
    """arrays[i][dst[:n]] = arrays[i][src[:n]] for each array (rows gathered first, as NumPy does)."""
    for a in arrays:
        w = a.shape[1]
        tmp = np.empty((n, w))
        for t in range(n):
            for c in range(w):
                tmp[t, c] = a[src[t], c]
        for t in range(n):
            for c in range(w):
                a[dst[t], c] = tmp[t, c]


@njit(cache=True, error_model="numpy", parallel=True)
def copy_branches(src_out, n_ps, active, static_rows, road_rows, ll_rows, srr_rows,
                  n_chunks):  # pragma: no cover - compiled
    """The children :func:`mht_branch` made that are active (B, P) take their parents' predicted
    state and gate rows.

    src_out (B, P): each slot's parent (-1: none); n_ps static slots per problem; static_rows
    (B*Ps, .) and road_rows (B*Pm, .): the pool's static and road filter arrays as rows (a
    tuple each); ll_rows (B*P, J), srr_rows (B*P, 1) the gate's. Every row is copied from the
    parent's values before any is written (a parent may also be a merge target). The problems
    in n_chunks chunks run in parallel (``core.tracking.parallel``; a problem's rows are its own)."""
    B = src_out.shape[0]
    n = max(1, min(B, n_chunks))
    for c in prange(n):
        _copy_branch_problems(c * B // n, (c + 1) * B // n, src_out, n_ps, active, static_rows, road_rows, ll_rows,
                              srr_rows)


@njit(cache=True, error_model="numpy")
def _copy_branch_problems(b0, b1, src_out, n_ps, active, static_rows, road_rows, ll_rows,
                          srr_rows):  # pragma: no cover - compiled
    """``copy_branches`` of the problems b0 <= b < b1 (the slots p with src_out[b, p] >= 0 and
    active[b, p])."""
    P = src_out.shape[1]
    n_pm = P - n_ps
    n_all = 0
    for b in range(b0, b1):
        for p in range(P):
            if src_out[b, p] >= 0 and active[b, p]:
                n_all += 1
    d_s = np.empty(n_all, np.int64)
    s_s = np.empty(n_all, np.int64)
    d_r = np.empty(n_all, np.int64)
    s_r = np.empty(n_all, np.int64)
    d_a = np.empty(n_all, np.int64)
    s_a = np.empty(n_all, np.int64)
    ns = nr = 0
    na = 0
    for b in range(b0, b1):
        for p in range(P):
            q = src_out[b, p]
            if q < 0 or not active[b, p]:
                continue
            if p < n_ps:
                d_s[ns] = b * n_ps + p
                s_s[ns] = b * n_ps + q
                ns += 1
            else:
                d_r[nr] = b * n_pm + p - n_ps
                s_r[nr] = b * n_pm + q - n_ps
                nr += 1
            d_a[na] = b * P + p
            s_a[na] = b * P + q
            na += 1
    _copy_rows(static_rows, d_s, s_s, ns)
    _copy_rows(road_rows, d_r, s_r, nr)
    _copy_rows((ll_rows, srr_rows), d_a, s_a, na)


