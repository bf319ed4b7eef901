"""Compiled kernels for the hot loop (numba).

Three layers:

* device functions: one measurement prediction, one terrain point, one road-table row
  (``core.kernels.devices``: ``_measure1``, ``_ground1``, ``_road_lerp``, re-exported here),
  the small inverses (``core.kernels.linalg``) and one Joseph-form EKF update (``_ekf1``,
  ``_ekf23``), for a single filter;
* NumPy-style wrappers over any leading axes (``measure``, ``ground_point``: gufuncs built on
  first use, ``_GUFUNCS``; ``ekf_update``), which the library's public functions call (``measurement.measure``,
  ``geometry.ground_frame.GroundFrame.ground``, ``kalman.update``);
* fused per-dwell steps for the dwell loop's strategies, their arguments bundled in named
  tuples (``core.kernels.bundles``): ``road_predict`` / ``road_update`` (road-constrained IMM
  tracks), ``static_predict`` / ``static_update`` (static-mover tracks) and ``bias_step`` (the
  compound bias update): one compiled loop over every (mode, run, target) filter of a dwell,
  built from the same device functions, so a dwell costs a few calls instead of ~100 NumPy
  operations. Prediction and update are separate so that the association sits between them
  and sees the predicted measurements and gradients (paper Fig. 3).

Tests check the wrappers against filterpy (``ekf_update``), the NumPy geodesy and terrain
modules (``ground_point``) and numerical derivatives (``measure``), and the fused steps against
the compositions of the public NumPy functions they replace (tests/kernels/test_kernels.py).
"""
from __future__ import annotations

import math
import threading

import numpy as np
from numba import guvectorize, njit

from core.geometry.geodesy import WGS84_A_M, WGS84_E2
from core.kernels.bundles import kernel_array
from core.kernels.devices import (  # the device functions, re-exported: callers use ``steps._wrap`` ...
    _geodetic_latitude,
    _ground1,
    _ground_jacobian,
    _inflate_R,
    _map_share,
    _measure1,
    _road_lerp,
    _wrap,
)
from core.kernels.linalg import inv2, inv3, quad2_sym, quad3, spd_inverse

_LOG_2PI = math.log(2.0 * math.pi)

# ----------------------------------------------------------------------------- one filter's EKF


@njit(cache=True, error_model="numpy", nogil=True)
def _ekf_scratch(n, m):  # pragma: no cover - compiled
    """``_ekf1``'s scratch for n states and m measurements. A named function, not a lambda: numba
    caches a lambda's code under its qualname, the same for every lambda of a module, and a cached
    caller could link the other lambda's code (``coupled_update._pair_scratch``)."""
    return (np.empty((n, m)), np.empty((m, m)), np.zeros((m, m)), np.empty((m, m)), np.empty(m),
            np.empty((n, m)), np.empty((n, n)), np.empty((n, n)), np.empty((n, m)))


@njit(cache=True, error_model="numpy", nogil=True)
def _ekf1(x, P, y, H, R, x_out, P_out, w):  # pragma: no cover - compiled
    """One EKF update, Joseph form: x_out, P_out; returns (log N(y; 0, S), y' S^-1 y).

    K = P H' S^-1 with S = H P H' + R inverted through its Cholesky factor, and
    P = (I - K H) P (I - K H)' + K R K'. x_out / P_out may not alias x / P.
    """
    PHt, S, Lc, Sinv, col, K, A, AP, KR = w
    n = x.shape[0]
    m = y.shape[0]
    for i in range(n):
        for k in range(m):
            acc = 0.0
            for j in range(n):
                acc += P[i, j] * H[k, j]
            PHt[i, k] = acc
    for a in range(m):
        for b in range(m):
            acc = R[a, b]
            for j in range(n):
                acc += H[a, j] * PHt[j, b]
            S[a, b] = acc
    logdet = spd_inverse(S, Lc, col, Sinv)
    for i in range(n):
        for b in range(m):
            acc = 0.0
            for a in range(m):
                acc += PHt[i, a] * Sinv[a, b]
            K[i, b] = acc
    for i in range(n):
        acc = x[i]
        for a in range(m):
            acc += K[i, a] * y[a]
        x_out[i] = acc
    for i in range(n):
        for j in range(n):
            acc = 1.0 if i == j else 0.0
            for a in range(m):
                acc -= K[i, a] * H[a, j]
            A[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for c in range(n):
                acc += A[i, c] * P[c, j]
            AP[i, j] = acc
    for i in range(n):
        for b in range(m):
            acc = 0.0
            for a in range(m):
                acc += K[i, a] * R[a, b]
            KR[i, b] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for c in range(n):
                acc += AP[i, c] * A[j, c]
            for a in range(m):
                acc += KR[i, a] * K[j, a]
            P_out[i, j] = acc
    maha = 0.0
    for a in range(m):
        for b in range(m):
            maha += y[a] * Sinv[a, b] * y[b]
    return -0.5 * (maha + logdet + m * _LOG_2PI), maha


@njit(cache=True, error_model="numpy", nogil=True)
def _ekf23(x, P, y, H, R, x_out, P_out, w):  # pragma: no cover - compiled
    """``_ekf1`` for a 2-state filter and a 3-component measurement, the engine's case.

    Same algebra with the sizes fixed at compile time and S (3x3) inverted by cofactors
    (``linalg.inv3``), so the loops unroll: ~10x faster than the general version (tests check
    both agree).
    """
    PHt, S, _, Sinv, _, K, A, AP, KR = w
    for i in range(2):
        for k in range(3):
            PHt[i, k] = P[i, 0] * H[k, 0] + P[i, 1] * H[k, 1]
    for a in range(3):
        for b in range(3):
            S[a, b] = R[a, b] + H[a, 0] * PHt[0, b] + H[a, 1] * PHt[1, b]
    for a in range(3):
        for b in range(a):
            v = 0.5 * (S[a, b] + S[b, a])
            S[a, b] = v
            S[b, a] = v
    det = inv3(S, Sinv)
    for i in range(2):
        for b in range(3):
            K[i, b] = PHt[i, 0] * Sinv[0, b] + PHt[i, 1] * Sinv[1, b] + PHt[i, 2] * Sinv[2, b]
    for i in range(2):
        x_out[i] = x[i] + K[i, 0] * y[0] + K[i, 1] * y[1] + K[i, 2] * y[2]
    for i in range(2):
        for j in range(2):
            A[i, j] = (1.0 if i == j else 0.0) - K[i, 0] * H[0, j] - K[i, 1] * H[1, j] - K[i, 2] * H[2, j]
    for i in range(2):
        for j in range(2):
            AP[i, j] = A[i, 0] * P[0, j] + A[i, 1] * P[1, j]
    for i in range(2):
        for b in range(3):
            KR[i, b] = K[i, 0] * R[0, b] + K[i, 1] * R[1, b] + K[i, 2] * R[2, b]
    for i in range(2):
        for j in range(2):
            P_out[i, j] = (AP[i, 0] * A[j, 0] + AP[i, 1] * A[j, 1]
                           + KR[i, 0] * K[j, 0] + KR[i, 1] * K[j, 1] + KR[i, 2] * K[j, 2])
    maha = quad3(y, Sinv)
    return -0.5 * (maha + math.log(det) + 3.0 * _LOG_2PI), maha


# ----------------------------------------------------------------------------- wrappers


def ekf_update(x, P, y, H, R, mask):
    """EKF measurement update from an innovation y, Joseph form; see kalman.update.

    Broadcasts the leading axes of all arguments, then runs the compiled loop over them.
    Returns x_post (..., n), P_post (..., n, n), loglik (...), nis (...).
    """
    n, m = x.shape[-1], y.shape[-1]
    lead = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], y.shape[:-1], H.shape[:-2], R.shape[:-2], np.shape(mask))

    def flat(a, core):
        return kernel_array(a, lead + core).reshape((-1,) + core)

    xf, Pf, yf = flat(x, (n,)), flat(P, (n, n)), flat(y, (m,))
    Hf, Rf = flat(H, (m, n)), flat(R, (m, m))
    mf = kernel_array(mask, lead, bool).reshape(-1)
    x_out, P_out, ll, nis = _ekf_update_flat(xf, Pf, yf, Hf, Rf, mf)
    return x_out.reshape(lead + (n,)), P_out.reshape(lead + (n, n)), ll.reshape(lead), nis.reshape(lead)


@njit(cache=True, error_model="numpy", nogil=True)
def _ekf_update_flat(x, P, y, H, R, mask):  # pragma: no cover - compiled
    N, n = x.shape
    m = y.shape[1]
    x_out = x.copy()
    P_out = P.copy()
    loglik = np.zeros(N)
    nis = np.zeros(N)
    w = _ekf_scratch(n, m)
    for q in range(N):
        if mask[q]:
            loglik[q], nis[q] = _ekf1(x[q], P[q], y[q], H[q], R[q], x_out[q], P_out[q], w)
    return x_out, P_out, loglik, nis


def _measure(X_t, V_t, X_s, R_s, V_s, bias, z, dz_dd, dz_dv, dz_db):  # pragma: no cover - compiled
    """``measure``'s element: range, azimuth, range-rate and their Jacobians; see
    measurement.measure. The 3 measurement components share the core dimension k = 3 with the
    3-D vectors."""
    _measure1(X_t, V_t, X_s, R_s, V_s, bias, z, dz_dd, dz_dv, dz_db)


def _ground_point(en, origin_ecef, R0, grid, heights, X, lla, J):  # pragma: no cover - compiled
    """``ground_point``'s element: the terrain point of region-frame (e, n) and dX/d(e, n); see
    ground_frame.GroundFrame.ground."""
    _ground1(en[0], en[1], origin_ecef, R0, grid, heights, X, lla, J)


_GUFUNCS = {
    "measure": (_measure, ["void(f8[:], f8[:], f8[:], f8[:,:], f8[:], f8[:], f8[:], f8[:,:], f8[:,:], f8[:,:])"],
                "(k),(k),(k),(k,k),(k),(b)->(k),(k,k),(k,k),(k,b)"),
    "ground_point": (_ground_point, ["void(f8[:], f8[:], f8[:,:], f8[:], f8[:,:], f8[:], f8[:], f8[:,:])"],
                     "(t),(c),(c,c),(g),(a,b)->(c),(c),(c,t)"),
}
"""The two NumPy-style gufuncs (``measure``, ``ground_point``): name -> (element function,
signatures, layout). ``guvectorize`` with signatures builds a gufunc when it is applied, and the
first one built starts numba's code generator (0.5-0.8 s, even from the cache): built at import,
they made every command pay it, ``gmti-bias run --help`` included. So each is built on first
use (the module's ``__getattr__``), once, and is then a module attribute like any other."""

_GUFUNC_LOCK = threading.Lock()


def __getattr__(name: str):
    """``measure`` and ``ground_point``, built on first use (``_GUFUNCS``)."""
    if name not in _GUFUNCS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    with _GUFUNC_LOCK:  # the dashboard computes on threads: build each once
        if name not in globals():
            element, signatures, layout = _GUFUNCS[name]
            globals()[name] = guvectorize(signatures, layout, nopython=True, cache=True)(element)
    return globals()[name]


@njit(cache=True, error_model="numpy", nogil=True)
def _horizontal1(X0, X1, X2, origin_ecef, R0, out):  # pragma: no cover - compiled
    """Region-frame (e, n) of the tangent-plane point on the ellipsoid normal through X.

    Mirrors ground_frame.GroundFrame.horizontal: geodesy.ecef2lla (Bowring, one update) to the
    foot point on the ellipsoid (h = 0), then along its normal to the tangent plane.
    """
    sin_lat, cos_lat, _, _ = _geodetic_latitude(X0, X1, X2)
    lon = math.atan2(X1, X0)
    cl = math.cos(lon)
    sl = math.sin(lon)
    Nr = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    e0 = Nr * cos_lat * cl  # the foot point, h = 0
    e1 = Nr * cos_lat * sl
    e2 = (1.0 - WGS84_E2) * Nr * sin_lat
    u0 = cos_lat * cl  # its normal
    u1 = cos_lat * sl
    u2 = sin_lat
    d0 = e0 - origin_ecef[0]
    d1 = e1 - origin_ecef[1]
    d2 = e2 - origin_ecef[2]
    t = -(d0 * R0[2, 0] + d1 * R0[2, 1] + d2 * R0[2, 2]) / (u0 * R0[2, 0] + u1 * R0[2, 1] + u2 * R0[2, 2])
    d0 += t * u0
    d1 += t * u1
    d2 += t * u2
    out[0] = d0 * R0[0, 0] + d1 * R0[0, 1] + d2 * R0[0, 2]
    out[1] = d0 * R0[1, 0] + d1 * R0[1, 1] + d2 * R0[1, 2]


@njit(cache=True, error_model="numpy", nogil=True)
def ground_from_measurement(z, bias, X_s, R_s, origin_ecef, R0, grid, heights, iterations, en):  # pragma: no cover
    """Ground points (region e, n) of reports' range and azimuth, bias-corrected, on the
    terrain; see measurement.ground_from_measurement (the fixed-point iteration on the height).

    z (n, >=2), bias (n, 5), X_s (n, 3), R_s (n, 3, 3) -> en (n, 2), written in place.
    """
    X = np.empty(3)
    lla = np.empty(3)
    J = np.empty((3, 2))
    for k in range(z.shape[0]):
        b = bias[k]
        Xs = X_s[k]
        Rs = R_s[k]
        rho = z[k, 0] - b[3]
        th = z[k, 1] - b[4]
        c_th = math.cos(th)
        s_th = math.sin(th)
        dz = 0.0
        for _ in range(iterations):
            rh = math.sqrt(max(rho * rho - dz * dz, 0.0))
            d0 = rh * c_th + b[0]
            d1 = rh * s_th + b[1]
            d2 = dz + b[2]
            x0 = Xs[0] + Rs[0, 0] * d0 + Rs[1, 0] * d1 + Rs[2, 0] * d2  # X_s + R_s' d
            x1 = Xs[1] + Rs[0, 1] * d0 + Rs[1, 1] * d1 + Rs[2, 1] * d2
            x2 = Xs[2] + Rs[0, 2] * d0 + Rs[1, 2] * d1 + Rs[2, 2] * d2
            _horizontal1(x0, x1, x2, origin_ecef, R0, en[k])
            _ground1(en[k, 0], en[k, 1], origin_ecef, R0, grid, heights, X, lla, J)
            dz = (Rs[2, 0] * (X[0] - Xs[0]) + Rs[2, 1] * (X[1] - Xs[1]) + Rs[2, 2] * (X[2] - Xs[2])) - b[2]


# ----------------------------------------------------------------------------- fused steps


@njit(cache=True, error_model="numpy", nogil=True)
def road_predict(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred):  # pragma: no cover
    """Time update and measurement prediction of every road-constrained IMM track.

    tracks (``bundles.RoadTracks``): each model's state and covariance are replaced by its
    prediction from its mixed prior; motion (``MotionModel``); road (N,) each track's road;
    roads (``RoadArrays``); sensor (``SensorState``); bias (N, 5) the sensor's predicted bias;
    inflate (N,) bool (bias_comp); noise (``NoiseModel``). A track whose motion.q_gap[i] > 0
    (it missed its last update(s): ``target_filter.coast_psd``) adds q_gap[i] Q(dt) to every
    model's prediction after the model's own q_j Q(dt); an empty q_gap, or 0, adds nothing (the
    arithmetic unchanged). Output pred (``RoadPrediction``):
    predicted model probabilities, measurements, their gradients with respect to (s, s_dot)
    and the measurement covariance each model uses: R_meas, plus the bias share in bias_comp
    lanes (``_inflate_R``), plus, on a road with a map error (noise.map_var[road] > 0), its
    lateral share map_var (dz/dn)(dz/dn)' (``_map_share``; skipped where there is none, so an
    exact map's arithmetic is unchanged).

    Equals, per filter: target_filter.imm_mix, target_filter.cv_predict and the road
    measurement prediction (tests/kernels/test_kernels.py).
    """
    xr, Pr, mu = tracks
    Pi, q, q_gap = motion
    tab, off, cnt, length, ds = roads
    X_s, R_s, V_s = sensor
    R_meas, sig_b2, map_var = noise
    c, zp, H, Rk, Hb = pred
    N, M = mu.shape
    x0 = np.empty((M, 2))
    P0 = np.empty((M, 2, 2))
    row = np.empty(13)
    dd = np.empty((3, 3))
    dv = np.empty((3, 3))
    db = np.empty((3, 5))
    Vt = np.empty(3)
    dt2, dt3 = dt * dt / 2.0, dt * dt * dt / 3.0
    for i in range(N):
        # IMM interaction
        for j in range(M):
            acc = 0.0
            for k in range(M):
                acc += Pi[k, j] * mu[i, k]
            c[i, j] = acc
        for j in range(M):
            cj = max(c[i, j], 1e-300)
            for a in range(2):
                acc = 0.0
                for k in range(M):
                    acc += Pi[k, j] * mu[i, k] / cj * xr[i, k, a]
                x0[j, a] = acc
            for a in range(2):
                for b in range(2):
                    acc = 0.0
                    for k in range(M):
                        wk = Pi[k, j] * mu[i, k] / cj
                        acc += wk * (Pr[i, k, a, b] + (xr[i, k, a] - x0[j, a]) * (xr[i, k, b] - x0[j, b]))
                    P0[j, a, b] = acc
        for j in range(M):
            # nearly-constant-speed predict: F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
            xr[i, j, 0] = x0[j, 0] + dt * x0[j, 1]
            xr[i, j, 1] = x0[j, 1]
            p00, p01, p10, p11 = P0[j, 0, 0], P0[j, 0, 1], P0[j, 1, 0], P0[j, 1, 1]
            Pr[i, j, 0, 0] = p00 + dt * (p01 + p10) + dt * dt * p11 + q[j] * dt3
            Pr[i, j, 0, 1] = p01 + dt * p11 + q[j] * dt2
            Pr[i, j, 1, 0] = p10 + dt * p11 + q[j] * dt2
            Pr[i, j, 1, 1] = p11 + q[j] * dt
            if q_gap.shape[0] > 0 and q_gap[i] > 0.0:  # coasting: the same white acceleration on top
                g = q_gap[i]
                Pr[i, j, 0, 0] += g * dt3
                Pr[i, j, 0, 1] += g * dt2
                Pr[i, j, 1, 0] += g * dt2
                Pr[i, j, 1, 1] += g * dt
            # measurement prediction with the predicted bias (paper Fig. 3)
            _road_lerp(tab, off, cnt, length, ds, road[i], xr[i, j, 0], row)
            for a in range(3):
                Vt[a] = row[3 + a] * xr[i, j, 1]
            _measure1(row[0:3], Vt, X_s, R_s, V_s, bias[i], zp[i, j], dd, dv, db)
            for r in range(3):
                for a in range(5):
                    Hb[i, j, r, a] = db[r, a]
            for r in range(3):
                hs = 0.0
                hv = 0.0
                for a in range(3):
                    rdx = R_s[a, 0] * row[3] + R_s[a, 1] * row[4] + R_s[a, 2] * row[5]
                    rd2x = R_s[a, 0] * row[6] + R_s[a, 1] * row[7] + R_s[a, 2] * row[8]
                    hs += dd[r, a] * rdx + dv[r, a] * rd2x * xr[i, j, 1]
                    hv += dv[r, a] * rdx
                H[i, j, r, 0] = hs
                H[i, j, r, 1] = hv
            if inflate[i]:
                _inflate_R(R_meas, db, sig_b2, Rk[i, j])
            else:
                for a in range(3):
                    for b in range(3):
                        Rk[i, j, a, b] = R_meas[a, b]
            if map_var.shape[0] > 0 and map_var[road[i]] > 0.0:
                _map_share(tab, off, cnt, length, ds, road[i], xr[i, j, 0], R_s, dd, map_var[road[i]], Rk[i, j])


@njit(cache=True, error_model="numpy", nogil=True)
def road_update(tracks, pred, z, upd, road, roads, combined):  # pragma: no cover - compiled
    """Measurement update of every road-constrained IMM track from its assigned report.

    tracks and pred as produced by :func:`road_predict`; z (N, 3) the report assigned to each
    track, upd (N,) bool whether it has one. Each model takes the Joseph-form update
    (``_ekf23``), mu becomes c N(y; 0, S) normalised (c where there is no report), and the
    tracks' moment-matched combination goes to combined (``RoadCombined``: x (N, 2), P (N, 2, 2)
    and the road table row at its arc length (N, 13)). Equals kalman.update, target_filter.imm_probabilities
    and imm_combine per filter.
    """
    xr, Pr, mu = tracks
    c, zp, H, Rk, _ = pred
    tab, off, cnt, length, ds = roads
    xc, Pc, row_c = combined
    N, M = mu.shape
    w = _ekf_scratch(2, 3)
    ll = np.empty(M)
    y = np.empty(3)
    xo = np.empty(2)
    Po = np.empty((2, 2))
    for i in range(N):
        if upd[i]:
            lmax = -1e300
            for j in range(M):
                for a in range(3):
                    y[a] = z[i, a] - zp[i, j, a]
                y[1] = _wrap(y[1])
                ll[j], _ = _ekf23(xr[i, j], Pr[i, j], y, H[i, j], Rk[i, j], xo, Po, w)
                for a in range(2):
                    xr[i, j, a] = xo[a]
                    for b in range(2):
                        Pr[i, j, a, b] = Po[a, b]
                lmax = max(lmax, ll[j])
            tot = 0.0
            for j in range(M):
                mu[i, j] = c[i, j] * math.exp(ll[j] - lmax)
                tot += mu[i, j]
            for j in range(M):
                mu[i, j] /= tot
        else:
            for j in range(M):
                mu[i, j] = c[i, j]
        for a in range(2):
            acc = 0.0
            for j in range(M):
                acc += mu[i, j] * xr[i, j, a]
            xc[i, a] = acc
        for a in range(2):
            for b in range(2):
                acc = 0.0
                for j in range(M):
                    acc += mu[i, j] * (Pr[i, j, a, b] + (xr[i, j, a] - xc[i, a]) * (xr[i, j, b] - xc[i, b]))
                Pc[i, a, b] = acc
        _road_lerp(tab, off, cnt, length, ds, road[i], xc[i, 0], row_c[i])


@njit(cache=True, error_model="numpy", nogil=True)
def static_predict(xs, ground, sensor, bias, inflate, noise, pred):  # pragma: no cover - compiled
    """Measurement prediction of every static-mover track (static model: no time update).

    xs (N, 2) (e, n); ground (``bundles.GroundArrays``); sensor (``SensorState``); bias (N, 5)
    the bias used in the prediction (zero by default, see ``tracking.oracle``); inflate (N,)
    bool; noise (``NoiseModel``). Output pred (``StaticPrediction``): zp (N, 3), H (N, 3, 2)
    w.r.t. (e, n), R (N, 3, 3). Equals GroundFrame.ground and measurement.measure per filter.
    """
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    R_meas, sig_b2, _ = noise  # no road, no map error
    zp, H, Rk, Hb = pred
    N = xs.shape[0]
    X = np.empty(3)
    lla = np.empty(3)
    J = np.empty((3, 2))
    zero3 = np.zeros(3)
    dd = np.empty((3, 3))
    dv = np.empty((3, 3))
    db = np.empty((3, 5))
    for i in range(N):
        _ground1(xs[i, 0], xs[i, 1], origin, R0, grid, heights, X, lla, J)
        _measure1(X, zero3, X_s, R_s, V_s, bias[i], zp[i], dd, dv, db)
        for r in range(3):
            for a in range(5):
                Hb[i, r, a] = db[r, a]
        _ground_jacobian(dd, R_s, J, H[i])
        if inflate[i]:
            _inflate_R(R_meas, db, sig_b2, Rk[i])
        else:
            for a in range(3):
                for b in range(3):
                    Rk[i, a, b] = R_meas[a, b]


@njit(cache=True, error_model="numpy", nogil=True)
def static_update(xs, Ps, pred, z, upd):  # pragma: no cover - compiled
    """Joseph-form update of every static-mover track that has a report (in place): xs (N, 2),
    Ps (N, 2, 2), pred (``bundles.StaticPrediction``), z (N, 3), upd (N,) bool."""
    zp, H, Rk, _ = pred
    N = xs.shape[0]
    w = _ekf_scratch(2, 3)
    y = np.empty(3)
    xo = np.empty(2)
    Po = np.empty((2, 2))
    for i in range(N):
        if not upd[i]:
            continue
        for a in range(3):
            y[a] = z[i, a] - zp[i, a]
        y[1] = _wrap(y[1])
        _ekf23(xs[i], Ps[i], y, H[i], Rk[i], xo, Po, w)
        for a in range(2):
            xs[i, a] = xo[a]
            for b in range(2):
                Ps[i, a, b] = Po[a, b]


@njit(cache=True, error_model="numpy", nogil=True)
def _bias_scratch():  # pragma: no cover - compiled
    """The bias step's scratch: X, lla (3,), J (3, 2), zero3, zp (3,), dd, dv (3, 3), db (3, 5), Hf,
    Sf, Pf (2, 2), y (2,), HtB (5, 2), Y (5, 5), info (5,), Lc (5, 5), col (5,), Pinv, Ppost, Lc2
    (5, 5). A named function (see ``_ekf_scratch``)."""
    return (np.empty(3), np.empty(3), np.empty((3, 2)), np.zeros(3), np.empty(3), np.empty((3, 3)),
            np.empty((3, 3)), np.empty((3, 5)), np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2)), np.empty(2),
            np.empty((5, 2)), np.empty((5, 5)), np.empty(5), np.zeros((5, 5)), np.empty(5), np.empty((5, 5)),
            np.empty((5, 5)), np.zeros((5, 5)))


@njit(cache=True, error_model="numpy", nogil=True)
def _static_fiducial(fiducials, n, f, ground, sensor, xb, R2, w):  # pragma: no cover - compiled
    """Static fiducial f of problem n (a track, or its surveyed point): its predicted report zp
    with the bias xb (5,), the Jacobians dd, db (``_measure1``) and its innovation covariance on
    (r, theta) Sf = R2 + Hf Pf Hf', Hf = dz_dd[:2] R_s J, into the scratch w (``_bias_scratch``)."""
    xs, Ps, surveyed, X_sv, J_sv, P_survey = fiducials[:6]
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    X, lla, J, zero3, zp, dd, dv, db, Hf, Sf, Pf = w[:11]
    if surveyed[n, f]:
        for a in range(3):
            X[a] = X_sv[n, f, a]
            for b in range(2):
                J[a, b] = J_sv[n, f, a, b]
        for a in range(2):
            for b in range(2):
                Pf[a, b] = P_survey[a, b]
    else:
        _ground1(xs[n, f, 0], xs[n, f, 1], origin, R0, grid, heights, X, lla, J)
        for a in range(2):
            for b in range(2):
                Pf[a, b] = Ps[n, f, a, b]
    _measure1(X, zero3, X_s, R_s, V_s, xb, zp, dd, dv, db)
    for r in range(2):
        for cc in range(2):
            acc = 0.0
            for a in range(3):
                acc += dd[r, a] * (R_s[a, 0] * J[0, cc] + R_s[a, 1] * J[1, cc] + R_s[a, 2] * J[2, cc])
            Hf[r, cc] = acc
    for a in range(2):
        for b in range(2):
            acc = R2[a, b]
            for c1 in range(2):
                for c2 in range(2):
                    acc += Hf[a, c1] * Pf[c1, c2] * Hf[b, c2]
            Sf[a, b] = acc


@njit(cache=True, error_model="numpy", nogil=True)
def _road_fiducial(fiducials, n, m, ground, sensor, xb, R2, w):  # pragma: no cover - compiled
    """Road fiducial m of problem n (a road track's combined state row): its predicted report zp
    with the bias xb (5,), the Jacobians (``_measure1``) and its innovation covariance on (r,
    theta) Sf = R2 + v h h' (v the along-road variance, h = dz_dd[:2] R_s dX/ds), plus the
    road-map error across the road where fiducials.road_map_var[n, m] > 0, into w."""
    row_m, Pss_m, map_var = fiducials[6], fiducials[7], fiducials[10]
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    X, lla, J, zero3, zp, dd, dv, db, _, Sf = w[:10]
    _measure1(row_m[n, m, 0:3], zero3, X_s, R_s, V_s, xb, zp, dd, dv, db)
    h0 = 0.0
    h1 = 0.0
    for a in range(3):
        rdx = R_s[a, 0] * row_m[n, m, 3] + R_s[a, 1] * row_m[n, m, 4] + R_s[a, 2] * row_m[n, m, 5]
        h0 += dd[0, a] * rdx
        h1 += dd[1, a] * rdx
    v = Pss_m[n, m]
    Sf[0, 0] = R2[0, 0] + v * h0 * h0
    Sf[0, 1] = R2[0, 1] + v * h0 * h1
    Sf[1, 0] = R2[1, 0] + v * h1 * h0
    Sf[1, 1] = R2[1, 1] + v * h1 * h1
    vm = map_var[n, m] if map_var.shape[0] > 0 else 0.0
    if vm > 0.0:  # the road-map error across the road (``_map_share``)
        _ground1(row_m[n, m, 9], row_m[n, m, 10], origin, R0, grid, heights, X, lla, J)
        t0 = row_m[n, m, 11]
        t1 = row_m[n, m, 12]
        tn = math.sqrt(t0 * t0 + t1 * t1)
        g0 = 0.0
        g1 = 0.0
        for a in range(3):
            rn = 0.0
            for c1 in range(3):
                rn += R_s[a, c1] * (J[c1, 1] * t0 - J[c1, 0] * t1) / tn
            g0 += dd[0, a] * rn
            g1 += dd[1, a] * rn
        Sf[0, 0] += vm * g0 * g0
        Sf[0, 1] += vm * g0 * g1
        Sf[1, 0] += vm * g1 * g0
        Sf[1, 1] += vm * g1 * g1


@njit(cache=True, error_model="numpy", nogil=True)
def _fiducial_d2(Sf, db, Pb, y):  # pragma: no cover - compiled
    """The fiducial's own innovation test statistic y' (Sf + Hb Pb Hb')^-1 y on (r, theta), with
    the bias uncertainty Pb (5, 5) (Hb = db[:2])."""
    g00, g01, g11 = Sf[0, 0], Sf[0, 1], Sf[1, 1]
    for a in range(5):
        for b in range(5):
            g00 += db[0, a] * Pb[a, b] * db[0, b]
            g01 += db[0, a] * Pb[a, b] * db[1, b]
            g11 += db[1, a] * Pb[a, b] * db[1, b]
    return quad2_sym(y[0], y[1], g00, g01, g11)


@njit(cache=True, error_model="numpy", nogil=True)
def _add_fiducial(Sf, db, y, HtB, info, Y):  # pragma: no cover - compiled
    """One fiducial into the information sums, in place: Y += Hb' B^-1 Hb, info += Hb' B^-1 y
    (B = Sf, Hb = db[:2]); returns y' B^-1 y."""
    b00, b01, b10, b11 = inv2(Sf[0, 0], Sf[0, 1], Sf[1, 0], Sf[1, 1])
    yBy = y[0] * (b00 * y[0] + b01 * y[1]) + y[1] * (b10 * y[0] + b11 * y[1])
    for c in range(5):
        HtB[c, 0] = db[0, c] * b00 + db[1, c] * b10
        HtB[c, 1] = db[0, c] * b01 + db[1, c] * b11
    for a in range(5):
        info[a] += HtB[a, 0] * y[0] + HtB[a, 1] * y[1]
        for b in range(5):
            Y[a, b] += HtB[a, 0] * db[0, b] + HtB[a, 1] * db[1, b]
    return yBy


@njit(cache=True, error_model="numpy", nogil=True)
def _bias_posterior(xb, Pb, b_true, w):  # pragma: no cover - compiled
    """The information-form posterior of one problem's bias, in place: P+ = (Pb^-1 + Y)^-1,
    x+ = xb + P+ info (Y, info in the scratch w); returns (info' P+ info, the NEES of x+
    against b_true (5,) in the posterior information Pb^-1 + Y)."""
    Y, info, Lc, col, Pinv, Ppost, Lc2 = w[13:]
    spd_inverse(Pb, Lc, col, Pinv)
    for a in range(5):
        for b in range(5):
            Pinv[a, b] += Y[a, b]
    spd_inverse(Pinv, Lc2, col, Ppost)
    corr = 0.0
    for a in range(5):
        acc = 0.0
        for b in range(5):
            acc += Ppost[a, b] * info[b]
        xb[a] += acc
        corr += info[a] * acc
    for a in range(5):
        for b in range(5):
            Pb[a, b] = 0.5 * (Ppost[a, b] + Ppost[b, a])
    e = 0.0
    for a in range(5):
        for b in range(5):
            e += (b_true[a] - xb[a]) * Pinv[a, b] * (b_true[b] - xb[b])
    return corr, e


@njit(cache=True, error_model="numpy", nogil=True)
def bias_step(xb, Pb, fiducials, ground, sensor, R2, b_true, out, gate):  # pragma: no cover - compiled
    """Compound bias update of one sensor for every estimating (mode, run), in place.

    xb (N, 5), Pb (N, 5, 5) predicted bias; fiducials (``bundles.FiducialBatch``): static
    fiducials (tracks, or their surveyed points), mover fiducials (road table rows at the
    tracks' arc lengths and their arc-length variance), the reports (static first) and which
    are used; ground (``GroundArrays``); sensor (``SensorState``); R2 (2, 2) range/azimuth noise;
    b_true (N, 5) for the NEES. Output out (``BiasOutputs``): nis, n_used, nees (N,) (NaN where
    no fiducial). Information form of
    bias_filter.compound_update: P+ = (P^-1 + sum_f Hb' B_f^-1 Hb)^-1, x+ = x + P+ sum_f Hb' B_f^-1 y_f.
    gate : a fiducial whose innovation has y' (B_f + Hb P Hb')^-1 y > gate is left out of the
    update (inf: every fiducial is used; see ``tracker.fiducial_gate_probability``); required,
    as an omitted argument would compile a second specialisation.
    With a road-map error (fiducials.road_map_var[n, m] > 0) road fiducial m's B_f gains
    road_map_var h h' on (r, theta), h = dz_dd[:2] R_s J n with J = d(ECEF)/d(e, n) at the
    fiducial's point and n the unit left normal of its road there (skipped where it is 0 or
    road_map_var is empty).
    Phases, per fiducial: its prediction and B_f (``_static_fiducial``, ``_road_fiducial``), the
    gate (``_fiducial_d2``), the information sums (``_add_fiducial``); per problem the posterior
    (``_bias_posterior``).
    """
    surveyed, z, use = fiducials.surveyed, fiducials.z, fiducials.use
    nis, nused, nees = out
    N, Ts = surveyed.shape
    Tm = fiducials.road_row.shape[1]
    w = _bias_scratch()
    zp, db, Sf, y, HtB, Y, info = w[4], w[7], w[9], w[11], w[12], w[13], w[14]
    for n in range(N):
        Y[:, :] = 0.0
        info[:] = 0.0
        yBy = 0.0
        cnt = 0
        for f in range(Ts + Tm):
            if not use[n, f]:
                continue
            if f < Ts:
                _static_fiducial(fiducials, n, f, ground, sensor, xb[n], R2, w)
            else:
                _road_fiducial(fiducials, n, f - Ts, ground, sensor, xb[n], R2, w)
            y[0] = z[n, f, 0] - zp[0]
            y[1] = _wrap(z[n, f, 1] - zp[1])
            if gate < np.inf and _fiducial_d2(Sf, db, Pb[n], y) > gate:  # with the bias uncertainty
                continue
            cnt += 1
            yBy += _add_fiducial(Sf, db, y, HtB, info, Y)
        nused[n] = cnt
        if cnt == 0:
            nis[n] = np.nan
            nees[n] = np.nan
            continue
        corr, e = _bias_posterior(xb[n], Pb[n], b_true[n], w)
        nis[n] = yBy - corr
        nees[n] = e
