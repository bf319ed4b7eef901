"""Hypotheses: GNN's one-best assignment, and the MHT's branching, global hypotheses,
pruning and N-scan (see ``core.tracking.tracker`` for the rules).

``assign_gnn``, ``branch_mht`` and ``select_global`` are the phases the tracker calls; the
compiled steps below them do the work per problem.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from core.tracking.assignment import _hungarian, assign_one
from core.tracking.parallel import thread_chunks
from core.tracking.pool import first_free

BIG = 1e12  # "forbidden" in the finite-cost assignment problems
MAX_ENUMERATED = 20000.0
"""A cluster with at most this many joint choices is solved exactly (else Murty on the dwell)."""


def assign_gnn(pool, cfg, reports, ll):
    """GNN: every track keeps one hypothesis; the maximum-score assignment of reports to
    tracks (each report to at most one track, a track may take none: costs are the negative
    score increments, ``assignment.assign_one`` per problem, the Hungarian method checked against
    scipy's ``linear_sum_assignment``). Sets the slots' reports and scores (``gnn_assign``)."""
    gnn_assign(ll, pool.active, reports.z_ok, reports.ln_beta, cfg.ln_pd, cfg.ln_miss, pool.score, pool.report,
               thread_chunks(ll.shape[0]))


def branch_mht(pool, cfg, reports, ll, srr, rid: int):
    """MHT: every leaf branches into "missed" and one child per report in its gate
    (``mht_branch``); children take their parent's predicted state and gate rows (in place on
    the pool, ll and srr)."""
    B, P = pool.active.shape
    Ps = pool.Ps
    src = np.empty((B, P), np.int64)
    mht_branch(ll, pool.active, pool.family, pool.score, pool.report, pool.hist, pool.road_key, reports.z_ok,
               cfg.ln_pd, cfg.ln_miss, reports.ln_beta, rid, Ps, cfg.max_leaves + 1, src, pool.dropped,
               thread_chunks(B))
    copy_branches(src, Ps, tuple(_rows(a) for a in (pool.xs, pool.Pcs, pool.zp_s, pool.H_s, pool.Rm_s, pool.Hb_s)),
                  tuple(_rows(a) for a in (pool.xr, pool.Pr, pool.mu, pool.c_r, pool.zp_r, pool.H_r, pool.Rm_r,
                                           pool.Hb_r, pool.xc, pool.Pc, pool.row_c)),
                  _rows(ll.reshape(B * P, -1)), _rows(srr.reshape(B * P)), thread_chunks(B))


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
        mht_select(pool.active, pool.family, pool.score, pool.report, pool.hist, pool.road_key, pool.f_active,
                   cfg.k_best, cfg.prune_gap, cfg.amb_gap, cfg.max_leaves, rid, max(0, k - cfg.n_scan + 1) * J, J,
                   MAX_ENUMERATED, pool.f_best, pool.f_amb, thread_chunks(pool.active.shape[0]))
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
def _mht_branch_problems(b0, b1, ll, active, family, score, report, hist, road_key, z_ok, ln_pd, ln_miss, ln_beta, rid,
                         n_ps, max_children, src_out, dropped_out):  # pragma: no cover - compiled
    """Branch every leaf into "missed" and one child per report in its gate (in place).

    ll (B, P, J) from :func:`gate_reports`; active, family, score, report (B, P); hist (B, P, N)
    report ids of the last N dwells (newest first, -1 = none); road_key (B, P): -1 static slot,
    else the road; ln_beta (B, J); rid: this dwell's first report id; n_ps: static slots per
    problem. A leaf's children are its best ``max_children`` options; the best takes the
    leaf's own slot, the others free slots of the same pool. Children of one family with the
    same report and road are merged (the best score stays). Fills src_out (B, P) with the slot
    copies the caller makes in the filter arrays (-1: none) and adds to dropped_out (B,) the
    children dropped for want of a free slot.

    A family's children so far are kept in a linked list (``kid_head``, ``kid_next``: memory
    O(F + P)), so the merge test looks at them only; no two of them share a hypothesis (each
    was tested before it was written), so the first match is the only one.
    """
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
def mht_branch(ll, active, family, score, report, hist, road_key, z_ok, ln_pd, ln_miss, ln_beta, rid, n_ps,
               max_children, src_out, dropped_out, n_chunks):  # pragma: no cover - compiled
    """``_mht_branch_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = ll.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _mht_branch_problems(c * B // n, (c + 1) * B // n, ll, active, family, score, report, hist, road_key, z_ok,
                             ln_pd, ln_miss, ln_beta, rid, n_ps, max_children, src_out, dropped_out)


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
def copy_branches(src_out, n_ps, static_rows, road_rows, ll_rows, srr_rows, n_chunks):  # pragma: no cover - compiled
    """The children :func:`mht_branch` made take their parents' predicted state and gate rows.

    src_out (B, P): each slot's parent (-1: none); n_ps static slots per problem; static_rows
    (B*Ps, .) and road_rows (B*Pm, .): the pool's static and road filter arrays as rows (a
    tuple each); ll_rows (B*P, J), srr_rows (B*P, 1) the gate's. Every row is copied from the
    parent's values before any is written (a parent may also be a merge target). The problems
    in n_chunks chunks run in parallel (``core.tracking.parallel``; a problem's rows are its own)."""
    B = src_out.shape[0]
    n = max(1, min(B, n_chunks))
    for c in prange(n):
        _copy_branch_problems(c * B // n, (c + 1) * B // n, src_out, n_ps, static_rows, road_rows, ll_rows, srr_rows)


@njit(cache=True, error_model="numpy")
def _copy_branch_problems(b0, b1, src_out, n_ps, static_rows, road_rows, ll_rows,
                          srr_rows):  # pragma: no cover - compiled
    """``copy_branches`` of the problems b0 <= b < b1."""
    P = src_out.shape[1]
    n_pm = P - n_ps
    n_all = 0
    for b in range(b0, b1):
        for p in range(P):
            if src_out[b, p] >= 0:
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
            if q < 0:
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
def _enumerate_best(nopt, osc, ids, nid, k, rid, stride, usedc, out_choice, out_cost, suffix, choice,
                    applied):  # pragma: no cover - compiled
    """The k best joint choices of a cluster by depth-first branch and bound.

    Row i < n = nopt.size (a family) picks option o < nopt[i] (score osc[i, o], report ids
    ids[i, o, :nid[i, o]]) or "none" (o = nopt[i], score 0); no report id may be used twice.
    Fills out_choice (k, >= n), out_cost (k,) = minus the total score, best first; returns the
    count. usedc (window, stride) zero on entry; suffix (>= n + 1), choice (>= n), applied
    (>= n): scratch.
    """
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
def _mht_select_problems(b0, b1, active, family, score, report, hist, road_key, f_active, k_best, prune_gap, amb_gap,
                         max_leaves, rid, rid_lo, stride, max_enum, f_best, f_amb):  # pragma: no cover - compiled
    """Global hypotheses, pruning and N-scan for every problem (in place on ``active``).

    active, family, score, report, road_key (B, P), hist (B, P, N) as :func:`mht_branch` left
    them; f_active (B, F). rid: this dwell's first report id; rid_lo: the oldest id in the
    window; stride: ids per dwell. Families that share a report anywhere in the window form a
    cluster. A cluster of at most ``max_enum`` joint choices is solved exactly: its ``k_best``
    global hypotheses (each family one leaf or none, no report twice in the window; score =
    the sum of the chosen leaves' scores) by branch and bound. A larger cluster falls back to
    Murty's k-best assignment on this dwell's reports (rows families, columns reports plus a
    private "none" column per family, cost minus the best leaf score), then earlier conflicts
    in the window are repaired in score order. Outputs f_best (B, F): each family's leaf in
    the best global hypothesis (-1: none); f_amb (B, F): a hypothesis within amb_gap gives it
    another report or road (or none). See the module docstring, step 4.

    Each family's leaves are listed once per problem (``leaves``, in slot order) and every
    cluster works in scratch arrays allocated once per call, F x (the most leaves of a family)
    wide.
    """
    B, P = active.shape
    F = f_active.shape[1]
    N = hist.shape[2]
    nwin = rid // stride - rid_lo // stride + 1
    uf = np.empty(F, np.int64)
    rows = np.empty(F, np.int64)
    best_any = np.empty(F, np.int64)
    nl = np.zeros(F, np.int64)
    L = 1  # the most leaves of one family (the scratch's width)
    for b in range(b0, b1):
        for f in range(F):
            nl[f] = 0
        for p in range(P):
            if active[b, p]:
                nl[family[b, p]] += 1
                L = max(L, nl[family[b, p]])
    leaves = np.empty((F, L), np.int64)  # each family's active slots, ascending
    mem_head = np.empty(F, np.int64)  # each cluster root's families, ascending: a linked list
    mem_tail = np.empty(F, np.int64)
    mem_next = np.empty(F, np.int64)
    n_members = np.zeros(F, np.int64)
    keep = np.zeros(P, np.bool_)
    exact_done = np.zeros(F, np.bool_)
    first = np.full((nwin, stride), -1, np.int64)
    usedc = np.zeros((nwin, stride), np.int64)
    used = np.zeros((nwin, stride), np.bool_)
    # the exact clusters' scratch (rows x options), the per-row sort and the hypotheses
    opts = np.empty((F, L), np.int64)
    osc = np.empty((F, L))
    ids = np.empty((F, L, N), np.int64)
    nid = np.empty((F, L), np.int64)
    nopt = np.empty(F, np.int64)
    key = np.empty(L)
    order = np.empty(L, np.int64)
    t_opts = np.empty(L, np.int64)
    t_osc = np.empty(L)
    t_ids = np.empty((L, N), np.int64)
    t_nid = np.empty(L, np.int64)
    oc = np.empty((k_best, F), np.int64)
    ot = np.empty(k_best)
    suffix = np.empty(F + 1)
    choice = np.empty(F, np.int64)
    applied = np.empty(F, np.bool_)
    fs = np.empty(F)
    for b in range(b0, b1):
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
            leaves[f, nl[f]] = p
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
        for root in range(F):
            if best_any[root] < 0 or uf[root] != root:
                continue
            n = n_members[root]
            combos = 1.0
            f = mem_head[root]
            for i in range(n):
                rows[i] = f
                combos *= nl[f] + 1
                f = mem_next[f]
            if combos <= max_enum:
                # exact: enumerate the cluster's joint choices
                for i in range(n):
                    f = rows[i]
                    nopt[i] = nl[f]
                    for o in range(nl[f]):
                        p = leaves[f, o]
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
                nh = _enumerate_best(nopt[:n], osc, ids, nid, k_best, rid, stride, usedc, oc, ot, suffix, choice,
                                     applied)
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
                continue
            # large cluster: Murty's k-best assignment on this dwell's reports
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
            kk = k_best if n <= 40 else 1
            mc = np.empty((kk, n), np.int64)
            mt = np.empty(kk)
            nh = _murty(a_, kk, mc, mt)
            for h in range(nh):
                if mt[h] > mt[0] + prune_gap:
                    break
                for i in range(n):
                    p = leaf[i, mc[h, i]]
                    if p >= 0:
                        keep[p] = True
                    if h == 0:
                        f_best[b, rows[i]] = p
                    elif mt[h] <= mt[0] + amb_gap and mc[h, i] != mc[0, i]:
                        f_amb[b, rows[i]] = True
        # each family's best leaf stays; cap the leaves per family; N-scan
        for f in range(F):
            if best_any[f] < 0:
                continue
            keep[best_any[f]] = True
            ref = f_best[b, f] if f_best[b, f] >= 0 else best_any[f]
            refh = hist[b, ref, N - 1]
            nk = 0
            for t in range(nl[f]):
                p = leaves[f, t]
                if keep[p]:
                    if hist[b, p, N - 1] != refh and p != ref:
                        keep[p] = False
                    else:
                        nk += 1
            while nk > max_leaves:  # drop the worst, never the reference
                worst = -1
                for t in range(nl[f]):
                    p = leaves[f, t]
                    if keep[p] and p != ref and (worst < 0 or score[b, p] < score[b, worst]):
                        worst = p
                keep[worst] = False
                nk -= 1
        # Murty's clusters: conflicts on the window's earlier reports, repaired in score order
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
                        q = leaves[f, t]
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
        for p in range(P):
            active[b, p] = active[b, p] and keep[p]


@njit(cache=True, error_model="numpy", parallel=True)
def mht_select(active, family, score, report, hist, road_key, f_active, k_best, prune_gap, amb_gap, max_leaves, rid,
               rid_lo, stride, max_enum, f_best, f_amb, n_chunks):  # pragma: no cover - compiled
    """``_mht_select_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = active.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _mht_select_problems(c * B // n, (c + 1) * B // n, active, family, score, report, hist, road_key, f_active,
                             k_best, prune_gap, amb_gap, max_leaves, rid, rid_lo, stride, max_enum, f_best, f_amb)


