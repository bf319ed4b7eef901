"""The tracker's fiducial phase (module docstring of ``core.tracking.tracker``, phase 8) in one
compiled call per dwell, each of its steps a per-problem function.

``MeasurementTracker.fiducials`` runs ``fiducial_phase``, over every problem (lane x run) b in three
passes, the first two shared with the coupled tracker's step (``recognise_and_snap``):

* ``fiducials.static_track_row``: the confirmed static tracks recognised as static movers (the row of
  ``fiducials._static_tracks``: the range-rate residuals' mean within 3 standard errors of zero and
  under 1 m/s), and
  ``_snap_clear_row``: in the surveyed modes a track no longer static loses its surveyed location;
* ``_snap_row``: a recognised static track within the 99.9 % gate of a surveyed location takes it
  (``fiducials.snap_surveyed`` of row b; the gate's inverse in LAPACK ``dgesv``'s steps,
  ``_inv2``, and its distance in ``np.einsum``'s order, ``_gate_d2``: ``fiducials.gate_distances``);
* ``_select_row``: the fiducial rule of the estimating problems (``fiducials._select`` of row b);
  ``_batch_row``: the batch's rows that are not views of the pool (the road variances, the road-map
  variances, and, when the estimating problems are not consecutive, the track rows and reports);

then the fiducials' provenance rows (``_log_rows``, ``truth.TrackerLog.log_fiducials``'s columns).
Python only wraps the outputs into the ``FiducialBatch``. Every output lives in arrays allocated
once per tracker (``FiducialOutputs.allocate``); the batch's arrays are those buffers or views of
the pool's, read by the bias update of the same dwell only (``DecoupledBiasEKF.update`` passes them
to the compiled ``bias_step`` and keeps nothing).

Serial, not on numba's threads (``core.tracking.parallel``): the work is a few microseconds, and a
parallel loop's wake-up of the threads cost more (the clutter file, mht, 5 paper modes, 1 run: 297
us a call with two parallel loops, 28 us serial, under cProfile on this loaded 2-core machine). The
call takes only the pool arrays it reads (``FiducialTracks``): each array is unboxed at every call.

The per-problem functions restate the reference's rule row by row (the reference path, the
functions of ``core.tracking.fiducials``, stays as ``tracker.FUSED_FIDUCIALS = False``); a problem's
steps read and write only its own rows, so the result is the reference's bit for bit
(tests/tracking/test_fiducial_phase.py: whole estimation and tracker results, every decoupled mode
kind, gnn and mht; at every dwell the batch; the gate's arithmetic against NumPy and LAPACK on
random inputs). The bundles are flat (arrays and numbers, as ``core.tracking.dwell``'s).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from core.estimation.results import CONFIRMED
from core.kernels.bundles import ROW_WIDTH
from core.tracking.fiducials import static_track_row

LOG_COLUMNS = 5
"""A provenance row: dwell, problem, track number, the report's label (-1: false), static leaf."""


class FiducialTracks(NamedTuple):
    """The pool's arrays the phase reads (f_sv it writes), as ``pool.TrackPool`` names them: the
    static slots' xs (B Ps, 2), Pcs (B Ps, 2, 2); the road slots' Pc (B Pm, 2, 2), row_c (B Pm,
    ROW_WIDTH); the leaves' road_key (B, P); the families' (B, F) f_active, f_status, f_best, f_amb,
    f_sv, f_uid, and their range-rate residuals f_rv, f_rvar (B, F, W), f_rn. Only these: each
    array a call passes costs its unboxing (``typed_once``)."""

    xs: np.ndarray
    Pcs: np.ndarray
    Pc: np.ndarray
    row_c: np.ndarray
    road_key: np.ndarray
    f_active: np.ndarray
    f_status: np.ndarray
    f_best: np.ndarray
    f_amb: np.ndarray
    f_sv: np.ndarray
    f_uid: np.ndarray
    f_rv: np.ndarray
    f_rvar: np.ndarray
    f_rn: np.ndarray

    @classmethod
    def of(cls, pool):
        return cls(pool.xs, pool.Pcs, pool.Pc, pool.row_c, pool.road_key, pool.f_active, pool.f_status, pool.f_best,
                   pool.f_amb, pool.f_sv, pool.f_uid, pool.f_rv, pool.f_rvar, pool.f_rn)


class FiducialRule(NamedTuple):
    """What the phase decides with, flat: the static-mover test (window entries of the range-rate
    residuals, k_sigma standard errors, max_speed_mps), snap (the surveyed modes take surveyed
    locations: ``static_movers_used`` > 0 and a surveyed lane) with snap_gate (chi-square 2 dof),
    n_used the static tracks a non-surveyed mode uses; per problem (B,) lane_of, run_of and e_of its
    row in the batch (-1: its lane estimates nothing), eb (Ne,) the estimating problems in order;
    per lane (L,) bool lane_surveyed, lane_non_surveyed, lane_tracks; copy_rows the batch's track rows
    are copies (the estimating problems are not consecutive), map_error the road-map variances are
    written, from map_var (W,) (m^2) by each road slot's road."""

    window: int
    k_sigma: float
    max_speed_mps: float
    snap: bool
    snap_gate: float
    n_used: int
    lane_of: np.ndarray
    run_of: np.ndarray
    e_of: np.ndarray
    eb: np.ndarray
    lane_surveyed: np.ndarray
    lane_non_surveyed: np.ndarray
    lane_tracks: np.ndarray
    copy_rows: bool
    map_error: bool
    map_var: np.ndarray


class SurveyArrays(NamedTuple):
    """The surveyed locations a surveyed mode knows (``tracker.SurveyedLocations``), contiguous:
    en (R, U, 2) m, footprint (R, U, 2, 2) m^2, P (2, 2) m^2 the survey covariance, X (R, U, 3) ECEF m,
    J (R, U, 3, 2) d(ECEF)/d(east, north)."""

    en: np.ndarray
    footprint: np.ndarray
    P: np.ndarray
    X: np.ndarray
    J: np.ndarray


class DwellFiducials(NamedTuple):
    """The dwell's inputs besides the pool: k the dwell, best_rep (B, F) each family's report in the
    best hypothesis (-1: none), zs (B, P, 3) each slot's report, label (R, J) each report's target."""

    k: int
    best_rep: np.ndarray
    zs: np.ndarray
    label: np.ndarray


class FiducialOutputs(NamedTuple):
    """The phase's outputs, allocated once per tracker: static_track (B, F) the recognised static
    tracks; per estimating problem e (Ne,): use (Ne, P), surveyed (Ne, Ps), X_sv (Ne, Ps, 3), J_sv
    (Ne, Ps, 3, 2), road_var (Ne, Pm), road_map_var (Ne, Pm) (empty without map error) as
    ``FiducialBatch`` names them; the copied track rows static_en (Ne, Ps, 2), static_P (Ne, Ps, 2,
    2), road_row (Ne, Pm, ROW_WIDTH), z (Ne, P, 3) (empty unless ``copy_rows``); n_cand (B,) each
    problem's static tracks that may take a surveyed location this dwell; n_fid (Ne,) and
    fid_f (Ne, F) each problem's fiducial families in order; log (Ne F, LOG_COLUMNS) the
    provenance rows."""

    static_track: np.ndarray
    use: np.ndarray
    surveyed: np.ndarray
    X_sv: np.ndarray
    J_sv: np.ndarray
    road_var: np.ndarray
    road_map_var: np.ndarray
    static_en: np.ndarray
    static_P: np.ndarray
    road_row: np.ndarray
    z: np.ndarray
    n_cand: np.ndarray
    n_fid: np.ndarray
    fid_f: np.ndarray
    log: np.ndarray

    @classmethod
    def allocate(cls, B: int, F: int, Ps: int, Pm: int, Ne: int, copy_rows: bool, map_error: bool):
        nc, nm = (Ne if copy_rows else 0), (Ne if map_error else 0)
        return cls(np.zeros((B, F), bool), np.zeros((Ne, Ps + Pm), bool), np.zeros((Ne, Ps), bool),
                   np.zeros((Ne, Ps, 3)), np.zeros((Ne, Ps, 3, 2)), np.zeros((Ne, Pm)), np.zeros((nm, Pm)),
                   np.zeros((nc, Ps, 2)), np.zeros((nc, Ps, 2, 2)), np.zeros((nc, Pm, ROW_WIDTH)),
                   np.zeros((nc, Ps + Pm, 3)), np.zeros(B, np.int64), np.zeros(Ne, np.int64),
                   np.zeros((Ne, F), np.int64),
                   np.zeros((Ne * F, LOG_COLUMNS), np.int64))


@njit(cache=True, error_model="numpy")
def fiducial_phase(tracks, dwell, rule, survey, out):  # pragma: no cover - compiled
    """The fiducial phase of every problem b: the recognised static tracks and their surveyed
    locations (``recognise_and_snap``, into out.static_track, out.n_cand), then for an estimating
    problem ``_select_row`` and ``_batch_row``; then the provenance rows (``_log_rows``), whose
    count it returns. tracks the pool's arrays (a ``FiducialTracks``; f_sv in place), dwell a
    ``DwellFiducials``, rule a ``FiducialRule``, survey a ``SurveyArrays``, out a
    ``FiducialOutputs``."""
    B = tracks.f_active.shape[0]
    Ps = tracks.xs.shape[0] // B
    recognise_and_snap(tracks, rule, survey, Ps, out.static_track, out.n_cand)
    for b in range(B):
        e = rule.e_of[b]
        if e >= 0:
            _select_row(b, e, tracks, dwell.best_rep, out.static_track, rule, survey, out)
            _batch_row(b, e, tracks, dwell.zs, rule, out)
    return _log_rows(tracks, dwell, rule, Ps, out)


@njit(cache=True, error_model="numpy")
def recognise_and_snap(tracks, rule, survey, Ps, static_track, n_cand):  # pragma: no cover - compiled
    """The first two passes of both compiled fiducial phases (``fiducial_phase``,
    ``coupled_fiducials.coupled_fiducials``) over every problem b: ``fiducials.static_track_row``
    (into static_track (B, F)) and, when the surveyed modes take locations, ``_snap_clear_row``
    (into n_cand (B,)); then ``_snap_row`` where a track may take a location. Two passes because
    the gate's distances depend on every problem's candidates together (``_gate_d2``'s single). A
    row's snap reads and writes only its own rows of the pool, so the steps after it may run in
    either order."""
    B = tracks.f_active.shape[0]
    U = survey.en.shape[1]
    g2 = np.empty(rule.window)
    for b in range(B):
        static_track_row(b, tracks.f_active, tracks.f_status, tracks.f_best, tracks.f_rv, tracks.f_rvar,
                         tracks.f_rn, Ps, (rule.window, rule.k_sigma, rule.max_speed_mps), g2, static_track)
        n_cand[b] = _snap_clear_row(b, tracks.f_sv, static_track, rule) if rule.snap else 0
    single = U == 1 and n_cand.sum() == 1
    d2, taken, now = np.empty(U), np.empty(U, np.bool_), np.empty(U, np.bool_)
    for b in range(B):
        if n_cand[b]:
            _snap_row(b, tracks, static_track, rule, survey, single, d2, taken, now)


@njit(cache=True, error_model="numpy")
def _inv2(a00, a01, a10, a11):  # pragma: no cover - compiled
    """The inverse of [[a00, a01], [a10, a11]] by LAPACK ``dgesv``'s steps (``getf2``'s partial
    pivoting, the first row kept on a tie, the multiplier by the pivot's reciprocal; ``getrs``'s
    triangular solves by the diagonal's reciprocals): ``fiducials.inverse2``'s arithmetic, the same
    bits on every machine (tests/tracking/test_fiducial_phase.py; on the machine that wrote it also
    ``np.linalg.inv``'s, which elsewhere may differ in the last bits). Returns (i00, i01, i10, i11)."""
    swap = abs(a10) > abs(a00)
    if swap:
        a00, a01, a10, a11 = a10, a11, a00, a01
    r0 = 1.0 / a00
    lo = a10 * r0
    r1 = 1.0 / (a11 - lo * a01)
    # the columns of P' I: row 0 of the unit vectors after the swap
    y0_c0, y0_c1 = (0.0, 1.0) if swap else (1.0, 0.0)
    x1_c0 = ((1.0 - y0_c0) - lo * y0_c0) * r1
    x1_c1 = ((1.0 - y0_c1) - lo * y0_c1) * r1
    return (y0_c0 - a01 * x1_c0) * r0, (y0_c1 - a01 * x1_c1) * r0, x1_c0, x1_c1


@njit(cache=True, error_model="numpy")
def _gate_d2(xs, Pcs, en, P, foot, single):  # pragma: no cover - compiled
    """The squared Mahalanobis distance of a static track (xs (2,), Pcs (2, 2)) from a surveyed
    point (en (2,), its footprint foot (2, 2), survey covariance P (2, 2)): dx = track - point,
    Sg = Pcs + P + foot in that order, dx' inv(Sg) dx as ``np.einsum("nui,nuij,nuj->nu")`` adds it
    over the dwell's candidates: 0 + the terms (dx_i inv_ij) dx_j, i then j; when its output is
    one number (single: one candidate, one surveyed point) it adds each i's two terms first."""
    dx0, dx1 = xs[0] - en[0], xs[1] - en[1]
    i00, i01, i10, i11 = _inv2(Pcs[0, 0] + P[0, 0] + foot[0, 0], Pcs[0, 1] + P[0, 1] + foot[0, 1],
                               Pcs[1, 0] + P[1, 0] + foot[1, 0], Pcs[1, 1] + P[1, 1] + foot[1, 1])
    t00, t01, t10, t11 = (dx0 * i00) * dx0, (dx0 * i01) * dx1, (dx1 * i10) * dx0, (dx1 * i11) * dx1
    if single:
        return 0.0 + (0.0 + t00 + t01) + (0.0 + t10 + t11)
    return 0.0 + t00 + t01 + t10 + t11


@njit(cache=True, error_model="numpy")
def _snap_clear_row(b, f_sv, static_track, rule):  # pragma: no cover - compiled
    """The first half of ``fiducials.snap_surveyed`` for problem b: a track no longer static loses
    its location (in place on f_sv (B, F)); returns the candidates to take one, the recognised
    static tracks without a location in a surveyed lane."""
    n = 0
    ok = rule.lane_surveyed[rule.lane_of[b]]
    for f in range(f_sv.shape[1]):
        if not static_track[b, f]:
            if f_sv[b, f] >= 0:
                f_sv[b, f] = -1
        elif f_sv[b, f] < 0 and ok:
            n += 1
    return n


@njit(cache=True, error_model="numpy")
def _snap_row(b, tracks, static_track, rule, survey, single, d2, taken, now):  # pragma: no cover - compiled
    """The second half of ``fiducials.snap_surveyed`` for problem b (in place on families.f_sv[b]),
    after ``_snap_clear_row``: each candidate, in family order, takes the nearest location
    (``_gate_d2``; as np.argmin: the first minimum, or the first NaN) not taken at the start of the
    dwell, when within rule.snap_gate and no candidate before it took that one this dwell. d2,
    taken, now (U,) scratch."""
    f_sv, f_best, xs, Pcs = tracks.f_sv, tracks.f_best, tracks.xs, tracks.Pcs
    F, U = f_sv.shape[1], d2.size
    Ps = xs.shape[0] // f_sv.shape[0]
    if U == 0:
        return
    taken[:] = False
    for f in range(F):
        if f_sv[b, f] >= 0:
            taken[f_sv[b, f]] = True
    now[:] = taken
    r = rule.run_of[b]
    for f in range(F):
        if not static_track[b, f] or f_sv[b, f] >= 0:
            continue
        fl = b * Ps + max(f_best[b, f], 0)
        for u in range(U):
            d2[u] = _gate_d2(xs[fl], Pcs[fl], survey.en[r, u], survey.P, survey.footprint[r, u], single)
        best, d_best = 0, np.inf if taken[0] else d2[0]
        if d_best == d_best:
            for u in range(1, U):
                d = np.inf if taken[u] else d2[u]
                if not d >= d_best:
                    best, d_best = u, d
                    if d != d:
                        break
        if d_best <= rule.snap_gate and not now[best]:
            f_sv[b, f] = best
            now[best] = True


@njit(cache=True, error_model="numpy")
def _select_row(b, e, tracks, best_rep, static_track, rule, survey, out):  # pragma: no cover - compiled
    """``fiducials._select`` of problem b, batch row e: a confirmed family whose best leaf has a
    report and is not ambiguous is a fiducial when its leaf is a road one in a ``tracks`` lane, or
    a recognised static track with a surveyed location in a surveyed lane, or among the n_used
    oldest (lowest track number; ties: the family) recognised static tracks in a non-surveyed lane.
    Writes out.use[e], out.surveyed[e], out.X_sv[e], out.J_sv[e] (zeroed first), the fiducial
    families into out.fid_f[e] in order and their count into out.n_fid[e]."""
    f_active, f_status, f_best, f_amb = tracks.f_active, tracks.f_status, tracks.f_best, tracks.f_amb
    f_sv, f_uid = tracks.f_sv, tracks.f_uid
    use, surveyed, X_sv, J_sv = out.use, out.surveyed, out.X_sv, out.J_sv
    Ps, F = surveyed.shape[1], f_active.shape[1]
    le = rule.lane_of[b]
    sv, nsv, tr = rule.lane_surveyed[le], rule.lane_non_surveyed[le], rule.lane_tracks[le]
    use[e] = False
    surveyed[e] = False
    X_sv[e] = 0.0
    J_sv[e] = 0.0
    big = np.iinfo(np.int64).max
    count = 0
    for f in range(F):
        p = f_best[b, f]
        if not (f_active[b, f] and f_status[b, f] == CONFIRMED and p >= 0 and best_rep[b, f] >= 0
                and not f_amb[b, f]):
            continue
        sel = not p < Ps and tr
        if static_track[b, f]:
            if sv and f_sv[b, f] >= 0:
                sel = True
            elif nsv:
                key = f_uid[b, f]
                rank = 0
                for g in range(F):
                    kg = f_uid[b, g] if static_track[b, g] else big
                    if kg < key or (kg == key and g < f):
                        rank += 1
                sel = sel or rank < rule.n_used
        if not sel:
            continue
        use[e, p] = True
        out.fid_f[e, count] = f
        count += 1
        if p < Ps and f_sv[b, f] >= 0 and sv:
            surveyed[e, p] = True
            r, u = rule.run_of[b], f_sv[b, f]
            for i in range(3):
                X_sv[e, p, i] = survey.X[r, u, i]
                for j in range(2):
                    J_sv[e, p, i, j] = survey.J[r, u, i, j]
    out.n_fid[e] = count


@njit(cache=True, error_model="numpy")
def _batch_row(b, e, tracks, zs, rule, out):  # pragma: no cover - compiled
    """The batch row e of problem b that is not a view of the pool: the road slots' along-road
    variances (out.road_var[e]), with map error each road slot's road-map variance (by its road;
    a static slot's -1 reads road 0, as the reference's np.maximum), and, with ``copy_rows``, the
    static slots' states, the road slots' rows and the slots' reports (out.static_en ... out.z)."""
    xs, Pcs, Pc, row_c, road_key = tracks.xs, tracks.Pcs, tracks.Pc, tracks.row_c, tracks.road_key
    Ps, Pm = out.surveyed.shape[1], out.road_var.shape[1]
    for m in range(Pm):
        out.road_var[e, m] = Pc[b * Pm + m, 0, 0]
    if rule.map_error:
        for m in range(Pm):
            out.road_map_var[e, m] = rule.map_var[max(road_key[b, Ps + m], 0)]
    if rule.copy_rows:
        out.static_en[e] = xs[b * Ps:(b + 1) * Ps]
        out.static_P[e] = Pcs[b * Ps:(b + 1) * Ps]
        out.road_row[e] = row_c[b * Pm:(b + 1) * Pm]
        out.z[e] = zs[b]


@njit(cache=True, error_model="numpy")
def _log_rows(tracks, dwell, rule, Ps, out):  # pragma: no cover - compiled
    """The fiducials' provenance rows into out.log, in (problem, family) order: dwell, problem,
    track number, the label of its report (-1: a false report), 1 for a static leaf (else 0);
    returns their count."""
    f_uid, f_best = tracks.f_uid, tracks.f_best
    n = 0
    for e in range(rule.eb.size):
        b = rule.eb[e]
        for i in range(out.n_fid[e]):
            f = out.fid_f[e, i]
            out.log[n, 0] = dwell.k
            out.log[n, 1] = b
            out.log[n, 2] = f_uid[b, f]
            out.log[n, 3] = dwell.label[rule.run_of[b], dwell.best_rep[b, f]]
            out.log[n, 4] = 1 if f_best[b, f] < Ps else 0
            n += 1
    return n
