"""Tests for core.geometry.targets (road paths, ground truth) and core.geometry.roads (tabulated roads).

Where the expected numbers come from:
- build_road_path / RoadPath.sample: closed forms of the geometry (a straight leg moves at
  v (sin h, cos h) for a heading h clockwise from north; a bend of turn_rad on radius r is a
  circular arc of length r |turn_rad| whose chord is 2 r sin(|turn|/2) in the direction
  h + turn/2, after which the heading is h + turn_rad), of the speed profile (ramp at
  +-accel starting where the previous leg's straight part ends), and the time derivative of
  the sampled position by central differences (it must equal the sampled velocity).
- tabulate_roads / RoadTable: GroundFrame.ground of the exact path geometry, central
  differences of that map in s, and the interpolation-error bounds below.

Interpolation-error bounds (ds the table spacing, r the bend radius):
- X: the chord error of a circular arc, ds^2 / (8 r) (1 cm at ds = 2 m, r = 50 m), times the
  scale of the ground map (N + h) / (N + h0) <= 1 + 2e-4; on terrain, plus the bilinear
  heights' kinks at cell edges, at most ds |slope jump| / 4 per edge crossed (2 edges at
  most in 2 m), and their in-cell curvature, |h_en|max ds^2 / 8.
- dX: where the curvature jumps (straight -> arc) the unit tangent has a kink of rate 1/r,
  so its linear interpolation is off by at most ds / (4 r); on terrain, plus the slope
  jumps at cell edges (<= 2 |slope jump|) and the in-cell change |h_en|max ds.
- project: the nearest sample to a point on the road is within ds / 2 of it along the road.
"""

import numpy as np
import pytest

from checks import assert_close, wrap
from core import api
from core.geometry import geodesy
from core.geometry.ground_frame import GroundFrame
from core.geometry.roads import tabulate_roads
from core.geometry.targets import build_road_path
from core.geometry.terrain import synthetic_terrain

BATCH_SHAPES = [(), (3,), (2, 5)]
LAT0, LON0 = np.radians(35.6), np.radians(-117.6)
DS_M = 2.0


def heading_of(vel):
    """Heading clockwise from north of region-frame velocities (..., 2)."""
    return np.arctan2(vel[..., 0], vel[..., 1])


def make_frame(relief_m):
    ter = synthetic_terrain(LAT0, LON0, 18e3, relief_m, 700.0, 12, rng=np.random.default_rng(3),
                            geoid_undulation_m=-32.0)
    return GroundFrame(np.array([LAT0, LON0, 0.0]), ter)


FRAMES = {"hilly": make_frame(100.0), "flat": make_frame(0.0)}

# two roads inside the 18 km terrain square: (start, heading, legs, radius, accel)
ROADS = [
    ((-3000.0, -2000.0), np.radians(30.0), [(1500.0, 15.0, np.pi / 2), (800.0, 20.0, -2.0),
                                             (1200.0, 10.0, 0.0)], 50.0, 1.5),
    ((2000.0, 3000.0), np.radians(200.0), [(600.0, 8.0, -np.pi / 3), (900.0, 12.0, np.pi),
                                            (700.0, 12.0, 0.0)], 120.0, 0.8),
]
PATHS = tuple(build_road_path(*r) for r in ROADS)


def terrain_bounds(frame):
    """(largest slope jump across a cell edge, largest |h_en|) of the bilinear heights."""
    t = frame.terrain
    H = t.heights_m
    dy = t.dlat_rad * geodesy.meridian_radius_m(LAT0)
    dx = t.dlon_rad * geodesy.prime_vertical_radius_m(LAT0) * np.cos(LAT0)
    jump = max(np.abs(np.diff(H, 2, axis=0)).max() / dy, np.abs(np.diff(H, 2, axis=1)).max() / dx)
    h_en = np.abs(H[1:, 1:] - H[1:, :-1] - H[:-1, 1:] + H[:-1, :-1]).max() / (dx * dy)
    return jump, h_en


# --------------------------------------------------------------------------- RoadPath
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_straight_leg_constant_velocity_and_stop_at_end(shape):
    """One straight leg: position start + v t (sin h, cos h), velocity constant; after
    length / speed the target sits at the end with zero velocity. 1e-9 m, 1e-12 m/s."""
    rng = np.random.default_rng(1)
    start, h, L, v = np.array([120.0, -340.0]), np.radians(63.0), 2500.0, 17.0
    path = build_road_path(start, h, [(L, v, 0.0)], 50.0, 1.0, t0_s=5.0)
    assert_close(path.length_m, L, atol=1e-12)
    u = np.array([np.sin(h), np.cos(h)])
    t = rng.uniform(5.0, 5.0 + L / v, shape)
    pos, vel = path.sample(t)
    assert pos.shape == shape + (2,) and vel.shape == shape + (2,)
    assert_close(pos, start + (v * (t - 5.0))[..., None] * u, atol=1e-9)
    assert_close(vel, np.broadcast_to(v * u, shape + (2,)), atol=1e-12)
    t_end = 5.0 + L / v + rng.uniform(0.1, 1000.0, shape)
    pos, vel = path.sample(t_end)
    assert_close(pos, np.broadcast_to(start + L * u, shape + (2,)), atol=1e-9)
    assert np.all(vel == 0.0)
    # before t0 the target waits at the start
    pos, vel = path.sample(np.full(shape, 0.0))
    assert_close(pos, np.broadcast_to(start, shape + (2,)), atol=1e-12)


def test_speed_ramps_at_accel_after_the_straight():
    """Legs at 10 then 20 then 5 m/s (straight, no bends): speed 10 until the first straight
    ends (t = 1000/10), then +accel until 20, then constant; the second ramp (-accel) starts
    where the second straight ends. Closed-form speed and arc length; 1e-9."""
    a = 0.5
    path = build_road_path((0.0, 0.0), 0.0, [(1000.0, 10.0, 0.0), (2000.0, 20.0, 0.0), (500.0, 5.0, 0.0)],
                           50.0, a)
    t1 = 100.0                                 # straight 1 ends
    d1 = 10.0 / a                              # 20 s ramp up
    s_r1 = 1000.0 + (10.0 + 20.0) / 2 * d1     # arc length at the end of ramp 1
    t2 = t1 + d1 + (3000.0 - s_r1) / 20.0      # straight 2 ends at s = 3000
    d2 = 15.0 / a                              # 30 s ramp down

    def expected(t):
        v = np.select([t < t1, t < t1 + d1, t < t2, t < t2 + d2],
                      [10.0, 10.0 + a * (t - t1), 20.0, 20.0 - a * (t - t2)], 5.0)
        s = np.select([t < t1, t < t1 + d1, t < t2, t < t2 + d2],
                      [10.0 * t, 1000.0 + 10.0 * (t - t1) + a / 2 * (t - t1) ** 2,
                       s_r1 + 20.0 * (t - t1 - d1), 3000.0 + 20.0 * (t - t2) - a / 2 * (t - t2) ** 2],
                      3000.0 + (20.0 + 5.0) / 2 * d2 + 5.0 * (t - t2 - d2))
        return v, np.minimum(s, 3500.0)

    for shape in BATCH_SHAPES:
        t = np.random.default_rng(len(shape)).uniform(0.0, 400.0, shape)
        pos, vel = path.sample(t)
        v_exp, s_exp = expected(t)
        speed = np.linalg.norm(vel, axis=-1)
        moving = s_exp < 3500.0
        assert_close(speed, np.where(moving, v_exp, 0.0), atol=1e-9)
        assert_close(pos[..., 1], s_exp, atol=1e-9)  # heading north: s is the northing
    # the ramps themselves, sampled densely: dv/dt = +-accel
    t = np.linspace(t1 + 1.0, t1 + d1 - 1.0, 50)
    assert_close(np.diff(np.linalg.norm(path.sample(t)[1], axis=-1)) / np.diff(t), a, atol=1e-9)
    t = np.linspace(t2 + 1.0, t2 + d2 - 1.0, 50)
    assert_close(np.diff(np.linalg.norm(path.sample(t)[1], axis=-1)) / np.diff(t), -a, atol=1e-9)


def test_motion_continuous_when_a_ramp_overlaps_the_next_leg():
    """Whatever the legs, the target moves continuously forward: s(t) non-decreasing and
    |dpos| <= v_max dt + accel dt^2 / 2 on a 0.5 s grid, |dv| <= accel dt (1e-9 slack)."""
    a = 0.5
    path = build_road_path((0.0, 0.0), 0.0, [(100.0, 10.0, 0.0), (50.0, 30.0, 0.0), (2000.0, 5.0, 0.0)],
                           50.0, a)
    dt = 0.5
    # up to just before the end of the road (2150 m, reached at t = 175 s), where the target
    # stops at once by design
    t = np.arange(0.0, 170.0, dt)
    pos, vel = path.sample(t)
    assert not np.any(np.isnan(pos))
    north = pos[:, 1]  # heading north on straight legs: the northing is the arc length
    assert np.all(np.diff(north) >= -1e-9), t[1:][np.diff(north) < -1e-9][:3]
    assert np.all(np.linalg.norm(np.diff(pos, axis=0), axis=-1) <= 30.0 * dt + a * dt**2 / 2 + 1e-9)
    assert np.all(np.abs(np.diff(np.linalg.norm(vel, axis=-1))) <= a * dt + 1e-9)
    assert np.all(np.diff(path.spd_t0) >= 0.0)


@pytest.mark.parametrize("turn", [np.pi / 2, -np.pi / 3, 2.5, -np.pi])
def test_turn_changes_heading_and_follows_the_arc(turn):
    """After a bend of turn_rad (right positive) the heading is h0 + turn_rad; the arc has
    length r |turn| and chord 2 r sin(|turn|/2) towards h0 + turn/2; every point of the arc is
    r from the turn centre, which lies on the right of the road for a right turn.
    1e-9 m, 1e-12 rad."""
    h0, r, L1, L2, v = np.radians(-40.0), 75.0, 400.0, 300.0, 12.0
    start = np.array([50.0, 80.0])
    path = build_road_path(start, h0, [(L1, v, turn), (L2, v, 0.0)], r, 1.0)
    arc = r * abs(turn)
    assert_close(path.length_m, L1 + arc + L2, rtol=1e-14)
    u0 = np.array([np.sin(h0), np.cos(h0)])
    p1 = start + L1 * u0  # arc start
    # heading on the second straight, from the sampled velocity
    t_leg2 = (L1 + arc + 0.5 * L2) / v
    _, vel = path.sample(t_leg2)
    assert abs(wrap(heading_of(vel) - (h0 + turn))) <= 1e-12
    # arc end from the chord
    hc = h0 + turn / 2
    p2 = p1 + 2 * r * np.sin(abs(turn) / 2) * np.array([np.sin(hc), np.cos(hc)])
    pos, _ = path.geometry(L1 + arc)
    assert_close(pos, p2, atol=1e-9)
    # centre: r to the right (heading + 90 deg) for a right turn, to the left otherwise
    hr = h0 + np.sign(turn) * np.pi / 2
    c = p1 + r * np.array([np.sin(hr), np.cos(hr)])
    for shape in BATCH_SHAPES:
        s = np.random.default_rng(len(shape)).uniform(L1, L1 + arc, shape)
        pos, tan = path.geometry(s)
        assert_close(np.linalg.norm(pos - c, axis=-1), r, atol=1e-9)
        # heading along the arc turns linearly with s: h0 + sign(turn) (s - L1) / r
        assert np.all(np.abs(wrap(heading_of(tan) - (h0 + np.sign(turn) * (s - L1) / r))) <= 1e-12)


@pytest.mark.parametrize("k", [0, 1])
def test_path_length_and_velocity_is_time_derivative(k):
    """Length = sum of legs + sum r |turn|; the sampled velocity equals the central time
    difference of the sampled position (dt = 1e-3 s: truncation v^2/r dt^2/6 ~ 1e-6 m/s on
    a 50 m bend at 20 m/s, rounding 1e-12 m / 2e-3 s). Tolerance 1e-5 m/s, away from the
    speed knots (where the acceleration jumps) and the end (where the target stops)."""
    start, h, legs, r, a = ROADS[k]
    path = PATHS[k]
    assert_close(path.length_m, sum(L for L, _, _ in legs) + sum(r * abs(tr) for _, _, tr in legs),
                 rtol=1e-14)
    t_end = path.spd_t0[-1] + (path.length_m - path.spd_s0[-1]) / path.spd_v0[-1]
    for shape in BATCH_SHAPES:
        t = np.random.default_rng(len(shape)).uniform(0.0, t_end, shape)
        near_knot = np.min(np.abs(t[..., None] - np.append(path.spd_t0, t_end)), axis=-1) < 0.01
        t = np.where(near_knot, t + 0.05, t)
        dt = 1e-3
        _, vel = path.sample(t)
        num = (path.sample(t + dt)[0] - path.sample(t - dt)[0]) / (2 * dt)
        assert_close(vel, num, atol=1e-5)
    # the end: stopped at the last point
    pos, vel = path.sample(t_end + 50.0)
    assert_close(pos, path.geometry(path.length_m)[0], atol=1e-9)
    assert np.all(vel == 0.0)


# --------------------------------------------------------------------------- RoadTable
@pytest.mark.parametrize("terrain", ["flat", "hilly"])
def test_table_interpolated_point_within_chord_error(terrain):
    """X(s) interpolated from the table vs GroundFrame.ground of the exact geometry at random
    s: within the bounds of the module docstring (1.0002 cm at r = 50 m on flat terrain)."""
    frame = FRAMES[terrain]
    table = tabulate_roads(PATHS, frame, ds_m=DS_M)
    jump, h_en = terrain_bounds(frame) if terrain == "hilly" else (0.0, 0.0)
    for w, (path, road) in enumerate(zip(PATHS, ROADS, strict=True)):
        r = road[3]
        tol = DS_M**2 / (8 * r) * (1 + 2e-4) + 2 * DS_M * jump / 4 + h_en * DS_M**2 / 8
        for shape in BATCH_SHAPES:
            s = np.random.default_rng(len(shape) + 10 * w).uniform(0.0, path.length_m, shape + (400,))
            X, dX, d2X, en, tan = table.evaluate(np.full(s.shape, w), s)
            assert X.shape == s.shape + (3,) and en.shape == s.shape + (2,)
            X_true, _ = frame.ground(path.geometry(s)[0])
            err = np.linalg.norm(X - X_true, axis=-1)
            assert not np.any(np.isnan(err))
            assert np.all(err <= tol), (err.max(), tol)
            # the region-frame point: the planar chord error only
            assert_close(np.linalg.norm(en - path.geometry(s)[0], axis=-1), 0.0, atol=DS_M**2 / (8 * r))
            assert_close(table.en_at(np.full(s.shape, w), s), en, atol=1e-9)
    # arc length outside [0, L] is clipped to the road
    for w, path in enumerate(PATHS):
        a = table.evaluate(np.array([w, w]), np.array([-30.0, path.length_m + 30.0]))
        b = table.evaluate(np.array([w, w]), np.array([0.0, path.length_m]))
        for u, v in zip(a, b, strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("terrain", ["flat", "hilly"])
def test_table_derivative_against_finite_differences(terrain):
    """dX from the table vs central differences of s -> ground(geometry(s)).

    At the samples themselves dX is exact: step 1 cm (ECEF rounding ~5e-9 m / 2 cm ~ 3e-7;
    truncation h^2 / (6 r^2) ~ 7e-9), tolerance 1e-6, samples >= 2 % of a cell from the cell
    edges and > 10 cm from a straight/arc junction (where the tangent has a kink in rate).
    At random s (step 1 mm) within the interpolation bound of the module docstring."""
    frame = FRAMES[terrain]
    table = tabulate_roads(PATHS, frame, ds_m=DS_M)
    jump, h_en = terrain_bounds(frame) if terrain == "hilly" else (0.0, 0.0)
    h = 1e-3

    def num_dX(path, s, h=h):
        return (frame.ground(path.geometry(s + h)[0])[0] - frame.ground(path.geometry(s - h)[0])[0]) / (2 * h)

    t = frame.terrain
    for w, (path, road) in enumerate(zip(PATHS, ROADS, strict=True)):
        r = road[3]
        # at the samples
        s = np.arange(1, int(path.length_m / DS_M) - 1) * DS_M
        lla = frame.ground(path.geometry(s)[0])[1]
        fu = (lla[:, 0] - t.lat0_rad) / t.dlat_rad % 1.0
        fv = (lla[:, 1] - t.lon0_rad) / t.dlon_rad % 1.0
        inside = (np.minimum(fu, 1 - fu) > 0.02) & (np.minimum(fv, 1 - fv) > 0.02)
        off_junction = np.min(np.abs(s[:, None] - path.geo_s0[None, 1:]), axis=1) > 0.1
        s = s[inside & off_junction]
        assert s.size > 0.8 * path.length_m / DS_M  # most samples qualify: the test is not empty
        _, dX, _, _, tan = table.evaluate(np.full(s.shape, w), s)
        assert_close(dX, num_dX(path, s, 1e-2), atol=1e-6)
        assert_close(tan, path.geometry(s)[1], atol=1e-12)
        # at random s
        tol = DS_M / (4 * r) + 2 * jump + h_en * DS_M
        for shape in BATCH_SHAPES:
            s = np.random.default_rng(len(shape) + 5 * w).uniform(h, path.length_m - h, shape + (400,))
            _, dX, _, _, _ = table.evaluate(np.full(s.shape, w), s)
            err = np.linalg.norm(dX - num_dX(path, s), axis=-1)
            assert not np.any(np.isnan(err))
            assert np.all(err <= tol), (err.max(), tol)


def test_table_second_derivative_on_flat_terrain():
    """d2X (central differences of the tabulated dX): magnitude 1/r inside a bend and ~0 on a
    straight, on flat terrain, at samples >= 2 samples from a straight/arc junction.
    Tolerance 1e-3 / r: the chord-based difference is (1/r)(1 - (ds/r)^2/6) (3e-4 relative at
    r = 50 m) times the ground-map scale 1 + 2e-4."""
    frame = FRAMES["flat"]
    table = tabulate_roads(PATHS, frame, ds_m=DS_M)
    for w, path in enumerate(PATHS):
        r = ROADS[w][3]
        s = np.arange(2, int(path.length_m / DS_M) - 2) * DS_M
        far = np.min(np.abs(s[:, None] - path.geo_s0[None, 1:]), axis=1) > 2.5 * DS_M
        s = s[far]
        assert s.size > 0.8 * path.length_m / DS_M
        _, _, d2X, _, _ = table.evaluate(np.full(s.shape, w), s)
        k = np.abs(path.geo_kappa[np.searchsorted(path.geo_s0, s, side="right") - 1])
        assert np.any(k > 0) and np.any(k == 0)  # bends and straights both checked
        assert_close(np.linalg.norm(d2X, axis=-1), k, atol=1e-3 / r)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_project_recovers_arc_length(shape):
    """project() of a point on the road at s returns a sample within ds / 2 of s (1e-6 m
    slack for rounding); several roads in one call."""
    table = tabulate_roads(PATHS, FRAMES["hilly"], ds_m=DS_M)
    rng = np.random.default_rng(len(shape) + 3)
    n = int(np.prod(shape, dtype=int)) * 50
    road = rng.integers(0, len(PATHS), n)
    s = rng.uniform(0.0, np.array([p.length_m for p in PATHS])[road])
    en = np.empty((n, 2))
    for w, p in enumerate(PATHS):
        en[road == w] = p.geometry(s[road == w])[0]
    s_hat = table.project(road, en)
    assert not np.any(np.isnan(s_hat))
    assert np.all(np.abs(s_hat - s) <= DS_M / 2 + 1e-6), np.max(np.abs(s_hat - s))


def test_project_with_a_covariance_takes_the_mahalanobis_nearest_sample():
    """A report 400 m off across its line of sight, near a 90-degree bend: in metres the next
    leg is nearer, in the report's Mahalanobis distance (sigma 400 m across, 10 m along the
    line of sight) its own spot is. Expected value from the construction: the road runs north
    1500 m, then east; the point lies 100 m south of the bend and 400 m east of the first leg,
    the line of sight runs north-south, so the covariance is long east-west."""
    path = build_road_path((0.0, -3000.0), 0.0, [(1500.0, 10.0, np.pi / 2), (1500.0, 10.0, 0.0)], 1.0, 1.0)
    table = tabulate_roads((path,), FRAMES["flat"], ds_m=DS_M)
    bend_en = path.geometry(np.array([1500.0]))[0][0]
    en = (bend_en + np.array([400.0, -100.0]))[None]
    P = np.diag([400.0**2, 10.0**2])[None]
    s_metres = table.project(np.zeros(1, int), en)[0]
    s_mahal = table.project(np.zeros(1, int), en, P)[0]
    assert s_metres > 1500.0  # the next leg is nearer in metres (the defect this fixes)
    assert abs(s_mahal - 1400.0) <= 5.0  # 100 m before the bend, on the first leg, within the bend's cut
    # with a round covariance the Mahalanobis-nearest sample is the nearest in metres
    assert table.project(np.zeros(1, int), en, np.eye(2)[None] * 50.0**2)[0] == s_metres
    # far from every sample (beyond the search radius): the nearest in metres
    far = bend_en[None] + np.array([[20000.0, 0.0]])
    assert table.project(np.zeros(1, int), far, np.eye(2)[None])[0] == table.project(np.zeros(1, int), far)[0]


def test_the_compiled_nearest_sample_equals_the_k_d_tree():
    """``roads.nearest_sample`` (numba, block-pruned brute force) against scipy's cKDTree on
    the paper scenario's roads: points on the roads, near them and up to 20 km away (clutter)."""
    from core.estimation.parameters import road_table

    table = road_table(api.prepare(api.load_scenario(api.DEFAULT_SCENARIO)))
    rng = np.random.default_rng(22)
    for w in range(table.count.size):
        lo, count = int(table.offset[w]), int(table.count[w])
        base = table.en[lo + rng.integers(0, count, 600)]
        en = base + rng.normal(size=(600, 2)) * np.repeat([0.0, 30.0, 2000.0, 20000.0], 150)[:, None]
        got, dist = table.nearest_samples(w, en), None
        ref_d, ref = table.tree(w).query(en)
        np.testing.assert_array_equal(got, ref)
        del dist, ref_d


def nearest_samples_reference(table, w, en, P, nearest, radius):
    """The Mahalanobis search of ``RoadTable.nearest_samples`` in plain NumPy and scipy (the
    implementation it replaced): the coarse samples within the radius from a k-d tree ball
    query and the nearest in metres as candidates, the best refined within one stride."""
    from scipy.spatial import cKDTree

    from core.geometry.roads import COARSE_STRIDE

    lo, count = int(table.offset[w]), int(table.count[w])
    road = table.en[lo:lo + count]
    lists = cKDTree(road[::COARSE_STRIDE]).query_ball_point(en, radius)
    Pinv = np.linalg.inv(P)
    out = np.empty(en.shape[0], np.int64)
    for i, li in enumerate(lists):
        cand = np.concatenate([np.array(sorted(li), np.int64) * COARSE_STRIDE, [nearest[i]]])
        d = road[cand] - en[i]
        best = cand[np.argmin(np.einsum("ni,ij,nj->n", d, Pinv[i], d))]
        win = np.arange(max(best - COARSE_STRIDE, 0), min(best + COARSE_STRIDE, count - 1) + 1)
        d = road[win] - en[i]
        out[i] = win[np.argmin(np.einsum("ni,ij,nj->n", d, Pinv[i], d))]
    return out


def test_the_compiled_mahalanobis_search_equals_the_numpy_one():
    """``roads.mahalanobis_nearest`` (numba) against ``nearest_samples_reference``: 400 points
    scattered up to 600 m about the paper scenario's roads, with long thin covariances of every
    orientation (sigma 5-300 m), the same sample for every point."""
    from core.geometry.roads import CHI2_2DOF_999, COARSE_STRIDE, mahalanobis_nearest

    scn = api.load_scenario(api.DEFAULT_SCENARIO)
    from core.estimation.parameters import road_table

    table = road_table(api.prepare(scn))
    rng = np.random.default_rng(21)
    for w in range(table.count.size):
        lo, count = int(table.offset[w]), int(table.count[w])
        en = table.en[lo + rng.integers(0, count, 400)] + rng.normal(scale=300.0, size=(400, 2))
        ang = rng.uniform(0, np.pi, 400)
        rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
        sig = rng.uniform(5.0, 300.0, (400, 2))
        P = rot @ (sig[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, 1, 2)
        nearest = np.atleast_1d(table.tree(w).query(en)[1])
        radius = np.sqrt(CHI2_2DOF_999 * np.linalg.eigvalsh(P)[:, -1])
        got = mahalanobis_nearest(table.en[lo:lo + count], en, np.linalg.inv(P), nearest.astype(np.int64), radius,
                                  COARSE_STRIDE)
        np.testing.assert_array_equal(got, nearest_samples_reference(table, w, en, P, nearest, radius))


def _two_roads_parting(turn_deg=30.0):
    """Two paths on one road for 3 km; then one bends right by turn_deg, the other goes on. The
    one going on drives at 1.5 m/s (under the MDV: never reported), the turner at 10 m/s."""
    from core.scenario import parse_scenario, scenario_to_dict

    d = scenario_to_dict(api.load_scenario(api.DEFAULT_SCENARIO))
    common = {"start_east_km": 0.5, "start_north_km": 5.0, "heading_deg": 170.0, "turn_radius_m": 50.0,
              "accel_mps2": 0.5}
    d["targets"] = [
        dict(common, name="straight", legs=[{"length_km": 9.0, "speed_mps": 1.5, "turn_deg": 0.0}]),
        dict(common, name="turner", legs=[{"length_km": 3.0, "speed_mps": 10.0, "turn_deg": turn_deg},
                                          {"length_km": 6.0, "speed_mps": 10.0, "turn_deg": 0.0}]),
    ]
    return parse_scenario(d, "parting", base_dir=api.DEFAULT_SCENARIO.parent)


def test_road_splits_find_where_two_roads_part():
    """Expected by hand: the bend (radius 50 m) starts at 3000 m on both; it leaves the
    straight road by r (1 - cos(s / r)) = 3 m at s = r acos(1 - 3 / r) = 17 m into the bend,
    so the last common sample (every 10 m) is at 3010 m on both roads."""
    from core.estimation.parameters import road_table
    from core.geometry.roads import road_splits

    world = api.prepare(_two_roads_parting())
    sp = road_splits(road_table(world))
    assert sp.offset.tolist() == [0, 1, 2]
    assert sp.other.tolist() == [1, 0]
    assert np.allclose(sp.s_m, 3010.0) and np.allclose(sp.other_s_m, 3010.0)
    item, ev = sp.crossed(np.array([0, 0, 1]), np.array([2990.0, 3020.0, 3000.0]), np.array([3005.0, 3040.0, 3015.0]))
    assert item.tolist() == [2] and ev.tolist() == [1]
    # roads that never run together have no splits
    assert road_splits(road_table(api.prepare(api.load_scenario(api.DEFAULT_SCENARIO)))).s_m.size == 0


def test_crossed_compiled_equals_the_numpy_reference():
    """``RoadSplits.crossed`` (one compiled pass) against ``crossed_reference`` (NumPy's
    searchsorted per road): the same (item, event) arrays on random items, including arc lengths
    exactly at an event (side "right": an event at s0 is not passed, one at s1 is), NaN, roads
    without events and the empty input."""
    from core.geometry.roads import RoadSplits

    rng = np.random.default_rng(5)
    counts = np.array([3, 0, 5, 1, 0, 4])
    offset = np.concatenate([[0], np.cumsum(counts)])
    s_m = np.concatenate([np.sort(rng.uniform(0.0, 1000.0, c)) for c in counts])
    sp = RoadSplits(offset, s_m, rng.integers(0, counts.size, s_m.size), s_m + 1.0)
    road = rng.integers(0, counts.size, 400)
    s0 = rng.uniform(-50.0, 1050.0, road.size)
    s1 = s0 + rng.uniform(0.0, 300.0, road.size)
    at = rng.random(road.size) < 0.2  # exactly at an event of the road where it has one
    for i in np.flatnonzero(at & (counts[road] > 0)):
        s0[i] = s_m[offset[road[i]] + rng.integers(counts[road[i]])]
        s1[i] = s_m[offset[road[i]] + rng.integers(counts[road[i]])] if i % 2 else s1[i]
    s0[:3], s1[3:6] = np.nan, np.nan
    item, ev = sp.crossed(road, s0, s1)
    item_r, ev_r = sp.crossed_reference(road, s0, s1)
    assert item.size > 50  # the case has events to find
    assert item.tolist() == item_r.tolist() and ev.tolist() == ev_r.tolist()
    empty = np.zeros(0, np.int64)
    assert [x.size for x in sp.crossed(empty, np.zeros(0), np.zeros(0))] == [0, 0]
