"""Target filters: IMM-EKF banks, vectorised over leading axes (mode, run, target, model).

Two kinds of track (our choice, documented in the scenario file):

* **road-constrained movers** (paper Sec. 4 names road-constrained tracks among the
  well-located ones): state ``x = (s, s_dot)``, arc length along the track's known road and
  speed along it (m, m/s); the road table (``core.geometry.roads``) gives the ground point, so bends
  are followed exactly and the terrain height comes with it (paper Sec. 2, Fig. 3).
  Motion: an interacting multiple model (IMM, Blom & Bar-Shalom 1988) of two nearly-constant-
  speed models sharing the state, white-noise along-road acceleration with PSD ``q_quiet``
  (cruising) and ``q_manoeuvre`` (speed changes), Markov switching matrix ``Pi`` applied once
  per update.
* **static movers**: state ``(e, n)`` in the region frame, static model (no process noise).

The IMM functions below work for any state size.

One IMM cycle (per dwell, for every filter at once)::

    c_j      = sum_i Pi_ij mu_i                          predicted model probability
    mu_i|j   = Pi_ij mu_i / c_j                          mixing weights
    x0_j     = sum_i mu_i|j x_i ;  P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)')
    x_j, P_j = CV predict of (x0_j, P0_j) with q_j
    EKF update of each model with its own predicted measurement (Joseph form)
    mu_j     ∝ c_j N(y_j; 0, S_j)
    x, P     = moment-matched combination (reported estimate)
"""
from __future__ import annotations

import numpy as np

from core.filters import kalman


def imm_mix(x, P, mu, Pi):
    """IMM interaction step.

    x : (..., M, 4); P : (..., M, 4, 4); mu : (..., M); Pi : (M, M) rows sum to 1.
    Returns x0 (..., M, 4), P0 (..., M, 4, 4), c (..., M).
    """
    c = mu @ Pi  # (..., M)
    w = mu[..., :, None] * Pi / np.maximum(c[..., None, :], 1e-300)  # (..., i, j)
    wt = np.swapaxes(w, -1, -2)  # (..., j, i)
    x0 = wt @ x  # (..., j, n)
    dx = x[..., None, :, :] - x0[..., :, None, :]  # (..., j, i, n)
    n = x.shape[-1]
    P0 = (wt @ P.reshape(*P.shape[:-2], n * n)).reshape(*P.shape)
    P0 = P0 + ((wt[..., None] * dx)[..., :, None] * dx[..., None, :]).sum(axis=-3)
    return x0, P0, c


def imm_combine(x, P, mu):
    """Moment-matched mixture: x (..., M, n), P (..., M, n, n), mu (..., M) -> (..., n), (..., n, n)."""
    xc = (mu[..., None, :] @ x)[..., 0, :]
    dx = x - xc[..., None, :]
    Pc = (mu[..., None, None] * (P + dx[..., :, None] * dx[..., None, :])).sum(axis=-3)
    return xc, Pc


def imm_probabilities(c, loglik, mask):
    """Posterior model probabilities mu_j ∝ c_j exp(loglik_j); unchanged (= c) where mask is False."""
    ll = loglik - loglik.max(axis=-1, keepdims=True)
    mu = c * np.exp(ll)
    mu = mu / mu.sum(axis=-1, keepdims=True)
    return np.where(mask[..., None], mu, c)


def switching_matrix(p_quiet_to_manoeuvre, p_manoeuvre_to_quiet):
    """2x2 Markov matrix Pi[i, j] = P(model j at k | model i at k-1); model 0 quiet, 1 manoeuvre."""
    a, b = p_quiet_to_manoeuvre, p_manoeuvre_to_quiet
    return np.array([[1 - a, a], [b, 1 - b]])


def cv_predict(x, P, dt_s, q):
    """CV predict of every model: x (..., 2a), P (..., 2a, 2a), q broadcastable to x[..., 0].

    Same as ``kalman.predict(x, P, *kalman.cv_transition(dt_s, q, a))`` (tested), written with
    the blocks of F = [[I, dt I], [0, I]] so that no stack of matrix products is formed:
    F P F' = [[Ppp + dt (Ppv + Pvp) + dt^2 Pvv, Ppv + dt Pvv], [Pvp + dt Pvv, Pvv]].
    """
    a = x.shape[-1] // 2
    x_new = x.copy()
    x_new[..., :a] += dt_s * x[..., a:]
    Pvv = P[..., a:, a:]
    P_new = P.copy()
    P_new[..., :a, a:] += dt_s * Pvv
    P_new[..., a:, :a] += dt_s * Pvv
    P_new[..., :a, :a] += dt_s * (P[..., :a, a:] + P[..., a:, :a]) + dt_s**2 * Pvv
    _, Q = kalman.cv_transition(dt_s, 1.0, axes=a)
    P_new += np.asarray(q, dtype=float)[..., None, None] * Q
    return x_new, P_new
