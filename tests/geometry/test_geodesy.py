"""Tests for core.geometry.geodesy.

Where the expected numbers come from:
- WGS-84 defining constants and derived b, e^2: NIMA TR8350.2 (3rd ed.), Tables 3.1 and 3.3.
- (42 deg, -82 deg, 200 m) -> ECEF: the reference value in pymap3d's tests
  (geospace-code/pymap3d, src/pymap3d/tests/test_geodetic.py), quoted there to 1e-5 m.
- (30 deg, 60 deg, 1000 m) -> ECEF: hand computation from paper Eq. 1 with Python's
  ``decimal`` at 50 digits, using the exact values sin 30 = 1/2, cos 30 = sqrt(3)/2, ...
- Edge cases (a +- 1 on the axes, poles, antimeridian): closed forms on the ellipsoid axes,
  as in pymap3d's table of edge cases.
- Everything else: laws (round trips, inverses, orthonormality, the ellipsoid normal as the
  gradient of x^2/a^2 + y^2/a^2 + z^2/b^2) over several batch shapes.

Tolerances: positions 1e-6 m (1 micrometre) unless stated; angles 1e-12 rad (6 micrometres
on the ground); rotations 1e-15 (a few float64 ulps).
"""

from decimal import Decimal, getcontext

import numpy as np
import pytest

from core.geometry.geodesy import (
    WGS84_A_M,
    WGS84_B_M,
    WGS84_E2,
    WGS84_F,
    R_enu_ecef,
    ecef2enu,
    ecef2enuv,
    ecef2lla,
    enu2ecef,
    enu2ecefv,
    lla2ecef,
    meridian_radius_m,
    prime_vertical_radius_m,
)

A, B = WGS84_A_M, WGS84_B_M
ATOL_M = 1e-6  # 1 micrometre
ATOL_RAD = 1e-12  # 6.4 micrometres of arc on the Earth's surface
BATCH_SHAPES = [(), (5,), (4, 7)]


def assert_close(actual, expected, atol, rtol=0.0):
    actual = np.asarray(actual)
    assert not np.any(np.isnan(actual)), "result contains NaN"
    np.testing.assert_allclose(actual, expected, atol=atol, rtol=rtol)


def wrap_pi(x):
    """Angle difference into [-pi, pi)."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def random_lla(rng, shape, alt_low_m=-10e3, alt_high_m=40e6):
    lat = np.arcsin(rng.uniform(-1.0, 1.0, shape))  # uniform over the sphere
    lon = rng.uniform(-np.pi, np.pi, shape)
    alt = rng.uniform(alt_low_m, alt_high_m, shape)
    return np.stack([lat, lon, alt], axis=-1)


# ----------------------------------------------------------------------------- constants
def test_constants_match_tr8350():
    # NIMA TR8350.2 Table 3.1 / 3.3: b = 6356752.3142 m, e^2 = 6.69437999014e-3.
    assert WGS84_A_M == 6378137.0
    assert WGS84_F == 1.0 / 298.257223563
    assert WGS84_B_M == pytest.approx(6356752.3142, abs=1e-4)
    assert WGS84_E2 == pytest.approx(6.69437999014e-3, abs=1e-14)


def test_radii_of_curvature_closed_forms():
    # At the equator N = a and M = a (1 - e^2); at the poles N = M = a^2 / b.
    assert_close(prime_vertical_radius_m(0.0), A, atol=1e-9)
    assert_close(meridian_radius_m(0.0), A * (1 - WGS84_E2), atol=1e-9)
    for lat in (np.pi / 2, -np.pi / 2):
        assert_close(prime_vertical_radius_m(lat), A * A / B, atol=1e-8)
        assert_close(meridian_radius_m(lat), A * A / B, atol=1e-8)
    lat = np.linspace(-1.5, 1.5, 12).reshape(3, 4)
    assert prime_vertical_radius_m(lat).shape == (3, 4)
    assert meridian_radius_m(lat).shape == (3, 4)


# ------------------------------------------------------------------- reference values
def test_lla2ecef_axes():
    # (0, 0, 0) -> (a, 0, 0); (0, 90 deg, 0) -> (0, a, 0); poles -> (0, 0, +-b) at any lon.
    assert_close(lla2ecef([0.0, 0.0, 0.0]), [A, 0.0, 0.0], atol=ATOL_M)
    assert_close(lla2ecef([0.0, np.pi / 2, 0.0]), [0.0, A, 0.0], atol=ATOL_M)
    assert_close(lla2ecef([0.0, -np.pi / 2, -1.0]), [0.0, -A + 1, 0.0], atol=ATOL_M)
    for lon in (0.0, 0.3, np.pi, -2.0):
        assert_close(lla2ecef([np.pi / 2, lon, 0.0]), [0.0, 0.0, B], atol=ATOL_M)
        assert_close(lla2ecef([-np.pi / 2, lon, 0.0]), [0.0, 0.0, -B], atol=ATOL_M)
        assert_close(lla2ecef([np.pi / 2, lon, -1.0]), [0.0, 0.0, B - 1], atol=ATOL_M)


def test_lla2ecef_pymap3d_reference():
    # pymap3d tests: geodetic2ecef(42, -82, 200) = (660675.2518247, -4700948.68316, 4245737.66222),
    # given to 1e-5 m, hence the tolerance.
    xyz = lla2ecef([np.radians(42.0), np.radians(-82.0), 200.0])
    assert_close(xyz, [660675.2518247, -4700948.68316, 4245737.66222], atol=1e-5)
    lla = ecef2lla([660675.2518247, -4700948.68316, 4245737.66222])
    assert_close(lla[:2], np.radians([42.0, -82.0]), atol=1e-11)  # 1e-5 m input digits
    assert_close(lla[2], 200.0, atol=1e-5)


def _decimal_reference_30_60_1000():
    """ECEF of (30 deg, 60 deg, 1000 m) from Eq. 1 at 50 digits with exact trig values."""
    getcontext().prec = 50
    a = Decimal(6378137)
    f = Decimal(1) / Decimal("298.257223563")
    e2 = f * (2 - f)
    h = Decimal(1000)
    s3 = Decimal(3).sqrt()
    sin_lat, cos_lat = Decimal(1) / 2, s3 / 2  # 30 deg
    sin_lon, cos_lon = s3 / 2, Decimal(1) / 2  # 60 deg
    N = a / (1 - e2 * sin_lat * sin_lat).sqrt()
    x = (N + h) * cos_lat * cos_lon
    y = (N + h) * cos_lat * sin_lon
    z = ((1 - e2) * N + h) * sin_lat
    return np.array([float(x), float(y), float(z)])


def test_lla2ecef_decimal_hand_computation():
    expected = _decimal_reference_30_60_1000()
    xyz = lla2ecef([np.pi / 6, np.pi / 3, 1000.0])
    assert_close(xyz, expected, atol=ATOL_M)


def test_ecef2lla_decimal_hand_computation():
    # Inverse of the 50-digit reference: the float64 rounding of the input (< 1e-9 m) moves
    # the latitude by < 1e-16 rad, so 1e-14 rad is a tight bound on the method's error.
    lla = ecef2lla(_decimal_reference_30_60_1000())
    assert_close(lla[:2], [np.pi / 6, np.pi / 3], atol=1e-14)
    assert_close(lla[2], 1000.0, atol=ATOL_M)


# Edge cases on the axes: (ecef, lla [deg, deg, m]); from the ellipsoid's closed forms.
XYZ_LLA_EDGES = [
    ((A, 0, 0), (0, 0, 0)),
    ((A - 1, 0, 0), (0, 0, -1)),
    ((A + 1, 0, 0), (0, 0, 1)),
    ((0, A, 0), (0, 90, 0)),
    ((0, -A + 1, 0), (0, -90, -1)),
    ((0, 0, B), (90, 0, 0)),
    ((0, 0, B + 1), (90, 0, 1)),
    ((0, 0, B - 1), (90, 0, -1)),
    ((0, 0, -B), (-90, 0, 0)),
    ((0, 0, -B + 1), (-90, 0, -1)),
    ((0, 0, B + 40e6), (90, 0, 40e6)),
    ((0, 0, -B - 40e6), (-90, 0, 40e6)),
    ((0, 0, B - 10e3), (90, 0, -10e3)),
    ((-A + 1, 0, 0), (0, 180, -1)),
    ((-A + 1, -0.0, 0), (0, 180, -1)),  # atan2(-0, -x) = -pi must come out as +pi
    ((A + 40e6, 0, 0), (0, 0, 40e6)),
    ((A - 10e3, 0, 0), (0, 0, -10e3)),
    (((A - 1) / np.sqrt(2), (A - 1) / np.sqrt(2), 0), (0, 45, -1)),
]


@pytest.mark.parametrize("xyz, lla_deg", XYZ_LLA_EDGES)
def test_ecef2lla_edge_cases(xyz, lla_deg):
    lla = ecef2lla(np.array(xyz, dtype=float))
    assert_close(lla[0], np.radians(lla_deg[0]), atol=ATOL_RAD)
    assert_close(lla[1], np.radians(lla_deg[1]), atol=ATOL_RAD)
    assert_close(lla[2], lla_deg[2], atol=ATOL_M)


def test_ecef2lla_edge_cases_batched():
    # The same table as one (n, 3) batch: the vectorised path gives the same answers.
    xyz = np.array([e[0] for e in XYZ_LLA_EDGES], dtype=float)
    expected = np.array([e[1] for e in XYZ_LLA_EDGES], dtype=float)
    lla = ecef2lla(xyz)
    assert_close(lla[:, :2], np.radians(expected[:, :2]), atol=ATOL_RAD)
    assert_close(lla[:, 2], expected[:, 2], atol=ATOL_M)


def test_ecef2lla_finite_near_the_centre():
    # Inside the evolute (< ~43 km from the centre) the result is documented as arbitrary,
    # but it must be finite: no NaN from the hot loop.
    xyz = np.array([[0.0, 0.0, 0.0], [1e3, 0.0, 0.0], [0.0, 0.0, 1e3], [1e3, -2e3, 5e2]])
    lla = ecef2lla(xyz)
    assert np.all(np.isfinite(lla))
    assert np.all(np.abs(lla[:, 0]) <= np.pi / 2)


# ------------------------------------------------------------------------ round trips
LAT_EDGES = [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, -np.pi / 2 + 1e-9, 0.0, 1e-10, -1e-10, 0.7]
LON_EDGES = [0.0, np.pi, -np.pi, np.radians(179.9999), np.radians(-179.9999), 1.0, -2.5]
ALT_EDGES = [-10e3, -1.0, 0.0, 1.0, 9e3, 1e5, 2e7, 40e6]


def _edge_grid():
    lat, lon, alt = np.meshgrid(LAT_EDGES, LON_EDGES, ALT_EDGES, indexing="ij")
    return np.stack([lat, lon, alt], axis=-1)  # (8, 7, 8, 3)


def test_round_trip_lla_ecef_lla_edges():
    lla = _edge_grid()
    back = ecef2lla(lla2ecef(lla))
    assert back.shape == lla.shape
    assert_close(back[..., 0], lla[..., 0], atol=ATOL_RAD)
    # Longitude is undefined at the pole itself; compare it elsewhere, modulo 2 pi.
    off_pole = np.abs(lla[..., 0]) < np.pi / 2 - 1e-10
    assert_close(wrap_pi(back[..., 1] - lla[..., 1])[off_pole], 0.0, atol=ATOL_RAD)
    assert_close(back[..., 2], lla[..., 2], atol=ATOL_M)


def test_round_trip_ecef_lla_ecef_edges():
    ecef = lla2ecef(_edge_grid())
    back = lla2ecef(ecef2lla(ecef))
    # 1e-6 m absolute; at 40 000 km one float64 ulp is 7.5e-9 m, well inside.
    assert_close(back, ecef, atol=ATOL_M)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_round_trip_random(shape):
    rng = np.random.default_rng(20240613)
    lla = random_lla(rng, shape)
    ecef = lla2ecef(lla)
    assert ecef.shape == shape + (3,)
    back = ecef2lla(ecef)
    assert back.shape == shape + (3,)
    assert_close(back[..., 0], lla[..., 0], atol=ATOL_RAD)
    assert_close(wrap_pi(back[..., 1] - lla[..., 1]), 0.0, atol=ATOL_RAD)
    assert_close(back[..., 2], lla[..., 2], atol=ATOL_M)
    assert_close(lla2ecef(back), ecef, atol=ATOL_M)


def test_ecef2lla_accuracy_sweep():
    # The fixed-iteration claim in geodesy._BOWRING_ITERATIONS: 20 000 points with altitudes
    # log-uniform from 1 mm to 40 000 km, down to -10 km, and 2 000 of them within 0.06 deg
    # of a pole. Reference: the closed-form forward conversion (exact to float64 rounding).
    rng = np.random.default_rng(7)
    n = 20_000
    lat = np.arcsin(rng.uniform(-1, 1, n))
    lat[:2000] = np.sign(rng.uniform(-1, 1, 2000)) * (np.pi / 2 - rng.uniform(0, 1e-3, 2000))
    lon = rng.uniform(-np.pi, np.pi, n)
    alt = np.concatenate(
        [
            10.0 ** rng.uniform(-3, np.log10(40e6), n // 2),
            -(10.0 ** rng.uniform(-3, 4, n // 4)),
            rng.uniform(-10e3, 40e6, n - n // 2 - n // 4),
        ]
    )
    lla = np.stack([lat, lon, alt], axis=-1)
    ecef = lla2ecef(lla)
    back = ecef2lla(ecef)
    assert_close(back[:, 0], lat, atol=ATOL_RAD)
    assert_close(back[:, 2], alt, atol=ATOL_M)
    assert_close(lla2ecef(back), ecef, atol=ATOL_M)
    # Far inside the 1 mm requirement: measured 3e-8 m worst case (float64 rounding at 40 000 km).
    assert np.max(np.linalg.norm(lla2ecef(back) - ecef, axis=-1)) < 1e-6


def test_lon_range_and_wrap():
    # Longitudes come back in (-pi, pi], whatever the input longitude's turn.
    lon_in = np.array([3 * np.pi / 2, -3 * np.pi / 2, np.pi, -np.pi, 2 * np.pi + 0.1, -7.0])
    lla = np.stack([np.full(6, 0.4), lon_in, np.full(6, 100.0)], axis=-1)
    lon = ecef2lla(lla2ecef(lla))[:, 1]
    assert not np.any(np.isnan(lon))
    assert np.all((lon > -np.pi) & (lon <= np.pi))
    assert_close(wrap_pi(lon - lon_in), 0.0, atol=ATOL_RAD)
    rng = np.random.default_rng(3)
    lon_r = ecef2lla(lla2ecef(random_lla(rng, (1000,))))[:, 1]
    assert np.all((lon_r > -np.pi) & (lon_r <= np.pi))


def test_dtype_float32_in_float64_out():
    lla32 = np.array([0.5, -1.0, 300.0], dtype=np.float32)
    ecef = lla2ecef(lla32)
    assert ecef.dtype == np.float64
    assert ecef2lla(ecef.astype(np.float32)).dtype == np.float64
    # float32 inputs carry ~0.5 m of rounding in ECEF; the round trip stays within that.
    assert_close(lla2ecef(ecef2lla(ecef.astype(np.float32))), ecef, atol=1.0)


def test_lists_accepted():
    assert_close(lla2ecef([[0.0, 0.0, 0.0]]), [[A, 0.0, 0.0]], atol=ATOL_M)
    assert ecef2lla([[A, 0.0, 0.0], [0.0, 0.0, B]]).shape == (2, 3)


# -------------------------------------------------------------------- ENU rotation
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_R_enu_ecef_orthonormal_rows_E_N_U(shape):
    rng = np.random.default_rng(11)
    lla = random_lla(rng, shape, 0.0, 0.0)
    lat, lon = lla[..., 0], lla[..., 1]
    R = R_enu_ecef(lat, lon)
    assert R.shape == shape + (3, 3)
    identity = np.broadcast_to(np.eye(3), R.shape)
    assert_close(R @ np.swapaxes(R, -1, -2), identity, atol=1e-15)
    assert_close(np.linalg.det(R), 1.0, atol=1e-15)

    E, N, U = R[..., 0, :], R[..., 1, :], R[..., 2, :]
    # East is horizontal: no z component and perpendicular to Up.
    assert_close(E[..., 2], 0.0, atol=0.0)
    assert_close(np.sum(E * U, axis=-1), 0.0, atol=1e-15)
    # East points towards increasing longitude: d(ecef)/d(lon) is parallel to E.
    d_lon = np.stack([-np.sin(lon), np.cos(lon), np.zeros_like(lon)], axis=-1)
    assert_close(E, d_lon, atol=1e-15)
    # Up is the ellipsoid normal: the gradient of x^2/a^2 + y^2/a^2 + z^2/b^2 at the surface.
    xyz = lla2ecef(lla)
    grad = xyz / np.array([A * A, A * A, B * B])
    grad /= np.linalg.norm(grad, axis=-1, keepdims=True)
    assert_close(U, grad, atol=1e-15)
    # North completes the right-handed frame: N = U x E.
    assert_close(N, np.cross(U, E), atol=1e-15)
    # North has a positive z component (points to the north pole) away from the poles.
    assert np.all(N[..., 2] > 0.0)


def test_R_enu_ecef_at_origin_and_pole():
    # At (0, 0): E = +y, N = +z, U = +x.
    assert_close(R_enu_ecef(0.0, 0.0), [[0, 1, 0], [0, 0, 1], [1, 0, 0]], atol=1e-15)
    # At the north pole with lon = 0: E = +y, N = -x, U = +z.
    assert_close(R_enu_ecef(np.pi / 2, 0.0), [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_R_enu_ecef_broadcasts_lat_lon():
    R = R_enu_ecef(np.zeros((4, 1)), np.zeros((1, 6)))
    assert R.shape == (4, 6, 3, 3)


# ------------------------------------------------------------------- ENU points
def test_ecef2enu_hand_values_at_0_0():
    # At lla0 = (0, 0, 0) the origin is (a, 0, 0) and E, N, U = +y, +z, +x.
    enu = ecef2enu([A + 3.0, 1.0, 2.0], [0.0, 0.0, 0.0])
    assert_close(enu, [1.0, 2.0, 3.0], atol=ATOL_M)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_point_straight_above_origin(shape):
    # The ellipsoid normal through lla0 is the ENU Up axis: (lat0, lon0, alt0 + h) -> (0, 0, h).
    rng = np.random.default_rng(5)
    lla0 = random_lla(rng, shape, -1e3, 1e4)
    h = rng.uniform(0.0, 50e3, shape)
    above = lla0.copy()
    above[..., 2] += h
    enu = ecef2enu(lla2ecef(above), lla0)
    assert_close(enu[..., 0], 0.0, atol=ATOL_M)
    assert_close(enu[..., 1], 0.0, atol=ATOL_M)
    assert_close(enu[..., 2], h, atol=ATOL_M)
    assert_close(ecef2enu(lla2ecef(lla0), lla0), np.zeros(shape + (3,)), atol=ATOL_M)


def test_point_above_the_poles():
    for lat in (np.pi / 2, -np.pi / 2):
        lla0 = np.array([lat, 0.3, 10.0])
        enu = ecef2enu(lla2ecef([lat, 0.3, 1010.0]), lla0)
        assert_close(enu, [0.0, 0.0, 1000.0], atol=ATOL_M)


@pytest.mark.parametrize(
    "ecef_shape, lla0_shape",
    [((3,), (3,)), ((5, 3), (3,)), ((4, 7, 3), (3,)), ((4, 7, 3), (4, 1, 3)), ((4, 7, 3), (4, 7, 3))],
)
def test_ecef2enu_enu2ecef_inverse_broadcasting(ecef_shape, lla0_shape):
    rng = np.random.default_rng(17)
    lla0 = random_lla(rng, lla0_shape[:-1], -1e3, 1e4)
    # Points within a few hundred km of the origins, as the sensors and targets are.
    enu = rng.normal(0.0, 1e5, ecef_shape)
    ecef = enu2ecef(enu, lla0)
    out_shape = np.broadcast_shapes(ecef_shape, lla0_shape)
    assert ecef.shape == out_shape
    back = ecef2enu(ecef, lla0)
    assert back.shape == out_shape
    assert_close(back, np.broadcast_to(enu, out_shape), atol=ATOL_M)
    # And the other way round, from ECEF.
    ecef_pts = lla2ecef(random_lla(rng, ecef_shape[:-1], 0.0, 1e4))
    assert_close(enu2ecef(ecef2enu(ecef_pts, lla0), lla0), np.broadcast_to(ecef_pts, out_shape), atol=ATOL_M)


def test_ecef2enu_preserves_distances():
    # A rotation plus a translation: |enu_p - enu_q| = |ecef_p - ecef_q|.
    rng = np.random.default_rng(23)
    lla0 = np.array([0.62, -2.05, 700.0])
    p = lla2ecef(random_lla(rng, (50,), 0.0, 1e4))
    q = lla2ecef(random_lla(rng, (50,), 0.0, 1e4))
    d_enu = np.linalg.norm(ecef2enu(p, lla0) - ecef2enu(q, lla0), axis=-1)
    assert_close(d_enu, np.linalg.norm(p - q, axis=-1), atol=1e-6, rtol=1e-14)


# ------------------------------------------------------------------- ENU vectors
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_vector_rotations_inverse_and_match_R(shape):
    rng = np.random.default_rng(29)
    lla0 = random_lla(rng, shape, 0.0, 0.0)
    lat, lon = lla0[..., 0], lla0[..., 1]
    v = rng.normal(0.0, 100.0, shape + (3,))
    v_enu = ecef2enuv(v, lat, lon)
    assert v_enu.shape == shape + (3,)
    assert_close(enu2ecefv(v_enu, lat, lon), v, atol=1e-12)
    assert_close(ecef2enuv(enu2ecefv(v, lat, lon), lat, lon), v, atol=1e-12)
    # Component formulas agree with the matrix R_enu_ecef.
    R = R_enu_ecef(lat, lon)
    assert_close(v_enu, np.einsum("...ij,...j->...i", R, v), atol=1e-12)
    assert_close(enu2ecefv(v, lat, lon), np.einsum("...ji,...j->...i", R, v), atol=1e-12)


def test_vectors_are_differences_of_points():
    # ecef2enu(p) - ecef2enu(q) = ecef2enuv(p - q): the vector version is the linear part.
    rng = np.random.default_rng(31)
    lla0 = np.array([0.62, -2.05, 700.0])
    p = lla2ecef(random_lla(rng, (20,), 0.0, 1e4))
    q = lla2ecef(random_lla(rng, (20,), 0.0, 1e4))
    assert_close(
        ecef2enu(p, lla0) - ecef2enu(q, lla0), ecef2enuv(p - q, lla0[0], lla0[1]), atol=1e-6
    )


def test_vector_broadcasting_over_times():
    # One frame per target (R,) and vectors over (R, T): lat/lon need a trailing axis.
    rng = np.random.default_rng(37)
    lat = rng.uniform(-1, 1, (4, 1))
    lon = rng.uniform(-3, 3, (4, 1))
    v = rng.normal(size=(4, 9, 3))
    out = ecef2enuv(v, lat, lon)
    assert out.shape == (4, 9, 3)
    assert_close(enu2ecefv(out, lat, lon), v, atol=1e-12)
    assert_close(np.linalg.norm(out, axis=-1), np.linalg.norm(v, axis=-1), atol=1e-12)
