"""Compiled kernels for the hot loop (numba generalized ufuncs).

Each kernel is a NumPy generalized ufunc: it broadcasts over any leading axes (mode, run,
target, model) exactly like the NumPy code it replaces, and loops over them in compiled code.
They are the single implementation the engine uses; tests check them against filterpy
(`ekf_update`), against the NumPy geodesy and terrain modules (`ground_point`) and against
numerical derivatives (`measure`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import guvectorize, njit

from .geodesy import WGS84_A_M, WGS84_B_M, WGS84_E2, WGS84_EP2, WGS84_F

_LOG_2PI = math.log(2.0 * math.pi)


def ekf_update(x, P, y, H, R, mask):
    """EKF measurement update from an innovation y, Joseph form; see kalman.update.

    Broadcasts the leading axes of all arguments, then runs the compiled loop over them.
    Returns x_post (..., n), P_post (..., n, n), loglik (...), nis (...).
    """
    n, m = x.shape[-1], y.shape[-1]
    lead = np.broadcast_shapes(x.shape[:-1], P.shape[:-2], y.shape[:-1], H.shape[:-2], R.shape[:-2], np.shape(mask))
    flat = lambda a, core: np.ascontiguousarray(np.broadcast_to(a, lead + core)).reshape((-1,) + core)  # noqa: E731
    xf, Pf, yf = flat(x, (n,)), flat(P, (n, n)), flat(y, (m,))
    Hf, Rf, mf = flat(H, (m, n)), flat(R, (m, m)), flat(mask, ())
    x_out, P_out, ll, nis = _ekf_update_flat(xf, Pf, yf, Hf, Rf, mf)
    return x_out.reshape(lead + (n,)), P_out.reshape(lead + (n, n)), ll.reshape(lead), nis.reshape(lead)


@njit(cache=True)
def _ekf_update_flat(x, P, y, H, R, mask):  # pragma: no cover - compiled
    N, n = x.shape
    m = y.shape[1]
    x_out = x.copy()
    P_out = P.copy()
    loglik = np.zeros(N)
    nis = np.zeros(N)
    PHt = np.empty((n, m)); S = np.empty((m, m)); Lc = np.zeros((m, m)); Sinv = np.empty((m, m))
    col = np.empty(m); K = np.empty((n, m)); A = np.empty((n, n)); AP = np.empty((n, n))
    KR = np.empty((n, m))
    for q in range(N):
        if not mask[q]:
            continue
        for i in range(n):
            for k in range(m):
                acc = 0.0
                for j in range(n):
                    acc += P[q, i, j] * H[q, k, j]
                PHt[i, k] = acc
        for a in range(m):
            for b in range(m):
                acc = R[q, a, b]
                for j in range(n):
                    acc += H[q, a, j] * PHt[j, b]
                S[a, b] = acc
        # Cholesky S = L L' (S symmetric positive definite)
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
        # S^-1 from the factor: solve L L' X = I column by column
        for c in range(m):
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
        for i in range(n):
            for b in range(m):
                acc = 0.0
                for a in range(m):
                    acc += PHt[i, a] * Sinv[a, b]
                K[i, b] = acc
        for i in range(n):
            acc = x[q, i]
            for a in range(m):
                acc += K[i, a] * y[q, a]
            x_out[q, i] = acc
        # Joseph form: P = (I - K H) P (I - K H)' + K R K'
        for i in range(n):
            for j in range(n):
                acc = 1.0 if i == j else 0.0
                for a in range(m):
                    acc -= K[i, a] * H[q, a, j]
                A[i, j] = acc
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for c in range(n):
                    acc += A[i, c] * P[q, c, j]
                AP[i, j] = acc
        for i in range(n):
            for b in range(m):
                acc = 0.0
                for a in range(m):
                    acc += K[i, a] * R[q, a, b]
                KR[i, b] = acc
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for c in range(n):
                    acc += AP[i, c] * A[j, c]
                for a in range(m):
                    acc += KR[i, a] * K[j, a]
                P_out[q, i, j] = acc
        maha = 0.0
        for a in range(m):
            for b in range(m):
                maha += y[q, a] * Sinv[a, b] * y[q, b]
        nis[q] = maha
        loglik[q] = -0.5 * (maha + logdet + m * _LOG_2PI)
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
    az = math.atan2(r1, r0) + bias[4]
    az = (az + math.pi) % (2.0 * math.pi) - math.pi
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


@guvectorize(
    ["void(f8[:], f8[:], f8[:,:], f8[:], f8[:,:], f8[:], f8[:], f8[:,:])"],
    "(t),(c),(c,c),(g),(a,b)->(c),(c),(c,t)",
    nopython=True, cache=True,
)
def ground_point(en, origin_ecef, R0, grid, heights, X, lla, J):  # pragma: no cover - compiled
    """Terrain point of region-frame (e, n) and dX/d(e, n); see measurement.GroundFrame.ground.

    grid = [lat0_rad, lon0_rad, dlat_rad, dlon_rad, geoid_undulation_m]; heights (n_lat, n_lon)
    orthometric, row 0 south. Mirrors geodesy.ecef2lla (Bowring, one update), the bilinear
    interpolation of terrain.ElevationGrid (clamped at the edges) and geodesy.lla2ecef.
    """
    p0 = origin_ecef[0] + en[0] * R0[0, 0] + en[1] * R0[1, 0]
    p1 = origin_ecef[1] + en[0] * R0[0, 1] + en[1] * R0[1, 1]
    p2 = origin_ecef[2] + en[0] * R0[0, 2] + en[1] * R0[1, 2]
    # --- ecef2lla (Bowring 1976, one update; as geodesy.ecef2lla)
    p = math.sqrt(p0 * p0 + p1 * p1)
    za = abs(p2)
    cb = (1.0 - WGS84_F) * p
    sb = za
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
    if p2 < 0.0:
        sin_lat = -sin_lat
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
    d_lon -= 2.0 * math.pi * np.rint((d_lon - half_width) * (0.5 / math.pi))
    u = (lat - grid[0]) / grid[2]
    v = d_lon / grid[3]
    uc = min(max(u, 0.0), n_lat - 1.0)
    vc = min(max(v, 0.0), n_lon - 1.0)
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
    # --- lla2ecef
    sl = math.sin(lon)
    cl = math.cos(lon)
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
