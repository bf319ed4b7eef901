"""Compiled kernels of the coupled (augmented) estimator (``core.tracking.coupled``, oracle, and
``core.tracking.coupled_tracker``, gnn / mht).

The joint state of one problem (one lane and run) is x (n,), P (n, n): both sensors' five biases
(nb = 5 S), then the static movers' (e, n) blocks (oracle; the tracker: surveyed locations),
then the movers' (s, s_dot) blocks (the tracker: its track blocks). The kernels loop over every
problem of the dwell (N = L R) in one compiled call, their arguments bundled in the named tuples
below (as ``core.kernels.bundles``), and use its structure:

* the time update is diagonal on the biases (exact OU: rows and columns scaled by F, + Q on the
  diagonal), the identity on the static blocks and a 2 x 2 shear s <- s + dt s_dot on each mover
  block, so it costs O(n nb) instead of the dense F P F' (``joint_predict``,
  ``joint_time_update``); the movers' IMM interaction and model-conditioned predictions (2 x 2
  blocks) come with it (``joint_predict``, ``blocks_predict``);
* a report measures 7 states (its target's block and the dwell sensor's five biases): the
  update is P - G' G with G = L^-1 P[idx] H' (L the Cholesky factor of S), which is
  P - K (P H')' for the optimal gain and so the Joseph form, in O(n^2) per report with
  contiguous inner loops; every entry is a sum of products G[r, a] G[r, b], so P stays exactly
  symmetric (``_report_update``); a mover's report is taken under each IMM model and collapsed
  in one pass (``_pair_update``); the tracker's own-only (Schmidt) reports take the Joseph form
  for their gain (``_lowrank_row``, ``_road_pair_row``, the former compiled updates);
* the reports of a dwell are taken one target after another within each problem, as the NumPy
  references do (``CoupledOracle`` / ``CoupledTracker`` with ``compiled = False``),
  relinearised at the current joint estimate (predictions ``_static_measure``,
  ``_road_measure``: the arithmetic of ``steps.static_predict`` / ``road_predict``);
* with the tracker a free block is uncorrelated with every state: the updates run over the
  problem's active states only, a prefix (the biases, the surveyed locations, the blocks up to
  the last used one);
* a joint covariance that has lost positive definiteness (the IMM model-conditioned block under
  shared cross-covariances can do that) gives an indefinite S: the updates then take it as the
  references do (``_whitened_gain``);
* ``joint_update`` and ``tracker_updates`` run their problems in chunks on numba's threads, as
  the tracker's phases (``core.tracking.parallel``; the same result on any number of threads).

What the kernels leave to Python: a block's start from its first report (the inversion onto the
terrain and the road projection, once per target and problem, and the rare restart of a lost
mover): ``joint_update`` stops a problem at the target that needs it and resumes after it; the
tracker's block starts and frees and its fiducial selection.

Tests: ``tests/tracking/test_coupled_kernels.py`` (compiled against the NumPy references, whole
runs, and the device updates against the dense Joseph update) and
``tests/tracking/test_coupled_tracker.py`` (``point_updates``, ``road_pair_updates``,
``joint_time_update`` against ``coupled_tracker.lowrank_update`` and the NumPy time update).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from core.kernels.steps import _ekf23, _ekf_scratch, _ground1, _map_share, _measure1, _road_lerp, _wrap
from core.tracking.gating import _inv3

_LOG_2PI = math.log(2.0 * math.pi)


# ----------------------------------------------------------------------------- bundles


class JointStates(NamedTuple):
    """The joint states of every problem: x (N, n), P (N, n, n)."""

    x: np.ndarray
    P: np.ndarray


class MoverModels(NamedTuple):
    """Each mover's IMM models per problem: model-conditioned states x (N, Tm, 2, 2) (s, s_dot),
    covariances P (N, Tm, 2, 2, 2), model probabilities mu (N, Tm, 2) and the predicted ones c
    (N, Tm, 2)."""

    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray
    c: np.ndarray


class PlainStatic(NamedTuple):
    """The static movers' tracks outside the joint state (no bias correction): x (N, Ts, 2),
    P (N, Ts, 2, 2)."""

    x: np.ndarray
    P: np.ndarray


class JointLayout(NamedTuple):
    """Where each target sits: block (T,) its block's first state in the joint state (-1: none),
    mover (T,) its mover index (its road; -1: static), static (T,) its static index (-1: mover);
    per problem in_joint (N, T) it is (or will be) a block, started (N, T) its block is in the
    state, valid (N, T) its track exists (before this dwell's reports)."""

    block: np.ndarray
    mover: np.ndarray
    static: np.ndarray
    in_joint: np.ndarray
    started: np.ndarray
    valid: np.ndarray


class JointDwell(NamedTuple):
    """One dwell's reports and the progress of the sequential updates: z (N, T, 3) each target's
    report, has (N, T) bool it has one; resume (N,) the target each problem starts from (T:
    nothing left), stop (N,) where it stopped (output; T: done, else the target whose block
    must be started in Python), n_used (N,) reports taken into the joint state (accumulated)."""

    z: np.ndarray
    has: np.ndarray
    resume: np.ndarray
    stop: np.ndarray
    n_used: np.ndarray


class BiasStep(NamedTuple):
    """The biases' exact OU step over dt: the transition F (5,) and noise Q (5,) diagonals of one
    sensor's five biases (every sensor's alike), n_sensors of them in the joint state."""

    F: np.ndarray
    Q: np.ndarray
    n_sensors: int


class TrackerDwell(NamedTuple):
    """The tracker's joint updates of one dwell (``CoupledTracker._updates``): per problem and
    family slot upd (B, F) the track's report updates its block (or surveyed location), on_survey
    (B, F) it updates the surveyed location f_sv (B, F) of its static track, own (B, F) a Schmidt
    update of the block alone; fam_blk (B, F) each track's block, best_rep (B, F) its report
    among z (B, J, 3); i_survey (U,) each surveyed location's first state; n_fixed the states
    before the first block (biases, surveyed locations)."""

    upd: np.ndarray
    on_survey: np.ndarray
    own: np.ndarray
    fam_blk: np.ndarray
    f_sv: np.ndarray
    best_rep: np.ndarray
    z: np.ndarray
    i_survey: np.ndarray
    n_fixed: int


class TrackLinks(NamedTuple):
    """Which tracker track each joint-state block mirrors (``CoupledTracker``): per problem and
    block blk_road (B, C) its road (-1: a static block, -2: free) and blk_uid (B, C) its track;
    the tracker pool's f_uid (B, F) each family slot's track and f_best (B, F) its best leaf;
    i_block (C,) each block's first state; the pool's static and road slots per problem Ps, Pm
    (a road leaf l of problem b is flat row b Pm + l - Ps, a static one b Ps + l)."""

    blk_road: np.ndarray
    blk_uid: np.ndarray
    f_uid: np.ndarray
    f_best: np.ndarray
    i_block: np.ndarray
    Ps: int
    Pm: int


class PoolRows(NamedTuple):
    """The tracker pool's flat per-slot arrays (``tracking.pool``): road slots' model states xr
    (B Pm, 2, 2), Pr (B Pm, 2, 2, 2), mu, c_r (B Pm, 2), combined xc (B Pm, 2), Pc (B Pm, 2, 2),
    row_c (B Pm, 13); static slots' xs (B Ps, 2), Pcs (B Ps, 2, 2)."""

    xr: np.ndarray
    Pr: np.ndarray
    mu: np.ndarray
    c_r: np.ndarray
    xc: np.ndarray
    Pc: np.ndarray
    row_c: np.ndarray
    xs: np.ndarray
    Pcs: np.ndarray


class SurveyLinks(NamedTuple):
    """The dwell's static tracks on a surveyed location: on_survey (B, F) bool, f_sv (B, F) the
    location of each family slot, i_survey (U,) each location's first state."""

    on_survey: np.ndarray
    f_sv: np.ndarray
    i_survey: np.ndarray


class BiasRecord(NamedTuple):
    """The dwell's bias outputs (views of ``interfaces.Record``'s rows): bias (N, S, 5), bias_var
    (N, S, 5), bias_P (L, Rc, S, 5, 5), bias_nees (N,) of the dwell sensor."""

    bias: np.ndarray
    bias_var: np.ndarray
    bias_P: np.ndarray
    bias_nees: np.ndarray


class JointTruth(NamedTuple):
    """What the record compares with at dwell k: truth_en (T, 2) each target's (e, n),
    truth_road (Tm, 2) each mover's (s, s_dot), bias (N, 5) the dwell sensor's true bias."""

    truth_en: np.ndarray
    truth_road: np.ndarray
    bias: np.ndarray


class JointRecord(NamedTuple):
    """The dwell's outputs (views of the dwell's rows of ``interfaces.Record``; problem p is lane
    p // R, run p % R): en (N, T, 2), P_en (L, Rc, T, 2, 2) (the first Rc runs), ven (N, T, 2)
    (movers only), mu1 (L, Rc, T) the manoeuvre probability (movers only), nees, nees_position
    (N, T) (NaN where no track), bias (N, S, 5), bias_var (N, S, 5) the variances, bias_P
    (L, Rc, S, 5, 5), bias_nees (N,) of the dwell sensor."""

    en: np.ndarray
    P_en: np.ndarray
    ven: np.ndarray
    mu1: np.ndarray
    nees: np.ndarray
    nees_position: np.ndarray
    bias: np.ndarray
    bias_var: np.ndarray
    bias_P: np.ndarray
    bias_nees: np.ndarray


# ----------------------------------------------------------------------------- devices


@njit(cache=True, error_model="numpy")
def _innovation_cov(Hl, PHt, idx, R, S, Si):  # pragma: no cover - compiled
    """S = Hl PHt[idx] + R (3 x 3, symmetrised) of a report measuring the states idx (k,), Hl
    (3, k), PHt (n, 3) = P[:, idx] Hl'; its inverse into Si; returns ln det S (-inf: not
    positive definite)."""
    for r in range(3):
        for c in range(3):
            acc = R[r, c]
            for q in range(idx.size):
                acc += Hl[r, q] * PHt[idx[q], c]
            S[r, c] = acc
    for r in range(3):
        for c in range(r + 1, 3):
            v = 0.5 * (S[r, c] + S[c, r])
            S[r, c] = v
            S[c, r] = v
    return _inv3(S, Si)


@njit(cache=True, error_model="numpy")
def _lowrank_row(x, P, idx, Hl, y, R, own, PHt, K, S, Si, u):  # pragma: no cover - compiled
    """``coupled_tracker.lowrank_update`` of one joint state x (n,), P (n, n), in place; returns
    ln N(y; 0, S).

    Loops over the n states (no temporaries): PHt = P[:, idx] Hl', S = Hl PHt[idx] + R
    (symmetrised), its closed-form inverse, K = PHt S^-1; the full update P -= K PHt' on the
    upper triangle, mirrored (P stays exactly symmetric), or the Schmidt update, which changes
    only the rows and columns of the block's two states.
    Scratch: PHt, K (n, 3), S, Si (3, 3), u (2, n)."""
    n, k = x.size, idx.size
    for a in range(n):
        for r in range(3):
            acc = 0.0
            for q in range(k):
                acc += P[a, idx[q]] * Hl[r, q]
            PHt[a, r] = acc
    logdet = _innovation_cov(Hl, PHt, idx, R, S, Si)
    if logdet == -np.inf:  # not positive definite: no update
        return -np.inf
    for a in range(n):
        for r in range(3):
            K[a, r] = PHt[a, 0] * Si[0, r] + PHt[a, 1] * Si[1, r] + PHt[a, 2] * Si[2, r]
    if own:  # the Schmidt update of the first two states of idx alone (Joseph form)
        for t in range(2):  # u[t] = K[i_t] PHt': the block rows of K H P
            it = idx[t]
            for b in range(n):
                u[t, b] = K[it, 0] * PHt[b, 0] + K[it, 1] * PHt[b, 1] + K[it, 2] * PHt[b, 2]
        for t in range(2):
            it = idx[t]
            for b in range(n):
                P[it, b] -= u[t, b]
                P[b, it] -= u[t, b]
        for t in range(2):  # + K S K' on the block
            for t2 in range(2):
                acc = 0.0
                for r in range(3):
                    for c in range(3):
                        acc += K[idx[t], r] * S[r, c] * K[idx[t2], c]
                P[idx[t], idx[t2]] += acc
        for t in range(2):
            it = idx[t]
            x[it] += K[it, 0] * y[0] + K[it, 1] * y[1] + K[it, 2] * y[2]
            for b in range(n):  # only the block's rows and columns changed: symmetrise those
                v = 0.5 * (P[it, b] + P[b, it])
                P[it, b] = v
                P[b, it] = v
    else:  # P - K PHt' on the upper triangle (K PHt' = PHt S^-1 PHt' is symmetric), mirrored
        for a in range(n):
            k0, k1, k2 = K[a, 0], K[a, 1], K[a, 2]
            for b in range(a, n):
                P[a, b] -= k0 * PHt[b, 0] + k1 * PHt[b, 1] + k2 * PHt[b, 2]
            x[a] += k0 * y[0] + k1 * y[1] + k2 * y[2]
        for a in range(n):
            for b in range(a + 1, n):
                P[b, a] = P[a, b]
    d2 = 0.0
    for r in range(3):
        for c in range(3):
            d2 += y[r] * Si[r, c] * y[c]
    return -0.5 * (d2 + logdet + 3 * _LOG_2PI)


_pair_scratch = njit(cache=True, error_model="numpy")(lambda n: (
    np.empty((2, n, 3)), np.empty((2, n, 3)), np.empty((2, n)), np.empty((3, 3)), np.empty((3, 3)),
    np.zeros((2, 2, 2)), np.empty(2), np.empty(2), np.empty(n), np.empty((14, n)), np.empty((14, n))))


@njit(cache=True, error_model="numpy")
def _road_pair_row(X, P, idx, xb, Pb, Hl, y, R, own, c, xb_out, Pb_out, w_out, scratch):  # pragma: no cover
    """A road track's report under each IMM model on one joint state X (n,), P (n, n), then the
    moment-matched collapse, in place; returns False (nothing changed) where a model's S is not
    positive definite. Model j's state sets the block (idx[:2]) to xb[j] (2,), Pb[j] (2, 2) (the
    cross-covariances shared) and takes the update with Hl[j] (3, k), y[j] (3,), R[j] (3, 3);
    the model posteriors' blocks go to xb_out (2, 2), Pb_out (2, 2, 2), the weights (c_j
    N(y_j; 0, S_j), normalised) to w_out (2,). own: the Schmidt update (the gain's block rows
    only).

    Neither model's posterior is formed: outside the block both priors are P, so the collapse
    sum_j w_j (P_j - dP_j + d_j d_j') is (w_0 + w_1) P plus a low-rank sum (dP_j = K_j H_j P_j;
    for own the Schmidt form, K_j zero outside the block, K_j H P + P H' K_j'), added on the
    upper triangle and mirrored (each term is symmetric: the symmetrisation); the block's 2 x 2
    entries are then set from the models' own priors. Scratch: ``_pair_scratch(n)``."""
    PHt, K, xs, S, Si, KSK, lw, w, xm, Lf, Rf = scratch
    n = X.shape[0]
    k = idx.shape[0]
    i0 = idx[0]
    o = own
    for j in range(2):
        for a in range(n):  # P_j H_j' : P on the columns idx, the block's rows from Pb
            inb = i0 <= a < i0 + 2
            for q in range(3):
                acc = 0.0
                for t in range(k):
                    if inb and t < 2:
                        acc += Pb[j, a - i0, t] * Hl[j, q, t]
                    else:
                        acc += P[a, idx[t]] * Hl[j, q, t]
                PHt[j, a, q] = acc
        logdet = _innovation_cov(Hl[j], PHt[j], idx, R[j], S, Si)
        if logdet == -np.inf:  # not positive definite: no update of this track
            return False
        for a in range(n):
            if o and not i0 <= a < i0 + 2:  # Schmidt: the gain's block rows only
                K[j, a, 0] = K[j, a, 1] = K[j, a, 2] = 0.0
                continue
            for q in range(3):
                K[j, a, q] = PHt[j, a, 0] * Si[0, q] + PHt[j, a, 1] * Si[1, q] + PHt[j, a, 2] * Si[2, q]
        if o:
            for t in range(2):
                for t2 in range(2):
                    acc = 0.0
                    for q in range(3):
                        for q2 in range(3):
                            acc += K[j, i0 + t, q] * S[q, q2] * K[j, i0 + t2, q2]
                    KSK[j, t, t2] = acc
        for a in range(n):
            xs[j, a] = X[a] + K[j, a, 0] * y[j, 0] + K[j, a, 1] * y[j, 1] + K[j, a, 2] * y[j, 2]
        for t in range(2):
            xs[j, i0 + t] = xb[j, t] + K[j, i0 + t, 0] * y[j, 0] + K[j, i0 + t, 1] * y[j, 1] \
                + K[j, i0 + t, 2] * y[j, 2]
        d2 = 0.0
        for q in range(3):
            for q2 in range(3):
                d2 += y[j, q] * Si[q, q2] * y[j, q2]
        lw[j] = math.log(max(c[j], 1e-300)) - 0.5 * (d2 + logdet + 3 * _LOG_2PI)
    top = max(lw[0], lw[1])
    w0, w1 = math.exp(lw[0] - top), math.exp(lw[1] - top)
    tot = w0 + w1
    w[0], w[1] = w0 / tot, w1 / tot
    for a in range(n):
        xm[a] = w[0] * xs[0, a] + w[1] * xs[1, a]
    nt = 0  # low-rank terms: -w_j K_j PHt_j' (and -w_j PHt_j K_j' for own), + w_j d_j d_j'
    for j in range(2):
        for q in range(3):
            for a in range(n):
                Lf[nt, a] = -w[j] * K[j, a, q]
                Rf[nt, a] = PHt[j, a, q]
            nt += 1
            if o:
                for a in range(n):
                    Lf[nt, a] = -w[j] * PHt[j, a, q]
                    Rf[nt, a] = K[j, a, q]
                nt += 1
        for a in range(n):
            d = xs[j, a] - xm[a]
            Lf[nt, a] = w[j] * d
            Rf[nt, a] = d
        nt += 1
    s_w = w[0] + w[1]
    for a in range(n):  # the upper triangle (every term is symmetric), then mirrored
        for b in range(a, n):
            P[a, b] *= s_w
        for t in range(nt):
            la = Lf[t, a]
            if la != 0.0:
                for b in range(a, n):
                    P[a, b] += la * Rf[t, b]
    for a in range(n):
        for b in range(a + 1, n):
            P[b, a] = P[a, b]
    for t in range(2):  # the block: each model's own prior there (+ K S K' for own)
        for t2 in range(2):
            a, b = i0 + t, i0 + t2
            acc = 0.0
            for j in range(2):
                v = Pb[j, t, t2] - (K[j, a, 0] * PHt[j, b, 0] + K[j, a, 1] * PHt[j, b, 1]
                                    + K[j, a, 2] * PHt[j, b, 2])
                if o:
                    v += KSK[j, t, t2] - (K[j, b, 0] * PHt[j, a, 0] + K[j, b, 1] * PHt[j, a, 1]
                                          + K[j, b, 2] * PHt[j, a, 2])
                Pb_out[j, t, t2] = v
                acc += w[j] * (v + (xs[j, a] - xm[a]) * (xs[j, b] - xm[b]))
            P[a, b] = acc
    for j in range(2):
        v = 0.5 * (Pb_out[j, 0, 1] + Pb_out[j, 1, 0])
        Pb_out[j, 0, 1] = Pb_out[j, 1, 0] = v
        xb_out[j, 0], xb_out[j, 1] = xs[j, i0], xs[j, i0 + 1]
    v = 0.5 * (P[i0, i0 + 1] + P[i0 + 1, i0])
    P[i0, i0 + 1] = P[i0 + 1, i0] = v
    for a in range(n):
        X[a] = xm[a]
    w_out[0], w_out[1] = w[0], w[1]
    return True


_fast_scratch = njit(cache=True, error_model="numpy")(lambda n: (
    np.empty((2, 3, n)), np.empty((2, 3, n)), np.empty((2, n)), np.empty((3, 3)), np.empty(3), np.empty(2),
    np.empty(n), np.empty((3, 3)), np.empty((3, 3))))


@njit(cache=True, error_model="numpy")
def _hp_rows(P, idx, Hl, Q, ne):  # pragma: no cover - compiled
    """Q (3, n) = Hl P[idx, :] (= (P H')' for a symmetric P) on the active states [0, ne) (every
    later state uncorrelated with them: ``tracker_updates``); the rows of P the report measures,
    read contiguously."""
    for r in range(3):
        for a in range(ne):
            Q[r, a] = 0.0
    for q in range(idx.size):
        row = idx[q]
        h0, h1, h2 = Hl[0, q], Hl[1, q], Hl[2, q]
        for a in range(ne):
            v = P[row, a]
            Q[0, a] += h0 * v
            Q[1, a] += h1 * v
            Q[2, a] += h2 * v


@njit(cache=True, error_model="numpy")
def _inv3_any(S, Si):  # pragma: no cover - compiled
    """Inverse of a symmetric 3 x 3 S (any sign of det) into Si; returns (ln |det S|, det S > 0)
    (-inf: S singular or not finite, Si not formed)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 1], S[1, 2], S[2, 2]
    A = d * f - e * e
    Bc = c * e - b * f
    C = b * e - c * d
    det = a * A + b * Bc + c * C
    if det == 0.0 or not math.isfinite(det):
        return -np.inf, False
    Si[0, 0] = A / det
    Si[0, 1] = Si[1, 0] = Bc / det
    Si[0, 2] = Si[2, 0] = C / det
    Si[1, 1] = (a * f - c * c) / det
    Si[1, 2] = Si[2, 1] = (b * c - a * e) / det
    Si[2, 2] = (a * d - b * b) / det
    return math.log(abs(det)), det > 0.0


@njit(cache=True, error_model="numpy")
def _whitened_gain(Q, Hl, idx, R, y, L, v, G, ne, S, Si, indefinite):  # pragma: no cover - compiled
    """The report's innovation covariance S = Hl Q[:, idx]' + R (symmetric by construction) and
    what its update needs, on the active states [0, ne); returns (ln |det S|, y' S^-1 y,
    whitened).

    whitened (S positive definite, the rule): its Cholesky factor L (3, 3), G (3, n) = L^-1 Q and
    v (3,) = L^-1 y; the gain is K = G' L^-1 = Q' S^-1, the covariance decrease K (P H')' = G' G
    (every entry a sum of products G[r, a] G[r, b]: exactly symmetric), the mean's update G' v.
    Else (an indefinite S, which a joint covariance that has lost positive definiteness gives),
    with ``indefinite`` (the oracle's NumPy reference: its LAPACK solve takes S as it is), else
    where det S > 0 (the tracker's reference, ``_lowrank_row``, updates unless det S <= 0): G =
    S^-1 Q, v = y, the decrease G' Q (to be symmetrised), the mean's update G' v again. ln |det
    S| -inf: no update, nothing formed. Scratch S, Si (3, 3)."""
    k = idx.size
    for r in range(3):
        for c in range(r + 1):
            acc = R[r, c]
            for q in range(k):
                acc += Hl[r, q] * Q[c, idx[q]]
            S[r, c] = acc
            S[c, r] = acc
    s00 = S[0, 0]
    l00 = math.sqrt(s00) if s00 > 0.0 else 0.0
    l10 = S[1, 0] / l00 if l00 > 0.0 else 0.0
    l20 = S[2, 0] / l00 if l00 > 0.0 else 0.0
    s11 = S[1, 1] - l10 * l10
    l11 = math.sqrt(s11) if s11 > 0.0 else 0.0
    l21 = (S[2, 1] - l20 * l10) / l11 if l11 > 0.0 else 0.0
    s22 = S[2, 2] - l20 * l20 - l21 * l21
    if not (l00 > 0.0 and l11 > 0.0 and s22 > 0.0):  # not positive definite: the general inverse
        logdet, positive = _inv3_any(S, Si)
        if logdet == -np.inf or not (indefinite or positive):
            return -np.inf, 0.0, False
        for r in range(3):
            s0, s1, s2 = Si[r, 0], Si[r, 1], Si[r, 2]
            for a in range(ne):
                G[r, a] = s0 * Q[0, a] + s1 * Q[1, a] + s2 * Q[2, a]
        d2 = 0.0
        for r in range(3):
            v[r] = y[r]
            for c in range(3):
                d2 += y[r] * Si[r, c] * y[c]
        return logdet, d2, False
    l22 = math.sqrt(s22)
    L[0, 0], L[1, 0], L[2, 0], L[1, 1], L[2, 1], L[2, 2] = l00, l10, l20, l11, l21, l22
    i00, i11, i22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    for a in range(ne):
        g0 = Q[0, a] * i00
        g1 = (Q[1, a] - l10 * g0) * i11
        G[0, a] = g0
        G[1, a] = g1
        G[2, a] = (Q[2, a] - l20 * g0 - l21 * g1) * i22
    v0 = y[0] * i00
    v1 = (y[1] - l10 * v0) * i11
    v2 = (y[2] - l20 * v0 - l21 * v1) * i22
    v[0], v[1], v[2] = v0, v1, v2
    return 2.0 * (math.log(l00) + math.log(l11) + math.log(l22)), v0 * v0 + v1 * v1 + v2 * v2, True


@njit(cache=True, error_model="numpy")
def _mirror(P, ne):  # pragma: no cover - compiled
    """The upper triangle of P[:ne, :ne] copied onto the lower one."""
    for a in range(ne):
        for b in range(a + 1, ne):
            P[b, a] = P[a, b]


@njit(cache=True, error_model="numpy")
def _symmetrise(P, ne):  # pragma: no cover - compiled
    """P[:ne, :ne] <- (P + P') / 2 there."""
    for a in range(ne):
        for b in range(a + 1, ne):
            v = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = v
            P[b, a] = v


@njit(cache=True, error_model="numpy")
def _decrease(x, P, G, B, v, ne):  # pragma: no cover - compiled
    """x[:ne] += G' v, P[:ne, :ne] -= G' B (``_report_update``)."""
    v0, v1, v2 = v[0], v[1], v[2]
    G0, G1, G2 = G[0], G[1], G[2]
    B0, B1, B2 = B[0], B[1], B[2]
    for a in range(ne):
        g0, g1, g2 = G0[a], G1[a], G2[a]
        x[a] += g0 * v0 + g1 * v1 + g2 * v2
        Pa = P[a]
        for b in range(ne):
            Pa[b] -= g0 * B0[b] + g1 * B1[b] + g2 * B2[b]


@njit(cache=True, error_model="numpy")
def _report_update(x, P, idx, Hl, y, R, w, ne, indefinite):  # pragma: no cover - compiled
    """One report's EKF update of a joint state x (n,), P (n, n) (symmetric), in place: the
    Jacobian Hl (3, k) on the states idx (k,), innovation y (3,), noise R (3, 3). P - G' G (the
    optimal gain's K (P H')', which the Joseph form equals; ``_whitened_gain``), exactly
    symmetric, in O(ne^2) with contiguous inner loops, on the active states [0, ne) only (every
    later state is uncorrelated with them: its gain is 0, nothing there changes); with an
    indefinite S the same update through S^-1, symmetrised (``_whitened_gain``: always with
    ``indefinite``, else where det S > 0).
    Returns ln N(y; 0, S) (with ln |det S|; -inf: no update, nothing changed). w:
    ``_fast_scratch(n)``."""
    Qs, Gs, _, L, v, _, _, S, Si = w
    Q, G = Qs[0], Gs[0]
    _hp_rows(P, idx, Hl, Q, ne)
    logdet, d2, white = _whitened_gain(Q, Hl, idx, R, y, L, v, G, ne, S, Si, indefinite)
    if logdet == -np.inf:
        return logdet
    if white:
        _decrease(x, P, G, G, v, ne)
    else:
        _decrease(x, P, G, Q, v, ne)
        _symmetrise(P, ne)
    return -0.5 * (d2 + logdet + 3 * _LOG_2PI)


@njit(cache=True, error_model="numpy")
def _collapse(P, s_w, w0, w1, A, d0, B, d1, ne):  # pragma: no cover - compiled
    """P[:ne, :ne] <- s_w P - w0 (A' A - d0 d0') - w1 (B' B - d1 d1') (``_pair_update``, both
    models' S positive definite: exactly symmetric)."""
    A0, A1, A2, B0, B1, B2 = A[0], A[1], A[2], B[0], B[1], B[2]
    for a in range(ne):
        a0, a1, a2, da = A0[a], A1[a], A2[a], d0[a]
        b0, b1, b2, db = B0[a], B1[a], B2[a], d1[a]
        Pa = P[a]
        for b in range(ne):
            Pa[b] = (s_w * Pa[b] - w0 * ((a0 * A0[b] + a1 * A1[b] + a2 * A2[b]) - da * d0[b])
                     - w1 * ((b0 * B0[b] + b1 * B1[b] + b2 * B2[b]) - db * d1[b]))


@njit(cache=True, error_model="numpy")
def _collapse_any(P, s_w, w0, w1, A, M, d0, B, N, d1, ne):  # pragma: no cover - compiled
    """``_collapse`` with the decreases A' M and B' N (an indefinite S: symmetrised after)."""
    A0, A1, A2, B0, B1, B2 = A[0], A[1], A[2], B[0], B[1], B[2]
    M0, M1, M2, N0, N1, N2 = M[0], M[1], M[2], N[0], N[1], N[2]
    for a in range(ne):
        a0, a1, a2, da = A0[a], A1[a], A2[a], d0[a]
        b0, b1, b2, db = B0[a], B1[a], B2[a], d1[a]
        Pa = P[a]
        for b in range(ne):
            Pa[b] = (s_w * Pa[b] - w0 * ((a0 * M0[b] + a1 * M1[b] + a2 * M2[b]) - da * d0[b])
                     - w1 * ((b0 * N0[b] + b1 * N1[b] + b2 * N2[b]) - db * d1[b]))


@njit(cache=True, error_model="numpy")
def _pair_update(x, P, idx, xb, Pb, Hl, y, R, c, xb_out, Pb_out, w_out, w, ne, indefinite):  # pragma: no cover
    """``_road_pair_row`` (not own) in the whitened form of ``_report_update``: a road report
    under each IMM model j (block idx[:2] at xb[j] (2,), Pb[j] (2, 2), the cross-covariances
    shared; Jacobian Hl[j] (3, k), innovation y[j], noise R[j] (3, 3)) on one joint state, then
    the moment-matched collapse, in place, on the active states [0, ne) (``_report_update``);
    False where a model's update is not made (``_report_update``; nothing changed). The collapse sum_j w_j (P - G_j' G_j
    + d_j d_j') (d_j = x_j - x) is one pass over P (exactly symmetric: sums of products
    u[a] u[b]; an indefinite S_j: G_j' Q_j, symmetrised); the block's 2 x 2 comes from each
    model's own prior (Pb[j] - G_j' G_j there). w: ``_fast_scratch(n)``."""
    Q, G, xs, L, v, lw, xm, S, Si = w
    k = idx.size
    i0 = idx[0]
    white0 = True
    white1 = True
    for j in range(2):
        _hp_rows(P, idx, Hl[j], Q[j], ne)
        for t in range(2):  # the block's columns: model j's own prior there
            a = i0 + t
            for r in range(3):
                acc = 0.0
                for q in range(k):
                    if q < 2:
                        acc += Hl[j, r, q] * Pb[j, q, t]
                    else:
                        acc += Hl[j, r, q] * P[idx[q], a]
                Q[j, r, a] = acc
        logdet, d2, white = _whitened_gain(Q[j], Hl[j], idx, R[j], y[j], L, v, G[j], ne, S, Si, indefinite)
        if logdet == -np.inf:
            return False
        if j == 0:
            white0 = white
        else:
            white1 = white
        v0, v1, v2 = v[0], v[1], v[2]
        for a in range(ne):
            xs[j, a] = x[a] + (G[j, 0, a] * v0 + G[j, 1, a] * v1 + G[j, 2, a] * v2)
        for t in range(2):
            a = i0 + t
            xs[j, a] = xb[j, t] + (G[j, 0, a] * v0 + G[j, 1, a] * v1 + G[j, 2, a] * v2)
        lw[j] = math.log(max(c[j], 1e-300)) - 0.5 * (d2 + logdet + 3 * _LOG_2PI)
    top = max(lw[0], lw[1])
    e0, e1 = math.exp(lw[0] - top), math.exp(lw[1] - top)
    tot = e0 + e1
    w0, w1 = e0 / tot, e1 / tot
    s_w = w0 + w1
    xb_out[0, 0], xb_out[0, 1] = xs[0, i0], xs[0, i0 + 1]
    xb_out[1, 0], xb_out[1, 1] = xs[1, i0], xs[1, i0 + 1]
    for a in range(ne):  # xs[j] becomes d_j = xs_j - xm (the block's posteriors kept above)
        xm[a] = w0 * xs[0, a] + w1 * xs[1, a]
        xs[0, a] -= xm[a]
        xs[1, a] -= xm[a]
    d0, d1 = xs[0], xs[1]
    M = G[0] if white0 else Q[0]  # the right-hand factors of the decreases
    N = G[1] if white1 else Q[1]
    if white0 and white1:
        _collapse(P, s_w, w0, w1, G[0], d0, G[1], d1, ne)
    else:
        _collapse_any(P, s_w, w0, w1, G[0], M, d0, G[1], N, d1, ne)
    for j in range(2):  # the block: each model's own posterior there
        F = M if j == 0 else N
        for t in range(2):
            for t2 in range(2):
                a, b = i0 + t, i0 + t2
                Pb_out[j, t, t2] = Pb[j, t, t2] - (G[j, 0, a] * F[0, b] + G[j, 1, a] * F[1, b]
                                                   + G[j, 2, a] * F[2, b])
        vv = 0.5 * (Pb_out[j, 0, 1] + Pb_out[j, 1, 0])
        Pb_out[j, 0, 1] = Pb_out[j, 1, 0] = vv
    if not (white0 and white1):
        _symmetrise(P, ne)
    for t in range(2):
        for t2 in range(2):
            a, b = i0 + t, i0 + t2
            P[a, b] = (w0 * (Pb_out[0, t, t2] + xs[0, a] * xs[0, b])
                       + w1 * (Pb_out[1, t, t2] + xs[1, a] * xs[1, b]))
    for a in range(ne):
        x[a] = xm[a]
    w_out[0], w_out[1] = w0, w1
    return True


_measure_scratch = njit(cache=True, error_model="numpy")(lambda: (
    np.empty(3), np.empty(3), np.empty((3, 2)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 5)),
    np.zeros(3), np.empty(13), np.empty(3)))


@njit(cache=True, error_model="numpy")
def _static_measure(e, nn, ground, sensor, bias, zp, Hl, w):  # pragma: no cover - compiled
    """Predicted report zp (3,) of the ground point (e, nn) with the biases ``bias`` (5,) and its
    Jacobian Hl (3, 7): w.r.t. (e, n) then the five biases; the arithmetic of
    ``steps.static_predict`` (so ``coupled.predict_static``). w: ``_measure_scratch()``."""
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    X, lla, J, dd, dv, db, zero3, _, _ = w
    _ground1(e, nn, origin, R0, grid, heights, X, lla, J)
    _measure1(X, zero3, X_s, R_s, V_s, bias, zp, dd, dv, db)
    for r in range(3):
        for col in range(2):
            acc = 0.0
            for a in range(3):
                rj = R_s[a, 0] * J[0, col] + R_s[a, 1] * J[1, col] + R_s[a, 2] * J[2, col]
                acc += dd[r, a] * rj
            Hl[r, col] = acc
        for a in range(5):
            Hl[r, 2 + a] = db[r, a]


@njit(cache=True, error_model="numpy")
def _road_measure(roads, road, s, s_dot, sensor, bias, zp, Hl, w):  # pragma: no cover - compiled
    """Predicted report zp (3,) of the road state (s, s_dot) on road ``road`` with the biases
    ``bias`` (5,) and its Jacobian Hl (3, 7): w.r.t. (s, s_dot) then the five biases; the
    arithmetic of ``steps.road_predict`` (so ``coupled.predict_road``). w: ``_measure_scratch()``."""
    tab, off, cnt, length, ds = roads
    X_s, R_s, V_s = sensor
    _, _, _, dd, dv, db, _, row, Vt = w
    _road_lerp(tab, off, cnt, length, ds, road, s, row)
    for a in range(3):
        Vt[a] = row[3 + a] * s_dot
    _measure1(row[0:3], Vt, X_s, R_s, V_s, bias, zp, dd, dv, db)
    for r in range(3):
        hs = 0.0
        hv = 0.0
        for a in range(3):
            rdx = R_s[a, 0] * row[3] + R_s[a, 1] * row[4] + R_s[a, 2] * row[5]
            rd2x = R_s[a, 0] * row[6] + R_s[a, 1] * row[7] + R_s[a, 2] * row[8]
            hs += dd[r, a] * rdx + dv[r, a] * rd2x * s_dot
            hv += dv[r, a] * rdx
        Hl[r, 0] = hs
        Hl[r, 1] = hv
        for a in range(5):
            Hl[r, 2 + a] = db[r, a]


@njit(cache=True, error_model="numpy")
def _gate_d2(P, idx, Hl, y, R, PHt, S, Si):  # pragma: no cover - compiled
    """y' S^-1 y with S = Hl P[idx][:, idx] Hl' + R (the report's predicted covariance over the
    whole joint state; as the NumPy reference's solve, whatever the sign of S; inf where S is
    singular)."""
    k = idx.size
    for t in range(k):
        a = idx[t]
        for r in range(3):
            acc = 0.0
            for q in range(k):
                acc += P[a, idx[q]] * Hl[r, q]
            PHt[a, r] = acc
    for r in range(3):
        for c in range(3):
            acc = R[r, c]
            for q in range(k):
                acc += Hl[r, q] * PHt[idx[q], c]
            S[r, c] = acc
    for r in range(3):
        for c in range(r + 1, 3):
            v = 0.5 * (S[r, c] + S[c, r])
            S[r, c] = v
            S[c, r] = v
    if _inv3_any(S, Si)[0] == -np.inf:
        return np.inf
    d2 = 0.0
    for r in range(3):
        for c in range(3):
            d2 += y[r] * Si[r, c] * y[c]
    return d2


@njit(cache=True, error_model="numpy")
def _nees2(e0, e1, a, b, c, d):  # pragma: no cover - compiled
    """``results.nees2`` of one 2-vector: e' P^-1 e by the closed-form inverse, NaN unless det > 0."""
    det = a * d - b * c
    if not det > 0:
        return np.nan
    return (d * e0 ** 2 - (b + c) * e0 * e1 + a * e1 ** 2) / det


# ----------------------------------------------------------------------------- steps


@njit(cache=True, error_model="numpy")
def joint_time_update(x, P, Fb, Qb, i_block, road, dt):  # pragma: no cover - compiled
    """The joint states' time update, in place: x (B, n), P (B, n, n); the nb = Fb.size bias
    states decay (x_b <- F x_b, P <- F P F' on their rows and columns, + diag Qb: exact OU);
    each road block (i_block[c], road (B, C) True) moves s <- s + dt s_dot (rows of every block
    first, then columns, as the NumPy form ``P[:, i, :] += d P[:, i + 1, :]`` ... does). Its
    process noise comes with the IMM prediction (``CoupledTracker.predict``)."""
    B, n = x.shape
    nb = Fb.size
    C = i_block.size
    for b in range(B):
        for a in range(nb):
            x[b, a] *= Fb[a]
            for c in range(n):
                P[b, a, c] *= Fb[a]
        for a in range(n):
            for c in range(nb):
                P[b, a, c] *= Fb[c]
        for a in range(nb):
            P[b, a, a] += Qb[a]
        for k in range(C):
            if road[b, k]:
                i = i_block[k]
                x[b, i] += dt * x[b, i + 1]
                for c in range(n):
                    P[b, i, c] += dt * P[b, i + 1, c]
        for k in range(C):
            if road[b, k]:
                i = i_block[k]
                for a in range(n):
                    P[b, a, i] += dt * P[b, a, i + 1]


@njit(cache=True, error_model="numpy")
def point_updates(X, P, rows, idx, Hl, y, R, own):  # pragma: no cover - compiled
    """``lowrank_update`` of the joint states X[rows[m]], P[rows[m]] in place (rows distinct)."""
    n = X.shape[1]
    PHt, K, S, Si, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((2, n))
    for m in range(rows.size):
        _lowrank_row(X[rows[m]], P[rows[m]], idx[m], Hl[m], y[m], R[m], own[m], PHt, K, S, Si, u)


@njit(cache=True, error_model="numpy")
def road_pair_updates(X, P, rows, idx, xb, Pb, Hl, y, R, own, c, xb_out, Pb_out, w_out):  # pragma: no cover
    """``_road_pair_row`` of the joint states X[r], P[r] (r = rows[m], distinct): track m's
    block idx[m, :2] under model j at xb[m, j], Pb[m, j], the update with Hl[m, j] (3, 7),
    y[m, j], R[m, j]; outputs xb_out[m], Pb_out[m], w_out[m] (left as they were where S is not
    positive definite). ``CoupledTracker._update_road``; tested against the NumPy composition
    of ``lowrank_update``."""
    scratch = _pair_scratch(X.shape[1])
    for m in range(rows.size):
        r = rows[m]
        _road_pair_row(X[r], P[r], idx[m], xb[m], Pb[m], Hl[m], y[m], R[m], own[m], c[m], xb_out[m], Pb_out[m],
                       w_out[m], scratch)


@njit(cache=True, error_model="numpy")
def joint_predict(states, models, ou, i_mover, started, motion, dt):  # pragma: no cover - compiled
    """The oracle coupled estimator's time update of every problem, in place (NumPy reference
    ``CoupledOracle.time_update`` with ``_imm_predict``).

    states (``JointStates``); models (``MoverModels``); ou (``BiasStep``) the biases' OU step;
    i_mover (Tm,) each mover block's first state; started
    (N, Tm) bool the mover's block is in the joint state; motion (``bundles.MotionModel``: Pi,
    q); dt the step. The biases decay (rows and columns scaled, + Qb), every mover block takes
    s <- s + dt s_dot on its rows then its columns (mover after mover), each mover's IMM
    interaction and model-conditioned prediction gives models.x, .P and c, and where the
    mover's block is started the joint state's block becomes their moment-matched combination
    (its cross-covariances are the shear's: both models share F)."""
    x, P = states
    xj, Pj, mu, c = models
    Pi, q = motion
    N, n = x.shape
    Fb, Qb, S = ou
    nb = 5 * S
    Tm = i_mover.size
    dt2, dt3 = dt * dt / 2.0, dt * dt * dt / 3.0
    x0 = np.empty((2, 2))
    P0 = np.empty((2, 2, 2))
    for p in range(N):
        for a in range(nb):
            fa = Fb[a % 5]
            x[p, a] *= fa
            for b in range(nb):
                P[p, a, b] *= fa * Fb[b % 5]
            for b in range(nb, n):
                P[p, a, b] *= fa
                P[p, b, a] *= fa
        for a in range(nb):
            P[p, a, a] += Qb[a % 5]
        for m in range(Tm):
            i = i_mover[m]
            x[p, i] += dt * x[p, i + 1]
            for b in range(n):
                P[p, i, b] += dt * P[p, i + 1, b]
            for a in range(n):
                P[p, a, i] += dt * P[p, a, i + 1]
        _mirror(P[p], n)  # the shears of two mover blocks round their cross-covariances differently
    for p in range(N):
        for m in range(Tm):
            for j in range(2):
                c[p, m, j] = Pi[0, j] * mu[p, m, 0] + Pi[1, j] * mu[p, m, 1]
            for j in range(2):
                cj = max(c[p, m, j], 1e-300)
                w0 = Pi[0, j] * mu[p, m, 0] / cj
                w1 = Pi[1, j] * mu[p, m, 1] / cj
                for a in range(2):
                    x0[j, a] = w0 * xj[p, m, 0, a] + w1 * xj[p, m, 1, a]
                for a in range(2):
                    for b in range(2):
                        P0[j, a, b] = (w0 * Pj[p, m, 0, a, b] + w1 * Pj[p, m, 1, a, b]) \
                            + (w0 * (xj[p, m, 0, a] - x0[j, a]) * (xj[p, m, 0, b] - x0[j, b])
                               + w1 * (xj[p, m, 1, a] - x0[j, a]) * (xj[p, m, 1, b] - x0[j, b]))
            for j in range(2):  # F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
                xj[p, m, j, 0] = x0[j, 0] + dt * x0[j, 1]
                xj[p, m, j, 1] = x0[j, 1]
                p00, p01, p10, p11 = P0[j, 0, 0], P0[j, 0, 1], P0[j, 1, 0], P0[j, 1, 1]
                Pj[p, m, j, 0, 0] = (p00 + dt * p10) + dt * (p01 + dt * p11) + q[j] * dt3
                Pj[p, m, j, 0, 1] = (p01 + dt * p11) + q[j] * dt2
                Pj[p, m, j, 1, 0] = (p10 + dt * p11) + q[j] * dt2
                Pj[p, m, j, 1, 1] = p11 + q[j] * dt
            if not started[p, m]:
                continue
            i = i_mover[m]
            for a in range(2):
                x[p, i + a] = c[p, m, 0] * xj[p, m, 0, a] + c[p, m, 1] * xj[p, m, 1, a]
            for a in range(2):
                for b in range(2):
                    acc = 0.0
                    for j in range(2):
                        acc += c[p, m, j] * (Pj[p, m, j, a, b] + (xj[p, m, j, a] - x[p, i + a])
                                             * (xj[p, m, j, b] - x[p, i + b]))
                    P[p, i + a, i + b] = acc


@njit(cache=True, error_model="numpy", parallel=True)
def joint_update(states, models, plain, layout, dwell, sensor, ground, roads, R_meas, s, gate, n_chunks):
    # pragma: no cover - compiled
    """``_joint_update_problems`` on every problem, in n_chunks chunks of consecutive problems run
    in parallel (as the tracker's phases: ``core.tracking.parallel``; no problem reads another's
    arrays: the same result for any n_chunks)."""
    N = states.x.shape[0]
    n = min(N, n_chunks)
    for c in prange(n):
        _joint_update_problems(c * N // n, (c + 1) * N // n, states, models, plain, layout, dwell, sensor, ground,
                               roads, R_meas, s, gate)


@njit(cache=True, error_model="numpy")
def _joint_update_problems(p0, p1, states, models, plain, layout, dwell, sensor, ground, roads, R_meas, s, gate):
    # pragma: no cover - compiled
    """The dwell's reports into the joint states of problems [p0, p1), target after target, in place (NumPy
    reference ``CoupledOracle.update``).

    states, models, plain, layout, dwell: the bundles above; sensor (``SensorState``), ground
    (``GroundArrays``), roads (``RoadArrays``); R_meas (3, 3); s the dwell's sensor; gate the
    lost-mover gate (``coupled.LOST_GATE``). For each problem p from target dwell.resume[p]:

    * a started static block with a report: the low-rank update with its Jacobian on the block
      and sensor s's biases (``_lowrank_row``);
    * a mover without a report (or not started): mu = c; a started mover with a report: if the
      report lies beyond the gate of the moment-matched block's prediction (S over the joint
      state) the problem stops there (the block restarts in Python), else the update under each
      IMM model and the collapse (``_road_pair_row``), the models' posteriors into models;
    * a target in the joint state with a report and no block yet: the problem stops there;
    * a static mover outside the joint state with a report and a track: its plain 2-state
      Joseph update (no bias), symmetrised; a first report is left to Python.

    dwell.stop[p]: the target where problem p stopped (T: it went through); dwell.n_used counts
    the reports of started blocks (a lost mover's included)."""
    x, P = states
    xj, Pj, mu, c = models
    xs, Ps = plain
    block, mover, static, in_joint, started, valid = layout
    z, has, resume, stop, n_used = dwell
    n = x.shape[1]
    T = block.size
    b0 = 5 * s
    idx = np.empty(7, np.int64)
    for a in range(5):
        idx[2 + a] = b0 + a
    zp = np.empty(3)
    y = np.empty(3)
    Hl = np.empty((3, 7))
    Hl2 = np.empty((2, 3, 7))
    y2 = np.empty((2, 3))
    R2 = np.empty((2, 3, 3))
    for j in range(2):
        for a in range(3):
            for b in range(3):
                R2[j, a, b] = R_meas[a, b]
    w = _measure_scratch()
    PHt, S, Si = np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3))  # the gate's
    fast = _fast_scratch(n)
    ekf = _ekf_scratch(2, 3)
    xo = np.empty(2)
    Po = np.empty((2, 2))
    xb_out = np.empty((2, 2))
    Pb_out = np.empty((2, 2, 2))
    w_out = np.empty(2)
    zero5 = np.zeros(5)
    for p in range(p0, p1):
        stop[p] = T
        if resume[p] > 0 and resume[p] < T:  # after a start in Python: P exactly symmetric again
            _mirror(P[p], n)
        for t in range(resume[p], T):
            i = block[t]
            m = mover[t]
            joint = in_joint[p, t]
            upd = has[p, t] and started[p, t] and joint
            if m >= 0 and not upd:
                mu[p, m, 0] = c[p, m, 0]
                mu[p, m, 1] = c[p, m, 1]
            if upd:
                n_used[p] += 1
                idx[0] = i
                idx[1] = i + 1
                bias = x[p, b0:b0 + 5]
                if m < 0:
                    _static_measure(x[p, i], x[p, i + 1], ground, sensor, bias, zp, Hl, w)
                    for a in range(3):
                        y[a] = z[p, t, a] - zp[a]
                    y[1] = _wrap(y[1])
                    _report_update(x[p], P[p], idx, Hl, y, R_meas, fast, n, True)
                else:
                    _road_measure(roads, m, x[p, i], x[p, i + 1], sensor, bias, zp, Hl, w)
                    for a in range(3):
                        y[a] = z[p, t, a] - zp[a]
                    y[1] = _wrap(y[1])
                    if _gate_d2(P[p], idx, Hl, y, R_meas, PHt, S, Si) > gate:  # lost: restart in Python
                        stop[p] = t
                        break
                    for j in range(2):
                        _road_measure(roads, m, xj[p, m, j, 0], xj[p, m, j, 1], sensor, bias, zp, Hl2[j], w)
                        for a in range(3):
                            y2[j, a] = z[p, t, a] - zp[a]
                        y2[j, 1] = _wrap(y2[j, 1])
                    if _pair_update(x[p], P[p], idx, xj[p, m], Pj[p, m], Hl2, y2, R2, c[p, m], xb_out, Pb_out, w_out,
                                    fast, n, True):
                        for j in range(2):
                            mu[p, m, j] = w_out[j]
                            for a in range(2):
                                xj[p, m, j, a] = xb_out[j, a]
                                for b in range(2):
                                    Pj[p, m, j, a, b] = Pb_out[j, a, b]
            elif joint and has[p, t] and not started[p, t]:  # a new block: started in Python
                stop[p] = t
                break
            elif not joint and m < 0 and has[p, t] and valid[p, t]:  # a plain static track
                jj = static[t]
                _static_measure(xs[p, jj, 0], xs[p, jj, 1], ground, sensor, zero5, zp, Hl, w)
                for a in range(3):
                    y[a] = z[p, t, a] - zp[a]
                y[1] = _wrap(y[1])
                _ekf23(xs[p, jj], Ps[p, jj], y, Hl[:, 0:2], R_meas, xo, Po, ekf)
                for a in range(2):
                    xs[p, jj, a] = xo[a]
                    for b in range(2):
                        Ps[p, jj, a, b] = 0.5 * (Po[a, b] + Po[b, a])


@njit(cache=True, error_model="numpy")
def joint_record(states, models, plain, layout, truth, roads, s, out):  # pragma: no cover - compiled
    """The dwell's outputs of every problem (NumPy reference ``CoupledOracle.record``) into out
    (``JointRecord``): static movers from their joint block (in the joint state) or their plain
    track, movers from their joint block on their road (the road table row at s: (e, n), the
    tangent), the NEES of each track in its own state (NaN where no track), the biases and
    their covariances, and the dwell sensor s's bias NEES against truth.bias (``_lu_solve``)."""
    x, P = states
    _, _, mu, _ = models
    xs, Ps = plain
    block, mover, static, in_joint, _, valid = layout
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
                jj = static[t]
                if i >= 0 and in_joint[p, t]:
                    e0, e1 = x[p, i], x[p, i + 1]
                    a, b, c, d = P[p, i, i], P[p, i, i + 1], P[p, i + 1, i], P[p, i + 1, i + 1]
                else:
                    e0, e1 = xs[p, jj, 0], xs[p, jj, 1]
                    a, b, c, d = Ps[p, jj, 0, 0], Ps[p, jj, 0, 1], Ps[p, jj, 1, 0], Ps[p, jj, 1, 1]
                en[p, t, 0], en[p, t, 1] = e0, e1
                if cov:
                    P_en[lane, run, t, 0, 0], P_en[lane, run, t, 0, 1] = a, b
                    P_en[lane, run, t, 1, 0], P_en[lane, run, t, 1, 1] = c, d
                v = _nees2(e0 - truth_en[t, 0], e1 - truth_en[t, 1], a, b, c, d)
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
                nees[p, t] = _nees2(e0, e1, pss, P[p, i, i + 1], P[p, i + 1, i], P[p, i + 1, i + 1])
                nees_pos[p, t] = e0 ** 2 / pss
            if not valid[p, t]:
                nees[p, t] = np.nan
                nees_pos[p, t] = np.nan
        _bias_row(x[p], P[p], b_true[p], s, BiasRecord(bias, bias_var, bias_P, bias_nees), p, lane, run, Lc, col, e)


@njit(cache=True, error_model="numpy")
def _bias_row(x, P, b_true, s, out, p, lane, run, Lc, col, e):  # pragma: no cover - compiled
    """Problem p's bias outputs (``BiasRecord``) from its joint state x (n,), P (n, n): every
    sensor's biases and their covariance (bias_P for the first Rc runs), and the dwell sensor
    s's NEES against b_true (5,) (``_lu_solve``). Scratch Lc (5, 5), col, e (5,)."""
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
    _lu_solve(P[5 * s:5 * s + 5, 5 * s:5 * s + 5], e, Lc, col)
    acc = 0.0
    for a in range(5):
        acc += (b_true[a] - x[5 * s + a]) * e[a]
    bias_nees[p] = acc


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def _lu_solve(A, b, LU, col):  # pragma: no cover - compiled
    """b <- A^-1 b for a square A (m, m) by LU with partial pivoting (LAPACK's gesv, which the
    NumPy reference's ``np.linalg.solve`` calls; any sign of A; NaN where A is singular).
    Scratch LU (m, m), col (m,)."""
    m = A.shape[0]
    for a in range(m):
        for c in range(m):
            LU[a, c] = A[a, c]
    for k in range(m):
        piv = k
        big = abs(LU[k, k])
        for a in range(k + 1, m):
            if abs(LU[a, k]) > big:
                big = abs(LU[a, k])
                piv = a
        if big == 0.0:
            for q in range(m):
                b[q] = np.nan
            return
        if piv != k:
            for c in range(m):
                LU[k, c], LU[piv, c] = LU[piv, c], LU[k, c]
            b[k], b[piv] = b[piv], b[k]
        for a in range(k + 1, m):
            f = LU[a, k] / LU[k, k]
            LU[a, k] = f
            for c in range(k + 1, m):
                LU[a, c] -= f * LU[k, c]
            b[a] -= f * b[k]
    for a in range(m - 1, -1, -1):
        acc = b[a]
        for c in range(a + 1, m):
            acc -= LU[a, c] * col[c]
        col[a] = acc / LU[a, a]
    for a in range(m):
        b[a] = col[a]


@njit(cache=True, error_model="numpy", parallel=True)
def tracker_updates(states, blocks, links, dwell, sensor, ground, roads, noise, s, n_chunks):  # pragma: no cover
    """``_tracker_updates_problems`` on every problem, in n_chunks chunks of consecutive problems
    run in parallel (as the tracker's phases: ``core.tracking.parallel``; no problem reads
    another's arrays: the same result for any n_chunks)."""
    B = states.x.shape[0]
    n = min(B, n_chunks)
    for c in prange(n):
        _tracker_updates_problems(c * B // n, (c + 1) * B // n, states, blocks, links, dwell, sensor, ground, roads,
                                  noise, s)


@njit(cache=True, error_model="numpy")
def _tracker_updates_problems(p0, p1, states, blocks, links, dwell, sensor, ground, roads, noise, s):
    # pragma: no cover - compiled
    """The measurement tracker's joint updates of a dwell, problems [p0, p1), in place (NumPy reference
    ``CoupledTracker._updates_reference``: one ``point_updates`` / ``road_pair_updates`` call per
    round, the predictions in NumPy).

    states (``JointStates``, (B, n)); blocks (``MoverModels`` over (B, C): each road block's
    model-conditioned states, predicted and updated model probabilities); links
    (``TrackLinks``); dwell (``TrackerDwell``): within each problem the tracks in family order,
    as the reference's rounds (problems are independent); sensor, ground, roads as in
    ``joint_update``; noise (``bundles.NoiseModel``: R_meas and each road's map-error variance,
    added to a road report's R as ``steps.road_predict`` does); s the dwell's sensor. Each
    update is predicted at the current joint estimate (the block, sensor s's biases): a point
    (static track, surveyed location) by ``_static_measure`` and the low-rank update, a road
    track under each IMM model and collapsed; own rows take the Schmidt form (``_lowrank_row``,
    ``_road_pair_row``), the others the whitened one (``_report_update``, ``_pair_update``) on
    the problem's active states [0, ne): the biases, surveyed locations and blocks up to the
    last used one (the free blocks after it are uncorrelated with them: their gains are 0).
    Each problem's P is mirrored before its first update (exactly symmetric)."""
    x, P = states
    xj, Pj, mu, c = blocks
    blk_road, _, _, _, i_block, _, _ = links
    upd, on_survey, own, fam_blk, f_sv, best_rep, z, i_survey, n_fixed = dwell
    R_meas, _, map_var = noise
    tab, off, cnt, length, ds = roads
    R_s = sensor[1]
    n = x.shape[1]
    C = blk_road.shape[1]
    F = upd.shape[1]
    b0 = 5 * s
    idx = np.empty(7, np.int64)
    for a in range(5):
        idx[2 + a] = b0 + a
    zp = np.empty(3)
    y = np.empty(3)
    Hl = np.empty((3, 7))
    Hl2 = np.empty((2, 3, 7))
    y2 = np.empty((2, 3))
    R2 = np.empty((2, 3, 3))
    w = _measure_scratch()
    dd = w[3]
    PHt, K, S, Si, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((2, n))
    pair = _pair_scratch(n)
    fast = _fast_scratch(n)
    xb_out = np.empty((2, 2))
    Pb_out = np.empty((2, 2, 2))
    w_out = np.empty(2)
    for p in range(p0, p1):
        first = True
        for f in range(F):
            if not upd[p, f]:
                continue
            if first:  # the active states; P exactly symmetric
                last = 0
                for cb in range(C):
                    if blk_road[p, cb] > -2:
                        last = cb + 1
                ne = n_fixed + 2 * last
                _mirror(P[p], ne)
                first = False
            if on_survey[p, f]:
                i, wr, cb = i_survey[f_sv[p, f]], -1, -1
            else:
                cb = fam_blk[p, f]
                i, wr = i_block[cb], blk_road[p, cb]
            idx[0] = i
            idx[1] = i + 1
            bias = x[p, b0:b0 + 5]
            zr = z[p, best_rep[p, f]]
            if wr < 0:
                _static_measure(x[p, i], x[p, i + 1], ground, sensor, bias, zp, Hl, w)
                for a in range(3):
                    y[a] = zr[a] - zp[a]
                y[1] = _wrap(y[1])
                if own[p, f]:
                    _lowrank_row(x[p], P[p], idx, Hl, y, R_meas, True, PHt, K, S, Si, u)
                else:
                    _report_update(x[p], P[p], idx, Hl, y, R_meas, fast, ne, False)
                continue
            for j in range(2):
                _road_measure(roads, wr, xj[p, cb, j, 0], xj[p, cb, j, 1], sensor, bias, zp, Hl2[j], w)
                for a in range(3):
                    y2[j, a] = zr[a] - zp[a]
                y2[j, 1] = _wrap(y2[j, 1])
                for a in range(3):
                    for b in range(3):
                        R2[j, a, b] = R_meas[a, b]
                if map_var.shape[0] > 0 and map_var[wr] > 0.0:
                    _map_share(tab, off, cnt, length, ds, wr, xj[p, cb, j, 0], R_s, dd, map_var[wr], R2[j])
            if own[p, f]:
                ok = _road_pair_row(x[p], P[p], idx, xj[p, cb], Pj[p, cb], Hl2, y2, R2, True, c[p, cb], xb_out,
                                    Pb_out, w_out, pair)
            else:
                ok = _pair_update(x[p], P[p], idx, xj[p, cb], Pj[p, cb], Hl2, y2, R2, c[p, cb], xb_out, Pb_out,
                                  w_out, fast, ne, False)
            if ok:
                for j in range(2):
                    mu[p, cb, j] = w_out[j]
                    for a in range(2):
                        xj[p, cb, j, a] = xb_out[j, a]
                        for b in range(2):
                            Pj[p, cb, j, a, b] = Pb_out[j, a, b]


@njit(cache=True, error_model="numpy")
def stale_blocks(links, f_active, road_key, stale):  # pragma: no cover - compiled
    """stale (B, C) <- the used blocks whose track is gone, or whose best leaf is now on another
    road or of another kind (NumPy reference ``CoupledTracker._free_stale`` with ``compiled =
    False``); returns whether any is."""
    blk_road, blk_uid, f_uid, f_best, _, Ps, _ = links
    B, C = blk_road.shape
    found = False
    for b in range(B):
        for c in range(C):
            stale[b, c] = False
            if blk_road[b, c] == -2:
                continue
            f = _family(f_uid[b], blk_uid[b, c])
            leaf = f_best[b, f]
            alive = f_active[b, f] and f_uid[b, f] == blk_uid[b, c] and leaf >= 0
            leaf = max(leaf, 0)
            road_now = road_key[b, leaf] if leaf >= Ps else -1
            if not alive or road_now != blk_road[b, c]:
                stale[b, c] = True
                found = True
    return found


@njit(cache=True, error_model="numpy")
def _family(f_uid, uid):  # pragma: no cover - compiled
    """The first family slot holding track uid (0 where none: as ``np.argmax`` of no match)."""
    for f in range(f_uid.size):
        if f_uid[f] == uid:
            return f
    return 0


@njit(cache=True, error_model="numpy")
def blocks_predict(states, blocks, links, pool):  # pragma: no cover - compiled
    """Each road block's IMM prediction from its track's best leaf, in place (NumPy reference
    ``CoupledTracker.predict`` with ``compiled = False``): the leaf's model-conditioned states,
    covariances and predicted model probabilities (pool, ``PoolRows``) into blocks
    (``MoverModels``: x, P, c) and their moment-matched combination into the joint state's
    block (its cross-covariances are the joint time update's)."""
    x, P = states
    xj, Pj, _, cj = blocks
    blk_road, blk_uid, f_uid, f_best, i_block, Ps, Pm = links
    xr, Pr, _, c_r, _, _, _, _, _ = pool
    B, C = blk_road.shape
    for b in range(B):
        for c in range(C):
            if blk_road[b, c] < 0:
                continue
            f = _family(f_uid[b], blk_uid[b, c])
            fl = b * Pm + f_best[b, f] - Ps
            for j in range(2):
                cj[b, c, j] = c_r[fl, j]
                for a in range(2):
                    xj[b, c, j, a] = xr[fl, j, a]
                    for q in range(2):
                        Pj[b, c, j, a, q] = Pr[fl, j, a, q]
            i = i_block[c]
            for a in range(2):
                x[b, i + a] = cj[b, c, 0] * xj[b, c, 0, a] + cj[b, c, 1] * xj[b, c, 1, a]
            for a in range(2):
                for q in range(2):
                    acc = 0.0
                    for j in range(2):
                        acc += cj[b, c, j] * (Pj[b, c, j, a, q] + (xj[b, c, j, a] - x[b, i + a])
                                              * (xj[b, c, j, q] - x[b, i + q]))
                    P[b, i + a, i + q] = acc


@njit(cache=True, error_model="numpy")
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
