"""Per-sensor bias EKF (paper Sec. 4, Eq. 11-12).

Bias state of a sensor: ``x_b = (x_b, y_b, z_b, r_b, theta_b)`` (m, m, m, m, rad), platform
offset in the sensor ENU frame at its reported location, range and azimuth offsets.

After each dwell of sensor s:

1. time update with the exact OU discretisation (``core.bias_dynamics``);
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

from . import kalman
from .bias_dynamics import N_BIAS, ou_transition


def bias_predict(xb, Pb, dt_s, sigma, tau_s):
    """OU time update. xb (..., 5), Pb (..., 5, 5), dt_s scalar, sigma/tau (5,)."""
    F, Q = ou_transition(dt_s, tau_s, sigma)
    xb = F * xb
    Pb = F[..., :, None] * Pb * F[..., None, :] + np.diag(Q)
    return xb, Pb


def compound_update(xb, Pb, y, Hb, Sf, mask):
    """Compound EKF update over F fiducials.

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

    Masked fiducials get zero rows in H_b, zero innovation and an identity block in S, so the
    stacked system keeps a fixed size and they contribute nothing.
    """
    F = y.shape[-2]
    m = mask[..., None]
    y = np.where(m, y, 0.0).reshape(*y.shape[:-2], 2 * F)
    Hb = np.where(m[..., None], Hb, 0.0).reshape(*Hb.shape[:-3], 2 * F, N_BIAS)
    Sf = np.where(m[..., None], Sf, np.eye(2))
    blk = np.zeros((*Sf.shape[:-3], 2 * F, 2 * F))
    for f in range(F):  # fill the block diagonal: F small blocks (a few fiducials)
        blk[..., 2 * f:2 * f + 2, 2 * f:2 * f + 2] = Sf[..., f, :, :]
    # Rows of the innovations carry metres and radians; scale to unit-ish before solving.
    xb_post, Pb_post, S, S_inv = kalman.update(xb, Pb, y, Hb, blk)
    # The Joseph update with R = blk is exact for the stacked model: K = Pb Hb' S^-1.
    nis = np.einsum("...i,...ij,...j->...", y, S_inv, y)
    n_used = mask.sum(axis=-1)
    any_used = n_used > 0
    xb_post = np.where(any_used[..., None], xb_post, xb)
    Pb_post = np.where(any_used[..., None, None], kalman.sym(Pb_post), Pb)
    return xb_post, Pb_post, np.where(any_used, nis, np.nan), n_used
