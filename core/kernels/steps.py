"""Compiled kernels for the hot loop (numba).

Three layers:

* device functions (``_measure1``, ``_ground1``, ``_ekf1``, ``_spd_inverse``): one measurement
  prediction, one terrain point, one Joseph-form EKF update, for a single filter;
* NumPy-style wrappers over any leading axes (``measure``, ``ground_point``, ``ekf_update``),
  which the library's public functions call (``measurement.measure``,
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

import numpy as np
from numba import guvectorize, njit

from core.geometry.geodesy import WGS84_A_M, WGS84_B_M, WGS84_E2, WGS84_EP2, WGS84_F
from core.kernels.bundles import kernel_array

_LOG_2PI = math.log(2.0 * math.pi)

# ----------------------------------------------------------------------------- devices


@njit(cache=True, error_model="numpy")
def _wrap(a):  # pragma: no cover - compiled
    """Angle wrapped to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
def _measure1(X_t, V_t, X_s, R_s, V_s, bias, z, dz_dd, dz_dv, dz_db):  # pragma: no cover - compiled
    """One range, azimuth, range-rate prediction and its Jacobians (paper Eq. 6-7)."""
    d0 = X_t[0] - X_s[0]
    d1 = X_t[1] - X_s[1]
    d2 = X_t[2] - X_s[2]
    w0 = V_t[0] - V_s[0]
    w1 = V_t[1] - V_s[1]
    w2 = V_t[2] - V_s[2]
    r0 = R_s[0, 0] * d0 + R_s[0, 1] * d1 + R_s[0, 2] * d2 - bias[0]
    r1 = R_s[1, 0] * d0 + R_s[1, 1] * d1 + R_s[1, 2] * d2 - bias[1]
    r2 = R_s[2, 0] * d0 + R_s[2, 1] * d1 + R_s[2, 2] * d2 - bias[2]
    q0 = R_s[0, 0] * w0 + R_s[0, 1] * w1 + R_s[0, 2] * w2
    q1 = R_s[1, 0] * w0 + R_s[1, 1] * w1 + R_s[1, 2] * w2
    q2 = R_s[2, 0] * w0 + R_s[2, 1] * w1 + R_s[2, 2] * w2
    rho2_h = r0 * r0 + r1 * r1
    rho = math.sqrt(rho2_h + r2 * r2)
    rdot = (r0 * q0 + r1 * q1 + r2 * q2) / rho
    az = _wrap(math.atan2(r1, r0) + bias[4])
    z[0] = rho + bias[3]
    z[1] = az
    z[2] = rdot
    for i in range(3):
        ri = r0 if i == 0 else (r1 if i == 1 else r2)
        qi = q0 if i == 0 else (q1 if i == 1 else q2)
        u = ri / rho
        dz_dd[0, i] = u
        dz_dd[2, i] = (qi - rdot * u) / rho
        dz_dv[0, i] = 0.0
        dz_dv[1, i] = 0.0
        dz_dv[2, i] = u
    dz_dd[1, 0] = -r1 / rho2_h
    dz_dd[1, 1] = r0 / rho2_h
    dz_dd[1, 2] = 0.0
    for r in range(3):
        for i in range(3):
            dz_db[r, i] = -dz_dd[r, i]
        dz_db[r, 3] = 1.0 if r == 0 else 0.0
        dz_db[r, 4] = 1.0 if r == 1 else 0.0



@njit(cache=True, error_model="numpy")
def _geodetic_latitude(x, y, z):  # pragma: no cover - compiled
    """(sin lat, cos lat, p = sqrt(x^2 + y^2), |z|) of an ECEF point: geodesy.ecef2lla's
    Bowring (1976) iteration, one update, solved in the northern hemisphere."""
    p = math.sqrt(x * x + y * y)
    za = abs(z)
    cb = (1.0 - WGS84_F) * p
    sb = za
    num = 0.0
    den = 1.0
    for _ in range(2):
        ir = 1.0 / math.sqrt(max(cb * cb + sb * sb, 1e-300))
        cb *= ir
        sb *= ir
        num = za + WGS84_EP2 * WGS84_B_M * sb * sb * sb
        den = max(p - WGS84_E2 * WGS84_A_M * cb * cb * cb, 1e-300)
        cb = den
        sb = (1.0 - WGS84_F) * num
    ir = 1.0 / math.sqrt(max(num * num + den * den, 1e-300))
    sin_lat = num * ir
    cos_lat = den * ir
    if z < 0.0:
        sin_lat = -sin_lat
    return sin_lat, cos_lat, p, za


@njit(cache=True, error_model="numpy")
def _ground1(e, n, origin_ecef, R0, grid, heights, X, lla, J):  # pragma: no cover - compiled
    """Terrain point of region-frame (e, n) and dX/d(e, n).

    grid = [lat0_rad, lon0_rad, dlat_rad, dlon_rad, geoid_undulation_m]; heights (n_lat, n_lon)
    orthometric, row 0 south. Mirrors geodesy.ecef2lla (Bowring, one update), the bilinear
    interpolation of terrain.ElevationGrid (clamped at the edges) and geodesy.lla2ecef.
    """
    p0 = origin_ecef[0] + e * R0[0, 0] + n * R0[1, 0]
    p1 = origin_ecef[1] + e * R0[0, 1] + n * R0[1, 1]
    p2 = origin_ecef[2] + e * R0[0, 2] + n * R0[1, 2]
    # --- ecef2lla (Bowring 1976, one update; as geodesy.ecef2lla)
    sin_lat, cos_lat, p, za = _geodetic_latitude(p0, p1, p2)
    lat = math.atan2(sin_lat, cos_lat)
    lon = math.atan2(p1, p0)
    w2 = 1.0 - WGS84_E2 * sin_lat * sin_lat
    Nr = WGS84_A_M / math.sqrt(w2)
    Mr = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * math.sqrt(w2))
    h0 = p * cos_lat + za * abs(sin_lat) - WGS84_A_M * math.sqrt(w2)
    # --- terrain: bilinear on the posts, clamped at the edges (as terrain.ElevationGrid)
    n_lat = heights.shape[0]
    n_lon = heights.shape[1]
    half_width = 0.5 * (n_lon - 1) * grid[3]
    d_lon = lon - grid[1]
    d_lon -= 2.0 * math.pi * math.floor((d_lon - half_width) * (0.5 / math.pi) + 0.5)
    u = (lat - grid[0]) / grid[2]
    v = d_lon / grid[3]
    # a NaN point: post 0 (int(NaN) would index anywhere); X stays NaN through p0..p2
    uc = 0.0 if math.isnan(u) else min(max(u, 0.0), n_lat - 1.0)
    vc = 0.0 if math.isnan(v) else min(max(v, 0.0), n_lon - 1.0)
    i = int(min(uc, n_lat - 2.0))
    j = int(min(vc, n_lon - 2.0))
    tt = uc - i
    ss = vc - j
    h00 = heights[i, j]
    h01 = heights[i, j + 1]
    h10 = heights[i + 1, j]
    h11 = heights[i + 1, j + 1]
    d_lat0 = h10 - h00
    d_lon0 = h01 - h00
    g_lat = d_lat0 + ss * ((h11 - h01) - d_lat0)
    h = h00 + ss * d_lon0 + tt * g_lat + grid[4]
    dh_dlat = g_lat / grid[2] if u == uc else 0.0
    dh_dlon = (d_lon0 + tt * ((h11 - h10) - d_lon0)) / grid[3] if v == vc else 0.0
    # --- lla2ecef (cos / sin of the longitude straight from the point: lon = atan2(p1, p0))
    if p > 0.0:
        cl = p0 / p
        sl = p1 / p
    else:
        cl = math.cos(lon)
        sl = math.sin(lon)
    X[0] = (Nr + h) * cos_lat * cl
    X[1] = (Nr + h) * cos_lat * sl
    X[2] = ((1.0 - WGS84_E2) * Nr + h) * sin_lat
    lla[0] = lat
    lla[1] = lon
    lla[2] = h
    # --- Jacobian dX/d(e, n); local axes e_hat, n_hat, u_hat at (lat, lon)
    e_hat0, e_hat1, e_hat2 = -sl, cl, 0.0
    n_hat0, n_hat1, n_hat2 = -sin_lat * cl, -sin_lat * sl, cos_lat
    u_hat0, u_hat1, u_hat2 = cos_lat * cl, cos_lat * sl, sin_lat
    for c in range(2):
        dlat = (n_hat0 * R0[c, 0] + n_hat1 * R0[c, 1] + n_hat2 * R0[c, 2]) / (Mr + h0)
        dlon = (e_hat0 * R0[c, 0] + e_hat1 * R0[c, 1] + e_hat2 * R0[c, 2]) / ((Nr + h0) * cos_lat)
        a_lat = (Mr + h) * dlat
        a_lon = (Nr + h) * cos_lat * dlon
        a_up = dh_dlat * dlat + dh_dlon * dlon
        J[0, c] = a_lat * n_hat0 + a_lon * e_hat0 + a_up * u_hat0
        J[1, c] = a_lat * n_hat1 + a_lon * e_hat1 + a_up * u_hat1
        J[2, c] = a_lat * n_hat2 + a_lon * e_hat2 + a_up * u_hat2


@njit(cache=True, error_model="numpy")
def _spd_inverse(S, Lc, col, Sinv):  # pragma: no cover - compiled
    """Inverse of a symmetric positive-definite S through its Cholesky factor; returns log det S."""
    m = S.shape[0]
    logdet = 0.0
    for a in range(m):
        for b in range(a + 1):
            acc = 0.5 * (S[a, b] + S[b, a])
            for c in range(b):
                acc -= Lc[a, c] * Lc[b, c]
            if a == b:
                d = math.sqrt(acc) if acc > 0.0 else 1e-300
                Lc[a, a] = d
                logdet += 2.0 * math.log(d)
            else:
                Lc[a, b] = acc / Lc[b, b]
    for c in range(m):  # solve L L' X = I column by column
        for a in range(m):
            acc = 1.0 if a == c else 0.0
            for b in range(a):
                acc -= Lc[a, b] * col[b]
            col[a] = acc / Lc[a, a]
        for a in range(m - 1, -1, -1):
            acc = col[a]
            for b in range(a + 1, m):
                acc -= Lc[b, a] * col[b]
            col[a] = acc / Lc[a, a]
        for a in range(m):
            Sinv[a, c] = col[a]
    return logdet


_ekf_scratch = njit(cache=True, error_model="numpy")(lambda n, m: (
    np.empty((n, m)), np.empty((m, m)), np.zeros((m, m)), np.empty((m, m)), np.empty(m),
    np.empty((n, m)), np.empty((n, n)), np.empty((n, n)), np.empty((n, m))))


@njit(cache=True, error_model="numpy")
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
    logdet = _spd_inverse(S, Lc, col, Sinv)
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


@njit(cache=True, error_model="numpy")
def _road_lerp(tab, off, cnt, length, ds, road, s, out):  # pragma: no cover - compiled
    """Road table row (X, dX, d2X, en, tangent: 13 values) at arc length s, clipped to the road."""
    if math.isnan(s):  # a NaN state: a NaN row (int(NaN) would index anywhere)
        for c in range(13):
            out[c] = math.nan
        return
    sc = min(max(s, 0.0), length[road])
    u = sc / ds
    i = min(int(math.floor(u)), cnt[road] - 2)
    f = u - i
    g = off[road] + i
    for c in range(13):
        out[c] = tab[g, c] + f * (tab[g + 1, c] - tab[g, c])


@njit(cache=True, error_model="numpy")
def _ekf23(x, P, y, H, R, x_out, P_out, w):  # pragma: no cover - compiled
    """``_ekf1`` for a 2-state filter and a 3-component measurement, the engine's case.

    Same algebra with the sizes fixed at compile time and S (3x3) inverted by cofactors, so
    the loops unroll: ~10x faster than the general version (tests check both agree).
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
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    inv = 1.0 / det
    Sinv[0, 0] = c00 * inv
    Sinv[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) * inv
    Sinv[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) * inv
    Sinv[1, 0] = c01 * inv
    Sinv[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) * inv
    Sinv[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) * inv
    Sinv[2, 0] = c02 * inv
    Sinv[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) * inv
    Sinv[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) * inv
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
    maha = 0.0
    for a in range(3):
        for b in range(3):
            maha += y[a] * Sinv[a, b] * y[b]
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


@njit(cache=True, error_model="numpy")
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


@guvectorize(
    ["void(f8[:], f8[:], f8[:], f8[:,:], f8[:], f8[:], f8[:], f8[:,:], f8[:,:], f8[:,:])"],
    "(k),(k),(k),(k,k),(k),(b)->(k),(k,k),(k,k),(k,b)",
    nopython=True, cache=True,
)
def measure(X_t, V_t, X_s, R_s, V_s, bias, z, dz_dd, dz_dv, dz_db):  # pragma: no cover - compiled
    """Range, azimuth, range-rate and their Jacobians; see measurement.measure.

    The 3 measurement components share the core dimension k = 3 with the 3-D vectors.
    """
    _measure1(X_t, V_t, X_s, R_s, V_s, bias, z, dz_dd, dz_dv, dz_db)


@guvectorize(
    ["void(f8[:], f8[:], f8[:,:], f8[:], f8[:,:], f8[:], f8[:], f8[:,:])"],
    "(t),(c),(c,c),(g),(a,b)->(c),(c),(c,t)",
    nopython=True, cache=True,
)
def ground_point(en, origin_ecef, R0, grid, heights, X, lla, J):  # pragma: no cover - compiled
    """Terrain point of region-frame (e, n) and dX/d(e, n); see ground_frame.GroundFrame.ground."""
    _ground1(en[0], en[1], origin_ecef, R0, grid, heights, X, lla, J)


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def _inflate_R(R_meas, db, sig_b2, Rk):  # pragma: no cover - compiled
    """bias_comp: R + diag(H_b Sigma_b H_b') on range and azimuth."""
    for a in range(3):
        for b in range(3):
            Rk[a, b] = R_meas[a, b]
    for r in range(2):
        acc = 0.0
        for c in range(5):
            acc += db[r, c] * db[r, c] * sig_b2[c]
        Rk[r, r] += acc


@njit(cache=True, error_model="numpy")
def _map_share(tab, off, cnt, length, ds, road, s, R_s, dd, map_var, Rk):  # pragma: no cover - compiled
    """Road-map error: Rk += map_var h h', h = dz/dn = dz_dd R_s dX/dn, with dX/dn (table
    columns 13-15, interpolated at arc length s as ``_road_lerp``) the ground point's derivative
    across the road: the share of a lateral offset of 1-sigma sqrt(map_var) of the true road."""
    if math.isnan(s):
        for a in range(3):
            for b in range(3):
                Rk[a, b] = math.nan
        return
    sc = min(max(s, 0.0), length[road])
    u = sc / ds
    i = min(int(math.floor(u)), cnt[road] - 2)
    f = u - i
    g = off[road] + i
    n0 = tab[g, 13] + f * (tab[g + 1, 13] - tab[g, 13])
    n1 = tab[g, 14] + f * (tab[g + 1, 14] - tab[g, 14])
    n2 = tab[g, 15] + f * (tab[g + 1, 15] - tab[g, 15])
    h0 = 0.0
    h1 = 0.0
    h2 = 0.0
    for a in range(3):
        rn = R_s[a, 0] * n0 + R_s[a, 1] * n1 + R_s[a, 2] * n2
        h0 += dd[0, a] * rn
        h1 += dd[1, a] * rn
        h2 += dd[2, a] * rn
    Rk[0, 0] += map_var * h0 * h0
    Rk[0, 1] += map_var * h0 * h1
    Rk[0, 2] += map_var * h0 * h2
    Rk[1, 0] += map_var * h1 * h0
    Rk[1, 1] += map_var * h1 * h1
    Rk[1, 2] += map_var * h1 * h2
    Rk[2, 0] += map_var * h2 * h0
    Rk[2, 1] += map_var * h2 * h1
    Rk[2, 2] += map_var * h2 * h2


@njit(cache=True, error_model="numpy")
def road_predict(tracks, motion, dt, road, roads, sensor, bias, inflate, noise, pred):  # pragma: no cover
    """Time update and measurement prediction of every road-constrained IMM track.

    tracks (``bundles.RoadTracks``): each model's state and covariance are replaced by its
    prediction from its mixed prior; motion (``MotionModel``); road (N,) each track's road;
    roads (``RoadArrays``); sensor (``SensorState``); bias (N, 5) the sensor's predicted bias;
    inflate (N,) bool (bias_comp); noise (``NoiseModel``). Output pred (``RoadPrediction``):
    predicted model probabilities, measurements, their gradients with respect to (s, s_dot)
    and the measurement covariance each model uses: R_meas, plus the bias share in bias_comp
    lanes (``_inflate_R``), plus, on a road with a map error (noise.map_var[road] > 0), its
    lateral share map_var (dz/dn)(dz/dn)' (``_map_share``; skipped where there is none, so an
    exact map's arithmetic is unchanged).

    Equals, per filter: target_filter.imm_mix, target_filter.cv_predict and the road
    measurement prediction (tests/kernels/test_kernels.py).
    """
    xr, Pr, mu = tracks
    Pi, q = motion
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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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
        for r in range(3):
            for col in range(2):
                acc = 0.0
                for a in range(3):
                    rj = R_s[a, 0] * J[0, col] + R_s[a, 1] * J[1, col] + R_s[a, 2] * J[2, col]
                    acc += dd[r, a] * rj
                H[i, r, col] = acc
        if inflate[i]:
            _inflate_R(R_meas, db, sig_b2, Rk[i])
        else:
            for a in range(3):
                for b in range(3):
                    Rk[i, a, b] = R_meas[a, b]


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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
    """
    xs, Ps, surveyed, X_sv, J_sv, P_survey, row_m, Pss_m, z, use, map_var = fiducials
    origin, R0, grid, heights = ground
    X_s, R_s, V_s = sensor
    nis, nused, nees = out
    N, Ts = surveyed.shape
    Tm = row_m.shape[1]
    X = np.empty(3)
    lla = np.empty(3)
    J = np.empty((3, 2))
    zero3 = np.zeros(3)
    zp = np.empty(3)
    dd = np.empty((3, 3))
    dv = np.empty((3, 3))
    db = np.empty((3, 5))
    Hf = np.empty((2, 2))
    Sf = np.empty((2, 2))
    Pf = np.empty((2, 2))
    y = np.empty(2)
    HtB = np.empty((5, 2))
    Y = np.empty((5, 5))
    info = np.empty(5)
    Lc = np.zeros((5, 5))
    col = np.empty(5)
    Pinv = np.empty((5, 5))
    Ppost = np.empty((5, 5))
    Lc2 = np.zeros((5, 5))
    for n in range(N):
        Y[:, :] = 0.0
        info[:] = 0.0
        yBy = 0.0
        cnt = 0
        for f in range(Ts + Tm):
            if not use[n, f]:
                continue
            if f < Ts:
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
                _measure1(X, zero3, X_s, R_s, V_s, xb[n], zp, dd, dv, db)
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
            else:
                m = f - Ts
                _measure1(row_m[n, m, 0:3], zero3, X_s, R_s, V_s, xb[n], zp, dd, dv, db)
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
            y[0] = z[n, f, 0] - zp[0]
            y[1] = _wrap(z[n, f, 1] - zp[1])
            if gate < np.inf:  # the fiducial's own innovation test, with the bias uncertainty
                g00, g01, g11 = Sf[0, 0], Sf[0, 1], Sf[1, 1]
                for a in range(5):
                    for b in range(5):
                        g00 += db[0, a] * Pb[n, a, b] * db[0, b]
                        g01 += db[0, a] * Pb[n, a, b] * db[1, b]
                        g11 += db[1, a] * Pb[n, a, b] * db[1, b]
                gdet = g00 * g11 - g01 * g01
                d2 = (g11 * y[0] * y[0] - 2.0 * g01 * y[0] * y[1] + g00 * y[1] * y[1]) / gdet
                if d2 > gate:
                    continue
            cnt += 1
            det = Sf[0, 0] * Sf[1, 1] - Sf[0, 1] * Sf[1, 0]
            b00, b01, b10, b11 = Sf[1, 1] / det, -Sf[0, 1] / det, -Sf[1, 0] / det, Sf[0, 0] / det
            yBy += y[0] * (b00 * y[0] + b01 * y[1]) + y[1] * (b10 * y[0] + b11 * y[1])
            for c in range(5):
                HtB[c, 0] = db[0, c] * b00 + db[1, c] * b10
                HtB[c, 1] = db[0, c] * b01 + db[1, c] * b11
            for a in range(5):
                info[a] += HtB[a, 0] * y[0] + HtB[a, 1] * y[1]
                for b in range(5):
                    Y[a, b] += HtB[a, 0] * db[0, b] + HtB[a, 1] * db[1, b]
        nused[n] = cnt
        if cnt == 0:
            nis[n] = np.nan
            nees[n] = np.nan
            continue
        _spd_inverse(Pb[n], Lc, col, Pinv)
        for a in range(5):
            for b in range(5):
                Pinv[a, b] += Y[a, b]
        _spd_inverse(Pinv, Lc2, col, Ppost)
        corr = 0.0
        for a in range(5):
            acc = 0.0
            for b in range(5):
                acc += Ppost[a, b] * info[b]
            xb[n, a] += acc
            corr += info[a] * acc
        for a in range(5):
            for b in range(5):
                Pb[n, a, b] = 0.5 * (Ppost[a, b] + Ppost[b, a])
        nis[n] = yBy - corr
        e = 0.0
        for a in range(5):
            for b in range(5):
                e += (b_true[n, a] - xb[n, a]) * Pinv[a, b] * (b_true[n, b] - xb[n, b])
        nees[n] = e
