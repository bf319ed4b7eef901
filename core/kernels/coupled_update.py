"""Compiled report updates of one joint state (the coupled estimator's device functions, called
by ``core.kernels.coupled_steps``'s dwell updates).

* the whitened update P - G' G (G = L^-1 P[idx] H', L the Cholesky factor of S): the optimal
  gain's K (P H')', so the Joseph form, exactly symmetric, in O(ne^2) on the active states
  (``_whitened_gain``, ``_report_update``); an indefinite S through S^-1, symmetrised;
* a road report under each IMM model and the moment-matched collapse in one pass over P
  (``_pair_update``, ``_collapse``);
* the tracker's low-rank form with the Schmidt (own-only) option (``_lowrank_row``,
  ``_road_pair_row``; ``point_updates``, ``road_pair_updates`` over many rows, tested against
  ``coupled_tracker.lowrank_update``);
* the lost-mover gate: a road report's distance over the joint state under each IMM model,
  from the gains of its update (``_pair_update``).

The 3 x 3 inverses and quadratic forms are ``core.kernels.linalg``'s. Tests:
``tests/tracking/test_coupled_kernels.py``, ``tests/tracking/test_coupled_tracker.py``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.kernels.coupled_bundles import PairPosterior, PairPrior, PairReport
from core.kernels.linalg import inv3_spd, inv3_sym, quad3

_LOG_2PI = math.log(2.0 * math.pi)


@njit(cache=True, nogil=True, error_model="numpy")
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
    return inv3_spd(S, Si)


@njit(cache=True, nogil=True, error_model="numpy")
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
    return -0.5 * (quad3(y, Si) + logdet + 3 * _LOG_2PI)


@njit(cache=True, nogil=True, error_model="numpy")
def _pair_scratch(n):  # pragma: no cover - compiled
    """``_road_pair_row``'s scratch for n states. A named function, not a lambda: numba names a
    cached lambda's code after its qualname, the same for every lambda of a module, and a cached
    caller then linked another lambda's code (a 'Function type returns ... but resty=' error)."""
    return (np.empty((2, n, 3)), np.empty((2, n, 3)), np.empty((2, n)), np.empty((3, 3)), np.empty((3, 3)),
            np.zeros((2, 2, 2)), np.empty(2), np.empty(2), np.empty(n), np.empty((14, n)), np.empty((14, n)))


@njit(cache=True, nogil=True, error_model="numpy")
def _road_pair_row(X, P, idx, prior, report, own, out, scratch):  # pragma: no cover - compiled
    """A road track's report under each IMM model on one joint state X (n,), P (n, n), then the
    moment-matched collapse, in place; returns False (nothing changed) where a model's S is not
    positive definite. Model j's state (prior, ``PairPrior``) sets the block (idx[:2]) to xb[j]
    (2,), Pb[j] (2, 2) (the cross-covariances shared) and takes the update with (report,
    ``PairReport``) Hl[j] (3, k), y[j] (3,), R[j] (3, 3); the model posteriors' blocks go to
    (out, ``PairPosterior``) xb_out (2, 2), Pb_out (2, 2, 2), the weights (c_j N(y_j; 0, S_j),
    normalised) to w_out (2,). own: the Schmidt update (the gain's block rows only).

    Neither model's posterior is formed: outside the block both priors are P, so the collapse
    sum_j w_j (P_j - dP_j + d_j d_j') is (w_0 + w_1) P plus a low-rank sum (dP_j = K_j H_j P_j;
    for own the Schmidt form, K_j zero outside the block, K_j H P + P H' K_j'), added on the
    upper triangle and mirrored (each term is symmetric: the symmetrisation); the block's 2 x 2
    entries are then set from the models' own priors. Scratch: ``_pair_scratch(n)``."""
    PHt, K, xs, S, Si, KSK, lw, w, xm, Lf, Rf = scratch
    xb, Pb, c = prior
    Hl, y, R = report
    xb_out, Pb_out, w_out = out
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
        d2 = quad3(y[j], Si)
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


@njit(cache=True, nogil=True, error_model="numpy")
def _fast_scratch(n):  # pragma: no cover - compiled
    """``_report_update`` / ``_pair_update``'s scratch for n states (a named function: see
    ``_pair_scratch``)."""
    return (np.empty((2, 3, n)), np.empty((2, 3, n)), np.empty((2, n)), np.empty((3, 3)), np.empty(3), np.empty(2),
            np.empty(n), np.empty((3, 3)), np.empty((3, 3)))


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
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
    S| -inf: no update, nothing formed. Whitened, ln det S is left to the caller that wants it
    (0 is returned; ``_chol_logdet(L)``): its three logarithms are a third of this function's
    time, and a static report's update needs no likelihood. Scratch S, Si (3, 3)."""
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
        logdet, positive = inv3_sym(S, Si)
        if logdet == -np.inf or not (indefinite or positive):
            return -np.inf, 0.0, False
        for r in range(3):
            s0, s1, s2 = Si[r, 0], Si[r, 1], Si[r, 2]
            for a in range(ne):
                G[r, a] = s0 * Q[0, a] + s1 * Q[1, a] + s2 * Q[2, a]
        for r in range(3):
            v[r] = y[r]
        return logdet, quad3(y, Si), False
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
    return 0.0, v0 * v0 + v1 * v1 + v2 * v2, True


@njit(cache=True, nogil=True, error_model="numpy")
def _chol_logdet(L):  # pragma: no cover - compiled
    """ln det S = 2 sum ln L_ii of S's Cholesky factor L (3, 3) (``_whitened_gain``)."""
    return 2.0 * (math.log(L[0, 0]) + math.log(L[1, 1]) + math.log(L[2, 2]))


@njit(cache=True, nogil=True, error_model="numpy")
def _mirror(P, ne):  # pragma: no cover - compiled
    """The upper triangle of P[:ne, :ne] copied onto the lower one, a row of it at a time (its
    stores contiguous: half the time of writing it column by column)."""
    for b in range(1, ne):
        Pb = P[b]
        for a in range(b):
            Pb[a] = P[a, b]


@njit(cache=True, nogil=True, error_model="numpy")
def _symmetrise(P, ne):  # pragma: no cover - compiled
    """P[:ne, :ne] <- (P + P') / 2 there."""
    for a in range(ne):
        for b in range(a + 1, ne):
            v = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = v
            P[b, a] = v


@njit(cache=True, nogil=True, error_model="numpy")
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


@njit(cache=True, nogil=True, error_model="numpy")
def _report_update(x, P, idx, Hl, y, R, w, ne, indefinite, likelihood):  # pragma: no cover - compiled
    """One report's EKF update of a joint state x (n,), P (n, n) (symmetric), in place: the
    Jacobian Hl (3, k) on the states idx (k,), innovation y (3,), noise R (3, 3). P - G' G (the
    optimal gain's K (P H')', which the Joseph form equals; ``_whitened_gain``), exactly
    symmetric, in O(ne^2) with contiguous inner loops, on the active states [0, ne) only (every
    later state is uncorrelated with them: its gain is 0, nothing there changes); with an
    indefinite S the same update through S^-1, symmetrised (``_whitened_gain``: always with
    ``indefinite``, else where det S > 0).
    Returns ln N(y; 0, S) (with ln |det S|; -inf: no update, nothing changed; without
    ``likelihood``, which the dwell updates never use, ln |det S| is left out of it where S
    is positive definite: ``_whitened_gain``). w: ``_fast_scratch(n)``."""
    Qs, Gs, _, L, v, _, _, S, Si = w
    Q, G = Qs[0], Gs[0]
    _hp_rows(P, idx, Hl, Q, ne)
    logdet, d2, white = _whitened_gain(Q, Hl, idx, R, y, L, v, G, ne, S, Si, indefinite)
    if logdet == -np.inf:
        return logdet
    if white and likelihood:
        logdet = _chol_logdet(L)
    if white:
        _decrease(x, P, G, G, v, ne)
    else:
        _decrease(x, P, G, Q, v, ne)
        _symmetrise(P, ne)
    return -0.5 * (d2 + logdet + 3 * _LOG_2PI)


@njit(cache=True, nogil=True, error_model="numpy")
def _collapse_any(P, s_w, w0, w1, A, M, d0, B, N, d1, ne):  # pragma: no cover - compiled
    """P[:ne, :ne] <- s_w P - w0 (A' M - d0 d0') - w1 (B' N - d1 d1') (``_pair_update``). With
    both models' S positive definite the right-hand factors are the left ones (M = A, N = B) and
    the result is exactly symmetric; with an indefinite S they differ, symmetrised after."""
    A0, A1, A2, B0, B1, B2 = A[0], A[1], A[2], B[0], B[1], B[2]
    M0, M1, M2, N0, N1, N2 = M[0], M[1], M[2], N[0], N[1], N[2]
    for a in range(ne):
        a0, a1, a2, da = A0[a], A1[a], A2[a], d0[a]
        b0, b1, b2, db = B0[a], B1[a], B2[a], d1[a]
        Pa = P[a]
        for b in range(ne):
            Pa[b] = (s_w * Pa[b] - w0 * ((a0 * M0[b] + a1 * M1[b] + a2 * M2[b]) - da * d0[b])
                     - w1 * ((b0 * N0[b] + b1 * N1[b] + b2 * N2[b]) - db * d1[b]))


PAIR_SKIPPED, PAIR_UPDATED, PAIR_BEYOND_GATE = 0, 1, 2
"""What ``_pair_update`` did: nothing (a model's S singular), the update, or nothing because the
report lies beyond the gate under both models."""


@njit(cache=True, nogil=True, error_model="numpy")
def _pair_update(x, P, idx, prior, report, out, w, ne, indefinite, gate):  # pragma: no cover - compiled
    """``_road_pair_row`` (not own) in the whitened form of ``_report_update``: a road report
    under each IMM model j (prior, ``PairPrior``: block idx[:2] at xb[j] (2,), Pb[j] (2, 2), the
    cross-covariances shared; report, ``PairReport``: Jacobian Hl[j] (3, k), innovation y[j],
    noise R[j] (3, 3)) on one joint state, then the moment-matched collapse, in place, on the
    active states [0, ne) (``_report_update``); the models' posteriors and weights into out
    (``PairPosterior``); False where a model's update is not made (``_report_update``; nothing
    changed). gate: the lost-mover gate (``coupled.LOST_GATE``; inf: none): where the report's
    distance y_j' S_j^-1 y_j (|L_j^-1 y_j|^2, S_j over the whole joint state, the block at model
    j's own prior) is beyond it under both models (the smaller over the models whose S_j is
    positive definite, none: not beyond), nothing changes and PAIR_BEYOND_GATE is returned
    (the gate of ``_joint_update_problems``, from the gains the update computes anyway); else
    PAIR_UPDATED, or PAIR_SKIPPED where a model's S is singular. The collapse
    sum_j w_j (P - G_j' G_j + d_j d_j') (d_j = x_j - x) is one pass over
    P (exactly symmetric: sums of products u[a] u[b]; an indefinite S_j: G_j' Q_j, symmetrised);
    the block's 2 x 2 comes from each model's own prior (Pb[j] - G_j' G_j there). w:
    ``_fast_scratch(n)``."""
    Q, G, xs, L, v, lw, xm, S, Si = w
    xb, Pb, c = prior
    Hl, y, R = report
    xb_out, Pb_out, w_out = out
    k = idx.size
    i0 = idx[0]
    white0 = True
    white1 = True
    singular = False
    d2_min = np.inf  # the gate's distance: the smaller over the positive definite S_j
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
            singular = True
            continue
        if white:
            d2_min = min(d2_min, d2)
            logdet = _chol_logdet(L)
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
    if gate < d2_min < np.inf:
        return PAIR_BEYOND_GATE
    if singular:
        return PAIR_SKIPPED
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
    return PAIR_UPDATED


@njit(cache=True, nogil=True, error_model="numpy")
def point_updates(X, P, rows, idx, Hl, y, R, own):  # pragma: no cover - compiled
    """``lowrank_update`` of the joint states X[rows[m]], P[rows[m]] in place (rows distinct)."""
    n = X.shape[1]
    PHt, K, S, Si, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((2, n))
    for m in range(rows.size):
        _lowrank_row(X[rows[m]], P[rows[m]], idx[m], Hl[m], y[m], R[m], own[m], PHt, K, S, Si, u)


@njit(cache=True, nogil=True, error_model="numpy")
def road_pair_updates(X, P, rows, idx, prior, report, own, out):  # pragma: no cover - compiled
    """``_road_pair_row`` of the joint states X[r], P[r] (r = rows[m], distinct): track m's
    block idx[m, :2] under model j at prior (``PairPrior``, (M, ...)) x[m, j], P[m, j], c[m], the
    update with report (``PairReport``, (M, ...)) Hl[m, j] (3, 7), y[m, j], R[m, j]; outputs out
    (``PairPosterior``, (M, ...)) x[m], P[m], w[m] (left as they were where S is not positive
    definite). ``CoupledTracker._update_road``; tested against the NumPy composition of
    ``lowrank_update``."""
    xb, Pb, c = prior
    Hl, y, R = report
    xb_out, Pb_out, w_out = out
    scratch = _pair_scratch(X.shape[1])
    for m in range(rows.size):
        r = rows[m]
        _road_pair_row(X[r], P[r], idx[m], PairPrior(xb[m], Pb[m], c[m]), PairReport(Hl[m], y[m], R[m]), own[m],
                       PairPosterior(xb_out[m], Pb_out[m], w_out[m]), scratch)
