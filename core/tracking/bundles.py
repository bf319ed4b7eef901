"""Argument bundles of the tracker's compiled phases: the track pool's arrays by concept, and
what the record of a dwell takes (see ``core.kernels.bundles`` for the filter steps' bundles).

They are plain ``NamedTuple``s of arrays, as the filter steps' bundles: numba types them as
tuples, so they cost nothing in the compiled code (a call unboxes each array, about a
microsecond apiece). The pool's bundles (``StaticSlots``, ``RoadSlots``, ``Leaves``,
``Families``) name their fields as ``pool.TrackPool`` does, and ``TrackPool`` hands them out
(``pool.static_slots`` ...), views of its own arrays: a kernel writes through them.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class StaticSlots(NamedTuple):
    """The pool's static slots, B * Ps rows (problem b's slot p at b * Ps + p): the ground
    point xs (., 2) (e, n) m and its covariance Pcs (., 2, 2) m^2; the predicted measurement
    zp_s (., 3), its gradient H_s (., 3, 2), the R it uses Rm_s (., 3, 3) and its gradient in
    the bias Hb_s (., 3, 5); infl_s (.,) bool the problem's lane inflates R (bias_comp)."""

    xs: np.ndarray
    Pcs: np.ndarray
    zp_s: np.ndarray
    H_s: np.ndarray
    Rm_s: np.ndarray
    Hb_s: np.ndarray
    infl_s: np.ndarray


class RoadSlots(NamedTuple):
    """The pool's road slots, B * Pm rows (problem b's slot Ps + q at b * Pm + q): the IMM
    state xr (., M, 2) [s, s_dot], Pr (., M, 2, 2) and model probabilities mu (., M) (as
    ``RoadTracks``); the combined state xc (., 2), Pc (., 2, 2) and its road-table row row_c
    (., ROW_WIDTH) (as ``RoadCombined``); the prediction c_r (., M), zp_r (., M, 3), H_r
    (., M, 3, 2), Rm_r (., M, 3, 3), Hb_r (., M, 3, 5) (as ``RoadPrediction``); infl_m (.,)."""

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


class Leaves(NamedTuple):
    """The hypothesis leaf in each slot, (B, P) (static slots [0, Ps), road slots [Ps, P)):
    active (bool), family, score (log-likelihood ratio), report this dwell (-1: none), hist
    (B, P, N) report ids of the last N dwells (newest first, -1: none), road_key (-1: static,
    else the road)."""

    active: np.ndarray
    family: np.ndarray
    score: np.ndarray
    report: np.ndarray
    hist: np.ndarray
    road_key: np.ndarray


class Families(NamedTuple):
    """The families (tracks), (B, F): f_active, track number f_uid, f_status (FREE, TENTATIVE,
    CONFIRMED), the M-of-N history f_bits (uint64), f_chances, f_misses (consecutive), the leaf
    in the best global hypothesis f_best (-1: none), ambiguous f_amb, surveyed location taken
    f_sv (-1: none), the static leaf's range-rate residuals f_rv (B, F, W) m/s and their
    variances f_rvar (B, F, W), residuals so far f_rn, the dwell it started f_born; per problem
    (B,): next_uid the next track number, dropped the branches or tracks that found no slot."""

    f_active: np.ndarray
    f_uid: np.ndarray
    f_status: np.ndarray
    f_bits: np.ndarray
    f_chances: np.ndarray
    f_misses: np.ndarray
    f_best: np.ndarray
    f_amb: np.ndarray
    f_sv: np.ndarray
    f_rv: np.ndarray
    f_rvar: np.ndarray
    f_rn: np.ndarray
    f_born: np.ndarray
    next_uid: np.ndarray
    dropped: np.ndarray


class SlotBiases(NamedTuple):
    """The bias (B, 5) (m, rad) each problem's road slots' predictions subtract (road) and its
    static slots' (static: the same with feedback, else zero)."""

    road: np.ndarray
    static: np.ndarray


class TargetTruth(NamedTuple):
    """The true targets at a dwell: en (T, 2) every target's position (region frame, m),
    road_state (Tm, 2) each mover's (s, s_dot) on its road (m, m/s), is_static (T,) bool, and
    n_static the static targets, which come first (target t >= n_static is mover t - n_static)."""

    en: np.ndarray
    road_state: np.ndarray
    is_static: np.ndarray
    n_static: int


class ProblemLayout(NamedTuple):
    """Where each problem b = lane * R + run goes in the record: lane_of, run_of (B,); the runs
    below n_cov_runs also record their tracks' covariances and manoeuvre probabilities."""

    lane_of: np.ndarray
    run_of: np.ndarray
    n_cov_runs: int


class DisplayedLeaves(NamedTuple):
    """Each family's displayed leaf and what the record takes of it, (B, F): leaf (-1: none),
    its position en (B, F, 2) (region frame, m), confirmed (a confirmed track with a leaf) and
    road_conf (a confirmed road track: GOSPA's tracks)."""

    leaf: np.ndarray
    en: np.ndarray
    confirmed: np.ndarray
    road_conf: np.ndarray


class TruthAssignment(NamedTuple):
    """The confirmed tracks assigned to the true targets at a dwell: col (B, T) the family of
    each target's track (-1: none); prev_col, prev_uid (B, T) the last dwell's (family, track
    number), carried over; tgt_track (B, T) the track numbers, n_confirmed and n_false (B,) the
    confirmed tracks and those assigned to no target."""

    col: np.ndarray
    prev_col: np.ndarray
    prev_uid: np.ndarray
    tgt_track: np.ndarray
    n_confirmed: np.ndarray
    n_false: np.ndarray


class TrackRecordDwell(NamedTuple):
    """The estimation record's track arrays at one dwell, (L, R, T, ...): en (., 2) m, ven
    (., 2) m/s, valid (bool), nees (in the track's own state), nees_position, P_en (., 2, 2)
    m^2 and manoeuvre_prob (the last two for the first runs only)."""

    en: np.ndarray
    ven: np.ndarray
    valid: np.ndarray
    nees: np.ndarray
    nees_position: np.ndarray
    P_en: np.ndarray
    manoeuvre_prob: np.ndarray


class TrackViewDwell(NamedTuple):
    """Run 0's tracks for the map at one dwell, (L, F, ...): en (., 2) m (NaN: no track),
    status, uid (-1: none)."""

    en: np.ndarray
    status: np.ndarray
    uid: np.ndarray


class GospaDwell(NamedTuple):
    """GOSPA at one dwell (``metrics.gospa_batch``'s figures, written by the record's kernel): truth_en
    (M, 2) the movers' true positions (m), c_m the cut-off (m), p the order; out (B,) per problem:
    gospa_m, localisation_m, missed, false, ospa_m."""

    truth_en: np.ndarray
    c_m: float
    p: float
    gospa_m: np.ndarray
    localisation_m: np.ndarray
    missed: np.ndarray
    false: np.ndarray
    ospa_m: np.ndarray


class StatusRule(NamedTuple):
    """The M-of-N confirmation and deletion rule (``track_management.update_status``): m hits
    of the last n chances confirm, mask = 2^n - 1 (uint64) keeps n bits of history, max_misses
    consecutive misses delete a confirmed track."""

    m: int
    n: int
    mask: np.uint64
    max_misses: int


class ManageOutputs(NamedTuple):
    """What track management writes besides the pool (``track_management._manage_problems``):
    rep_track_k (B, J) the best leaves' reports' track numbers, best_rep (B, F) each family's
    report in the best hypothesis (-1: none), used_rep (B, J) the reports some kept branch took."""

    rep_track_k: np.ndarray
    best_rep: np.ndarray
    used_rep: np.ndarray


class SurveyGate(NamedTuple):
    """What a static track's gate to the surveyed locations takes: en (R, U, 2) each run's
    surveyed points (region frame, m), footprint (R, U, 2, 2) the prior bias footprint there
    (m^2, ``fiducials.static_footprint``), P (2, 2) the survey covariance (m^2)."""

    en: np.ndarray
    footprint: np.ndarray
    P: np.ndarray


class SnapCandidates(NamedTuple):
    """The static tracks that may take a surveyed location, (n,): problem b, family f, offset
    dx (n, U, 2) = track - surveyed point (m) and gate covariance Sg (n, U, 2, 2) (m^2)."""

    b: np.ndarray
    f: np.ndarray
    dx: np.ndarray
    Sg: np.ndarray


class SurveyedFiducials(NamedTuple):
    """The fiducial batch's selection, per estimating problem (Ne,): use (Ne, P) the slot is a
    fiducial, surveyed (Ne, Ps) it uses its surveyed point, at X (Ne, Ps, 3) ECEF m with J
    (Ne, Ps, 3, 2) its d(ECEF)/d(east, north)."""

    use: np.ndarray
    surveyed: np.ndarray
    X: np.ndarray
    J: np.ndarray


class LeafScores(NamedTuple):
    """A leaf's score increments at a dwell: ln_pd = ln Pd for a report (plus its gate
    log-likelihood), ln_miss = ln(1 - Pd) for none, ln_beta (B, J) each report's clutter
    density term ln beta_j, subtracted."""

    ln_pd: float
    ln_miss: float
    ln_beta: np.ndarray


class SelectRule(NamedTuple):
    """The MHT's global-hypothesis rule: k_best hypotheses per cluster, the leaves of those within
    prune_gap of the best kept, a family ambiguous when one within amb_gap differs, at most
    max_leaves per family, clusters of at most max_enum joint choices solved exactly."""

    k_best: int
    prune_gap: float
    amb_gap: float
    max_leaves: int
    max_enum: float


class ReportWindow(NamedTuple):
    """The N-scan window's report ids: rid this dwell's first id, rid_lo the oldest id in the
    window, stride the ids per dwell (a report's id is dwell * stride + its index)."""

    rid: int
    rid_lo: int
    stride: int


class LeafStart(NamedTuple):
    """How initiation starts a family and its leaves: s0 a new leaf's score, rid the dwell's first
    report id, k the dwell (the family's birth), tentative the new family's status,
    rr_sigma_mps the range-rate sigma (m/s), speed_sigma_mps a road leaf's speed sigma when the
    line of sight hardly sees the road's direction (m/s)."""

    s0: float
    rid: int
    k: int
    tentative: int
    rr_sigma_mps: float
    speed_sigma_mps: float


class RoadSearch(NamedTuple):
    """What initiation's road search takes of a ``geometry.roads.RoadTable``: the samples' en
    (N, 2) and unit tangents tangent_en (N, 2) (region frame), each road's first sample offset
    and sample count (W,), the sample spacing ds_m, and each road's bounding box box_lo, box_hi
    (W, 2) (m)."""

    en: np.ndarray
    tangent_en: np.ndarray
    offset: np.ndarray
    count: np.ndarray
    ds_m: float
    box_lo: np.ndarray
    box_hi: np.ndarray


class RoadGates(NamedTuple):
    """Initiation's gates: gate1 the chi-square gate across a road (1 dof), chi2_999 the 2-dof
    99.9 % quantile of the Mahalanobis search and max_search_m its largest radius (m)."""

    gate1: float
    chi2_999: float
    max_search_m: float


class NearRoads(NamedTuple):
    """Each new report's roads near it, (n, W): near (bool), nearest the nearest sample within
    the road (-1: not near), dist its distance (m; inf where not near); same (n,) the earlier
    report of the same location and gate covariance whose rows these are (-1: none)."""

    near: np.ndarray
    nearest: np.ndarray
    dist: np.ndarray
    same: np.ndarray


class LocatedReports(NamedTuple):
    """The new reports' ground locations (``initiation.locate``'s outputs), (n,): as a mover en_m
    and as a static mover en_s (n, 2) region-frame m, is_st a static candidate, loc which
    location en_m is (reports of one loc have the same en_m)."""

    en_m: np.ndarray
    en_s: np.ndarray
    is_st: np.ndarray
    loc: np.ndarray
