"""Fiducial selection (paper Sec. 4: only high-confidence tracks feed the bias filter).

A track is a fiducial at this dwell when it is confirmed, its leaf in the best global
hypothesis has a report, and it is not ambiguous. Static movers are recognised from their
tracks: a static track whose range-rate residual, averaged over its last ``static_window``
updates, is within 3 standard errors of zero and under 1 m/s. In the surveyed modes a
recognised static track within the 99.9 % gate of a surveyed location (track, survey and prior
bias covariances) takes that location (each location one track); the non-surveyed modes use
at most ``fiducials.static_movers_used`` recognised static tracks, the oldest first; ``tracks``
uses the confirmed road tracks.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.estimation.interfaces import FiducialBatch
from core.estimation.results import CONFIRMED
from core.kernels.bundles import ROW_WIDTH
from core.models.measurement import bias_ground_jacobian
from core.tracking.bundles import SnapCandidates, SurveyedFiducials, SurveyGate

STATIC_MAX_SPEED_MPS = 1.0
"""Largest mean radial speed of a track recognised as a static mover."""


def static_footprint(world, meas, sigma_b):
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


def oldest(static_track, uid, n):
    """(B', F) bool: the n oldest (lowest track number) recognised static tracks of each problem."""
    key = np.where(static_track, uid, np.iinfo(np.int64).max)
    rank = np.argsort(np.argsort(key, axis=1, kind="stable"), axis=1)
    return static_track & (rank < n)


@njit(cache=True, error_model="numpy")
def _snap_candidates(f_sv, static_track, lane_ok, xs, Pcs, f_best, survey, run_of,
                     candidates):  # pragma: no cover - compiled
    """The first half of ``snap_surveyed``: a track no longer static loses its location (in place
    on f_sv (B, F)); the candidates, recognised static tracks (static_track (B, F)) without a
    location in a problem whose lane is surveyed (lane_ok (B,)), in (problem, family) order into
    candidates (``SnapCandidates``: b, f, each one's offset dx (n, U, 2) = track - surveyed point
    (m) and gate covariance Sg (n, U, 2, 2) = track + survey + footprint (m^2), summed in that
    order). xs (B * Ps, 2), Pcs (B * Ps, 2, 2) the static slots; f_best (B, F); survey a
    ``SurveyGate`` (en (R, U, 2), footprint (R, U, 2, 2), P (2, 2)); run_of (B,). Returns the
    number of candidates n."""
    survey_en, foot, P_survey = survey
    cand_b, cand_f, dx, Sg = candidates
    B, F = f_sv.shape
    Ps = xs.shape[0] // B
    U = survey_en.shape[1]
    n = 0
    for b in range(B):
        for f in range(F):
            if not static_track[b, f]:
                if f_sv[b, f] >= 0:
                    f_sv[b, f] = -1
                continue
            if f_sv[b, f] >= 0 or not lane_ok[b]:
                continue
            fl = b * Ps + max(f_best[b, f], 0)
            r = run_of[b]
            cand_b[n] = b
            cand_f[n] = f
            for u in range(U):
                for i in range(2):
                    dx[n, u, i] = xs[fl, i] - survey_en[r, u, i]
                    for j in range(2):
                        Sg[n, u, i, j] = Pcs[fl, i, j] + P_survey[i, j] + foot[r, u, i, j]
            n += 1
    return n


@njit(cache=True, error_model="numpy")
def _snap_take(f_sv, cand_b, cand_f, d2, gate):  # pragma: no cover - compiled
    """The second half of ``snap_surveyed``: each candidate i (cand_b, cand_f (n,)) takes the
    nearest (d2 (n, U), its squared Mahalanobis distances) location not taken at the start of
    the dwell when within the gate, unless a candidate before it took that one this dwell (in
    place on f_sv (B, F)). Nearest as np.argmin: the first minimum, or the first NaN."""
    B, F = f_sv.shape
    n, U = d2.shape
    if U == 0:
        return
    taken = np.zeros((B, U), np.bool_)  # at the start of the dwell
    for b in range(B):
        for f in range(F):
            if f_sv[b, f] >= 0:
                taken[b, f_sv[b, f]] = True
    now = taken.copy()
    for i in range(n):
        b = cand_b[i]
        best, d_best = 0, np.inf if taken[b, 0] else d2[i, 0]
        if d_best == d_best:
            for u in range(1, U):
                d = np.inf if taken[b, u] else d2[i, u]
                if not d >= d_best:
                    best, d_best = u, d
                    if d != d:
                        break
        if d_best <= gate and not now[b, best]:
            f_sv[b, cand_f[i]] = best
            now[b, best] = True


def snap_surveyed(f_sv, static_track, xs, Pcs, Ps, best_p, survey_en, foot, P_survey, gate, run_of, lane_of,
                  lane_surveyed):
    """A recognised static track within the gate of a surveyed location takes it (each location
    one track; in place on f_sv). The gate's covariance: track + survey + the prior bias
    footprint. The bookkeeping is compiled (``_snap_candidates``, ``_snap_take``); the gate's
    distances are ``gate_distances`` on the candidates."""
    B, F = f_sv.shape
    U = survey_en.shape[1]
    cand_b = np.empty(B * F, np.int64)
    cand_f = np.empty(B * F, np.int64)
    dx = np.empty((B * F, U, 2))
    Sg = np.empty((B * F, U, 2, 2))
    n = _snap_candidates(f_sv, static_track, lane_surveyed[lane_of], xs, Pcs, best_p,
                         SurveyGate(survey_en, foot, np.ascontiguousarray(P_survey, float)), run_of,
                         SnapCandidates(cand_b, cand_f, dx, Sg))
    if n == 0:
        return
    _snap_take(f_sv, cand_b[:n], cand_f[:n], gate_distances(dx[:n], Sg[:n]), gate)


def inverse2(a00, a01, a10, a11):
    """The inverses of 2 x 2 matrices [[a00, a01], [a10, a11]] (arrays of one shape) by Gaussian
    elimination with partial pivoting (LAPACK's ``getf2`` / ``getrs`` steps for n = 2: rows swapped
    where |a10| > |a00|, the multiplier and the solves by the pivots' reciprocals), elementwise, so
    the same bits on every machine (NumPy's ``np.linalg.inv`` goes through the BLAS kernels the
    processor selects). ``fiducial_phase._inv2`` is the same arithmetic compiled; on the machine
    that wrote them both equal ``np.linalg.inv`` bit for bit. Returns (i00, i01, i10, i11)."""
    swap = np.abs(a10) > np.abs(a00)
    a00, a01, a10, a11 = (np.where(swap, a10, a00), np.where(swap, a11, a01), np.where(swap, a00, a10),
                          np.where(swap, a01, a11))
    r0 = 1.0 / a00
    lo = a10 * r0
    r1 = 1.0 / (a11 - lo * a01)
    y0_c0, y0_c1 = np.where(swap, 0.0, 1.0), np.where(swap, 1.0, 0.0)
    x1_c0 = ((1.0 - y0_c0) - lo * y0_c0) * r1
    x1_c1 = ((1.0 - y0_c1) - lo * y0_c1) * r1
    return (y0_c0 - a01 * x1_c0) * r0, (y0_c1 - a01 * x1_c1) * r0, x1_c0, x1_c1


def gate_distances(dx, Sg):
    """(n, U) the squared Mahalanobis distances dx' Sg^-1 dx of dx (n, U, 2) in Sg (n, U, 2, 2):
    the inverse by ``inverse2``, the terms (dx_i inv_ij) dx_j added from 0, i then j, in that order
    (``np.einsum("nui,nuij,nuj->nu")``'s order; where its output is one number, n = U = 1, it adds
    each i's two terms first, and so does this). Elementwise: the same bits on every machine, and
    ``fiducial_phase._gate_d2``'s."""
    i00, i01, i10, i11 = inverse2(Sg[..., 0, 0], Sg[..., 0, 1], Sg[..., 1, 0], Sg[..., 1, 1])
    d0, d1 = dx[..., 0], dx[..., 1]
    t00, t01, t10, t11 = (d0 * i00) * d0, (d0 * i01) * d1, (d1 * i10) * d0, (d1 * i11) * d1
    if t00.size == 1:
        return 0.0 + ((0.0 + t00) + t01) + ((0.0 + t10) + t11)
    return (((0.0 + t00) + t01) + t10) + t11


MAX_WINDOW = 128
"""The longest static window ``_numpy_sum`` adds as NumPy does (the scenario allows up to 63)."""


@njit(cache=True, error_model="numpy")
def _numpy_sum(a, lo, n):  # pragma: no cover - compiled
    """a[lo:lo + n] (n <= MAX_WINDOW) summed in NumPy's order for a contiguous reduction
    (pairwise_sum in numpy/_core/src/umath/loops_utils.h: sequential below 8 entries, else 8
    interleaved partial sums combined pairwise, then the remainder in order), added to the
    reduction's initial 0.0. (NumPy halves longer runs first; not needed here.)"""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return 0.0 + res


@njit(cache=True, error_model="numpy")
def static_track_row(b, f_active, f_status, f_best, f_rv, f_rvar, f_rn, Ps, test, g2,
                     out):  # pragma: no cover - compiled
    """Problem b's recognised static movers, into out[b] (out (B, F) bool): a confirmed family
    whose best leaf is static, with window residuals, whose mean residual is within k_sigma
    standard errors (at most max_speed_mps) of zero: ``track_management.recognised_static`` on
    the last ``window`` entries of the range-rate residuals f_rv (B, F, W) (m/s) and their
    variances f_rvar (m^2/s^2), complete when f_rn (B, F) >= window; the mean and the sum of
    variances in NumPy's summation order over the window (``_numpy_sum``). f_active, f_status,
    f_best (B, F); Ps static slots per problem; test (window, k_sigma, max_speed_mps); g2
    (window,) scratch. The row of ``_static_tracks`` and of the compiled fiducial phases
    (``fiducial_phase``, ``coupled_fiducials``)."""
    window, k_sigma, max_speed_mps = test
    lo = f_rv.shape[2] - window
    for f in range(f_active.shape[1]):
        p = f_best[b, f]
        ok = f_active[b, f] and f_status[b, f] == CONFIRMED and 0 <= p < Ps and f_rn[b, f] >= window
        if ok:
            for w in range(window):
                g = math.sqrt(f_rvar[b, f, lo + w])
                g2[w] = g * g  # the reference's sqrt(var)**2
            mean = _numpy_sum(f_rv[b, f], lo, window) / window
            sem = math.sqrt(_numpy_sum(g2, 0, window)) / window
            lim = k_sigma * sem
            if not lim <= max_speed_mps and lim == lim:  # np.minimum: NaN stays NaN
                lim = max_speed_mps
            ok = abs(mean) <= lim
        out[b, f] = ok


@njit(cache=True, error_model="numpy")
def _static_tracks(f_active, f_status, f_best, f_rv, f_rvar, f_rn, Ps, window, k_sigma, max_speed_mps,
                   out):  # pragma: no cover - compiled
    """Confirmed families whose best leaf is static and recognised as a static mover, into out
    (B, F) bool: ``static_track_row`` of every problem."""
    g2 = np.empty(window)
    for b in range(f_active.shape[0]):
        static_track_row(b, f_active, f_status, f_best, f_rv, f_rvar, f_rn, Ps, (window, k_sigma, max_speed_mps), g2,
                         out)


def recognise_static(pool, cfg, survey, lanes, lane_of, run_of):
    """Confirmed static tracks recognised as static movers (B, F) bool (``_static_tracks``:
    ``recognised_static`` on each family's range-rate residuals); in the surveyed modes they
    take their surveyed locations (``snap_surveyed``)."""
    f_best, f_active = pool.f_best, pool.f_active
    W = cfg.static_window
    if not W <= pool.f_rv.shape[-1] or W > MAX_WINDOW:
        raise ValueError(f"window = {W}: needs at least that many entries (got {pool.f_rv.shape[-1]}), "
                         f"at most {MAX_WINDOW}")
    static_track = np.empty(f_active.shape, bool)
    _static_tracks(f_active, pool.f_status, f_best, pool.f_rv, pool.f_rvar, pool.f_rn, pool.Ps, W, 3.0,
                   STATIC_MAX_SPEED_MPS, static_track)
    if cfg.n_used and lanes.surveyed.any():
        snap_surveyed(pool.f_sv, static_track, pool.xs, pool.Pcs, pool.Ps, np.maximum(f_best, 0), survey.en,
                      survey.footprint, survey.P, cfg.snap_gate, run_of, lane_of, lanes.surveyed)
    return static_track


@njit(cache=True, error_model="numpy")
def _select(eb_i, lane_of, run_of, lane_rules, families, static_track, n_used, survey_frames, out, rows_b,
            rows_f):  # pragma: no cover - compiled
    """The fiducial rule of ``select_fiducials`` for the estimating problems eb_i (Ne,), in place
    on out (``SurveyedFiducials``: use (Ne, P), surveyed (Ne, Ps), X (Ne, Ps, 3) and J (Ne, Ps,
    3, 2), zero on entry).

    lane_of, run_of (B,); lane_rules (surveyed, non_surveyed, tracks) (L,) bool; families
    (f_active, f_status, f_best, best_rep, f_amb, f_sv, f_uid) (B, F); static_track (B, F) the
    recognised static tracks; n_used the static tracks a non-surveyed mode uses (the oldest, as
    ``oldest``); survey_frames (survey_X (R, U, 3) (m), survey_J (R, U, 3, 2)). Writes the
    fiducials' (problem, family) rows, in (problem, family) order, into rows_b, rows_f and
    returns their count.
    """
    lane_sv, lane_nsv, lane_tr = lane_rules
    f_active, f_status, f_best, best_rep, f_amb, f_sv, f_uid = families
    survey_X, survey_J = survey_frames
    use, surveyed, X_sv, J_sv = out
    Ps = surveyed.shape[1]
    F = f_active.shape[1]
    big = np.iinfo(np.int64).max
    count = 0
    for e in range(eb_i.size):
        b = eb_i[e]
        le = lane_of[b]
        for f in range(F):
            p = f_best[b, f]
            if not (f_active[b, f] and f_status[b, f] == CONFIRMED and p >= 0 and best_rep[b, f] >= 0
                    and not f_amb[b, f]):
                continue
            sel = not p < Ps and lane_tr[le]
            if static_track[b, f]:
                if lane_sv[le] and f_sv[b, f] >= 0:
                    sel = True
                elif lane_nsv[le]:
                    # rank of its track number among the recognised static tracks (ties: the family)
                    key = f_uid[b, f]
                    rank = 0
                    for g in range(F):
                        kg = f_uid[b, g] if static_track[b, g] else big
                        if kg < key or (kg == key and g < f):
                            rank += 1
                    sel = sel or rank < n_used
            if not sel:
                continue
            use[e, p] = True
            rows_b[count] = b
            rows_f[count] = f
            count += 1
            if p < Ps and f_sv[b, f] >= 0 and lane_sv[le]:
                surveyed[e, p] = True
                r, u = run_of[b], f_sv[b, f]
                for i in range(3):
                    X_sv[e, p, i] = survey_X[r, u, i]
                    for j in range(2):
                        J_sv[e, p, i, j] = survey_J[r, u, i, j]
    return count


def select_fiducials(pool, cfg, survey, lanes, lane_of, run_of, best_rep, static_track, zs):
    """The fiducial batch of the estimating problems, and the rows (problem, family) of the
    fiducials used (for their provenance). ``best_rep`` (B, F) from track management. The rule
    (module docstring) is the compiled ``_select``. When the estimating problems are
    contiguous (lanes in order), the batch's track states and reports are views of the pool's
    and of zs, not copies: the batch is for this dwell's bias update, before the next dwell's
    phases change the pool."""
    Ps, Pm = pool.Ps, pool.Pm
    B, P = pool.active.shape
    F = pool.n_families
    eb_i = np.flatnonzero(lanes.estimates[lane_of])  # problems of estimating lanes
    Ne = eb_i.size
    rows = slice(eb_i[0], eb_i[0] + Ne) if Ne and eb_i[-1] - eb_i[0] == Ne - 1 else eb_i
    use = np.zeros((Ne, P), bool)
    surveyed_slot = np.zeros((Ne, Ps), bool)
    Xsv = np.zeros((Ne, Ps, 3))
    Jsv = np.zeros((Ne, Ps, 3, 2))
    gb = np.empty(Ne * F, np.int64)
    ff = np.empty(Ne * F, np.int64)
    n = _select(eb_i, lane_of, run_of, (lanes.surveyed, lanes.non_surveyed, lanes.tracks),
                (pool.f_active, pool.f_status, pool.f_best, best_rep, pool.f_amb, pool.f_sv, pool.f_uid), static_track,
                cfg.n_used, (survey.X, survey.J), SurveyedFiducials(use, surveyed_slot, Xsv, Jsv), gb, ff)
    batch = FiducialBatch(
        static_en=pool.xs.reshape(B, Ps, 2)[rows], static_P=pool.Pcs.reshape(B, Ps, 2, 2)[rows],
        surveyed=surveyed_slot, survey_X=Xsv, survey_J=Jsv, survey_P=survey.P,
        road_row=pool.row_c.reshape(B, Pm, ROW_WIDTH)[rows],
        road_var=np.ascontiguousarray(pool.Pc.reshape(B, Pm, 2, 2)[rows][..., 0, 0]),  # one kernel type
        z=zs[rows], use=use)
    return batch, gb[:n], ff[:n], pool.f_best < Ps
