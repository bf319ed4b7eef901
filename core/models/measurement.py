"""GMTI measurement model with sensor biases (paper Sec. 2, Eq. 4-7) and its Jacobians.

Frames
------
* Ground positions are tracked in the *region frame*: the ENU tangent plane at the
  surveillance-region centre, horizontal coordinates ``(e, n)`` in metres. A ground point
  ``(e, n)`` stands for the geodetic point below the tangent-plane point, lifted to the
  terrain height (DTED referenced to the geoid, paper Sec. 2); see
  ``core.geometry.ground_frame.GroundFrame``.
* Each sensor measures in its own ENU frame at its *reported* location. The true platform is
  offset from the reported one by the platform bias ``(x_b, y_b, z_b)`` in that frame.

Measurement (paper Eq. 6-7, azimuth counter-clockwise from east as Eq. 5 and 7)::

    d      = R_enu_ecef(sensor) (X_t - X_s_reported)         target in sensor ENU
    rel    = d - (x_b, y_b, z_b)                              from the true platform
    r      = |rel| + r_b (+ dr)
    theta  = atan2(rel_y, rel_x) + theta_b (+ dtheta)
    rdot   = rel . (V_t - V_s) / |rel|      (+ drdot; unbiased, paper Sec. 2)
"""
from __future__ import annotations

import numpy as np

from core.filters.kalman import wrap_angle
from core.geometry.ground_frame import GroundFrame
from core.geometry.platforms import sample_platform
from core.kernels import steps as kernels
from core.kernels.bundles import kernel_array
from core.models.world import World


def measure(X_t, V_t, X_s, R_s, V_s, bias, jacobian=False):
    """Predicted (or simulated, without noise) range, azimuth and range-rate.

    Parameters
    ----------
    X_t, V_t : (..., 3) target position and velocity, ECEF (m, m/s).
    X_s, V_s : (..., 3) sensor reported position and its velocity, ECEF.
    R_s : (..., 3, 3) R_enu_ecef at the sensor's reported location.
    bias : (..., 5) (x_b, y_b, z_b) in sensor ENU (m), r_b (m), theta_b (rad).
    jacobian : bool
        Also return derivatives with respect to the target position and velocity in the
        sensor ENU frame and with respect to the bias.

    Returns
    -------
    z : (..., 3) [range_m, azimuth_rad (wrapped to [-pi, pi)), range_rate_mps]
    If jacobian: (z, dz_dd (..., 3, 3), dz_dv (..., 3, 3), dz_db (..., 3, 5)) where d is the
    target position and v the target velocity, both in sensor ENU.

    Compiled (``core.kernels.measure``); its Jacobians are checked against numerical ones in
    tests/models/test_measurement.py.
    """
    z, dz_dd, dz_dv, dz_db = kernels.measure(X_t, V_t, X_s, R_s, V_s, bias)
    if not jacobian:
        return z
    return z, dz_dd, dz_dv, dz_db


def wrap_innovation(z, z_pred):
    """Innovation z - z_pred with the azimuth (component 1) wrapped to [-pi, pi)."""
    y = z - z_pred
    y[..., 1] = wrap_angle(y[..., 1])
    return y


def target_jacobian(dz_dd, dz_dv, R_s, J):
    """Chain rule to the target state (e, n, v_e, v_n) in the region frame.

    dz_dd, dz_dv : (..., m, 3) derivatives w.r.t. position / velocity in sensor ENU.
    R_s : (..., 3, 3) sensor R_enu_ecef; J : (..., 3, 2) dX/d(e, n) in ECEF.
    Returns H : (..., m, 4). The velocity map V = J v_en is used for both rows; the term
    (dJ/d(e,n)) v_en in the range-rate row is left out: it is of order |v| times the ground's
    curvature, 1/R_earth plus the terrain's (up to ~12 |v|/R_earth on 100 m hills,
    tests/models/test_measurement.py), far below the range-rate noise.
    """
    RJ = R_s @ J  # (..., 3, 2)
    return np.concatenate([dz_dd @ RJ, dz_dv @ RJ], axis=-1)


def ground_from_measurement(z, bias, X_s, R_s, frame: GroundFrame, iterations: int = 4):
    """Invert range and azimuth to a ground point (region-frame e, n), bias-corrected.

    Used to start a track from its first report. The slant geometry is solved with the
    terrain height: starting from the sensor's horizontal plane, each iteration lifts the
    point to the ground and recomputes the depression angle.

    z : (..., >=2) [range_m, azimuth_rad, ...]; bias : (..., 5); X_s : (..., 3); R_s : (..., 3, 3).
    Returns en : (..., 2).

    With d = (r_h cos theta, r_h sin theta, dz) + (x_b, y_b, z_b), theta and rho bias-corrected
    and r_h = sqrt(rho^2 - dz^2): X = X_s + R_s' d, en = frame.horizontal(X), and dz is the
    up-component (sensor frame) of the terrain point at en, less z_b. Compiled
    (``core.kernels.ground_from_measurement``); tests/models/test_measurement.py checks it against
    this iteration written with the NumPy geodesy functions.
    """
    z, bias = np.asarray(z, float), np.asarray(bias, float)
    X_s, R_s = np.asarray(X_s, float), np.asarray(R_s, float)
    shape = np.broadcast_shapes(z.shape[:-1], bias.shape[:-1], X_s.shape[:-1], R_s.shape[:-2])
    n = int(np.prod(shape))

    def flat(a, tail):
        return kernel_array(a, shape + tail).reshape((n,) + tail)

    en = np.empty((n, 2))
    kernels.ground_from_measurement(flat(z[..., :2], (2,)), flat(bias, (5,)), flat(X_s, (3,)), flat(R_s, (3, 3)),
                                    frame.origin_ecef, frame.R_enu_ecef, frame.grid_params,
                                    frame.terrain.heights_m, int(iterations), en)
    return en.reshape(shape + (2,))


def horizontal_covariance_from_measurement(z, R_meas, X_s, R_s, frame: GroundFrame):
    """Region-frame horizontal covariance (..., 2, 2) of a point located by one report.

    First-order map of range and azimuth errors: range along the line of sight, azimuth
    across it scaled by the horizontal range (G = :func:`horizontal_map_from_measurement`,
    G R G').
    """
    G = horizontal_map_from_measurement(z, R_s, frame)
    return G @ R_meas[..., :2, :2] @ np.swapaxes(G, -1, -2)


def horizontal_map_from_measurement(z, R_s, frame: GroundFrame):
    """G (..., 2, 2): how range and azimuth errors (m, rad) of reports z (..., >=2) move the
    region-frame point they locate, first order: column 0 the line of sight, column 1 across it
    times the range (R_s (..., 3, 3) the sensor's R_enu_ecef). One G serves several R
    (``tracking.initiation``)."""
    th = z[..., 1]
    r = z[..., 0]
    A = np.einsum("ij,...kj->...ik", frame.R_enu_ecef[:2], R_s)  # sensor ENU -> region (2,3)
    los = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
    crs = np.stack([-np.sin(th), np.cos(th), np.zeros_like(th)], axis=-1)
    return np.stack([np.einsum("...ij,...j->...i", A, los),
                     np.einsum("...ij,...j->...i", A, crs) * r[..., None]], axis=-1)  # (..., 2, 2)


def bias_ground_jacobian(X_t, X_s, R_s, frame: GroundFrame, steps=(1.0, 1.0, 1.0, 1.0, 1e-5)):
    """How a bias-estimate error moves the ground point a report is located at: (..., 2, 5).

    A report of the ground point X_t (ECEF, ...x3) from a sensor at X_s (R_s its ENU
    rotation) is located on the terrain by :func:`ground_from_measurement` with a bias
    estimate b_hat. With the report fixed, the located point moves by J (b_hat - b) to first
    order; J is this function, by central differences of the exact inversion over the five
    bias components (x_b, y_b, z_b, r_b, theta_b) with the given steps (m, m, m, m, rad).
    So J P_b J' is the horizontal covariance (region frame, m^2) of position error a bias
    covariance P_b leaves on the ground: the footprint of the bias uncertainty.
    """
    X_t = np.asarray(X_t, float)
    shape = np.broadcast_shapes(X_t.shape[:-1], np.shape(X_s)[:-1], np.shape(R_s)[:-2])
    X_t = np.broadcast_to(X_t, shape + (3,))
    X_s = np.broadcast_to(X_s, shape + (3,))
    R_s = np.broadcast_to(R_s, shape + (3, 3))
    z = measure(X_t, np.zeros_like(X_t), X_s, R_s, np.zeros_like(X_s), np.zeros(shape + (5,)))
    J = np.empty(shape + (2, 5))
    for c, h in enumerate(steps):  # five bias components
        db = np.zeros(shape + (5,))
        db[..., c] = h
        plus = ground_from_measurement(z, db, X_s, R_s, frame, iterations=8)
        minus = ground_from_measurement(z, -db, X_s, R_s, frame, iterations=8)
        J[..., c] = (plus - minus) / (2 * h)
    return J


def bias_jacobians(world: World, dwells=None) -> np.ndarray:
    """(K', S, T + 1, 2, 5): :func:`bias_ground_jacobian` of every sensor of a world at the
    given dwells (indices; default all K), at every target's true position and (last) the
    region centre, each sensor where its platform is at the dwell time. Cached on the world
    (``World.derived``), per dwell."""
    cache = world.derived("bias_jacobians", dict)  # dwell index -> (S, T + 1, 2, 5)
    ks = np.arange(world.dwell_t_s.size) if dwells is None else np.atleast_1d(np.asarray(dwells, int))
    todo = np.array([k for k in dict.fromkeys(ks.tolist()) if k not in cache], int)
    if todo.size:
        frame = world.frame
        centre = frame.ground(np.zeros(2))[0]
        pts = np.concatenate([world.truth_ecef[todo], np.broadcast_to(centre, (todo.size, 1, 3))], axis=1)
        X_s = np.empty((todo.size, world.n_sensors, 3))
        R_s = np.empty(X_s.shape + (3,))
        for s, orb in enumerate(world.orbits):  # a few sensors
            pt = sample_platform(orb, frame.origin_lla, world.dwell_t_s[todo])
            X_s[:, s], R_s[:, s] = pt.ecef, pt.R_enu_ecef
        J = bias_ground_jacobian(pts[:, None], X_s[:, :, None], R_s[:, :, None], frame)
        cache.update(zip(todo.tolist(), J, strict=True))
    return np.stack([cache[k] for k in ks.tolist()])
