"""Compiled device functions (numba) for one filter at a time, called by the fused steps of
``core.kernels.steps`` and ``core.kernels.coupled_steps``: the angle wrap, one range / azimuth /
range-rate prediction and its Jacobians (paper Eq. 6-7), the geodetic latitude and one terrain
point with dX/d(e, n), one road-table row at an arc length, and the two additions to a report's
noise (the bias share of bias_comp, the road-map error across the road).

Tests: against numerical derivatives, the NumPy geodesy and terrain modules and the road table
(tests/kernels/test_kernels.py, through the wrappers of ``core.kernels.steps``).
"""
from __future__ import annotations

import math

from numba import njit

from core.geometry.geodesy import WGS84_A_M, WGS84_B_M, WGS84_E2, WGS84_EP2, WGS84_F


@njit(cache=True, error_model="numpy", nogil=True)
def _wrap(a):  # pragma: no cover - compiled
    """Angle wrapped to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
def _ground_jacobian(dd, R_s, J, H):  # pragma: no cover - compiled
    """H[:, :2] = dd R_s J: a report's Jacobian (3, 2) w.r.t. the ground point (e, n), from
    dz/d(target ECEF) dd (3, 3), the sensor's ENU-to-ECEF rotation R_s (3, 3) and d(ECEF)/d(e, n)
    J (3, 2) (``_measure1``, ``_ground1``); shared by ``steps.static_predict`` and the coupled
    estimator's ``coupled_predict._static_measure``."""
    for r in range(3):
        for col in range(2):
            acc = 0.0
            for a in range(3):
                rj = R_s[a, 0] * J[0, col] + R_s[a, 1] * J[1, col] + R_s[a, 2] * J[2, col]
                acc += dd[r, a] * rj
            H[r, col] = acc
