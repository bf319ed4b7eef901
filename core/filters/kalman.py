"""Batched Kalman-filter kernels in the procedural form (cf. filterpy's ``predict`` / ``update``).

Every function broadcasts over leading axes (Monte-Carlo run, mode, target, model): states are
``(..., n)`` and covariances ``(..., n, n)``; nothing loops over those axes in Python.
Textbook symbols inside: ``x, P, F, Q, H, R, y, S, K``.
"""
from __future__ import annotations

import numpy as np

from core.kernels import steps as kernels


def wrap_angle(a):
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def predict(x, P, F, Q):
    """Time update ``x = F x``, ``P = F P F' + Q``.

    x : (..., n); P : (..., n, n); F : (..., n, n); Q : (..., n, n).
    """
    x = np.einsum("...ij,...j->...i", F, x)
    P = F @ P @ np.swapaxes(F, -1, -2) + Q
    return x, P


def sym(P):
    """Symmetrise a stack of matrices."""
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def update(x, P, y, H, R, mask=None):
    """EKF measurement update from a given innovation, Joseph form.

    Parameters
    ----------
    x : (..., n)      prior state
    P : (..., n, n)   prior covariance
    y : (..., m)      innovation z - h(x), angles already wrapped
    H : (..., m, n)   measurement Jacobian at the prior
    R : (..., m, m)   measurement noise covariance
    mask : (...) bool, optional
        Where False the prior is returned unchanged (no report for that filter).

    Returns
    -------
    x_post : (..., n), P_post : (..., n, n),
    loglik : (...) log N(y; 0, S) with S = H P H' + R (0 where masked),
    nis : (...) y' S^-1 y (0 where masked)

    Notes
    -----
    ``K = P H' S^-1`` with S inverted through its Cholesky factor, and the Joseph form
    ``P = (I - K H) P (I - K H)' + K R K'``, which keeps P symmetric and positive definite
    under round-off and holds for any gain. That matters here: the filters use the predicted
    bias as a known parameter, so their gains are not exactly optimal. Compiled
    (``core.kernels.ekf_update``); tests/filters/test_kalman.py checks it against filterpy's
    ExtendedKalmanFilter step by step.
    """
    if mask is None:
        mask = np.ones(np.shape(x)[:-1], dtype=bool)
    return kernels.ekf_update(x, P, y, H, R, np.asarray(mask, dtype=bool))


def nees(x_true, x_est, P):
    """Normalised estimation error squared (x - x_hat)' P^-1 (x - x_hat), over leading axes."""
    e = x_true - x_est
    return np.einsum("...i,...i->...", e, np.linalg.solve(P, e[..., None])[..., 0])


def cv_transition(dt_s, q, axes=2):
    """Nearly-constant-velocity model, state (positions..., velocities...) over ``axes`` axes.

    Continuous white-noise acceleration with power spectral density ``q`` (m^2/s^3) per axis
    (Bar-Shalom, Li & Kirubarajan, Sec. 6.2.2):

    .. math::

        F = \\begin{bmatrix} I & dt I \\\\ 0 & I \\end{bmatrix},\\quad
        Q = q \\begin{bmatrix} dt^3/3\\, I & dt^2/2\\, I \\\\ dt^2/2\\, I & dt\\, I \\end{bmatrix}

    dt_s : scalar; q : (...) -> F (2a, 2a), Q (..., 2a, 2a) with a = axes.
    """
    I = np.eye(axes)  # noqa: E741 - the identity I of F and Q above
    F = np.block([[I, dt_s * I], [np.zeros((axes, axes)), I]])
    base = np.block([[dt_s**3 / 3.0 * I, dt_s**2 / 2.0 * I], [dt_s**2 / 2.0 * I, dt_s * I]])
    q = np.asarray(q, dtype=float)[..., None, None]
    return F, q * base
