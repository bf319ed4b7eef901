"""Tests for core.models.measurement (GMTI measurement model, paper Sec. 2, Eq. 4-7).

Where the expected numbers come from:
- measure: closed forms in the sensor ENU frame (range |rel| + r_b, azimuth counter-clockwise
  from east + theta_b, range-rate of a target at rest / moving along the line of sight), the
  time derivative of the range by central differences in time, and central finite
  differences for every Jacobian (position perturbed in the sensor ENU frame,
  X_t + R_s' delta).
- GroundFrame.ground (compiled): the NumPy composition of core.geometry.geodesy and core.geometry.terrain
  (p = X0 + e E0 + n N0, lla = ecef2lla(p), h = terrain height, X = lla2ecef(lat, lon, h)),
  and central finite differences of that composition for J.
- ground_from_measurement: measure a known ground point with a known bias, invert it with
  the same bias.
- target_jacobian: central finite differences of the full map (e, n, ve, vn) -> z through
  GroundFrame.ground and measure, with V = J(e, n) (ve, vn).

Geometry: region centre 35.6 N, 117.6 W (the paper_eds1 scenario), seeded synthetic terrain
(100 m relief on 700 m, 3" posts, rng = default_rng(3)); sensors 90-110 km away at 8-12 km
altitude, targets within 8 km of the centre.
"""

import functools

import numpy as np
import pytest

from checks import assert_close, wrap
from core.geometry import geodesy
from core.geometry.ground_frame import GroundFrame
from core.geometry.terrain import synthetic_terrain
from core.models import measurement

BATCH_SHAPES = [(), (3,), (2, 5)]
LAT0, LON0 = np.radians(35.6), np.radians(-117.6)
R_EARTH_M = 6.371e6


def make_frame(relief_m=100.0):
    ter = synthetic_terrain(LAT0, LON0, 18e3, relief_m, 700.0, 12, rng=np.random.default_rng(3),
                            geoid_undulation_m=-32.0)
    return GroundFrame(np.array([LAT0, LON0, 0.0]), ter)


FRAME = make_frame()
FLAT_FRAME = make_frame(relief_m=0.0)


def cell_fraction(frame, lla):
    """Fractional position of each point in its terrain cell, (u_frac, v_frac)."""
    t = frame.terrain
    u = (lla[..., 0] - t.lat0_rad) / t.dlat_rad
    v = (lla[..., 1] - t.lon0_rad) / t.dlon_rad
    return u - np.floor(u), v - np.floor(v)


def random_inside_cells(rng, frame, shape, margin=0.02, half_m=8e3):
    """Region-frame points whose ground point is at least `margin` of a cell from its edges,
    so that finite differences of a few mm stay inside one bilinear cell (J is smooth there)."""
    n = int(np.prod(shape, dtype=int))
    out = np.empty((0, 2))
    while out.shape[0] < n:
        en = rng.uniform(-half_m, half_m, (4 * n + 8, 2))
        fu, fv = cell_fraction(frame, frame.ground(en)[1])
        ok = (np.minimum(fu, 1 - fu) > margin) & (np.minimum(fv, 1 - fv) > margin)
        out = np.concatenate([out, en[ok]])
    return out[:n].reshape(shape + (2,))


def random_sensor(rng, shape):
    """Reported sensor position X_s (ECEF), its R_enu_ecef and velocity, ~100 km out."""
    bearing = rng.uniform(0.0, 2 * np.pi, shape)
    dist = rng.uniform(90e3, 110e3, shape)
    enu = np.stack([dist * np.sin(bearing), dist * np.cos(bearing), np.zeros(shape)], -1)
    lla = geodesy.ecef2lla(geodesy.enu2ecef(enu, FRAME.origin_lla))
    lla[..., 2] = rng.uniform(8e3, 12e3, shape)
    X_s = geodesy.lla2ecef(lla)
    R_s = geodesy.R_enu_ecef(lla[..., 0], lla[..., 1])
    v_enu = np.stack([200.0 * np.cos(bearing), -200.0 * np.sin(bearing), np.zeros(shape)], -1)
    V_s = geodesy.enu2ecefv(v_enu, lla[..., 0], lla[..., 1])
    return X_s, R_s, V_s


def random_bias(rng, shape):
    return np.concatenate([rng.normal(0.0, 2.5, shape + (3,)), rng.normal(0.0, 6.0, shape + (1,)),
                           rng.normal(0.0, 2e-3, shape + (1,))], -1)


def random_geometry(rng, shape):
    en = rng.uniform(-8e3, 8e3, shape + (2,))
    X_t, lla_t = FRAME.ground(en)
    v_enu = np.concatenate([rng.normal(0.0, 15.0, shape + (2,)), np.zeros(shape + (1,))], -1)
    V_t = geodesy.enu2ecefv(v_enu, lla_t[..., 0], lla_t[..., 1])
    X_s, R_s, V_s = random_sensor(rng, shape)
    return X_t, V_t, X_s, R_s, V_s, random_bias(rng, shape)


def rot_t(R, d):
    """R' d over leading axes (sensor ENU vector -> ECEF)."""
    return np.einsum("...ji,...j->...i", R, d)


def central_diff(f, args, which, deltas):
    """Columns of df/dargs[which] along each delta (..., k) -> (..., m, n_deltas)."""
    cols = []
    for d in deltas:
        ap = list(args)
        am = list(args)
        ap[which] = args[which] + d
        am[which] = args[which] - d
        diff = f(*ap) - f(*am)
        diff[..., 1] = wrap(diff[..., 1])
        cols.append(diff)
    return np.stack(cols, -1)


# --------------------------------------------------------------------------- measure
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_measure_jacobians_against_finite_differences(shape):
    """dz_dd, dz_dv, dz_db against central differences.

    Steps: 1 m in position / platform bias / range bias, 1 m/s in velocity, 1e-6 rad in
    azimuth bias. Truncation error is h^2 f'''/6 ~ 1e-10 relative at 100 km; rounding of ECEF
    coordinates (~1e-9 m) over 2 h is ~5e-10 relative. Tolerance: 1e-6 of each row's largest
    entry (rows differ in units: m/m, rad/m, (m/s)/m)."""
    rng = np.random.default_rng(len(shape) + 10)
    X_t, V_t, X_s, R_s, V_s, bias = random_geometry(rng, shape)
    z, dz_dd, dz_dv, dz_db = measurement.measure(X_t, V_t, X_s, R_s, V_s, bias, jacobian=True)
    assert z.shape == shape + (3,) and dz_db.shape == shape + (3, 5)

    def f_pos(d):
        return measurement.measure(X_t + rot_t(R_s, d), V_t, X_s, R_s, V_s, bias)

    def f_vel(d):
        return measurement.measure(X_t, V_t + rot_t(R_s, d), X_s, R_s, V_s, bias)

    def f_bias(b):
        return measurement.measure(X_t, V_t, X_s, R_s, V_s, b)

    zero3 = np.zeros(shape + (3,))
    e3 = [np.broadcast_to(np.eye(3)[i], shape + (3,)) for i in range(3)]
    num_dd = central_diff(f_pos, [zero3], 0, e3) / 2.0
    num_dv = central_diff(f_vel, [zero3], 0, e3) / 2.0
    hb = np.array([1.0, 1.0, 1.0, 1.0, 1e-6])
    eb = [np.broadcast_to(np.eye(5)[j] * hb[j], shape + (5,)) for j in range(5)]
    num_db = central_diff(f_bias, [bias], 0, eb) / (2.0 * hb)

    for got, num in [(dz_dd, num_dd), (dz_dv, num_dv), (dz_db, num_db)]:
        scale = np.abs(num).max(axis=-1, keepdims=True) + 1e-300
        assert not np.any(np.isnan(got))
        assert np.all(np.abs(got - num) <= 1e-6 * scale), np.max(np.abs(got - num) / scale)
    # range and azimuth do not depend on the target velocity at all
    assert np.all(dz_dv[..., :2, :] == 0.0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_measure_closed_form_in_sensor_enu(shape):
    """z = (|rel| + r_b, atan2(rel_n, rel_e) + theta_b, rel . w / |rel|) with
    rel = R_s (X_t - X_s) - (x_b, y_b, z_b) and w = R_s (V_t - V_s) (paper Eq. 6-7).
    Direct NumPy evaluation; 1e-9 m, 1e-12 rad, 1e-10 m/s."""
    rng = np.random.default_rng(4)
    X_t, V_t, X_s, R_s, V_s, bias = random_geometry(rng, shape)
    z = measurement.measure(X_t, V_t, X_s, R_s, V_s, bias)
    rel = np.einsum("...ij,...j->...i", R_s, X_t - X_s) - bias[..., :3]
    w = np.einsum("...ij,...j->...i", R_s, V_t - V_s)
    rng_ = np.linalg.norm(rel, axis=-1)
    assert_close(z[..., 0], rng_ + bias[..., 3], atol=1e-9)
    assert_close(wrap(z[..., 1] - np.arctan2(rel[..., 1], rel[..., 0]) - bias[..., 4]), 0.0, atol=1e-12)
    assert_close(z[..., 2], (rel * w).sum(-1) / rng_, atol=1e-10)
    assert np.all((z[..., 1] >= -np.pi) & (z[..., 1] < np.pi))


def test_azimuth_convention_counter_clockwise_from_east():
    """Due east -> 0, north -> pi/2, south -> -pi/2, west -> -pi (wrapped to [-pi, pi));
    range = |rel| + r_b and azimuth + theta_b with rel = d - (x_b, y_b, z_b)."""
    X_s, R_s, V_s = random_sensor(np.random.default_rng(0), ())
    for d_enu, az in [([60e3, 0.0, -10e3], 0.0), ([0.0, 60e3, -10e3], np.pi / 2),
                      ([0.0, -60e3, -10e3], -np.pi / 2), ([-60e3, 0.0, -10e3], -np.pi),
                      ([40e3, 40e3, -9e3], np.pi / 4)]:
        d = np.array(d_enu)
        X_t = X_s + R_s.T @ d
        z = measurement.measure(X_t, np.zeros(3), X_s, R_s, np.zeros(3), np.zeros(5))
        assert not np.any(np.isnan(z))
        assert abs(wrap(z[1] - az)) <= 1e-9  # rounding of the ECEF round trip: ~1e-14 rad
        assert abs(z[0] - np.linalg.norm(d)) <= 1e-8
        # with a bias: the platform offset moves the origin, r_b and theta_b add
        b = np.array([3.0, -4.0, 12.0, 7.5, 1.5e-3])
        zb = measurement.measure(X_t, np.zeros(3), X_s, R_s, np.zeros(3), b)
        rel = d - b[:3]
        assert abs(zb[0] - (np.linalg.norm(rel) + b[3])) <= 1e-8
        assert abs(wrap(zb[1] - (np.arctan2(rel[1], rel[0]) + b[4]))) <= 1e-9
        assert -np.pi <= zb[1] < np.pi  # west + theta_b > 0 crosses pi: wrapped to -pi + ...


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_range_rate_zero_at_rest_and_closing_speed_along_los(shape):
    """Target and sensor at rest (or with the same velocity) -> 0; target moving toward the
    sensor along the line of sight at c -> -c (range decreases at the closing speed c);
    sensor flying toward the target at c -> -c. Tolerance 1e-9 m/s."""
    rng = np.random.default_rng(6)
    X_t, V_t, X_s, R_s, V_s, bias = random_geometry(rng, shape)
    zero = np.zeros(shape + (3,))
    z = measurement.measure(X_t, zero, X_s, R_s, zero, bias)
    assert_close(z[..., 2], 0.0, atol=1e-12)
    z = measurement.measure(X_t, V_s, X_s, R_s, V_s, bias)
    assert_close(z[..., 2], 0.0, atol=1e-9)
    rel = np.einsum("...ij,...j->...i", R_s, X_t - X_s) - bias[..., :3]
    los_ecef = rot_t(R_s, rel / np.linalg.norm(rel, axis=-1, keepdims=True))  # sensor -> target
    c = rng.uniform(5.0, 300.0, shape)
    z = measurement.measure(X_t, -c[..., None] * los_ecef, X_s, R_s, zero, bias)
    assert_close(z[..., 2], -c, atol=1e-9)
    z = measurement.measure(X_t, zero, X_s, R_s, c[..., None] * los_ecef, bias)
    assert_close(z[..., 2], -c, atol=1e-9)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_range_rate_is_time_derivative_of_range(shape):
    """rdot = d/dt range(X_t + V_t t, X_s + V_s t) (frame and bias held), by central
    differences in time with dt = 0.1 s: truncation dt^2 |r'''| / 6 ~ 1e-6 m/s for
    300 m/s at 100 km, rounding 1e-9 m / 0.2 s. Tolerance 1e-5 m/s."""
    rng = np.random.default_rng(8)
    X_t, V_t, X_s, R_s, V_s, bias = random_geometry(rng, shape)
    z = measurement.measure(X_t, V_t, X_s, R_s, V_s, bias)
    dt = 0.1
    zp = measurement.measure(X_t + V_t * dt, V_t, X_s + V_s * dt, R_s, V_s, bias)
    zm = measurement.measure(X_t - V_t * dt, V_t, X_s - V_s * dt, R_s, V_s, bias)
    assert_close(z[..., 2], (zp[..., 0] - zm[..., 0]) / (2 * dt), atol=1e-5)


# --------------------------------------------------------------------------- GroundFrame
def reference_ground(frame, en):
    """NumPy composition of core.geometry.geodesy and core.geometry.terrain."""
    R0 = geodesy.R_enu_ecef(frame.origin_lla[0], frame.origin_lla[1])
    p = geodesy.lla2ecef(frame.origin_lla) + en[..., 0:1] * R0[0] + en[..., 1:2] * R0[1]
    lla = geodesy.ecef2lla(p)
    h = frame.terrain.height_ellipsoid_m(lla[..., 0], lla[..., 1])
    lla_g = np.stack([lla[..., 0], lla[..., 1], h], -1)
    return geodesy.lla2ecef(lla_g), lla_g


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_ground_against_numpy_composition(shape):
    """Compiled ground point = NumPy geodesy + terrain composition: X to 1e-6 m, lat/lon to
    1e-13 rad (0.6 um), height to 1e-6 m. Points over the whole grid and beyond it
    (clamped heights)."""
    rng = np.random.default_rng(12)
    en = rng.uniform(-11e3, 11e3, shape + (2,))  # grid is 18 km: some points are clamped
    for frame in (FRAME, FLAT_FRAME):
        X, lla, J = frame.ground(en, jacobian=True)
        X_ref, lla_ref = reference_ground(frame, en)
        assert X.shape == shape + (3,) and J.shape == shape + (3, 2)
        assert_close(X, X_ref, atol=1e-6)
        assert_close(lla[..., :2], lla_ref[..., :2], atol=1e-13)
        assert_close(lla[..., 2], lla_ref[..., 2], atol=1e-6)
        X2, lla2 = frame.ground(en)
        np.testing.assert_array_equal(X2, X)
        assert_close(frame.ground_lla(en), lla, atol=0.0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_ground_jacobian_against_finite_differences(shape):
    """J = dX/d(e, n) against central differences of the NumPy reference composition, step
    5 mm, points >= 2 % of a cell (~1.5 m) from cell edges so the steps stay inside one
    bilinear cell. Rounding: 1e-9 m ECEF rounding / 1 cm ~ 1e-7; truncation negligible (the
    map is smooth inside a cell). Tolerance 1e-6 relative to max |J| (~1). Points up to
    11 km out, beyond the 9 km half-width of the grid: there the height is clamped and its
    derivative across the edge is 0, which the finite differences see too."""
    rng = np.random.default_rng(13)
    for frame in (FRAME, FLAT_FRAME):
        en = random_inside_cells(rng, frame, shape, half_m=11e3)
        _, _, J = frame.ground(en, jacobian=True)
        h = 5e-3
        num = np.stack([(reference_ground(frame, en + h * np.eye(2)[k])[0]
                         - reference_ground(frame, en - h * np.eye(2)[k])[0]) / (2 * h)
                        for k in range(2)], -1)
        assert not np.any(np.isnan(J))
        scale = np.abs(num).max()
        assert np.all(np.abs(J - num) <= 1e-6 * scale), np.max(np.abs(J - num)) / scale


# --------------------------------------------------------------------------- inversion
def _measure_ground_points(rng, en):
    shape = en.shape[:-1]
    X_t, _ = FRAME.ground(en)
    X_s, R_s, V_s = random_sensor(rng, shape)
    bias = random_bias(rng, shape)
    z = measurement.measure(X_t, np.zeros(shape + (3,)), X_s, R_s, V_s, bias)
    return z, bias, X_s, R_s


def test_ground_from_measurement_at_region_centre():
    """At the region centre (where the tangent plane and the ground share the vertical) the
    inversion recovers the point to < 1 cm for any bias and sensor (shapes (), (3,), (2,5))."""
    for shape in BATCH_SHAPES:
        rng = np.random.default_rng(20 + len(shape))
        en = np.zeros(shape + (2,))
        z, bias, X_s, R_s = _measure_ground_points(rng, en)
        en_hat = measurement.ground_from_measurement(z, bias, X_s, R_s, FRAME)
        assert_close(en_hat, en, atol=1e-2)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_ground_from_measurement_inverts_measure(shape):
    """Ground point -> z with a known bias -> inverted with the same bias: en back to < 1 cm.
    (The slant/height fixed point converges to < 1e-5 m in the 4 iterations at 100 km.)"""
    rng = np.random.default_rng(30 + len(shape))
    en = rng.uniform(-8e3, 8e3, shape + (2,))
    z, bias, X_s, R_s = _measure_ground_points(rng, en)
    en_hat = measurement.ground_from_measurement(z, bias, X_s, R_s, FRAME)
    assert_close(en_hat, en, atol=1e-2)


def _ground_from_measurement_numpy(z, bias, X_s, R_s, frame, iterations=4):
    """The inversion as the NumPy composition of the frame's functions (the reference for the
    compiled kernel): GroundFrame.horizontal (geodesy.ecef2lla / lla2ecef / R_enu_ecef) and
    GroundFrame.ground, in the fixed-point iteration on the height."""
    rho = z[..., 0] - bias[..., 3]
    th = z[..., 1] - bias[..., 4]
    dz = np.zeros_like(rho)
    for _ in range(iterations):
        rh = np.sqrt(np.maximum(rho**2 - dz**2, 0.0))
        d = np.stack([rh * np.cos(th), rh * np.sin(th), dz], axis=-1) + bias[..., :3]
        X = X_s + np.einsum("...ji,...j->...i", R_s, d)
        en = frame.horizontal(X)
        Xg, _ = frame.ground(en)
        dz = np.einsum("...ij,...j->...i", R_s, Xg - X_s)[..., 2] - bias[..., 2]
    return en


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("iterations", [1, 4, 8])
def test_compiled_ground_from_measurement_equals_the_numpy_iteration(shape, iterations):
    """The compiled inversion follows the NumPy composition step by step: the same point to
    1e-6 m (float64 rounding of ~1e5 m coordinates is ~1e-11 m), with one sensor for all
    reports broadcast as the tracker calls it, and per report."""
    rng = np.random.default_rng(40 + len(shape))
    en = rng.uniform(-8e3, 8e3, shape + (2,))
    z, bias, X_s, R_s = _measure_ground_points(rng, en)
    got = measurement.ground_from_measurement(z, bias, X_s, R_s, FRAME, iterations=iterations)
    ref = _ground_from_measurement_numpy(z, bias, X_s, R_s, FRAME, iterations=iterations)
    assert got.shape == shape + (2,)
    assert_close(got, ref, atol=1e-6)
    if shape:
        X1, R1 = X_s.reshape(-1, 3)[0], R_s.reshape(-1, 3, 3)[0]
        got1 = measurement.ground_from_measurement(z, bias, X1, R1, FRAME, iterations=iterations)
        assert_close(got1, _ground_from_measurement_numpy(z, bias, X1, R1, FRAME, iterations=iterations), atol=1e-6)


# --------------------------------------------------------------------------- chain rule
def _full_map(frame, x, X_s, R_s, V_s, bias):
    """(e, n, ve, vn) -> z through the terrain: X = ground(e, n), V = J(e, n) (ve, vn)."""
    X, _, J = frame.ground(x[..., :2], jacobian=True)
    V = np.einsum("...ij,...j->...i", J, x[..., 2:])
    return measurement.measure(X, V, X_s, R_s, V_s, bias)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_target_jacobian_against_finite_differences(shape):
    """H = dz/d(e, n, ve, vn) against central differences of the full map (steps 1 cm and
    1 cm/s, points inside terrain cells).

    * range and azimuth rows, and the range-rate velocity columns: exact chain rule,
      1e-6 relative to the row's largest entry in those columns (FD error ~1e-7).
    * range-rate position columns: target_jacobian leaves out u' R_s (dJ/de_k) v. Its
      geometric part (J's columns turn with the Earth's curvature) is at most |v| / R_earth;
      on terrain J also changes with the mixed curvature h_en of the bilinear heights, which
      adds at most |u_up| |h_en|max |v|. Tolerance: |v| (1/R_earth + |u_up| |h_en|max) plus
      1e-6 of the row. On flat terrain the second term is 0 and the tolerance is the
      |v| / R_earth the docstring states.
    * and with the left-out term added back (dJ/de_k by central differences of J, which is
      smooth inside a cell), the range-rate position columns match to 1e-6 of the row too.
    """
    rng = np.random.default_rng(40 + len(shape))
    for frame in (FRAME, FLAT_FRAME):
        en = random_inside_cells(rng, frame, shape)
        v = rng.normal(0.0, 15.0, shape + (2,))
        x = np.concatenate([en, v], -1)
        X_s, R_s, V_s = random_sensor(rng, shape)
        bias = random_bias(rng, shape)
        X, _, J = frame.ground(en, jacobian=True)
        V = np.einsum("...ij,...j->...i", J, v)
        z, dz_dd, dz_dv, _ = measurement.measure(X, V, X_s, R_s, V_s, bias, jacobian=True)
        H = measurement.target_jacobian(dz_dd, dz_dv, R_s, J)
        assert H.shape == shape + (3, 4)
        assert not np.any(np.isnan(H))

        steps = np.array([1e-2, 1e-2, 1e-2, 1e-2])
        num = central_diff(functools.partial(_full_map, frame, X_s=X_s, R_s=R_s, V_s=V_s, bias=bias), [x], 0,
                           [np.broadcast_to(np.eye(4)[k] * steps[k], x.shape) for k in range(4)]) / (2 * steps)
        err = np.abs(H - num)
        pos_scale = np.abs(num[..., :, :2]).max(-1)  # (..., 3)
        vel_scale = np.abs(num[..., 2, 2:]).max(-1)
        assert np.all(err[..., :2, :2] <= 1e-6 * pos_scale[..., :2, None])
        assert np.all(err[..., :2, 2:] == 0.0)  # no velocity dependence at all
        assert np.all(err[..., 2, 2:] <= 1e-6 * vel_scale[..., None])

        # left-out term, bounded
        ter = frame.terrain
        Hm = ter.heights_m
        dx = ter.dlon_rad * geodesy.prime_vertical_radius_m(LAT0) * np.cos(LAT0)
        dy = ter.dlat_rad * geodesy.meridian_radius_m(LAT0)
        h_en_max = np.abs(Hm[1:, 1:] - Hm[1:, :-1] - Hm[:-1, 1:] + Hm[:-1, :-1]).max() / (dx * dy)
        u_up = np.abs(dz_dv[..., 2, 2])  # line-of-sight up component in sensor ENU
        speed = np.linalg.norm(v, axis=-1)
        bound = speed * (1.0 / R_EARTH_M + u_up * h_en_max) + 1e-6 * pos_scale[..., 2]
        assert np.all(err[..., 2, :2] <= bound[..., None]), np.max(err[..., 2, :2] / bound[..., None])

        # the exact chain rule, with d(J v)/d(e, n) by central differences of J (step 1 cm)
        dJv = np.stack([np.einsum("...ij,...j->...i",
                                  (frame.ground(en + 1e-2 * np.eye(2)[k], jacobian=True)[2]
                                   - frame.ground(en - 1e-2 * np.eye(2)[k], jacobian=True)[2]) / 2e-2, v)
                        for k in range(2)], -1)  # (..., 3, 2) ECEF
        extra = np.einsum("...i,...ij,...jk->...k", dz_dv[..., 2, :], R_s, dJv)
        full = H[..., 2, :2] + extra
        assert np.all(np.abs(full - num[..., 2, :2]) <= 1e-6 * pos_scale[..., 2, None])
