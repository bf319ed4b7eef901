"""Initiation: a report that no kept branch took starts a tentative family.

It is located on the ground (bias-corrected with the lane's estimate,
``measurement.ground_from_measurement``). It is a static-mover candidate when its range-rate
matches the ground's there (within 2 sigma for gnn, 3 for mht); it is a road candidate on each
road whose nearest point lies within the gate across the road. gnn starts one leaf (static
when a candidate, else the nearest road); mht starts a leaf for the static candidate and for up
to ``init_road_candidates`` roads, nearest first. A road leaf's initial speed is the
range-rate excess over the ground's divided by the line of sight's share of the road direction.

A dwell is a few NumPy calls and five compiled steps over the new reports only (the road
search's two in ``core.tracking.initiation_roads``):
``report_covariances`` (each report's initial and gate covariances G R G', the gate's inverse
and larger eigenvalue, in closed form), ``locate``
(ground locations and the static test), ``nearest_roads`` (each road's bounding box, then its
nearest sample, ``roads.nearest_sample1``), ``rank_roads`` (the Mahalanobis-nearest sample,
``roads.mahalanobis_nearest_blocks1``, the gate across the road and the nearest roads first)
and ``start_tracks`` (the families and leaves, written into the pool); the road search runs
report by report on numba's threads (``_near_in_chunks``, ``_rank_in_chunks``). What several lanes ask
for with the same inputs is computed once: a report's location without the bias (the lanes
that estimate nothing, and the static location in those that do), and its road search where
the gate covariance is the same too. The tracker's fused dwell runs all of it, the NumPy
calls included, as one compiled call (``initiate_reports``, only at a dwell with a new report);
``initiate`` keeps the steps one call each (the phase-by-phase path, ``tracker.FUSED`` off).
The last four steps do the arithmetic of the NumPy code
they replaced in its order, bit for bit; tests/tracking/test_initiation.py keeps that code as
the reference. ``report_covariances`` replaced NumPy's stacked 2 x 2 products (through BLAS,
whose kernels may fuse multiply-adds, by CPU) and LAPACK's ``eigvalsh`` and ``inv``: the same
values to rounding (tested against them), not the same bits; the clutter file's 20-run summary
moved by at most 1.6e-10 relative (README, *Speed and memory*).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from core.estimation.results import TENTATIVE
from core.geometry.roads import CHI2_2DOF_999, COARSE_STRIDE, MAX_SEARCH_M
from core.kernels import steps as kernels
from core.kernels.bundles import ROW_DX, ROW_TANGENT, ROW_WIDTH, ROW_X, RoadArrays, SensorState
from core.tracking.bundles import LeafStart, LocatedReports, NearRoads, RoadGates, RoadSearch
from core.tracking.initiation_roads import _quad, _same, nearest_roads, rank_roads
from core.tracking.parallel import thread_chunks
from core.tracking.pool import first_free

GROUND_ITERATIONS = 4
"""Height iterations of a report's ground location (``measurement.ground_from_measurement``'s)."""


class NewReports(NamedTuple):
    """The reports that start tracks: problem nb (n,), report nj (n,), z (n, 3), ground
    location as a mover en_m and as a static mover en_s (n, 2), initial covariance Pen0 and
    gate covariance Pgate (n, 2, 2), Pgate's inverse Pinv (n, 2, 2) and larger eigenvalue lam
    (n,) (``report_covariances``), static candidate is_st (n,); loc (n,) which location en_m is
    (reports of one loc have the same en_m: ``locate``), or None."""

    nb: np.ndarray
    nj: np.ndarray
    z: np.ndarray
    en_m: np.ndarray
    en_s: np.ndarray
    Pen0: np.ndarray
    Pgate: np.ndarray
    Pinv: np.ndarray
    lam: np.ndarray
    is_st: np.ndarray
    loc: np.ndarray | None = None


class RoadCandidates(NamedTuple):
    """The roads each new report may start on, nearest first: order (n, C) road indices, ok
    (n, C) a leaf starts there, s_m (n, C) arc length of the road's nearest sample (m; 0 where
    not ok); C = min(``init_road_candidates``, W). want (n,): the report starts a family (a
    static candidate or some road)."""

    order: np.ndarray
    ok: np.ndarray
    s_m: np.ndarray
    want: np.ndarray


class InitiationSetup(NamedTuple):
    """What initiation takes of the tracker that is the same at every dwell, flat: per problem
    (B,) estimates (its lane estimates the bias) and inflate (its filters take R_gate); feedback
    (static candidates located with the bias estimate); R_gate, R_meas (3, 3); the ground
    location's iterations; static_rr_mps (how far a static candidate's range-rate may be from
    the ground's, m/s); gate1 (the chi-square gate across a road); gates (``RoadGates``); mht (else
    gnn); n_roads_init (``init_road_candidates``); stride (the road search's blocks)."""

    estimates: np.ndarray
    inflate: np.ndarray
    feedback: bool
    R_gate: np.ndarray
    R_meas: np.ndarray
    iterations: int
    static_rr_mps: float
    gate1: float
    gates: RoadGates
    mht: bool
    n_roads_init: int
    stride: int


class InitiationReports(NamedTuple):
    """The dwell's reports as initiation takes them: z (B, J, 3), z_ok and used_rep (B, J) (a kept
    branch took it), and each problem's bias b_use (B, 5) and its covariance Pb_use (B, 5, 5)."""

    z: np.ndarray
    z_ok: np.ndarray
    used_rep: np.ndarray
    b_use: np.ndarray
    Pb_use: np.ndarray


class InitiationRoads(NamedTuple):
    """The road table as initiation takes it: search (``RoadSearch``), blocks
    (``RoadTable.block_arrays``), arrays (``RoadArrays``)."""

    search: RoadSearch
    blocks: tuple
    arrays: RoadArrays


def initiation_roads(cfg, table) -> InitiationRoads:
    """The tracker's ``InitiationRoads``."""
    return InitiationRoads(road_search(cfg, table), table.block_arrays, table.kernel_arrays)


def initiation_setup(cfg, lanes, lane_of) -> InitiationSetup:
    """The tracker's ``InitiationSetup`` (problems of lanes ``lane_of`` (B,))."""
    return InitiationSetup(np.ascontiguousarray(lanes.estimates[lane_of]), np.ascontiguousarray(lanes.inflate[lane_of]),
                           bool(cfg.feedback), np.ascontiguousarray(cfg.R_gate, float),
                           np.ascontiguousarray(cfg.R_meas, float), GROUND_ITERATIONS,
                           float(cfg.init_static_k * cfg.range_rate_sigma_mps), float(cfg.gate1),
                           RoadGates(float(cfg.gate1), float(CHI2_2DOF_999), float(MAX_SEARCH_M)), bool(cfg.mht),
                           int(cfg.n_roads_init), int(COARSE_STRIDE))


def road_search(cfg, table) -> RoadSearch:
    """The road table as initiation's road search takes it (``RoadSearch``)."""
    return RoadSearch(table.en, table.tangent_en, table.offset, table.count, table.ds_m, cfg.box_lo, cfg.box_hi)


def initiate(pool, cfg, lanes, lane_of, table, frame, dwell, reports, used_rep, b_use, Pb_use, rep_track_k, rid):
    """Start a tentative family from every report that no kept branch took (in place on the
    pool; rep_track_k (B, J) gets the new tracks' numbers). The steps one call each, with NumPy
    between them; ``initiate_reports`` is the same in one compiled call."""
    nb_, nj_ = (np.ascontiguousarray(a) for a in np.nonzero(reports.z_ok & ~used_rep))  # one signature
    if not nb_.size:
        return
    new = locate_new_reports(cfg, lanes, lane_of, frame, dwell, reports.z, nb_, nj_, b_use, Pb_use)
    cand = road_candidates(cfg, table, new)
    s0 = float(np.log(cfg.pd * cfg.new_target_density_per_km2 / cfg.fa_density))  # ln(Pd beta_NT / beta_FA)
    rule = LeafStart(s0, rid, dwell.k, TENTATIVE, cfg.range_rate_sigma_mps, cfg.initial_speed_sigma_mps)
    start_tracks(new, cand, rule, SensorState(dwell.X_s, dwell.R_s, dwell.V_s), table.kernel_arrays, pool.families,
                 pool.leaves, pool.static_slots, pool.road_slots, rep_track_k)


def locate_new_reports(cfg, lanes, lane_of, frame, dwell, z, nb_, nj_, b_use, Pb_use) -> NewReports:
    """Ground locations, covariances and the static-candidate test of the new reports."""
    Xs, Rs, Vs = dwell.X_s, dwell.R_s, dwell.V_s
    zn = z[nb_, nj_]
    ground = frame.kernel_arrays
    # static candidates are located without the bias estimate unless they feed back
    corr = lanes.estimates[lane_of[nb_]] & (not cfg.feedback)
    n = nb_.size
    Pen0, Pgate, Pinv, lam = np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n)
    report_covariances(zn, nb_, ground.R_enu_ecef, *(np.ascontiguousarray(a) for a in (
        Rs, lanes.inflate[lane_of], cfg.R_gate, cfg.R_meas, Pb_use)), Pen0, Pgate, Pinv, lam)  # one signature
    en_m, en_s, is_st, loc = np.empty((n, 2)), np.empty((n, 2)), np.empty(n, bool), np.empty(n, np.int64)
    locate(zn, np.ascontiguousarray(b_use[nb_], dtype=float), corr, nj_, z.shape[1], SensorState(Xs, Rs, Vs),
           ground, GROUND_ITERATIONS, cfg.init_static_k * cfg.range_rate_sigma_mps,
           LocatedReports(en_m, en_s, is_st, loc), thread_chunks(n))
    return NewReports(nb_, nj_, zn, en_m, en_s, Pen0, Pgate, Pinv, lam, is_st, loc)


def road_candidates(cfg, table, new: NewReports) -> RoadCandidates:
    """The roads a new report may start on: the nearest point of every road within the gate
    across it, nearest first (``nearest_roads``, then ``rank_roads``). The nearest point is in
    the report's Mahalanobis distance where a road sample lies in its 99.9 % ellipse
    (``RoadTable.nearest_samples``)."""
    n, W = new.nb.size, table.count.size
    near = np.empty((n, W), bool)
    nearest = np.empty((n, W), np.int64)
    dist = np.empty((n, W))
    same = np.empty(n, np.int64)
    loc = np.arange(n) if new.loc is None else new.loc
    roads = road_search(cfg, table)
    near_roads = NearRoads(near, nearest, dist, same)
    nearest_roads(new.en_m, loc, new.Pgate, new.lam, cfg.gate1, roads, table.block_arrays, COARSE_STRIDE, near_roads,
                  thread_chunks(n))
    C = min(cfg.n_roads_init, W)
    out = RoadCandidates(np.empty((n, C), np.int64), np.empty((n, C), bool), np.empty((n, C)), np.empty(n, bool))
    rank_roads(new, cfg.mht, RoadGates(cfg.gate1, CHI2_2DOF_999, MAX_SEARCH_M), roads, table.block_arrays,
               COARSE_STRIDE, near_roads, out, thread_chunks(n))
    return out


# ---------------------------------------------------------------------------------------------
# compiled steps


@njit(cache=True, error_model="numpy")
def initiate_reports(reports, setup, sensor, ground, roads, rule, families, leaves, static_slots, road_slots,
                     rep_track_k, n_threads):  # pragma: no cover - compiled
    """``initiate`` in one compiled call: the reports no kept branch took (reports, an
    ``InitiationReports``), in the order of ``np.nonzero``, located and tested
    (``report_covariances``, ``locate`` in min(n, n_threads) chunks), their road candidates
    (``nearest_roads``, ``rank_roads``), then the families and leaves (``start_tracks``), in place
    on the pool and rep_track_k (B, J). setup an ``InitiationSetup``; sensor (``SensorState``),
    ground (``GroundArrays``), roads (``InitiationRoads``), rule (``LeafStart``); families, leaves,
    static_slots, road_slots the pool's. The steps' arithmetic and order are ``initiate``'s: the
    same result, bit for bit (tests/tracking/test_initiation.py, test_dwell.py)."""
    z, z_ok, used_rep, b_use, Pb_use = reports
    search, blocks = roads.search, roads.blocks
    B, J = z_ok.shape
    n = 0
    for b in range(B):
        for j in range(J):
            if z_ok[b, j] and not used_rep[b, j]:
                n += 1
    if n == 0:
        return
    nb_, nj_ = np.empty(n, np.int64), np.empty(n, np.int64)
    zn, bias, corr = np.empty((n, 3)), np.empty((n, 5)), np.empty(n, np.bool_)
    i = 0
    for b in range(B):
        for j in range(J):
            if z_ok[b, j] and not used_rep[b, j]:
                nb_[i], nj_[i] = b, j
                for a in range(3):
                    zn[i, a] = z[b, j, a]
                for a in range(5):
                    bias[i, a] = b_use[b, a]
                # static candidates are located without the bias estimate unless they feed back
                corr[i] = setup.estimates[b] and not setup.feedback
                i += 1
    Pen0, Pgate, Pinv, lam = np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n)
    report_covariances(zn, nb_, ground.R_enu_ecef, sensor.R, setup.inflate, setup.R_gate, setup.R_meas, Pb_use,
                       Pen0, Pgate, Pinv, lam)
    en_m, en_s, is_st, loc = np.empty((n, 2)), np.empty((n, 2)), np.empty(n, np.bool_), np.empty(n, np.int64)
    locate(zn, bias, corr, nj_, J, sensor, ground, setup.iterations, setup.static_rr_mps,
           LocatedReports(en_m, en_s, is_st, loc), max(1, min(n, n_threads)))
    W = search.offset.shape[0]
    near_roads = NearRoads(np.empty((n, W), np.bool_), np.empty((n, W), np.int64), np.empty((n, W)),
                           np.empty(n, np.int64))
    n_chunks = max(1, min(n, n_threads))
    nearest_roads(en_m, loc, Pgate, lam, setup.gate1, search, blocks, setup.stride, near_roads, n_chunks)
    C = min(setup.n_roads_init, W)
    cand = RoadCandidates(np.empty((n, C), np.int64), np.empty((n, C), np.bool_), np.empty((n, C)),
                          np.empty(n, np.bool_))
    new = NewReports(nb_, nj_, zn, en_m, en_s, Pen0, Pgate, Pinv, lam, is_st, loc)
    rank_roads(new, setup.mht, setup.gates, search, blocks, setup.stride, near_roads, cand, n_chunks)
    start_tracks(new, cand, rule, sensor, roads.arrays, families, leaves, static_slots, road_slots, rep_track_k)


@njit(cache=True, error_model="numpy")
def _grg(g00, g01, g10, g11, R, out):  # pragma: no cover - compiled
    """out (2, 2) = G R[:2, :2] G' for G = [[g00, g01], [g10, g11]], R symmetric: (G R) G', its
    upper triangle mirrored (exactly symmetric)."""
    m00 = g00 * R[0, 0] + g01 * R[1, 0]
    m01 = g00 * R[0, 1] + g01 * R[1, 1]
    m10 = g10 * R[0, 0] + g11 * R[1, 0]
    m11 = g10 * R[0, 1] + g11 * R[1, 1]
    out[0, 0] = m00 * g00 + m01 * g01
    out[0, 1] = m00 * g10 + m01 * g11
    out[1, 0] = out[0, 1]
    out[1, 1] = m10 * g10 + m11 * g11


@njit(cache=True, error_model="numpy")
def report_covariances(z, nb, R0, R_s, inflate, R_gate, R_meas, Pb_use, Pen0, Pgate, Pinv, lam):  # pragma: no cover
    """The new reports' ground covariances, first order in range and azimuth.

    z (n, 3) reports (m, rad, m/s) of problems nb (n,); R0 (3, 3) the region frame's
    R_enu_ecef, R_s (3, 3) the dwell sensor's; inflate (B,) the problems whose filters take
    R_gate; R_gate, R_meas (3, 3); Pb_use (B, 5, 5) each problem's bias covariance. G (2, 2)
    maps range and azimuth errors to the region frame (``measurement.horizontal_map_from_measurement``:
    the line of sight and across it times the range). Outputs: Pen0 = G R G' (R = R_gate where
    inflated, else R_meas), the initial covariance; Pgate = G R_gate G' + the bias share
    (``gating.Pb_gate``: isotropic, the larger of the range and cross-range variances); Pinv its
    inverse and lam its larger eigenvalue, in closed form (2 x 2: a d - b^2, and
    (a + d) / 2 + hypot((a - d) / 2, b)).
    """
    A = np.empty((2, 3))  # sensor ENU -> region frame
    for i in range(2):
        for k in range(3):
            A[i, k] = (R0[i, 0] * R_s[k, 0] + R0[i, 1] * R_s[k, 1]) + R0[i, 2] * R_s[k, 2]
    for q in range(z.shape[0]):
        r, c, s = z[q, 0], math.cos(z[q, 1]), math.sin(z[q, 1])
        g00, g10 = A[0, 0] * c + A[0, 1] * s, A[1, 0] * c + A[1, 1] * s
        g01, g11 = (A[0, 1] * c - A[0, 0] * s) * r, (A[1, 1] * c - A[1, 0] * s) * r
        b = nb[q]
        _grg(g00, g01, g10, g11, R_gate if inflate[b] else R_meas, Pen0[q])
        P = Pgate[q]
        _grg(g00, g01, g10, g11, R_gate, P)
        Pb = Pb_use[b]
        var_r = Pb[3, 3] + ((Pb[0, 0] + Pb[1, 1]) + Pb[2, 2]) / 3.0
        var_c = Pb[4, 4] * (r * r) + (Pb[0, 0] + Pb[1, 1]) / 2.0
        v = var_r if var_r >= var_c or math.isnan(var_r) else var_c
        P[0, 0] += v
        P[1, 1] += v
        a, o, d = P[0, 0], P[0, 1], P[1, 1]
        lam[q] = 0.5 * (a + d) + math.hypot(0.5 * (a - d), o)
        det = a * d - o * o
        Pinv[q, 0, 0], Pinv[q, 0, 1], Pinv[q, 1, 0], Pinv[q, 1, 1] = d / det, -o / det, -o / det, a / det


@njit(cache=True, error_model="numpy", parallel=True)
def ground_in_chunks(z, bias, X_s, R_s, origin_ecef, R0, grid, heights, iterations, en,
                     n_chunks):  # pragma: no cover - compiled
    """``kernels.ground_from_measurement`` of the n reports in n_chunks chunks run in parallel
    (``numba.prange``; each point's iteration is its own, so the same result for any n_chunks)."""
    n = z.shape[0]
    c_n = max(1, min(n, n_chunks))
    for c in prange(c_n):
        i0, i1 = c * n // c_n, (c + 1) * n // c_n
        kernels.ground_from_measurement(z[i0:i1], bias[i0:i1], X_s[i0:i1], R_s[i0:i1], origin_ecef, R0, grid, heights,
                                        iterations, en[i0:i1])


@njit(cache=True, error_model="numpy")
def locate(z, bias, corr, nj, n_cols, sensor, ground, iterations, static_rr_mps, out,
           n_chunks):  # pragma: no cover - compiled
    """Ground locations and static-candidate test of n new reports.

    z (n, 3) reports (m, rad, m/s), bias (n, 5) the bias estimate that locates each as a mover,
    corr (n,) bool its static location is without the bias (else the mover's), nj (n,) its
    report column (< n_cols); the dwell's sensor (``SensorState``: X_s (3,) ECEF m, R_s (3, 3),
    V_s (3,) m/s); the ground frame (``GroundArrays``); static_rr_mps: how far the range-rate
    may be from the ground's for a static candidate. Outputs into out (``LocatedReports``):
    en_m, en_s (n, 2) region-frame m, is_st (n,) bool, loc (n,) the location en_m is (reports
    of one loc have the same inputs and en_m).

    The locations are ``kernels.ground_from_measurement`` in n_chunks chunks run in parallel
    (``ground_in_chunks``; the same result for any n_chunks); a report located with a
    zero bias is located once whichever lanes and roles (mover, static) ask for it (the same
    report column, range and azimuth: the same inputs, so the same result). The static test
    is ``measurement.measure``'s range-rate of the ground point (``kernels._ground1``) at en_s.
    """
    X_s, R_s, V_s = sensor
    origin_ecef, R0, grid, heights = ground
    en_m, en_s, is_st, loc = out
    n = z.shape[0]
    zq = np.empty((2 * n, 2))
    bq = np.zeros((2 * n, 5))
    nxt = np.full(2 * n, -1, np.int64)  # the zero-bias requests of one report column, chained
    head = np.full(n_cols, -1, np.int64)
    src_m = np.empty(n, np.int64)
    src_s = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        zero = True
        for c in range(5):
            if not _same(bias[i, c], 0.0):
                zero = False
        for role in range(2):  # mover, static
            if role == 1 and not corr[i]:
                src_s[i] = src_m[i]
                continue
            r = -1
            if role == 1 or zero:  # a zero-bias location: asked for before?
                r = head[nj[i]]
                while r >= 0 and not (_same(zq[r, 0], z[i, 0]) and _same(zq[r, 1], z[i, 1])):
                    r = nxt[r]
            if r < 0:
                r = m
                m += 1
                zq[r, 0], zq[r, 1] = z[i, 0], z[i, 1]
                if role == 0 and not zero:
                    for c in range(5):
                        bq[r, c] = bias[i, c]
                else:
                    nxt[r] = head[nj[i]]
                    head[nj[i]] = r
            if role == 0:
                src_m[i] = r
            else:
                src_s[i] = r
    Xq = np.empty((m, 3))
    Rq = np.empty((m, 3, 3))
    for r in range(m):
        Xq[r] = X_s
        Rq[r] = R_s
    en = np.empty((m, 2))
    ground_in_chunks(zq[:m], bq[:m], Xq, Rq, origin_ecef, R0, grid, heights, iterations, en, n_chunks)
    # the range-rate of the ground at each static location
    rr0 = np.empty(m)
    want = np.zeros(m, np.bool_)
    for i in range(n):
        want[src_s[i]] = True
    X = np.empty(3)
    lla = np.empty(3)
    J = np.empty((3, 2))
    zero3 = np.zeros(3)
    zero5 = np.zeros(5)
    zz = np.empty(3)
    dd = np.empty((3, 3))
    dv = np.empty((3, 3))
    db = np.empty((3, 5))
    for r in range(m):
        if want[r]:
            kernels._ground1(en[r, 0], en[r, 1], origin_ecef, R0, grid, heights, X, lla, J)
            kernels._measure1(X, zero3, X_s, R_s, V_s, zero5, zz, dd, dv, db)
            rr0[r] = zz[2]
    for i in range(n):
        for c in range(2):
            en_m[i, c] = en[src_m[i], c]
            en_s[i, c] = en[src_s[i], c]
        loc[i] = src_m[i]
        is_st[i] = abs(z[i, 2] - rr0[src_s[i]]) <= static_rr_mps


@njit(cache=True, error_model="numpy")
def _free_slot(active, b, lo, hi, start):  # pragma: no cover - compiled
    """``pool.allocate``'s search: the first free entry of active[b, lo + start[b]:hi] (index
    from lo), -1 when none; advances start[b]."""
    p = first_free(active, b, lo, hi, lo + start[b])
    start[b] = p - lo + 1 if p >= 0 else hi - lo
    return p - lo if p >= 0 else -1


@njit(cache=True, error_model="numpy")
def start_tracks(new, cand, rule, sensor, roads, families, leaves, static_slots, road_slots,
                 rep_track_k):  # pragma: no cover - compiled
    """Start the new families and their leaves, in place on the pool's arrays.

    new (``NewReports``, (n,)): problem nb, report column nj, is_st, en_s (n, 2) m, Pen0 (n, 2,
    2) m^2, z (n, 3); cand (``RoadCandidates``): want (n,), ok, order, s_m (n, C)
    (``rank_roads``); rule (``LeafStart``): the new leaves' score, report ids, birth, status
    and speed sigmas; sensor (``SensorState``); roads the road table (``RoadArrays``);
    families, leaves, static_slots, road_slots: the pool's (``core.tracking.bundles``);
    rep_track_k (B, J) the new tracks' numbers by report.

    As ``pool.allocate`` per pass: families per problem in report order (``_start_families``:
    the lowest free family, or counted in ``dropped``), then the static leaves in report order
    (``_start_static_leaves``), then per candidate rank c = 0, 1, ... the road leaves in report
    order (``_start_road_leaves``), each in the lowest free slot of its kind.
    """
    ff = _start_families(new.nb, new.nj, cand.want, rule, families, rep_track_k)
    _start_static_leaves(new, ff, rule, families.f_best, leaves, static_slots)
    _start_road_leaves(new, ff, cand, rule, sensor, roads, families.f_best, leaves, road_slots)


@njit(cache=True, error_model="numpy")
def _start_families(nb, nj, want, rule, families, rep_track_k):  # pragma: no cover - compiled
    """A new tentative family for each new report that wants one (nb, nj, want (n,)), per problem
    in report order in the lowest free family (else counted in ``dropped``); returns ff (n,)
    each report's family (-1: none)."""
    f_active, f_uid, f_status, f_bits, f_chances = (families.f_active, families.f_uid, families.f_status,
                                                    families.f_bits, families.f_chances)
    f_misses, f_best, f_amb, f_sv = families.f_misses, families.f_best, families.f_amb, families.f_sv
    f_rn, f_born, next_uid, dropped = families.f_rn, families.f_born, families.next_uid, families.dropped
    n = nb.shape[0]
    B, F = f_active.shape
    start = np.zeros(B, np.int64)
    ff = np.full(n, -1, np.int64)
    for i in range(n):  # families
        if not want[i]:
            continue
        b = nb[i]
        f = _free_slot(f_active, b, 0, F, start)
        if f < 0:
            dropped[b] += 1
            continue
        ff[i] = f
        f_active[b, f] = True
        f_uid[b, f] = next_uid[b]
        next_uid[b] += 1
        f_status[b, f] = rule.tentative
        f_bits[b, f] = 1
        f_chances[b, f] = 1
        f_misses[b, f] = 0
        f_best[b, f] = -1
        f_amb[b, f] = True
        f_sv[b, f] = -1
        f_rn[b, f] = 0
        f_born[b, f] = rule.k
        rep_track_k[b, nj[i]] = f_uid[b, f]
    return ff


@njit(cache=True, error_model="numpy")
def _start_static_leaves(new, ff, rule, f_best, leaves, static_slots):  # pragma: no cover - compiled
    """The static leaves of the new families ff (n,) of the static candidates, in report order,
    each in its problem's lowest free static slot: at the static location en_s with covariance
    Pen0, the report as its prediction; it is its family's best leaf."""
    nb, nj, z, en_s, Pen0, is_st = new.nb, new.nj, new.z, new.en_s, new.Pen0, new.is_st
    xs, Pcs, zp_s = static_slots.xs, static_slots.Pcs, static_slots.zp_s
    B = f_best.shape[0]
    Ps = xs.shape[0] // B
    active = leaves.active
    start = np.zeros(B, np.int64)
    for i in range(nb.shape[0]):  # static leaves
        if ff[i] < 0 or not is_st[i]:
            continue
        b = nb[i]
        p = _free_slot(active, b, 0, Ps, start)
        if p < 0:
            continue
        _start_leaf(leaves, b, p, ff[i], rule.s0, nj[i] + rule.rid, nj[i], -1)
        fl = b * Ps + p
        for a in range(2):
            xs[fl, a] = en_s[i, a]
            for c in range(2):
                Pcs[fl, a, c] = Pen0[i, a, c]
        for a in range(3):
            zp_s[fl, a] = z[i, a]
        f_best[b, ff[i]] = p


@njit(cache=True, error_model="numpy")
def _start_road_leaves(new, ff, cand, rule, sensor, roads, f_best, leaves, road_slots):  # pragma: no cover - compiled
    """The road leaves of the new families ff (n,): per candidate rank c, the reports with a
    candidate there take, in report order, their problem's lowest free road slots; then each
    leaf starts at the candidate's arc length with the speed that explains the range-rate
    (``measurement.measure`` at the road point, with and without a unit speed along the road),
    the first-order variance of the arc length and a speed sigma from the range-rate's. The
    first leaf of a family without one is its best."""
    nb, nj, z, Pen0 = new.nb, new.nj, new.z, new.Pen0
    ok, order, s_m = cand.ok, cand.order, cand.s_m
    X_s, R_s, V_s = sensor
    xr, Pr, mu, xc, Pc, row_c = (road_slots.xr, road_slots.Pr, road_slots.mu, road_slots.xc, road_slots.Pc,
                                 road_slots.row_c)
    active = leaves.active
    s0, rid, speed_sigma_mps, rr_sigma_mps = rule.s0, rule.rid, rule.speed_sigma_mps, rule.rr_sigma_mps
    tab, offset, count, length_m, ds_m = roads  # out of the bundle once: a field read in a loop is a reference count
    n = nb.shape[0]
    B, P = active.shape
    Pm = xr.shape[0] // B
    Ps = P - Pm
    Mo = xr.shape[1]
    start = np.zeros(B, np.int64)
    took = np.empty(n, np.int64)
    slot = np.empty(n, np.int64)
    row = np.empty(ROW_WIDTH)
    V = np.empty(3)
    zero3 = np.zeros(3)
    zero5 = np.zeros(5)
    zz = np.empty(3)
    dd = np.empty((3, 3))
    dv = np.empty((3, 3))
    db = np.empty((3, 5))
    for c in range(order.shape[1]):  # road leaves, per candidate rank
        start[:] = 0
        m = 0
        for i in range(n):
            if ff[i] < 0 or not ok[i, c]:
                continue
            q = _free_slot(active, nb[i], Ps, P, start)
            if q >= 0:
                active[nb[i], Ps + q] = True
                took[m] = i
                slot[m] = q
                m += 1
        for t in range(m):
            i, q = took[t], slot[t]
            b, f, w, s = nb[i], ff[i], order[i, c], s_m[i, c]
            p = Ps + q
            _start_leaf(leaves, b, p, f, s0, nj[i] + rid, nj[i], w)
            kernels._road_lerp(tab, offset, count, length_m, ds_m, w, s, row)  # X, dX, d2X, en, tangent
            kernels._measure1(row[ROW_X:ROW_X + 3], zero3, X_s, R_s, V_s, zero5, zz, dd, dv, db)
            zr0 = zz[2]
            nrm = math.sqrt((row[ROW_DX] * row[ROW_DX] + row[ROW_DX + 1] * row[ROW_DX + 1])
                            + row[ROW_DX + 2] * row[ROW_DX + 2])
            for a in range(3):
                V[a] = row[ROW_DX + a] / nrm
            kernels._measure1(row[ROW_X:ROW_X + 3], V, X_s, R_s, V_s, zero5, zz, dd, dv, db)
            gain = zz[2] - zr0
            fast = abs(gain) > 0.2
            v0 = (z[i, 2] - zr0) / gain if fast else 0.0
            sv = speed_sigma_mps
            if fast:
                g = abs(gain) if abs(gain) > 1e-3 else 1e-3
                sv = min(rr_sigma_mps / g, speed_sigma_mps)
            var_s = _quad(row[ROW_TANGENT], row[ROW_TANGENT + 1], Pen0[i], m == 1)
            fl = b * Pm + q
            for mo in range(Mo):
                xr[fl, mo, 0] = s
                xr[fl, mo, 1] = v0
                Pr[fl, mo, 0, 0] = var_s
                Pr[fl, mo, 0, 1] = 0.0
                Pr[fl, mo, 1, 0] = 0.0
                Pr[fl, mo, 1, 1] = sv * sv
                mu[fl, mo] = 0.5
            xc[fl, 0] = s
            xc[fl, 1] = v0
            Pc[fl, 0, 0] = var_s
            Pc[fl, 0, 1] = 0.0
            Pc[fl, 1, 0] = 0.0
            Pc[fl, 1, 1] = sv * sv
            for a in range(ROW_WIDTH):
                row_c[fl, a] = row[a]
            if f_best[b, f] < 0:
                f_best[b, f] = p


@njit(cache=True, error_model="numpy")
def _start_leaf(leaves, b, p, f, s0, rid, j, w):  # pragma: no cover - compiled
    """``TrackPool.start_leaf`` of one slot (b, p) of leaves (``Leaves``)."""
    active, family, score, report, hist, road_key = leaves
    active[b, p] = True
    family[b, p] = f
    score[b, p] = s0
    report[b, p] = j
    for h in range(hist.shape[2]):
        hist[b, p, h] = -1
    hist[b, p, 0] = rid
    road_key[b, p] = w
