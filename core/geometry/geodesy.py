"""WGS-84 geodesy: geodetic <-> ECEF <-> local East-North-Up, vectorised over leading axes.

Every function is pure and broadcasts over leading axes (Monte-Carlo run, target, time):
a point is the last axis of length 3. Internal units are metres and radians.

Frames
------
``lla``
    Geodetic ``[lat_rad, lon_rad, alt_m]`` on the WGS-84 ellipsoid; ``alt_m`` is the height
    above the ellipsoid (not above the geoid / MSL).
``ecef``
    Earth-centred Earth-fixed Cartesian ``[x_m, y_m, z_m]``.
``enu``
    Local tangent plane East, North, Up at an origin ``lla0``; Up is the ellipsoid normal.

Outputs are float64 whatever the input dtype: float32 cannot hold an ECEF coordinate to
better than ~0.5 m.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "WGS84_A_M",
    "WGS84_F",
    "WGS84_E2",
    "WGS84_B_M",
    "WGS84_EP2",
    "prime_vertical_radius_m",
    "meridian_radius_m",
    "lla2ecef",
    "ecef2lla",
    "R_enu_ecef",
    "ecef2enu",
    "enu2ecef",
    "ecef2enuv",
    "enu2ecefv",
]

WGS84_A_M = 6378137.0
"""Semi-major axis a (m), WGS-84 (NIMA TR8350.2)."""
WGS84_F = 1.0 / 298.257223563
"""Flattening f, WGS-84."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared e^2 = f (2 - f)."""
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
"""Semi-minor axis b = a (1 - f) (m), 6356752.314245..."""
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
"""Second eccentricity squared e'^2 = e^2 / (1 - e^2) = (a^2 - b^2) / b^2."""

# Fixed number of Bowring updates in ecef2lla after the initial guess. Measured on 4e5 random
# points against the closed-form forward conversion (tests/geometry/test_geodesy.py repeats a smaller
# sweep): with 1 update the error is at float64 rounding (3e-16 rad, 2.4e-8 m at 40 000 km)
# for altitudes -10 km .. 40 000 km, and still 3e-13 rad at -5000 km; with 0 updates
# (Bowring's single formula) it is 3.5e-6 m near the surface and 0.27 m at 40 000 km.
_BOWRING_ITERATIONS = 1


def _as_float(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def prime_vertical_radius_m(lat_rad) -> np.ndarray:
    r"""Radius of curvature in the prime vertical.

    .. math:: N(\varphi) = \frac{a}{\sqrt{1 - e^2 \sin^2\varphi}}

    Parameters
    ----------
    lat_rad : array_like, shape (...)
        Geodetic latitude (rad).

    Returns
    -------
    N_m : ndarray, shape (...)
    """
    s = np.sin(_as_float(lat_rad))
    return WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * s * s)


def meridian_radius_m(lat_rad) -> np.ndarray:
    r"""Radius of curvature in the meridian.

    .. math:: M(\varphi) = \frac{a (1 - e^2)}{(1 - e^2 \sin^2\varphi)^{3/2}}

    Parameters
    ----------
    lat_rad : array_like, shape (...)
        Geodetic latitude (rad).

    Returns
    -------
    M_m : ndarray, shape (...)
    """
    s = np.sin(_as_float(lat_rad))
    w2 = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))


def lla2ecef(lla) -> np.ndarray:
    r"""Geodetic latitude, longitude, ellipsoid height to ECEF (paper Eq. 1).

    .. math::
        X &= (N + A) \cos\varphi \cos\lambda \\
        Y &= (N + A) \cos\varphi \sin\lambda \\
        Z &= \left((1 - f)^2 N + A\right) \sin\varphi

    with :math:`N` the prime-vertical radius and :math:`(1-f)^2 = 1 - e^2`.

    Parameters
    ----------
    lla : array_like, shape (..., 3)
        ``[lat_rad, lon_rad, alt_m]``, altitude above the WGS-84 ellipsoid.

    Returns
    -------
    ecef : ndarray, shape (..., 3)
        ``[x_m, y_m, z_m]``.
    """
    lla = _as_float(lla)
    lat, lon, alt = lla[..., 0], lla[..., 1], lla[..., 2]
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    N = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    r_xy = (N + alt) * cos_lat
    out = np.empty(lla.shape, dtype=np.float64)
    out[..., 0] = r_xy * np.cos(lon)
    out[..., 1] = r_xy * np.sin(lon)
    out[..., 2] = ((1.0 - WGS84_E2) * N + alt) * sin_lat
    return out


def ecef2lla(ecef) -> np.ndarray:
    r"""ECEF to geodetic latitude, longitude, ellipsoid height.

    Bowring's method (Bowring 1976, *Survey Review* 23(181)) with a fixed number
    (``_BOWRING_ITERATIONS``, 1) of updates of the reduced (parametric) latitude :math:`\beta`:

    .. math::
        \tan\beta_0 &= \frac{a z}{b p}, \qquad p = \sqrt{x^2 + y^2} \\
        \tan\varphi_k &= \frac{z + e'^2 b \sin^3\beta_k}{p - e^2 a \cos^3\beta_k} \\
        \tan\beta_{k+1} &= (1 - f) \tan\varphi_k

    carried as (cos, sin) pairs normalised by their norm rather than through ``tan``, so that
    the poles (``p = 0``) and the equator (``z = 0``) need no special case. The height is

    .. math:: h = p \cos\varphi + z \sin\varphi - a \sqrt{1 - e^2 \sin^2\varphi}

    which holds at every latitude (no division by :math:`\cos\varphi`).

    Accuracy: float64 rounding, i.e. better than 1e-7 m in position and 1e-15 rad in
    latitude, for altitudes from -10 km to 40 000 km at every latitude (the sweep in
    ``tests/geometry/test_geodesy.py`` asserts 1e-6 m and 1e-12 rad). The method is
    valid outside the evolute of the ellipsoid, i.e. for any point more than ~43 km from
    the Earth's centre; closer in the geodetic latitude is not unique, and the result is
    finite (no NaN) but arbitrary.

    Parameters
    ----------
    ecef : array_like, shape (..., 3)
        ``[x_m, y_m, z_m]``.

    Returns
    -------
    lla : ndarray, shape (..., 3)
        ``[lat_rad, lon_rad, alt_m]`` with lat in [-pi/2, pi/2], lon in (-pi, pi].
    """
    ecef = _as_float(ecef)
    x, y, z = ecef[..., 0], ecef[..., 1], ecef[..., 2]
    p = np.sqrt(x * x + y * y)
    z_abs = np.abs(z)  # solve in the northern hemisphere, restore the sign at the end

    # Initial reduced latitude: tan(beta0) = a z / (b p) = z / ((1 - f) p).
    num, den = _bowring_step(p, z_abs, (1.0 - WGS84_F) * p, z_abs)
    for _ in range(_BOWRING_ITERATIONS):
        # tan(beta) = (1 - f) tan(phi) = (1 - f) num / den
        num, den = _bowring_step(p, z_abs, den, (1.0 - WGS84_F) * num)

    # den >= _TINY > 0, so num / den is finite and arctan covers [0, pi/2] (cheaper than arctan2).
    lat_abs = np.arctan(num / den)
    inv_r = 1.0 / np.sqrt(np.maximum(num * num + den * den, _TINY))
    sin_lat = num * inv_r
    cos_lat = den * inv_r
    alt = p * cos_lat + z_abs * sin_lat - WGS84_A_M * np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)

    out = np.empty(ecef.shape, dtype=np.float64)
    out[..., 0] = np.copysign(lat_abs, z)
    lon = np.arctan2(y, x)
    # atan2 returns -pi for y = -0.0 or y = -1e-16 |x| (lla2ecef at lon = -pi), x < 0;
    # the documented range is (-pi, pi].
    out[..., 1] = np.where(lon == -np.pi, np.pi, lon)
    out[..., 2] = alt
    return out


_TINY = 1e-300  # keeps 0/0 out of the exact centre of the Earth


def _bowring_step(p, z_abs, c_beta, s_beta):
    """Bowring's update: reduced latitude (unnormalised cos, sin) -> tan(phi) = num / den."""
    inv_r = 1.0 / np.sqrt(np.maximum(c_beta * c_beta + s_beta * s_beta, _TINY))
    c_beta = c_beta * inv_r
    s_beta = s_beta * inv_r
    num = z_abs + (WGS84_EP2 * WGS84_B_M) * (s_beta * s_beta * s_beta)
    # den < 0 only inside the evolute (< ~43 km from the centre); clamp to stay finite there.
    den = np.maximum(p - (WGS84_E2 * WGS84_A_M) * (c_beta * c_beta * c_beta), _TINY)
    return num, den


def R_enu_ecef(lat_rad, lon_rad) -> np.ndarray:
    r"""Rotation from ECEF to the local East-North-Up frame at (lat, lon).

    The rows are the East, North and Up unit vectors expressed in ECEF:

    .. math::
        R = \begin{bmatrix}
            -\sin\lambda & \cos\lambda & 0 \\
            -\sin\varphi\cos\lambda & -\sin\varphi\sin\lambda & \cos\varphi \\
            \cos\varphi\cos\lambda & \cos\varphi\sin\lambda & \sin\varphi
        \end{bmatrix}

    so that ``enu = R_enu_ecef @ (ecef - ecef0)``, and ``R.T`` maps ENU back to ECEF.

    Parameters
    ----------
    lat_rad, lon_rad : array_like, shape (...)
        Geodetic latitude and longitude of the frame origin (rad); broadcast together.

    Returns
    -------
    R_enu_ecef : ndarray, shape (..., 3, 3)
    """
    lat, lon = np.broadcast_arrays(_as_float(lat_rad), _as_float(lon_rad))
    sp, cp = np.sin(lat), np.cos(lat)
    sl, cl = np.sin(lon), np.cos(lon)
    R = np.empty(lat.shape + (3, 3), dtype=np.float64)
    R[..., 0, 0] = -sl
    R[..., 0, 1] = cl
    R[..., 0, 2] = 0.0
    R[..., 1, 0] = -sp * cl
    R[..., 1, 1] = -sp * sl
    R[..., 1, 2] = cp
    R[..., 2, 0] = cp * cl
    R[..., 2, 1] = cp * sl
    R[..., 2, 2] = sp
    return R


def _rotate_ecef_to_enu(d, lat, lon) -> np.ndarray:
    """``R_enu_ecef(lat, lon) @ d`` by components, broadcasting d (..., 3) with lat/lon (...)."""
    sp, cp = np.sin(lat), np.cos(lat)
    sl, cl = np.sin(lon), np.cos(lon)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    t = cl * dx + sl * dy  # component along the local meridian plane's horizontal axis
    e = cl * dy - sl * dx
    n = cp * dz - sp * t
    u = cp * t + sp * dz
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1)


def _rotate_enu_to_ecef(v, lat, lon) -> np.ndarray:
    """``R_enu_ecef(lat, lon).T @ v`` by components."""
    sp, cp = np.sin(lat), np.cos(lat)
    sl, cl = np.sin(lon), np.cos(lon)
    e, n, u = v[..., 0], v[..., 1], v[..., 2]
    t = cp * u - sp * n
    dx = cl * t - sl * e
    dy = sl * t + cl * e
    dz = cp * n + sp * u
    return np.stack(np.broadcast_arrays(dx, dy, dz), axis=-1)


def ecef2enu(ecef, lla0) -> np.ndarray:
    """ECEF points to local ENU coordinates about the origin ``lla0``.

    Parameters
    ----------
    ecef : array_like, shape (..., 3)
        Points ``[x_m, y_m, z_m]``.
    lla0 : array_like, shape (..., 3)
        Frame origin ``[lat_rad, lon_rad, alt_m]``; broadcasts against ``ecef``.

    Returns
    -------
    enu : ndarray, shape (..., 3)
        ``[east_m, north_m, up_m]``.
    """
    ecef = _as_float(ecef)
    lla0 = _as_float(lla0)
    d = ecef - lla2ecef(lla0)
    return _rotate_ecef_to_enu(d, lla0[..., 0], lla0[..., 1])


def enu2ecef(enu, lla0) -> np.ndarray:
    """Local ENU coordinates about ``lla0`` to ECEF points (inverse of :func:`ecef2enu`).

    Parameters
    ----------
    enu : array_like, shape (..., 3)
        ``[east_m, north_m, up_m]``.
    lla0 : array_like, shape (..., 3)
        Frame origin ``[lat_rad, lon_rad, alt_m]``; broadcasts against ``enu``.

    Returns
    -------
    ecef : ndarray, shape (..., 3)
    """
    enu = _as_float(enu)
    lla0 = _as_float(lla0)
    return _rotate_enu_to_ecef(enu, lla0[..., 0], lla0[..., 1]) + lla2ecef(lla0)


def ecef2enuv(v_ecef, lat_rad, lon_rad) -> np.ndarray:
    """Rotate ECEF vectors (velocities, offsets) into ENU at (lat, lon); no translation.

    Parameters
    ----------
    v_ecef : array_like, shape (..., 3)
    lat_rad, lon_rad : array_like, shape (...)
        Geodetic latitude and longitude of the frame (rad); broadcast against ``v_ecef[..., 0]``.

    Returns
    -------
    v_enu : ndarray, shape (..., 3)
    """
    return _rotate_ecef_to_enu(_as_float(v_ecef), _as_float(lat_rad), _as_float(lon_rad))


def enu2ecefv(v_enu, lat_rad, lon_rad) -> np.ndarray:
    """Rotate ENU vectors at (lat, lon) into ECEF (inverse of :func:`ecef2enuv`).

    Parameters
    ----------
    v_enu : array_like, shape (..., 3)
    lat_rad, lon_rad : array_like, shape (...)
        Geodetic latitude and longitude of the frame (rad).

    Returns
    -------
    v_ecef : ndarray, shape (..., 3)
    """
    return _rotate_enu_to_ecef(_as_float(v_enu), _as_float(lat_rad), _as_float(lon_rad))
