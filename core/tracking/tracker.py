"""Measurement-driven tracking: GNN and a track-oriented MHT that pick their own fiducials.

The oracle engine (``core.engine``) gives track j the reports of target j. Here the tracker
sees the dwell's reports unlabelled (``Measurements.dwell_reports``) and decides which report
belongs to which track, which tracks are static movers and which are sure enough to be
fiducials (paper Sec. 4, Fig. 3). The filters, the bias-aware measurement prediction and the
compound bias update are the engine's compiled steps; what changes is that tracks live in a
pool of slots per (mode, run), each with its own road.

Per dwell k of sensor s, for every mode and run at once (B = L x R problems):

1. **Prediction.** OU time update of sensor s's bias; IMM time update of every road slot and
   the bias-aware predicted measurement, gradient and R of every slot (kernels).
2. **Gating.** For every (slot, report) pair, the innovation y and
   S = H P H' + R + S_b, with S_b = diag(Pb_rr + tr(Pb_xyz) / 3, Pb_thth + (Pb_xx + Pb_yy) / (2 r^2))
   the first-order share of the predicted bias covariance in range and azimuth (the
   "bias-aware" innovation covariance). A pair is in the gate when y' S^-1 y <=
   chi2_3(``gate_probability``) (the smallest over the IMM models); its log-likelihood is
   ln sum_m c_m N(y; 0, S_m).
3. **Scores** (log-likelihood ratios against "all reports false", Blackman & Popoli 6.2):
   a new track starts at ln(Pd beta_NT / beta_FA); a hit adds ln Pd + ln N(y; 0, S) -
   ln beta_FA, a miss ln(1 - Pd). beta_FA is the false-report density in measurement space,
   lambda r / (2 (v_max - MDV)) per m rad (m/s) for lambda false reports per m^2 of ground
   at slant range r (dA = r dr dtheta), from ``detection.false_alarm_density_per_km2``
   (floored at 1e-4 per km^2: a tracker never assumes a clean scene); beta_NT the same with
   ``tracker.new_target_density_per_km2``.
4. **Association.**
   * ``gnn``: every track keeps one hypothesis. The maximum-score assignment of reports to
     tracks (each report to at most one track, a track may take none: costs are the negative
     score increments, ``assignment.assign_batch``, the batched Hungarian method checked
     against scipy's ``linear_sum_assignment``).
   * ``mht``: a track is a tree of hypotheses (leaves in slots, one family per track). Each
     leaf branches into "missed" and one child per report in its gate; children of one
     family that reach the same hypothesis (same road, same reports over the N-scan window)
     are merged to the best-scoring.
     Families that share a report anywhere in the N-scan window form a cluster. A global
     hypothesis of a cluster gives each family one leaf or none, no report used twice in the
     window; its score is the sum of its leaves' scores (none scores 0: the track is false).
     The ``mht_hypotheses`` best global hypotheses of a cluster come from an exact branch and
     bound over the joint choices when there are at most ``MAX_ENUMERATED`` of them, else from
     Murty's k-best assignment on this dwell's reports (rows = families, columns = the
     cluster's reports plus one "no report" column per family, costs = minus the best leaf
     score), whose best hypothesis then has its conflicts on earlier reports repaired in score
     order (the lower-scoring family takes its best compatible leaf, or none). Leaves not in a
     global hypothesis within ``mht_prune_log_ratio`` of the best are pruned, except each
     family's best leaf; at most ``mht_max_leaves`` leaves per family are kept. N-scan
     pruning: a family's leaves must agree with its leaf in the best global hypothesis on the
     report of ``mht_n_scan - 1`` dwells ago.
5. **Filter update** of every slot with its report (Joseph form; IMM probabilities).
6. **Track management** (``core.track_management``): a family is confirmed after
   ``confirm_m`` hits in its first ``confirm_n`` dwells and deleted after ``delete_misses``
   misses in a row; a hit is a report on its leaf in the best global hypothesis.
7. **Initiation.** A report that no kept branch took starts a tentative family (a report some
   branch holds would start a duplicate of that track). It is located on the ground
   (bias-corrected with the lane's estimate, ``measurement.ground_from_measurement``). It is a
   static-mover candidate when its range-rate matches the ground's there (within 2 sigma for
   gnn, 3 for mht); it is a road candidate on each road whose nearest point lies within the
   gate across the road. gnn starts one leaf (static when a candidate, else the nearest road);
   mht starts a leaf for the static candidate and for up to ``init_road_candidates`` roads,
   nearest first. At a junction (a point where a road that ran with a leaf's road parts from
   it, ``roads.road_splits``) an mht leaf that passes it gets a sibling on the parting road. A
   road leaf's initial speed is the range-rate excess over the ground's divided by the line of
   sight's share of the road direction.
8. **Fiducials** (paper Sec. 4: only high-confidence tracks feed the bias filter). A track is a
   fiducial at this dwell when it is confirmed, its leaf in the best global hypothesis has a
   report, and it is not ambiguous: ambiguous when its report is in another track's gate or
   its gate holds another report (``track_management.ambiguous_tracks``), or, for mht, when a
   global hypothesis within ``mht_ambiguity_log_ratio`` of the best gives it another report
   (or none). Static movers are recognised from their tracks: a static track whose range-rate
   residual, averaged over its last ``static_window`` updates, is within 3 standard errors of
   zero and under 1 m/s (a reported mover moves radially faster than the MDV). In the surveyed
   modes a recognised static track within the 99.9 % gate of a surveyed location (track, survey
   and prior bias covariances) takes that location (each location one track); the non-surveyed
   modes use at most ``fiducials.static_movers_used`` recognised static tracks, the oldest first;
   ``tracks`` uses the confirmed road tracks.
9. **Compound bias update** of sensor s from the fiducials (``kernels.bias_step``).

Results are mapped back to targets for the HTLE tables: at every dwell the confirmed tracks
are assigned to the true targets (GOSPA's assignment as ``metrics.assign_tracks_to_truth``,
cut-off ``TRUTH_GATE_M``, with a target's track of the last dwell at ``TRACK_CONTINUITY`` of
its distance); a target without a track within the cut-off has no estimate at that dwell. The
tracker's own figures (purity, identity switches, false and missed tracks, GOSPA, the
fiducials' provenance, every report's track) are in ``EstimationResult.tracker``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit
from scipy.stats import chi2

from core.estimation.modes import ModeLanes
from core.estimation.results import GospaSeries, TrackerResult, TrackView
from core.evaluation.metrics import GOSPA_CUTOFF_M, gospa_batch
from core.filters.bias_filter import bias_predict
from core.geometry.roads import road_splits
from core.kernels import steps as kernels
from core.models.bias_dynamics import N_BIAS
from core.models.measurement import (
    bias_ground_jacobian,
    ground_from_measurement,
    horizontal_covariance_from_measurement,
    measure,
)
from core.simulation import FALSE_ALARM_MAX_RANGE_RATE_MPS, Measurements, World
from core.tracking.assignment import _hungarian, assign_batch
from core.tracking.track_management import (
    CONFIRMED,
    FREE,
    TENTATIVE,
    ambiguous_tracks,
    recognised_static,
    update_status,
)

TRUTH_GATE_M = 500.0
"""Track-to-truth cut-off (m) for the HTLE tables: wide enough for the bias-blind modes,
whose tracks sit a bias footprint (up to a few hundred m) off their targets."""

MIN_FALSE_ALARM_DENSITY_PER_KM2 = 1e-4
"""The clutter density a tracker assumes at least (its scores need a finite beta_FA)."""

TRACK_CONTINUITY = 0.5
"""In the track-to-truth assignment a target's track of the previous dwell counts at this
fraction of its distance (hysteresis; see ``run_tracker``)."""

STATIC_MAX_SPEED_MPS = 1.0
"""Largest mean radial speed of a track recognised as a static mover."""

BIG = 1e12  # "forbidden" in the finite-cost assignment problems
MAX_ENUMERATED = 20000.0
"""A cluster with at most this many joint choices is solved exactly (else Murty on the dwell)."""


# ---------------------------------------------------------------------------------------------
# compiled steps


@njit(cache=True, error_model="numpy")
def _inv3(S, Si):  # pragma: no cover - compiled
    """Inverse of a symmetric 3x3 into Si; returns ln det S (-inf if not positive)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    A = d * f - e * e
    Bc = c * e - b * f
    C = b * e - c * d
    det = a * A + b * Bc + c * C
    if det <= 0.0:
        return -np.inf
    Si[0, 0] = A / det
    Si[0, 1] = Si[1, 0] = Bc / det
    Si[0, 2] = Si[2, 0] = C / det
    Si[1, 1] = (a * f - c * c) / det
    Si[1, 2] = Si[2, 1] = (b * c - a * e) / det
    Si[2, 2] = (a * d - b * b) / det
    return math.log(det)


@njit(cache=True, error_model="numpy")
def _slot_S(H, P, Rk, add, S):  # pragma: no cover - compiled
    for r in range(3):
        for q in range(3):
            acc = Rk[r, q]
            for a in range(2):
                for c in range(2):
                    acc += H[r, a] * P[a, c] * H[q, c]
            S[r, q] = acc
    for r in range(3):
        S[r, r] += add[r]


@njit(cache=True, error_model="numpy")
def gate_reports(zp_s, H_s, P_s, R_s, zp_r, H_r, P_r, R_r, c_r, active, add_var, z, z_ok, gate, ll,
                 srr):  # pragma: no cover - compiled
    """Gate and score every (slot, report) pair of every problem.

    Static slots: zp_s (B*Ps, 3), H_s (B*Ps, 3, 2), P_s (B*Ps, 2, 2), R_s (B*Ps, 3, 3); road slots
    per IMM model: zp_r (B*Pm, Mo, 3), H_r, P_r, R_r, c_r (B*Pm, Mo); active (B, Ps + Pm);
    add_var (B, 3) the bias share of S; z (B, J, 3), z_ok (B, J); gate: chi-square threshold.
    Outputs ll (B, Ps + Pm, J): log-likelihood ln sum_m c_m N(y; 0, S_m), -inf outside the gate;
    srr (B, Ps + Pm): the range-rate innovation variance (the first model's for road slots).
    """
    B, P, J = ll.shape
    Ps = zp_s.shape[0] // B
    Pm = P - Ps
    Mo = c_r.shape[1]
    S = np.empty((3, 3))
    Si = np.empty((Mo, 3, 3))
    lds = np.empty(Mo)
    y = np.empty(3)
    zpm = np.empty((Mo, 3))
    cm = np.empty(Mo)
    log2pi3 = 3.0 * math.log(2.0 * math.pi)
    for b in range(B):
        for p in range(P):
            for j in range(J):
                ll[b, p, j] = -np.inf
            srr[b, p] = np.nan
            if not active[b, p]:
                continue
            if p < Ps:
                i = b * Ps + p
                _slot_S(H_s[i], P_s[i], R_s[i], add_var[b], S)
                srr[b, p] = S[2, 2]
                lds[0] = _inv3(S, Si[0])
                for a in range(3):
                    zpm[0, a] = zp_s[i, a]
                cm[0] = 1.0
                nm = 1
            else:
                i = b * Pm + (p - Ps)
                for m in range(Mo):
                    _slot_S(H_r[i, m], P_r[i, m], R_r[i, m], add_var[b], S)
                    if m == 0:
                        srr[b, p] = S[2, 2]
                    lds[m] = _inv3(S, Si[m])
                    for a in range(3):
                        zpm[m, a] = zp_r[i, m, a]
                    cm[m] = max(c_r[i, m], 1e-300)
                nm = Mo
            srange = math.sqrt(gate / Si[0, 0, 0]) if Si[0, 0, 0] > 0 else np.inf  # loose range bound
            for j in range(J):
                if not z_ok[b, j]:
                    continue
                if abs(z[b, j, 0] - zpm[0, 0]) > 3.0 * srange + 1.0:
                    continue
                best = np.inf
                lmax = -np.inf
                tot = 0.0
                for m in range(nm):
                    if lds[m] == -np.inf:
                        continue
                    for a in range(3):
                        y[a] = z[b, j, a] - zpm[m, a]
                    y[1] = kernels._wrap(y[1])
                    d2 = 0.0
                    for a in range(3):
                        for c in range(3):
                            d2 += y[a] * Si[m, a, c] * y[c]
                    best = min(best, d2)
                    lm = math.log(cm[m]) - 0.5 * (d2 + lds[m] + log2pi3)
                    if lm > lmax:
                        tot = tot * math.exp(lmax - lm) + 1.0 if lmax > -np.inf else 1.0
                        lmax = lm
                    else:
                        tot += math.exp(lm - lmax)
                if best <= gate:
                    ll[b, p, j] = lmax + math.log(tot)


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


# ---------------------------------------------------------------------------------------------


def beta_density(per_km2: float, range_m, mdv_mps: float):
    """Reports per m rad (m/s) in measurement space from a density per km^2 of ground, at slant
    range r: lambda r / (2 (v_max - MDV)) (ground area dA = r dr dtheta; the range-rates of false
    reports spread over MDV < |v| < v_max, core.simulation.false_alarms)."""
    width = 2.0 * max(FALSE_ALARM_MAX_RANGE_RATE_MPS - mdv_mps, 1.0)
    return per_km2 * 1e-6 * np.asarray(range_m) / width


def _static_footprint(world: World, meas: Measurements, sigma_b):
    """(R, Ts, 2, 2) prior bias footprint summed over the sensors at each surveyed location:
    how far a static track (located from biased reports) may sit from its surveyed point."""
    si = world.static_index
    k_mid = world.dwell_t_s.size // 2
    out = np.zeros((meas.n_runs, si.size, 2, 2))
    if si.size == 0:
        return out
    X, _ = world.frame.ground(meas.survey_en_m[:, si])
    for s in range(world.n_sensors):  # two or three sensors
        ks = np.flatnonzero(world.dwell_sensor == s)
        k = ks[np.argmin(np.abs(ks - k_mid))] if ks.size else k_mid
        J = bias_ground_jacobian(X, world.sensor_ecef[k], world.sensor_R_enu_ecef[k], world.frame)
        out += J @ np.diag(sigma_b**2) @ np.swapaxes(J, -1, -2)
    return out


def run_tracker(world: World, meas: Measurements, scn, modes, association: str, covariance_runs: int = 1,
                progress=None):
    """Run every mode with measurement-driven tracking (``gnn`` or ``mht``); see the module docstring.

    Returns an ``engine.EstimationResult`` whose per-target arrays come from the track-to-truth
    assignment, with ``tracker`` holding the tracker's own results (see :func:`_tracker_extras`).
    """
    from core.estimation.engine import EstimationResult, filter_parameters, road_table

    if association not in ("gnn", "mht"):
        raise ValueError(f"association {association!r}: the tracker runs 'gnn' or 'mht'")
    mht = association == "mht"
    t_start = time.perf_counter()
    modes = tuple(modes)
    K, R, T, S = world.dwell_t_s.size, meas.n_runs, world.n_targets, world.n_sensors
    L, Mo = len(modes), 2
    B = L * R
    Rc = min(covariance_runs, R)
    frame = world.frame
    table = road_table(world)
    W = table.count.size
    si, mi = world.static_index, world.mover_index
    trk, det = scn.tracker, scn.detection
    F = trk.max_tracks
    leaves = trk.mht_max_leaves if mht else 1
    Ps, Pm = F * leaves, F * leaves
    P = Ps + Pm
    N = trk.mht_n_scan if mht else 1
    Pi_sw, q, R_meas, sigma_b, tau_b = filter_parameters(scn)
    R2 = R_meas[:2, :2]
    sig_b2 = sigma_b**2
    # a conservative R for gating a new track's road: the noise plus the prior bias
    R_gate = R_meas.copy()
    R_gate[0, 0] += sig_b2[3] + sig_b2[:3].mean()
    R_gate[1, 1] += sig_b2[4]
    gate = float(chi2.ppf(trk.gate_probability, 3))
    gate1 = float(chi2.ppf(trk.gate_probability, 1))
    snap_gate = float(chi2.ppf(0.999, 2))
    pd = det.probability  # one Pd for the tracker: it cannot tell the classes apart
    ln_pd, ln_miss = math.log(pd), math.log(max(1.0 - pd, 1e-6))
    fa_density = max(det.false_alarm_density_per_km2, MIN_FALSE_ALARM_DENSITY_PER_KM2)
    init_static_k = 3.0 if mht else 2.0
    n_roads_init = trk.init_road_candidates if mht else 1
    feedback = trk.static_fiducial_tracks == "bias_corrected"

    lanes = ModeLanes.of(modes)
    unbiased, inflate, est_lane = lanes.unbiased, lanes.inflate, lanes.estimates
    est_idx = np.flatnonzero(est_lane)
    Le = est_idx.size
    Ne = Le * R
    fid_surv = np.array(["surveyed" in m.fiducials for m in modes])
    fid_nonsurv = np.array(["non_surveyed" in m.fiducials for m in modes])
    fid_tracks = np.array(["tracks" in m.fiducials for m in modes])
    n_used = scn.fiducials.static_movers_used
    P_survey = np.eye(2) * scn.fiducials.survey_sigma_m**2
    survey_en = meas.survey_en_m[:, si[:n_used]]  # (R, U, 2) the surveyed locations known
    Xsv_all, _, Jsv_all = frame.ground(survey_en, jacobian=True)
    foot = _static_footprint(world, meas, sigma_b)[:, :n_used]  # (R, U, 2, 2)
    lane_of = np.repeat(np.arange(L), R)
    run_of = np.tile(np.arange(R), L)

    # --- slot pools: static slots [0, Ps), road slots [Ps, P)
    xs = np.zeros((B * Ps, 2))
    Pcs = np.tile(np.eye(2), (B * Ps, 1, 1))
    xr = np.zeros((B * Pm, Mo, 2))
    Pr = np.tile(np.eye(2), (B * Pm, Mo, 1, 1))
    mu = np.full((B * Pm, Mo), 0.5)
    xc = np.zeros((B * Pm, 2))
    Pc = np.tile(np.eye(2), (B * Pm, 1, 1))
    row_c = np.zeros((B * Pm, 13))
    c_r = np.zeros((B * Pm, Mo))
    zp_r = np.zeros((B * Pm, Mo, 3))
    H_r = np.zeros((B * Pm, Mo, 3, 2))
    Rm_r = np.zeros((B * Pm, Mo, 3, 3))
    zp_s = np.zeros((B * Ps, 3))
    H_s = np.zeros((B * Ps, 3, 2))
    Rm_s = np.zeros((B * Ps, 3, 3))
    infl_m = np.repeat(inflate[lane_of], Pm)
    infl_s = np.repeat(inflate[lane_of], Ps)
    active = np.zeros((B, P), bool)
    family = np.full((B, P), -1, np.int64)
    score = np.zeros((B, P))
    report = np.full((B, P), -1, np.int64)
    hist = np.full((B, P, N), -1, np.int64)
    road_key = np.full((B, P), -1, np.int64)
    # --- families (tracks)
    f_active = np.zeros((B, F), bool)
    f_uid = np.full((B, F), -1, np.int64)
    f_status = np.zeros((B, F), np.int64)
    f_bits = np.zeros((B, F), np.uint64)
    f_chances = np.zeros((B, F), np.int64)
    f_misses = np.zeros((B, F), np.int64)
    f_best = np.full((B, F), -1, np.int64)
    f_amb = np.zeros((B, F), bool)
    f_sv = np.full((B, F), -1, np.int64)  # surveyed location taken (-1: none)
    Wst = trk.static_window
    f_rv = np.zeros((B, F, Wst))
    f_rvar = np.ones((B, F, Wst))
    f_rn = np.zeros((B, F), np.int64)
    f_born = np.zeros((B, F), np.int64)
    next_uid = np.zeros(B, np.int64)

    xb = np.zeros((L, R, S, N_BIAS))
    Pb = np.broadcast_to(np.diag(sig_b2), (L, R, S, N_BIAS, N_BIAS)).copy()
    tb_last = np.full(S, world.dwell_t_s[0])
    ou_cache: dict = {}
    p_gate = trk.fiducial_gate_probability
    fiducial_gate = np.inf if p_gate >= 1.0 else float(-2.0 * np.log1p(-p_gate))
    nis_e, nused_e, nees_e = np.empty(Ne), np.empty(Ne, np.int64), np.empty(Ne)
    bias_true_e = np.ascontiguousarray(np.broadcast_to(
        meas.bias_true[np.arange(K), :, world.dwell_sensor][:, None], (K, Le, R, N_BIAS)).reshape(K, Ne, N_BIAS))

    out_en = np.full((K, L, R, T, 2), np.nan)
    out_ven = np.zeros((K, L, R, T, 2))
    out_Pen = np.full((K, L, Rc, T, 2, 2), np.nan)
    out_valid = np.zeros((K, L, R, T), bool)
    out_mu = np.full((K, L, Rc, T), np.nan)
    out_b = np.empty((K, L, R, S, N_BIAS))
    out_bs = np.empty((K, L, R, S, N_BIAS))
    out_bP = np.empty((K, L, Rc, S, N_BIAS, N_BIAS))
    out_nees = np.full((K, L, R), np.nan)
    out_nf = np.zeros((K, L, R), int)
    out_nis = np.full((K, L, R), np.nan)
    # tracker figures
    F_fa = meas.false_z.shape[2]
    J = T + F_fa
    rep_track = np.full((K, B, J), -1, np.int32)        # track (uid) of each report in the best hypothesis
    tgt_track = np.full((K, B, T), -1, np.int32)        # track assigned to each target
    n_confirmed = np.zeros((K, B), np.int32)
    n_false_conf = np.zeros((K, B), np.int32)            # confirmed tracks assigned to no target
    gospa_k = {name_: np.full((K, B), np.nan) for name_ in ("gospa_m", "localisation_m", "missed", "false", "ospa_m")}
    fid_log = []                                          # (k, problem, uid, report label, kind)
    view_en = np.full((K, L, F, 2), np.nan, np.float32)  # run 0: every track's position, for the map
    view_status = np.zeros((K, L, F), np.int8)
    view_uid = np.full((K, L, F), -1, np.int32)
    dropped = np.zeros(B, np.int64)  # per problem

    t_prev = world.dwell_t_s[0]
    t_step = {"predict": 0.0, "gate": 0.0, "associate": 0.0, "update": 0.0, "manage": 0.0, "bias": 0.0, "output": 0.0}
    mover_truth = world.truth_en_m[:, mi]
    splits = road_splits(table) if mht else None
    box_lo = np.array([table.en[o:o + c].min(axis=0)
                       for o, c in zip(table.offset, table.count, strict=True)]).reshape(W, 2)
    box_hi = np.array([table.en[o:o + c].max(axis=0)
                       for o, c in zip(table.offset, table.count, strict=True)]).reshape(W, 2)
    prev_col = np.full((B, T), -1, np.int64)
    prev_uid = np.full((B, T), -1, np.int64)
    for k in range(K):  # the hot loop: over dwells only
        s = int(world.dwell_sensor[k])
        t = float(world.dwell_t_s[k])
        Xs, Vs, Rs = world.sensor_ecef[k], world.sensor_vel_ecef[k], world.sensor_R_enu_ecef[k]
        dt = t - t_prev
        t_prev = t
        t0 = time.perf_counter()
        xb_s, Pb_s = bias_predict(xb[:, :, s], Pb[:, :, s], t - tb_last[s], sigma_b, tau_b, ou_cache)
        tb_last[s] = t
        b_use = np.where(est_lane[:, None, None], xb_s, 0.0).reshape(B, N_BIAS)
        Pb_use = np.where(est_lane[:, None, None, None], Pb_s, 0.0).reshape(B, N_BIAS, N_BIAS)
        if mht and splits.s_m.size:  # junctions: a branch onto each road that parts from a leaf's
            dropped += _branch_at_junctions(splits, dt, active, family, score, report, hist, road_key, Ps,
                                            xr, Pr, mu, xc, Pc, row_c)
        # the compiled steps on the occupied slots only (gathered, then written back)
        ar = np.flatnonzero(active[:, Ps:])  # flat road slots
        road_f = np.maximum(road_key[:, Ps:], 0).reshape(-1)
        if ar.size:
            xr_a, Pr_a, mu_a = xr[ar], Pr[ar], mu[ar]
            c_a, zp_a, H_a, Rm_a = c_r[ar], zp_r[ar], H_r[ar], Rm_r[ar]
            kernels.road_predict(xr_a, Pr_a, mu_a, Pi_sw, dt, q, road_f[ar], table._stacked, table.offset,
                                 table.count, table.length_m, table.ds_m, Xs, Rs, Vs, b_use[ar // Pm], infl_m[ar],
                                 sig_b2, R_meas, c_a, zp_a, H_a, Rm_a)
            xr[ar], Pr[ar], mu[ar], c_r[ar], zp_r[ar], H_r[ar], Rm_r[ar] = xr_a, Pr_a, mu_a, c_a, zp_a, H_a, Rm_a
        a_s = np.flatnonzero(active[:, :Ps])
        if a_s.size:
            zp_a, H_a, Rm_a = zp_s[a_s], H_s[a_s], Rm_s[a_s]
            b_s = b_use[a_s // Ps] if feedback else np.zeros((a_s.size, N_BIAS))
            kernels.static_predict(xs[a_s], frame.origin_ecef, frame.R_enu_ecef, frame._grid_params,
                                   frame.terrain.heights_m, Xs, Rs, Vs, b_s, infl_s[a_s], sig_b2, R_meas,
                                   zp_a, H_a, Rm_a)
            zp_s[a_s], H_s[a_s], Rm_s[a_s] = zp_a, H_a, Rm_a
        t1 = time.perf_counter()

        # -- the dwell's reports, as each lane sees them
        zb, zok_r, label_r = meas.dwell_reports(k, biased=True)
        zu, _, _ = meas.dwell_reports(k, biased=False)
        z = np.where(unbiased[lane_of][:, None, None], zu[run_of], zb[run_of])  # (B, J, 3)
        z = np.nan_to_num(z)
        z_ok = zok_r[run_of]
        r_slant = np.maximum(z[..., 0], 1.0)
        ln_beta = np.log(beta_density(fa_density, r_slant, det.mdv_mps))
        # the bias share of S (first order): range and azimuth variances added
        r_h = np.maximum(r_slant.mean(axis=1), 1.0)
        add_var = np.zeros((B, 3))
        add_var[:, 0] = Pb_use[:, 3, 3] + np.trace(Pb_use[:, :3, :3], axis1=1, axis2=2) / 3.0
        add_var[:, 1] = Pb_use[:, 4, 4] + (Pb_use[:, 0, 0] + Pb_use[:, 1, 1]) / (2.0 * r_h**2)
        ll = np.empty((B, P, J))
        srr = np.empty((B, P))
        gate_reports(zp_s, H_s, Pcs, Rm_s, zp_r, H_r, Pr, Rm_r, c_r, active, add_var, z, z_ok, gate, ll, srr)
        t2 = time.perf_counter()

        # -- association
        rid = k * J
        if mht:
            src = np.empty((B, P), np.int64)
            mht_branch(ll, active, family, score, report, hist, road_key, z_ok, ln_pd, ln_miss,
                       ln_beta, rid, Ps, trk.mht_max_leaves + 1, src, dropped)
            bq, pq = np.nonzero(src >= 0)
            if bq.size:  # children take their parent's predicted state
                ps_ = src[bq, pq]
                st = pq < Ps
                if st.any():
                    a_, b_ = bq[st] * Ps + pq[st], bq[st] * Ps + ps_[st]
                    xs[a_], Pcs[a_], zp_s[a_], H_s[a_], Rm_s[a_] = xs[b_], Pcs[b_], zp_s[b_], H_s[b_], Rm_s[b_]
                rd = ~st
                if rd.any():
                    a_, b_ = bq[rd] * Pm + pq[rd] - Ps, bq[rd] * Pm + ps_[rd] - Ps
                    xr[a_], Pr[a_], mu[a_], c_r[a_] = xr[b_], Pr[b_], mu[b_], c_r[b_]
                    zp_r[a_], H_r[a_], Rm_r[a_] = zp_r[b_], H_r[b_], Rm_r[b_]
                    xc[a_], Pc[a_], row_c[a_] = xc[b_], Pc[b_], row_c[b_]
                ll_src = ll[bq, ps_]
                ll[bq, pq] = ll_src
                srr[bq, pq] = srr[bq, ps_]
        else:
            cost = -(ln_pd + ll - ln_beta[:, None, :])
            assign = assign_batch(cost, active, z_ok, unassigned_cost=np.full((B, P), -ln_miss))
            report = np.where(active, assign, -1)
            score = score + np.where(active, np.where(report >= 0,
                                                      ln_pd + np.take_along_axis(ll, np.maximum(report, 0)[..., None],
                                                                                 axis=2)[..., 0]
                                                      - np.take_along_axis(ln_beta, np.maximum(report, 0), axis=1),
                                                      ln_miss), 0.0)
        t3 = time.perf_counter()

        # -- filter updates with the assigned reports
        upd = active & (report >= 0)
        zs = np.take_along_axis(z, np.maximum(report, 0)[..., None], axis=1)  # (B, P, 3)
        u_s = upd[:, :Ps].reshape(-1).copy()
        u_m = upd[:, Ps:].reshape(-1).copy()
        road_f = np.maximum(road_key[:, Ps:], 0).reshape(-1)
        ar = np.flatnonzero(active[:, Ps:])
        if ar.size:
            xr_a, Pr_a, mu_a, xc_a, Pc_a, row_a = xr[ar], Pr[ar], mu[ar], xc[ar], Pc[ar], row_c[ar]
            kernels.road_update(xr_a, Pr_a, mu_a, c_r[ar], zp_r[ar], H_r[ar], Rm_r[ar], zs[:, Ps:].reshape(-1, 3)[ar],
                                u_m[ar], road_f[ar], table._stacked, table.offset, table.count, table.length_m,
                                table.ds_m, xc_a, Pc_a, row_a)
            xr[ar], Pr[ar], mu[ar], xc[ar], Pc[ar], row_c[ar] = xr_a, Pr_a, mu_a, xc_a, Pc_a, row_a
        kernels.static_update(xs, Pcs, zp_s, H_s, Rm_s, zs[:, :Ps].reshape(-1, 3), u_s)
        t4 = time.perf_counter()

        # -- global hypothesis (mht) and track management
        if mht:
            mht_select(active, family, score, report, hist, road_key, f_active, trk.mht_hypotheses,
                       trk.mht_prune_log_ratio, trk.mht_ambiguity_log_ratio, trk.mht_max_leaves, rid,
                       max(0, k - N + 1) * J, J, MAX_ENUMERATED, f_best, f_amb)
        else:
            f_best[:] = -1
            bb, pp = np.nonzero(active)
            f_best[bb, family[bb, pp]] = pp
            f_amb[:] = False
        has_best = f_best >= 0
        best_p = np.maximum(f_best, 0)
        best_rep = np.where(has_best, np.take_along_axis(report, best_p, axis=1), -1)  # (B, F)
        # shared-gate ambiguity on the best leaves
        in_gate = np.take_along_axis(ll, best_p[..., None], axis=1) > -np.inf  # (B, F, J)
        in_gate &= (f_active & has_best)[..., None]
        f_amb |= ambiguous_tracks(in_gate, best_rep)
        # static recognition: range-rate residuals of the static best leaves
        st_upd = has_best & (best_rep >= 0) & (f_best < Ps) & f_active
        if st_upd.any():
            bb, ff = np.nonzero(st_upd)
            pp = f_best[bb, ff]
            v = z[bb, best_rep[bb, ff], 2] - zp_s[bb * Ps + pp, 2]
            slot = f_rn[bb, ff] % Wst
            f_rv[bb, ff, slot] = v
            f_rvar[bb, ff, slot] = srr[bb, pp]
            f_rn[bb, ff] += 1
        hit = has_best & (best_rep >= 0)
        f_status, f_bits, f_chances, f_misses = update_status(
            f_status, f_bits, f_chances, f_misses, hit, f_active, trk.confirm_m, trk.confirm_n, trk.delete_misses)
        # a family without leaves is gone too
        has_leaf = np.zeros((B, F), bool)
        bb, pp = np.nonzero(active)
        has_leaf[bb, family[bb, pp]] = True
        gone = f_active & ((f_status == FREE) | ~has_leaf)
        if gone.any():
            kill = gone[np.arange(B)[:, None], np.maximum(family, 0)] & active
            active &= ~kill
            f_active &= ~gone
            f_status[gone] = FREE
            f_best[gone] = -1
            f_sv[gone] = -1
        # the reports a track took in the best hypothesis
        bb, ff = np.nonzero(f_active & (f_best >= 0) & (best_rep >= 0))
        rep_track[k, bb, best_rep[bb, ff]] = f_uid[bb, ff]
        # a report that some kept branch took does not start a track (it would duplicate that one)
        used_rep = np.zeros((B, J), bool)
        bb, pp = np.nonzero(active & (report >= 0))
        used_rep[bb, report[bb, pp]] = True

        # -- initiation from the reports no track took
        nb_, nj_ = np.nonzero(z_ok & ~used_rep)
        if nb_.size:
            zn = z[nb_, nj_]
            bias_n = b_use[nb_]
            # static candidates are located without the bias estimate unless they feed back:
            # those reports are located twice, in one call
            corr = est_lane[lane_of[nb_]] & (not feedback)
            n_corr = int(corr.sum())
            en_both = ground_from_measurement(np.concatenate([zn, zn[corr]]),
                                              np.concatenate([bias_n, np.zeros((n_corr, N_BIAS))]), Xs, Rs, frame)
            en_m = en_both[:nb_.size]
            en_s = en_m
            if n_corr:
                en_s = en_m.copy()
                en_s[corr] = en_both[nb_.size:]
            R_eff = np.where(inflate[lane_of[nb_]][:, None, None], R_gate, R_meas)
            Pen0 = horizontal_covariance_from_measurement(zn, R_eff, Xs, Rs, frame)
            Pgate = horizontal_covariance_from_measurement(zn, R_gate, Xs, Rs, frame) + Pb_gate(Pb_use[nb_], zn)
            # static candidate: the range-rate of the ground there
            X0, _ = frame.ground(en_s)
            rr0 = measure(X0, np.zeros_like(X0), Xs, Rs, Vs, np.zeros((1, N_BIAS)))[..., 2]
            is_st = np.abs(zn[:, 2] - rr0) <= init_static_k * scn.noise.range_rate_sigma_mps
            # road candidates: the nearest points of every road, within the gate across it
            cand_d2 = np.full((nb_.size, W), np.inf)
            cand_s = np.zeros((nb_.size, W))
            reach = np.sqrt(gate1 * np.linalg.eigvalsh(Pgate)[:, -1])
            near_all = np.all((en_m[:, None] > box_lo - reach[:, None, None])
                              & (en_m[:, None] < box_hi + reach[:, None, None]), axis=2)  # (n, W)
            for w in np.flatnonzero(near_all.any(axis=0)):  # the roads near a new report (vectorised over reports)
                lo = table.offset[w]
                near = near_all[:, w]
                idx = np.flatnonzero(near)
                d, i = table._tree(w).query(en_m[idx])
                tan = table.tangent_en[lo + i]
                nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
                off = np.einsum("ni,ni->n", en_m[idx] - table.en[lo + i], nrm)
                var = np.einsum("ni,nij,nj->n", nrm, Pgate[idx], nrm)
                d2 = off**2 / var
                ok = d2 <= gate1
                cand_d2[idx[ok], w] = d2[ok]
                cand_s[idx[ok], w] = i[ok] * table.ds_m
            order = np.argsort(cand_d2, axis=1, kind="stable")[:, :n_roads_init]  # ties: the lower road index
            ok_road = np.take_along_axis(cand_d2, order, axis=1) < np.inf
            if not mht:  # gnn: one leaf: static when a candidate, else the nearest road
                ok_road &= ~is_st[:, None]
            want = is_st | ok_road.any(axis=1)
            # families
            free_f = ~f_active
            fslot = allocate(free_f, nb_, want)
            got = fslot >= 0
            dropped += np.bincount(nb_[want & ~got], minlength=B)
            g = np.flatnonzero(got)
            if g.size:
                bf, ff = nb_[g], fslot[g]
                f_active[bf, ff] = True
                f_uid[bf, ff] = next_uid[bf] + np.arange(g.size) - np.searchsorted(bf, bf)  # per problem, in order
                np.add.at(next_uid, bf, 1)
                f_status[bf, ff] = TENTATIVE
                f_bits[bf, ff] = 1
                f_chances[bf, ff] = 1
                f_misses[bf, ff] = 0
                f_best[bf, ff] = -1
                f_amb[bf, ff] = True
                f_sv[bf, ff] = -1
                f_rn[bf, ff] = 0
                f_born[bf, ff] = k
                s0 = np.log(pd * trk.new_target_density_per_km2 / fa_density)  # ln(Pd beta_NT / beta_FA)
                rep_track[k, bf, nj_[g]] = f_uid[bf, ff]
                # static leaves
                free_s = ~active[:, :Ps]
                sl = allocate(free_s, bf, is_st[g])
                gs = np.flatnonzero(sl >= 0)
                if gs.size:
                    b2, p2, n2 = bf[gs], sl[gs], g[gs]
                    _start_leaf(active, family, score, report, hist, road_key, b2, p2, ff[gs], s0,
                                nj_[n2] + rid, nj_[n2], -1)
                    fl = b2 * Ps + p2
                    xs[fl] = en_s[n2]
                    Pcs[fl] = Pen0[n2]
                    zp_s[fl] = zn[n2]
                    f_best[b2, ff[gs]] = p2
                # road leaves, nearest road first
                for c in range(order.shape[1]):  # up to init_road_candidates
                    need = ok_road[g, c]
                    free_r = ~active[:, Ps:]
                    sl = allocate(free_r, bf, need)
                    gr = np.flatnonzero(sl >= 0)
                    if not gr.size:
                        continue
                    b2, p2, n2 = bf[gr], sl[gr] + Ps, g[gr]
                    w2 = order[n2, c]
                    _start_leaf(active, family, score, report, hist, road_key, b2, p2, ff[gr], s0,
                                nj_[n2] + rid, nj_[n2], w2)
                    fl = b2 * Pm + p2 - Ps
                    s_0 = cand_s[n2, w2]
                    Xr, dXr, d2Xr, e0, tan0 = table.evaluate(w2, s_0)
                    zr0 = measure(Xr, np.zeros_like(Xr), Xs, Rs, Vs, np.zeros((1, N_BIAS)))[..., 2]
                    gain = measure(Xr, dXr / np.linalg.norm(dXr, axis=1, keepdims=True), Xs, Rs, Vs,
                                   np.zeros((1, N_BIAS)))[..., 2] - zr0
                    v0 = np.where(np.abs(gain) > 0.2, (zn[n2, 2] - zr0) / np.where(np.abs(gain) > 0.2, gain, 1.0), 0.0)
                    sv = np.where(np.abs(gain) > 0.2,
                                  np.minimum(scn.noise.range_rate_sigma_mps / np.maximum(np.abs(gain), 1e-3),
                                             trk.initial_speed_sigma_mps), trk.initial_speed_sigma_mps)
                    var_s = np.einsum("ni,nij,nj->n", tan0, Pen0[n2], tan0)
                    xi = np.stack([s_0, v0], axis=-1)
                    Pi0 = np.zeros((gr.size, 2, 2))
                    Pi0[:, 0, 0] = var_s
                    Pi0[:, 1, 1] = sv**2
                    xr[fl] = xi[:, None]
                    Pr[fl] = Pi0[:, None]
                    mu[fl] = 0.5
                    xc[fl] = xi
                    Pc[fl] = Pi0
                    row_c[fl] = np.concatenate([Xr, dXr, d2Xr, e0, tan0], axis=-1)
                    nobest = f_best[b2, ff[gr]] < 0
                    f_best[b2[nobest], ff[gr][nobest]] = p2[nobest]

        # -- fiducials
        conf = f_active & (f_status == CONFIRMED) & (f_best >= 0) & (best_rep >= 0) & ~f_amb
        best_p = np.maximum(f_best, 0)
        is_static_leaf = f_best < Ps
        recognised = recognised_static(np.moveaxis(f_rv, -1, 0), np.sqrt(np.moveaxis(f_rvar, -1, 0)),
                                       np.broadcast_to(f_rn >= Wst, (Wst, B, F)), Wst, 3.0, STATIC_MAX_SPEED_MPS)
        static_track = f_active & (f_status == CONFIRMED) & is_static_leaf & (f_best >= 0) & recognised
        if n_used and fid_surv.any():
            _snap_surveyed(f_sv, static_track, xs, Pcs, Ps, best_p, survey_en, foot, P_survey, snap_gate,
                           run_of, lane_of, fid_surv)
        t6 = time.perf_counter()
        if Le:
            eb = (lane_of[:, None] == est_idx[None, :]).any(axis=1)  # problems of estimating lanes
            eb_i = np.flatnonzero(eb)
            use_f = conf[eb_i] & (
                (static_track[eb_i] & ((fid_surv[lane_of[eb_i]][:, None] & (f_sv[eb_i] >= 0))
                                       | (fid_nonsurv[lane_of[eb_i]][:, None]
                                          & _oldest(static_track[eb_i], f_uid[eb_i], n_used))))
                | (~is_static_leaf[eb_i] & fid_tracks[lane_of[eb_i]][:, None]))
            use = np.zeros((Ne, P), bool)
            bb, ff = np.nonzero(use_f)
            use[bb, f_best[eb_i][bb, ff]] = True
            surveyed_slot = np.zeros((Ne, Ps), bool)
            Xsv = np.zeros((Ne, Ps, 3))
            Jsv = np.zeros((Ne, Ps, 3, 2))
            sv_ok = use_f & is_static_leaf[eb_i] & (f_sv[eb_i] >= 0) & fid_surv[lane_of[eb_i]][:, None]
            bb2, ff2 = np.nonzero(sv_ok)
            if bb2.size:
                pp2 = f_best[eb_i][bb2, ff2]
                surveyed_slot[bb2, pp2] = True
                rr_ = run_of[eb_i][bb2]
                Xsv[bb2, pp2] = Xsv_all[rr_, f_sv[eb_i][bb2, ff2]]
                Jsv[bb2, pp2] = Jsv_all[rr_, f_sv[eb_i][bb2, ff2]]
            xb_e = xb_s[est_idx].reshape(Ne, N_BIAS).copy()
            Pb_e = Pb_s[est_idx].reshape(Ne, N_BIAS, N_BIAS).copy()
            kernels.bias_step(xb_e, Pb_e, xs.reshape(B, Ps, 2)[eb_i], Pcs.reshape(B, Ps, 2, 2)[eb_i], surveyed_slot,
                              Xsv, Jsv, P_survey, row_c.reshape(B, Pm, 13)[eb_i],
                              Pc.reshape(B, Pm, 2, 2)[eb_i][..., 0, 0], zs[eb_i], use, frame.origin_ecef,
                              frame.R_enu_ecef, frame._grid_params,
                              frame.terrain.heights_m, Xs, Rs, Vs, R2, bias_true_e[k], nis_e, nused_e, nees_e,
                              fiducial_gate)
            xb_s = xb_s.copy()
            Pb_s = Pb_s.copy()
            xb_s[est_idx] = xb_e.reshape(Le, R, N_BIAS)
            Pb_s[est_idx] = Pb_e.reshape(Le, R, N_BIAS, N_BIAS)
            out_nees[k, est_idx] = nees_e.reshape(Le, R)
            out_nis[k, est_idx] = nis_e.reshape(Le, R)
            out_nf[k, est_idx] = nused_e.reshape(Le, R)
            if bb.size:  # where the fiducials' reports came from (-1: a false report)
                gb = eb_i[bb]
                lab = label_r[run_of[gb], best_rep[gb, ff]]
                fid_log.append(np.stack([np.full(bb.size, k), gb, f_uid[gb, ff], lab,
                                         is_static_leaf[gb, ff].astype(np.int64)], axis=1))
        xb[:, :, s], Pb[:, :, s] = xb_s, Pb_s
        t7 = time.perf_counter()

        # -- outputs: every confirmed track, assigned to the true targets
        disp = np.where(f_best >= 0, f_best, _best_leaf(active, family, score, F))
        dp = np.maximum(disp, 0)
        is_st_d = dp < Ps
        fl_s = np.arange(B)[:, None] * Ps + np.minimum(dp, Ps - 1)
        fl_r = np.arange(B)[:, None] * Pm + np.clip(dp - Ps, 0, Pm - 1)
        en_f = np.where(is_st_d[..., None], xs[fl_s], row_c[fl_r, 9:11])
        ven_f = np.where(is_st_d[..., None], 0.0, row_c[fl_r, 11:13] * xc[fl_r, 1, None])
        shown = f_active & (disp >= 0)
        confirmed = shown & (f_status == CONFIRMED)
        truth = np.broadcast_to(world.truth_en_m[k], (B, T, 2))
        d = np.linalg.norm(truth[:, :, None, :] - en_f[:, None, :, :], axis=-1)  # (B, T, F)
        # continuity: a target's track of the last dwell counts at half its distance, so that
        # two tracks passing close by do not trade targets on noise (a metric artefact)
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
        lt, rt = lane_of[bt], run_of[bt]
        out_en[k, lt, rt, tt] = en_f[bt, fc]
        out_ven[k, lt, rt, tt] = ven_f[bt, fc]
        out_valid[k, lt, rt, tt] = True
        tgt_track[k, bt, tt] = f_uid[bt, fc]
        prev_col = col
        prev_uid = np.where(col >= 0, f_uid[np.arange(B)[:, None], np.maximum(col, 0)], -1)
        cov = rt < Rc
        if cov.any():
            bcv, fcv = bt[cov], fc[cov]
            pcv = dp[bcv, fcv]
            st_c = pcv < Ps
            Pst = Pcs[bcv * Ps + np.minimum(pcv, Ps - 1)]
            ir = bcv * Pm + np.clip(pcv - Ps, 0, Pm - 1)
            tanr = row_c[ir, 11:13]
            Prd = Pc[ir, 0, 0, None, None] * tanr[:, :, None] * tanr[:, None, :]
            out_Pen[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c[:, None, None], Pst, Prd)
            out_mu[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c, np.nan, mu[ir, 1])
        n_confirmed[k] = confirmed.sum(axis=1)
        assigned = np.zeros((B, F), bool)
        assigned[bt, fc] = True
        n_false_conf[k] = (confirmed & ~assigned).sum(axis=1)
        road_conf = confirmed & ~is_st_d
        g = gospa_batch(en_f, road_conf, mover_truth[k][None].repeat(B, 0), np.ones((B, mi.size), bool), GOSPA_CUTOFF_M)
        for name_, arr_ in gospa_k.items():
            arr_[k] = g[name_]
        r0 = run_of == 0
        view_en[k] = np.where(shown[r0][..., None], en_f[r0], np.nan)
        view_status[k] = np.where(shown[r0], f_status[r0], FREE)
        view_uid[k] = np.where(shown[r0], f_uid[r0], -1)
        out_b[k] = xb
        out_bs[k] = np.diagonal(Pb, axis1=-2, axis2=-1)
        out_bP[k] = Pb[:, :Rc]
        t8 = time.perf_counter()
        for name, dt_ in zip(t_step, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t6 - t4, t7 - t6, t8 - t7), strict=True):
            t_step[name] += dt_
        if progress is not None and (k % 25 == 24 or k == K - 1):
            progress(k + 1, K)

    np.sqrt(out_bs, out=out_bs)
    report_label = np.concatenate([np.broadcast_to(np.arange(T), (K, R, T)),
                                   np.full((K, R, F_fa), -1)], axis=2)
    report_label = np.where(np.concatenate([meas.detected, meas.false_valid], axis=2), report_label, -2)
    extras = _tracker_extras(association, modes, R, T, world, rep_track, report_label, tgt_track, n_confirmed,
                             n_false_conf, gospa_k, fid_log, view_en, view_status, view_uid, dropped, t_step)
    seconds = {"engine": time.perf_counter() - t_start, "target_steps": t_step["predict"] + t_step["update"]}
    seconds.update({f"tracker_{k_}": v for k_, v in t_step.items()})
    return EstimationResult(
        modes=modes, track_en=out_en, track_ven=out_ven, track_P_en=out_Pen, track_valid=out_valid,
        manoeuvre_prob=out_mu, bias_est=out_b, bias_sigma=out_bs, bias_P=out_bP,
        bias_nees=out_nees, bias_nis=out_nis, n_fiducials=out_nf, seconds=seconds, tracker=extras,
    )


def _branch_at_junctions(splits, dt, active, family, score, report, hist, road_key, Ps, xr, Pr, mu, xc, Pc, row_c):
    """MHT road branches: a road leaf whose track passes, in this time step, a point where
    another road that ran with its own parts from it (``roads.road_splits``) gets a sibling on
    that road, at the same distance from the split, with the same speed, covariance, score and
    report history (a junction, where the target may take either road). In place; returns
    the branches dropped for want of a free slot per problem (B,)."""
    B, Pm = active.shape[0], active.shape[1] - Ps
    bb, pp = np.nonzero(active[:, Ps:])
    if not bb.size:
        return np.zeros(B, np.int64)
    fl = bb * Pm + pp
    s0, v = xc[fl, 0], xc[fl, 1]
    w = road_key[bb, Ps + pp]
    item, ev = splits.crossed(w, s0, s0 + np.maximum(v, 0.0) * dt)
    if not item.size:
        return np.zeros(B, np.int64)
    bi = bb[item]
    free = ~active[:, Ps:]
    slot = allocate(free, bi, np.ones(item.size, bool))
    ok = slot >= 0
    bi_all = bi
    item, ev, bi, slot = item[ok], ev[ok], bi[ok], slot[ok]
    src, dst = fl[item], bi * Pm + slot
    shift = splits.other_s_m[ev] - splits.s_m[ev]  # arc length on the other road minus on this one
    xr[dst], Pr[dst], mu[dst], xc[dst], Pc[dst], row_c[dst] = xr[src], Pr[src], mu[src], xc[src], Pc[src], row_c[src]
    xr[dst, :, 0] += shift[:, None]
    xc[dst, 0] += shift
    ps, pd_ = Ps + pp[item], Ps + slot
    active[bi, pd_] = True
    family[bi, pd_] = family[bi, ps]
    score[bi, pd_] = score[bi, ps]
    report[bi, pd_] = report[bi, ps]
    hist[bi, pd_] = hist[bi, ps]
    road_key[bi, pd_] = splits.other[ev]
    return np.bincount(bi_all[~ok], minlength=B)


def Pb_gate(Pb_use, zn):
    """(n, 2, 2) ground covariance of a new report's location from the bias estimate's
    uncertainty, first order and isotropic (range and cross-range shares)."""
    rng = zn[:, 0]
    var_r = Pb_use[:, 3, 3] + np.trace(Pb_use[:, :3, :3], axis1=1, axis2=2) / 3.0
    var_c = Pb_use[:, 4, 4] * rng**2 + (Pb_use[:, 0, 0] + Pb_use[:, 1, 1]) / 2.0
    return np.maximum(var_r, var_c)[:, None, None] * np.eye(2)


def _start_leaf(active, family, score, report, hist, road_key, b, p, f, s0, rid, j, w):
    active[b, p] = True
    family[b, p] = f
    score[b, p] = s0
    report[b, p] = j
    hist[b, p] = -1
    hist[b, p, 0] = rid
    road_key[b, p] = w


def _best_leaf(active, family, score, F):
    """(B, F) each family's highest-scoring leaf (-1 for none)."""
    out = np.full((active.shape[0], F), -1, np.int64)
    bb, pp = np.nonzero(active)
    if not bb.size:
        return out
    order = np.lexsort((score[bb, pp], family[bb, pp], bb))  # ascending score: the last write wins
    out[bb[order], family[bb[order], pp[order]]] = pp[order]
    return out


def _oldest(static_track, uid, n):
    """(B', F) bool: the n oldest (lowest track number) recognised static tracks of each problem."""
    key = np.where(static_track, uid, np.iinfo(np.int64).max)
    rank = np.argsort(np.argsort(key, axis=1, kind="stable"), axis=1)
    return static_track & (rank < n)


def _snap_surveyed(f_sv, static_track, xs, Pcs, Ps, best_p, survey_en, foot, P_survey, gate, run_of, lane_of,
                   lane_surveyed):
    """A recognised static track within the gate of a surveyed location takes it (each location
    one track; in place on f_sv). The gate's covariance: track + survey + the prior bias footprint."""
    cand = static_track & (f_sv < 0) & lane_surveyed[lane_of][:, None]
    lost = (f_sv >= 0) & ~static_track
    f_sv[lost] = -1
    if not cand.any():
        return
    bb, ff = np.nonzero(cand)
    fl = bb * Ps + best_p[bb, ff]
    r = run_of[bb]
    dx = xs[fl][:, None, :] - survey_en[r]  # (n, U, 2)
    Sg = Pcs[fl][:, None] + P_survey + foot[r]
    d2 = np.einsum("nui,nuij,nuj->nu", dx, np.linalg.inv(Sg), dx)
    taken = np.zeros((f_sv.shape[0], survey_en.shape[1] + 1), bool)
    bt, ft = np.nonzero(f_sv >= 0)
    taken[bt, f_sv[bt, ft]] = True
    d2 = np.where(taken[bb, :-1], np.inf, d2)
    u = np.argmin(d2, axis=1)
    ok = d2[np.arange(bb.size), u] <= gate
    for i in np.flatnonzero(ok):  # the few tracks recognised at this dwell
        if not taken[bb[i], u[i]]:
            f_sv[bb[i], ff[i]] = u[i]
            taken[bb[i], u[i]] = True


def _tracker_extras(association, modes, R, T, world, rep_track, report_label, tgt_track, n_confirmed, n_false_conf,
                    gospa_k, fid_log, view_en, view_status, view_uid, dropped, t_step):
    """The tracker's own results, per mode (arrays (..., L, R, ...)):

    ``report_track`` (K, L, R, J) the track (number per mode and run) each report updated in the
    best global hypothesis, -1 none; ``report_label`` (K, R, J) its true target (-1 false,
    -2 no report); ``target_track`` (K, L, R, T) the track assigned to each target;
    ``purity`` (L, R) share of the reports of mover tracks (tracks whose most frequent source is a
    mover) from that mover; ``tracks_confirmed``, ``false_tracks`` (K, L, R); ``identity_switches``
    (L, R, T); ``gospa`` dict of (K, L, R) gospa_m, localisation_m, missed, false, ospa_m
    (metrics.gospa_batch) of the confirmed road tracks against the movers;
    ``fiducial_updates`` (L,) fiducial uses, ``fiducials_from_false_reports`` (L,) of them on a
    false report, ``fiducials_from_false_tracks`` (L,) on a track whose most frequent source is
    clutter; ``view_*`` run 0's tracks for the map; ``dropped`` branches or tracks without a slot.
    """
    from core.evaluation.metrics import identity_switches

    K, B, J = rep_track.shape
    L = len(modes)
    lab = np.broadcast_to(report_label[:, None], (K, L, R, J)).reshape(K, B, J)
    kb, bb, jj = np.nonzero(rep_track >= 0)
    uid = rep_track[kb, bb, jj].astype(np.int64)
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
    is_mover_trk &= ~world.is_static[np.maximum(maj_lab, 0)]
    num = np.bincount(b_of[is_mover_trk], weights=maj_cnt[is_mover_trk], minlength=B)
    den = np.bincount(b_of[is_mover_trk], weights=total[is_mover_trk], minlength=B)
    with np.errstate(invalid="ignore"):
        purity = (num / den).reshape(L, R)
    false_track = set((tk[maj_lab < 0]).tolist())
    fid = np.concatenate(fid_log) if fid_log else np.zeros((0, 5), np.int64)
    lane = fid[:, 1] // R
    fid_updates = np.bincount(lane, minlength=L)
    fid_false_rep = np.bincount(lane[fid[:, 3] < 0], minlength=L)
    fkey = fid[:, 1] * max(U, 1) + fid[:, 2]
    from_false = np.array([k_ in false_track for k_ in fkey.tolist()], bool) if fkey.size else np.zeros(0, bool)
    fid_false_trk = np.bincount(lane[from_false], minlength=L)
    sw = identity_switches(tgt_track.astype(np.int64)).reshape(L, R, T)
    return TrackerResult(
        association=association,
        report_track=rep_track.reshape(K, L, R, J),
        report_label=report_label,
        target_track=tgt_track.reshape(K, L, R, T),
        purity=purity,
        tracks_confirmed=n_confirmed.reshape(K, L, R),
        false_tracks=n_false_conf.reshape(K, L, R),
        identity_switches=sw,
        gospa=GospaSeries(**{name_: v.reshape(K, L, R) for name_, v in gospa_k.items()}),
        fiducial_updates=fid_updates,
        fiducials_from_false_reports=fid_false_rep,
        fiducials_from_false_tracks=fid_false_trk,
        fiducial_log=fid,
        view=TrackView(en=view_en, status=view_status, uid=view_uid),
        dropped=dropped.reshape(L, R).sum(axis=1),
        seconds=dict(t_step),
    )
