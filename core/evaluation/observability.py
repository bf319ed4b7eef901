"""Observability report: which combinations of a sensor's five biases the fiducials teach.

For every estimating mode and sensor, the bias filter's posterior covariance P_b (run 0's;
the mean over the first Rc runs where more are kept) is averaged over the window's dwells
of that sensor (``Results.window``), whitened by the prior sigmas (``bias_prior``: P / s s')
and eigen-decomposed. Each eigenvector is a *direction* of the bias space; the square root
of its eigenvalue is the posterior-over-prior sigma ratio along it (1: nothing learned, the
prior holds; 0.2: the uncertainty shrank five-fold). Directions are numbered 1..5 from the
least observable (largest ratio) to the most observable (smallest ratio).

Every direction is described in plain words from its components (whitened weights, unit
norm): the range bias, the azimuth bias, and the platform offset expressed in the sensor's
line-of-sight basis at mid-window (from the sensor's reported position to the region centre
``frame.origin_ecef``, in the sensor ENU frame):

* *along the line of sight*: the 3-D unit vector u towards the region centre (positive:
  the platform is nearer the region than reported);
* *across the line of sight*: horizontal, perpendicular to u, to the left seen from the
  sensor (the direction of increasing azimuth, counter-clockwise);
* *up (normal to the line of sight)*: u x across, the remaining axis (mostly up, tilted by
  the depression angle).

Components carrying at least ``DOMINANT_SHARE`` of the direction (|weight| >= 0.32) are
named, the largest first and positive (an eigenvector's sign is arbitrary), the others with
"plus" / "minus". To first order a bias change moves a report from the region centre by
dr = r_b - u.p in range and by rho_h theta_b - across.p across the line of sight (rho_h the
horizontal range), so each description also says by how much one prior sigma along the
direction moves such a report: a direction that barely moves a report (compared with the
random errors) cannot be learned, whatever the fiducials. Directions with a ratio of at
least ``UNOBSERVABLE_RATIO`` are marked unobservable at this geometry.

The EKF's covariance depends on the runs only through the linearisation point and the
detections, so run 0's is representative. It does not know whether the fiducials'
positions are independent of the bias: non-surveyed static movers are located from the same
biased reports, so a bias that moves the reports moves the fiducial tracks with them and
stays unseen, yet the filter's covariance shrinks as it does with surveyed points. The
``error_ratio`` column therefore gives, along the same direction, the actual estimation
error: RMS over all runs and the window's dwells of the sensor of (x_hat - x_true) . v in
the whitened space (about sigma_ratio where the filter's covariance is honest, about 1 where
the direction was not learned; a few runs give a rough figure, the biases being correlated
over minutes).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from core.evaluation import columns
from core.evaluation.metrics import window_mask
from core.models.bias_dynamics import bias_prior

if TYPE_CHECKING:
    import pandas as pd

    from core.evaluation.result_data import ResultData

COLUMNS = ("mode", "sensor", "direction", "sigma_ratio", "description", "error_ratio")
"""Columns of ``observability_frame`` (and observability.csv)."""

UNOBSERVABLE_RATIO = 0.9
"""A direction whose posterior sigma is at least this share of the prior's is called unobservable."""

DOMINANT_SHARE = 0.1
"""A component is named when its squared whitened weight is at least this share of the direction."""

TERMS = ("range bias", "azimuth bias", "platform offset along the line of sight",
         "platform offset across the line of sight", "platform up offset (normal to the line of sight)")
"""The names of the five description components, in the order of ``Direction.weights``."""


@dataclass(frozen=True)
class Direction:
    """One eigen-direction of the whitened posterior bias covariance.

    sigma_ratio : posterior / prior sigma along it (sqrt of the eigenvalue)
    vector : (5,) unit vector in the whitened bias space (x_b, y_b, z_b, r_b, theta_b) / sigma,
        its sign chosen so that its leading description component is positive
    weights : (5,) the same direction in the description components ``TERMS``: range bias,
        azimuth bias, platform along / across / up of the line of sight (whitened)
    report_shift_m : (2,) how far one prior sigma along it moves a report from the region
        centre: in range and across the line of sight (m, first order)
    description : plain words
    error_ratio : RMS of the actual whitened estimation error along it (NaN: no errors given)
    """

    sigma_ratio: float
    vector: np.ndarray
    weights: np.ndarray
    report_shift_m: np.ndarray
    description: str
    error_ratio: float = np.nan


def line_of_sight_basis(los_enu) -> tuple[np.ndarray, float]:
    """(3, 3) rows along / across / up of the line of sight, and the horizontal range (m).

    los_enu : (3,) vector from the sensor to the point looked at, in the sensor ENU frame (m).
    Along: los_enu / |los_enu|; across: horizontal, to the left seen from the sensor
    (-u_n, u_e, 0) / |.|; up: along x across (positive up).
    """
    d = np.asarray(los_enu, float)
    along = d / np.linalg.norm(d)
    rho_h = float(np.hypot(d[0], d[1]))
    across = np.array([-d[1], d[0], 0.0]) / rho_h
    up = np.cross(along, across)
    return np.stack([along, across, up]), rho_h


def sensor_line_of_sight(world, k: int) -> np.ndarray:
    """(3,) from the dwell's reported sensor position to the region centre, sensor ENU (m)."""
    return world.sensor_R_enu_ecef[k] @ (world.frame.origin_ecef - world.sensor_ecef[k])


def _describe(weights: np.ndarray, sigma_ratio: float, shift_m: np.ndarray) -> str:
    share = weights**2 / max(float(weights @ weights), 1e-300)
    named = [i for i in np.argsort(-share, kind="stable") if share[i] >= DOMINANT_SHARE] or [int(np.argmax(share))]
    words = TERMS[named[0]]
    for i in named[1:]:
        words += (" plus " if weights[i] > 0 else " minus ") + TERMS[i]
    numbers = ", ".join(f"{weights[i]:+.2f}" for i in named)
    text = (f"{words} ({numbers}); one prior sigma moves a report {shift_m[0]:+.1f} m in range, "
            f"{shift_m[1]:+.1f} m across")
    if sigma_ratio >= UNOBSERVABLE_RATIO:
        text += "; unobservable at this geometry"
    return text


def bias_directions(P, sigma, los_enu, errors=None) -> list[Direction]:
    """The eigen-directions of a bias covariance in the prior-whitened space, least observable first.

    P : (5, 5) posterior bias covariance (m^2, rad^2); sigma : (5,) prior sigmas (m, rad);
    los_enu : (3,) sensor-to-region-centre vector in the sensor ENU frame (m), for the
    line-of-sight description; errors : optional (..., 5) actual whitened estimation errors
    (x_hat - x_true) / sigma, for ``Direction.error_ratio``.
    """
    sigma = np.asarray(sigma, float)
    Pw = np.asarray(P, float) / np.outer(sigma, sigma)
    ev, V = np.linalg.eigh(0.5 * (Pw + Pw.T))
    basis, rho_h = line_of_sight_basis(los_enu)
    sp = sigma[:3]
    s_ref = float(np.sqrt(np.mean(sp**2)))  # the platform sigmas are equal in the paper's model
    e = None if errors is None else np.asarray(errors, float).reshape(-1, 5)
    out = []
    for j in np.argsort(-ev, kind="stable"):
        v = V[:, j]
        dp = sp * v[:3]  # platform offset per unit along the direction (m, sensor ENU)
        w = np.concatenate([[v[3], v[4]], basis @ dp / s_ref])
        if w[np.argmax(np.abs(w))] < 0:
            v, w, dp = -v, -w, -dp
        shift = np.array([sigma[3] * v[3] - basis[0] @ dp, rho_h * sigma[4] * v[4] - basis[1] @ dp])
        ratio = float(np.sqrt(max(ev[j], 0.0)))
        err = np.nan if e is None or not len(e) else float(np.sqrt(np.nanmean((e @ v) ** 2)))
        out.append(Direction(ratio, v, w, shift, _describe(w, ratio, shift), err))
    return out


def weakest_sigma_ratio(P, sigma) -> np.ndarray:
    """The least-observable direction's posterior-over-prior sigma (``Direction.sigma_ratio`` of
    ``bias_directions``' first direction) of bias covariances P (..., 5, 5) with prior sigmas
    sigma (5,): the square root of the largest eigenvalue of P / sigma sigma'. Shape (...)."""
    sigma = np.asarray(sigma, float)
    Pw = np.asarray(P, float) / np.outer(sigma, sigma)
    ev = np.linalg.eigvalsh(0.5 * (Pw + np.swapaxes(Pw, -1, -2)))
    return np.sqrt(np.maximum(ev[..., -1], 0.0))


def observability_frame(res: ResultData) -> pd.DataFrame:
    """``observability_columns`` as a pandas frame."""
    return columns.frame(observability_columns(res))


def observability_columns(res: ResultData) -> dict[str, np.ndarray]:
    """The observability report of a result: one block of five rows per estimating mode and
    sensor (modes that estimate nothing are left out; a sensor without a dwell in the window
    too), columns ``COLUMNS``; direction 1..5 from the least to the most observable.

    The covariance is the filter's, after the sensor's own dwells in the window, averaged
    over those dwells and over the runs it is kept for (run 0 by default); the line of sight
    is that of the sensor's dwell nearest the middle of the window; ``error_ratio`` uses
    every run (see the module's docstring)."""
    est, world = res.est, res.world
    sigma = bias_prior(res.scenario.bias)[0]
    start, end = res.window()
    in_window = window_mask(res.times_s, start, end)
    rows = []
    for li, mode in enumerate(est.modes):
        if not mode.estimates_bias:
            continue
        for s, sensor in enumerate(world.sensor_names):
            ks = np.flatnonzero(in_window & (world.dwell_sensor == s))
            if not ks.size:
                continue
            P = est.bias_P[ks, li, :, s].mean(axis=(0, 1))
            k_mid = ks[np.argmin(np.abs(res.times_s[ks] - 0.5 * (start + end)))]
            errors = (est.bias_est[ks, li, :, s] - res.meas.bias_true[ks, :, s]) / sigma
            for n, d in enumerate(bias_directions(P, sigma, sensor_line_of_sight(world, k_mid), errors), 1):
                rows.append(dict(zip(COLUMNS, (mode.name, sensor, n, float(d.sigma_ratio), d.description,
                                               float(d.error_ratio)), strict=True)))
    return columns.columns_of_rows(rows, COLUMNS)
