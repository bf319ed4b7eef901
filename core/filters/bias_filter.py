"""Per-sensor bias EKF (paper Sec. 4, Eq. 11-12).

Bias state of a sensor: ``x_b = (x_b, y_b, z_b, r_b, theta_b)`` (m, m, m, m, rad), platform
offset in the sensor ENU frame at its reported location, range and azimuth offsets.

After each dwell of sensor s:

1. time update with the exact OU discretisation (``core.models.bias_dynamics``);
2. one *compound* measurement update stacking the dwell's range/azimuth measurements of all F
   fiducial tracks, the tracks' state estimates treated as known parameters (Eq. 12):

.. math::

    z = (z_1, ..., z_F),\\quad h_b(X_b) = (h(\\hat X_1, X_b), ..., h(\\hat X_F, X_b)),

    S = H_b P_b H_b^T + \\mathrm{blockdiag}_f (H_f P_f H_f^T + R),

where ``H_b = dh/dX_b`` and ``H_f = dh/dX_f`` at the fiducial's estimate, and ``P_f`` the
fiducial's horizontal covariance (survey accuracy for surveyed static movers, the track
covariance otherwise). The fiducial term is what gives well-located fiducials more weight
(paper Sec. 4). Range-rate is not used: it carries no bias (paper Sec. 2).
"""
from __future__ import annotations

import numpy as np

from core.filters import kalman
from core.models.bias_dynamics import ou_transition


def bias_predict(xb, Pb, dt_s, sigma, tau_s, cache: dict | None = None):
    """OU time update. xb (..., 5), Pb (..., 5, 5), dt_s scalar, sigma/tau (5,).

    cache : a dict the caller keeps for one (sigma, tau); the transition of each step length
    is computed once (a sensor's dwells are mostly one revisit apart).
    """
    if cache is not None and np.ndim(dt_s) == 0:
        key = float(dt_s)
        hit = cache.get(key)
        if hit is None:
            F, Q = ou_transition(dt_s, tau_s, sigma)
            hit = cache[key] = (F, np.outer(F, F), np.diag(Q))
        F, FF, Qd = hit
        return F * xb, Pb * FF + Qd
    F, Q = ou_transition(dt_s, tau_s, sigma)
    xb = F * xb
    Pb = Pb * np.outer(F, F) if np.ndim(F) == 1 else F[..., :, None] * Pb * F[..., None, :]
    Pb = Pb + np.diag(Q) if np.ndim(Q) == 1 else Pb + Q[..., :, None] * np.eye(Q.shape[-1])
    return xb, Pb


def compound_update(xb, Pb, y, Hb, Sf, mask):
    r"""Compound EKF update over F fiducials.

    Parameters
    ----------
    xb : (..., 5); Pb : (..., 5, 5)
    y : (..., F, 2) innovations (range m, azimuth rad wrapped) at the prior bias
    Hb : (..., F, 2, 5) dh/dX_b
    Sf : (..., F, 2, 2) H_f P_f H_f' + R for each fiducial
    mask : (..., F) bool: fiducial used in this update

    Returns
    -------
    xb, Pb, nis (...), n_used (...): posterior, normalised innovation squared and number of
    fiducials. Where no fiducial is used the prior is returned.

    Notes
    -----
    The stacked system ``z = h_b(X_b)`` has ``S = H_b P_b H_b' + B`` with ``B`` block-diagonal
    (the fiducial terms plus R). The update is computed in its exactly equivalent information
    form, which needs only the 2x2 blocks of ``B`` and one 5x5 inverse instead of a 2F x 2F
    one (tests/filters/test_bias_filter.py checks it against the stacked Joseph-form update):

    .. math::

        P^+ = (P^{-1} + H_b' B^{-1} H_b)^{-1}, \quad
        x^+ = x + P^+ H_b' B^{-1} y, \quad
        y' S^{-1} y = y' B^{-1} y - i' P^+ i,\; i = H_b' B^{-1} y .

    Masked fiducials contribute nothing.
    """
    m = mask[..., None]
    y = np.where(m, y, 0.0)
    Hb = np.where(m[..., None], Hb, 0.0)  # a masked slot may hold anything, NaN included
    # closed-form inverse of each 2x2 block of B
    a, b, c, d = Sf[..., 0, 0], Sf[..., 0, 1], Sf[..., 1, 0], Sf[..., 1, 1]
    det = a * d - b * c
    Binv = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
    Binv = np.where(m[..., None], Binv, 0.0)
    HtBinv = np.swapaxes(Hb, -1, -2) @ Binv                        # (..., F, 5, 2)
    Y = (HtBinv @ Hb).sum(axis=-3)                                 # (..., 5, 5)
    info = (HtBinv @ y[..., None])[..., 0].sum(axis=-2)            # (..., 5)
    P_post = kalman.sym(np.linalg.inv(np.linalg.inv(Pb) + Y))
    Pi_info = (P_post @ info[..., None])[..., 0]
    xb_post = xb + Pi_info
    yBy = (y[..., None, :] @ Binv @ y[..., :, None])[..., 0, 0].sum(axis=-1)
    nis = yBy - (info * Pi_info).sum(axis=-1)
    n_used = mask.sum(axis=-1)
    any_used = n_used > 0
    xb_post = np.where(any_used[..., None], xb_post, xb)
    P_post = np.where(any_used[..., None, None], P_post, Pb)
    return xb_post, P_post, np.where(any_used, nis, np.nan), n_used
