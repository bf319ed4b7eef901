"""Gating: the dwell's reports as each problem sees them, and every (slot, report) pair's
log-likelihood inside the bias-aware gate.

S = H P H' + R + H_b P_b H_b', with H_b = dz/db of the slot's prediction (``road_predict`` /
``static_predict``) and P_b the predicted bias covariance of the lane (zero in lanes that
estimate nothing): the exact first-order share of the bias uncertainty, with the correlation
between range bias and line-of-sight platform offset that the bias filter learns. A pair is in
the gate when y' S^-1 y <= chi2_3(``gate_probability``) (the smallest over the IMM models); its
log-likelihood is ln sum_m c_m N(y; 0, S_m).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from core.kernels import steps as kernels
from core.kernels.bundles import RoadPrediction, StaticPrediction
from core.kernels.linalg import inv3_spd, quad3
from core.simulation import FALSE_ALARM_MAX_RANGE_RATE_MPS
from core.tracking.parallel import thread_chunks

LOST_GATE = 30.66
"""chi-square, 3 dof, at 1 - 1e-6 (scipy.stats.chi2.ppf(1 - 1e-6, 3) = 30.664): the lost-track
gate of a mover's report (``road_outside_gate``). An oracle track's report beyond it updates
nothing, and the second of three, or the first after ``LOST_COAST_S`` without a report, restarts
the track from it (``oracle.OracleAssociation.update``); the coupled estimator's
``CoupledEstimator._outside_gate`` restarts on the first. A consistent filter puts a report there
once in 10^6."""

LOST_COAST_S = 30.0
"""A mover track that has had no report for longer than this (s) restarts on its first report
beyond ``LOST_GATE``; otherwise it takes a second one (``oracle`` module docstring): after a long
coast (an MDV notch through a speed change) a report that far off means a lost track, not an
outlier."""


class DwellReports(NamedTuple):
    """The dwell's reports per problem: z (B, J, 3) (NaN-free), z_ok (B, J) a report is in the
    slot, label (R, J) its true target (-1 false), ln_beta (B, J) the false-report density, r_slant
    (B, J) the slant range used for it."""

    z: np.ndarray
    z_ok: np.ndarray
    label: np.ndarray
    ln_beta: np.ndarray
    r_slant: np.ndarray


class GateScores(NamedTuple):
    """What the gate writes per problem and slot: ll (B, P, J) each (slot, report) pair's
    log-likelihood (-inf outside the gate), srr (B, P) the slot's range-rate innovation variance."""

    ll: np.ndarray
    srr: np.ndarray


def beta_density(per_km2: float, range_m, mdv_mps: float):
    """Reports per m rad (m/s) in measurement space from a density per km^2 of ground, at slant
    range r: lambda r / (2 (v_max - MDV)) (ground area dA = r dr dtheta; the range-rates of false
    reports spread over MDV < |v| < v_max, core.simulation.false_alarms)."""
    width = 2.0 * max(FALSE_ALARM_MAX_RANGE_RATE_MPS - mdv_mps, 1.0)
    return per_km2 * 1e-6 * np.asarray(range_m) / width


def dwell_reports(meas, k: int, unbiased_b, run_of, fa_density: float, mdv_mps: float) -> DwellReports:
    """The dwell's reports as each problem's lane sees them (biased or not): the targets' reports
    (``Measurements.dwell_reports``'s order: targets first, then false reports), NaN-free
    (``np.nan_to_num``'s rule), in one compiled pass (``gather_reports``)."""
    B = run_of.size
    R, T = meas.z_biased.shape[1:3]
    J = T + meas.false_z.shape[2]
    z, z_ok, label = np.empty((B, J, 3)), np.empty((B, J), bool), np.empty((R, J), np.int64)
    gather_reports(meas.z_biased[k], meas.z_unbiased[k], meas.false_z[k], meas.detected[k], meas.false_valid[k],
                   np.ascontiguousarray(unbiased_b), np.ascontiguousarray(run_of), z, z_ok, label)
    r_slant = np.maximum(z[..., 0], 1.0)
    return DwellReports(z, z_ok, label, np.log(beta_density(fa_density, r_slant, mdv_mps)), r_slant)


@njit(cache=True, error_model="numpy")
def gather_reports(zb, zu, fz, det, fval, unbiased_b, run_of, z, z_ok, label):  # pragma: no cover - compiled
    """z (B, J, 3), z_ok (B, J) of every problem b from its run's reports: the targets' biased
    zb or unbiased zu (R, T, 3) (unbiased_b (B,)), then the false reports fz (R, F, 3); NaN to 0
    and +-inf to the largest finite value (as ``np.nan_to_num``); z_ok from det (R, T) and fval
    (R, F). label (R, J): each report's target (-1 for a false or missing report)."""
    R, T = det.shape
    F = fval.shape[1]
    big = np.finfo(np.float64).max
    for r in range(R):
        for j in range(T):
            label[r, j] = j if det[r, j] else -1
        for j in range(F):
            label[r, T + j] = -1
    for b in range(run_of.size):
        r = run_of[b]
        for j in range(T + F):
            for a in range(3):
                if j < T:
                    v = zu[r, j, a] if unbiased_b[b] else zb[r, j, a]
                else:
                    v = fz[r, j - T, a]
                if math.isnan(v):
                    v = 0.0
                elif v == np.inf:
                    v = big
                elif v == -np.inf:
                    v = -big
                z[b, j, a] = v
            z_ok[b, j] = det[r, j] if j < T else fval[r, j - T]


def Pb_gate(Pb_use, zn):
    """(n, 2, 2) ground covariance of a new report's location from the bias estimate's
    uncertainty, first order and isotropic (range and cross-range shares)."""
    rng = zn[:, 0]
    var_r = Pb_use[:, 3, 3] + np.trace(Pb_use[:, :3, :3], axis1=1, axis2=2) / 3.0
    var_c = Pb_use[:, 4, 4] * rng**2 + (Pb_use[:, 0, 0] + Pb_use[:, 1, 1]) / 2.0
    return np.maximum(var_r, var_c)[:, None, None] * np.eye(2)


def gate(pool, reports: DwellReports, Pb_use, gate_chi2: float, out=None):
    """(ll (B, P, J), srr (B, P)) of every slot and report (``gate_reports``), with the bias
    share of S from each problem's predicted bias covariance Pb_use (B, 5, 5). out: the (ll,
    srr) of the previous dwell to rewrite in place (only the rows of slots active now or
    written since are touched), else new arrays."""
    B, P = pool.active.shape
    J = reports.z.shape[1]
    ll, srr = out if out is not None else (np.full((B, P, J), -np.inf), np.full((B, P), np.nan))
    gate_reports(StaticPrediction(pool.zp_s, pool.H_s, pool.Rm_s, pool.Hb_s), pool.Pcs,
                 RoadPrediction(pool.c_r, pool.zp_r, pool.H_r, pool.Rm_r, pool.Hb_r), pool.Pr, pool.active,
                 np.ascontiguousarray(Pb_use), reports.z, reports.z_ok, gate_chi2, ll, srr, thread_chunks(B))
    return ll, srr


# ---------------------------------------------------------------------------------------------
# compiled steps

@njit(cache=True, error_model="numpy")
def _slot_S(H, P, Rk, Hb, Pb, S, T):  # pragma: no cover - compiled
    """S = H P H' + R + Hb Pb Hb' of one slot (3 x 3); T (3, 5, 5) scratch: the products
    Hb[r, a] Pb[a, c], formed once for the three columns q (each term is (Hb Pb) Hb[q, c], in
    the same order as summing Hb[r, a] Pb[a, c] Hb[q, c] term by term)."""
    for r in range(3):
        for a in range(5):
            for c in range(5):
                T[r, a, c] = Hb[r, a] * Pb[a, c]
    for r in range(3):
        for q in range(3):
            acc = Rk[r, q]
            for a in range(2):
                for c in range(2):
                    acc += H[r, a] * P[a, c] * H[q, c]
            for a in range(5):
                for c in range(5):
                    acc += T[r, a, c] * Hb[q, c]
            S[r, q] = acc


@njit(cache=True, error_model="numpy")
def _zero_5x5(Pb):  # pragma: no cover - compiled
    """Pb (5, 5) is all zeros (+0 or -0): a lane that estimates nothing (``BiasPrediction.P_used``)."""
    for a in range(5):
        for c in range(5):
            if Pb[a, c] != 0.0:
                return False
    return True


@njit(cache=True, error_model="numpy")
def _finite_3x5(Hb):  # pragma: no cover - compiled
    """Every entry of Hb (3, 5) is finite."""
    for r in range(3):
        for a in range(5):
            if not math.isfinite(Hb[r, a]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def _slot_S_upper(H, P, Rk, Hb, Pb, pb_zero, S, T):  # pragma: no cover - compiled
    """The upper triangle S[r, q], q >= r, of ``_slot_S``, bit for bit, the rest of S not written:
    the gate reads no more (S[2, 2], and ``inv3_spd`` reads the upper triangle), so the three
    entries below the diagonal, a third of the bias share's products, are not formed.

    pb_zero: Pb is all zeros (``_zero_5x5``, a lane that estimates nothing); then, where Hb is
    finite (``_finite_3x5``), each bias term T[r, a, c] Hb[q, c] = (Hb[r, a] Pb[a, c]) Hb[q, c] is
    +0 or -0, and acc + (+-0) is acc for every acc but a zero (IEEE 754: x + (+-0) = x for x != 0,
    NaN and +-inf included; -0 + +0 = +0), so an entry whose sum before the bias share is not zero
    is that sum, with none of the share's 25 products (nor T's 75) formed; an entry whose sum is
    zero, or any entry where Hb is not finite, takes the share's terms as ``_slot_S`` does
    (tests/tracking/test_gating_reports.py: against ``_slot_S`` on adversarial zeros and
    non-finite entries)."""
    skip = pb_zero and _finite_3x5(Hb)
    have_T = False
    for r in range(3):
        for q in range(r, 3):
            acc = Rk[r, q]
            for a in range(2):
                for c in range(2):
                    acc += H[r, a] * P[a, c] * H[q, c]
            if skip and acc != 0.0:
                S[r, q] = acc
                continue
            if not have_T:
                for rr in range(3):
                    for a in range(5):
                        for c in range(5):
                            T[rr, a, c] = Hb[rr, a] * Pb[a, c]
                have_T = True
            for a in range(5):
                for c in range(5):
                    acc += T[r, a, c] * Hb[q, c]
            S[r, q] = acc


@njit(cache=True, error_model="numpy")
def _gate_reports_problems(b0, b1, static, P_s, road, P_r, active, Pb, z, z_ok, gate, scores):
    # pragma: no cover - compiled
    """Gate and score every (slot, report) pair of every problem.

    Static slots: static (``bundles.StaticPrediction``, (B*Ps, ...)), P_s (B*Ps, 2, 2); road slots
    per IMM model: road (``RoadPrediction``, (B*Pm, Mo, ...)), P_r (B*Pm, Mo, 2, 2); active
    (B, Ps + Pm); Pb (B, 5, 5) each problem's predicted bias covariance; z (B, J, 3), z_ok
    (B, J); gate: chi-square threshold. S = H P H' + R + Hb Pb Hb' per slot and model, its upper
    triangle only, without the bias share's products where Pb is zero (``_slot_S_upper``). Outputs
    (scores, ``GateScores``): ll (B, Ps + Pm, J): log-likelihood ln sum_m c_m N(y; 0, S_m), -inf
    outside the gate; srr (B, Ps + Pm): the range-rate innovation variance (the first model's for
    road slots).
    Rewritten in place: on entry every row with a finite ll has srr set (a row is written with
    its srr, and copied with it), so an inactive slot's row is reset to -inf / NaN only where
    its srr is set; rows already clear are not touched.
    """
    zp_s, H_s, R_s, Hb_s = static
    c_r, zp_r, H_r, R_r, Hb_r = road
    ll, srr = scores
    B, P, J = ll.shape
    Ps = zp_s.shape[0] // B
    Pm = P - Ps
    Mo = c_r.shape[1]
    S = np.empty((3, 3))
    T = np.empty((3, 5, 5))
    Si = np.empty((Mo, 3, 3))
    lds = np.empty(Mo)
    y = np.empty(3)
    zpm = np.empty((Mo, 3))
    cm = np.empty(Mo)
    log2pi3 = 3.0 * math.log(2.0 * math.pi)
    for b in range(b0, b1):
        pb_zero = _zero_5x5(Pb[b])
        for p in range(P):
            if not active[b, p]:
                if not math.isnan(srr[b, p]):
                    for j in range(J):
                        ll[b, p, j] = -np.inf
                    srr[b, p] = np.nan
                continue
            for j in range(J):
                ll[b, p, j] = -np.inf
            if p < Ps:
                i = b * Ps + p
                _slot_S_upper(H_s[i], P_s[i], R_s[i], Hb_s[i], Pb[b], pb_zero, S, T)
                srr[b, p] = S[2, 2]
                lds[0] = inv3_spd(S, Si[0])
                for a in range(3):
                    zpm[0, a] = zp_s[i, a]
                cm[0] = 1.0
                nm = 1
            else:
                i = b * Pm + (p - Ps)
                for m in range(Mo):
                    _slot_S_upper(H_r[i, m], P_r[i, m], R_r[i, m], Hb_r[i, m], Pb[b], pb_zero, S, T)
                    if m == 0:
                        srr[b, p] = S[2, 2]
                    lds[m] = inv3_spd(S, Si[m])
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
                    d2 = quad3(y, Si[m])
                    best = min(best, d2)
                    lm = math.log(cm[m]) - 0.5 * (d2 + lds[m] + log2pi3)
                    if lm > lmax:
                        tot = tot * math.exp(lmax - lm) + 1.0 if lmax > -np.inf else 1.0
                        lmax = lm
                    else:
                        tot += math.exp(lm - lmax)
                if best <= gate:
                    ll[b, p, j] = lmax + math.log(tot)


@njit(cache=True, error_model="numpy", parallel=True)
def gate_reports(static, P_s, road, P_r, active, Pb, z, z_ok, gate, ll, srr, n_chunks):  # pragma: no cover - compiled
    """``_gate_reports_problems`` on every problem b, in n_chunks chunks of consecutive problems run
    in parallel (see ``core.tracking.parallel``); the same result for any n_chunks."""
    B = active.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _gate_reports_problems(c * B // n, (c + 1) * B // n, static, P_s, road, P_r, active, Pb, z, z_ok, gate,
                               GateScores(ll, srr))


@njit(cache=True, error_model="numpy")
def road_outside_gate(road, P_r, Pb, per_problem, z, upd, gate, out):  # pragma: no cover - compiled
    """out (N,) bool: road track i has a report (upd (N,)) outside the gate under every IMM model.

    road (``RoadPrediction``, (N, Mo, ...)) and P_r (N, Mo, 2, 2) the tracks' predictions
    (``kernels.road_predict``, before the update); Pb (B, 5, 5) the predicted bias covariance of
    each problem (zero in lanes that estimate nothing), track i in problem i // per_problem; z
    (N, 3) each track's report. The distance is y' S^-1 y with S = H P H' + R + Hb Pb Hb'
    (``_slot_S``, the measurement tracker's gate), the smallest over the models; out[i] when it
    exceeds gate (``LOST_GATE``). A model whose S is not positive definite is skipped; a track
    with none is not out. The bias share only shrinks the distance, so it is formed only for the
    rare report that lies beyond the gate of S without it (H P H' + R) under every model."""
    _, zp, H, Rk, Hb = road
    N, Mo = zp.shape[0], zp.shape[1]
    S = np.empty((3, 3))
    T = np.empty((3, 5, 5))
    Si = np.empty((3, 3))
    y = np.empty((Mo, 3))
    for i in range(N):
        out[i] = False
        if not upd[i]:
            continue
        inside = False
        for m in range(Mo):
            for a in range(3):
                y[m, a] = z[i, a] - zp[i, m, a]
            y[m, 1] = kernels._wrap(y[m, 1])
            for a in range(3):
                for c in range(3):
                    acc = Rk[i, m, a, c]
                    for e in range(2):
                        for f in range(2):
                            acc += H[i, m, a, e] * P_r[i, m, e, f] * H[i, m, c, f]
                    S[a, c] = acc
            if inv3_spd(S, Si) == -np.inf:
                continue
            if quad3(y[m], Si) <= gate:
                inside = True
                break
        if inside:
            continue
        best = np.inf
        for m in range(Mo):
            _slot_S(H[i, m], P_r[i, m], Rk[i, m], Hb[i, m], Pb[i // per_problem], S, T)
            if inv3_spd(S, Si) == -np.inf:
                continue
            best = min(best, quad3(y[m], Si))
        out[i] = gate < best < np.inf

