"""Tests for core.geometry.terrain.

Where the expected numbers come from:
- Bilinear interpolation: exact on the posts, the mean of the 4 posts at a cell centre, and
  exact for any plane h = c0 + c1 lat + c2 lon (a plane is bilinear), with gradient (c1, c2).
- Gradient: central finite differences, which are exact (to rounding) for the bilinear
  interpolant because it is linear in lat for fixed lon and vice versa inside a cell.
- Synthetic terrain: its defining properties (relief, mean, spacing, extent, seeding).
- Files: rasters written here with rasterio from a known plane of heights, read back.

Tolerances: heights read back at the posts 1e-9 m. Heights interpolated at float64
coordinates 1e-8 m: a latitude near 0.6 rad is rounded by up to 1.1e-16 rad, which is
8e-12 of a 3" post; times the ~200 m steps between the random test posts, 1.5e-9 m.
"""

import dataclasses
import math
import sys

import numpy as np
import pytest

from core.geometry.geodesy import meridian_radius_m, prime_vertical_radius_m
from core.geometry.terrain import ARCSEC_RAD, ElevationGrid, load_elevation_file, synthetic_terrain

ATOL_H = 1e-8  # m, interpolated heights (see the module docstring)
BATCH_SHAPES = [(), (5,), (4, 7)]


def assert_close(actual, expected, atol, rtol=0.0):
    actual = np.asarray(actual)
    assert not np.any(np.isnan(actual)), "result contains NaN"
    np.testing.assert_allclose(actual, expected, atol=atol, rtol=rtol)


def random_grid(rng, n_lat=6, n_lon=9, undulation_m=-32.0):
    return ElevationGrid(
        lat0_rad=math.radians(35.5),
        lon0_rad=math.radians(-117.7),
        dlat_rad=3 * ARCSEC_RAD,
        dlon_rad=4 * ARCSEC_RAD,
        heights_m=rng.uniform(600.0, 800.0, (n_lat, n_lon)),
        geoid_undulation_m=undulation_m,
        source="test: random posts",
    )


def plane_grid(c0=700.0, c1=2.0e4, c2=-3.0e4, n_lat=7, n_lon=5):
    """Posts sampled from h = c0 + c1 (lat - lat0) + c2 (lon - lon0) (lat, lon in rad)."""
    lat0, lon0, dlat, dlon = 0.61, -2.05, 3 * ARCSEC_RAD, 3 * ARCSEC_RAD
    i, j = np.mgrid[0:n_lat, 0:n_lon]
    heights = c0 + c1 * i * dlat + c2 * j * dlon
    grid = ElevationGrid(lat0, lon0, dlat, dlon, heights, 5.0, "test: plane")

    def plane(lat, lon):
        return c0 + c1 * (np.asarray(lat) - lat0) + c2 * (np.asarray(lon) - lon0)

    return grid, plane


def random_points_inside(rng, grid, shape, margin=0.0):
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    w_lat = (lat_max - lat_min) * margin
    w_lon = (lon_max - lon_min) * margin
    return (
        rng.uniform(lat_min + w_lat, lat_max - w_lat, shape),
        rng.uniform(lon_min + w_lon, lon_max - w_lon, shape),
    )


# ---------------------------------------------------------------------- bilinear
def test_exact_on_posts():
    grid = random_grid(np.random.default_rng(1))
    lat, lon = np.meshgrid(grid.lat_posts_rad, grid.lon_posts_rad, indexing="ij")
    assert_close(grid.height_msl_m(lat, lon), grid.heights_m, atol=ATOL_H)
    assert_close(grid.height_ellipsoid_m(lat, lon), grid.heights_m - 32.0, atol=ATOL_H)


def test_cell_midpoints_are_mean_of_four_posts():
    grid = random_grid(np.random.default_rng(2))
    h = grid.heights_m
    lat_mid = grid.lat_posts_rad[:-1] + 0.5 * grid.dlat_rad
    lon_mid = grid.lon_posts_rad[:-1] + 0.5 * grid.dlon_rad
    lat, lon = np.meshgrid(lat_mid, lon_mid, indexing="ij")
    expected = 0.25 * (h[:-1, :-1] + h[1:, :-1] + h[:-1, 1:] + h[1:, 1:])
    assert_close(grid.height_msl_m(lat, lon), expected, atol=ATOL_H)
    # Mid-edge points are the mean of the 2 posts on the edge.
    lat_e, lon_e = np.meshgrid(grid.lat_posts_rad, lon_mid, indexing="ij")
    assert_close(grid.height_msl_m(lat_e, lon_e), 0.5 * (h[:, :-1] + h[:, 1:]), atol=ATOL_H)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_plane_reproduced_with_exact_gradient(shape):
    grid, plane = plane_grid()
    rng = np.random.default_rng(3)
    lat, lon = random_points_inside(rng, grid, shape)
    h_msl = grid.height_msl_m(lat, lon)
    assert h_msl.shape == shape
    assert_close(h_msl, plane(lat, lon), atol=ATOL_H)
    h, dh_dlat, dh_dlon = grid.height_and_gradient(lat, lon)
    assert h.shape == dh_dlat.shape == dh_dlon.shape == shape
    assert_close(h, plane(lat, lon) + 5.0, atol=ATOL_H)
    # Slope of the plane: 2e4 m/rad and -3e4 m/rad; rounding of (h11 - h10) / dlon ~ 1e-13/1.5e-5.
    assert_close(dh_dlat, np.full(shape, 2.0e4), atol=1e-6)
    assert_close(dh_dlon, np.full(shape, -3.0e4), atol=1e-6)


def test_height_and_gradient_height_matches_height_ellipsoid():
    grid = random_grid(np.random.default_rng(4))
    lat, lon = random_points_inside(np.random.default_rng(5), grid, (200,))
    h, _, _ = grid.height_and_gradient(lat, lon)
    assert_close(h, grid.height_ellipsoid_m(lat, lon), atol=ATOL_H)
    assert_close(grid.height_ellipsoid_m(lat, lon), grid.height_msl_m(lat, lon) - 32.0, atol=ATOL_H)


def test_gradient_matches_central_differences_inside_cells():
    grid = random_grid(np.random.default_rng(6))
    rng = np.random.default_rng(7)
    n_lat, n_lon = grid.shape
    # Points at fractions 0.1..0.9 of random cells, so the +-step stays inside the cell.
    i = rng.integers(0, n_lat - 1, 300)
    j = rng.integers(0, n_lon - 1, 300)
    lat = grid.lat0_rad + (i + rng.uniform(0.1, 0.9, 300)) * grid.dlat_rad
    lon = grid.lon0_rad + (j + rng.uniform(0.1, 0.9, 300)) * grid.dlon_rad
    step_lat, step_lon = 0.01 * grid.dlat_rad, 0.01 * grid.dlon_rad
    _, dh_dlat, dh_dlon = grid.height_and_gradient(lat, lon)
    fd_lat = (grid.height_ellipsoid_m(lat + step_lat, lon) - grid.height_ellipsoid_m(lat - step_lat, lon)) / (
        2 * step_lat
    )
    fd_lon = (grid.height_ellipsoid_m(lat, lon + step_lon) - grid.height_ellipsoid_m(lat, lon - step_lon)) / (
        2 * step_lon
    )
    # Slopes ~ 200 m / 1.5e-5 rad ~ 1e7 m/rad; the difference quotient's rounding is
    # ~1e-13 m / 3e-7 rad ~ 1e-6 m/rad, so rtol 1e-8 plus atol 1e-3 m/rad.
    assert_close(dh_dlat, fd_lat, atol=1e-3, rtol=1e-8)
    assert_close(dh_dlon, fd_lon, atol=1e-3, rtol=1e-8)


def test_lat_lon_broadcast():
    grid = random_grid(np.random.default_rng(8))
    lat = grid.lat_posts_rad[:, None]  # (n_lat, 1)
    lon = grid.lon_posts_rad[None, :]  # (1, n_lon)
    h = grid.height_msl_m(lat, lon)
    assert h.shape == grid.shape
    assert_close(h, grid.heights_m, atol=ATOL_H)
    out = grid.height_and_gradient(lat, lon)
    assert all(o.shape == grid.shape for o in out)
    assert grid.contains(lat, lon).shape == grid.shape


# ------------------------------------------------------------------- clamping
def test_outside_points_clamp_to_edge_and_do_not_raise():
    grid = random_grid(np.random.default_rng(9))
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    h = grid.heights_m
    lon_post = grid.lon_posts_rad[3]
    lat_post = grid.lat_posts_rad[2]
    # North / south of the grid on a column of posts: the edge post.
    assert_close(grid.height_msl_m(lat_max + 0.01, lon_post), h[-1, 3], atol=ATOL_H)
    assert_close(grid.height_msl_m(lat_min - 1.0, lon_post), h[0, 3], atol=ATOL_H)
    # East / west on a row of posts.
    assert_close(grid.height_msl_m(lat_post, lon_max + 0.02), h[2, -1], atol=ATOL_H)
    assert_close(grid.height_msl_m(lat_post, lon_min - 0.02), h[2, 0], atol=ATOL_H)
    # Beyond a corner: the corner post.
    assert_close(grid.height_msl_m(lat_max + 1.0, lon_max + 1.0), h[-1, -1], atol=ATOL_H)
    assert_close(grid.height_msl_m(-np.pi / 2, -np.pi), h[0, 0], atol=ATOL_H)
    # Far away, infinities: no exception, finite clamped values.
    far = grid.height_and_gradient(np.array([10.0, -10.0, np.inf, -np.inf]), np.array([50.0, -50.0, 0.0, 0.0]))
    assert all(np.all(np.isfinite(x)) for x in far)


def test_outside_gradient_is_zero_across_the_clamped_direction():
    grid, _ = plane_grid()
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    lon_in = 0.5 * (lon_min + lon_max)
    lat_in = 0.5 * (lat_min + lat_max)
    _, dlat, dlon = grid.height_and_gradient(lat_max + 1e-4, lon_in)
    assert dlat == 0.0
    assert_close(dlon, -3.0e4, atol=1e-6)  # still the plane's slope along the edge
    _, dlat, dlon = grid.height_and_gradient(lat_in, lon_min - 1e-4)
    assert_close(dlat, 2.0e4, atol=1e-6)
    assert dlon == 0.0


def test_nan_in_nan_out_without_raising():
    grid = random_grid(np.random.default_rng(10))
    h, dlat, dlon = grid.height_and_gradient(np.array([np.nan, grid.lat0_rad]), np.array([grid.lon0_rad, np.nan]))
    assert np.all(np.isnan(h))
    assert not np.any(grid.contains(np.array([np.nan, grid.lat0_rad]), np.array([grid.lon0_rad, np.nan])))


def test_contains():
    grid = random_grid(np.random.default_rng(11))
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    lat = np.array([lat_min, lat_max, lat_min, 0.5 * (lat_min + lat_max), lat_max + 1e-9, lat_min - 1e-9])
    lon = np.array([lon_min, lon_max, lon_max, 0.5 * (lon_min + lon_max), lon_min, lon_min])
    np.testing.assert_array_equal(grid.contains(lat, lon), [True, True, True, True, False, False])
    assert not grid.contains(lat_min, lon_min + 2 * np.pi + 1.0)


def test_grid_across_the_antimeridian():
    # Western posts at 179.99 deg: longitudes just east of -180 deg are inside the grid.
    d = 3 * ARCSEC_RAD
    heights = np.add.outer(np.arange(4.0), 10.0 * np.arange(30.0))
    grid = ElevationGrid(0.2, math.radians(179.99), d, d, heights, 0.0, "test: antimeridian")
    lon_post_20 = math.radians(179.99) + 20 * d - 2 * np.pi  # same meridian as post 20, wrapped
    assert grid.contains(0.2 + d, lon_post_20)
    assert_close(grid.height_msl_m(0.2 + d, lon_post_20), heights[1, 20], atol=1e-8)
    assert_close(grid.height_msl_m(0.2 + d, lon_post_20 + 2 * np.pi), heights[1, 20], atol=1e-8)


# ------------------------------------------------------------------- validation
def test_validation_errors_name_the_field():
    good = dict(lat0_rad=0.6, lon0_rad=-2.0, dlat_rad=1e-5, dlon_rad=1e-5, heights_m=np.zeros((3, 3)))
    ElevationGrid(**good)
    cases = [
        (dict(heights_m=np.array([[0.0, np.nan], [1.0, 2.0]])), "heights_m"),
        (dict(heights_m=np.array([[0.0, np.inf], [1.0, 2.0]])), "heights_m"),
        (dict(heights_m=np.zeros((1, 5))), "heights_m"),
        (dict(heights_m=np.zeros((5, 1))), "heights_m"),
        (dict(heights_m=np.zeros((2, 2, 2))), "heights_m"),
        (dict(heights_m=[["a", "b"], ["c", "d"]]), "heights_m"),
        (dict(dlat_rad=0.0), "dlat_rad"),
        (dict(dlon_rad=-1e-5), "dlon_rad"),
        (dict(dlat_rad=np.nan), "dlat_rad"),
        (dict(lat0_rad=np.nan), "lat0_rad"),
        (dict(lon0_rad=np.inf), "lon0_rad"),
        (dict(lat0_rad=1.6), "lat0_rad"),
        (dict(geoid_undulation_m=np.nan), "geoid_undulation_m"),
        (dict(source=3), "source"),
    ]
    for change, field in cases:
        with pytest.raises(ValueError, match=field):
            ElevationGrid(**{**good, **change})


def test_grid_is_frozen_and_owns_a_read_only_copy():
    heights = np.ones((3, 4))
    grid = ElevationGrid(0.6, -2.0, 1e-5, 1e-5, heights)
    heights[0, 0] = 99.0
    assert grid.heights_m[0, 0] == 1.0
    with pytest.raises(ValueError):
        grid.heights_m[0, 0] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        grid.geoid_undulation_m = 3.0
    moved = dataclasses.replace(grid, geoid_undulation_m=-32.0)
    assert_close(moved.height_ellipsoid_m(0.6, -2.0), 1.0 - 32.0, atol=ATOL_H)


def test_bounds():
    grid = ElevationGrid(0.6, -2.0, 1e-5, 2e-5, np.zeros((3, 4)))
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    assert (lat_min, lon_min) == (0.6, -2.0)
    assert lat_max == pytest.approx(0.6 + 2e-5, abs=1e-15)
    assert lon_max == pytest.approx(-2.0 + 6e-5, abs=1e-15)


# ------------------------------------------------------------ synthetic terrain
LAT_C, LON_C = math.radians(35.60), math.radians(-117.60)  # scenarios/paper_eds1.toml


def eds1_terrain(seed=7, **kw):
    args = dict(extent_m=18e3, relief_m=100.0, base_height_m=700.0, n_hills=12, geoid_undulation_m=-32.0)
    args.update(kw)
    return synthetic_terrain(LAT_C, LON_C, rng=np.random.default_rng(seed), **args)


def test_synthetic_relief_and_mean():
    grid = eds1_terrain()
    h = grid.heights_m
    assert np.ptp(h) == pytest.approx(100.0, abs=1e-9)
    assert h.mean() == pytest.approx(700.0, abs=1e-9)
    assert grid.geoid_undulation_m == -32.0
    assert "synthetic" in grid.source


@pytest.mark.parametrize("relief_m, base_m, n_hills", [(250.0, -20.0, 1), (3.0, 1500.0, 40)])
def test_synthetic_relief_and_mean_other_settings(relief_m, base_m, n_hills):
    grid = eds1_terrain(seed=1, relief_m=relief_m, base_height_m=base_m, n_hills=n_hills, extent_m=6e3)
    assert np.ptp(grid.heights_m) == pytest.approx(relief_m, abs=1e-9)
    assert grid.heights_m.mean() == pytest.approx(base_m, abs=1e-9)


def test_synthetic_geometry():
    grid = eds1_terrain()
    d = 3.0 * ARCSEC_RAD
    assert grid.dlat_rad == pytest.approx(d, rel=1e-15)
    assert grid.dlon_rad == pytest.approx(d, rel=1e-15)
    n_lat, n_lon = grid.shape
    assert n_lat % 2 == 1 and n_lon % 2 == 1
    # The centre is the middle post.
    assert grid.lat_posts_rad[n_lat // 2] == pytest.approx(LAT_C, abs=1e-14)
    assert grid.lon_posts_rad[n_lon // 2] == pytest.approx(LON_C, abs=1e-14)
    # The square covers the extent, with less than one post spare on each side.
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    side_north_m = (lat_max - lat_min) * meridian_radius_m(LAT_C)
    side_east_m = (lon_max - lon_min) * prime_vertical_radius_m(LAT_C) * math.cos(LAT_C)
    post_north_m = d * meridian_radius_m(LAT_C)
    post_east_m = d * prime_vertical_radius_m(LAT_C) * math.cos(LAT_C)
    assert 18e3 <= side_north_m < 18e3 + 2 * post_north_m
    assert 18e3 <= side_east_m < 18e3 + 2 * post_east_m


def test_synthetic_reproducible_with_seed_and_different_otherwise():
    a, b, c = eds1_terrain(7), eds1_terrain(7), eds1_terrain(8)
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    assert a.shape == c.shape
    assert np.max(np.abs(a.heights_m - c.heights_m)) > 1.0


def test_synthetic_is_smooth():
    # Hills at least 1 km wide: neighbouring posts (~90 m apart) differ by far less than the relief.
    h = eds1_terrain().heights_m
    assert np.max(np.abs(np.diff(h, axis=0))) < 0.2 * 100.0
    assert np.max(np.abs(np.diff(h, axis=1))) < 0.2 * 100.0


def test_synthetic_flat_and_errors():
    flat = eds1_terrain(relief_m=0.0)
    assert np.all(flat.heights_m == 700.0)
    with pytest.raises(ValueError, match="n_hills"):
        eds1_terrain(n_hills=0)
    with pytest.raises(ValueError, match="extent_m"):
        eds1_terrain(extent_m=-1.0)
    with pytest.raises(ValueError, match="relief_m"):
        eds1_terrain(relief_m=-1.0)
    with pytest.raises(ValueError, match="rng"):
        synthetic_terrain(LAT_C, LON_C, 18e3, 100.0, 700.0, 12, 7)


# ------------------------------------------------------------------ file loading
rasterio = pytest.importorskip("rasterio")
from rasterio.crs import CRS
from rasterio.transform import Affine

WGS84 = CRS.from_epsg(4326)


def plane_deg(lat_deg, lon_deg):
    """Heights of the test rasters: a plane in degrees, exact for bilinear interpolation."""
    return 500.0 + 40.0 * (np.asarray(lat_deg) - 35.0) + 25.0 * (np.asarray(lon_deg) + 118.0)


def write_geotiff(path, heights_rows, lon_first_post_deg, lat_first_row_deg, d_lon_deg, d_lat_deg,
                  crs=WGS84, nodata=None, point=False, dtype="float32"):
    """Write one band; post (row, col) at (lat_first_row + row d_lat, lon_first_post + col d_lon).

    The transform is GDAL's area-style one: origin half a post before the first post.
    """
    T = Affine(d_lon_deg, 0.0, lon_first_post_deg - 0.5 * d_lon_deg,
               0.0, d_lat_deg, lat_first_row_deg - 0.5 * d_lat_deg)
    profile = dict(driver="GTiff", width=heights_rows.shape[1], height=heights_rows.shape[0], count=1,
                   dtype=dtype, crs=crs, transform=T, nodata=nodata)
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(heights_rows.astype(dtype), 1)
        if point:
            dst.update_tags(AREA_OR_POINT="Point")


@pytest.mark.parametrize("north_up", [True, False], ids=["north-up", "south-up"])
@pytest.mark.parametrize("point", [False, True], ids=["pixel-is-area", "pixel-is-point"])
def test_geotiff_round_trip(tmp_path, north_up, point):
    d = 0.01  # deg
    n_lat, n_lon = 6, 8
    lat_s = 35.0 + d * np.arange(n_lat)  # south to north
    lon = -118.0 + d * np.arange(n_lon)
    heights_south_first = plane_deg(lat_s[:, None], lon[None, :])
    nodata = -9999.0
    heights_south_first[4, 6] = nodata  # one void post, far from the cells checked below
    path = tmp_path / "plane.tif"
    if north_up:
        write_geotiff(path, heights_south_first[::-1], lon[0], lat_s[-1], d, -d, nodata=nodata, point=point,
                      dtype="float64")
    else:
        write_geotiff(path, heights_south_first, lon[0], lat_s[0], d, d, nodata=nodata, point=point,
                      dtype="float64")
    if point:
        # The file really is PixelIsPoint: without GDAL's half-post correction the origin
        # would be the first post itself.
        with rasterio.Env(GTIFF_POINT_GEO_IGNORE=True), rasterio.open(path) as src:
            assert src.transform.c == pytest.approx(lon[0], abs=1e-12)

    grid = load_elevation_file(path, geoid_undulation_m=-30.0)
    assert grid.shape == (n_lat, n_lon)
    assert grid.lat0_rad == pytest.approx(math.radians(35.0), abs=1e-14)
    assert grid.lon0_rad == pytest.approx(math.radians(-118.0), abs=1e-14)
    assert grid.dlat_rad == pytest.approx(math.radians(d), rel=1e-12)
    assert grid.dlon_rad == pytest.approx(math.radians(d), rel=1e-12)
    assert grid.geoid_undulation_m == -30.0
    assert "GTiff" in grid.source and "nodata" in grid.source

    expected = plane_deg(lat_s[:, None], lon[None, :])
    # The void post took the value of one of its 4 nearest neighbours (all at distance 1).
    neighbours = [expected[3, 6], expected[5, 6], expected[4, 5], expected[4, 7]]
    assert min(abs(grid.heights_m[4, 6] - v) for v in neighbours) < 1e-9
    valid = np.ones_like(expected, dtype=bool)
    valid[4, 6] = False
    assert_close(grid.heights_m[valid], expected[valid], atol=1e-9)

    # On posts, through the interpolator, in radians.
    LAT, LON = np.meshgrid(lat_s, lon, indexing="ij")
    h = grid.height_msl_m(np.radians(LAT), np.radians(LON))
    assert_close(h[valid], expected[valid], atol=1e-9)
    # Between posts, in cells not touching the void post (rows 0-3).
    rng = np.random.default_rng(0)
    lat_q = rng.uniform(35.0, 35.0 + 3 * d, 50)
    lon_q = rng.uniform(-118.0, -118.0 + 7 * d, 50)
    assert_close(grid.height_msl_m(np.radians(lat_q), np.radians(lon_q)), plane_deg(lat_q, lon_q), atol=1e-8)
    assert_close(grid.height_ellipsoid_m(np.radians(lat_q), np.radians(lon_q)),
                 plane_deg(lat_q, lon_q) - 30.0, atol=1e-8)
    _, dh_dlat, dh_dlon = grid.height_and_gradient(np.radians(lat_q), np.radians(lon_q))
    assert_close(dh_dlat, np.full(50, 40.0 * 180 / np.pi), rtol=1e-9, atol=0)  # 40 m/deg
    assert_close(dh_dlon, np.full(50, 25.0 * 180 / np.pi), rtol=1e-9, atol=0)


def test_geotiff_crop_to_bounds(tmp_path):
    d = 0.01
    lat_s = 35.0 + d * np.arange(20)
    lon = -118.0 + d * np.arange(30)
    heights = plane_deg(lat_s[:, None], lon[None, :])
    path = tmp_path / "big.tiff"
    write_geotiff(path, heights[::-1], lon[0], lat_s[-1], d, -d)
    bounds = tuple(np.radians([35.052, 35.101, -117.905, -117.853]))
    full = load_elevation_file(path)
    grid = load_elevation_file(path, bounds_rad=bounds)
    lat_min, lat_max, lon_min, lon_max = grid.bounds_rad
    # Posts 5..11 (35.05..35.11 deg) cover the lat bounds and 9..15 (-117.91..-117.85 deg) the
    # lon bounds; plus one post each side.
    assert grid.shape == (9, 9)
    assert lat_min == pytest.approx(math.radians(35.04), abs=1e-12)
    assert lat_max == pytest.approx(math.radians(35.12), abs=1e-12)
    assert lon_min == pytest.approx(math.radians(-117.92), abs=1e-12)
    assert lon_max == pytest.approx(math.radians(-117.84), abs=1e-12)
    assert grid.contains(np.array(bounds[:2]), np.array(bounds[2:])).all()
    rng = np.random.default_rng(1)
    lat_q = rng.uniform(bounds[0], bounds[1], 40)
    lon_q = rng.uniform(bounds[2], bounds[3], 40)
    assert_close(grid.height_msl_m(lat_q, lon_q), full.height_msl_m(lat_q, lon_q), atol=1e-9)
    # Bounds at the file's edge are clipped; bounds off the file raise.
    # 35.025 deg lies between posts 2 and 3, -117.985 deg between columns 1 and 2.
    edge = load_elevation_file(path, bounds_rad=tuple(np.radians([34.0, 35.025, -118.5, -117.985])))
    assert edge.shape == (5, 4)
    assert edge.lat0_rad == pytest.approx(math.radians(35.0), abs=1e-12)
    with pytest.raises(ValueError, match="bounds_rad"):
        load_elevation_file(path, bounds_rad=tuple(np.radians([40.0, 41.0, -118.0, -117.9])))


def test_too_many_nodata_raises(tmp_path):
    heights = np.full((10, 10), 100.0)
    heights[:3, :3] = -32768.0  # 9 %
    path = tmp_path / "holes.tif"
    write_geotiff(path, heights, -118.0, 36.0, 0.01, -0.01, nodata=-32768.0)
    with pytest.raises(ValueError, match="nodata"):
        load_elevation_file(path)


def test_nan_posts_are_nodata(tmp_path):
    heights = np.full((10, 10), 100.0)
    heights[5, 5] = np.nan
    path = tmp_path / "nan.tif"
    write_geotiff(path, heights, -118.0, 36.0, 0.01, -0.01)
    grid = load_elevation_file(path)
    assert np.all(grid.heights_m == 100.0)


def test_non_geographic_crs_raises(tmp_path):
    path = tmp_path / "utm.tif"
    write_geotiff(path, np.zeros((4, 4)), 400000.0, 3.9e6, 30.0, -30.0, crs=CRS.from_epsg(32611))
    with pytest.raises(ValueError, match="EPSG:32611"):
        load_elevation_file(path)


def test_missing_file_and_bad_extension(tmp_path):
    missing = tmp_path / "nowhere" / "n35.dt1"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_elevation_file(missing)
    other = tmp_path / "heights.png"
    other.write_bytes(b"not a dem")
    with pytest.raises(ValueError, match="extension"):
        load_elevation_file(other)


def test_missing_rasterio_message(tmp_path, monkeypatch):
    path = tmp_path / "plane.tif"
    write_geotiff(path, np.zeros((3, 3)), -118.0, 36.0, 0.01, -0.01)
    monkeypatch.setitem(sys.modules, "rasterio", None)  # makes `import rasterio` raise ImportError
    monkeypatch.setitem(sys.modules, "rasterio.crs", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[terrain\]'"):
        load_elevation_file(path)


def _copy_or_skip(src_path, dst_path, driver):
    import rasterio.shutil

    try:
        rasterio.shutil.copy(src_path, dst_path, driver=driver)
    except Exception as exc:  # the GDAL build may lack the driver or its CreateCopy
        pytest.skip(f"GDAL cannot create {driver} files here: {exc}")


def test_dted_level0_round_trip(tmp_path):
    # A DTED level-0 cell: 1 deg x 1 deg, 121 x 121 posts every 30", posts on the whole degrees
    # (GDAL's DTED CreateCopy needs exactly this layout), Int16 metres, void = -32767.
    d = 30.0 / 3600.0
    n = 121
    lat_s = 35.0 + d * np.arange(n)
    lon = -118.0 + d * np.arange(n)
    expected = np.rint(plane_deg(lat_s[:, None], lon[None, :]))
    heights = expected.copy()
    heights[60, 60] = -32767
    src = tmp_path / "src.tif"
    write_geotiff(src, heights[::-1], lon[0], lat_s[-1], d, -d, nodata=-32767, dtype="int16")
    dted = tmp_path / "w118_n35.dt0"
    _copy_or_skip(src, dted, "DTED")
    with rasterio.open(dted) as ds:
        assert ds.driver == "DTED"

    grid = load_elevation_file(dted)
    assert grid.shape == (n, n)
    # DTED posts sit on the whole degrees: GDAL's half-post offset is undone.
    assert grid.lat0_rad == pytest.approx(math.radians(35.0), abs=1e-13)
    assert grid.lon0_rad == pytest.approx(math.radians(-118.0), abs=1e-13)
    assert grid.dlat_rad == pytest.approx(30 * ARCSEC_RAD, rel=1e-12)
    assert grid.bounds_rad[1] == pytest.approx(math.radians(36.0), abs=1e-13)
    valid = np.ones((n, n), dtype=bool)
    valid[60, 60] = False
    assert_close(grid.heights_m[valid], expected[valid], atol=0.0)
    assert grid.heights_m[60, 60] in {expected[59, 60], expected[61, 60], expected[60, 59], expected[60, 61]}
    # Between posts, away from the void post: the rounded plane is bilinear per cell; compare
    # with the interpolation of the expected posts.
    reference = ElevationGrid(grid.lat0_rad, grid.lon0_rad, grid.dlat_rad, grid.dlon_rad, expected)
    rng = np.random.default_rng(2)
    lat_q = np.radians(rng.uniform(35.0, 35.4, 100))
    lon_q = np.radians(rng.uniform(-118.0, -117.0, 100))
    assert_close(grid.height_msl_m(lat_q, lon_q), reference.height_msl_m(lat_q, lon_q), atol=1e-9)


def test_srtm_hgt_round_trip(tmp_path):
    # SRTM-3 tile: 1201 x 1201 posts every 3", named after its south-west corner.
    d = 3.0 / 3600.0
    n = 1201
    rows, cols = np.mgrid[0:n, 0:n]
    heights_north_first = (100 + 2 * cols + (n - 1 - rows)).astype(np.int16)  # h = 100 + 2 j + i
    src = tmp_path / "src.tif"
    write_geotiff(src, heights_north_first, -118.0, 36.0, d, -d, nodata=-32768, dtype="int16")
    hgt = tmp_path / "N35W118.hgt"
    _copy_or_skip(src, hgt, "SRTMHGT")
    grid = load_elevation_file(hgt)
    assert grid.shape == (n, n)
    assert grid.lat0_rad == pytest.approx(math.radians(35.0), abs=1e-13)
    assert grid.lon0_rad == pytest.approx(math.radians(-118.0), abs=1e-13)
    i, j = 400, 700
    lat = grid.lat0_rad + (i + 0.25) * grid.dlat_rad
    lon = grid.lon0_rad + (j + 0.5) * grid.dlon_rad
    assert_close(grid.height_msl_m(lat, lon), 100 + 2 * (j + 0.5) + (i + 0.25), atol=1e-8)
