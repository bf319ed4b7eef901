"""Compiled outputs of the coupled estimator (``core.kernels.coupled_steps``): each dwell's
record (targets' (e, n), covariances, velocities, NEES; the biases and their NEES) and the
tracker's write-back of every block's marginal into its track's best leaf. Every static mover
is a block of the joint state (the fiducials and, with own-only updates, the others: no plain
static tracks, ``core.tracking.coupled``).

Tests: ``tests/tracking/test_coupled_kernels.py``, ``tests/tracking/test_coupled_tracker.py``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from core.kernels.coupled_bundles import BiasRecord
from core.kernels.coupled_predict import _family
from core.kernels.devices import _road_lerp
from core.kernels.linalg import lu_solve, quad2


@njit(cache=True, nogil=True, error_model="numpy")
def joint_record(states, models, layout, truth, roads, s, out):  # pragma: no cover - compiled
    """The dwell's outputs of every problem (NumPy reference ``CoupledEstimator.record``) into out
    (``JointRecord``): static movers from their joint block, movers from their joint block on
    their road (the road table row at s: (e, n), the tangent), the NEES of each track in its own
    state (NaN where no track), the biases and their covariances, and the dwell sensor s's bias
    NEES against truth.bias (``linalg.lu_solve``)."""
    x, P = states
    _, _, mu, _ = models
    block, mover, _, _, valid = layout
    truth_en, truth_road, b_true = truth
    tab, off, cnt, length, ds = roads
    en, P_en, ven, mu1, nees, nees_pos, bias, bias_var, bias_P, bias_nees = out
    N, n = x.shape
    T = block.size
    L, Rc = P_en.shape[0], P_en.shape[1]
    R = N // L
    row = np.empty(13)
    Lc = np.zeros((5, 5))
    col = np.empty(5)
    e = np.empty(5)
    for p in range(N):
        lane, run = p // R, p % R
        cov = run < Rc
        for t in range(T):
            i = block[t]
            m = mover[t]
            if m < 0:
                e0, e1 = x[p, i], x[p, i + 1]
                a, b, c, d = P[p, i, i], P[p, i, i + 1], P[p, i + 1, i], P[p, i + 1, i + 1]
                en[p, t, 0], en[p, t, 1] = e0, e1
                if cov:
                    P_en[lane, run, t, 0, 0], P_en[lane, run, t, 0, 1] = a, b
                    P_en[lane, run, t, 1, 0], P_en[lane, run, t, 1, 1] = c, d
                v = quad2(e0 - truth_en[t, 0], e1 - truth_en[t, 1], a, b, c, d)
                nees[p, t] = v
                nees_pos[p, t] = v
            else:
                s_, sd = x[p, i], x[p, i + 1]
                _road_lerp(tab, off, cnt, length, ds, m, s_, row)
                en[p, t, 0], en[p, t, 1] = row[9], row[10]
                pss = P[p, i, i]
                for a in range(2):
                    ven[p, t, a] = row[11 + a] * sd
                if cov:
                    for a in range(2):
                        for b in range(2):
                            P_en[lane, run, t, a, b] = pss * row[11 + a] * row[11 + b]
                    mu1[lane, run, t] = mu[p, m, 1]
                e0, e1 = s_ - truth_road[m, 0], sd - truth_road[m, 1]
                nees[p, t] = quad2(e0, e1, pss, P[p, i, i + 1], P[p, i + 1, i], P[p, i + 1, i + 1])
                nees_pos[p, t] = e0 ** 2 / pss
            if not valid[p, t]:
                nees[p, t] = np.nan
                nees_pos[p, t] = np.nan
        _bias_row(x[p], P[p], b_true[p], s, BiasRecord(bias, bias_var, bias_P, bias_nees), p, lane, run, Lc, col, e)


@njit(cache=True, nogil=True, error_model="numpy")
def _bias_row(x, P, b_true, s, out, p, lane, run, Lc, col, e):  # pragma: no cover - compiled
    """Problem p's bias outputs (``BiasRecord``) from its joint state x (n,), P (n, n): every
    sensor's biases and their covariance (bias_P for the first Rc runs), and the dwell sensor
    s's NEES against b_true (5,) (``linalg.lu_solve``). Scratch Lc (5, 5), col, e (5,)."""
    bias, bias_var, bias_P, bias_nees = out
    S = bias.shape[1]
    cov = run < bias_P.shape[1]
    for q in range(S):
        for a in range(5):
            bias[p, q, a] = x[5 * q + a]
            bias_var[p, q, a] = P[5 * q + a, 5 * q + a]
            if cov:
                for b in range(5):
                    bias_P[lane, run, q, a, b] = P[5 * q + a, 5 * q + b]
    for a in range(5):
        e[a] = b_true[a] - x[5 * s + a]
    lu_solve(P[5 * s:5 * s + 5, 5 * s:5 * s + 5], e, Lc, col)
    acc = 0.0
    for a in range(5):
        acc += (b_true[a] - x[5 * s + a]) * e[a]
    bias_nees[p] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def joint_bias_record(states, b_true, s, out):  # pragma: no cover - compiled
    """Every problem's bias outputs (``BiasRecord``; ``_bias_row``; NumPy reference
    ``CoupledTracker.record`` with ``compiled = False``); b_true (N, 5) the dwell sensor s's
    true bias. Problem p is lane p // R, run p % R."""
    x, P = states
    N = x.shape[0]
    R = N // out.bias_P.shape[0]
    Lc = np.zeros((5, 5))
    col = np.empty(5)
    e = np.empty(5)
    for p in range(N):
        _bias_row(x[p], P[p], b_true[p], s, out, p, p // R, p % R, Lc, col, e)


@njit(cache=True, nogil=True, error_model="numpy")
def blocks_write_back(states, blocks, links, pool, roads, survey):  # pragma: no cover - compiled
    """Every block's marginal into its track's best leaf, in place (NumPy reference
    ``CoupledTracker._write_back`` with ``compiled = False``): a road block's models (blocks)
    and its combination (the joint block; row_c the road table row at its arc length), a static
    block's point; then each static track on a surveyed location (survey, ``SurveyLinks``) takes
    the location's marginal."""
    x, P = states
    xj, Pj, mu_j, _ = blocks
    blk_road, blk_uid, f_uid, f_best, i_block, Ps, Pm = links
    xr, Pr, mu, _, xc, Pc, row_c, xs, Pcs = pool
    tab, off, cnt, length, ds = roads
    on_survey, f_sv, i_survey = survey
    B, C = blk_road.shape
    for b in range(B):
        for c in range(C):
            w = blk_road[b, c]
            if w < -1:
                continue
            leaf = f_best[b, _family(f_uid[b], blk_uid[b, c])]
            i = i_block[c]
            if w >= 0:
                fl = b * Pm + leaf - Ps
                for j in range(2):
                    mu[fl, j] = mu_j[b, c, j]
                    for a in range(2):
                        xr[fl, j, a] = xj[b, c, j, a]
                        for q in range(2):
                            Pr[fl, j, a, q] = Pj[b, c, j, a, q]
                for a in range(2):
                    xc[fl, a] = x[b, i + a]
                    for q in range(2):
                        Pc[fl, a, q] = P[b, i + a, i + q]
                _road_lerp(tab, off, cnt, length, ds, w, x[b, i], row_c[fl])
            else:
                fl = b * Ps + leaf
                for a in range(2):
                    xs[fl, a] = x[b, i + a]
                    for q in range(2):
                        Pcs[fl, a, q] = P[b, i + a, i + q]
    F = on_survey.shape[1]
    for b in range(B):
        for f in range(F):
            if not on_survey[b, f]:
                continue
            i = i_survey[f_sv[b, f]]
            fl = b * Ps + f_best[b, f]
            for a in range(2):
                xs[fl, a] = x[b, i + a]
                for q in range(2):
                    Pcs[fl, a, q] = P[b, i + a, i + q]
