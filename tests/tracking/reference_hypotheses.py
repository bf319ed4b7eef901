"""The MHT kernels as they were before issue 14 made them allocation-free (commit 84b00ca of
core/tracking/hypotheses.py): kept on purpose as the reference the compiled rewrite must match
bit for bit (tests/tracking/test_hypotheses_reference.py). Their rules are checked against brute
force in tests/tracking/test_tracker_rules.py."""
# ruff: noqa
import numpy as np
from numba import njit

from core.tracking.assignment import _hungarian
from core.tracking.hypotheses import BIG, _murty


@njit(cache=True, error_model="numpy")
def _find_free(active, b, lo, hi, start):  # pragma: no cover - compiled
    for p in range(max(start, lo), hi):
        if not active[b, p]:
            return p
    return -1


@njit(cache=True, error_model="numpy")
def mht_branch(ll, active, family, score, report, hist, road_key, z_ok, ln_pd, ln_miss, ln_beta, rid, n_ps,
               max_children, src_out, dropped_out):  # pragma: no cover - compiled
    """Branch every leaf into "missed" and one child per report in its gate (in place).

    ll (B, P, J) from :func:`gate_reports`; active, family, score, report (B, P); hist (B, P, N)
    report ids of the last N dwells (newest first, -1 = none); road_key (B, P): -1 static slot,
    else the road; ln_beta (B, J); rid: this dwell's first report id; n_ps: static slots per
    problem. A leaf's children are its best ``max_children`` options; the best takes the
    leaf's own slot, the others free slots of the same pool. Children of one family with the
    same report and road are merged (the best score stays). Fills src_out (B, P) with the slot
    copies the caller makes in the filter arrays (-1: none) and adds to dropped_out (B,) the
    children dropped for want of a free slot.
    """
    B, P, J = ll.shape
    N = hist.shape[2]
    opt_s = np.empty(J + 1)
    opt_j = np.empty(J + 1, np.int64)
    parents = np.empty(P, np.int64)
    is_parent = np.zeros(P, np.bool_)
    newh = np.empty(N, np.int64)
    for b in range(B):
        for p in range(P):
            src_out[b, p] = -1
        npar = 0
        for p in range(P):
            is_parent[p] = active[b, p]
            if active[b, p]:
                parents[npar] = p
                npar += 1
        nxt_s, nxt_r = 0, n_ps  # search starts for free slots in each pool
        for ip in range(npar):
            p = parents[ip]
            no = 0
            opt_s[no] = score[b, p] + ln_miss
            opt_j[no] = -1
            no += 1
            for j in range(J):
                if ll[b, p, j] > -np.inf and z_ok[b, j]:
                    opt_s[no] = score[b, p] + ln_pd + ll[b, p, j] - ln_beta[b, j]
                    opt_j[no] = j
                    no += 1
            order = np.argsort(-opt_s[:no])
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
                for q in range(P):
                    if q != p and active[b, q] and not is_parent[q] and family[b, q] == family[b, p] \
                            and report[b, q] == j and road_key[b, q] == road_key[b, p]:
                        same = True
                        for a in range(N):
                            if hist[b, q, a] != newh[a]:
                                same = False
                                break
                        if not same:
                            continue
                        if opt_s[o] > score[b, q]:
                            score[b, q] = opt_s[o]
                            src_out[b, q] = p
                        merged = True
                        break
                if merged:
                    continue
                if not used_self:
                    q = p
                    used_self = True
                else:
                    if p < n_ps:
                        q = _find_free(active, b, 0, n_ps, nxt_s)
                        if q >= 0:
                            nxt_s = q + 1
                    else:
                        q = _find_free(active, b, n_ps, P, nxt_r)
                        if q >= 0:
                            nxt_r = q + 1
                    if q < 0:
                        dropped_out[b] += 1
                        continue
                    active[b, q] = True
                    family[b, q] = family[b, p]
                    road_key[b, q] = road_key[b, p]
                    src_out[b, q] = p
                newh[0] = rid + j if j >= 0 else -1
                for a in range(N):
                    hist[b, q, a] = newh[a]
                score[b, q] = opt_s[o]
                report[b, q] = j
            if not used_self:  # every option merged into a relative: the leaf itself goes
                active[b, p] = False
            is_parent[p] = False


@njit(cache=True, error_model="numpy")
def _window_slot(r, rid, stride):  # pragma: no cover - compiled
    """(dwells ago, report index) of a report id."""
    return rid // stride - r // stride, r % stride


@njit(cache=True, error_model="numpy")
def _enumerate_best(opts, nopt, osc, ids, nid, k, rid, stride, usedc, out_choice, out_cost):  # pragma: no cover
    """The k best joint choices of a cluster by depth-first branch and bound.

    Row i (a family) picks option o < nopt[i] (leaf opts[i, o], score osc[i, o], report ids
    ids[i, o, :nid[i, o]]) or "none" (o = nopt[i], score 0); no report id may be used twice.
    Fills out_choice (k, n), out_cost (k,) = minus the total score, best first; returns the count.
    """
    n = nopt.size
    suffix = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):
        m = 0.0
        for o in range(nopt[i]):
            m = max(m, osc[i, o])
        suffix[i] = suffix[i + 1] + m
    choice = np.full(n, -1, np.int64)
    applied = np.zeros(n, np.bool_)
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
                        out_choice[pos] = out_choice[pos - 1]
                    pos -= 1
                out_cost[pos] = c
                out_choice[pos] = choice
                found = min(found + 1, k)
        else:
            d += 1
            choice[d] = -1
            applied[d] = False
    return found


@njit(cache=True, error_model="numpy")
def mht_select(active, family, score, report, hist, road_key, f_active, k_best, prune_gap, amb_gap, max_leaves,
               rid, rid_lo, stride, max_enum, f_best, f_amb):  # pragma: no cover - compiled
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
    """
    B, P = active.shape
    F = f_active.shape[1]
    N = hist.shape[2]
    nwin = rid // stride - rid_lo // stride + 1
    uf = np.empty(F, np.int64)
    rows = np.empty(F, np.int64)
    best_any = np.empty(F, np.int64)
    nl = np.zeros(F, np.int64)
    keep = np.zeros(P, np.bool_)
    first = np.full((nwin, stride), -1, np.int64)
    usedc = np.zeros((nwin, stride), np.int64)
    used = np.zeros((nwin, stride), np.bool_)
    for b in range(B):
        first[:, :] = -1
        for f in range(F):
            uf[f] = f
            f_best[b, f] = -1
            f_amb[b, f] = False
            best_any[f] = -1
            nl[f] = 0
        for p in range(P):
            keep[p] = False
            if not active[b, p]:
                continue
            f = family[b, p]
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
        exact_done = np.zeros(F, np.bool_)
        for root in range(F):
            if best_any[root] < 0 or uf[root] != root:
                continue
            n = 0
            combos = 1.0
            for f in range(root, F):
                if uf[f] == root and best_any[f] >= 0:
                    rows[n] = f
                    n += 1
                    combos *= nl[f] + 1
            if combos <= max_enum:
                # exact: enumerate the cluster's joint choices
                maxo = 0
                for i in range(n):
                    maxo = max(maxo, nl[rows[i]])
                opts = np.full((n, maxo), -1, np.int64)
                osc = np.zeros((n, maxo))
                ids = np.zeros((n, maxo, N), np.int64)
                nid = np.zeros((n, maxo), np.int64)
                nopt = np.zeros(n, np.int64)
                for p in range(P):
                    if not active[b, p] or uf[family[b, p]] != root:
                        continue
                    i = 0
                    while rows[i] != family[b, p]:
                        i += 1
                    o = nopt[i]
                    opts[i, o] = p
                    osc[i, o] = score[b, p]
                    for a in range(N):
                        r = hist[b, p, a]
                        if r >= rid_lo:
                            ids[i, o, nid[i, o]] = r
                            nid[i, o] += 1
                    nopt[i] += 1
                for i in range(n):  # best options first, for the bound
                    order = np.argsort(-osc[i, :nopt[i]])
                    opts[i, :nopt[i]] = opts[i, order].copy()
                    osc[i, :nopt[i]] = osc[i, order].copy()
                    ids[i, :nopt[i]] = ids[i, order].copy()
                    nid[i, :nopt[i]] = nid[i, order].copy()
                oc = np.empty((k_best, n), np.int64)
                ot = np.empty(k_best)
                usedc[:, :] = 0
                nh = _enumerate_best(opts, nopt, osc, ids, nid, k_best, rid, stride, usedc, oc, ot)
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
            oc = np.empty((kk, n), np.int64)
            ot = np.empty(kk)
            nh = _murty(a_, kk, oc, ot)
            for h in range(nh):
                if ot[h] > ot[0] + prune_gap:
                    break
                for i in range(n):
                    p = leaf[i, oc[h, i]]
                    if p >= 0:
                        keep[p] = True
                    if h == 0:
                        f_best[b, rows[i]] = p
                    elif ot[h] <= ot[0] + amb_gap and oc[h, i] != oc[0, i]:
                        f_amb[b, rows[i]] = True
        # each family's best leaf stays; cap the leaves per family; N-scan
        for f in range(F):
            if best_any[f] < 0:
                continue
            keep[best_any[f]] = True
            ref = f_best[b, f] if f_best[b, f] >= 0 else best_any[f]
            refh = hist[b, ref, N - 1]
            nk = 0
            for p in range(P):
                if active[b, p] and family[b, p] == f and keep[p]:
                    if hist[b, p, N - 1] != refh and p != ref:
                        keep[p] = False
                    else:
                        nk += 1
            while nk > max_leaves:  # drop the worst, never the reference
                worst = -1
                for p in range(P):
                    if keep[p] and family[b, p] == f and p != ref and (worst < 0 or score[b, p] < score[b, worst]):
                        worst = p
                keep[worst] = False
                nk -= 1
        # Murty's clusters: conflicts on the window's earlier reports, repaired in score order
        used[:, :] = False
        fs = np.empty(F)
        for f in range(F):
            fs[f] = -score[b, f_best[b, f]] if f_best[b, f] >= 0 else np.inf
        order = np.argsort(fs)
        for f in order:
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
                    for q in range(P):
                        if keep[q] and family[b, q] == f and q != cand and score[b, q] < score[b, cand] \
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

